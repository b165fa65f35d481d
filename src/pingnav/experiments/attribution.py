"""Where the large deviations of a guided walk are: each one found and given a context.

A *large deviation* is what the navigation evaluation counts (:func:`deviation_runs`):
on the true poses sampled every ``step_s`` (0.5 s), a run of at least ``min_duration_s``
(1 s) of samples farther than ``band_m`` (1.5 m) from the planned route on the pose's
floor. :func:`attribute` lists them for a :class:`~pingnav.engine.walk.WalkLog`, each with
its start, duration, largest distance and one context, the first of these that applies:

1. ``floor_change``: the run starts within ``floor_change_reach_m`` of a floor change of
   the route (the lift or stairs, on either floor), or within ``floor_change_after_s``
   after the walker's floor changed;
2. ``reroute``: NavCog announced a re-route ("Rerouting") from ``reroute_window_s`` before
   the run's start to its end;
3. ``localization``: at the run's start the estimate was more than
   ``localization_error_m`` from the true position (or on another floor);
4. near a turn of the route (the start within ``turn_reach_m`` of it, on its floor), by
   the walker's heading at the start and the point of largest distance ``p`` relative to
   the corner ``c`` (incoming leg direction ``u_in``, the turn's signed angle):

   - ``over_rotation``: the heading has turned past the outgoing leg's, in the turn's
     direction, by more than ``over_rotation_deg`` (over-rotation in open space);
   - ``late_turn``: ``p`` lies past the corner along ``u_in``, ``(p - c) . u_in >
     overshoot_m`` (a late turn or an overshoot);
   - ``early_turn``: otherwise (the walker left the route before or at the corner);
5. ``veer_straight``: none of these: a veer on a straight.

Every deviation also records ``localization_error_m`` at its start, whatever its context.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pingnav.building.route import Route, wrap_angle
from pingnav.engine.walk import WalkLog, route_deviation
from pingnav.mdp.actions import InstructionType

__all__ = [
    "CONTEXTS",
    "AttributionConfig",
    "attribute",
    "count_contexts",
    "deviation_runs",
]

CONTEXTS = (
    "early_turn",
    "late_turn",
    "over_rotation",
    "veer_straight",
    "localization",
    "reroute",
    "floor_change",
)
"""The context labels, as :func:`attribute` gives them."""


@dataclass(frozen=True)
class AttributionConfig:
    """What counts as a large deviation and how its context is decided."""

    step_s: float = 0.5
    """The poses are sampled this often [s] (the reward's step)."""
    band_m: float = 1.5
    """A pose farther than this from the route is off it [m]."""
    min_duration_s: float = 1.0
    """A run off the route this long or longer is a large deviation [s]."""
    floor_change_reach_m: float = 6.0
    """A run starting this close to a floor change of the route is a floor change's [m]."""
    floor_change_after_s: float = 15.0
    """... as is one starting this soon after the walker's floor changed [s]."""
    reroute_window_s: float = 5.0
    """A re-route announced from this long before a run's start to its end makes it a
    re-route's [s]."""
    localization_error_m: float = 3.0
    """A run starting with the estimate farther than this from the truth is the
    localizer's [m]."""
    turn_reach_m: float = 6.0
    """A run starting this close to a turn of the route is the turn's [m]."""
    over_rotation_deg: float = 30.0
    """A heading turned past the outgoing leg's by more than this is an over-rotation
    [deg]."""
    overshoot_m: float = 0.5
    """The largest-distance point this far past the corner along the incoming leg is a
    late turn / overshoot [m]."""


def deviation_runs(off: np.ndarray, step_s: float, min_duration_s: float) -> list[tuple[int, int]]:
    """The runs ``[i, j)`` of True in ``off`` (one flag per sample, ``step_s`` apart)
    lasting at least ``min_duration_s``."""
    out: list[tuple[int, int]] = []
    n, start = 0, 0
    for k, o in enumerate([*np.asarray(off, dtype=bool).tolist(), False]):
        if o:
            if n == 0:
                start = k
            n += 1
        else:
            if n > 0 and n * step_s >= min_duration_s:
                out.append((start, k))
            n = 0
    return out


def attribute(log: WalkLog, config: AttributionConfig | None = None) -> list[dict[str, Any]]:
    """The large deviations of ``log`` (on its true poses and its route), in order: dicts
    with ``start_s``, ``duration_s``, ``max_distance_m``, ``x``, ``y``, ``floor`` (where
    the distance was largest), ``localization_error_m`` (at the start) and ``context``
    (one of :data:`CONTEXTS`)."""
    c = config or AttributionConfig()
    if len(log.t_s) == 0:
        return []
    dt = float(log.t_s[1] - log.t_s[0]) if len(log.t_s) > 1 else c.step_s
    step = max(1, round(c.step_s / dt))
    idx = np.arange(0, len(log.t_s), step)
    true, est, t = log.true[idx], log.est[idx], log.t_s[idx]
    dev = route_deviation(log.route, true)
    out = []
    for i, j in deviation_runs(dev > c.band_m, c.step_s, c.min_duration_s):
        k = i + int(np.argmax(np.where(np.isfinite(dev[i:j]), dev[i:j], 1e9)))
        err = (
            math.inf
            if est[i, 3] != true[i, 3]
            else math.hypot(est[i, 0] - true[i, 0], est[i, 1] - true[i, 1])
        )
        ctx = _context(log, c, t, true, i, j, k, err)
        out.append(
            {
                "start_s": round(float(t[i]), 2),
                "duration_s": round((j - i) * c.step_s, 2),
                "max_distance_m": round(float(min(dev[k], 99.0)), 2),
                "x": round(float(true[k, 0]), 2),
                "y": round(float(true[k, 1]), 2),
                "floor": int(true[k, 3]),
                "localization_error_m": None if math.isinf(err) else round(err, 2),
                "context": ctx,
            }
        )
    return out


def count_contexts(deviations: Sequence[dict[str, Any]]) -> dict[str, int]:
    """How many of ``deviations`` have each context (every context, zeros included)."""
    counts = dict.fromkeys(CONTEXTS, 0)
    for d in deviations:
        counts[d["context"]] += 1
    return counts


def _context(
    log: WalkLog,
    c: AttributionConfig,
    t: np.ndarray,
    true: np.ndarray,
    i: int,
    j: int,
    k: int,
    err: float,
) -> str:
    route = log.route
    x0, y0, h0, f0 = (float(v) for v in true[i])
    floors = true[: i + 1, 3]
    changed = np.nonzero(floors[1:] != floors[:-1])[0]
    if len(changed) and t[i] - t[changed[-1] + 1] <= c.floor_change_after_s:
        return "floor_change"
    for px, py, pf in _floor_change_points(route):
        if pf == f0 and math.hypot(px - x0, py - y0) <= c.floor_change_reach_m:
            return "floor_change"
    t_end = float(t[j - 1])
    for e in log.events:
        ins = e.instruction
        if (
            ins.type == InstructionType.INFORMATION
            and ins.subject == "Rerouting"
            and t[i] - c.reroute_window_s <= e.onset_s <= t_end
        ):
            return "reroute"
    if err > c.localization_error_m:
        return "localization"
    near = [
        tr
        for tr in route.turns
        if tr.floor == f0 and math.hypot(tr.x - x0, tr.y - y0) <= c.turn_reach_m
    ]
    if not near:
        return "veer_straight"
    tr = min(near, key=lambda u: math.hypot(u.x - x0, u.y - y0))
    h_out = route.heading_at(tr.at_m + 1.0)
    h_in = h_out - math.radians(tr.angle_deg)
    past = wrap_angle(h0 - h_out) * math.copysign(1.0, tr.angle_deg)
    if math.degrees(past) > c.over_rotation_deg:
        return "over_rotation"
    px, py = float(true[k, 0]) - tr.x, float(true[k, 1]) - tr.y
    if px * math.cos(h_in) + py * math.sin(h_in) > c.overshoot_m:
        return "late_turn"
    return "early_turn"


def _floor_change_points(route: Route) -> list[tuple[float, float, int]]:
    """The route's points on either side of each floor change: (x, y, floor)."""
    fl = route.point_floors
    out = []
    for k in np.nonzero(fl[1:] != fl[:-1])[0].tolist():
        for m in (k, k + 1):
            out.append((float(route.points[m][0]), float(route.points[m][1]), int(fl[m])))
    return out
