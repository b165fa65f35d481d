"""The paper's formative analysis of how users differ (PING, appendix "Dataset Analysis").

Runs on any pingnav dataset (the simulated cohort, WeAllWalk, an imported one). Per user
and instruction type it measures the reaction to each instruction, decomposes every turn
instruction into the paper's sub-events, and tests whether users differ (the participant
as the factor).

Instruction types (:data:`INSTRUCTION_CLASSES`): turn instructions are split into
``large_turn`` (``turn`` with an amount >= 60 deg, or none) and ``small_turn``
(``slight_turn``, ``diagonal_turn``, and a ``turn`` under 60 deg); then ``approaching``,
``forward``, ``obstacle``, ``landmark``, ``information`` and ``poi_distance`` where
present. Vibrations and silence are not instructions here (the heading-reached vibration
is the sub-event I_H). The timing measures also pool both turn classes as ``all_turns``.

Window measures, per instruction (I_S = its onset; positions and headings of the pose
used):

- ``speed_after_onset_mps``: mean speed over ``[I_S, I_S + window_s]`` [m/s] (path length
  over the window, positions linear between samples, / window_s);
- ``speed_change_mps``: that minus the mean speed over ``[I_S - 3 s, I_S - 2 s]``
  (:data:`BEFORE_WINDOW_S`) [m/s] (the paper's caption divides an end-minus-start speed
  by the window instead; a difference of means is less noisy);
- ``angular_speed_dps``: mean absolute heading rate over the window [deg/s] (total absolute
  change of the heading over the window / window_s), the heading smoothed as for the
  sub-events: a hand-held phone's heading sways +-15 deg with every stride (WeAllWalk),
  which would otherwise dominate the measure (about 50 deg/s of sway against 15 deg/s for
  a right-angle turn in 6 s).

An observation is dropped (counted in ``n_observations``) when its window is not wholly
inside the walk, holds a gap over 1 s, a sample without the pose, or a floor change
(elevator rides are not walking).

Turn sub-events (the paper's figure of an instructed turn; :func:`detect_turn_subevents`,
every threshold a field of :class:`SubeventConfig`):

- I_S instruction start (onset), I_E instruction end (``end_s``);
- the heading is unwrapped, smoothed (Gaussian, SD ``smooth_sigma_s`` = 0.5 s, which
  removes the stride sway) and differentiated;
- T_S turn onset: the first sample at or after I_S (and before the next turn instruction,
  at most ``max_search_s`` = 12 s after I_S) from which the rate in the instructed
  direction stays over ``rate_threshold_dps`` (15 deg/s) for ``sustain_s`` (0.3 s), and
  whose rotation reaches ``min_turn_deg`` (15 deg; smaller wobbles are passed over). It is
  refined (``refine``) to the knee of a continuous two-segment line fitted by least squares
  to the unsmoothed heading around it (searched within one sample + 2 SD of the
  smoothing), which removes the bias of a threshold (a slow turn crosses 15 deg/s later
  than a fast one) and of the smoothing: on a piecewise-linear heading it is exact;
- T_E end of re-orientation: the rotation settles where the absolute rate stays under the
  threshold for ``settle_s`` (1 s); the final heading is the mean heading over that
  second; a settling at which the walker has not turned ``min_turn_deg`` the instructed
  way (it turned back, e.g. off a wall) is passed over for the next one, within
  ``max_turn_s`` (15 s) of T_S. T_E is the start of the run of samples up to the settling
  with the rate under the threshold and the heading within ``heading_tolerance_deg``
  (20 deg) of the final heading (a pause part-way through a turn does not end it),
  refined to a knee as T_S is;
- I_H heading feedback: the onset of the first ``vibrate_heading_reached`` event at or
  after I_S and before the next turn instruction (undefined when the dataset has no such
  events, e.g. WeAllWalk).

A turn whose sub-events cannot be found is skipped, not guessed, its reason counted:
``turning_at_onset`` (the rotation began more than half a sample before I_S),
``turned_before_onset`` (in the ``lookback_s`` = 3 s before I_S the heading already
turned the instructed way by half the instructed amount or more: the instruction came
late), ``no_turn_onset`` (no such rotation in time), ``no_end`` (it never settles turned),
``no_pose``, ``floor_change`` and ``gap`` (the track around I_S is cut short).
Checked against the simulated walker's own rotation events (18 guided walks, 123 turns):
T_S is within one sample of the walker's rotation onset for 93 % of the turns at 0.1 s
and 96 % at 0.5 s sampling; T_E is later than the walker's first rotation end where the
walker met a wall and turned again (T_E is the end of the whole re-orientation).

Timing measures per turn [s]: ``reaction_s`` = T_S - I_S, ``whole_turn_s`` = T_E - I_S,
``turn_duration_s`` = T_E - T_S, ``feedback_reaction_s`` = T_E - I_H.

Tests, per measure and instruction type, the participant as the factor: users with fewer
than 2 observations are left out (recorded in ``excluded_users``); with at least 2 users
left, Shapiro-Wilk on each group of n >= 3 (a constant group counts as not normal; groups
of 2 cannot be checked and do not decide), then one-way ANOVA when every checked group
has p > .05, else Kruskal-Wallis (the paper writes "a t-test otherwise", which does not
fit more than two groups; Kruskal-Wallis is the rank-based one-way test).

Outputs in ``out_dir`` (each written atomically):

``metrics.json`` keys:

- ``dataset``: the dataset's name; ``pose_used``: ``"true"`` or ``"est"``;
  ``pose_requested``: the ``pose`` argument;
- ``n_users``: users with at least one instruction; ``users``: their ids, in order;
- ``n_turns``: ``{"total", "found", "skipped", "skip_reasons": {reason: count},
  "by_class": {large_turn|small_turn: {"found", "skipped"}}}``;
- ``n_observations``: ``{"used", "dropped", "drop_reasons": {reason: count}}`` of the
  window measures;
- ``feedback_available``: whether the dataset has heading-reached vibrations (I_H);
  ``n_feedback``: turns with an I_H;
- ``instruction_types``: the instruction types present, in order;
- ``per_user[user][measure][instruction_type] = {"mean", "sd", "n"}`` (seconds, m/s or
  deg/s as the measure's name says; sd with ddof 1, null for n < 2; mean null for n = 0);
  timing measures under ``all_turns``, ``large_turn`` and ``small_turn``;
- ``subevents[user] = {"reaction_s": {"mean", "sd", "n"}, "whole_turn_s": ...,
  "turn_duration_s": ..., "feedback_reaction_s": ...}`` over all the user's found turns;
- ``overall``: ``{measure: {"mean", "sd", "n"}}`` of the timing measures over all found
  turns (the paper: reaction 1.37 s, SD 1.08; whole turn 3.54 s, SD 1.17; reaction to
  feedback 0.91 s, SD 0.71);
- ``tests[f"{measure}/{instruction_type}"] = {"test": "anova" | "kruskal" | null,
  "statistic_name": "F" | "H", "statistic", "df" ([k - 1, N - k] for F, [k - 1] for H),
  "p", "significant" (p < alpha), "n_per_user": {user: n}, "excluded_users": {user: n},
  "shapiro_p": {user: p | null}, "normal": bool, "summary": "F(8, 120) = 3.20, p = .003",
  "reason": why no test was run (only when test is null)}``;
- ``speed_around_turn[user] = {"t_s": [...], "speed_mps": [...], "n": [...]}``: mean
  speed [m/s] on a 0.1 s grid from -4 to +6 s about T_S over the user's found turns (null
  where no turn covers the time), n turns per time;
- ``sample_period_s``: median sample spacing of the walks [s]; ``notes``: caveats (no I_H,
  estimated poses, no instruction times in the data, ...).

``report.md``: the tests as a table, in the paper's style (``F(8, 120) = 3.20, p = .003``),
and the caveats. ``turns.csv``: one row per turn instruction (user, walk, type, class,
amount_deg, I_S, I_E, T_S, I_H, T_E [s], turned_deg, skip_reason). ``per_user_bars.png``,
``subevent_boxplots.png``, ``speed_around_turn.png``: the figures. ``config.json``: the
resolved arguments.

Run: ``python -m pingnav.experiments.formative DATASET_DIR --out DIR [--pose auto|true|est]
[--window-s 6] [--alpha 0.05]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from pingnav.data.schema import MAX_GAP_S, Dataset, Walk, load_dataset
from pingnav.errors import PingnavError
from pingnav.fsio import write_json_atomic, write_text_atomic, write_with
from pingnav.mdp.actions import InstructionType

__all__ = [
    "INSTRUCTION_CLASSES",
    "MEASURES",
    "FormativeError",
    "SubeventConfig",
    "SubeventsNotFound",
    "TurnSubevents",
    "analyze",
    "choose_and_test",
    "classify_instruction",
    "detect_turn_subevents",
    "format_p",
    "main",
    "run_formative",
    "smooth_heading",
]

INSTRUCTION_CLASSES: tuple[str, ...] = (
    "large_turn",
    "small_turn",
    "approaching",
    "forward",
    "obstacle",
    "landmark",
    "information",
    "poi_distance",
)
"""Instruction types of the analysis, in report order."""

TURN_CLASSES: tuple[str, ...] = ("all_turns", "large_turn", "small_turn")
"""Instruction types of the timing measures."""

WINDOW_MEASURES: tuple[str, ...] = (
    "speed_after_onset_mps",
    "speed_change_mps",
    "angular_speed_dps",
)
TIMING_MEASURES: tuple[str, ...] = (
    "reaction_s",
    "whole_turn_s",
    "turn_duration_s",
    "feedback_reaction_s",
)
MEASURES: tuple[str, ...] = WINDOW_MEASURES + TIMING_MEASURES
"""Every measure tested, with its unit in its name."""

BEFORE_WINDOW_S: tuple[float, float] = (3.0, 2.0)
"""The window before onset of the speed change: from 3 s to 2 s before I_S."""

PAPER_TIMING_S: dict[str, tuple[float, float]] = {
    "reaction_s": (1.37, 1.08),
    "whole_turn_s": (3.54, 1.17),
    "feedback_reaction_s": (0.91, 0.71),
}
"""The paper's figures over all its users' turns: (mean, SD) [s], for the report."""

LARGE_TURN_DEG = 60.0
"""Turn instructions of at least this amount [deg] are large turns."""

AROUND_TURN_S: tuple[float, float, float] = (-4.0, 6.0, 0.1)
"""Grid of the speed around turn onsets: from, to, step [s] relative to T_S."""

_TURN_VALUES = frozenset(
    {
        InstructionType.TURN.value,
        InstructionType.SLIGHT_TURN.value,
        InstructionType.DIAGONAL_TURN.value,
    }
)
_FEEDBACK = InstructionType.VIBRATE_HEADING_REACHED.value


class FormativeError(PingnavError):
    """The dataset cannot be analysed (no instructions, no users with enough turns, ...)."""


class SubeventsNotFound(ValueError):
    """A turn's sub-events cannot be found in the trajectory; ``reason`` is a short code."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


