"""NavCog3's constants, as one frozen config (:class:`NavCogConfig`) of the rule policy
(:mod:`pingnav.planning.navcog`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_CONFIG", "NavCogConfig"]


@dataclass(frozen=True)
class NavCogConfig:
    """NavCog3's constants (distances in metres, angles in degrees, times in seconds)."""

    approaching_distance_m: float = 6.0
    """APPROACHING_DISTANCE_THRESHOLD: "approaching" this far before a leg's end."""
    approaching_speed_gain_s: float = 2.0
    """The approaching distance grows by this many seconds of walking above 1 m/s."""
    approaching_heading_deg: float = 45.0
    """"Approaching" only with a heading error under this."""
    approached_distance_m: float = 2.0
    """APPROACHED_DISTANCE_THRESHOLD: countdown margin and smallest countdown mark."""
    turn_lead_s: float = 2.0
    """The turn command comes this many seconds of walking before the turn (2 v)."""
    min_turn_distance_m: float = 0.6
    """The turn command comes at least this close to the turn."""
    no_approaching_distance_m: float = 6.0
    """NO_APPROACHING_DISTANCE_THRESHOLD: legs shorter than this get no "approaching"."""
    connector_approaching_m: float = 3.0
    """Approaching distance on escalator and stair legs."""
    connector_turn_m: float = 2.0
    """Turn-command distance on escalator and stair legs."""
    countdown_skip_m: float = 7.0
    """PREVENT_REMAINING_DISTANCE_EVENT_FOR_FIRST_N_METERS."""
    countdown_interval_m: float = 15.0
    """REMAINING_DISTANCE_INTERVAL: countdown step."""
    no_andturn_distance_m: float = 4.0
    """NO_ANDTURN_DISTANCE_THRESHOLD: ", and <turn>" only when the distance is above this."""
    max_andturn_distance_m: float = 50.0
    """... and below this."""
    ignore_first_leg_m: float = 3.0
    """IGNORE_FIRST_LINK_LENGTH_THRESHOLD: a first leg shorter than this that ends in a turn
    is not announced; guidance starts with the next leg (from a re-route's snapped start)."""
    poi_announce_distance_m: float = 4.0
    """POI_ANNOUNCE_DISTANCE: landmarks and obstacles this far ahead are announced."""
    poi_announce_interval_s: float = 20.0
    """POI_ANNOUNCE_MIN_INTERVAL: between announcements of one landmark."""
    poi_side_deg: float = 30.0
    """Landmarks beyond this bearing from the walker's heading are left/right."""
    obstacle_reach_m: float = 2.5
    """Obstacles within this distance of a leg are announced on it."""
    change_heading_deg: float = 30.0
    """CHANGE_HEADING_THRESHOLD: heading error asking for a turn at a leg's start."""
    turn_side_deg: float = 67.5
    """Heading errors above this ask for "turn left/right", below it "bear left/right"."""
    turn_around_deg: float = 135.0
    """Heading errors above this ask for "turn around"."""
    adjust_heading_margin_deg: float = 20.0
    """ADJUST_HEADING_MARGIN: heading error under which a turn counts as done."""
    off_route_m: float = 6.0
    """OFF_ROUTE_THRESHOLD: a leg starts ("proceed") only this close to the route."""
    reroute_m: float = 6.0
    """REROUTE_DISTANCE_THRESHOLD: farther than this from the route re-plans from the
    estimate."""
    reroute_delay_s: float = 1.0
    """The estimate must stay that far for this long before re-planning (a filter of
    single-update localization jumps; NavCog waits 10 s)."""
    off_route_interval_s: float = 10.0
    """OFF_ROUTE_ANNOUNCE_MIN_INTERVAL: between re-plans."""
    announce_reroute: bool = True
    """Say "Rerouting" (an information message) on re-planning."""
    back_detection_m: float = 5.0
    """BACK_DETECTION_THRESHOLD: walking back this far along the route is the wrong way."""
    back_detection_heading_deg: float = 120.0
    """BACK_DETECTION_HEADING_THRESHOLD: ... when heading more than this off the route (at
    the walker's position along the route) ..."""
    back_detection_s: float = 2.0
    """... for at least this long [s] (a filter of heading-estimate swings)."""
    back_leg_m: float = 3.0
    """The tracker goes back to the previous leg once the estimate is farther than this from
    the current one ..."""
    back_leg_margin_m: float = 1.0
    """... and nearer to the previous leg by more than this (``RouteTracker``)."""
    step_back_heading_deg: float = 45.0
    """Back on an earlier leg (the tracker), the navigation steps back to it (the turn at its
    end to be made again) unless the walker heads within this of the current leg's
    direction (then the estimate is taken to lag behind a turn just made)."""
    repeat_action_s: float = 15.0
    """REPEAT_ACTION_TIME_INTERVAL: a turn or heading request not yet followed is repeated
    after this long; and walking a leg, the policy is never silent for longer while the
    walker makes no progress along it (``progress_m``): "Proceed N meters" is repeated (or
    the heading asked for, when it is more than ``change_heading_deg`` off)."""
    progress_m: float = 2.0
    """Progress along the route counts in steps of this [m] (estimate jitter of a standing
    walker is not progress)."""
    skip_turn_after_m: float = 3.0
    """A turn counts as done, without the heading-reached vibration, once the estimate has
    gone this far along the next leg (heading estimates may never come within 20 deg)."""
    veer_width_m: float = 3.0
    """Corridor width of the veering rule."""
    veer_narrow_width_m: float = 1.0
    """... on links narrower than ``veer_narrow_link_m``."""
    veer_narrow_link_m: float = 2.0
    """Links narrower than this use ``veer_narrow_width_m``."""
    veer_offset_ratio: float = 1.0
    """Veering when |lateral offset| / width grows past this."""
    veer_heading_min_deg: float = 20.0
    """... and the heading error (pointing away from the route) is at least this ..."""
    veer_heading_max_deg: float = 60.0
    """... and at most this."""
    veer_interval_s: float = 5.0
    """At most one veering correction this often."""
    veer_amount_max_deg: float = 30.0
    """Amount of the correction: the heading error, capped at this."""
    speed_window: int = 30
    """Walking speed: net displacement over this many updates, divided by their time."""
    max_speed_mps: float = 2.0
    """Walking speed cap."""
    min_speed_mps: float = 0.2
    """Speeds below this count as standing (0)."""
    arrival_distance_m: float = 2.0
    """Arrival within this distance of the goal along the route."""
    stale_after_s: float = 3.0
    """Low-priority speech waiting longer than this is dropped."""


DEFAULT_CONFIG = NavCogConfig()
"""NavCog3's own values."""
