"""Walker profiles: what differs between blind users, and populations of them.

A :class:`WalkerProfile` holds one user's traits: gait, reactions to each instruction
type, turning, veering and cane use. The figures come from

- the seed paper (Ohn-Bar, Kitani, Asakawa, CoRL 2018, appendix "Dataset Analysis"):
  instruction onset -> turn onset 1.37 s (SD 1.08), instruction onset -> turn completion
  3.54 s (SD 1.17), reaction to the heading-reached vibration 0.91 s (SD 0.71); speed
  reduction in turns from "maintains pace" (P3) to "near stop" (P1, P2, P9); pausing and
  cautious turning (P1); anticipating turns with the cane (P3); reliance on the guidance
  (P5); significant inter-user variability of all of these;
- Ahmetovic et al. (ASSETS 2018): mean over-rotation 17 deg; slight turns 17.4 deg
  (SD 4.0) against 13.4 deg (SD 3.7) on larger turns;
- Kallie, Schrater and Legge (2007): veering = initial heading error + a constant
  per-step heading bias + per-step random heading error;
- WeAllWalk (Flores and Manduchi 2018), on which :mod:`pingnav.experiments.calibration`
  calibrates cadence, turn duration, stops and heading drift of cane users.

:func:`sample_profile` draws one user; :func:`sample_population` draws many. Traits are
correlated through a latent "caution" score (P1 at one end, P3 at the other): a cautious
user reacts later, pauses more often, slows more in turns, turns more slowly and
anticipates less. Per-user means differ, so a population shows the inter-user variance
the paper reports; each event then varies around the user's mean.

Angles in degrees, times in seconds, lengths in metres, as the field names say.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, cast

import numpy as np

from pingnav.errors import PingnavError

MOBILITY_AIDS = ("cane", "guide_dog")
"""The mobility aids a profile may name."""

ASSUMED_CANE_STEP_M = 0.60
"""Mean step length assumed for long-cane users [m] (sighted adults ~0.7 m); WeAllWalk
gives no positions, so this is also the value its speeds are computed with."""

ASSUMED_GUIDE_DOG_STEP_M = 0.70
"""Mean step length assumed for guide-dog users [m]."""


class ProfileError(PingnavError):
    """A profile (or its dict) is invalid: a missing, unknown or out-of-range field."""


@dataclass(frozen=True)
class WalkerProfile:
    """One simulated blind walker's traits (defaults: a typical long-cane user)."""

    mobility_aid: str = "cane"
    """"cane" (long white cane) or "guide_dog"."""

    # ------------------------------------------------------------------ gait
    preferred_speed_mps: float = 1.1
    """Walking speed on a free straight corridor [m/s]. Cane users ~0.8-1.3 (calibrated
    so that the cadence measured over whole guided walks, slow-downs included, is
    WeAllWalk's 1.70 steps/s), guide-dog users faster, ~1.1-1.5 (the paper's P4)."""
    step_length_m: float = 0.6
    """Step length at the preferred speed [m]; cadence = speed / step length. Slower walking
    shortens steps and slows cadence alike (both scale with sqrt of the speed ratio)."""
    accel_mps2: float = 1.0
    """How fast the walker speeds up [m/s^2] (it slows down at 1.5 x this)."""

    # ------------------------------------------------------------------ turns
    reaction_mean_s: float = 0.6
    """Mean time from a turn instruction's onset to the user's decision to turn [s]; with
    an opening at hand the rotation starts then. Where a wall is still beside it the user
    first walks on to the opening, and an anticipating user may start earlier, so the
    observed onset differs: a population mean of 0.6 s, with pauses, gives the paper's
    observed 1.37 s over guided turns (per-user means differ, F(8,236)=2.15)."""
    reaction_sd_s: float = 0.33
    """SD of that time between this user's turns [s] (log-normal, capped at 3 SD above
    the mean); 0 makes it constant. With the spread of user means and of the walk to the
    opening it gives about the paper's SD of 1.08 s."""
    rotation_90_s: float = 2.1
    """Time to rotate through a right angle [s]. Rotations of other sizes take
    ``rotation_90_s * sqrt(amount / 90)`` (people turn big angles faster: WeAllWalk's
    45, 90 and 180 deg turns take 1.2, 1.8 and 1.7 s). The population mean makes the
    paper's whole-turn time (onset of the instruction to end of rotation, with the
    heading-reached vibration), 3.54 s (SD 1.17), and WeAllWalk's turn durations."""
    rotation_sd_frac: float = 0.15
    """Relative SD of the rotation time between this user's turns."""
    turn_speed_factor: float = 0.45
    """Walking speed while rotating, as a share of the preferred speed: ~1.0 keeps pace
    (the paper's P3), ~0.1 nearly stops (P1, P2, P9)."""
    pause_prob: float = 0.33
    """Probability of stopping before a turn (the paper's P1 "pauses before turning")."""
    pause_mean_s: float = 1.2
    """Mean length of such a pause [s] (log-normal, CV 0.5, at most 2.5 x the mean, not
    exponential: a heavy tail made the within-user spread of the observed reaction far
    larger than the paper's SD of 1.08 s): the user stops once it has decided
    to turn (and found the opening), hesitates, then rotates, so the pause lengthens the
    observed reaction (the paper's P1 "pauses before turning ... as if hesitating")."""
    anticipation: float = 0.23
    """Share of turns the user anticipates: it probes the instructed side with the cane
    and starts turning as soon as it finds the opening, even before the instruction has
    ended (the paper's P3); also after "Proceed ... and turn left"."""
    over_rotation_deg: float = 13.4
    """Mean over-rotation of right-angle and larger turns [deg] (Ahmetovic et al. 2018:
    13.4, SD 3.7 between users); negative under-rotates."""
    over_rotation_slight_deg: float = 17.4
    """Mean over-rotation of slight and diagonal turns (up to 60 deg) [deg] (Ahmetovic et
    al.: 17.4, SD 4.0): small angles are harder to gauge."""
    over_rotation_sd_deg: float = 6.0
    """SD of the over-rotation between this user's turns [deg]."""
    vibration_reliance: float = 0.31
    """Share of turns in which the user does not judge the angle but keeps turning until
    the heading-reached vibration (the paper's P5 "depends on the guidance")."""
    vibration_reaction_mean_s: float = 0.91
    """Mean time from the heading-reached vibration to the end of rotation [s] (paper:
    0.91, SD 0.71); the user slows its rotation to a stop over that time."""
    vibration_reaction_sd_s: float = 0.6
    """SD of that time between this user's turns [s] (log-normal)."""
    vibration_wait_deg: float = 20.0
    """How far past its own estimate a vibration-reliant user keeps turning when no
    vibration comes [deg], before it stops by itself."""

    # ------------------------------------------------------------------ veering
    initial_heading_sd_deg: float = 4.0
    """SD of the heading error at each (re)orientation [deg], added at the first heel
    strike after the start, after recovering from a wall or after leaving an elevator
    (Kallie et al. 2007's initial error; after a turn the over-rotation is the error)."""
    veer_bias_deg_per_step: float = 0.0
    """Constant heading change per step [deg/step], positive to the left (Kallie et al.'s
    per-step bias); a lasting trait of the user."""
    veer_noise_deg_per_step: float = 1.15
    """SD of the random heading change per step [deg/step] (Kallie et al.'s per-step
    error; it accumulates: the heading does a random walk)."""

    # ------------------------------------------------------------------ cane / walls
    cane_reach_m: float = 1.0
    """How far ahead the cane tip sweeps [m] (for a guide-dog user: how close the dog lets
    it come to a wall). A wall inside the sweep is a contact."""
    cane_sweep_deg: float = 28.0
    """Half-angle of the cane's sweep arc [deg]: with the reach it sets how close to a
    side wall the walker gets before touching it (reach x sin(sweep), ~0.5 m)."""
    contact_stop_prob: float = 0.43
    """Probability that a cane contact makes the walker stop ("briefly stopped and moved
    to her right"); otherwise it re-aligns walking on. 0 for a guide dog."""
    contact_pause_mean_s: float = 0.8
    """Mean length of such a stop [s] (exponential)."""
    recovery_turn_deg: float = 4.0
    """After a contact the walker re-aligns with the wall and turns this much further away
    from it [deg]."""
    sidestep_m: float = 0.2
    """Side step away from the wall after a contact [m] ("took a side step to the left")."""
    recovery_speed_factor: float = 0.7
    """Walking speed while re-aligning without stopping, as a share of the preferred one."""
    wall_wait_s: float = 3.0
    """With a wall across its path the walker stops and waits for an instruction this long
    [s], then goes on by itself, the free way closest to the heading it walked before
    (back only if every other way is blocked)."""

    # ------------------------------------------------------------------ other instructions
    approach_slow_factor: float = 0.75
    """Speed after "Approaching" or an obstacle warning, as a share of the preferred one."""
    approach_slow_s: float = 3.0
    """How long that slow-down lasts [s]."""
    info_pause_prob: float = 0.27
    """Probability of a short stop to listen on information, landmark and point-of-interest
    messages."""
    info_pause_s: float = 1.0
    """Mean length of that stop [s] (exponential)."""

    # ------------------------------------------------------------------ floor changes
    elevator_board_s: float = 10.0
    """Elevator ride overhead: call, doors, boarding and leaving [s]."""
    elevator_per_floor_s: float = 3.0
    """Elevator ride time per floor travelled [s]."""
    stairs_per_floor_s: float = 15.0
    """Time to climb or descend one floor by the stairs (or escalator) [s]."""

    def __post_init__(self) -> None:
        _validate(self)

    # ------------------------------------------------------------------ derived
    @property
    def cadence_steps_per_s(self) -> float:
        """Heel strikes per second at the preferred speed."""
        return self.preferred_speed_mps / self.step_length_m

    @property
    def angular_speed_dps(self) -> float:
        """Mean angular speed of a right-angle turn [deg/s]."""
        return 90.0 / self.rotation_90_s

    def rotation_s(self, amount_deg: float) -> float:
        """Mean time to rotate ``amount_deg`` (absolute) [s]."""
        return self.rotation_90_s * math.sqrt(max(abs(amount_deg), 1.0) / 90.0)

    def over_rotation_for(self, amount_deg: float) -> float:
        """Mean over-rotation [deg] for a turn of ``amount_deg`` (slight up to 60 deg)."""
        return self.over_rotation_slight_deg if abs(amount_deg) <= 60.0 else self.over_rotation_deg

    @property
    def is_guide_dog(self) -> bool:
        """True for a guide-dog user (else a long-cane user)."""
        return self.mobility_aid == "guide_dog"

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """The profile as a plain JSON-ready dict (for dataset manifests)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str | None = None) -> WalkerProfile:
        """The profile of a dict written by :meth:`to_dict`. Missing fields take their
        defaults; unknown fields or wrong types raise :class:`ProfileError`."""
        if not isinstance(data, dict):
            raise ProfileError("a walker profile must be a JSON object", file=source)
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ProfileError(
                f"unknown field(s) {', '.join(unknown)}", file=source, item="walker profile"
            )
        kwargs: dict[str, Any] = {}
        for name, value in data.items():
            if name == "mobility_aid":
                if not isinstance(value, str):
                    raise ProfileError("must be a string", file=source, item=name)
                kwargs[name] = value
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ProfileError(f"{value!r} is not a number", file=source, item=name)
            kwargs[name] = float(value)
        try:
            return cls(**kwargs)
        except ProfileError as err:
            if source:
                err.with_file(source)
            raise


_UNIT_INTERVAL = (
    "contact_stop_prob",
    "pause_prob",
    "anticipation",
    "vibration_reliance",
    "info_pause_prob",
    "recovery_speed_factor",
)
_POSITIVE = (
    "preferred_speed_mps",
    "step_length_m",
    "accel_mps2",
    "reaction_mean_s",
    "rotation_90_s",
    "turn_speed_factor",
    "vibration_reaction_mean_s",
    "cane_reach_m",
    "cane_sweep_deg",
    "approach_slow_factor",
)
_NON_NEGATIVE = (
    "reaction_sd_s",
    "rotation_sd_frac",
    "pause_mean_s",
    "over_rotation_sd_deg",
    "vibration_reaction_sd_s",
    "vibration_wait_deg",
    "initial_heading_sd_deg",
    "veer_noise_deg_per_step",
    "contact_pause_mean_s",
    "recovery_turn_deg",
    "sidestep_m",
    "wall_wait_s",
    "approach_slow_s",
    "info_pause_s",
    "elevator_board_s",
    "elevator_per_floor_s",
    "stairs_per_floor_s",
)


def _validate(p: WalkerProfile) -> None:
    if p.mobility_aid not in MOBILITY_AIDS:
        raise ProfileError(
            f"{p.mobility_aid!r} is not one of {', '.join(MOBILITY_AIDS)}", item="mobility_aid"
        )
    for f in fields(p):
        v = getattr(p, f.name)
        if f.name == "mobility_aid":
            continue
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ProfileError(f"{v!r} is not a finite number", item=f.name)
    for name in _UNIT_INTERVAL:
        if not 0.0 <= getattr(p, name) <= 1.0:
            raise ProfileError(f"{getattr(p, name)} is not in [0, 1]", item=name)
    for name in _POSITIVE:
        if not getattr(p, name) > 0.0:
            raise ProfileError(f"{getattr(p, name)} is not positive", item=name)
    for name in _NON_NEGATIVE:
        if not getattr(p, name) >= 0.0:
            raise ProfileError(f"{getattr(p, name)} is negative", item=name)
    for name in ("turn_speed_factor", "approach_slow_factor"):
        if getattr(p, name) > 1.0:
            raise ProfileError(f"{getattr(p, name)} is above 1", item=name)
    if p.cane_sweep_deg >= 90.0:
        raise ProfileError("the sweep half-angle must be below 90 deg", item="cane_sweep_deg")


# ---------------------------------------------------------------------- sampling


@dataclass(frozen=True)
class Population:
    """Between-user distribution of the traits that calibration and the literature fix.

    Means are population means of the per-user values; ``*_sd`` are between-user SDs (the
    within-user, per-event spread is in the profile itself). Traits not listed here are
    drawn with fixed spreads in :func:`sample_profile`.
    """

    cadence_steps_per_s: float
    """Mean cadence at the preferred speed [steps/s]. WeAllWalk's cane users show 1.70
    (SD 0.17) over whole walks, turns and slow-downs included."""
    cadence_sd: float
    step_length_m: float
    """Mean step length [m] (assumed; see :data:`ASSUMED_CANE_STEP_M`)."""
    step_length_sd_m: float
    reaction_mean_s: float
    """Mean of the users' mean decision times [s] (``WalkerProfile.reaction_mean_s``); set
    so that the observed mean over guided turns, walking to the opening and anticipation
    included, is the paper's 1.37 s."""
    reaction_between_sd_s: float
    """Between-user SD of the mean decision times [s] (log-normal)."""
    reaction_cv: float
    """Within-user SD of the reaction time over its mean."""
    rotation_90_s: float
    """Mean time to rotate a right angle [s]; with the reaction it makes the paper's
    whole-turn time (3.54 s)."""
    rotation_between_sd_s: float
    turn_speed_factor: float
    turn_speed_sd: float
    pause_logit: float
    """Logit of the typical probability of pausing before a turn."""
    anticipation_logit: float
    """Logit of the typical share of anticipated turns."""
    reliance_logit: float
    """Logit of the typical share of turns waiting for the heading-reached vibration."""
    veer_bias_sd_deg_per_step: float
    """Between-user SD of the constant veering bias [deg/step] (its mean is 0)."""
    veer_noise_deg_per_step: float
    """Mean random heading error per step [deg/step]."""
    veer_noise_sd: float
    initial_heading_sd_deg: float
    """Mean SD of the heading error at each reorientation [deg]."""
    contact_stop_logit: float
    """Logit of the typical probability of stopping at a cane contact."""
    info_pause_logit: float
    """Logit of the typical probability of stopping to listen to information."""