@dataclass(frozen=True)
class SubeventConfig:
    """How turn sub-events are detected from a heading track."""

    rate_threshold_dps: float = 15.0
    """Heading rate [deg/s] over which the walker counts as turning."""
    smooth_sigma_s: float = 0.5
    """SD of the Gaussian smoothing of the heading before differentiation [s]. It removes
    the gait sway of a hand-held phone (+-15 deg at the stride frequency, about 0.85 Hz,
    in WeAllWalk: attenuated 35-fold) while keeping turns, which last 1-3 s."""
    sustain_s: float = 0.3
    """The rate must stay over the threshold this long for a turn onset [s] (after the
    smoothing; brief wobbles are also rejected by ``min_turn_deg``)."""
    settle_s: float = 1.0
    """The absolute rate must stay under the threshold this long for the turn to have
    settled [s]; the final heading is the mean over this time."""
    heading_tolerance_deg: float = 20.0
    """T_E needs the heading within this of the final heading [deg]."""
    min_turn_deg: float = 15.0
    """A rotation that turns less than this the instructed way (from the heading before it
    to its furthest, and to the final heading) is a wobble, not the turn [deg]."""
    max_search_s: float = 12.0
    """T_S is searched at most this long after I_S [s] (and before the next turn
    instruction)."""
    max_turn_s: float = 15.0
    """The rotation must settle within this long after T_S [s]."""
    lookback_s: float = 3.0
    """A turn is skipped as made before the instruction when the heading rotated the
    instructed way by at least half the instructed amount (and ``min_turn_deg``) in
    this long before I_S [s]."""
    refine: bool = True
    """Refine T_S and T_E to the knees of a piecewise-linear fit of the heading."""
    clean_rms_deg: float = 3.0
    """The knees are fitted to the raw heading when its RMS about the smoothed heading is
    under this [deg] (simulated or filtered headings), else to the smoothed heading (gait
    sway of a hand-held phone, +-15 deg in WeAllWalk)."""


@dataclass(frozen=True)
class TurnSubevents:
    """The sub-events of one instructed turn, in seconds from the walk's start."""

    i_s: float
    """Instruction start."""
    i_e: float
    """Instruction end."""
    t_s: float
    """Turn onset."""
    t_e: float
    """End of re-orientation."""
    i_h: float | None
    """Heading feedback (the heading-reached vibration), None when there is none."""
    turned_deg: float
    """Rotation from T_S to the final heading, in the instructed direction [deg]."""

    @property
    def reaction_s(self) -> float:
        """T_S - I_S [s]."""
        return self.t_s - self.i_s

    @property
    def whole_turn_s(self) -> float:
        """T_E - I_S [s]."""
        return self.t_e - self.i_s

    @property
    def turn_duration_s(self) -> float:
        """T_E - T_S [s]."""
        return self.t_e - self.t_s

    @property
    def feedback_reaction_s(self) -> float | None:
        """T_E - I_H [s], None without heading feedback."""
        return None if self.i_h is None else self.t_e - self.i_h

    def timing(self) -> dict[str, float | None]:
        """The timing measures, by name (:data:`TIMING_MEASURES`)."""
        return {
            "reaction_s": self.reaction_s,
            "whole_turn_s": self.whole_turn_s,
            "turn_duration_s": self.turn_duration_s,
            "feedback_reaction_s": self.feedback_reaction_s,
        }


