"""The simulated walker's shared state (:class:`Body`), its modes and its random draws.

:class:`Body` is what every part of the walker reads and moves: the true pose, speed,
mode, gait, the heading it walked before, the floor's :class:`~pingnav.walkers.grid.Grid`
and the event log; its methods are what the walker perceives around it (an opening to
the side, a wall across the path, the free way to go on by). :class:`Draws` is the one
source of randomness of a walker.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any

import numpy as np

from pingnav.building.route import wrap_angle as _wrap
from pingnav.walkers.config import WalkerConfig
from pingnav.walkers.events import EventKind, WalkerEvent
from pingnav.walkers.grid import Grid
from pingnav.walkers.profile import WalkerProfile

_TWO_PI = 2.0 * math.pi


class WalkerMode(Enum):
    """What the walker is doing (besides any turn, which runs while it walks)."""

    WALK = "walk"
    """Walking (or turning) of its own accord."""
    PAUSE = "pause"
    """Stopped on purpose: hesitating before a turn, or listening."""
    CONTACT = "contact"
    """Stopped after a cane contact, before re-aligning."""
    RECOVER = "recover"
    """Re-aligning (and side-stepping) after a contact or a wait."""
    WAIT = "wait"
    """Stopped at a wall across its path, waiting for an instruction."""
    TO_LIFT = "to_lift"
    """Walking to a connector's door."""
    RIDE = "ride"
    """In an elevator, or on the stairs, between floors."""


class Draws:
    """A walker's random numbers, all from ``rng`` (standard normals drawn in blocks)."""

    __slots__ = ("rng", "z", "zi")

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.z: list[float] = []
        self.zi = 0

    def reset(self, rng: np.random.Generator) -> None:
        """Draw from ``rng`` from now on (dropping the normals buffered from the old one)."""
        self.rng = rng
        self.z, self.zi = [], 0

    def normal(self) -> float:
        """One standard normal."""
        if self.zi >= len(self.z):
            self.z = self.rng.standard_normal(256).tolist()
            self.zi = 0
        z = self.z[self.zi]
        self.zi += 1
        return z

    def lognormal(self, mean: float, sd: float) -> float:
        """A log-normal of ``mean`` and ``sd`` (``mean`` itself when either is not
        positive; a normal is drawn either way)."""
        z = self.normal()
        if sd <= 0.0 or mean <= 0.0:
            return mean
        s2 = math.log1p((sd / mean) ** 2)
        return math.exp(math.log(mean) - 0.5 * s2 + math.sqrt(s2) * z)

    def exponential(self, mean: float) -> float:
        """An exponential of ``mean`` (0 when ``mean`` is not positive; a uniform is drawn
        either way)."""
        u = float(self.rng.random())
        return -mean * math.log1p(-u) if mean > 0.0 else 0.0

    def uniform(self) -> float:
        """One uniform in [0, 1)."""
        return float(self.rng.random())