CANE_POPULATION = Population(
    cadence_steps_per_s=1.85,
    cadence_sd=0.15,
    step_length_m=ASSUMED_CANE_STEP_M,
    step_length_sd_m=0.04,
    reaction_mean_s=0.6,
    reaction_between_sd_s=0.45,
    reaction_cv=0.55,
    rotation_90_s=2.1,
    rotation_between_sd_s=0.35,
    turn_speed_factor=0.45,
    turn_speed_sd=0.22,
    pause_logit=-0.3,
    anticipation_logit=-1.2,
    reliance_logit=-0.8,
    veer_bias_sd_deg_per_step=0.30,
    veer_noise_deg_per_step=1.15,
    veer_noise_sd=0.30,
    initial_heading_sd_deg=4.0,
    contact_stop_logit=-0.3,
    info_pause_logit=-1.0,
)
"""Long-cane users, calibrated on WeAllWalk (:mod:`pingnav.experiments.calibration`).

What calibration moved, from the literature's figures taken at face value:

- cadence at the preferred speed 1.70 -> 1.85 steps/s: measured over whole guided walks
  (turns, wall contacts and restarts slow the walker) it is WeAllWalk's 1.70;
- decision time 1.37 -> 0.6 s (log-normal between users, SD 0.45 s; within a user CV
  0.55): walking on to the opening and pausing lengthen the observed reaction to the
  paper's 1.37 s (SD 1.08), and the users' means then differ significantly, as in the
  paper (p < .05 on 16 users);
- right-angle rotation 2.17 -> 2.1 s: with the heading-reached vibration the whole turn
  is the paper's 3.54 s, and WeAllWalk's turn durations within half their spread;
- pauses before turns (logit -1.2 -> -0.3, mean length 1.3 s, log-normal with CV 0.5:
  an exponential length made the pooled reaction SD 1.75 s against the paper's 1.08 s)
  and stops at cane contacts (-1.7 -> -0.3):
  WeAllWalk's stops per minute and stopped share, once the stops annotated with an
  outside cause are set apart;
- per-step veering noise 1.0 -> 1.15 deg (bias SD 0.3 deg/step, initial SD 4 deg kept):
  WeAllWalk's heading drift and heading SD on straight segments.

Also tuned on these statistics: the walker's recovery from cane contacts (re-aligning
with the wall rather than turning away across the corridor), which halved the heading
SD of the first version (8.5 against WeAllWalk's 4.4 deg)."""