# ---------------------------------------------------------------------------- classes
def classify_instruction(type_: str, amount_deg: float | None) -> str | None:
    """The analysis class of an instruction (:data:`INSTRUCTION_CLASSES`), None for
    vibrations and silence. ``amount_deg``: the turn's amount [deg], None or NaN if none."""
    if type_ == InstructionType.TURN.value:
        if amount_deg is None or not math.isfinite(amount_deg):
            return "large_turn"
        return "large_turn" if abs(amount_deg) >= LARGE_TURN_DEG else "small_turn"
    if type_ in (InstructionType.SLIGHT_TURN.value, InstructionType.DIAGONAL_TURN.value):
        return "small_turn"
    if type_ in INSTRUCTION_CLASSES:
        return type_
    return None


# ---------------------------------------------------------------------------- sub-events
def smooth_heading(t: np.ndarray, h: np.ndarray, sigma_s: float) -> np.ndarray:
    """Gaussian smoothing (SD ``sigma_s`` [s], truncated at 3 SD, renormalized at the ends)
    of series sampled at times ``t`` [s] (any spacing): ``h`` is ``N`` or ``K x N``."""
    h = np.asarray(h, dtype=float)
    n = h.shape[-1]
    if sigma_s <= 0 or n < 2:
        return h.copy()
    dt_min = float(np.min(np.diff(t)))
    w = int(min(math.ceil(3.0 * sigma_s / max(dt_min, 1e-6)), 500, n - 1))
    num = np.zeros(h.shape)
    den = np.zeros(n)
    for o in range(-w, w + 1):
        lo, hi = max(0, -o), min(n, n - o)
        d = t[lo + o : hi + o] - t[lo:hi]
        wt = np.exp(-0.5 * (d / sigma_s) ** 2) * (np.abs(d) <= 3.0 * sigma_s)
        num[..., lo:hi] += wt * h[..., lo + o : hi + o]
        den[lo:hi] += wt
    return num / den


def _knee_fit(
    t: np.ndarray,
    hs: np.ndarray,
    lo: float,
    hi: float,
    ranges: Sequence[tuple[float, float]],
    sigma_s: float,
    step_s: float,
) -> list[float]:
    """Least-squares fit on ``[lo, hi]`` of ``hs`` (a heading smoothed by
    :func:`smooth_heading` with ``sigma_s``) by a continuous piecewise-linear heading with
    one knee in each of ``ranges`` (knees increasing, searched on a ``step_s`` grid),
    smoothed alike. Smoothing is linear, so the model ``a + c S(t) + sum_k b_k S(max(t -
    tau_k, 0))`` is exact for a piecewise-linear heading. A knee needs 2 samples of the
    window on each side. Returns the knees [s], or [] when no candidate fits."""
    inner = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    if inner.sum() < 2 + 2 * len(ranges):
        return []
    margin = 3.0 * sigma_s + 1e-6
    ext = (t >= lo - margin) & (t <= hi + margin)
    te, win = t[ext], inner[ext]
    tw = te[win]
    grids = []
    for r0, r1 in ranges:
        g = np.arange(r0, r1 + 1e-9, step_s) if r1 >= r0 else np.zeros(0)
        two_each_side = (np.sum(tw[None, :] <= g[:, None] + 1e-9, axis=1) >= 2) & (
            np.sum(tw[None, :] >= g[:, None] - 1e-9, axis=1) >= 2
        )
        grids.append(g[two_each_side])
    if any(len(g) == 0 for g in grids):
        return []
    base_t = smooth_heading(te, te, sigma_s)[win]
    hinges = [
        smooth_heading(te, np.maximum(te[None, :] - g[:, None], 0.0), sigma_s)[:, win]
        for g in grids
    ]
    combo = np.stack(np.meshgrid(*[np.arange(len(g)) for g in grids], indexing="ij"), -1)
    combo = combo.reshape(-1, len(grids))
    if len(grids) > 1:
        knees = np.stack([grids[k][combo[:, k]] for k in range(len(grids))], 1)
        combo = combo[np.all(np.diff(knees, axis=1) > 0, axis=1)]
    if len(combo) == 0:
        return []
    y = hs[ext][win]
    cols = [np.ones((len(combo), len(tw))), np.broadcast_to(base_t, (len(combo), len(tw)))]
    cols += [hinges[k][combo[:, k]] for k in range(len(grids))]
    a = np.stack(cols, axis=2)  # C x N x P
    gram = np.einsum("cni,cnj->cij", a, a) + 1e-9 * np.eye(a.shape[2])
    coef = np.linalg.solve(gram, np.einsum("cni,n->ci", a, y)[:, :, None])[:, :, 0]
    sse = np.sum((np.einsum("cni,ci->cn", a, coef) - y[None, :]) ** 2, axis=1)
    best = int(np.argmin(sse))
    return [float(grids[k][combo[best, k]]) for k in range(len(grids))]


def _knees(
    t: np.ndarray,
    hs: np.ndarray,
    lo: float,
    hi: float,
    ranges: Sequence[tuple[float, float]],
    sigma_s: float,
) -> list[float]:
    """:func:`_knee_fit` on a 0.05 s grid, then on a 0.01 s grid around its best; NaN
    knees when nothing fits."""
    coarse = _knee_fit(t, hs, lo, hi, ranges, sigma_s, 0.05)
    if not coarse:
        return [math.nan] * len(ranges)
    fine_ranges = [
        (max(r0, c - 0.05), min(r1, c + 0.05)) for (r0, r1), c in zip(ranges, coarse, strict=True)
    ]
    return _knee_fit(t, hs, lo, hi, fine_ranges, sigma_s, 0.01) or coarse


def _sustained(mask: np.ndarray, t: np.ndarray, k: int, dur_s: float) -> bool:
    """Whether ``mask`` holds at every sample in ``[t[k], t[k] + dur_s]`` (and the data
    reaches that far)."""
    end = t[k] + dur_s - 1e-9
    if t[-1] < end:
        return False
    j = int(np.searchsorted(t, end, side="left"))
    return bool(mask[k : j + 1].all())


def _settle(quiet: np.ndarray, t: np.ndarray, j: int, settle_s: float) -> int:
    """The first index from ``j`` on where ``quiet`` holds for ``settle_s``; len(t) if none."""
    while j < len(t) and not (quiet[j] and _sustained(quiet, t, j, settle_s)):
        j += 1
    return j


