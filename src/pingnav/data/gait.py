"""Gait statistics of walks, real or simulated: cadence, speed, stops, turn duration and
heading drift, per person.

A walk is a :class:`WalkRecord` (heel strikes, heading, annotated segments);
:func:`person_statistics` pools one person's walks into the statistics (each defined in
``docs/calibration.md``), :func:`own_stop_statistics` counts the stops without those with
an external cause. The thresholds are a :class:`GaitConfig`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["GaitConfig", "WalkRecord", "own_stop_statistics", "person_statistics"]


@dataclass(frozen=True)
class GaitConfig:
    """The thresholds of the gait statistics."""

    step_length_m: float
    """Assumed step length [m] of walks without measured positions (real walks)."""
    stop_gap_s: float
    """A gap between heel strikes at least this long is a stop [s]."""
    smooth_s: float
    """Heading smoothing window [s] (a moving average)."""
    straight_trim_s: float
    """Trimmed off both ends of a straight segment [s]."""
    min_straight_s: float
    """Shortest (trimmed) straight segment used [s]."""
    right_angle_range_deg: tuple[float, float]
    """Turn segments whose angle is in this range give turn durations [deg]."""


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
    """(start_s, end_s) of each straight segment."""
    turn_windows: list[tuple[float, float, float]] = field(default_factory=list)
    """(start_s, end_s, angle_deg) of each turn segment."""
    corrections: int = 0
    """Corrective turns the scripted guide gave (simulated walks)."""
    external_windows: list[tuple[float, float]] = field(default_factory=list)
    """(start_s, end_s) of annotated events with a cause outside the walker (real walks)."""


def _smooth(h: np.ndarray, t: np.ndarray, window_s: float) -> np.ndarray:
    """Moving average of ``h`` over about ``window_s`` [s] of samples (edges repeated)."""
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


def person_statistics(walks: Sequence[WalkRecord], cfg: GaitConfig) -> dict[str, float]:
    """The statistics of one person's walks, by name: ``cadence_steps_per_s``,
    ``speed_mps``, ``turn_duration_s``, ``stops_per_min``, ``stopped_share``,
    ``heading_drift_deg_per_s``, ``heading_sd_deg`` (NaN where there is nothing to
    measure)."""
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


def own_stop_statistics(walks: Sequence[WalkRecord], cfg: GaitConfig) -> dict[str, float]:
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
