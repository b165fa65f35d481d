"""Calibration of the simulated walkers on the real long-cane users of WeAllWalk.

The same statistics are computed, by the same code, on two kinds of walks:

- **real**: the WeAllWalk walks of the cane users (group WC, subjects 1, 2, 3, 5, 6, 7,
  8, 9, 10): heel strikes and segments from the annotations, heading from the phone's
  rotation rate about the vertical (:func:`pingnav.data.weallwalk.heading_track`);
- **simulated**: ``n_sim_walkers`` cane users drawn by
  :func:`pingnav.walkers.profile.sample_population`, each walking the single-floor routes
  of the embedded building in :data:`SIM_ROUTES`, guided by a scripted guide that knows
  the true pose (as an ideal NavCog would): "Proceed N meters, and turn left" after each
  turn, "Turn left" when the walker is ``turn_lead_m`` + ``turn_lead_s`` x its speed
  before the corner, the heading-reached vibration when the heading is within
  ``vibration_tolerance_deg`` of the corridor's, and a corrective turn when the walker
  heads more than 60 deg off the route, or is more than 1.5 m off it heading 30 deg away
  from a point 4 m ahead on it, for 2.5 s. Turn segments are the rotation +-1.5 s
  (:attr:`CalibrationConfig.turn_pad_s`); straight segments lie between them.

Per person (real subject or simulated walker), statistics (:data:`STATISTICS`): rates
pool all the person's walks; per-segment statistics take the person's median over
segments (robust to the few annotated segments holding several corrections). The
comparison reports, per statistic, the mean and SD over persons and their number.

Outputs in ``out_dir`` (each written atomically): ``metrics.json`` (keys in
:data:`METRICS_KEYS`), ``calibration.md`` (the table), ``calibration.png`` (box plots,
real against simulated, per statistic) and ``config.json`` (the resolved configuration).

Run: ``python -m pingnav.experiments.calibration --out out/calibration``.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.building.default import default_building
from pingnav.building.model import FloorPlan
from pingnav.building.route import Route, plan_route, wrap_angle
from pingnav.data.weallwalk import (
    BLIND_GROUP,
    heading_track,
    list_walks,
    read_annotation,
    read_sensors,
)
from pingnav.errors import PingnavError, check_field
from pingnav.fsio import write_json_atomic, write_text_atomic, write_with
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.walkers.profile import ASSUMED_CANE_STEP_M, WalkerProfile, sample_population
from pingnav.walkers.walker import EventKind, Walker, shared_rasters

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
    out_dir: str
    """Where the outputs go."""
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


@dataclass
class WalkRecord:
    """What the statistics need of one walk, real or simulated."""

    person: str
    t_start_s: float
    t_end_s: float
    step_times_s: np.ndarray
    """Heel-strike times [s], sorted."""
    step_distance_m: np.ndarray | None
    """Distance walked at each heel strike [m] (simulated walks), or None (real)."""
    heading_t_s: np.ndarray
    heading_rad: np.ndarray
    """Unwrapped heading [rad] at ``heading_t_s``."""
    straight_windows: list[tuple[float, float]] = field(default_factory=list)
    turn_windows: list[tuple[float, float, float]] = field(default_factory=list)
    """(start_s, end_s, angle_deg) of each turn segment."""
    corrections: int = 0
    """Corrective turns the scripted guide gave (simulated walks)."""
    external_windows: list[tuple[float, float]] = field(default_factory=list)
    """(start_s, end_s) of annotated events with a cause outside the walker (real walks,
    :data:`EXTERNAL_CAUSE`)."""


# ---------------------------------------------------------------------- statistics


def _smooth(h: np.ndarray, t: np.ndarray, window_s: float) -> np.ndarray:
    if len(t) < 2:
        return h.copy()
    dt = float(np.median(np.diff(t)))
    k = max(1, round(window_s / dt))
    if k <= 1 or len(h) < k:
        return h.copy()
    pad = np.pad(h, (k // 2, k - 1 - k // 2), mode="edge")
    return np.convolve(pad, np.ones(k) / k, mode="valid")


def _rise_time(t: np.ndarray, h: np.ndarray) -> float | None:
    """Time for ``h`` to go from 10 % to 90 % of its change over the window."""
    if len(h) < 3:
        return None
    rel = h - h[0]
    total = rel[-1]
    if abs(total) < math.radians(20.0):
        return None
    frac = rel / total
    i10 = int(np.argmax(frac >= 0.1))
    i90 = int(np.argmax(frac >= 0.9))
    if i90 <= i10:
        return None
    return float(t[i90] - t[i10])


def person_statistics(walks: Sequence[WalkRecord], cfg: CalibrationConfig) -> dict[str, float]:
    """The :data:`STATISTICS` of one person's walks (NaN where there is nothing to measure)."""
    short_sum = 0.0
    short_n = 0
    short_dist = 0.0
    gap_n = 0
    gap_sum = 0.0
    total_s = 0.0
    turn_durations: list[float] = []
    drifts: list[float] = []
    sds: list[float] = []
    lo, hi = cfg.right_angle_range_deg
    for w in walks:
        st = w.step_times_s
        total_s += w.t_end_s - w.t_start_s
        if len(st) >= 2:
            gaps = np.diff(st)
            short = gaps < cfg.stop_gap_s
            short_sum += float(gaps[short].sum())
            short_n += int(short.sum())
            if w.step_distance_m is not None:
                short_dist += float(np.diff(w.step_distance_m)[short].sum())
            else:
                short_dist += cfg.step_length_m * int(short.sum())
            gap_n += int((~short).sum())
            gap_sum += float(gaps[~short].sum())
        hs = _smooth(w.heading_rad, w.heading_t_s, cfg.smooth_s)
        t = w.heading_t_s
        for a, b, deg in w.turn_windows:
            if not lo <= abs(deg) <= hi:
                continue
            i, j = np.searchsorted(t, [a, b])
            rt = _rise_time(t[i:j], hs[i:j])
            if rt is not None:
                turn_durations.append(rt)
        for a, b in w.straight_windows:
            a2, b2 = a + cfg.straight_trim_s, b - cfg.straight_trim_s
            if b2 - a2 < cfg.min_straight_s:
                continue
            i, j = np.searchsorted(t, [a2, b2])
            if j - i < 10:
                continue
            tt, hh = t[i:j], np.degrees(hs[i:j])
            coef = np.polyfit(tt - tt[0], hh, 1)
            drifts.append(abs(float(coef[0])))
            sds.append(float(np.std(hh - np.polyval(coef, tt - tt[0]))))
    nan = math.nan
    cadence = short_n / short_sum if short_sum > 0 else nan
    return {
        "cadence_steps_per_s": cadence,
        "speed_mps": short_dist / short_sum if short_sum > 0 else nan,
        "turn_duration_s": float(np.median(turn_durations)) if turn_durations else nan,
        "stops_per_min": gap_n / (total_s / 60.0) if total_s > 0 else nan,
        "stopped_share": gap_sum / total_s if total_s > 0 else nan,
        "heading_drift_deg_per_s": float(np.median(drifts)) if drifts else nan,
        "heading_sd_deg": float(np.median(sds)) if sds else nan,
    }