def detect_turn_subevents(
    t_s: np.ndarray,
    heading_rad: np.ndarray,
    onset_s: float,
    end_s: float,
    direction: str,
    *,
    amount_deg: float | None = None,
    feedback_s: float | None = None,
    search_end_s: float | None = None,
    config: SubeventConfig | None = None,
) -> TurnSubevents:
    """The sub-events of one turn instruction from a walk's heading track.

    ``t_s``: sample times [s], increasing; ``heading_rad``: headings [rad, CCW], no NaN;
    ``onset_s`` / ``end_s``: the instruction's I_S / I_E [s]; ``direction``: ``left``
    (heading increases), ``right`` or anything else (either way); ``amount_deg``: the
    instructed turn [deg] or None; ``feedback_s``: I_H [s] or None; ``search_end_s``: T_S
    must start before this [s] (the next turn instruction), capped at ``onset_s +
    max_search_s``. Raises :class:`SubeventsNotFound` (see the module docstring).
    """
    cfg = config or SubeventConfig()
    t = np.asarray(t_s, dtype=float)
    if len(t) < 3:
        raise SubeventsNotFound("no_pose", "fewer than 3 samples")
    h = np.degrees(np.unwrap(np.asarray(heading_rad, dtype=float)))
    hs = smooth_heading(t, h, cfg.smooth_sigma_s)
    rate = np.gradient(hs, t)
    sign = 1.0 if direction == "left" else -1.0 if direction == "right" else 0.0
    if sign == 0.0:  # undirected: take the way the first strong rotation goes
        sign = _first_rotation_sign(t, rate, onset_s, cfg.rate_threshold_dps)
    thr = cfg.rate_threshold_dps
    turning = sign * rate > thr
    quiet = np.abs(rate) < thr
    limit = onset_s + cfg.max_search_s
    if search_end_s is not None:
        limit = min(limit, search_end_s)
    i0 = int(np.searchsorted(t, onset_s - 1e-9, side="left"))
    if i0 >= len(t):
        raise SubeventsNotFound("no_pose", "the walk ends before the instruction")
    if not cfg.refine and turning[i0] and i0 > 0 and turning[i0 - 1]:
        raise SubeventsNotFound("turning_at_onset")
    before = (t >= onset_s - cfg.lookback_s - 1e-9) & (t <= t[i0] + 1e-9)
    big = max(cfg.min_turn_deg, 0.5 * abs(amount_deg or 0.0))
    if before.any() and sign * hs[i0] - float(np.min(sign * hs[before])) >= big:
        raise SubeventsNotFound(
            "turned_before_onset", f"rotated {big:g} deg or more that way just before I_S"
        )
    n = len(t)
    dt = float(np.median(np.diff(t)))
    # T_S: the first sustained rotation the instructed way that turns at least min_turn_deg
    # (from the heading just before it to the furthest it gets before settling)
    k = i0
    while True:
        while (
            k < n and t[k] < limit and not (turning[k] and _sustained(turning, t, k, cfg.sustain_s))
        ):
            k += 1
        if k >= n or t[k] >= limit:
            raise SubeventsNotFound(
                "no_turn_onset", "no sustained rotation in the instructed direction"
            )
        j = _settle(quiet, t, k + 1, cfg.settle_s)
        pre = (t >= t[k] - 2.0 * cfg.smooth_sigma_s - dt - 1e-9) & (t <= t[k] + 1e-9)
        h0 = float(np.min(sign * hs[pre]))
        if float(np.max(sign * hs[k : j + 1])) - h0 >= cfg.min_turn_deg:
            break
        k = j  # a wobble: look for the turn after it
    # T_E: the first settling (quiet for settle_s) with the walker turned the instructed way
    while True:
        if j >= n or t[j] > t[k] + cfg.max_turn_s:
            raise SubeventsNotFound("no_end", "the rotation does not settle the instructed way")
        sel = (t >= t[j] - 1e-9) & (t <= t[j] + cfg.settle_s + 1e-9)
        h_final = float(np.mean(hs[sel]))
        if sign * h_final - h0 >= cfg.min_turn_deg:
            break
        while j < n and quiet[j]:  # turned back: wait for the next rotation to settle
            j += 1
        j = _settle(quiet, t, j, cfg.settle_s)
    ok = quiet & (np.abs(hs - h_final) <= cfg.heading_tolerance_deg)
    m = j
    while m - 1 > k and ok[m - 1]:
        m -= 1
    t_on, t_end = float(t[k]), float(t[m])
    if cfg.refine:
        t_on, t_end = _refine(t, h, hs, t_on, t_end, onset_s, dt, cfg)
        if not math.isfinite(t_on) and turning[i0] and i0 > 0 and turning[i0 - 1]:
            raise SubeventsNotFound("turning_at_onset")
        if math.isfinite(t_on) and t_on < onset_s - 0.5 * dt - 1e-9:
            raise SubeventsNotFound(
                "turning_at_onset", f"the rotation began at {t_on:.2f} s, before I_S"
            )
        t_on = max(t_on if math.isfinite(t_on) else float(t[k]), onset_s)
        t_end = t_end if math.isfinite(t_end) else float(t[m])
    turned = sign * (h_final - float(np.interp(t_on, t, h)))
    return TurnSubevents(
        i_s=float(onset_s),
        i_e=float(end_s),
        t_s=t_on,
        t_e=max(t_end, t_on),
        i_h=feedback_s,
        turned_deg=float(turned),
    )


def _refine(
    t: np.ndarray,
    h: np.ndarray,
    hs: np.ndarray,
    t_on: float,
    t_end: float,
    onset_s: float,
    dt: float,
    cfg: SubeventConfig,
) -> tuple[float, float]:
    """T_S and T_E refined from their detections ``t_on`` / ``t_end`` [s] to the knees of
    a piecewise-linear fit of the heading: of the raw heading ``h`` where it is clean (RMS
    about the smoothed heading ``hs`` under ``clean_rms_deg`` in the 1.5 s before the
    rotation), else of ``hs``
    with the model smoothed alike (a phone's gait sway). One fit with both knees when the
    rotation is short (the smoothing of its two knees overlaps), else one fit at each end;
    each knee searched within one sample + 2 SD of the smoothing of its detection (T_S down
    to that much before I_S, to tell a rotation begun before the instruction). NaN where a
    fit has too few samples."""
    sig = cfg.smooth_sigma_s
    reach = dt + 2.0 * sig
    mid = 0.5 * (t_on + t_end)
    lo, hi = t_on - reach - 1.5, t_end + reach + cfg.settle_s
    span = (t >= lo - 1e-9) & (t <= t_on - reach + 1e-9)  # before the rotation
    rms = float(np.sqrt(np.mean((h[span] - hs[span]) ** 2))) if span.any() else math.inf
    y, fit_sig = (h, 0.0) if rms < cfg.clean_rms_deg else (hs, sig)
    r1 = (min(max(t_on - reach, onset_s - reach), mid), min(t_on + reach, mid))
    r2 = (max(t_end - reach, mid), t_end + reach)
    if t_end - t_on < 4.0 * sig + 2.0 * dt:
        k1, k2 = _knees(t, y, lo, hi, [r1, r2], fit_sig)
        return k1, k2
    (k1,) = _knees(t, y, lo, min(t_on + reach + 1.0, mid), [r1], fit_sig)
    r2 = (max(r2[0], k1) if math.isfinite(k1) else r2[0], r2[1])
    (k2,) = _knees(t, y, max(t_end - reach - 1.0, mid), hi, [r2], fit_sig)
    return k1, k2


def _first_rotation_sign(t: np.ndarray, rate: np.ndarray, onset_s: float, thr: float) -> float:
    after = np.nonzero((t >= onset_s) & (np.abs(rate) > thr))[0]
    return 1.0 if len(after) == 0 else float(np.sign(rate[after[0]]))


