"""The corridor graph of an occupancy grid's free space (:func:`skeleton_graph`): the
free space kept ``clearance_m`` from walls is skeletonized, traced into nodes and edges,
pruned of spurs, merged at junctions and kept to its largest connected part."""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from shapely.geometry import LineString
from skimage.morphology import skeletonize

from pingnav.building.model import Link, LinkKind, Node
from pingnav.building.occupancy_grid import (
    _EIGHT,
    MIN_WIDTH_M,
    BoolArray,
    pixel_to_world,
)
from pingnav.errors import MapError

# ---------------------------------------------------------------------------- graph


@dataclass
class GraphStats:
    """What :func:`skeleton_graph` did: pruned spurs and loops, merged junctions."""

    skeleton_px: int = 0
    pruned_spurs: int = 0
    pruned_loops: int = 0
    merged_junctions: int = 0
    dropped_parts: int = 0


@dataclass
class _Edge:
    a: int
    b: int
    pts: list[tuple[float, float]]
    """(row, col) pixel positions from node a to node b, both ends included."""
    pix: list[int]
    """Skeleton pixels along the edge (for widths)."""

    def length_px(self) -> float:
        arr = np.asarray(self.pts)
        return float(np.hypot(*np.diff(arr, axis=0).T).sum()) if len(arr) > 1 else 0.0

    def oriented(self, start: int) -> tuple[list[tuple[float, float]], list[int]]:
        """Points and pixels read from node ``start``."""
        if self.a == start:
            return list(self.pts), list(self.pix)
        return self.pts[::-1], self.pix[::-1]


class _PixGraph:
    """A small multigraph of skeleton nodes (pixel positions) and traced edges."""

    def __init__(self) -> None:
        self.pos: dict[int, tuple[float, float]] = {}
        self.edges: dict[int, _Edge] = {}
        self._next_node = 0
        self._next_edge = 0

    def add_node(self, pos: tuple[float, float]) -> int:
        k = self._next_node
        self._next_node += 1
        self.pos[k] = pos
        return k

    def add_edge(self, e: _Edge) -> int:
        k = self._next_edge
        self._next_edge += 1
        self.edges[k] = e
        return k

    def incidence(self) -> dict[int, list[int]]:
        """Node -> incident edge ids (a self-loop appears twice)."""
        inc: dict[int, list[int]] = {n: [] for n in self.pos}
        for k, e in self.edges.items():
            inc[e.a].append(k)
            inc[e.b].append(k)
        return inc

    def merge_degree_two(self) -> None:
        """Join the two edges at every node of degree 2 (other than a lone self-loop)."""
        inc = self.incidence()
        for n in sorted(inc):
            ks = inc[n]
            if len(ks) != 2 or ks[0] == ks[1]:
                continue
            e1, e2 = self.edges[ks[0]], self.edges[ks[1]]
            u = e1.b if e1.a == n else e1.a
            w = e2.b if e2.a == n else e2.a
            p1, x1 = e1.oriented(u)
            p2, x2 = e2.oriented(n)
            del self.edges[ks[0]], self.edges[ks[1]]
            del self.pos[n], inc[n]
            k = self.add_edge(_Edge(u, w, p1 + p2[1:], x1 + x2))
            inc[u][inc[u].index(ks[0])] = k
            inc[w][inc[w].index(ks[1])] = k

    def components(self) -> list[set[int]]:
        """Connected parts (node ids), largest first (ties: smallest id)."""
        g = nx.Graph()
        g.add_nodes_from(self.pos)
        g.add_edges_from((e.a, e.b) for e in self.edges.values())
        return sorted((set(c) for c in nx.connected_components(g)), key=lambda c: (-len(c), min(c)))


