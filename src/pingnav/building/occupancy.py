"""Occupancy grids in ROS ``map_server`` form (a yaml beside a PGM/PNG image) as a
:class:`~pingnav.building.model.FloorPlan`, with the corridor graph extracted from the
free space automatically.

The yaml names ``image`` (relative to the yaml), ``resolution`` (metres per pixel),
``origin`` ``[x, y, yaw]`` (metres, metres, radians: the pose of the lower-left corner of
the image), ``negate`` (0/1), ``occupied_thresh`` and ``free_thresh`` (occupancy
probabilities, 0-1) and optionally ``mode`` (``trinary``, the default, ``scale`` or
``raw``). A pixel's occupancy is ``p = (255 - value) / 255`` (``value / 255`` when
``negate`` is 1): ``p > occupied_thresh`` is occupied, ``p < free_thresh`` is free and
anything else is unknown. Unknown is never free.

Image row 0 is the top of the map. Pixel ``(row, col)`` of an ``H``-row image has its
centre at ``u = (col + 0.5) * res``, ``v = (H - row - 0.5) * res`` metres from the lower-left
corner, and at ``origin_xy + R(yaw) @ (u, v)`` in the map frame.

Pipeline (:func:`load_occupancy_grid`): read the masks (:func:`read_map_yaml`,
:func:`read_grid`); coarsen images larger than ``max_side_px`` (:func:`coarsen_mask`);
remove free specks and fill pinholes (:func:`clean_free_mask`); trace the free space
outline (:func:`free_space_polygons`); skeletonize the free space kept ``clearance_m``
from walls into the corridor graph (:func:`skeleton_graph`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from skimage.measure import find_contours

from pingnav.building.model import Floor, FloorPlan, as_multipolygon
from pingnav.building.occupancy_grid import (
    DEFAULT_FREE_THRESH,
    DEFAULT_OCCUPIED_THRESH,
    MAX_HOLE_AREA_M2,
    MIN_FREE_AREA_M2,
    MIN_WIDTH_M,
    MODES,
    BoolArray,
    FloatArray,
    GridSpec,
    clean_free_mask,
    coarsen_mask,
    is_occupancy_yaml,
    pixel_to_world,
    read_grid,
    read_map_yaml,
)
from pingnav.building.skeleton import GraphStats, _skeleton_graph, skeleton_graph
from pingnav.errors import MapError, PingnavError

__all__ = [
    "DEFAULT_FREE_THRESH",
    "DEFAULT_OCCUPIED_THRESH",
    "MAX_HOLE_AREA_M2",
    "MIN_FREE_AREA_M2",
    "MIN_WIDTH_M",
    "MODES",
    "GraphStats",
    "GridSpec",
    "clean_free_mask",
    "coarsen_mask",
    "free_space_polygons",
    "is_occupancy_yaml",
    "load_occupancy_grid",
    "pixel_to_world",
    "read_grid",
    "read_map_yaml",
    "skeleton_graph",
]

# ---------------------------------------------------------------------------- polygons


def free_space_polygons(
    free: BoolArray,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    yaw: float = 0.0,
    simplify_px: float = 0.5,
) -> MultiPolygon:
    """The free cells of ``free`` as polygons in the map frame (metres).

    Outlines are traced by marching squares halfway between cell centres (free cells are
    4-connected: cells touching only at a corner are not joined), shells and holes are
    told apart by their winding, each hole goes into the smallest shell around it, and the
    result is made valid and simplified by ``simplify_px`` pixels. Empty when nothing is free.
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2 or not free.any():
        return MultiPolygon()
    h = free.shape[0]
    padded = np.pad(free, 1, constant_values=False).astype(np.float64)
    # fully_connected="low": non-free cells are 8-connected, free cells 4-connected.
    contours = find_contours(padded, 0.5, fully_connected="low", positive_orientation="high")
    shells: list[FloatArray] = []
    holes: list[FloatArray] = []
    for rc in contours:
        if len(rc) < 4:
            continue
        rows = rc[:, 0] - 1.0
        cols = rc[:, 1] - 1.0
        # winding in pixel space (x = col, y = -row): > 0 counter-clockwise
        x, y = cols, -rows
        area2 = float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))
        if area2 == 0.0:
            continue
        wx, wy = pixel_to_world(rows, cols, h, resolution_m, origin_xy, yaw)
        ring = np.column_stack([wx, wy])
        # positive_orientation="high": free space lies on the left of every contour, so
        # shells wind counter-clockwise and holes clockwise.
        (shells if area2 > 0 else holes).append(ring)
    if not shells:
        return MultiPolygon()
    shell_polys = [Polygon(r) for r in shells]
    hole_lists: list[list[FloatArray]] = [[] for _ in shells]
    if holes:
        tree = shapely.STRtree(shell_polys)
        pts = shapely.points(np.array([r[0] for r in holes]))
        hole_idx, shell_idx = tree.query(pts, predicate="within")
        areas = shapely.area(np.array(shell_polys, dtype=object))
        best: dict[int, int] = {}
        for hi, si in zip(hole_idx.tolist(), shell_idx.tolist(), strict=True):
            if hi not in best or areas[si] < areas[best[hi]]:
                best[hi] = si
        for hi, si in best.items():
            hole_lists[si].append(holes[hi])
    polys = [
        Polygon(shell, hls) if hls else shell_polys[i]
        for i, (shell, hls) in enumerate(zip(shells, hole_lists, strict=True))
    ]
    geom = MultiPolygon(polys)
    if simplify_px > 0:
        geom = geom.simplify(simplify_px * resolution_m, preserve_topology=True)
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    return as_multipolygon(geom)