class Body:
    """The walker's state shared by its parts, at ``(x, y)`` heading ``h`` [rad] on
    ``floor`` of ``grids`` at time ``t`` [s]; ``events`` is its log."""

    __slots__ = (
        "acc",
        "bias",
        "cadence",
        "cfg",
        "distance",
        "events",
        "floor",
        "grid",
        "grids",
        "h",
        "init_sd",
        "listen_s",
        "listen_t",
        "mode",
        "mode_until",
        "noise",
        "omega",
        "phase",
        "reach",
        "ref_x",
        "ref_y",
        "refractory_until",
        "reorient",
        "safe_move_m",
        "slow_factor",
        "slow_from",
        "slow_until",
        "steps",
        "sw_c",
        "sw_s",
        "t",
        "travel_x",
        "travel_y",
        "v",
        "vpref",
        "x",
        "y",
    )

    def __init__(
        self,
        profile: WalkerProfile,
        cfg: WalkerConfig,
        grids: dict[int, Grid],
        x: float,
        y: float,
        h: float,
        floor: int,
        t: float,
    ) -> None:
        p = profile
        self.cfg = cfg
        self.grids = grids
        self.grid = grids[floor]
        self.safe_move_m = self.grid.safe_move_m(cfg.body_radius_m)
        self.events: list[WalkerEvent] = []
        self.x = x
        self.y = y
        self.h = h
        self.floor = floor
        self.t = t
        self.v = 0.0
        self.take_profile(p)
        self.distance = 0.0
        self.steps = 0
        self.phase = 0.0
        self.reorient = True  # the first heel strike adds the initial heading error
        self.mode = WalkerMode.WALK
        self.mode_until = math.inf
        self.refractory_until = -math.inf
        """Until when [s] the cane ignores contacts."""
        self.slow_from = math.inf
        self.slow_until = -math.inf
        self.slow_factor = 1.0
        self.listen_t = math.inf
        """When [s] a scheduled listening pause begins, ..."""
        self.listen_s = 0.0
        """... and how long it lasts [s]."""
        self.ref_x = math.cos(self.h)
        self.ref_y = math.sin(self.h)
        """The direction of travel averaged over about ``cfg.ref_heading_m`` of walking."""
        self.travel_x = self.ref_x
        self.travel_y = self.ref_y
        """The same over about ``cfg.travel_heading_m``."""

    def take_profile(self, p: WalkerProfile) -> None:
        """The constants of gait, veer, cane and turning that come from profile ``p``."""
        self.vpref = p.preferred_speed_mps
        self.cadence = p.cadence_steps_per_s
        self.acc = p.accel_mps2
        self.bias = math.radians(p.veer_bias_deg_per_step)
        self.noise = math.radians(p.veer_noise_deg_per_step)
        self.init_sd = math.radians(p.initial_heading_sd_deg)
        self.reach = p.cane_reach_m
        sw = math.radians(p.cane_sweep_deg)
        self.sw_c = math.cos(sw)
        self.sw_s = math.sin(sw)
        self.omega = math.radians(p.angular_speed_dps)

    def emit(self, t: float, kind: EventKind, **info: Any) -> None:
        """Log a :class:`WalkerEvent` at ``t`` [s]."""
        self.events.append(WalkerEvent(t, kind, info))

    def walk(self) -> None:
        """Back to walking, with no mode timer."""
        self.mode = WalkerMode.WALK
        self.mode_until = math.inf

    def set_floor(self, floor: int) -> None:
        """Move to ``floor`` (its grid)."""
        self.floor = floor
        self.grid = self.grids[floor]
        self.safe_move_m = self.grid.safe_move_m(self.cfg.body_radius_m)

    # ------------------------------------------------------------------ headings walked
    def ref_heading(self) -> float:
        """The heading the walker walked before [rad] (its recent direction of travel)."""
        if self.ref_x * self.ref_x + self.ref_y * self.ref_y < 0.04:
            return self.h
        return math.atan2(self.ref_y, self.ref_x)

    def set_ref(self, h: float) -> None:
        """Take ``h`` [rad] as the heading walked before."""
        self.ref_x, self.ref_y = math.cos(h), math.sin(h)

    def track(self, ux: float, uy: float, d: float) -> None:
        """Walking ``d`` [m] along the unit vector (ux, uy): update the averaged directions
        of travel."""
        cfg = self.cfg
        k = d * (1.0 / cfg.ref_heading_m)
        if k > 1.0:
            k = 1.0
        self.ref_x += k * (ux - self.ref_x)
        self.ref_y += k * (uy - self.ref_y)
        k = d * (1.0 / cfg.travel_heading_m)
        self.travel_x += k * (ux - self.travel_x)
        self.travel_y += k * (uy - self.travel_y)

    # ------------------------------------------------------------------ perception
    def opening(
        self,
        sign: float,
        amount_deg: float,
        free_m: float | None = None,
        ahead_m: float | None = None,
    ) -> bool:
        """Whether a probe from ``ahead_m`` ahead (default ``cfg.opening_ahead_m``) toward
        the turn (``sign`` +1 left, -1 right) finds ``free_m`` (default ``cfg.opening_m``)
        of passable space."""
        cfg = self.cfg
        if free_m is None:
            free_m = cfg.opening_m
        if ahead_m is None:
            ahead_m = cfg.opening_ahead_m
        g = self.grid
        c, s = math.cos(self.h), math.sin(self.h)
        px, py = self.x + ahead_m * c, self.y + ahead_m * s
        a = self.h + sign * math.radians(
            min(max(amount_deg, cfg.opening_min_deg), cfg.opening_max_deg)
        )
        ray = g.ray(px, py, math.cos(a), math.sin(a), free_m, cfg.body_radius_m)
        return ray >= free_m

    def wall_ahead(self) -> bool:
        """Whether walls block the way ahead and +-35 deg to both sides within the cane's
        reach (a wall across the path, not a corner or a ledge)."""
        cfg = self.cfg
        g = self.grid
        r = self.reach + cfg.wall_ahead_extra_m
        side = cfg.wall_ahead_side_rad
        for da in (0.0, side, -side):
            a = self.h + da
            if g.ray(self.x, self.y, math.cos(a), math.sin(a), r) >= r:
                return False
        return True

    def way_on(
        self,
        *,
        prefer: float = 0.0,
        n_dirs: int | None = None,
        ref: float | None = None,
        free_m: float | None = None,
        exclude_ahead_rad: float = 0.0,
        fallback: bool = True,
    ) -> float:
        """Where a walker blocked by a wall goes on by itself [rad]: of ``n_dirs`` (default
        ``cfg.way_dirs``) headings around ``ref`` (default: the heading it walked before),
        the one closest to ``ref`` that leaves ``free_m`` (default ``cfg.way_on_m``) of
        passable space ahead (ties: to the ``prefer`` side, +1 left, -1 right, then the one
        closer to its general direction of travel, then the smaller turn), leaving out those
        within ``exclude_ahead_rad`` of the current heading. It turns back (more than
        ``cfg.reverse_deg`` from ``ref``) only when every other way is blocked. With no way
        free, the freest heading (NaN if not ``fallback``)."""
        cfg = self.cfg
        if n_dirs is None:
            n_dirs = cfg.way_dirs
        if free_m is None:
            free_m = cfg.way_on_m
        body_r = cfg.body_radius_m
        g = self.grid
        r = self.ref_heading() if ref is None else ref
        step = _TWO_PI / n_dirs
        x, y = self.x, self.y
        tx, ty = self.travel_x, self.travel_y
        front = int(cfg.reverse_rad / step + 1e-9)  # headings up to 120 deg from ref
        half = n_dirs // 2
        # the ways ahead first; pressed against a wall, the raster's steps may hide them
        # from a strict ray, so look again more leniently before turning back
        passes = ((0, front, 0.0), (0, front, cfg.ray_tolerance_m), (front + 1, half, 0.0))
        for j0, j1, tol in passes:
            for j in range(j0, j1 + 1):
                best_h, best_key = math.nan, (math.inf, math.inf, math.inf)
                for dh in (0.0,) if j == 0 else (j * step, -j * step):
                    if dh < -math.pi + 1e-9:
                        continue  # the same heading as +pi
                    h = r + dh
                    turn = abs(_wrap(h - self.h))
                    if turn < exclude_ahead_rad:
                        continue
                    c, s = math.cos(h), math.sin(h)
                    key = (
                        0.0 if dh * prefer > 0.0 else 1.0,
                        round(-(c * tx + s * ty), 3),
                        round(turn, 6),
                    )
                    if key < best_key and g.ray(x, y, c, s, free_m, body_r, tol) >= free_m:
                        best_h, best_key = h, key
                if math.isfinite(best_h):
                    return best_h
        if not fallback:
            return math.nan
        return self.freest_heading(exclude_back=False, exclude_ahead_rad=exclude_ahead_rad)

    def freest_heading(self, *, exclude_back: bool, exclude_ahead_rad: float = 0.0) -> float:
        """The heading [rad] with the longest passable ray (``cfg.freest_dirs`` directions;
        ties: the smallest turn), leaving out the back half-quarter or the headings within
        ``exclude_ahead_rad`` of the current one if asked."""
        cfg = self.cfg
        g = self.grid
        n = cfg.freest_dirs
        best_h, best_d, best_turn = self.h, -1.0, math.inf
        for k in range(n):
            dh = _wrap(k * _TWO_PI / n)
            if exclude_back and abs(dh) > 0.75 * math.pi:
                continue
            if abs(dh) < exclude_ahead_rad:
                continue
            h = self.h + dh
            d = g.ray(self.x, self.y, math.cos(h), math.sin(h), cfg.freest_ray_m, cfg.body_radius_m)
            d = round(d, 1)
            if d > best_d or (d == best_d and abs(dh) < best_turn):
                best_h, best_d, best_turn = h, d, abs(dh)
        return best_h