def own_stop_statistics(walks: Sequence[WalkRecord], cfg: CalibrationConfig) -> dict[str, float]:
    """Stops per minute and stopped share of one person's walks without the stops that
    overlap an externally caused annotated event; also the counts."""
    n_all = n_ext = 0
    s_all = s_ext = 0.0
    total_s = 0.0
    for w in walks:
        total_s += w.t_end_s - w.t_start_s
        st = w.step_times_s
        for k in np.nonzero(np.diff(st) >= cfg.stop_gap_s)[0]:
            a, b = float(st[k]), float(st[k + 1])
            n_all += 1
            s_all += b - a
            if any(fa <= b and fb >= a for fa, fb in w.external_windows):
                n_ext += 1
                s_ext += b - a
    minutes = total_s / 60.0
    return {
        "stops_per_min": (n_all - n_ext) / minutes if minutes > 0 else math.nan,
        "stopped_share": (s_all - s_ext) / total_s if total_s > 0 else math.nan,
        "stops": float(n_all),
        "external_stops": float(n_ext),
        "stopped_s": s_all,
        "external_stopped_s": s_ext,
    }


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
    """An ideal guide for one single-floor route: it knows the walker's true pose."""

    def __init__(self, route: Route, cfg: CalibrationConfig) -> None:
        self.route = route
        self.cfg = cfg
        self.pts = np.asarray(route.points, dtype=float)
        self.cum = np.asarray(route.cum_m, dtype=float)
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

    def _progress(self, x: float, y: float) -> float:
        best_d, best_s = math.inf, self.s_m
        for k in range(len(self.pts) - 1):
            s0, s1 = self.cum[k], self.cum[k + 1]
            if s1 < self.s_m - 3.0 or s0 > self.s_m + 6.0 or s1 <= s0:
                continue
            a, b = self.pts[k], self.pts[k + 1]
            d = b - a
            u = float(np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / float(d @ d), 0, 1))
            px, py = a[0] + u * d[0], a[1] + u * d[1]
            dist = math.hypot(x - px, y - py)
            if dist < best_d:
                best_d, best_s = dist, s0 + u * (s1 - s0)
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
        self.s_m = self._progress(pose.x, pose.y)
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


