"""Calibration of the simulated walkers on the real long-cane users of WeAllWalk.

The same gait statistics (:mod:`pingnav.data.gait`) are computed on WeAllWalk's cane
users and on simulated cane users walking routes of the embedded building with a scripted
guide (:class:`ScriptedGuide`), and compared. The method, the statistics and the outputs
are in ``docs/calibration.md``; the report and figure are made by
:mod:`pingnav.report.calibration`. Run it with ``pingnav walkers calibrate`` or
:func:`run`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.building.default import default_building
from pingnav.building.model import FloorPlan
from pingnav.building.route import Route, plan_route, wrap_angle
from pingnav.data.gait import GaitConfig, WalkRecord, own_stop_statistics, person_statistics
from pingnav.data.weallwalk import (
    BLIND_GROUP,
    heading_track,
    list_walks,
    read_annotation,
    read_sensors,
)
from pingnav.errors import PingnavError, check_field
from pingnav.experiments.contract import Progress
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic, write_with
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.planning.base import RouteTracker
from pingnav.report.calibration import calibration_report, plot_calibration
from pingnav.walkers.profile import ASSUMED_CANE_STEP_M, WalkerProfile, sample_population
from pingnav.walkers.walker import EventKind, Walker, shared_rasters

__all__ = [
    "CANE_SUBJECTS",
    "METRICS_KEYS",
    "PAPER_FIGURES",
    "SIM_ROUTES",
    "STATISTICS",
    "CalibrationConfig",
    "ScriptedGuide",
    "over_rotation_probe",
    "real_walks",
    "run",
    "run_calibration",
    "simulate_walk",
]

CANE_SUBJECTS: tuple[int, ...] = (1, 2, 3, 5, 6, 7, 8, 9, 10)
"""WeAllWalk's long-cane users."""

SIM_ROUTES: tuple[tuple[str, str], ...] = (
    ("B1-lockers", "B1-mail"),
    ("F3-office", "F3-n-end"),
    ("F1-cafe", "F1-s-end"),
    ("F1-entrance", "F1-info"),
)
"""Single-floor routes of the embedded building the simulated walkers walk (117, 128, 91
and 93 m; 4, 5, 1 and 2 turns: right angles, and diagonal ones on the third floor and
across the first floor's atrium)."""

STATISTICS: dict[str, tuple[str, str]] = {
    "cadence_steps_per_s": (
        "steps/s",
        "heel strikes per second of walking: intervals between consecutive heel strikes "
        "shorter than the stop gap, pooled over the person's walks",
    ),
    "speed_mps": (
        "m/s",
        "distance per second over the same intervals: real walks assume every step is "
        "step_length_m long (no positions are measured); simulated walks use the true "
        "distance walked",
    ),
    "turn_duration_s": (
        "s",
        "per right-angle turn segment (60-120 deg), the time the heading (smoothed over "
        "smooth_s) takes from 10 % to 90 % of its change across the segment; median per person",
    ),
    "stops_per_min": (
        "1/min",
        "gaps between consecutive heel strikes of at least stop_gap_s, per minute of walk "
        "(first segment's start to last segment's end)",
    ),
    "stopped_share": (
        "",
        "share of the walk's time spent in those gaps",
    ),
    "heading_drift_deg_per_s": (
        "deg/s",
        "per straight segment (trimmed by straight_trim_s at both ends, at least "
        "min_straight_s long), the absolute least-squares slope of the smoothed heading; "
        "median per person",
    ),
    "heading_sd_deg": (
        "deg",
        "per straight segment, the SD of the smoothed heading about that line (veering "
        "and its corrections); median per person",
    ),
}
"""Each compared statistic: its unit and how it is computed."""

PAPER_FIGURES: dict[str, tuple[float, float, str]] = {
    "reaction_s": (
        1.37,
        1.08,
        "turn instruction onset -> turn onset [s] (PING paper), guided walks",
    ),
    "turn_task_s": (
        3.54,
        1.17,
        "turn instruction onset -> end of rotation [s] (PING paper), guided walks with "
        "the heading-reached vibration",
    ),
    "over_rotation_right_deg": (
        13.4,
        3.7,
        "over-rotation of right-angle turns [deg] (Ahmetovic et al.), turns judged alone",
    ),
    "over_rotation_slight_deg": (
        17.4,
        4.0,
        "over-rotation of slight and diagonal turns [deg] (Ahmetovic et al.), judged alone",
    ),
}
"""Figures of the literature checked on simulated walks only (WeAllWalk has no
instruction times): (mean, SD, description). SDs of the paper are over events for the
PING figures and over users for Ahmetovic's; the simulated SDs are over events."""

