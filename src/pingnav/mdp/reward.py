"""The navigation reward of the paper (Sec. 3, "Reward"; used by the planner of Sec. 3.3):
0 on reaching the next waypoint of the route, -1 on the planned path, down to
``-max_penalty`` off it (:class:`RewardConfig`); :class:`RouteReward` keeps the next
waypoint and scores one pose (:meth:`~RouteReward.step`) or B x L sampled poses at once
(:meth:`~RouteReward.rollout_rewards`). The definition is in ``docs/mdp.md`` ("The reward").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route

__all__ = ["RewardConfig", "RouteReward", "next_waypoint_index"]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class RewardConfig:
    """The parameters of the navigation reward (see the module docstring)."""

    waypoint_radius_m: float = 1.5
    """A waypoint is reached within this distance [m] (the paper's 1.5 m)."""
    heading_tolerance_deg: float = 45.0
    """... with a heading within this of the waypoint's heading [deg]."""
    path_band_m: float = 1.5
    """Poses within this distance of the planned path earn -1 (the paper's 1.5 m)."""
    off_path_scale_m: float = 1.5
    """Beyond the band the penalty grows by 1 per this many metres [m]."""
    max_penalty: float = 5.0
    """The penalty never exceeds this (a reward never below ``-max_penalty``)."""

    def __post_init__(self) -> None:
        for name in ("waypoint_radius_m", "path_band_m", "off_path_scale_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, not {v!r}")
        if not 0.0 <= self.heading_tolerance_deg <= 180.0:
            raise ValueError(
                f"heading_tolerance_deg must be in [0, 180], not {self.heading_tolerance_deg!r}"
            )
        if not (math.isfinite(self.max_penalty) and self.max_penalty >= 1.0):
            raise ValueError(f"max_penalty must be at least 1, not {self.max_penalty!r}")


def next_waypoint_index(route: Route, s_m: float, *, tol_m: float = 1e-6) -> int:
    """The first waypoint still ahead of progress ``s_m`` [m] along ``route``: the first
    with ``at_m > s_m - tol_m``; ``len(route.waypoints)`` when every one is behind.

    For resynchronizing the reward's waypoint index from route progress (e.g. from a
    :class:`~pingnav.planning.base.RouteTracker`).
    """
    at = np.fromiter((w.at_m for w in route.waypoints), dtype=float, count=len(route.waypoints))
    return int(np.searchsorted(at, float(s_m) - tol_m, side="right"))


@dataclass(frozen=True)
class _FloorSegments:
    """The planned path on one floor as segments ``a -> a + d`` (degenerate for lone
    vertices), with ``inv2 = 1 / |d|^2`` (0 for degenerate ones)."""

    ax: np.ndarray
    ay: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    inv2: np.ndarray


class RouteReward:
    """The navigation reward for ``route`` (see the module docstring).

    ``plan`` is the floor plan the route was planned on; the reward uses only the route
    (the planned path is the route's polyline, which follows the corridors' centre links),
    the plan is kept for callers. The object holds no episode state: the caller keeps the
    next waypoint's index and passes it in (0 at the start of the route).
    """

    def __init__(
        self, route: Route, plan: FloorPlan | None = None, config: RewardConfig | None = None
    ) -> None:
        self.route = route
        self.plan = plan
        self.config = config or RewardConfig()
        c = self.config
        wps = route.waypoints
        self.n_waypoints = len(wps)
        self._wx = np.array([w.x for w in wps], dtype=float)
        self._wy = np.array([w.y for w in wps], dtype=float)
        self._wf = np.array([w.floor for w in wps], dtype=np.int64)
        self._wh = np.array([w.heading_rad for w in wps], dtype=float)
        self._r2 = c.waypoint_radius_m**2
        self._tol = math.radians(c.heading_tolerance_deg)
        self._segments = _floor_segments(route)

    # ------------------------------------------------------------------ pieces
    @property
    def floors(self) -> tuple[int, ...]:
        """Floors with a part of the planned path."""
        return tuple(sorted(self._segments))

    def path_distance(
        self, x: np.ndarray | float, y: np.ndarray | float, floor: np.ndarray | int
    ) -> np.ndarray:
        """``d(s)``: distance [m] of each position to the planned path on its floor
        (``inf`` on floors without a part of the route). Shapes broadcast; float64."""
        xb, yb, fb = np.broadcast_arrays(
            np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(floor)
        )
        out = np.full(xb.shape, np.inf)
        fl = fb.astype(np.int64, copy=False).ravel()
        xf, yf, of = xb.ravel(), yb.ravel(), out.reshape(-1)
        levels = np.unique(fl).tolist()
        for level in levels:
            segs = self._segments.get(int(level))
            if segs is None:
                continue
            if len(levels) == 1:
                of[:] = _distance(segs, xf, yf)
            else:
                sel = fl == level
                of[sel] = _distance(segs, xf[sel], yf[sel])
        return out

    def path_reward(self, distance_m: np.ndarray | float) -> np.ndarray:
        """The path term: -1 within the band, down to ``-max_penalty`` beyond it."""
        c = self.config
        d = np.asarray(distance_m, dtype=float)
        over = np.maximum(d - c.path_band_m, 0.0) / c.off_path_scale_m
        return np.asarray(-1.0 - np.minimum(over, c.max_penalty - 1.0))

    def reaches(
        self,
        x: np.ndarray | float,
        y: np.ndarray | float,
        heading_rad: np.ndarray | float,
        floor: np.ndarray | int,
        waypoint: np.ndarray | int,
    ) -> np.ndarray:
        """``reached(s, w_j)`` for poses and waypoint indices (shapes broadcast; an index
        outside ``[0, W)`` is never reached)."""
        xb, yb, hb, fb, jb = np.broadcast_arrays(
            np.asarray(x, dtype=float),
            np.asarray(y, dtype=float),
            np.asarray(heading_rad, dtype=float),
            np.asarray(floor),
            np.asarray(waypoint, dtype=np.int64),
        )
        ok = (jb >= 0) & (jb < self.n_waypoints)
        j = np.where(ok, jb, 0)
        if self.n_waypoints == 0:
            return np.zeros(xb.shape, dtype=bool)
        return ok & self._hit(xb, yb, hb, fb, j)

    def _hit(
        self, x: np.ndarray, y: np.ndarray, h: np.ndarray, f: np.ndarray, j: np.ndarray
    ) -> np.ndarray:
        """The waypoint test for valid indices ``j`` (arrays of one shape or broadcasting)."""
        ex = x - self._wx[j]
        ey = y - self._wy[j]
        near = ex * ex + ey * ey <= self._r2
        dh = np.abs(np.remainder(h - self._wh[j] + math.pi, _TWO_PI) - math.pi)
        return np.asarray(near & (dh <= self._tol) & (f == self._wf[j]))

    # ------------------------------------------------------------------ rewards
    def step(
        self, x: float, y: float, heading_rad: float, floor: int, next_wp: int
    ) -> tuple[float, int]:
        """The reward of one pose with ``next_wp`` the next waypoint's index:
        ``(reward, next_wp after the pose)``."""
        k = min(max(int(next_wp), 0), self.n_waypoints)
        if k < self.n_waypoints and bool(self.reaches(x, y, heading_rad, floor, k)):
            return 0.0, k + 1
        d = self.path_distance(x, y, int(floor))
        return float(self.path_reward(d)), k

    def rollout_rewards(
        self,
        x: np.ndarray,
        y: np.ndarray,
        heading: np.ndarray,
        floor: np.ndarray | int,
        next_wp: np.ndarray | int,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rewards of B sequences of L poses: ``(B x L rewards, B next-waypoint indices
        after the sequences)``.

        ``x``, ``y``, ``heading`` are B x L; ``floor`` is one floor per sequence (B,), or
        per pose (B x L), or one for all; ``next_wp`` the next waypoint's index at the start
        of each sequence (B,) or one for all. Each sequence advances its own index along L
        exactly as :meth:`step` does pose by pose. The waypoint search runs in rounds: each
        round finds, for every sequence still advancing, the first later pose that reaches
        its next waypoint (vectorized over the sequences and their poses), so the rounds
        are as many as the most waypoints any one sequence reaches.
        """
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
        ha = np.asarray(heading, dtype=float)
        if xa.ndim != 2 or ya.shape != xa.shape or ha.shape != xa.shape:
            raise ValueError(
                f"x, y and heading must be B x L arrays of one shape, not "
                f"{xa.shape}, {ya.shape}, {ha.shape}"
            )
        b, n = xa.shape
        fa = np.asarray(floor)
        if fa.ndim == 0:
            fa = np.broadcast_to(fa, (b, 1))
        elif fa.ndim == 1:
            if fa.shape[0] != b:
                raise ValueError(f"floor has {fa.shape[0]} entries for {b} sequences")
            fa = fa[:, None]
        elif fa.shape != xa.shape:
            raise ValueError(f"floor is {fa.shape}, the poses {xa.shape}")
        fa = fa.astype(np.int64, copy=False)
        k = np.broadcast_to(np.asarray(next_wp, dtype=np.int64), (b,)).copy()
        np.clip(k, 0, self.n_waypoints, out=k)
        reward = self._path_rewards(xa, ya, fa)
        if n == 0 or b == 0:
            return reward, k
        steps = np.arange(n)
        first = np.zeros(b, dtype=np.int64)  # the first pose a sequence may still use
        active = np.nonzero(k < self.n_waypoints)[0]
        full = len(active) == b
        while len(active):
            if full:
                xs, ys, hs, fs = xa, ya, ha, fa
                full = False
            else:
                xs, ys, hs = xa[active], ya[active], ha[active]
                fs = fa[active]
            hit = self._hit(xs, ys, hs, fs, k[active][:, None])
            hit &= steps >= first[active][:, None]
            got = hit.any(axis=1)
            at = hit.argmax(axis=1)[got]
            adv = active[got]
            reward[adv, at] = 0.0
            k[adv] += 1
            first[adv] = at + 1
            active = adv[(k[adv] < self.n_waypoints) & (first[adv] < n)]
        return reward, k

    def _path_rewards(self, x: np.ndarray, y: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The path term of B x L poses, with floors B x 1 (per sequence) or B x L."""
        if f.shape[1] == 1 and f.shape[0] == x.shape[0]:
            # one floor per sequence: group the sequences, each floor in one pass
            out = np.full(x.shape, np.inf)
            fl = f[:, 0]
            levels = np.unique(fl).tolist()
            for level in levels:
                segs = self._segments.get(int(level))
                if segs is None:
                    continue
                if len(levels) == 1:
                    out[:] = _distance(segs, x.ravel(), y.ravel()).reshape(x.shape)
                else:
                    sel = fl == level
                    xs, ys = x[sel], y[sel]
                    out[sel] = _distance(segs, xs.ravel(), ys.ravel()).reshape(xs.shape)
            return self.path_reward(out)
        return self.path_reward(self.path_distance(x, y, f))


# ---------------------------------------------------------------------------- geometry
def _floor_segments(route: Route) -> dict[int, _FloorSegments]:
    pts = np.asarray(route.points, dtype=float).reshape(-1, 2)
    fl = np.asarray(route.point_floors, dtype=np.int64).reshape(-1)
    out: dict[int, _FloorSegments] = {}
    for level in np.unique(fl).tolist():
        on = np.nonzero((fl[:-1] == level) & (fl[1:] == level))[0]
        a = pts[on]
        d = pts[on + 1] - pts[on]
        # vertices on this floor that no segment of it covers (an elevator passing a floor)
        covered = np.zeros(len(pts), dtype=bool)
        covered[on] = True
        covered[on + 1] = True
        lone = np.nonzero((fl == level) & ~covered)[0]
        if len(lone):
            a = np.concatenate([a, pts[lone]])
            d = np.concatenate([d, np.zeros((len(lone), 2))])
        len2 = d[:, 0] ** 2 + d[:, 1] ** 2
        inv2 = np.where(len2 > 1e-18, 1.0 / np.where(len2 > 1e-18, len2, 1.0), 0.0)
        out[int(level)] = _FloorSegments(
            np.ascontiguousarray(a[:, 0]),
            np.ascontiguousarray(a[:, 1]),
            np.ascontiguousarray(d[:, 0]),
            np.ascontiguousarray(d[:, 1]),
            inv2,
        )
    return out


def _distance(segs: _FloorSegments, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance of N points (1-D arrays) to the nearest of the floor's segments, (N,).

    One pass over the N points per segment (a route has few segments per floor, and
    contiguous N-long operations beat an N x S broadcast by a factor of about five)."""
    best = np.full(x.shape, np.inf)
    rx = np.empty_like(best)
    ry = np.empty_like(best)
    t = np.empty_like(best)
    for ax, ay, dx, dy, inv2 in zip(
        segs.ax.tolist(),
        segs.ay.tolist(),
        segs.dx.tolist(),
        segs.dy.tolist(),
        segs.inv2.tolist(),
        strict=True,
    ):
        np.subtract(x, ax, out=rx)
        np.subtract(y, ay, out=ry)
        # t = clip(((p - a) . d) / |d|^2, 0, 1); p - a - t d is the offset to the foot
        np.multiply(rx, dx * inv2, out=t)
        t += ry * (dy * inv2)
        np.clip(t, 0.0, 1.0, out=t)
        rx -= t * dx
        ry -= t * dy
        rx *= rx
        ry *= ry
        rx += ry
        np.minimum(best, rx, out=best)
    return np.sqrt(best)
