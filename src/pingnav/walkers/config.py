"""The simulated walker's behaviour constants, as one frozen config (:class:`WalkerConfig`).

What differs between users is the :class:`~pingnav.walkers.profile.WalkerProfile`; what
every simulated walker shares (how far its body keeps from walls, how it looks for an
opening, how long it remembers a message...) is here, so that an experiment can vary it.
The defaults are the values the walker was calibrated with. ``docs/walker.md`` says how
the walker uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class WalkerConfig:
    """What every simulated walker shares (defaults: the calibrated walker)."""

    # ------------------------------------------------------------------ body and gait
    body_radius_m: float = 0.25
    """The walker's centre keeps this far from walls and obstacles [m] (half a shoulder)."""
    pivot_cadence_share: float = 0.6
    """Rotating on the spot or at a crawl, the walker steps at least at this share of its
    cadence (pivot steps)."""
    decel_factor: float = 1.5
    """It slows down at this many times its acceleration."""
    walking_speed_share: float = 0.05
    """Below this share of its preferred speed it takes no walking steps (only pivot steps
    while rotating or side-stepping)."""

    # ------------------------------------------------------------------ reactions
    min_reaction_s: float = 0.4
    """No reaction to an instruction comes sooner than this after its onset [s], ..."""
    max_reaction_sd: float = 3.0
    """... and the decision to turn comes at most this many of the user's SDs after its
    mean reaction time."""
    pause_cv: float = 0.5
    """Within-user SD of the pause before a turn over its mean (log-normal: a hesitation of
    about the user's usual length, not a heavy-tailed wait), ..."""
    pause_max_factor: float = 2.5
    """... and at most this many times the user's mean pause."""
    listen_delay_s: float = 0.3
    """A listening pause (after information, a landmark, a point of interest) starts this
    long after the instruction's onset [s], ..."""
    min_listen_s: float = 0.3
    """... and lasts at least this long [s]."""
    alert_slow_s: float = 1.0
    """A turn-onset vibration with no turn to act on makes the walker hesitate this long
    [s], ..."""
    alert_slow_factor: float = 0.8
    """... slowing to this share of its speed."""

    # ------------------------------------------------------------------ turns
    opening_m: float = 2.5
    """Free space to the instructed side that an anticipating walker takes for the opening
    [m]."""
    opening_ahead_m: float = 0.5
    """Its probe for the opening starts this far ahead of it [m]."""
    opening_min_deg: float = 45.0
    """The probe toward the turn points at least this far to the side [deg], ..."""
    opening_max_deg: float = 90.0
    """... and at most this far [deg]."""
    side_wall_m: float = 1.5
    """When its reaction time is up, a walker whose probe toward the turn meets a wall
    within this distance [m] walks on, feeling for the opening, ..."""
    opening_search_m: float = 4.0
    """... for at most this far [m], then turns anyway."""
    min_rotation_share: float = 0.2
    """A turn rotates at least this share of its amount (however much it under-rotates)."""
    default_turn_deg: float = 90.0
    """The amount of a TURN without one [deg]."""
    default_diagonal_turn_deg: float = 45.0
    """The amount of a DIAGONAL_TURN without one [deg]."""
    default_slight_turn_deg: float = 30.0
    """The amount of a SLIGHT_TURN without one [deg]."""
    u_turn_deg: float = 150.0
    """A turn of more than this [deg] without a side is taken to the left (a u-turn)."""
    self_turn_memory_s: float = 8.0
    """A turn instruction this soon after a self-initiated turn the same way is ignored
    [s]."""
    announce_expiry_m: float = 8.0
    """A turn appended to FORWARD ("Proceed 15 m, and turn left") is forgotten this far
    [m] past the announced distance, ..."""
    announce_early_m: float = 3.0
    """... and an anticipating walker looks for its opening from this far [m] before the
    announced distance on."""

    # ------------------------------------------------------------------ early turns
    early_turn_m: float = 1.5
    """A wall across its path met within this distance [m] of where a turn's rotation
    ended tells the walker it turned too early, ..."""
    trail_free_m: float = 1.5
    """... so it turns back to the free direction (passable this far [m]) closest to its
    heading before the turn (if one is within :attr:`trail_max_deg` of it: the corridor
    goes on), keeping the turn pending, ..."""
    trail_max_deg: float = 45.0
    """The way back may be at most this far [deg] from the heading before the turn."""
    early_turn_max_deg: float = 120.0
    """Only turns up to this amount [deg] are retried so (a sharper turn met by a wall was
    over-rotated, not early)."""
    trail_search_m: float = 5.0
    """... trails the wall at most this far [m], feeling for the opening on the instructed
    side beside it, and turns there (without finding it, it gives the turn up and walks
    on)."""
    max_turn_retries: int = 2
    """At most this many such retries of one turn instruction."""

    # ------------------------------------------------------------------ walls and the cane
    shallow_wall_deg: float = 45.0
    """A wall met within this angle [deg] of its direction is followed; met more steeply
    (a corner, a side corridor's wall), the walker turns the least that frees its way."""
    way_on_m: float = 3.0
    """Going on from a wall, a walker takes the way closest to the heading it walked
    before that leaves this much passable space ahead [m]."""
    ref_heading_m: float = 2.0
    """The heading a walker "walked before" is its direction of travel over about this
    distance [m] (an exponential average), reset to the new heading when a turn ends."""
    travel_heading_m: float = 10.0
    """Its general direction of travel, over about this distance [m] (turns included),
    breaks ties between free ways equally close to the heading it walked before."""
    reverse_deg: float = 120.0
    """Choosing a way by itself, a walker turns back (more than this [deg] from the heading
    it walked before) only when every way less far round is blocked ..."""
    ray_tolerance_m: float = 0.1
    """... even to a ray that may come this much closer to a wall than where it stands
    [m]."""
    freest_ray_m: float = 12.0
    """Looking for its freest heading (leaving a connector), it probes this far [m] ..."""
    freest_dirs: int = 16
    """... in this many directions."""
    wall_ahead_side_rad: float = 0.61
    """A wall is across its path when its probes ahead and this far to both sides [rad]
    (about 35 deg) are blocked ..."""
    wall_ahead_extra_m: float = 0.3
    """... within the cane's reach plus this much [m]."""
    contact_refractory_s: float = 1.2
    """After recovering from a wall the cane ignores contacts for this long [s]."""
    sidestep_speed_mps: float = 0.4
    """Speed of the side step away from a wall after a contact [m/s]."""
    min_body_sidestep_m: float = 0.1
    """After a body contact it side-steps at least this far [m]."""
    stuck_radius_m: float = 0.3
    """Contacts this near [m] to the previous contact's place count as stuck on the spot;
    after :attr:`stuck_contacts` of them it turns in place, ..."""
    stuck_contacts: int = 2
    """... (this many in a row), ..."""
    stuck_exclude_ahead_rad: float = math.pi / 3
    """... to a free way more than this [rad] from its heading."""
    recovery_rate_factor: float = 1.5
    """Re-aligning (and steering to a connector's door) it rotates at this many times its
    angular speed."""
    wall_normal_at: float = 0.6
    """The wall's normal is taken at this share of the way from the walker to the probe
    point, ..."""
    wall_normal_step_cells: float = 2.0
    """... from clearance differences this many cells apart; ..."""
    straight_wall_gradient: float = 1.4
    """... a gradient of at least this share of a unit one (a distance field's) is a
    straight wall, a weaker one a corner or a ridge."""
    way_dirs: int = 16
    """Headings a walker stopped at a wall considers going on by."""
    contact_way_dirs: int = 24
    """Headings it considers after a cane contact or an early turn."""

    # ------------------------------------------------------------------ connectors
    elevator_reach_m: float = 8.0
    """An elevator message is followed within this distance [m] of the nearest elevator
    node on the walker's floor: NavCog speaks it when its *estimate* is near the elevator,
    and the true walker may then be 3-6 m away (localization error, and it walks on during
    the speech)."""
    stairs_reach_m: float = 3.0
    """Without an elevator in reach, the message is followed within this distance [m] of a
    stairs or escalator node."""
    elevator_memory_s: float = 10.0
    """An elevator message heard out of reach is remembered this long [s]: coming within
    reach in that time still makes the walker go and ride."""
    lift_look_m: float = 1.5
    """Walking to the elevator door, the walker heads straight for it while this much of
    that line [m] (or all of it, when nearer) is passable; else it follows the free
    direction closest to the bearing."""
    lift_door_m: float = 0.35
    """It boards once this near the door [m]."""
    lift_speed_share: float = 0.6
    """It walks to the door at this share of its preferred speed, ..."""
    lift_aim_deg: float = 20.0
    """... when facing within this angle [deg] of its aim (else it rotates on the spot)."""
    lift_timeout_s: float = 10.0
    """A safety net: whatever blocks it, it boards after this long [s] ..."""
    lift_timeout_per_m_s: float = 4.0
    """... plus this many times the time it needs to walk the distance to the door."""
    stairs_board_s: float = 2.0
    """Stepping onto the stairs or an escalator takes this long [s]."""
    escalator_floor_share: float = 0.6
    """An escalator takes this share of the profile's stairs time per floor."""

    # ------------------------------------------------------------------ derived
    def __deepcopy__(self, memo: dict[int, Any]) -> WalkerConfig:
        """The config itself: it is frozen, so copies of a walker share it."""
        return self

    @property
    def shallow_cos(self) -> float:
        """Cosine of :attr:`shallow_wall_deg`."""
        return math.cos(math.radians(self.shallow_wall_deg))

    @property
    def reverse_rad(self) -> float:
        """:attr:`reverse_deg` in radians."""
        return math.radians(self.reverse_deg)


DEFAULT_WALKER_CONFIG = WalkerConfig()
"""The calibrated walker's constants."""