_TURN_TYPE_NAMES = frozenset({"turn", "diagonal_turn", "slight_turn"})

METRICS_KEYS: dict[str, str] = {
    "real": "per statistic: mean, sd (over persons, ddof=1), n (persons), per_person "
    "{subject id: value}",
    "real_own_stops": "stops_per_min and stopped_share of the real walks without the stops "
    "overlapping an externally caused annotation (EXTERNAL_CAUSE), as in real; and the "
    "totals: stops, external_stops, stopped_s, external_stopped_s",
    "simulated": "per statistic: mean, sd, n (simulated walkers), per_person {walker: value}",
    "statistics": "per statistic: unit and definition",
    "paper": "per literature figure: paper mean and sd, simulated mean and sd pooled over "
    "events, n events",
    "assumptions": "values assumed where the data say nothing (step length, thresholds)",
    "discrepancies": "statistics whose simulated mean is off the real mean by more than "
    "half the real SD, each with why the remaining difference is right",
    "seed": "the root seed; streams: SeedSequence(seed).spawn(1 + n_sim_walkers): the first "
    "draws the population, walker i's walks use stream 1 + i, one child per route and a "
    "last one for its over-rotation probe",
    "counts": "walks and segments used",
}
"""The documented keys of ``metrics.json``."""

EXTERNAL_CAUSE = re.compile(
    r"advis|instruct|told|warn|verbal|talk|\bus\b|researcher|experimenter|person|people|"
    r"pedestrian|\bask|adjust|listen|point out|\blet\b",
    re.IGNORECASE,
)
"""Annotated WeAllWalk features whose description matches this name a cause outside the
walker (experimenters' words, people passing, adjusting the cane): a real stop that
overlaps one is counted apart in ``real_own_stops``."""

_DISCREPANCY_REASONS: dict[str, str] = {
    "heading_sd_deg": "The phone rides in the left trouser pocket: after smoothing over one "
    "stride the thigh's swing still leaves a few degrees of yaw oscillation in the real "
    "heading, which the simulated body heading does not have; the simulated veering is not "
    "widened to match a sensor artefact.",
    "heading_drift_deg_per_s": "Real straight segments include side steps around people and "
    "obstacles the experimenters warned of, which the embedded building does not have.",
    "stops_per_min": "Some real stops have causes outside the walker (annotated: "
    "experimenters' verbal commands, people passing, adjusting the cane): without the stops "
    "that overlap such an annotation the real rate is {own_stops:.3f} per minute "
    "(real_own_stops), which the simulated walkers, who meet none of these, should match.",
    "stopped_share": "As for stops per minute: without the externally caused stops the real "
    "share is {own_share:.3f} (real_own_stops).",
    "turn_duration_s": "Real turn segments are drawn by annotators around the corner and "
    "also hold the walker's search for the opening and re-alignments after it; the "
    "simulated ones hold the rotation +-1.5 s, and the simulated rotation is kept to the "
    "paper's whole-turn time of 3.54 s.",
    "cadence_steps_per_s": "Cadence differs between users by 0.17 steps/s; with nine "
    "simulated walkers the sample mean moves by about 0.05 from seed to seed.",
    "speed_mps": "The real speed assumes every step is 0.6 m long, the short steps of slow "
    "walking in turns too; the simulated speed is true distance, whose steps shorten when "
    "walking slowly.",
}