def _trace_skeleton(skel: BoolArray) -> _PixGraph:
    """Trace an 8-connected one-pixel skeleton into nodes (ends, junction clusters) and
    edges (pixel chains)."""
    sp = np.pad(skel, 1, constant_values=False)
    idx = np.full(sp.shape, -1, dtype=np.int64)
    rr, cc = np.nonzero(sp)
    n = len(rr)
    idx[rr, cc] = np.arange(n)
    src: list[NDArray[np.int64]] = []
    dst: list[NDArray[np.int64]] = []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        j = idx[rr + dr, cc + dc]
        ok = j >= 0
        if dr and dc:
            # a diagonal step is redundant where an orthogonal two-step path exists
            ok &= ~(sp[rr + dr, cc] | sp[rr, cc + dc])
        src.append(np.nonzero(ok)[0])
        dst.append(j[ok])
    a = np.concatenate(src)
    b = np.concatenate(dst)
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, j in zip(a.tolist(), b.tolist(), strict=True):
        adj[i].append(j)
        adj[j].append(i)
    deg = np.array([len(x) for x in adj], dtype=np.int64)
    prow = (rr - 1).astype(np.float64)
    pcol = (cc - 1).astype(np.float64)

    g = _PixGraph()
    node_of = np.full(n, -1, dtype=np.int64)
    # junction clusters: adjacent pixels of degree >= 3 make one node at their centroid
    junction = deg >= 3
    for start in np.nonzero(junction)[0].tolist():
        if node_of[start] >= 0:
            continue
        members = [start]
        node_of[start] = -2
        stack = [start]
        while stack:
            p = stack.pop()
            for q in adj[p]:
                if junction[q] and node_of[q] == -1:
                    node_of[q] = -2
                    members.append(q)
                    stack.append(q)
        k = g.add_node((float(prow[members].mean()), float(pcol[members].mean())))
        node_of[members] = k
    for p in np.nonzero(deg <= 1)[0].tolist():
        node_of[p] = g.add_node((float(prow[p]), float(pcol[p])))

    visited: set[tuple[int, int]] = set()

    def walk(p: int, q: int) -> None:
        path = [p]
        prev, cur = p, q
        visited.add((min(p, q), max(p, q)))
        while node_of[cur] < 0:
            path.append(cur)
            nb = adj[cur]
            nxt = nb[0] if nb[0] != prev else nb[1]
            visited.add((min(cur, nxt), max(cur, nxt)))
            prev, cur = cur, nxt
        path.append(cur)
        na, nb_ = int(node_of[p]), int(node_of[cur])
        inner = path[1:-1]
        pts = [g.pos[na], *((float(prow[i]), float(pcol[i])) for i in inner), g.pos[nb_]]
        g.add_edge(_Edge(na, nb_, pts, inner or [p, cur]))

    for p in np.nonzero(node_of >= 0)[0].tolist():
        for q in adj[p]:
            if node_of[q] >= 0 and node_of[q] == node_of[p]:
                continue
            if (min(p, q), max(p, q)) in visited:
                continue
            walk(p, q)
    # pure cycles (no end or junction): a node at their first pixel
    for p in range(n):
        if node_of[p] < 0 and (min(p, adj[p][0]), max(p, adj[p][0])) not in visited:
            node_of[p] = g.add_node((float(prow[p]), float(pcol[p])))
            walk(p, adj[p][0])
    return g


