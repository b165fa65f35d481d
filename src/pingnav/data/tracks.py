"""A walk's pose track as arrays, the measures taken on it, and turn sub-events on it.

:class:`PoseTrack` holds one walk's true or estimated poses (:meth:`PoseTrack.of`) and
measures windows of it: whether a window can be measured, the mean speed and the mean
absolute heading rate over it, and the speed on a time grid. :func:`subevents_on_track`
detects a turn instruction's sub-events (:func:`pingnav.data.subevents.detect_turn_subevents`)
on the stretch of the track around the instruction that has no gap, floor change or
missing pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pingnav.data.schema import MAX_GAP_S, Walk
from pingnav.data.subevents import (
    SubeventConfig,
    SubeventsNotFound,
    TurnSubevents,
    detect_turn_subevents,
    smooth_heading,
)

__all__ = ["PoseTrack", "subevents_on_track"]


@dataclass
class PoseTrack:
    """One walk's pose track, as arrays."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    floor: np.ndarray
    path_m: np.ndarray
    """Cumulative path length [m]."""
    abs_turn_deg: np.ndarray
    """Cumulative absolute change of the smoothed heading [deg]."""

    @staticmethod
    def of(walk: Walk, pose: str, smooth_sigma_s: float) -> PoseTrack:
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
        return PoseTrack(t, x, y, h, fl, path, turn)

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
        """Mean speed over ``[a, b]`` [m/s]: path length (positions linear between
        samples) over ``b - a``."""
        return float(
            (np.interp(b, self.t, self.path_m) - np.interp(a, self.t, self.path_m)) / (b - a)
        )

    def mean_abs_turn_rate(self, a: float, b: float) -> float:
        """Mean absolute rate of the smoothed heading over ``[a, b]`` [deg/s]."""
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


def subevents_on_track(
    track: PoseTrack,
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