GUIDE_DOG_POPULATION = replace(
    CANE_POPULATION,
    cadence_steps_per_s=1.80,
    cadence_sd=0.12,
    step_length_m=ASSUMED_GUIDE_DOG_STEP_M,
    turn_speed_factor=0.65,
    veer_bias_sd_deg_per_step=0.12,
    veer_noise_deg_per_step=0.4,
    veer_noise_sd=0.12,
    initial_heading_sd_deg=2.5,
    contact_stop_logit=-20.0,
)
"""Guide-dog users: faster, longer steps (the paper's P4), less veering (the dog keeps the
line and steers away from walls without stopping)."""


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _sigmoid(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v))


def sample_profile(
    rng: np.random.Generator, *, aid: str = "cane", wide: bool = False
) -> WalkerProfile:
    """One user's profile drawn with ``rng`` from :data:`CANE_POPULATION` or
    :data:`GUIDE_DOG_POPULATION`; raises :class:`ProfileError` for an unknown ``aid``.

    ``aid`` is "cane" or "guide_dog". ``wide=True`` doubles every between-user spread and
    widens the bounds (stress tests: very slow or fast, very late, strongly veering users).
    The number of draws from ``rng`` does not depend on the values drawn.
    """
    if aid not in MOBILITY_AIDS:
        raise ProfileError(f"{aid!r} is not one of {', '.join(MOBILITY_AIDS)}", item="aid")
    dog = aid == "guide_dog"
    pop = GUIDE_DOG_POPULATION if dog else CANE_POPULATION
    s = 2.0 if wide else 1.0
    e = [float(v) for v in rng.standard_normal(32)]
    z = e[0]  # latent caution: P1 high, P3 low

    def b(lo: float, hi: float, wlo: float, whi: float) -> tuple[float, float]:
        return (wlo, whi) if wide else (lo, hi)

    cadence = _clip(
        pop.cadence_steps_per_s + pop.cadence_sd * s * (0.95 * e[1] - 0.3 * z),
        *b(1.2, 2.3, 0.8, 2.6),
    )
    step = _clip(pop.step_length_m + pop.step_length_sd_m * s * e[2], *b(0.45, 0.8, 0.35, 0.9))
    log_sd = math.sqrt(math.log1p((pop.reaction_between_sd_s / pop.reaction_mean_s) ** 2))
    reaction = _clip(
        pop.reaction_mean_s
        * math.exp(s * log_sd * (0.6 * z + 0.8 * e[3]) - 0.5 * (s * log_sd) ** 2),
        *b(0.25, 4.0, 0.2, 6.0),
    )
    reaction_cv = _clip(pop.reaction_cv + 0.10 * s * e[4], *b(0.35, 1.0, 0.0, 1.2))
    rotation = _clip(
        pop.rotation_90_s + pop.rotation_between_sd_s * s * (0.5 * z + 0.87 * e[5]),
        *b(1.0, 3.5, 0.7, 5.0),
    )
    turn_speed = _clip(
        pop.turn_speed_factor - pop.turn_speed_sd * s * (0.6 * z + 0.8 * e[6]),
        *b(0.1, 1.0, 0.05, 1.0),
    )
    pause_prob = _sigmoid(pop.pause_logit + s * (0.9 * z + 0.5 * e[7]))
    pause_mean = _clip(1.3 + 0.3 * z + 0.3 * s * e[8], *b(0.4, 3.0, 0.2, 5.0))
    anticipation = _sigmoid(pop.anticipation_logit + s * (-0.9 * z + 0.5 * e[9]))
    over = _clip(13.4 + 3.7 * s * e[10], *b(0.0, 30.0, -20.0, 45.0))
    over_slight = _clip(over + 4.0 + 1.5 * s * e[11], *b(0.0, 35.0, -20.0, 50.0))
    over_sd = _clip(6.0 + 1.5 * s * e[12], 2.0, 12.0)
    reliance = _sigmoid(pop.reliance_logit + s * (0.6 * z + 0.8 * e[13]))
    vib_reaction = _clip(0.91 + 0.30 * s * e[14], *b(0.3, 2.0, 0.2, 3.0))
    vib_wait = _clip(20.0 + 5.0 * s * e[24], 5.0, 45.0)
    initial_sd = _clip(pop.initial_heading_sd_deg * (1.0 + 0.25 * s * e[15]), 0.5, 12.0)
    bias = _clip(pop.veer_bias_sd_deg_per_step * s * e[16], *b(-1.0, 1.0, -2.0, 2.0))
    noise = _clip(
        pop.veer_noise_deg_per_step + pop.veer_noise_sd * s * e[17], *b(0.1, 2.5, 0.05, 4.0)
    )
    reach = _clip((1.2 if dog else 1.0) + 0.1 * e[18], 0.7, 1.5)
    sweep = _clip(28.0 + 4.0 * e[19], 15.0, 40.0)
    contact_stop = _sigmoid(pop.contact_stop_logit + s * (0.8 * z + 0.5 * e[25]))
    contact_pause = _clip(0.8 + 0.3 * z + 0.25 * s * e[20], 0.2, 3.0)
    recovery_turn = _clip(4.0 + 1.5 * s * e[21], 0.0, 15.0)
    sidestep = _clip((0.1 if dog else 0.2) + 0.07 * s * e[26], 0.0, 0.5)
    recovery_speed = 0.9 if dog else _clip(0.7 + 0.1 * s * e[22], 0.3, 1.0)
    wall_wait = _clip(3.0 + 1.0 * z + 1.0 * e[23], 0.5, 8.0)
    approach_factor = _clip(0.75 - 0.1 * z + 0.1 * s * e[27], *b(0.4, 1.0, 0.2, 1.0))
    approach_s = _clip(3.0 + 1.0 * s * e[28], 1.0, 8.0)
    info_prob = _sigmoid(pop.info_pause_logit + s * (0.8 * z + 0.5 * e[29]))
    info_s = _clip(1.0 + 0.3 * s * e[30], 0.3, 4.0)
    board = _clip(10.0 + 1.5 * e[31], 6.0, 16.0)
    stairs = _clip(15.0 + 3.0 * z, 8.0, 30.0)
    return WalkerProfile(
        mobility_aid=aid,
        preferred_speed_mps=cadence * step,
        step_length_m=step,
        accel_mps2=1.0,
        reaction_mean_s=reaction,
        reaction_sd_s=reaction * reaction_cv,
        rotation_90_s=rotation,
        rotation_sd_frac=0.15,
        turn_speed_factor=turn_speed,
        pause_prob=pause_prob,
        pause_mean_s=pause_mean,
        anticipation=anticipation,
        over_rotation_deg=over,
        over_rotation_slight_deg=over_slight,
        over_rotation_sd_deg=over_sd,
        vibration_reliance=reliance,
        vibration_reaction_mean_s=vib_reaction,
        vibration_reaction_sd_s=vib_reaction * 0.65,
        vibration_wait_deg=vib_wait,
        initial_heading_sd_deg=initial_sd,
        veer_bias_deg_per_step=bias,
        veer_noise_deg_per_step=noise,
        cane_reach_m=reach,
        cane_sweep_deg=sweep,
        contact_stop_prob=contact_stop,
        contact_pause_mean_s=contact_pause,
        recovery_turn_deg=recovery_turn,
        sidestep_m=sidestep,
        recovery_speed_factor=recovery_speed,
        wall_wait_s=wall_wait,
        approach_slow_factor=approach_factor,
        approach_slow_s=approach_s,
        info_pause_prob=info_prob,
        info_pause_s=info_s,
        elevator_board_s=board,
        elevator_per_floor_s=3.0,
        stairs_per_floor_s=stairs,
    )