def _prune(g: _PixGraph, spur_px: float, merge_px: float, stats: GraphStats) -> None:
    """Remove short spurs and tiny loops and contract short junction-to-junction links,
    until nothing changes."""
    while True:
        changed = False
        inc = g.incidence()
        deg = {n: len(ks) for n, ks in inc.items()}
        # spurs: an edge from a junction (degree >= 3) to an end (degree 1)
        remove: set[int] = set()
        for n in sorted(inc):
            if deg[n] < 3:
                continue
            spurs = []
            for k in inc[n]:
                e = g.edges[k]
                other = e.b if e.a == n else e.a
                if other != n and deg[other] == 1:
                    length = e.length_px()
                    if length < spur_px:
                        spurs.append((length, k))
            if not spurs:
                continue
            spurs.sort()
            if len(spurs) == deg[n]:
                spurs = spurs[:-1]  # never strip a junction bare: keep its longest spur
            remove.update(k for _, k in spurs)
        for k in remove:
            e = g.edges.pop(k)
            end = e.b if deg[e.b] == 1 else e.a
            g.pos.pop(end, None)
        stats.pruned_spurs += len(remove)
        changed |= bool(remove)
        # tiny self-loops hanging off a node with other links
        inc = g.incidence()
        for k, e in list(g.edges.items()):
            if e.a == e.b and len(inc[e.a]) > 2 and e.length_px() < 2.0 * spur_px:
                del g.edges[k]
                inc[e.a] = [x for x in inc[e.a] if x != k]
                stats.pruned_loops += 1
                changed = True
        g.merge_degree_two()
        # short links between two junctions: one junction at their midpoint
        inc = g.incidence()
        for k, e in sorted(g.edges.items(), key=lambda kv: kv[1].length_px()):
            if e.a == e.b or len(inc[e.a]) < 3 or len(inc[e.b]) < 3:
                continue
            if e.length_px() >= merge_px:
                break
            _contract(g, k)
            stats.merged_junctions += 1
            changed = True
            break
        if not changed:
            return


def _contract(g: _PixGraph, k: int) -> None:
    e = g.edges.pop(k)
    u, v = e.a, e.b
    mid = ((g.pos[u][0] + g.pos[v][0]) / 2.0, (g.pos[u][1] + g.pos[v][1]) / 2.0)
    g.pos[u] = mid
    del g.pos[v]
    for other in g.edges.values():
        if other.a == v:
            other.a = u
        if other.b == v:
            other.b = u
        if other.a == u:
            other.pts[0] = mid
        if other.b == u:
            other.pts[-1] = mid


def _split_self_loops(g: _PixGraph) -> None:
    """Links may not start and end at one node: split every self-loop at its middle."""
    for k, e in list(g.edges.items()):
        if e.a != e.b:
            continue
        arr = np.asarray(e.pts)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(arr, axis=0).T))])
        i = int(np.argmin(np.abs(cum - cum[-1] / 2.0)))
        i = min(max(i, 1), len(e.pts) - 2) if len(e.pts) >= 3 else 0
        if i == 0:
            del g.edges[k]  # a degenerate loop of two points
            continue
        mid = g.add_node(e.pts[i])
        j = max(1, min(len(e.pix) - 1, round(len(e.pix) * i / max(1, len(e.pts) - 1))))
        del g.edges[k]
        g.add_edge(_Edge(e.a, mid, e.pts[: i + 1], e.pix[:j] or e.pix))
        g.add_edge(_Edge(mid, e.b, e.pts[i:], e.pix[j:] or e.pix))


def skeleton_graph(
    free: BoolArray,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    clearance_m: float = 0.3,
    min_spur_m: float = 1.5,
    yaw: float = 0.0,
    floor: int = 1,
) -> tuple[list[Node], list[Link]]:
    """The corridor graph of the free cells of ``free`` (row 0 = top) in the map frame.

    Cells at least ``clearance_m`` metres from the nearest non-free cell (or the image
    edge) are usable; the largest 8-connected usable region is skeletonized and traced;
    end branches shorter than ``min_spur_m`` metres are pruned. Nodes are ``n0, n1, ...``
    sorted by (y, x); links ``l0, ...`` are walkways whose ``width_m`` is twice the median
    wall distance along them (at least 0.6 m). Raises :class:`MapError` (item ``graph``)
    when no cell is usable.
    """
    nodes, links, _ = _skeleton_graph(
        free,
        resolution_m,
        origin_xy,
        clearance_m=clearance_m,
        min_spur_m=min_spur_m,
        yaw=yaw,
        floor=floor,
    )
    return nodes, links