def run_calibration(
    weallwalk_root: Path, out_dir: Path, *, seed: int = 0, n_sim_walkers: int = 9
) -> dict[str, Any]:
    """Compute the statistics on the real and on simulated cane users, compare them and
    write ``metrics.json``, ``calibration.md``, ``calibration.png`` and ``config.json``
    into ``out_dir``. Returns the metrics."""
    cfg = CalibrationConfig(
        weallwalk_root=str(weallwalk_root),
        out_dir=str(out_dir),
        seed=seed,
        n_sim_walkers=n_sim_walkers,
    )
    out_dir = Path(out_dir)
    real = real_walks(Path(weallwalk_root), cfg)
    if not real:
        raise PingnavError("no cane-user walks found", file=weallwalk_root)
    real_stats = {p: person_statistics(ws, cfg) for p, ws in real.items()}
    own = {p: own_stop_statistics(ws, cfg) for p, ws in real.items()}
    own_summary: dict[str, Any] = _summary(own, ("stops_per_min", "stopped_share"))
    for key in ("stops", "external_stops", "stopped_s", "external_stopped_s"):
        own_summary[key] = round(sum(v[key] for v in own.values()), 3)

    plan = default_building()
    routes = [plan_route(plan, a, b) for a, b in cfg.sim_routes]
    for (a, b), route in zip(cfg.sim_routes, routes, strict=True):
        if route.floor_changes:
            raise ValueError(f"calibration route {a} -> {b} changes floors")
    streams = np.random.SeedSequence(seed).spawn(1 + n_sim_walkers)
    profiles = sample_population(
        np.random.default_rng(streams[0]), n_sim_walkers, guide_dog_share=0.0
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
        sim_stats[person] = person_statistics(recs, cfg)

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
        "seed": seed,
        "counts": {
            "real_subjects": len(real),
            "real_walks": sum(len(v) for v in real.values()),
            "sim_walkers": n_sim_walkers,
            "sim_walks": n_sim_walks,
            "sim_walks_cut_off": n_cut,
            "sim_corrective_turns": corrections,
        },
    }
    write_json_atomic(out_dir / "metrics.json", metrics)
    write_text_atomic(out_dir / "calibration.md", _markdown(metrics, cfg))
    write_with(out_dir / "calibration.png", lambda p: _figure(real_stats, sim_stats, p))
    write_json_atomic(out_dir / "config.json", _jsonable(asdict(cfg)))
    return metrics


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _fmt(v: float | None, nd: int = 3) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def _markdown(metrics: dict[str, Any], cfg: CalibrationConfig) -> str:
    lines = [
        "# Calibration: simulated cane walkers against WeAllWalk's cane users",
        "",
        f"Real: {metrics['counts']['real_subjects']} WeAllWalk cane users "
        f"({metrics['counts']['real_walks']} walks). Simulated: {cfg.n_sim_walkers} cane "
        f"walkers x {len(cfg.sim_routes)} routes of the embedded building (seed {cfg.seed}). "
        "Mean and SD are over persons.",
        "",
        "| statistic | unit | real mean | real SD | n | sim mean | sim SD | n |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for stat, (unit, _) in STATISTICS.items():
        r, s = metrics["real"][stat], metrics["simulated"][stat]
        lines.append(
            f"| {stat} | {unit} | {_fmt(r['mean'])} | {_fmt(r['sd'])} | {r['n']} | "
            f"{_fmt(s['mean'])} | {_fmt(s['sd'])} | {s['n']} |"
        )
    own = metrics["real_own_stops"]
    lines += [
        "",
        f"Real stops without the {own['external_stops']:.0f} of {own['stops']:.0f} that overlap "
        "an annotated external cause (experimenters' words, people passing, adjusting the "
        f"cane): {_fmt(own['stops_per_min']['mean'])} per minute (SD "
        f"{_fmt(own['stops_per_min']['sd'])}), stopped share "
        f"{_fmt(own['stopped_share']['mean'])} (SD {_fmt(own['stopped_share']['sd'])}).",
    ]
    lines += [
        "",
        "Literature figures, simulated walks only (events pooled):",
        "",
        "| figure | paper mean | paper SD | sim mean | sim SD | n |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for k, v in metrics["paper"].items():
        lines.append(
            f"| {k} | {v['paper_mean']:.2f} | {v['paper_sd']:.2f} | {_fmt(v['sim_mean'], 2)} | "
            f"{_fmt(v['sim_sd'], 2)} | {v['n']} |"
        )
    lines += ["", "## Definitions", ""]
    for stat, (unit, d) in STATISTICS.items():
        lines.append(f"- **{stat}** [{unit or '-'}]: {d}.")
    lines += [
        "",
        "## Assumptions",
        "",
        f"- Step length of real cane users: {cfg.step_length_m} m (assumed).",
        f"- Stop: a gap between heel strikes of at least {cfg.stop_gap_s} s.",
        f"- Heading smoothed over {cfg.smooth_s} s; straight segments trimmed by "
        f"{cfg.straight_trim_s} s, at least {cfg.min_straight_s} s long.",
        "",
        "## Remaining differences",
        "",
    ]
    if not metrics["discrepancies"]:
        lines.append("None larger than half the real SD.")
    for d in metrics["discrepancies"]:
        lines.append(
            f"- **{d['statistic']}**: real {d['real_mean']:.3f}, simulated "
            f"{d['sim_mean']:.3f}. {d['why']}"
        )
    return "\n".join(lines) + "\n"


def _figure(
    real: dict[str, dict[str, float]], sim: dict[str, dict[str, float]], path: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = list(STATISTICS)
    cols = 4
    rows = math.ceil(len(stats) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    rng = np.random.default_rng(0)  # jitter of the dots only
    for k, stat in enumerate(stats):
        ax = axes[k // cols][k % cols]
        data = [
            [v[stat] for v in real.values() if math.isfinite(v[stat])],
            [v[stat] for v in sim.values() if math.isfinite(v[stat])],
        ]
        ax.boxplot(data, tick_labels=["real", "sim"], widths=0.5)
        for j, d in enumerate(data):
            ax.scatter(
                np.full(len(d), j + 1.0) + rng.uniform(-0.12, 0.12, len(d)), d, s=10, alpha=0.7
            )
        unit = STATISTICS[stat][0]
        ax.set_title(stat.replace("_", " ") + (f" [{unit}]" if unit else ""), fontsize=9)
    for k in range(len(stats), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle("WeAllWalk cane users (real) vs simulated cane walkers, one dot per person")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m pingnav.experiments.calibration --out DIR [--root R] [--seed S] [--n N]``."""
    ap = argparse.ArgumentParser(description="Calibrate simulated walkers on WeAllWalk.")
    ap.add_argument("--root", type=Path, default=Path("../shared/data/weallwalk"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n", type=int, default=9, help="simulated walkers")
    args = ap.parse_args(argv)
    m = run_calibration(args.root, args.out, seed=args.seed, n_sim_walkers=args.n)
    print((args.out / "calibration.md").read_text(encoding="utf-8"))
    print(f"{len(m['discrepancies'])} discrepancies; wrote {args.out}")


if __name__ == "__main__":
    main()
