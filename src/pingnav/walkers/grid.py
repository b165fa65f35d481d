"""The floor rasters a simulated walker feels its way in, as flat arrays for fast look-ups.

:func:`shared_rasters` builds a plan's rasters once and shares them between walkers;
:class:`Grid` answers the walker's questions (clearance at a point, free length of a ray,
whether a segment stays free).
"""

from __future__ import annotations

import math
import weakref
from array import array
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.raster import FloorRaster, floor_rasters

RASTER_RESOLUTION_M = 0.1
"""Cell size of the rasters a walker builds for itself [m]."""


class Grid:
    """A raster's clearance as a flat float array, for scalar look-ups (built once per raster
    by :func:`grid_of`)."""

    __slots__ = ("__weakref__", "clear", "cols", "inv", "res", "rows", "x0", "y0")

    def __init__(self, raster: FloorRaster) -> None:
        c = np.ascontiguousarray(raster.clearance_m, dtype=np.float32)
        self.clear = array("f")
        self.clear.frombytes(c.tobytes())
        self.rows, self.cols = raster.shape
        self.res = float(raster.resolution_m)
        self.inv = 1.0 / self.res
        self.x0, self.y0 = float(raster.origin[0]), float(raster.origin[1])

    def __deepcopy__(self, memo: dict[int, Any]) -> Grid:
        """The grid itself: it never changes, so copies of a walker share it."""
        return self

    def safe_move_m(self, body_radius_m: float) -> float:
        """How long a move [m] between two points of clearance >= ``body_radius_m`` may be
        and still not cross an occupied cell (a point lies within res/sqrt2 of its cell
        centre)."""
        return 2.0 * (body_radius_m - self.res * math.sqrt(2.0))

    def at(self, x: float, y: float) -> float:
        """Clearance [m] at (x, y); 0 in walls and off the grid."""
        fx = (x - self.x0) * self.inv
        fy = (y - self.y0) * self.inv
        if fx < 0.0 or fy < 0.0:
            return 0.0
        c = int(fx)
        r = int(fy)
        if c >= self.cols or r >= self.rows:
            return 0.0
        return self.clear[r * self.cols + c]

    def ray(
        self,
        x: float,
        y: float,
        ux: float,
        uy: float,
        max_m: float,
        min_clear_m: float = 0.0,
        tolerance_m: float = 0.0,
    ) -> float:
        """Distance [m] from (x, y) along the unit vector (ux, uy), up to ``max_m``, that
        stays in free cells with at least ``min_clear_m`` of clearance (or, starting closer
        to a wall than that, no closer than at the start less ``tolerance_m``)."""
        half = 0.5 * self.res
        start = self.at(x, y)
        need = max(min(min_clear_m, start - 1e-6 - tolerance_m), half)
        slack = 1.5 * self.res
        d = 0.0
        while d < max_m:
            c = self.at(x + ux * d, y + uy * d)
            if c < need:
                return d
            step = c - need - slack
            d += step if step > half else half
        return max_m

    def segment_free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Whether the segment stays in free cells (sampled every half cell)."""
        length = math.hypot(x1 - x0, y1 - y0)
        n = max(math.ceil(length / (0.5 * self.res)), 1)
        half = 0.5 * self.res
        for k in range(1, n + 1):
            t = k / n
            if self.at(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t) < half:
                return False
        return True

    def move_free(
        self,
        x0: float,
        y0: float,
        x1: float,
        y1: float,
        length_m: float,
        body_radius_m: float,
        safe_move_m: float,
    ) -> bool:
        """Whether a body of ``body_radius_m`` may move from (x0, y0) to (x1, y1) (``length_m``
        apart): a short move between points with that clearance is free; else the target
        must have that clearance (or no less than the start) and the segment stay free."""
        c1 = self.at(x1, y1)
        if c1 >= body_radius_m and length_m <= safe_move_m and self.at(x0, y0) >= body_radius_m:
            return True
        c0 = self.at(x0, y0)
        return (c1 >= body_radius_m or c1 >= c0) and self.segment_free(x0, y0, x1, y1)


_K = TypeVar("_K")
_V = TypeVar("_V")
_GRIDS: dict[int, tuple[weakref.ref[Any], Any]] = {}
_PLAN_RASTERS: dict[int, tuple[weakref.ref[Any], Any]] = {}


def _cached(
    cache: dict[int, tuple[weakref.ref[Any], Any]], obj: _K, build: Callable[[_K], _V]
) -> _V:
    """``build(obj)``, kept in ``cache`` while ``obj`` lives."""
    key = id(obj)
    hit = cache.get(key)
    if hit is not None and hit[0]() is obj:
        return cast(_V, hit[1])
    value = build(obj)

    def drop(ref: weakref.ref[Any]) -> None:
        if cache.get(key, (None,))[0] is ref:
            del cache[key]

    cache[key] = (weakref.ref(obj, drop), value)
    return value


def grid_of(raster: FloorRaster) -> Grid:
    """The :class:`Grid` of ``raster``, built on first use and shared while it lives."""
    return _cached(_GRIDS, raster, Grid)


def shared_rasters(plan: FloorPlan) -> dict[int, FloorRaster]:
    """The walkers' rasters of ``plan`` (one per floor, :data:`RASTER_RESOLUTION_M`),
    built on first use and shared while the plan lives."""
    return _cached(_PLAN_RASTERS, plan, lambda pl: floor_rasters(pl, RASTER_RESOLUTION_M))