def _skeleton_graph(
    free: BoolArray,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    clearance_m: float,
    min_spur_m: float,
    yaw: float,
    floor: int,
) -> tuple[list[Node], list[Link], GraphStats]:
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2 or not free.any():
        raise MapError("no free space", item="graph")
    h = free.shape[0]
    res = resolution_m
    # distance from each cell centre to the nearest non-free cell's edge, in metres
    edt = ndimage.distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1]
    wall_m = np.where(free, np.maximum(edt - 0.5, 0.0) * res, 0.0)
    usable = free & (wall_m >= clearance_m - 1e-9)
    if not usable.any():
        widest = 2.0 * float(wall_m.max())
        raise MapError(
            f"no free space is wide enough for the corridor graph: the widest place is "
            f"{widest:.2f} m, walkers keep {clearance_m} m from walls",
            item="graph",
        )
    labels, n = ndimage.label(usable, structure=_EIGHT)
    if n > 1:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        usable = labels == int(np.argmax(sizes))
    skel = np.asarray(skeletonize(usable), dtype=bool)
    stats = GraphStats(skeleton_px=int(skel.sum()))
    g = _trace_skeleton(skel)
    spur_px = min_spur_m / res
    merge_px = max(2.5, 0.5 * clearance_m / res)
    _prune(g, spur_px, merge_px, stats)
    comps = g.components()
    if len(comps) > 1:
        keep = comps[0]
        stats.dropped_parts = len(comps) - 1
        for k, e in list(g.edges.items()):
            if e.a not in keep:
                del g.edges[k]
        for nid in list(g.pos):
            if nid not in keep:
                del g.pos[nid]
    _split_self_loops(g)

    # world coordinates, deterministic ids
    keys = list(g.pos)
    pr = np.array([g.pos[k][0] for k in keys])
    pc = np.array([g.pos[k][1] for k in keys])
    wx, wy = pixel_to_world(pr, pc, h, res, origin_xy, yaw)
    order = sorted(range(len(keys)), key=lambda i: (round(float(wy[i]), 9), round(float(wx[i]), 9)))
    rank = {keys[i]: r for r, i in enumerate(order)}
    nodes = [Node(f"n{r}", float(wx[i]), float(wy[i]), floor) for r, i in enumerate(order)]
    skel_r, skel_c = np.nonzero(skel)
    wall_at = wall_m[skel_r, skel_c]
    raw_links: list[tuple[int, int, tuple[tuple[float, float], ...], float]] = []
    for e in g.edges.values():
        ra, rb = rank[e.a], rank[e.b]
        pts = e.pts if ra <= rb else e.pts[::-1]
        arr = np.asarray(pts)
        lx, ly = pixel_to_world(arr[:, 0], arr[:, 1], h, res, origin_xy, yaw)
        # keep the end points exactly on their nodes
        na, nb = nodes[min(ra, rb)], nodes[max(ra, rb)]
        lx[0], ly[0], lx[-1], ly[-1] = na.x, na.y, nb.x, nb.y
        line = LineString(np.column_stack([lx, ly])).simplify(res, preserve_topology=False)
        coords = tuple((float(x), float(y)) for x, y in line.coords)
        if len(coords) < 2:
            coords = ((na.x, na.y), (nb.x, nb.y))
        widths = wall_at[np.asarray(e.pix, dtype=np.int64)] if e.pix else np.array([])
        width = max(MIN_WIDTH_M, 2.0 * float(np.median(widths))) if widths.size else MIN_WIDTH_M
        raw_links.append((min(ra, rb), max(ra, rb), coords, width))
    raw_links.sort(key=lambda t: (t[0], t[1], len(t[2]), t[2]))
    links = [
        Link(
            id=f"l{i}",
            start=f"n{a}",
            end=f"n{b}",
            kind=LinkKind.WALKWAY,
            coords=coords,
            length_m=float(LineString(coords).length),
            width_m=round(width, 3),
        )
        for i, (a, b, coords, width) in enumerate(raw_links)
    ]
    return nodes, links, stats
