"""Floor rasters: a floor's walkable space as a boolean grid, for fast vectorized queries
(is a point free, does a straight step cross a wall, distance to the nearest wall)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from scipy.ndimage import distance_transform_edt

from pingnav.building.model import FloorPlan


@dataclass(frozen=True)
class FloorRaster:
    """Walkable cells of one floor. Cell (row, col) covers
    ``[x0 + col*res, x0 + (col+1)*res) x [y0 + row*res, y0 + (row+1)*res)``; a cell is free
    when its centre lies inside the floor's free space and outside every obstacle.
    Everything outside the grid is occupied."""

    level: int
    origin: tuple[float, float]
    resolution_m: float
    free: np.ndarray  # (rows, cols) bool

    @classmethod
    def from_plan(cls, plan: FloorPlan, level: int, resolution_m: float = 0.1) -> FloorRaster:
        walk = plan.walkable(level)
        res = resolution_m
        minx, miny, maxx, maxy = walk.bounds
        x0 = math.floor(minx / res) * res - res
        y0 = math.floor(miny / res) * res - res
        cols = math.ceil((maxx - x0) / res) + 2
        rows = math.ceil((maxy - y0) / res) + 2
        cx = x0 + (np.arange(cols) + 0.5) * res
        cy = y0 + (np.arange(rows) + 0.5) * res
        gx, gy = np.meshgrid(cx, cy)
        shapely.prepare(walk)
        free = shapely.contains_xy(walk, gx, gy)
        free.setflags(write=False)
        return cls(level, (float(x0), float(y0)), res, free)

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.free.shape
        return int(rows), int(cols)

    def cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of points (arrays of one shape)."""
        res = self.resolution_m
        col = np.floor((np.asarray(x) - self.origin[0]) / res).astype(np.int64)
        row = np.floor((np.asarray(y) - self.origin[1]) / res).astype(np.int64)
        rows, cols = self.free.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        return row, col, inside

    def is_free(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Whether each point is walkable (bool array of the points' shape)."""
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
        row, col, inside = self.cell(xa, ya)
        out = np.zeros(np.broadcast(xa, ya).shape, dtype=bool)
        out[inside] = self.free[row[inside], col[inside]]
        return out

    def segment_free(
        self,
        x0: np.ndarray,
        y0: np.ndarray,
        x1: np.ndarray,
        y1: np.ndarray,
        *,
        step_m: float | None = None,
    ) -> np.ndarray:
        """Whether each straight segment stays in walkable cells (sampled every half cell)."""
        step = step_m or self.resolution_m / 2.0
        x0, y0, x1, y1 = (np.asarray(v, dtype=float) for v in (x0, y0, x1, y1))
        length = np.hypot(x1 - x0, y1 - y0)
        n = max(int(np.ceil(float(np.max(length, initial=0.0)) / step)), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        shape = (*x0.shape, n + 1)
        px = x0[..., None] + (x1 - x0)[..., None] * t
        py = y0[..., None] + (y1 - y0)[..., None] * t
        return np.asarray(self.is_free(px.reshape(shape), py.reshape(shape)).all(axis=-1))

    @cached_property
    def clearance_m(self) -> np.ndarray:
        """Per cell, the distance [m] from its centre to the nearest occupied cell centre."""
        d = distance_transform_edt(np.pad(self.free, 1, constant_values=False))[1:-1, 1:-1]
        return np.asarray(d, dtype=float) * self.resolution_m

    def clearance_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Distance to the nearest wall or obstacle at each point (0 outside free space)."""
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
        row, col, inside = self.cell(xa, ya)
        out = np.zeros(np.broadcast(xa, ya).shape, dtype=float)
        out[inside] = self.clearance_m[row[inside], col[inside]]
        return out


def floor_rasters(plan: FloorPlan, resolution_m: float = 0.1) -> dict[int, FloorRaster]:
    """One raster per floor of ``plan``."""
    return {lv: FloorRaster.from_plan(plan, lv, resolution_m) for lv in plan.levels}