# ---------------------------------------------------------------------------- loader


def load_occupancy_grid(
    yaml_path: str | Path,
    *,
    floor: int = 1,
    max_side_px: int = 2000,
    name: str | None = None,
    clearance_m: float = 0.3,
    min_spur_m: float = 1.5,
) -> FloorPlan:
    """Load a map_server occupancy grid as a one-floor :class:`FloorPlan`.

    Images with a side over ``max_side_px`` pixels are block-reduced by the smallest
    integer factor that brings them within it (a coarse cell is free only when all its
    cells are). Free space is cleaned (specks under 1 m² removed, pinholes under 0.05 m²
    filled), traced into polygons and skeletonized into the corridor graph
    (see :func:`skeleton_graph`; ``clearance_m`` and ``min_spur_m`` in metres). Every
    problem raises :class:`MapError` naming the file, the item and the problem.
    """
    src = str(yaml_path)
    spec = read_map_yaml(yaml_path)
    free, unknown = read_grid(spec)
    h, w = free.shape
    if not free.any():
        raise MapError(
            f"no free space: no pixel of image {spec.image.name} has an occupancy below "
            f"free_thresh {spec.free_thresh}",
            file=src,
            item="image",
        )
    assumptions = list(spec.assumptions)
    assumptions.append("unknown cells (occupancy between the thresholds) are not free")
    if spec.origin[2] != 0.0:
        assumptions.append(f"map rotated by origin yaw {spec.origin[2]} rad about the origin")
    factor = 1
    if max_side_px < 1:
        raise MapError(
            f"max_side_px must be positive, not {max_side_px}", file=src, item="max_side_px"
        )
    if max(h, w) > max_side_px:
        factor = math.ceil(max(h, w) / max_side_px)
        free = coarsen_mask(free, factor)
        assumptions.append(
            f"image {w} x {h} px coarsened by {factor}: a coarse cell is free only when all "
            f"{factor * factor} of its cells are"
        )
    work_res = spec.resolution_m * factor
    free, cleaned = clean_free_mask(free, work_res)
    assumptions.append(
        f"free patches under {MIN_FREE_AREA_M2} m² removed ({cleaned['specks_removed']}), "
        f"pinholes under {MAX_HOLE_AREA_M2} m² filled ({cleaned['holes_filled']})"
    )
    if not free.any():
        raise MapError(
            f"no free space: every free patch is smaller than {MIN_FREE_AREA_M2} m²",
            file=src,
            item="image",
        )
    origin_xy = (spec.origin[0], spec.origin[1])
    yaw = spec.origin[2]
    free_space = free_space_polygons(free, work_res, origin_xy, yaw=yaw)
    if free_space.is_empty:
        raise MapError("no free space: the free cells trace to no polygon", file=src, item="image")
    try:
        nodes, links, stats = _skeleton_graph(
            free,
            work_res,
            origin_xy,
            clearance_m=clearance_m,
            min_spur_m=min_spur_m,
            yaw=yaw,
            floor=floor,
        )
    except PingnavError as exc:
        raise exc.with_file(src) from None
    assumptions.append(
        f"corridor graph: skeleton of the largest region of free space at least "
        f"{clearance_m} m from walls; end branches under {min_spur_m} m pruned; "
        f"widths are twice the median wall distance (at least {MIN_WIDTH_M} m)"
    )
    if stats.dropped_parts:
        assumptions.append(f"{stats.dropped_parts} graph part(s) cut off from the main one dropped")
    total = float(sum(lk.length_m for lk in links))
    provenance: dict[str, Any] = {
        "format": "ros-map-server",
        "source": src,
        "image": str(spec.image),
        "image_size_px": [int(w), int(h)],
        "resolution_m": float(spec.resolution_m),
        "working_resolution_m": float(work_res),
        "coarsen_factor": int(factor),
        "origin": [float(v) for v in spec.origin],
        "negate": bool(spec.negate),
        "occupied_thresh": float(spec.occupied_thresh),
        "free_thresh": float(spec.free_thresh),
        "mode": spec.mode,
        "unknown_fraction": round(float(unknown.mean()), 6),
        "free_area_m2": round(float(free_space.area), 3),
        "assumptions": assumptions,
        "graph": {
            "nodes": len(nodes),
            "links": len(links),
            "pruned_spurs": int(stats.pruned_spurs),
            "pruned_loops": int(stats.pruned_loops),
            "merged_junctions": int(stats.merged_junctions),
            "skeleton_px": int(stats.skeleton_px),
            "total_length_m": round(total, 3),
            "clearance_m": float(clearance_m),
            "min_spur_m": float(min_spur_m),
        },
    }
    return FloorPlan.create(
        name if name is not None else Path(yaml_path).stem,
        [Floor(floor, free_space)],
        nodes,
        links,
        provenance=provenance,
        source=src,
    )
