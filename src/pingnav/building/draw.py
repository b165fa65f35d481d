"""Drawing a floor plan (every floor side by side) with an optional route, to PNG or SVG."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from pingnav.building.model import LANDMARK_TYPES, FloorPlan
from pingnav.building.route import Route
from pingnav.errors import PingnavError
from pingnav.fsio import write_with

FORMATS = (".png", ".svg")
_CMAP = plt.get_cmap("tab20")
_LM_COLOR = {t: _CMAP(i % 20) for i, t in enumerate(LANDMARK_TYPES)}


def draw_plan(
    plan: FloorPlan,
    route: Route | None = None,
    *,
    floors: list[int] | None = None,
    show_beacons: bool = True,
    show_nodes: bool = True,
    title: str | None = None,
) -> Figure:
    """A figure with one panel per floor: free space, walls, obstacles, corridor graph,
    landmarks, beacons and the route (red, start circle, goal star)."""
    levels = floors if floors is not None else list(plan.floors)
    n = len(levels)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 5.5 * rows), squeeze=False)
    for k, level in enumerate(levels):
        ax = axes[k // cols][k % cols]
        _draw_floor(ax, plan, level, route, show_beacons, show_nodes)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    handles = [
        plt.Line2D([], [], marker="o", ls="", color=_LM_COLOR[t], label=t.value.replace("_", " "))
        for t in LANDMARK_TYPES
        if any(lm.type == t for lm in plan.landmarks)
    ]
    if show_beacons and plan.beacons:
        handles.append(
            plt.Line2D([], [], marker="^", ls="", color="tab:purple", ms=4, label="BLE beacon")
        )
    if route is not None:
        handles.append(
            plt.Line2D([], [], color="red", lw=2.5, label=f"route ({route.length_m:.0f} m)")
        )
    ncol = max(1, min(len(handles), 3 * cols + 1))
    legend_rows = math.ceil(len(handles) / ncol) if handles else 0
    height_in = 5.5 * rows
    bottom = min(0.4, (0.25 + 0.22 * legend_rows) / height_in)
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(title or f"{plan.name}: {n} floor(s)")
    fig.tight_layout(rect=(0, bottom, 1, 0.96))
    return fig


def _draw_floor(
    ax: Axes, plan: FloorPlan, level: int, route: Route | None, show_beacons: bool, show_nodes: bool
) -> None:
    floor = plan.floors[level]
    ax.set_facecolor("#555555")
    _patch(ax, floor.free_space, face="#f4f1ea", edge="#333333", lw=0.6)
    for ob in plan.obstacles_on(level):
        _patch(ax, ob.polygon, face="#222222", edge="#222222", lw=0.3)
    for lk in plan.links.values():
        a, b = plan.nodes[lk.start], plan.nodes[lk.end]
        if a.floor != level or b.floor != level:
            continue
        xs, ys = zip(*lk.coords, strict=True)
        ax.plot(xs, ys, color="#4a7ab5", lw=0.8, zorder=2)
    if show_nodes:
        pts = [(nd.x, nd.y) for nd in plan.nodes.values() if nd.floor == level]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.scatter(xs, ys, s=4, color="#1d3f6e", zorder=3)
    for lk in plan.connectors():
        for end in (lk.start, lk.end):
            nd = plan.nodes[end]
            if nd.floor == level:
                ax.scatter(
                    [nd.x], [nd.y], s=40, marker="s", facecolor="none", edgecolor="black", zorder=4
                )
    if show_beacons:
        bs = plan.beacons_on(level)
        if bs:
            ax.scatter(
                [b.x for b in bs], [b.y for b in bs], s=6, marker="^", color="tab:purple", zorder=4
            )
    for lm in plan.landmarks_on(level):
        ax.scatter(
            [lm.x], [lm.y], s=16, color=_LM_COLOR[lm.type], edgecolor="black", lw=0.3, zorder=5
        )
    if route is not None:
        rpts, fl = route.points, route.point_floors
        on = fl == level
        # draw each run of consecutive points on this floor
        start = None
        for i in range(len(rpts) + 1):
            if i < len(rpts) and on[i]:
                start = i if start is None else start
            elif start is not None:
                seg = rpts[start:i]
                ax.plot(seg[:, 0], seg[:, 1], color="red", lw=2.5, zorder=6, solid_capstyle="round")
                start = None
        if route.start.floor == level:
            ax.scatter(
                [route.start.x], [route.start.y], s=70, color="red", edgecolor="white", zorder=7
            )
        if route.goal.floor == level:
            ax.scatter(
                [route.goal.x],
                [route.goal.y],
                s=140,
                marker="*",
                color="red",
                edgecolor="white",
                zorder=7,
            )
        for t in route.turns:
            if t.floor == level:
                ax.annotate(
                    f"{t.kind.value} {t.direction}",
                    (t.x, t.y),
                    fontsize=6,
                    color="darkred",
                    zorder=8,
                )
    minx, miny, maxx, maxy = floor.free_space.bounds
    pad = 3.0
    ax.set_xlim(minx - pad, maxx + pad)
    ax.set_ylim(miny - pad, maxy + pad)
    ax.set_aspect("equal")
    label = f"floor {level}" + (
        f" ({floor.name})" if floor.name and floor.name != f"floor {level}" else ""
    )
    ax.set_title(label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _patch(ax: Axes, geom: BaseGeometry, *, face: str, edge: str, lw: float) -> None:
    polys: list[Polygon]
    if isinstance(geom, Polygon):
        polys = [geom]
    elif isinstance(geom, MultiPolygon):
        polys = list(geom.geoms)
    else:
        polys = [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]
    for poly in polys:
        verts: list[tuple[float, float]] = []
        codes: list[Any] = []
        for ring in (poly.exterior, *poly.interiors):
            cs = list(ring.coords)
            verts.extend(cs)
            codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(cs) - 2) + [MplPath.CLOSEPOLY])
        ax.add_patch(
            PathPatch(MplPath(verts, codes), facecolor=face, edgecolor=edge, lw=lw, zorder=1)
        )


def save_figure(fig: Figure, out: str | Path, *, dpi: int = 130) -> Path:
    """Save to PNG or SVG (by suffix) atomically; close the figure."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        plt.close(fig)
        raise PingnavError(f"output must end in {' or '.join(FORMATS)}", file=out)
    try:
        write_with(out, lambda tmp: fig.savefig(tmp, dpi=dpi))
    finally:
        plt.close(fig)
    return out