@dataclass(frozen=True)
class CalibrationConfig:
    """The resolved settings of one calibration run (saved as ``config.json``)."""

    weallwalk_root: str
    """The WeAllWalk folder (with ``xml/`` and ``sensor/``)."""
    out_dir: str = ""
    """Where the outputs go (:func:`run` sets it to its ``out_dir``)."""
    seed: int = 0
    """Root seed of every random stream."""
    n_sim_walkers: int = 9
    """Simulated cane users (WeAllWalk has 9)."""
    subjects: tuple[int, ...] = CANE_SUBJECTS
    """Real subjects used (group WC)."""
    step_length_m: float = ASSUMED_CANE_STEP_M
    """Assumed step length of the real cane users [m] (their positions are not measured)."""
    stop_gap_s: float = 1.5
    """A gap between heel strikes at least this long is a stop [s]."""
    smooth_s: float = 1.2
    """Heading smoothing window [s] (about one stride: removes the pocket's gait sway)."""
    straight_trim_s: float = 1.0
    """Trimmed off both ends of a straight segment [s]."""
    min_straight_s: float = 4.0
    """Shortest (trimmed) straight segment used [s]."""
    right_angle_range_deg: tuple[float, float] = (60.0, 120.0)
    """Turn segments whose annotated (or instructed) angle is in this range give turn
    durations [deg]."""
    turn_pad_s: float = 1.5
    """A simulated turn segment is its rotation extended by this at both ends [s]."""
    sim_dt_s: float = 0.04
    """Simulation step [s] (25 Hz, the rate of the WeAllWalk sensor logs)."""
    sim_routes: tuple[tuple[str, str], ...] = SIM_ROUTES
    """Routes (start, goal node) of the embedded building walked by each simulated walker."""
    turn_lead_m: float = 1.0
    """The scripted guide says "Turn ..." this far plus ``turn_lead_s`` of walking before
    the corner [m] (WeAllWalk's walkers knew their routes: they turned at the corner)."""
    turn_lead_s: float = 1.4
    """... plus this many seconds at the walker's current speed [s] (a mean reaction)."""
    vibration_tolerance_deg: float = 20.0
    """It vibrates "heading reached" when the heading is this close to the corridor's
    [deg] (NavCog3's ADJUST_HEADING_MARGIN)."""
    max_walk_s: float = 400.0
    """A simulated walk is cut off after this long [s]."""
    probe_turns: int = 8
    """Right-angle and slight turns each simulated walker makes, without feedback, in the
    over-rotation probe (:func:`over_rotation_probe`)."""

    def __post_init__(self) -> None:
        check_field(
            2 <= self.n_sim_walkers <= 1000, "n_sim_walkers (--n)", self.n_sim_walkers,
            "in [2, 1000] (an SD needs two persons)",
        )  # fmt: skip
        check_field(self.seed >= 0, "seed (--seed)", self.seed, "a non-negative integer")
        check_field(self.sim_dt_s > 0, "sim_dt_s", self.sim_dt_s, "positive")

    @property
    def gait(self) -> GaitConfig:
        """The thresholds of the gait statistics."""
        return GaitConfig(
            step_length_m=self.step_length_m,
            stop_gap_s=self.stop_gap_s,
            smooth_s=self.smooth_s,
            straight_trim_s=self.straight_trim_s,
            min_straight_s=self.min_straight_s,
            right_angle_range_deg=self.right_angle_range_deg,
        )


# ---------------------------------------------------------------------- statistics


def _summary(
    per_person: dict[str, dict[str, float]], stats: Sequence[str] = tuple(STATISTICS)
) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for stat in stats:
        vals = {p: v[stat] for p, v in per_person.items() if math.isfinite(v[stat])}
        arr = np.array(list(vals.values()), dtype=float)
        out[stat] = {
            "mean": float(arr.mean()) if len(arr) else None,
            "sd": float(arr.std(ddof=1)) if len(arr) > 1 else None,
            "n": len(arr),
            "per_person": {p: round(v, 6) for p, v in vals.items()},
        }
    return out


# ---------------------------------------------------------------------- real walks


def real_walks(root: Path, cfg: CalibrationConfig) -> dict[str, list[WalkRecord]]:
    """The cane users' walks as :class:`WalkRecord`, per subject id."""
    out: dict[str, list[WalkRecord]] = {}
    for ref in list_walks(root):
        if ref.group != BLIND_GROUP or ref.subject not in cfg.subjects:
            continue
        if ref.sensor_path is None:
            raise PingnavError("the sensor log of this walk is absent", file=ref.xml_path)
        ann = read_annotation(ref.xml_path)
        t, h = heading_track(read_sensors(ref.sensor_path))
        rec = WalkRecord(
            person=str(ref.subject),
            t_start_s=ann.start_s,
            t_end_s=ann.end_s,
            step_times_s=ann.step_times(),
            step_distance_m=None,
            heading_t_s=t,
            heading_rad=h,
            straight_windows=[(s.start_s, s.end_s) for s in ann.straights],
            turn_windows=[(s.start_s, s.end_s, float(s.turn_deg or 0.0)) for s in ann.turns],
            external_windows=[
                (f.start_s, f.end_s) for f in ann.features if EXTERNAL_CAUSE.search(f.description)
            ],
        )
        out.setdefault(str(ref.subject), []).append(rec)
    return out