def sample_population(
    rng: np.random.Generator,
    n: int,
    *,
    wide: bool = False,
    guide_dog_share: float = 1.0 / 9.0,
) -> list[WalkerProfile]:
    """``n`` diverse profiles drawn with ``rng`` (a list; ValueError for a negative ``n``
    or a share outside [0, 1]).

    ``guide_dog_share`` of them (rounded; the paper's study had one guide-dog user among
    nine) use a guide dog, at places drawn at random; the rest use a long cane.
    ``wide=True`` draws the wide stress-test population (see :func:`sample_profile`).
    """
    if n < 0:
        raise ValueError("n must be non-negative")
    if not 0.0 <= guide_dog_share <= 1.0:
        raise ValueError("guide_dog_share must be in [0, 1]")
    n_dog = round(n * guide_dog_share)
    aids = ["guide_dog"] * n_dog + ["cane"] * (n - n_dog)
    order = rng.permutation(n) if n else np.zeros(0, dtype=int)
    return [sample_profile(rng, aid=aids[int(i)], wide=wide) for i in order]


class _Centre:
    """A stand-in generator whose every standard normal is 0 (the population's centre)."""

    def standard_normal(self, n: int) -> np.ndarray:
        return np.zeros(n)


def central_profile(aid: str = "cane") -> WalkerProfile:
    """The centre of the ``aid`` population: :func:`sample_profile` with every latent
    draw at 0 (its typical user, who is no user in particular)."""
    return sample_profile(cast("np.random.Generator", _Centre()), aid=aid)