# ---------------------------------------------------------------------------- statistics
def _summary(values: Sequence[float]) -> dict[str, float | int | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    n = len(v)
    return {
        "mean": None if n == 0 else round(float(np.mean(v)), 6),
        "sd": None if n < 2 else round(float(np.std(v, ddof=1)), 6),
        "n": n,
    }


def format_p(p: float) -> str:
    """APA style: ``p = .003``, ``p < .001``."""
    if p < 0.001:
        return "p < .001"
    s = f"{p:.3f}"
    return "p = " + (s[1:] if s.startswith("0") else s)


def choose_and_test(
    groups: dict[str, Sequence[float]], *, alpha: float = 0.05, min_n: int = 2
) -> dict[str, Any]:
    """The paper's test of differences between users: Shapiro-Wilk per group (n >= 3),
    then one-way ANOVA if all checked groups look normal (p > .05), else Kruskal-Wallis.

    ``groups``: user -> observations; users with fewer than ``min_n`` are excluded.
    Returns the ``tests`` entry documented in the module docstring.
    """
    clean = {
        u: np.asarray([x for x in v if x is not None and math.isfinite(x)], dtype=float)
        for u, v in groups.items()
    }
    used = {u: v for u, v in clean.items() if len(v) >= min_n}
    out: dict[str, Any] = {
        "test": None,
        "n_per_user": {u: len(v) for u, v in used.items()},
        "excluded_users": {u: len(v) for u, v in clean.items() if len(v) < min_n},
    }
    if len(used) < 2:
        out["reason"] = f"fewer than 2 users with at least {min_n} observations"
        return out
    shapiro_p: dict[str, float | None] = {}
    normal = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for u, v in used.items():
            if len(v) < 3:
                shapiro_p[u] = None
            elif float(np.ptp(v)) == 0.0:
                shapiro_p[u] = None
                normal = False
            else:
                p = float(stats.shapiro(v).pvalue)
                shapiro_p[u] = round(p, 6)
                normal = normal and p > 0.05
        arrays = list(used.values())
        k, n_total = len(arrays), sum(len(a) for a in arrays)
        try:
            if normal:
                res = stats.f_oneway(*arrays)
                name, test, df = "F", "anova", [k - 1, n_total - k]
            else:
                res = stats.kruskal(*arrays)
                name, test, df = "H", "kruskal", [k - 1]
        except ValueError as e:  # Kruskal-Wallis on all-equal values
            out.update(shapiro_p=shapiro_p, normal=normal, reason=f"test failed: {e}")
            return out
    stat, p = float(res.statistic), float(res.pvalue)
    if not (math.isfinite(stat) and math.isfinite(p)):
        out.update(shapiro_p=shapiro_p, normal=normal, reason="no variance within the groups")
        return out
    dfs = ", ".join(str(d) for d in df)
    out.update(
        test=test,
        statistic_name=name,
        statistic=round(stat, 6),
        df=df,
        p=round(p, 8),
        significant=bool(p < alpha),
        shapiro_p=shapiro_p,
        normal=normal,
        summary=f"{name}({dfs}) = {stat:.2f}, {format_p(p)}",
    )
    return out


# ---------------------------------------------------------------------------- measures
@dataclass
class _Track:
    """One walk's pose track, as arrays."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    floor: np.ndarray
    path_m: np.ndarray  # cumulative path length
    abs_turn_deg: np.ndarray  # cumulative absolute heading change

    @staticmethod
    def of(walk: Walk, pose: str, smooth_sigma_s: float) -> _Track:
        """The track of ``walk``'s ``pose`` (true or est); the cumulative absolute heading
        change uses the heading smoothed with ``smooth_sigma_s`` [s] (no gait sway)."""
        s = walk.samples
        t = s["t_s"].to_numpy(dtype=float)
        x = s[f"{pose}_x"].to_numpy(dtype=float)
        y = s[f"{pose}_y"].to_numpy(dtype=float)
        h = s[f"{pose}_heading"].to_numpy(dtype=float)
        fl = pd.to_numeric(s[f"{pose}_floor"], errors="coerce").to_numpy(dtype=float)
        step = np.hypot(np.diff(x), np.diff(y))
        path = np.concatenate([[0.0], np.cumsum(np.nan_to_num(step))])
        hu = np.full_like(h, np.nan)
        ok = ~np.isnan(h)
        if ok.sum() >= 2:
            hu[ok] = smooth_heading(t[ok], np.degrees(np.unwrap(h[ok])), smooth_sigma_s)
        dturn = np.abs(np.diff(hu))
        turn = np.concatenate([[0.0], np.cumsum(np.nan_to_num(dturn))])
        return _Track(t, x, y, h, fl, path, turn)

    def window_problem(self, a: float, b: float) -> str | None:
        """Why ``[a, b]`` cannot be measured, or None."""
        t = self.t
        if len(t) < 2 or a < t[0] - 1e-9 or b > t[-1] + 1e-9:
            return "window_outside_walk"
        lo = max(int(np.searchsorted(t, a, side="right")) - 1, 0)
        hi = min(int(np.searchsorted(t, b, side="left")), len(t) - 1)
        seg = slice(lo, hi + 1)
        if np.any(np.diff(t[seg]) > MAX_GAP_S):
            return "gap"
        if np.isnan(self.x[seg]).any() or np.isnan(self.heading[seg]).any():
            return "no_pose"
        fl = self.floor[seg]
        fl = fl[~np.isnan(fl)]
        if len(fl) and (fl != fl[0]).any():
            return "floor_change"
        return None

    def mean_speed(self, a: float, b: float) -> float:
        return float(
            (np.interp(b, self.t, self.path_m) - np.interp(a, self.t, self.path_m)) / (b - a)
        )

    def mean_abs_turn_rate(self, a: float, b: float) -> float:
        c = self.abs_turn_deg
        return float((np.interp(b, self.t, c) - np.interp(a, self.t, c)) / (b - a))

    def speed_profile(self, grid: np.ndarray) -> np.ndarray:
        """Speed [m/s] at ``grid`` times (segment speeds at segment midpoints, linear
        between; NaN outside the track, across gaps and floor changes)."""
        t = self.t
        dt = np.diff(t)
        v = np.hypot(np.diff(self.x), np.diff(self.y)) / dt
        bad = (dt > MAX_GAP_S) | (np.diff(self.floor) != 0) & ~np.isnan(np.diff(self.floor))
        v[bad] = np.nan
        mid = t[:-1] + dt / 2
        out = np.interp(grid, mid, v, left=np.nan, right=np.nan)
        # np.interp does not propagate NaN neighbours reliably: mask those explicitly
        idx = np.clip(np.searchsorted(mid, grid) - 1, 0, len(mid) - 1)
        nxt = np.clip(idx + 1, 0, len(mid) - 1)
        out[np.isnan(v[idx]) | np.isnan(v[nxt])] = np.nan
        return out


def _resolve_pose(ds: Dataset, pose: str) -> str:
    if pose not in ("auto", "true", "est"):
        raise FormativeError(f"pose must be 'auto', 'true' or 'est', not {pose!r}")
    has = {
        which: all(w.samples[f"{which}_x"].notna().all() for w in ds.walks)
        for which in ("true", "est")
    }
    anyp = {which: any(w.samples[f"{which}_x"].notna().any() for w in ds.walks) for which in has}
    if pose == "auto":
        return "true" if has["true"] else "est"
    if not anyp[pose]:
        raise FormativeError(f"dataset {ds.name!r} has no {pose} poses (pose={pose!r})")
    return pose


# ---------------------------------------------------------------------------- analysis
@dataclass
class _Collected:
    window: dict[str, dict[str, dict[str, list[float]]]] = field(default_factory=dict)
    timing: dict[str, dict[str, dict[str, list[float]]]] = field(default_factory=dict)
    turns: list[dict[str, Any]] = field(default_factory=list)
    found: list[tuple[str, _Track, TurnSubevents]] = field(default_factory=list)
    dropped: Counter[str] = field(default_factory=Counter)
    used: int = 0


def _collect(
    ds: Dataset, pose: str, window_s: float, cfg: SubeventConfig, has_feedback: bool
) -> _Collected:
    col = _Collected()
    b0, b1 = BEFORE_WINDOW_S
    for walk in ds.walks:
        ins = walk.instructions.sort_values("onset_s", kind="stable").reset_index(drop=True)
        if ins.empty:
            continue
        track = _Track.of(walk, pose, cfg.smooth_sigma_s)
        user = walk.user_id
        w_user = col.window.setdefault(user, {m: {} for m in WINDOW_MEASURES})
        t_user = col.timing.setdefault(user, {m: {} for m in TIMING_MEASURES})
        types = ins["type"].astype(str).to_numpy()
        onsets = ins["onset_s"].to_numpy(dtype=float)
        turn_onsets = onsets[np.isin(types, list(_TURN_VALUES))]
        fb_onsets = onsets[types == _FEEDBACK]
        for row in ins.itertuples(index=False):
            amount = None if pd.isna(row.amount) else float(row.amount)
            cls = classify_instruction(str(row.type), amount)
            if cls is None:
                continue
            on = float(row.onset_s)
            # window measures
            prob = track.window_problem(on, on + window_s)
            if prob is None:
                sp = track.mean_speed(on, on + window_s)
                w_user["speed_after_onset_mps"].setdefault(cls, []).append(sp)
                w_user["angular_speed_dps"].setdefault(cls, []).append(
                    track.mean_abs_turn_rate(on, on + window_s)
                )
                col.used += 1
                prob_b = track.window_problem(on - b0, on + window_s)
                if prob_b is None:
                    before = track.mean_speed(on - b0, on - b1)
                    w_user["speed_change_mps"].setdefault(cls, []).append(sp - before)
                else:
                    col.dropped[f"speed_change:{prob_b}"] += 1
            else:
                col.dropped[prob] += 1
            if str(row.type) not in _TURN_VALUES:
                continue
            later = turn_onsets[turn_onsets > on + 1e-9]
            nxt = float(later[0]) if len(later) else None
            fb = None
            if has_feedback:
                cand = fb_onsets[(fb_onsets >= on - 1e-9) & (fb_onsets < (nxt or math.inf))]
                fb = float(cand[0]) if len(cand) else None
            rec: dict[str, Any] = {
                "user": user,
                "walk": walk.walk_id,
                "type": str(row.type),
                "class": cls,
                "amount_deg": amount,
                "I_S": on,
                "I_E": float(row.end_s),
                "T_S": None,
                "I_H": fb,
                "T_E": None,
                "turned_deg": None,
                "skip_reason": None,
            }
            try:
                se = _subevents_on_track(
                    track, on, float(row.end_s), str(row.direction), amount, fb, nxt, cfg
                )
            except SubeventsNotFound as e:
                rec["skip_reason"] = e.reason
                col.turns.append(rec)
                continue
            rec.update(T_S=se.t_s, T_E=se.t_e, turned_deg=se.turned_deg)
            col.turns.append(rec)
            col.found.append((user, track, se))
            for m, v in se.timing().items():
                if v is None:
                    continue
                for c in ("all_turns", cls):
                    t_user[m].setdefault(c, []).append(v)
    return col


def _subevents_on_track(
    track: _Track,
    on: float,
    end: float,
    direction: str,
    amount: float | None,
    fb: float | None,
    nxt: float | None,
    cfg: SubeventConfig,
) -> TurnSubevents:
    """Sub-events on the stretch of the track around I_S (from ``lookback_s`` + 3 s before
    to ``max_search_s`` + ``max_turn_s`` + 5 s after) with the pose known, on one floor and
    without gaps over 1 s: the stretch is cut at the first such break on either side of
    I_S. A detection that fails on a stretch cut short is put down to the cut."""
    t = track.t
    lo_t, hi_t = on - cfg.lookback_s - 3.0, on + cfg.max_search_s + cfg.max_turn_s + 5.0
    idx = np.nonzero((t >= lo_t) & (t <= hi_t))[0]
    if len(idx) < 3 or t[idx[-1]] < on:
        raise SubeventsNotFound("no_pose", "too few samples around the instruction")
    ti, h, fl = t[idx], track.heading[idx], track.floor[idx]
    c = int(np.clip(np.searchsorted(ti, on - 1e-9), 0, len(ti) - 1))
    # breaks between sample i and i + 1
    brk = np.zeros(len(ti) - 1, dtype=object)
    brk[:] = ""
    fl_change = (fl[1:] != fl[:-1]) & ~np.isnan(fl[1:]) & ~np.isnan(fl[:-1])
    brk[fl_change] = "floor_change"
    brk[np.diff(ti) > MAX_GAP_S] = "gap"
    nan = np.isnan(h)
    brk[nan[1:] | nan[:-1]] = "no_pose"
    if nan[c]:
        raise SubeventsNotFound("no_pose", "heading missing at the instruction")
    left = [i for i in range(c) if brk[i]]
    right = [i for i in range(c, len(brk)) if brk[i]]
    a = left[-1] + 1 if left else 0
    b = right[0] + 1 if right else len(ti)
    try:
        return detect_turn_subevents(
            ti[a:b],
            h[a:b],
            on,
            end,
            direction,
            amount_deg=amount,
            feedback_s=fb,
            search_end_s=nxt,
            config=cfg,
        )
    except SubeventsNotFound as e:
        if right and e.reason in ("no_turn_onset", "no_end", "no_pose"):
            raise SubeventsNotFound(
                str(brk[right[0]]), f"the track is cut at {ti[b - 1]:.1f} s"
            ) from e
        raise


def analyze(
    ds: Dataset,
    *,
    pose: str = "auto",
    window_s: float = 6.0,
    alpha: float = 0.05,
    subevent_config: SubeventConfig | None = None,
) -> dict[str, Any]:
    """The formative analysis of ``ds`` as the ``metrics.json`` dict (no files written).
    Raises :class:`FormativeError` on data it cannot analyse."""
    cfg = subevent_config or SubeventConfig()
    if not (math.isfinite(window_s) and window_s > 0):
        raise FormativeError(
            f"window_s (--window) must be a positive number of seconds, not {window_s!r}"
        )
    if not (0.0 < alpha < 1.0):
        raise FormativeError(f"alpha (--alpha) must be between 0 and 1, not {alpha!r}")
    if not ds.walks:
        raise FormativeError(f"dataset {ds.name!r} has no walks")
    all_types = (
        pd.concat([w.instructions["type"] for w in ds.walks]).astype(str)
        if any(len(w.instructions) for w in ds.walks)
        else pd.Series([], dtype=str)
    )
    analysed = [c for c in all_types.unique() if classify_instruction(c, None) is not None]
    if not analysed:
        raise FormativeError(
            f"dataset {ds.name!r} has no instructions (only vibrations or none at all): the "
            "formative analysis measures users' reactions to instructions"
        )
    pose_used = _resolve_pose(ds, pose)
    has_feedback = bool((all_types == _FEEDBACK).any())
    col = _collect(ds, pose_used, window_s, cfg, has_feedback)

    skip = Counter(r["skip_reason"] for r in col.turns if r["skip_reason"] is not None)
    n_found = len(col.found)
    per_user_turns = Counter(u for u, _, _ in col.found)
    if not col.turns:
        raise FormativeError(
            f"dataset {ds.name!r} has no turn instructions: the sub-event and timing analysis "
            "needs turns"
        )
    if not per_user_turns or max(per_user_turns.values()) < 2:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(skip.items())) or "none"
        raise FormativeError(
            f"dataset {ds.name!r}: no user has at least 2 turns whose sub-events were found "
            f"({len(col.turns)} turn instructions, {n_found} found; skipped: {reasons})"
        )

    users = [u for u in ds.users if u in col.window] + [u for u in col.window if u not in ds.users]
    present = [
        c
        for c in INSTRUCTION_CLASSES
        if any(c in col.window[u][m] for u in users for m in WINDOW_MEASURES)
    ]
    present_turn = [c for c in TURN_CLASSES if any(c in col.timing[u]["reaction_s"] for u in users)]

    per_user: dict[str, Any] = {}
    subevents: dict[str, Any] = {}
    for u in users:
        per_user[u] = {
            m: {c: _summary(col.window[u][m].get(c, [])) for c in present} for m in WINDOW_MEASURES
        }
        per_user[u].update(
            {
                m: {c: _summary(col.timing[u][m].get(c, [])) for c in present_turn}
                for m in TIMING_MEASURES
            }
        )
        subevents[u] = {m: _summary(col.timing[u][m].get("all_turns", [])) for m in TIMING_MEASURES}

    tests: dict[str, Any] = {}
    for m in WINDOW_MEASURES:
        for c in present:
            tests[f"{m}/{c}"] = choose_and_test(
                {u: col.window[u][m].get(c, []) for u in users}, alpha=alpha
            )
    for m in TIMING_MEASURES:
        if m == "feedback_reaction_s" and not has_feedback:
            continue
        for c in present_turn:
            tests[f"{m}/{c}"] = choose_and_test(
                {u: col.timing[u][m].get(c, []) for u in users}, alpha=alpha
            )

    overall = {
        m: _summary([v for u in users for v in col.timing[u][m].get("all_turns", [])])
        for m in TIMING_MEASURES
    }
    by_class = {
        c: {
            "found": sum(1 for r in col.turns if r["class"] == c and r["skip_reason"] is None),
            "skipped": sum(
                1 for r in col.turns if r["class"] == c and r["skip_reason"] is not None
            ),
        }
        for c in ("large_turn", "small_turn")
    }
    dts = [
        float(np.median(np.diff(w.samples["t_s"].to_numpy(dtype=float))))
        for w in ds.walks
        if len(w.samples) > 1
    ]
    notes = _notes(ds, pose_used, has_feedback)
    return {
        "dataset": ds.name,
        "pose_used": pose_used,
        "pose_requested": pose,
        "n_users": len(users),
        "users": users,
        "n_turns": {
            "total": len(col.turns),
            "found": n_found,
            "skipped": len(col.turns) - n_found,
            "skip_reasons": dict(sorted(skip.items())),
            "by_class": by_class,
        },
        "n_observations": {
            "used": col.used,
            "dropped": sum(v for k, v in col.dropped.items() if ":" not in k),
            "drop_reasons": dict(sorted(col.dropped.items())),
        },
        "feedback_available": has_feedback,
        "n_feedback": sum(1 for _, _, se in col.found if se.i_h is not None),
        "instruction_types": present,
        "per_user": per_user,
        "subevents": subevents,
        "overall": overall,
        "tests": tests,
        "speed_around_turn": _speed_around_turn(col.found, users),
        "sample_period_s": round(float(np.median(dts)), 6) if dts else None,
        "notes": notes,
        "_turns": col.turns,  # removed before writing; becomes turns.csv
    }


def _notes(ds: Dataset, pose_used: str, has_feedback: bool) -> list[str]:
    notes = []
    if pose_used == "est":
        notes.append(
            "poses are the estimated ones (est_*): the dataset has no true poses throughout"
        )
    if not has_feedback:
        notes.append(
            "no heading feedback: the dataset has no heading-reached vibrations, so I_H and "
            "the reaction to feedback (T_E - I_H) are undefined"
        )
    if ds.provenance.get("format") == "weallwalk":
        notes.append(
            "WeAllWalk walkers used no navigation app: a turn 'instruction' is the annotated "
            "start of a turn segment, so reaction_s measures the lag of the detected rotation "
            "behind the annotation, not a reaction to an instruction"
        )
    return notes


def _speed_around_turn(
    found: list[tuple[str, _Track, TurnSubevents]], users: list[str]
) -> dict[str, Any]:
    a, b, step = AROUND_TURN_S
    rel = np.round(np.arange(a, b + step / 2, step), 6)
    prof: dict[str, list[np.ndarray]] = {u: [] for u in users}
    for u, track, se in found:
        prof[u].append(track.speed_profile(se.t_s + rel))
    out: dict[str, Any] = {}
    for u in users:
        if not prof[u]:
            continue
        arr = np.stack(prof[u])
        n = np.sum(~np.isnan(arr), axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(arr, axis=0)
        out[u] = {
            "t_s": rel.tolist(),
            "speed_mps": [
                None if k == 0 else round(float(v), 5) for v, k in zip(mean, n, strict=True)
            ],
            "n": n.astype(int).tolist(),
        }
    return out


# ---------------------------------------------------------------------------- outputs
def run_formative(
    ds: Dataset,
    out_dir: Path,
    *,
    pose: str = "auto",
    window_s: float = 6.0,
    alpha: float = 0.05,
    subevent_config: SubeventConfig | None = None,
) -> dict[str, Any]:
    """Analyse ``ds`` (see the module docstring) and write every output into ``out_dir``.

    ``pose``: ``auto`` (true poses where the dataset has them throughout, else estimated),
    ``true`` or ``est``; ``window_s``: the window after onset [s]; ``alpha``: the
    significance level. Returns the metrics written to ``metrics.json``.
    """
    cfg = subevent_config or SubeventConfig()
    metrics = analyze(ds, pose=pose, window_s=window_s, alpha=alpha, subevent_config=cfg)
    turns = metrics.pop("_turns")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_with(
        out_dir / "turns.csv",
        lambda p: pd.DataFrame(
            turns,
            columns=[
                "user",
                "walk",
                "type",
                "class",
                "amount_deg",
                "I_S",
                "I_E",
                "T_S",
                "I_H",
                "T_E",
                "turned_deg",
                "skip_reason",
            ],
        ).to_csv(p, index=False, float_format="%.3f"),
    )
    _plot_bars(metrics, out_dir / "per_user_bars.png")
    _plot_subevents(metrics, turns, out_dir / "subevent_boxplots.png")
    _plot_around(metrics, out_dir / "speed_around_turn.png")
    write_text_atomic(out_dir / "report.md", _report(metrics, window_s, alpha))
    write_json_atomic(
        out_dir / "config.json",
        {
            "dataset": ds.name,
            "pose": pose,
            "pose_used": metrics["pose_used"],
            "window_s": window_s,
            "alpha": alpha,
            "before_window_s": list(BEFORE_WINDOW_S),
            "large_turn_deg": LARGE_TURN_DEG,
            "around_turn_s": list(AROUND_TURN_S),
            "subevents": asdict(cfg),
        },
    )
    write_json_atomic(out_dir / "metrics.json", metrics)
    return metrics


def _report(m: dict[str, Any], window_s: float, alpha: float) -> str:
    nt = m["n_turns"]
    lines = [
        f"# Formative analysis: {m['dataset']}",
        "",
        f"{m['n_users']} users; pose used: **{m['pose_used']}**; window {window_s:g} s after "
        f"onset; alpha {alpha:g}. Turn instructions: {nt['total']}, sub-events found in "
        f"{nt['found']}, skipped {nt['skipped']}"
        + (
            " (" + ", ".join(f"{k}: {v}" for k, v in nt["skip_reasons"].items()) + ")"
            if nt["skip_reasons"]
            else ""
        )
        + ".",
        "",
    ]
    if m["notes"]:
        lines += [*(f"- {n}" for n in m["notes"]), ""]
    ov = m["overall"]
    lines += [
        "## Turn timing, all users",
        "",
        "| measure | mean [s] | SD [s] | n | paper: mean (SD) [s] |",
        "|---|---|---|---|---|",
    ]
    for k in TIMING_MEASURES:
        s = ov[k]
        ref = PAPER_TIMING_S.get(k)
        paper = f"{ref[0]:.2f} ({ref[1]:.2f})" if ref else "-"
        lines.append(f"| {k} | {_fmt(s['mean'])} | {_fmt(s['sd'])} | {s['n']} | {paper} |")
    lines += [
        "",
        "## Differences between users (participant as factor)",
        "",
        "Shapiro-Wilk per user, then ANOVA (F) if all look normal, else Kruskal-Wallis (H).",
        "",
        "| measure | instruction type | test | result | significant | users | n |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, t in m["tests"].items():
        meas, cls = key.split("/")
        n = sum(t["n_per_user"].values())
        if t["test"] is None:
            lines.append(
                f"| {meas} | {cls} | - | {t['reason']} | - | {len(t['n_per_user'])} | {n} |"
            )
            continue
        sig = "yes" if t["significant"] else "no"
        excl = f" ({len(t['excluded_users'])} excluded)" if t["excluded_users"] else ""
        lines.append(
            f"| {meas} | {cls} | {t['test']} | {t['summary']} | {sig} | "
            f"{len(t['n_per_user'])}{excl} | {n} |"
        )
    lines += ["", "## Per-user turn timing (all turns)", ""]
    head = "| user | " + " | ".join(TIMING_MEASURES) + " |"
    lines += [head, "|---" * (len(TIMING_MEASURES) + 1) + "|"]
    for u, d in m["subevents"].items():
        cells = [
            f"{_fmt(d[k]['mean'])} ± {_fmt(d[k]['sd'])} ({d[k]['n']})" if d[k]["n"] else "-"
            for k in TIMING_MEASURES
        ]
        lines.append(f"| {u} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colors(n: int) -> list[Any]:
    plt = _plt()
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n)]


def _plot_bars(m: dict[str, Any], path: Path) -> None:
    plt = _plt()
    users, types = m["users"], m["instruction_types"]
    measures = [
        ("speed_after_onset_mps", "speed after onset [m/s]"),
        ("speed_change_mps", "speed change [m/s]"),
        ("angular_speed_dps", "angular speed [deg/s]"),
    ]
    colors = _colors(len(users))
    fig, axes = plt.subplots(len(measures), 1, figsize=(max(8, 1.2 * len(types) + 3), 9))
    width = 0.8 / max(len(users), 1)
    for ax, (meas, label) in zip(axes, measures, strict=True):
        for j, u in enumerate(users):
            d = m["per_user"][u][meas]
            means = [d[c]["mean"] if d[c]["mean"] is not None else np.nan for c in types]
            sds = [d[c]["sd"] if d[c]["sd"] is not None else 0.0 for c in types]
            xs = np.arange(len(types)) + (j - (len(users) - 1) / 2) * width
            ax.bar(
                xs,
                means,
                width,
                yerr=sds,
                color=colors[j],
                label=u,
                capsize=1.5,
                error_kw={"elinewidth": 0.7, "ecolor": "black"},
            )
        ax.set_xticks(np.arange(len(types)), [c.replace("_", " ") for c in types], fontsize=8)
        ax.set_ylabel(label, fontsize=9)
        ax.axhline(0.0, color="grey", lw=0.5)
    axes[0].legend(fontsize=7, ncol=min(len(users), 9), loc="upper right")
    fig.suptitle(f"{m['dataset']}: per-user mean (SD) in the window after instruction onset")
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def _plot_subevents(m: dict[str, Any], turns: list[dict[str, Any]], path: Path) -> None:
    plt = _plt()
    users = m["users"]
    found = [r for r in turns if r["skip_reason"] is None]
    panels = [
        ("reaction_s", "reaction T_S - I_S [s]", lambda r: r["T_S"] - r["I_S"]),
        ("whole_turn_s", "whole turn T_E - I_S [s]", lambda r: r["T_E"] - r["I_S"]),
        ("turn_duration_s", "turn duration T_E - T_S [s]", lambda r: r["T_E"] - r["T_S"]),
        (
            "feedback_reaction_s",
            "reaction to feedback T_E - I_H [s]",
            lambda r: None if r["I_H"] is None else r["T_E"] - r["I_H"],
        ),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(max(8, 0.7 * len(users) + 4), 7))
    for ax, (_, label, f) in zip(axes.flat, panels, strict=True):
        data = [[v for r in found if r["user"] == u and (v := f(r)) is not None] for u in users]
        if not any(data):
            ax.text(
                0.5,
                0.5,
                "undefined: no heading feedback (I_H)\nin this dataset",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
            ax.set_xticks([])
            ax.set_yticks([])
        else:
            ax.boxplot([d if d else [np.nan] for d in data], tick_labels=users, widths=0.6)
            ax.tick_params(axis="x", labelsize=7, rotation=45)
            ax.axhline(0.0, color="grey", lw=0.5)
        ax.set_title(label, fontsize=9)
    fig.suptitle(f"{m['dataset']}: turn sub-event timing per user")
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def _plot_around(m: dict[str, Any], path: Path) -> None:
    plt = _plt()
    users = m["users"]
    colors = _colors(len(users))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for j, u in enumerate(users):
        d = m["speed_around_turn"].get(u)
        if d is None:
            continue
        v = [np.nan if s is None else s for s in d["speed_mps"]]
        ax.plot(d["t_s"], v, color=colors[j], label=f"{u} ({max(d['n'])} turns)", lw=1.2)
    ax.axvline(0.0, color="black", lw=0.8, ls="--")
    ax.set_xlabel("time from turn onset T_S [s]")
    ax.set_ylabel("mean speed [m/s]")
    ax.set_title(f"{m['dataset']}: speed around turn onsets, per user")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


# ---------------------------------------------------------------------------- command line
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pingnav.experiments.formative DATASET_DIR --out DIR [--pose P]
    [--window-s S] [--alpha A]``; a user error prints one line and returns 2."""
    ap = argparse.ArgumentParser(
        prog="python -m pingnav.experiments.formative",
        description="The PING paper's formative analysis of how users differ, on a dataset.",
    )
    ap.add_argument("dataset", type=Path, help="a pingnav dataset folder")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--pose", choices=("auto", "true", "est"), default="auto")
    ap.add_argument("--window-s", type=float, default=6.0, help="window after onset [s]")
    ap.add_argument("--alpha", type=float, default=0.05, help="significance level")
    args = ap.parse_args(argv)
    try:
        ds = load_dataset(args.dataset)
        m = run_formative(ds, args.out, pose=args.pose, window_s=args.window_s, alpha=args.alpha)
    except PingnavError as e:
        print(f"pingnav: error: {e}", file=sys.stderr)
        return 2
    print((args.out / "report.md").read_text(encoding="utf-8"))
    print(f"{m['n_users']} users, {m['n_turns']['found']} turns; wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