# ---------------------------------------------------------------------- simulated walks


class ScriptedGuide:
    """An ideal guide for one single-floor route: it knows the walker's true pose.

    Its progress along the route is the walker's projection onto the route's legs near
    the progress so far (:meth:`pingnav.planning.base.RouteTracker.locate_on_leg`), and
    it never goes back.
    """

    def __init__(self, route: Route, cfg: CalibrationConfig) -> None:
        self.route = route
        self.cfg = cfg
        self.tracker = RouteTracker(route)
        self.turns = list(route.turns)
        self.next_turn = 0
        self.s_m = 0.0
        self.state = "start"
        self.target_h = 0.0
        self.vib_sent = False
        self.issued_t = 0.0
        self.event_index = 0
        self.off_since: float | None = None
        self.off_route_m = 0.0
        self.done = False
        self.n_corrections = 0

    def _progress(self, pose: Pose) -> float:
        """Progress along the route [m]: the walker's projection onto the nearest of the
        route's legs from 3 m behind the progress so far to 6 m ahead of it, never going
        back; sets ``off_route_m``, the distance to that leg [m]."""
        best_d, best_s = math.inf, self.s_m
        for leg in self.tracker.legs:
            if leg.end_m < self.s_m - 3.0 or leg.start_m > self.s_m + 6.0:
                continue
            s_m, offset_m = self.tracker.locate_on_leg(pose.x, pose.y, leg.index)
            if abs(offset_m) < best_d:
                best_d, best_s = abs(offset_m), s_m
        self.off_route_m = best_d
        return max(self.s_m, best_s)

    def _forward(self) -> Instruction:
        if self.next_turn < len(self.turns):
            tn = self.turns[self.next_turn]
            ahead = max(tn.at_m - self.s_m, 1.0)
            return Instruction(
                InstructionType.FORWARD,
                Direction.AHEAD,
                ahead,
                then=Instruction.turn(tn.angle_deg, style="ping"),
            )
        return Instruction(
            InstructionType.FORWARD, Direction.AHEAD, max(self.route.length_m - self.s_m, 1.0)
        )

    def instructions(self, walker: Walker) -> list[Instruction]:
        """What to say at this step (before it is simulated)."""
        pose = walker.pose
        t = walker.t_s
        self.s_m = self._progress(pose)
        out: list[Instruction] = []
        if self.s_m >= self.route.length_m - 1.0:
            self.done = True
            return out
        if self.state == "start":
            out.append(self._forward())
            self.state = "walk"
            return out
        if self.state == "walk":
            if self.next_turn < len(self.turns):
                tn = self.turns[self.next_turn]
                lead = self.cfg.turn_lead_m + self.cfg.turn_lead_s * walker.speed_mps
                if self.s_m >= tn.at_m - lead:
                    out.append(Instruction.turn(tn.angle_deg, style="ping"))
                    self.target_h = self.route.heading_at(tn.at_m + 0.5)
                    self._begin_turn(walker, t, correction=False)
                    return out
            # a walker heading well off the route (or off it and not coming back) gets a
            # corrective turn toward a point 4 m ahead on the route
            ax, ay, _, _ = self.route.pose_at(self.s_m + 4.0)
            want = math.atan2(ay - pose.y, ax - pose.x)
            off = wrap_angle(want - pose.heading_rad)
            wrong_way = abs(wrap_angle(self.route.heading_at(self.s_m) - pose.heading_rad))
            astray = self.off_route_m > 1.5 and abs(off) > math.radians(30.0)
            if walker.turning or not (astray or wrong_way > math.radians(60.0)):
                self.off_since = None
            elif self.off_since is None:
                self.off_since = t
            elif t - self.off_since >= 2.5:
                out.append(Instruction.turn(math.degrees(off), style="ping"))
                self.target_h = want
                self.n_corrections += 1
                self._begin_turn(walker, t, correction=True)
            return out
        if self.state in ("turn", "correct"):
            finished = False
            for ev in walker.events[self.event_index :]:
                if ev.kind is EventKind.TURN_END and ev.info.get("cause") != "replaced":
                    finished = True
                if ev.kind is EventKind.IGNORED and ev.info.get("type") in (
                    "turn",
                    "diagonal_turn",
                    "slight_turn",
                ):
                    finished = not walker.turning
            self.event_index = len(walker.events)
            if walker.turning and not self.vib_sent:
                err = abs(wrap_angle(self.target_h - pose.heading_rad))
                if err <= math.radians(self.cfg.vibration_tolerance_deg):
                    out.append(Instruction(InstructionType.VIBRATE_HEADING_REACHED))
                    self.vib_sent = True
            if finished or t - self.issued_t > 15.0:
                if self.state == "turn":
                    self.next_turn += 1
                self.state = "walk"
                self.off_since = None
                out.append(self._forward())
        return out

    def _begin_turn(self, walker: Walker, t: float, *, correction: bool) -> None:
        self.state = "correct" if correction else "turn"
        self.vib_sent = False
        self.issued_t = t
        self.event_index = len(walker.events)


