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
class _JointTables:
    """The obstacle tables of several floors side by side, for batches of mixed floors:
    one pass of look-ups over all the poses instead of one per floor."""

    levels: np.ndarray  # (k,) int64, increasing
    origin: np.ndarray  # (k, 2)
    rows: np.ndarray  # (k,) int64
    cols: np.ndarray  # (k,) int64
    cell_base: np.ndarray  # (k,) int64: where each floor's cells start in ``cells``
    cells: np.ndarray  # (sum rows * cols,) int32: row in ``packed``, -1 outside walkable space
    packed: np.ndarray  # (sum n_dom, n_dirs) <u4; each floor's table is a view of its rows


@dataclass
class EgoFeatures:
    """Ego-centric features of a :class:`FloorPlan`; floor tables are built on first use."""

    plan: FloorPlan
    bins: EgoBins = field(default_factory=EgoBins)
    _tables: dict[int, _FloorTable] = field(default_factory=dict, init=False, repr=False)
    _joint: _JointTables | None = field(default=None, init=False, repr=False, compare=False)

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
        level = _single_floor(f)
        if level is None:  # mixed floors (or no pose): one pass over the joint tables
            return self._unpack(self._packed_joint(x, y, h, f))
        if level not in self.plan.floors:
            return np.ones((len(x), self.bins.n_bins), dtype=bool)
        return self._unpack(self._packed_on(self.table(level), x, y, h))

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
        if t.cell_index.size == 0:
            return np.full(len(x), -1, dtype=np.int64)
        res = self.bins.raster_m
        col = np.floor((x - t.origin[0]) / res).astype(np.int64)
        row = np.floor((y - t.origin[1]) / res).astype(np.int64)
        rows, cols = t.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        # one flat look-up (cell 0 stands in for the poses off the raster, then -1)
        flat = np.where(inside, row * cols + col, 0)
        return np.where(inside, t.cell_index.reshape(-1)[flat], np.int64(-1))

    def _packed_on(self, t: _FloorTable, x: np.ndarray, y: np.ndarray, h: np.ndarray) -> np.ndarray:
        """The packed obstacle bits (``<u4``, bit = bin) of poses on one floor; all bits
        are set outside the walkable space."""
        b = self.bins
        if len(t.packed) == 0:  # nothing walkable on this floor
            return np.full(len(x), 0xFFFFFFFF, dtype="<u4")
        idx = self._cells(t, x, y)
        ok = idx >= 0
        hb = np.rint(h / math.radians(b.heading_step_deg)).astype(np.int64) % b.n_dirs
        got = t.packed.reshape(-1)[np.where(ok, idx, 0) * b.n_dirs + hb]
        return np.where(ok, got, np.uint32(0xFFFFFFFF)).astype("<u4", copy=False)

    def _packed_joint(
        self, x: np.ndarray, y: np.ndarray, h: np.ndarray, f: np.ndarray
    ) -> np.ndarray:
        """:meth:`_packed_on` for poses on any floors at once (all bits set for the poses on
        floors the plan does not have)."""
        b = self.bins
        j, k, known = self._joint_for(f)
        if j is None or j.cells.size == 0 or len(j.packed) == 0:
            return np.full(len(x), 0xFFFFFFFF, dtype="<u4")
        # the cell arithmetic of _cells, with each pose's floor's origin and shape
        col = np.floor((x - j.origin[k, 0]) / b.raster_m).astype(np.int64)
        row = np.floor((y - j.origin[k, 1]) / b.raster_m).astype(np.int64)
        cols = j.cols[k]
        inside = known & (row >= 0) & (row < j.rows[k]) & (col >= 0) & (col < cols)
        flat = np.where(inside, j.cell_base[k] + row * cols + col, 0)
        idx = np.where(inside, j.cells[flat], np.int32(-1))
        ok = idx >= 0
        hb = np.rint(h / math.radians(b.heading_step_deg)).astype(np.int64) % b.n_dirs
        got = j.packed.reshape(-1)[np.where(ok, idx, 0) * np.int64(b.n_dirs) + hb]
        return np.where(ok, got, np.uint32(0xFFFFFFFF)).astype("<u4", copy=False)

    def _joint_for(self, f: np.ndarray) -> tuple[_JointTables | None, np.ndarray, np.ndarray]:
        """The joint tables holding every floor of ``f`` that the plan has (joined anew
        when one is missing), each pose's slot in them and whether its floor is there."""
        j = self._joint
        if j is not None:
            k, known = _slots(j.levels, f)
            if known.all():
                return j, k, known
            have = set(j.levels.tolist())
        else:
            known = np.zeros(len(f), dtype=bool)
            have = set()
        missing = ({int(v) for v in np.unique(f[~known])} & set(self.plan.floors)) - have
        if missing:
            j = self._join(have | missing)
        if j is None:
            return None, np.zeros(len(f), dtype=np.int64), known
        k, known = _slots(j.levels, f)
        return j, k, known

    def _join(self, levels: set[int]) -> _JointTables:
        """Join the tables of ``levels`` (at least one; built if needed); the floor tables'
        ``packed`` become views of the joint one, so the tables are held once."""
        order = sorted(levels)
        tables = [self.table(lv) for lv in order]
        sizes = [t.shape[0] * t.shape[1] for t in tables]
        n_dom = [len(t.packed) for t in tables]
        dom_base = np.concatenate([[0], np.cumsum(n_dom)[:-1]]).astype(np.int64)
        cells = np.concatenate(
            [
                np.where(t.cell_index >= 0, t.cell_index + base, -1).reshape(-1)
                for t, base in zip(tables, dom_base, strict=True)
            ]
        ).astype(np.int32)
        packed = np.concatenate([t.packed for t in tables])
        for t, base, n in zip(tables, dom_base, n_dom, strict=True):
            t.packed = packed[base : base + n]
        self._joint = _JointTables(
            levels=np.asarray(order, dtype=np.int64),
            origin=np.array([t.origin for t in tables], dtype=float).reshape(-1, 2),
            rows=np.array([t.shape[0] for t in tables], dtype=np.int64),
            cols=np.array([t.shape[1] for t in tables], dtype=np.int64),
            cell_base=np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
            cells=cells,
            packed=packed,
        )
        return self._joint

    def _unpack(self, packed: np.ndarray) -> np.ndarray:
        """``N x n_bins`` bool from packed bits."""
        bits = np.unpackbits(packed.view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")
        return bits[:, : self.bins.n_bins].view(bool)

    def _obstacles_on(
        self, t: _FloorTable, x: np.ndarray, y: np.ndarray, h: np.ndarray
    ) -> np.ndarray:
        return self._unpack(self._packed_on(t, x, y, h))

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
    fa = np.atleast_1d(np.asarray(f, dtype=np.int64))
    if fa.shape != xa.shape:
        fa = np.broadcast_to(fa, xa.shape)
    if not (xa.shape == ya.shape == ha.shape) or xa.ndim != 1:
        raise ValueError("x, y and heading_rad must be 1-D arrays of one length")
    return xa, ya, ha, fa


def _single_floor(f: np.ndarray) -> int | None:
    """The floor of a batch whose poses are all on one floor; None when mixed or empty."""
    if len(f) and f[0] == f[-1] and (f == f[0]).all():
        return int(f[0])
    return None


def _slots(levels: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each floor's index in the increasing ``levels`` and whether it is one of them."""
    k = np.minimum(np.searchsorted(levels, f), len(levels) - 1)
    return k, levels[k] == f


def _by_floor(f: np.ndarray) -> list[tuple[int, np.ndarray | slice]]:
    """Poses grouped by floor: (floor, selection); a whole one-floor batch is one slice."""
    if len(f) == 0:
        return []
    if f[0] == f[-1] and (f == f[0]).all():
        return [(int(f[0]), slice(None))]
    lo, hi = int(f.min()), int(f.max())
    if hi - lo < 1024:  # floor numbers are small: count them rather than sort
        levels = np.flatnonzero(np.bincount(f - lo)) + lo
    else:
        levels = np.unique(f)
    return [(int(lv), np.flatnonzero(f == lv)) for lv in levels]
