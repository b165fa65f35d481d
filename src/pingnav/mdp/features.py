"""Ego-centric surroundings features: obstacle occupancy and landmark types in polar bins.

As in the paper's state ``s^O = [o, l]``: around each pose, ``n_sectors`` orientation
sectors (8, each 45 deg wide, sector 0 centred straight ahead, counting
counter-clockwise: sector 2 is the walker's left, 6 the right) times ``len(ring_edges_m)
- 1`` distance rings (3: 0-1, 1-2, 2-4 m by default). ``o[b] = 1`` when an obstacle or
wall lies in bin ``b``; ``l[b, t] = 1`` when a landmark of type ``t``
(:data:`~pingnav.building.model.LANDMARK_TYPES` order) lies in bin ``b``. Bin index is
``sector * n_rings + ring``.

How it is computed, for speed (the planner asks for thousands of poses per decision):
each floor is rasterized once (cells of ``raster_m``); for every walkable cell and every
ray direction (``heading_step_deg`` apart) the rings where the ray meets an occupied
cell are precomputed, and OR-ed over the rays of a sector. A query then is a table look-up
per sector at the pose's cell and heading (rounded to ``heading_step_deg``). Obstacle
bins are therefore exact up to the raster cell and the heading step. Landmark bins are
exact: they are computed from the landmarks' coordinates (the ``max_landmarks`` nearest
of each cell are considered). A pose outside the walkable space (in a wall, off the map)
has every obstacle bin set.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from pingnav.building.model import LANDMARK_TYPES, FloorPlan
from pingnav.building.raster import FloorRaster


@dataclass(frozen=True)
class EgoBins:
    """The polar bins and the precision of their computation."""

    n_sectors: int = 8
    """Orientation sectors around the walker, sector 0 centred straight ahead."""
    ring_edges_m: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0)
    """Distance ring edges [m], from the walker outwards."""
    raster_m: float = 0.2
    """Cell size of the floor raster [m]."""
    heading_step_deg: float = 5.0
    """Ray spacing and heading rounding [deg]; must divide the sector width."""
    max_landmarks: int = 8
    """Landmarks considered per cell (the nearest ones within the outer ring)."""

    def __post_init__(self) -> None:
        width = 360.0 / self.n_sectors
        k = width / self.heading_step_deg
        if abs(k - round(k)) > 1e-9 or k < 1:
            raise ValueError("heading_step_deg must divide the sector width")
        edges = self.ring_edges_m
        if len(edges) < 2 or edges[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(edges)):
            raise ValueError("ring_edges_m must start at 0 and increase")
        if self.n_sectors * (len(edges) - 1) > 32:
            raise ValueError("at most 32 bins (sectors x rings)")

    @property
    def n_rings(self) -> int:
        return len(self.ring_edges_m) - 1

    @property
    def n_bins(self) -> int:
        return self.n_sectors * self.n_rings

    @property
    def n_dirs(self) -> int:
        return round(360.0 / self.heading_step_deg)

    @property
    def rays_per_sector(self) -> int:
        return round(360.0 / self.n_sectors / self.heading_step_deg)


@dataclass
class _FloorTable:
    origin: np.ndarray  # (2,) x, y of cell (0, 0)'s lower-left corner [m]
    shape: tuple[int, int]  # rows (y), cols (x)
    cell_index: np.ndarray  # (rows, cols) int32: row in tables, -1 outside walkable space
    packed: np.ndarray  # (n_dom, n_dirs) uint32: all bins' bits for a heading bucket
    lm_xy: np.ndarray  # (n_lm + 1, 2); the last row is a far-away sentinel
    lm_type: np.ndarray  # (n_lm + 1,) int
    lm_near: np.ndarray  # (n_dom, max_landmarks) int32 indices into lm_xy


@dataclass
class EgoFeatures:
    """Ego-centric features of a :class:`FloorPlan`; floor tables are built on first use."""

    plan: FloorPlan
    bins: EgoBins = field(default_factory=EgoBins)
    _tables: dict[int, _FloorTable] = field(default_factory=dict, init=False, repr=False)

    @property
    def n_landmark_types(self) -> int:
        return len(LANDMARK_TYPES)

    @property
    def size(self) -> int:
        """Length of one encoded feature vector: obstacle bins, then landmark bins x types."""
        return self.bins.n_bins * (1 + self.n_landmark_types)

    # ------------------------------------------------------------------ queries
    def obstacle_bins(
        self, x: np.ndarray, y: np.ndarray, heading_rad: np.ndarray, floor: np.ndarray | int
    ) -> np.ndarray:
        """Obstacle occupancy, ``N x n_bins`` bool, for poses given as arrays of length N."""
        x, y, h, f = _as_batch(x, y, heading_rad, floor)
        out = np.ones((len(x), self.bins.n_bins), dtype=bool)
        for level, sel in _by_floor(f):
            if level not in self.plan.floors:
                continue
            table = self.table(level)
            out[sel] = self._obstacles_on(table, x[sel], y[sel], h[sel])
        return out

    def landmark_bins(
        self, x: np.ndarray, y: np.ndarray, heading_rad: np.ndarray, floor: np.ndarray | int
    ) -> np.ndarray:
        """Landmark types per bin, ``N x n_bins x n_types`` bool."""
        x, y, h, f = _as_batch(x, y, heading_rad, floor)
        out = np.zeros((len(x), self.bins.n_bins, self.n_landmark_types), dtype=bool)
        for level, sel in _by_floor(f):
            if level not in self.plan.floors:
                continue
            table = self.table(level)
            out[sel] = self._landmarks_on(table, x[sel], y[sel], h[sel])
        return out

    def encode(
        self, x: np.ndarray, y: np.ndarray, heading_rad: np.ndarray, floor: np.ndarray | int
    ) -> np.ndarray:
        """``N x size`` float32: obstacle bins then landmark bins (bin-major, type-minor)."""
        x, y, h, f = _as_batch(x, y, heading_rad, floor)
        n = len(x)
        out = np.zeros((n, self.size), dtype=np.float32)
        nb = self.bins.n_bins
        out[:, :nb] = 1.0
        for level, sel in _by_floor(f):
            if level not in self.plan.floors:
                continue
            table = self.table(level)
            out[sel, :nb] = self._obstacles_on(table, x[sel], y[sel], h[sel])
            out[sel, nb:] = self._landmarks_on(table, x[sel], y[sel], h[sel]).reshape(
                -1, nb * self.n_landmark_types
            )
        return out

    # ------------------------------------------------------------------ internals
    def _cells(self, t: _FloorTable, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        res = self.bins.raster_m
        col = np.floor((x - t.origin[0]) / res).astype(np.int64)
        row = np.floor((y - t.origin[1]) / res).astype(np.int64)
        rows, cols = t.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        idx = np.full(len(x), -1, dtype=np.int64)
        idx[inside] = t.cell_index[row[inside], col[inside]]
        return idx

    def _obstacles_on(
        self, t: _FloorTable, x: np.ndarray, y: np.ndarray, h: np.ndarray
    ) -> np.ndarray:
        b = self.bins
        idx = self._cells(t, x, y)
        ok = idx >= 0
        hb = np.rint(h / math.radians(b.heading_step_deg)).astype(np.int64) % b.n_dirs
        packed = np.full(len(x), 0xFFFFFFFF, dtype="<u4")
        packed[ok] = t.packed[idx[ok], hb[ok]]
        bits = np.unpackbits(packed.view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")
        return bits[:, : b.n_bins].view(bool)

    def _landmarks_on(
        self, t: _FloorTable, x: np.ndarray, y: np.ndarray, h: np.ndarray
    ) -> np.ndarray:
        b = self.bins
        n = len(x)
        out = np.zeros((n, b.n_bins, self.n_landmark_types), dtype=bool)
        if len(t.lm_xy) == 1:
            return out
        idx = self._cells(t, x, y)
        ok = np.nonzero(idx >= 0)[0]
        near = t.lm_near[idx[ok]]  # (k, M), sentinel = n_lm
        r, m = np.nonzero(near < len(t.lm_xy) - 1)
        if len(r) == 0:
            return out
        pose = ok[r]
        lm = near[r, m]
        dx = t.lm_xy[lm, 0] - x[pose]
        dy = t.lm_xy[lm, 1] - y[pose]
        dist = np.hypot(dx, dy)
        rel = np.arctan2(dy, dx) - h[pose]
        width = 2.0 * math.pi / b.n_sectors
        sector = np.floor((rel + width / 2.0) / width).astype(np.int64) % b.n_sectors
        edges = np.asarray(b.ring_edges_m)
        ring = np.searchsorted(edges, dist, side="right") - 1
        keep = dist < edges[-1]
        out[pose[keep], (sector * b.n_rings + ring)[keep], t.lm_type[lm[keep]]] = True
        return out

    def table(self, level: int) -> _FloorTable:
        """The precomputed look-up tables of one floor (built on first use)."""
        if level not in self._tables:
            self._tables[level] = self._build(level)
        return self._tables[level]

    def _build(self, level: int) -> _FloorTable:
        b = self.bins
        res = b.raster_m
        r_max = b.ring_edges_m[-1]
        raster = FloorRaster.from_plan(self.plan, level, res)
        origin = np.array(raster.origin)
        rows, cols = raster.shape
        cx = origin[0] + (np.arange(cols) + 0.5) * res
        cy = origin[1] + (np.arange(rows) + 0.5) * res
        free = raster.free
        occupied = ~free
        pad = math.ceil(r_max / res) + 2
        occ_p = np.pad(occupied, pad, constant_values=True)
        dom_rows, dom_cols = np.nonzero(free)
        n_dom = len(dom_rows)
        cell_index = np.full((rows, cols), -1, dtype=np.int32)
        cell_index[dom_rows, dom_cols] = np.arange(n_dom, dtype=np.int32)
        # ring bits of every ray direction at every walkable cell
        step = res / 2.0
        radii = np.arange(step / 2.0, r_max, step)
        ring_of = np.searchsorted(np.asarray(b.ring_edges_m), radii, side="right") - 1
        ray_masks = np.zeros((b.n_dirs, n_dom), dtype=np.uint8)
        for d in range(b.n_dirs):
            theta = math.radians(d * b.heading_step_deg)
            offs = np.stack(
                [np.rint(radii * math.sin(theta) / res), np.rint(radii * math.cos(theta) / res)],
                axis=1,
            ).astype(np.int64)
            seen: set[tuple[int, int, int]] = set()
            acc = np.zeros(n_dom, dtype=np.uint8)
            for (dr, dc), k in zip(offs.tolist(), ring_of.tolist(), strict=True):
                key = (dr, dc, k)
                if key in seen:
                    continue
                seen.add(key)
                hit = occ_p[pad + dr + dom_rows, pad + dc + dom_cols]
                acc |= hit.astype(np.uint8) << np.uint8(k)
            ray_masks[d] = acc
        half = b.rays_per_sector // 2
        sector = np.zeros_like(ray_masks)
        for o in range(-half, b.rays_per_sector - half):
            sector |= np.roll(ray_masks, -o, axis=0)
        # pack every sector's ring bits for each heading bucket: bit = sector * n_rings + ring
        packed = np.zeros((n_dom, b.n_dirs), dtype="<u4")
        for j in range(b.n_sectors):
            rolled = np.roll(sector, -j * b.rays_per_sector, axis=0)  # [hb] -> dir hb + j*rays
            packed |= rolled.T.astype("<u4") << np.uint32(j * b.n_rings)
        # landmarks
        lms = self.plan.landmarks_on(level)
        lm_xy = np.array([[lm.x, lm.y] for lm in lms] + [[1e12, 1e12]], dtype=float)
        type_index = {t: i for i, t in enumerate(LANDMARK_TYPES)}
        lm_type = np.array([type_index[lm.type] for lm in lms] + [0], dtype=np.int64)
        m = b.max_landmarks
        lm_near = np.full((n_dom, m), len(lms), dtype=np.int32)
        if lms and n_dom:
            tree = cKDTree(lm_xy[:-1])
            centres = np.stack([cx[dom_cols], cy[dom_rows]], axis=1)
            k = min(m, len(lms))
            _, nn = tree.query(centres, k=k, distance_upper_bound=r_max + res)
            nn = np.asarray(nn).reshape(n_dom, k)
            lm_near[:, :k] = np.where(nn >= len(lms), len(lms), nn)
        return _FloorTable(origin, (rows, cols), cell_index, packed, lm_xy, lm_type, lm_near)


def _as_batch(
    x: np.ndarray, y: np.ndarray, h: np.ndarray, f: np.ndarray | int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    xa = np.atleast_1d(np.asarray(x, dtype=float))
    ya = np.atleast_1d(np.asarray(y, dtype=float))
    ha = np.atleast_1d(np.asarray(h, dtype=float))
    fa = np.broadcast_to(np.atleast_1d(np.asarray(f, dtype=np.int64)), xa.shape)
    if not (xa.shape == ya.shape == ha.shape) or xa.ndim != 1:
        raise ValueError("x, y and heading_rad must be 1-D arrays of one length")
    return xa, ya, ha, fa


def _by_floor(f: np.ndarray) -> list[tuple[int, np.ndarray | slice]]:
    """Poses grouped by floor: (floor, selection); a whole one-floor batch is one slice."""
    if len(f) == 0:
        return []
    if f[0] == f[-1] and (f == f[0]).all():
        return [(int(f[0]), slice(None))]
    levels = np.unique(f)
    return [(int(lv), np.nonzero(f == lv)[0]) for lv in levels]