def simulate_walk(
    plan: FloorPlan,
    profile: WalkerProfile,
    route: Route,
    rng: np.random.Generator,
    cfg: CalibrationConfig,
    person: str,
) -> tuple[WalkRecord, Walker]:
    """One guided walk of ``route``; the record and the walker (for its events)."""
    x, y, floor, h = route.pose_at(0.0)
    walker = Walker(plan, profile, Pose(x, y, h, floor), rng, rasters=shared_rasters(plan))
    guide = ScriptedGuide(route, cfg)
    dt = cfg.sim_dt_s
    n_max = int(cfg.max_walk_s / dt)
    ts = np.empty(n_max + 1)
    hs = np.empty(n_max + 1)
    ts[0], hs[0] = walker.t_s, h
    unwrapped = h
    last = h
    steps_t: list[float] = []
    steps_d: list[float] = []
    n = 0
    for n in range(1, n_max + 1):
        ins = guide.instructions(walker)
        if guide.done:
            n -= 1
            break
        before = walker.step_count
        pose = walker.step(dt, ins or None)
        if walker.step_count != before:
            steps_t.append(walker.t_s)
            steps_d.append(walker.distance_m)
        unwrapped += wrap_angle(pose.heading_rad - last)
        last = pose.heading_rad
        ts[n], hs[n] = walker.t_s, unwrapped
    ts, hs = ts[: n + 1], hs[: n + 1]
    t_end = float(ts[-1])
    turns: list[tuple[float, float, float]] = []
    onset: tuple[float, float] | None = None
    for ev in walker.events:
        if ev.kind is EventKind.TURN_ONSET:
            onset = (ev.t_s, float(ev.info["amount_deg"]))
        elif ev.kind is EventKind.TURN_END and onset is not None:
            pad = cfg.turn_pad_s
            turns.append((onset[0] - pad, ev.t_s + pad, onset[1]))
            onset = None
    straights: list[tuple[float, float]] = []
    prev = 0.0
    for a, b, _ in turns:
        if a > prev:
            straights.append((prev, a))
        prev = max(prev, b)
    if t_end > prev:
        straights.append((prev, t_end))
    rec = WalkRecord(
        person=person,
        t_start_s=0.0,
        t_end_s=t_end,
        step_times_s=np.asarray(steps_t, dtype=float),
        step_distance_m=np.asarray(steps_d, dtype=float),
        heading_t_s=ts,
        heading_rad=hs,
        straight_windows=straights,
        turn_windows=turns,
        corrections=guide.n_corrections,
    )
    return rec, walker


def _turn_event_stats(walker: Walker) -> dict[str, list[float]]:
    """Reaction and whole-turn times of a guided walk, from the walker's events."""
    out: dict[str, list[float]] = {"reaction_s": [], "turn_task_s": []}
    heard: float | None = None
    onset: float | None = None
    for ev in walker.events:
        if ev.kind is EventKind.HEARD and ev.info["type"] in _TURN_TYPE_NAMES:
            heard, onset = ev.t_s, None
        elif ev.kind is EventKind.TURN_ONSET and heard is not None:
            if ev.info["self_initiated"]:
                heard = None
                continue
            onset = ev.t_s
            out["reaction_s"].append(onset - heard)
        elif ev.kind is EventKind.TURN_END and heard is not None and onset is not None:
            if ev.info["cause"] != "replaced":
                out["turn_task_s"].append(ev.t_s - heard)
            heard = onset = None
    return out


