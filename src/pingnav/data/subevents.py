"""Turn sub-events of an instructed turn, detected from a walk's heading track.

The paper's figure of an instructed turn (PING, appendix "Dataset Analysis"): I_S
instruction start, I_E instruction end, T_S turn onset, T_E end of re-orientation, I_H
heading feedback. :func:`detect_turn_subevents` finds them on one heading track (every
threshold a field of :class:`SubeventConfig`) and returns :class:`TurnSubevents`, or
raises :class:`SubeventsNotFound` with a short reason code; a turn is skipped, never
guessed. The method and its validation are in ``docs/formative.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "TIMING_MEASURES",
    "SubeventConfig",
    "SubeventsNotFound",
    "TurnSubevents",
    "detect_turn_subevents",
    "smooth_heading",
]

TIMING_MEASURES: tuple[str, ...] = (
    "reaction_s",
    "whole_turn_s",
    "turn_duration_s",
    "feedback_reaction_s",
)
"""The timing measures of a turn [s], the keys of :meth:`TurnSubevents.timing`."""


class SubeventsNotFound(ValueError):
    """A turn's sub-events cannot be found in the trajectory; ``reason`` is a short code:
    ``turning_at_onset``, ``turned_before_onset``, ``no_turn_onset``, ``no_end``,
    ``no_pose`` (and, from :func:`pingnav.data.tracks.subevents_on_track`,
    ``floor_change`` and ``gap``)."""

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
        """The timing measures, by name (:data:`TIMING_MEASURES`, in that order)."""
        return {
            "reaction_s": self.reaction_s,
            "whole_turn_s": self.whole_turn_s,
            "turn_duration_s": self.turn_duration_s,
            "feedback_reaction_s": self.feedback_reaction_s,
        }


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
    max_search_s``. Raises :class:`SubeventsNotFound` (reasons in ``docs/formative.md``).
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