def over_rotation_probe(
    plan: FloorPlan, profile: WalkerProfile, rng: np.random.Generator, n_turns: int
) -> dict[str, list[float]]:
    """Over-rotation [deg] of turns judged by the walker alone (no heading feedback, as in
    Ahmetovic et al.'s measurements): ``n_turns`` right-angle and ``n_turns`` slight or
    diagonal turns in the first floor's atrium. Turns in which the walker waited for a
    vibration that never came (cause "limit") are left out."""
    out: dict[str, list[float]] = {"over_rotation_right_deg": [], "over_rotation_slight_deg": []}
    amounts = [90.0] * n_turns + [float(a) for a in rng.choice([30.0, 45.0], n_turns)]
    order = rng.permutation(len(amounts))
    walker = Walker(plan, profile, Pose(36.0, 0.0, float(rng.uniform(-math.pi, math.pi)), 1), rng)
    dt = 0.1
    for k in order:
        amount = amounts[int(k)]
        side = Direction.LEFT if rng.random() < 0.5 else Direction.RIGHT
        kind = InstructionType.TURN if amount > 60.0 else InstructionType.SLIGHT_TURN
        n_before = len(walker.events)
        walker.step(dt, Instruction(kind, side, amount))
        for _ in range(int(20.0 / dt)):
            if any(e.kind is EventKind.TURN_END for e in walker.events[n_before:]):
                break
            walker.step(dt)
        for _ in range(int(2.0 / dt)):
            walker.step(dt)
        ends = [e for e in walker.events[n_before:] if e.kind is EventKind.TURN_END]
        if ends and ends[0].info["cause"] == "own":
            over = abs(float(ends[0].info["rotated_deg"])) - amount
            key = "over_rotation_slight_deg" if amount <= 60.0 else "over_rotation_right_deg"
            out[key].append(over)
    return out


# ---------------------------------------------------------------------- the run


def run(
    config: CalibrationConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Compute the statistics on the real and on simulated cane users, compare them and
    write ``metrics.json``, ``report.md`` (also as ``calibration.md``),
    ``calibration.png`` and ``config.json`` (``config`` with ``out_dir`` set to
    ``out_dir``) into ``out_dir``; ``progress`` is told after each simulated walker. The
    walkers run in this process: ``runner`` is ignored. Returns the metrics."""
    cfg = replace(config, out_dir=str(out_dir))
    out_dir = Path(out_dir)
    root = Path(cfg.weallwalk_root)
    real = real_walks(root, cfg)
    if not real:
        raise PingnavError("no cane-user walks found", file=root)
    real_stats = {p: person_statistics(ws, cfg.gait) for p, ws in real.items()}
    own = {p: own_stop_statistics(ws, cfg.gait) for p, ws in real.items()}
    own_summary: dict[str, Any] = _summary(own, ("stops_per_min", "stopped_share"))
    for key in ("stops", "external_stops", "stopped_s", "external_stopped_s"):
        own_summary[key] = round(sum(v[key] for v in own.values()), 3)
    if progress:
        progress("calibration", 0, cfg.n_sim_walkers)

    plan = default_building()
    routes = [plan_route(plan, a, b) for a, b in cfg.sim_routes]
    for (a, b), route in zip(cfg.sim_routes, routes, strict=True):
        if route.floor_changes:
            raise ValueError(f"calibration route {a} -> {b} changes floors")
    streams = np.random.SeedSequence(cfg.seed).spawn(1 + cfg.n_sim_walkers)
    profiles = sample_population(
        np.random.default_rng(streams[0]), cfg.n_sim_walkers, guide_dog_share=0.0
    )
    sim_stats: dict[str, dict[str, float]] = {}
    events: dict[str, list[float]] = {k: [] for k in PAPER_FIGURES}
    n_sim_walks = 0
    n_cut = 0
    corrections = 0
    for i, prof in enumerate(profiles):
        person = f"sim{i + 1}"
        recs = []
        children = streams[1 + i].spawn(len(routes) + 1)
        for k, v in over_rotation_probe(
            plan, prof, np.random.default_rng(children[-1]), cfg.probe_turns
        ).items():
            events[k].extend(v)
        for route, child in zip(routes, children[:-1], strict=True):
            rec, walker = simulate_walk(
                plan, prof, route, np.random.default_rng(child), cfg, person
            )
            recs.append(rec)
            n_sim_walks += 1
            n_cut += int(rec.t_end_s >= cfg.max_walk_s - cfg.sim_dt_s)
            corrections += rec.corrections
            for k, v in _turn_event_stats(walker).items():
                events[k].extend(v)
        sim_stats[person] = person_statistics(recs, cfg.gait)
        if progress:
            progress("calibration", i + 1, cfg.n_sim_walkers)

    real_summary = _summary(real_stats)
    sim_summary = _summary(sim_stats)
    paper = {
        k: {
            "description": desc,
            "paper_mean": m,
            "paper_sd": s,
            "sim_mean": float(np.mean(events[k])) if events[k] else None,
            "sim_sd": float(np.std(events[k], ddof=1)) if len(events[k]) > 1 else None,
            "n": len(events[k]),
        }
        for k, (m, s, desc) in PAPER_FIGURES.items()
    }
    discrepancies = []
    for stat in STATISTICS:
        r, s = real_summary[stat], sim_summary[stat]
        if r["mean"] is None or s["mean"] is None or r["sd"] is None:
            continue
        if abs(s["mean"] - r["mean"]) > 0.5 * r["sd"]:
            discrepancies.append(
                {
                    "statistic": stat,
                    "real_mean": r["mean"],
                    "sim_mean": s["mean"],
                    "real_sd": r["sd"],
                    "why": _DISCREPANCY_REASONS.get(stat, "").format(
                        own_stops=own_summary["stops_per_min"]["mean"],
                        own_share=own_summary["stopped_share"]["mean"],
                    ),
                }
            )
    metrics: dict[str, Any] = {
        "keys": METRICS_KEYS,
        "statistics": {k: {"unit": u, "definition": d} for k, (u, d) in STATISTICS.items()},
        "real": real_summary,
        "real_own_stops": own_summary,
        "simulated": sim_summary,
        "paper": paper,
        "assumptions": {
            "step_length_m": cfg.step_length_m,
            "step_length_note": "real speeds are cadence x this assumed step length of "
            "long-cane users (sighted adults ~0.7 m); WeAllWalk measures no positions",
            "stop_gap_s": cfg.stop_gap_s,
            "smooth_s": cfg.smooth_s,
            "heading": "real: phone rotation rate about the vertical, integrated; "
            "simulated: the walker's true heading",
            "sim_population": "sample_population(..., guide_dog_share=0): long-cane users",
            "sim_routes": [list(r) for r in cfg.sim_routes],
        },
        "discrepancies": discrepancies,
        "seed": cfg.seed,
        "counts": {
            "real_subjects": len(real),
            "real_walks": sum(len(v) for v in real.values()),
            "sim_walkers": cfg.n_sim_walkers,
            "sim_walks": n_sim_walks,
            "sim_walks_cut_off": n_cut,
            "sim_corrective_turns": corrections,
        },
    }
    config_plain = plain(cfg)
    report = calibration_report(metrics, config_plain)
    write_text_atomic(out_dir / "report.md", report)
    write_text_atomic(out_dir / "calibration.md", report)
    write_with(
        out_dir / "calibration.png", lambda p: plot_calibration(metrics, real_stats, sim_stats, p)
    )
    write_json_atomic(out_dir / "config.json", config_plain)
    write_json_atomic(out_dir / "metrics.json", metrics)
    return metrics


def run_calibration(
    weallwalk_root: Path, out_dir: Path, *, seed: int = 0, n_sim_walkers: int = 9
) -> dict[str, Any]:
    """:func:`run` with the default :class:`CalibrationConfig` but for the WeAllWalk
    folder, the seed and the number of simulated walkers. Returns the metrics."""
    cfg = CalibrationConfig(
        weallwalk_root=str(weallwalk_root),
        out_dir=str(out_dir),
        seed=seed,
        n_sim_walkers=n_sim_walkers,
    )
    return run(cfg, Path(out_dir))
