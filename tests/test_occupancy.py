"""ROS map_server occupancy grids as floor plans: reading, polygons, corridor graph."""

from __future__ import annotations

import itertools
import json
import math
import time
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
import shapely
from PIL import Image

from pingnav.building.model import FloorPlan, LinkKind, Node
from pingnav.building.occupancy import (
    clean_free_mask,
    coarsen_mask,
    free_space_polygons,
    is_occupancy_yaml,
    load_occupancy_grid,
    pixel_to_world,
    read_grid,
    read_map_yaml,
    skeleton_graph,
)
from pingnav.errors import MapError

FREE, OCC, UNKNOWN = 254, 0, 205

WILLOW_YAML = Path("maps") / "willow" / "willow-full-0.05.yaml"


# ---------------------------------------------------------------------------- helpers


def write_map(
    folder: Path,
    img: np.ndarray,
    *,
    name: str = "map",
    resolution: float = 0.05,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    extra: str = "",
    suffix: str = ".pgm",
) -> Path:
    """Write ``img`` (uint8, row 0 = top) and a map_server yaml naming it; return the yaml."""
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(folder / f"{name}{suffix}")
    y = folder / f"{name}.yaml"
    y.write_text(
        f"image: {name}{suffix}\nresolution: {resolution}\n"
        f"origin: [{origin[0]}, {origin[1]}, {origin[2]}]\n"
        f"negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"
    )
    return y


def plus_image(size: int = 200, width: int = 40, margin: int = 20) -> np.ndarray:
    """A plus of two corridors ``width`` px wide, centred, arms ending ``margin`` px from
    the image edge; walls everywhere else."""
    img = np.full((size, size), OCC, np.uint8)
    lo = size // 2 - width // 2
    img[lo : lo + width, margin : size - margin] = FREE
    img[margin : size - margin, lo : lo + width] = FREE
    return img


def l_image() -> np.ndarray:
    """An L: a vertical corridor (cols 20-59, rows 20-189) and a horizontal one
    (rows 150-189, cols 20-179), 40 px wide, in a 200 x 200 image."""
    img = np.full((200, 200), OCC, np.uint8)
    img[150:190, 20:180] = FREE
    img[20:190, 20:60] = FREE
    return img


def graph_of(plan: FloorPlan) -> nx.Graph:
    g = nx.Graph()
    g.add_nodes_from(plan.nodes)
    g.add_edges_from((lk.start, lk.end) for lk in plan.links.values())
    return g


def multigraph_degrees(nodes: list[Node], links: list) -> dict[str, int]:
    deg = {n.id: 0 for n in nodes}
    for lk in links:
        deg[lk.start] += 1
        deg[lk.end] += 1
    return deg


def world_of_px(row: float, col: float, h: int, res: float, origin: tuple[float, float]) -> tuple:
    return origin[0] + (col + 0.5) * res, origin[1] + (h - row - 0.5) * res


# ---------------------------------------------------------------------------- yaml


def test_read_map_yaml_resolves_image_and_fills_defaults(tmp_path: Path) -> None:
    sub = tmp_path / "maps"
    sub.mkdir()
    y = sub / "m.yaml"
    y.write_text("image: img/m.png\nresolution: 0.1\norigin: [1.5, -2, 0.25]\n")
    spec = read_map_yaml(y)
    assert spec.image == sub / "img" / "m.png"
    assert spec.resolution_m == pytest.approx(0.1)
    assert spec.origin == (1.5, -2.0, 0.25)
    assert spec.negate is False
    assert spec.mode == "trinary"
    assert spec.occupied_thresh == pytest.approx(0.65)
    assert spec.free_thresh == pytest.approx(0.196)
    # every default is recorded
    joined = " ".join(spec.assumptions)
    for key in ("negate", "occupied_thresh", "free_thresh"):
        assert key in joined


def test_read_map_yaml_reads_explicit_values(tmp_path: Path) -> None:
    y = tmp_path / "m.yml"
    y.write_text(
        "image: /abs/where.pgm\nresolution: 2\norigin: [0, 0, 0]\nnegate: 1\n"
        "occupied_thresh: 0.9\nfree_thresh: 0.1\nmode: Scale\n"
    )
    spec = read_map_yaml(y)
    assert spec.image == Path("/abs/where.pgm")
    assert spec.negate is True
    assert (spec.occupied_thresh, spec.free_thresh, spec.mode) == (0.9, 0.1, "scale")
    assert spec.assumptions == ()


def test_is_occupancy_yaml(tmp_path: Path) -> None:
    good = write_map(tmp_path, plus_image())
    assert is_occupancy_yaml(good)
    no_res = tmp_path / "a.yaml"
    no_res.write_text("image: x.pgm\norigin: [0, 0, 0]\n")
    assert not is_occupancy_yaml(no_res)
    wrong_suffix = tmp_path / "a.txt"
    wrong_suffix.write_text(good.read_text())
    assert not is_occupancy_yaml(wrong_suffix)
    broken = tmp_path / "b.yaml"
    broken.write_text("image: [unclosed\n")
    assert not is_occupancy_yaml(broken)
    listing = tmp_path / "c.yaml"
    listing.write_text("- image\n- resolution\n")
    assert not is_occupancy_yaml(listing)
    assert not is_occupancy_yaml(tmp_path / "missing.yaml")
    assert not is_occupancy_yaml(tmp_path)


# ---------------------------------------------------------------------------- image


def test_read_grid_applies_thresholds_and_negate(tmp_path: Path) -> None:
    # p = (255 - v) / 255: 254 -> 0.004 free; 205 -> 0.196 unknown (not below 0.196);
    # 100 -> 0.61 unknown; 80 -> 0.69 occupied; 0 -> occupied
    row = np.array([[254, 206, 205, 100, 80, 0]], np.uint8)
    y = write_map(tmp_path, row)
    free, unknown = read_grid(read_map_yaml(y))
    assert free.shape == (1, 6)
    assert free.tolist() == [[True, True, False, False, False, False]]
    assert unknown.tolist() == [[False, False, True, True, False, False]]
    # negate: p = v / 255, so dark is free and light occupied
    y.write_text(y.read_text().replace("negate: 0", "negate: 1"))
    free, unknown = read_grid(read_map_yaml(y))
    assert free.tolist() == [[False, False, False, False, False, True]]
    assert unknown.tolist() == [[False, False, False, True, True, False]]


def test_read_grid_keeps_row_zero_at_the_top_and_averages_colour(tmp_path: Path) -> None:
    rgb = np.zeros((3, 2, 3), np.uint8)
    rgb[0, 0] = (255, 255, 255)  # top-left free
    rgb[2, 1] = (255, 255, 240)  # bottom-right: average 250 -> free
    rgb[1, 1] = (255, 0, 0)  # average 85 -> p 0.67 -> occupied
    Image.fromarray(rgb).save(tmp_path / "c.png")
    (tmp_path / "c.yaml").write_text(
        "image: c.png\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    free, unknown = read_grid(read_map_yaml(tmp_path / "c.yaml"))
    assert free.tolist() == [[True, False], [False, False], [False, True]]
    assert not unknown.any()


def test_scale_mode_treats_transparent_pixels_as_unknown(tmp_path: Path) -> None:
    rgba = np.full((1, 3, 4), 255, np.uint8)
    rgba[0, 1, 3] = 0
    Image.fromarray(rgba).save(tmp_path / "a.png")
    base = "image: a.png\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
    base += "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    (tmp_path / "a.yaml").write_text(base + "mode: scale\n")
    free, unknown = read_grid(read_map_yaml(tmp_path / "a.yaml"))
    assert free.tolist() == [[True, False, True]]
    assert unknown.tolist() == [[False, True, False]]
    (tmp_path / "a.yaml").write_text(base + "mode: trinary\n")
    free, _ = read_grid(read_map_yaml(tmp_path / "a.yaml"))
    assert free.all()


# ---------------------------------------------------------------------------- masks


def test_coarsen_mask_is_conservative_and_keeps_lower_left() -> None:
    free = np.ones((5, 7), bool)
    free[4, 0] = False  # bottom-left fine cell
    coarse = coarsen_mask(free, 2)
    # 5 rows pad one at the top, 7 cols pad one at the right
    assert coarse.shape == (3, 4)
    assert not coarse[0].any()  # top row includes the padding row
    assert not coarse[:, 3].any()  # right column includes the padding column
    assert not coarse[2, 0]  # block with the non-free fine cell
    assert coarse[1:, 1:3].all()
    # the lower-left corner (0, 0) of both grids coincides: cell centres agree
    fx, fy = pixel_to_world(np.array([4.0]), np.array([1.0]), 5, 1.0, (0.0, 0.0))
    cx, cy = pixel_to_world(np.array([2.0]), np.array([0.0]), 3, 2.0, (0.0, 0.0))
    assert (float(cx[0]), float(cy[0])) == (1.0, 1.0)
    assert (float(fx[0]), float(fy[0])) == (1.5, 0.5)


def test_clean_free_mask_removes_specks_and_fills_pinholes() -> None:
    res = 0.05  # 400 px per m²; pinhole limit 0.05 m² = 20 px
    free = np.zeros((100, 100), bool)
    free[10:60, 10:60] = True  # 6.25 m²
    free[30:33, 30:33] = False  # 9 px pinhole -> filled
    free[40:46, 40:46] = False  # 36 px obstacle -> kept
    free[80:90, 80:90] = True  # 100 px = 0.25 m² speck -> removed
    out, counts = clean_free_mask(free, res)
    assert counts == {"specks_removed": 1, "holes_filled": 1}
    assert out[30:33, 30:33].all()
    assert not out[40:46, 40:46].any()
    assert not out[80:90, 80:90].any()
    assert out.sum() == 2500 - 36


# ---------------------------------------------------------------------------- polygons


def _agreement(free: np.ndarray, mp: shapely.MultiPolygon, res: float, origin: tuple) -> tuple:
    rows, cols = np.indices(free.shape)
    x, y = pixel_to_world(rows.ravel(), cols.ravel(), free.shape[0], res, origin)
    inside = shapely.contains_xy(mp, x, y)
    f = free.ravel()
    return float(inside[f].mean()), float((~inside[~f]).mean())


def test_free_space_polygon_matches_mask_area_and_cells() -> None:
    rng = np.random.default_rng(7)
    from scipy import ndimage

    field = ndimage.gaussian_filter(rng.standard_normal((160, 220)), 6.0)
    free = field > 0.0
    res, origin = 0.1, (3.0, -4.0)
    mp = free_space_polygons(free, res, origin)
    assert mp.is_valid and not mp.is_empty
    mask_area = free.sum() * res * res
    assert mp.area == pytest.approx(mask_area, rel=0.02)
    free_in, occ_out = _agreement(free, mp, res, origin)
    assert free_in >= 0.99
    assert occ_out >= 0.99


def test_free_space_polygon_assembles_holes_and_islands() -> None:
    free = np.zeros((60, 60), bool)
    free[5:55, 5:55] = True  # shell
    free[15:45, 15:45] = False  # hole
    free[25:35, 25:35] = True  # island inside the hole
    res = 1.0
    mp = free_space_polygons(free, res, (0.0, 0.0), simplify_px=0.0)
    assert len(mp.geoms) == 2
    outer = max(mp.geoms, key=lambda p: p.area)
    island = min(mp.geoms, key=lambda p: p.area)
    assert len(outer.interiors) == 1
    assert len(island.interiors) == 0
    # marching squares cuts 1/8 px² at each of the 4 convex corners of a rectangle
    assert island.area == pytest.approx(100 - 0.5)
    assert outer.area == pytest.approx(2500 - 900 - 0.5 + 0.5, abs=1.0)
    # the island lies in the outer polygon's hole
    assert not outer.intersects(island)
    assert shapely.Polygon(outer.interiors[0]).contains(island)


def test_free_space_polygon_honours_origin_resolution_and_yaw() -> None:
    free = np.zeros((10, 20), bool)
    free[2:8, 4:16] = True
    mp = free_space_polygons(free, 0.5, (100.0, 200.0), simplify_px=0.0)
    minx, miny, maxx, maxy = mp.bounds
    # cols 4..15 -> x from 100 + 4*0.5 = 102 to 100 + 16*0.5 = 108 (outline on cell edges)
    assert (minx, maxx) == pytest.approx((102.0, 108.0))
    # rows 2..7 of 10 -> y from 200 + (10-8)*0.5 = 201 to 200 + (10-2)*0.5 = 204
    assert (miny, maxy) == pytest.approx((201.0, 204.0))
    rot = free_space_polygons(free, 0.5, (100.0, 200.0), yaw=math.pi / 2, simplify_px=0.0)
    rminx, rminy, rmaxx, rmaxy = rot.bounds
    # rotating (u, v) by +90 degrees about the origin: x = ox - v, y = oy + u
    assert (rminx, rmaxx) == pytest.approx((100.0 - 4.0, 100.0 - 1.0))
    assert (rminy, rmaxy) == pytest.approx((202.0, 208.0))
    assert rot.area == pytest.approx(mp.area)


# ---------------------------------------------------------------------------- graph


def test_plus_corridor_gives_one_junction_and_four_ends(tmp_path: Path) -> None:
    res, origin = 0.05, (10.0, -5.0)
    y = write_map(tmp_path, plus_image(), resolution=res, origin=(*origin, 0.0))
    plan = load_occupancy_grid(y)
    nodes, links = list(plan.nodes.values()), list(plan.links.values())
    deg = multigraph_degrees(nodes, links)
    assert sorted(deg.values()) == [1, 1, 1, 1, 4]
    assert len(links) == 4
    # the corridor centre lines: rows/cols 99.5 of the 200 px image
    cx, cy = world_of_px(99.5, 99.5, 200, res, origin)
    hub = next(n for n in nodes if deg[n.id] == 4)
    assert math.hypot(hub.x - cx, hub.y - cy) <= 2 * res
    ends = [n for n in nodes if deg[n.id] == 1]
    for n in ends:
        # each end sits on one of the two centre lines, inside its arm
        assert min(abs(n.x - cx), abs(n.y - cy)) <= 2 * res
        assert math.hypot(n.x - cx, n.y - cy) > 2.5  # arms reach 4 m from the centre
    for lk in links:
        assert lk.kind is LinkKind.WALKWAY
        assert lk.width_m == pytest.approx(2.0, abs=0.1)  # 40 px at 0.05 m
        assert lk.length_m == pytest.approx(shapely.LineString(lk.coords).length)
        a, b = plan.nodes[lk.start], plan.nodes[lk.end]
        assert lk.coords[0] == (a.x, a.y) and lk.coords[-1] == (b.x, b.y)
    # ids are n0.. sorted by (y, x)
    ordered = sorted(nodes, key=lambda n: (n.y, n.x))
    assert [n.id for n in ordered] == [f"n{i}" for i in range(5)]
    prov = plan.provenance
    assert prov["format"] == "ros-map-server"
    assert prov["graph"]["nodes"] == 5 and prov["graph"]["links"] == 4
    json.dumps(prov)


def test_l_corridor_is_one_link_with_a_right_angle(tmp_path: Path) -> None:
    res = 0.05
    y = write_map(tmp_path, l_image(), resolution=res)
    plan = load_occupancy_grid(y)
    deg = multigraph_degrees(list(plan.nodes.values()), list(plan.links.values()))
    ends = [nid for nid, d in deg.items() if d == 1]
    assert len(ends) == 2
    assert all(d in (1, 2) for d in deg.values())
    assert len(plan.nodes) <= 3
    # the centre lines: col 39.5 (vertical arm) and row 169.5 (horizontal arm)
    vx, _ = world_of_px(0, 39.5, 200, res, (0.0, 0.0))
    _, hy = world_of_px(169.5, 0, 200, res, (0.0, 0.0))
    top = max((plan.nodes[e] for e in ends), key=lambda n: n.y)
    right = max((plan.nodes[e] for e in ends), key=lambda n: n.x)
    assert abs(top.x - vx) <= 2 * res and top.y > hy + 3.0
    assert abs(right.y - hy) <= 2 * res and right.x > vx + 3.0
    # walking the graph from one end to the other turns by about 90 degrees
    pts: list[tuple[float, float]] = []
    path = nx.shortest_path(graph_of(plan), top.id, right.id)
    for u, v in itertools.pairwise(path):
        lk = next(k for k in plan.links.values() if {k.start, k.end} == {u, v})
        seg = list(lk.coords) if lk.start == u else list(reversed(lk.coords))
        pts.extend(seg if not pts else seg[1:])
    (x0, y0), (x1, y1) = pts[0], pts[1]
    (x2, y2), (x3, y3) = pts[-2], pts[-1]
    h0 = math.degrees(math.atan2(y1 - y0, x1 - x0))
    h1 = math.degrees(math.atan2(y3 - y2, x3 - x2))
    assert h0 == pytest.approx(-90.0, abs=8.0)  # heading south down the vertical arm
    assert h1 == pytest.approx(0.0, abs=8.0)  # then east along the horizontal arm
    # the bend lies at the corner of the two centre lines
    bend = min(pts, key=lambda p: math.hypot(p[0] - vx, p[1] - hy))
    assert math.hypot(bend[0] - vx, bend[1] - hy) <= 3 * res
    total = sum(lk.length_m for lk in plan.links.values())
    assert total == pytest.approx(math.hypot(top.x - vx, top.y - hy) + (right.x - vx), rel=0.05)


def test_yaw_rotates_the_graph_about_the_origin(tmp_path: Path) -> None:
    img = l_image()
    flat = load_occupancy_grid(write_map(tmp_path / "a", img, origin=(2.0, 3.0, 0.0)))
    yaw = 0.7
    turned = load_occupancy_grid(write_map(tmp_path / "b", img, origin=(2.0, 3.0, yaw)))
    assert len(flat.nodes) == len(turned.nodes)
    c, s = math.cos(yaw), math.sin(yaw)
    want = sorted(
        (
            round(2.0 + c * (n.x - 2.0) - s * (n.y - 3.0), 6),
            round(3.0 + s * (n.x - 2.0) + c * (n.y - 3.0), 6),
        )
        for n in flat.nodes.values()
    )
    got = sorted((round(n.x, 6), round(n.y, 6)) for n in turned.nodes.values())
    assert np.allclose(np.array(got), np.array(want), atol=1e-6)
    assert any("yaw" in a for a in turned.provenance["assumptions"])


def test_ring_corridor_has_no_self_loops_and_its_perimeter() -> None:
    free = np.zeros((200, 200), bool)
    free[20:180, 20:180] = True
    free[60:140, 60:140] = False  # a square ring corridor 40 px wide
    res = 0.05
    nodes, links = skeleton_graph(free, res, (0.0, 0.0))
    assert nodes and links
    assert all(lk.start != lk.end for lk in links)
    g = nx.MultiGraph()
    g.add_nodes_from(n.id for n in nodes)
    g.add_edges_from((lk.start, lk.end) for lk in links)
    assert nx.is_connected(g)
    assert nx.cycle_basis(nx.Graph(g)) or len(links) >= 2  # a loop survives
    # centre line: a square of side 120 px (rows/cols 39.5 .. 159.5) = 6 m, perimeter 24 m
    total = sum(lk.length_m for lk in links)
    assert total == pytest.approx(24.0, rel=0.05)


def test_short_spurs_are_pruned(tmp_path: Path) -> None:
    img = np.full((160, 300), OCC, np.uint8)
    img[60:100, 20:280] = FREE  # corridor: y 3-5 m (centre 4), x 1-14 m
    img[100:112, 140:160] = FREE  # alcove: x 7-8 m, 0.6 m deep below the corridor
    img[0:60, 60:80] = FREE  # recess: x 3-4 m, 3 m deep above the corridor
    y = write_map(tmp_path, img)

    def branches(plan: FloorPlan) -> tuple[list[Node], list[Node]]:
        deg = multigraph_degrees(list(plan.nodes.values()), list(plan.links.values()))
        ends = [plan.nodes[n] for n, d in deg.items() if d == 1]
        return [n for n in ends if n.y < 3.2], [n for n in ends if n.y > 4.8]

    raw = load_occupancy_grid(y, min_spur_m=0.0)
    below, above = branches(raw)
    assert len(below) == 1 and 7.0 < below[0].x < 8.0  # the alcove's branch, unpruned
    assert raw.provenance["graph"]["pruned_spurs"] == 0

    plan = load_occupancy_grid(y, min_spur_m=1.5)
    below, above = branches(plan)
    assert below == []  # the alcove's branch is pruned
    assert len(above) == 1 and 3.0 < above[0].x < 4.0 and above[0].y > 7.0  # recess kept
    assert plan.provenance["graph"]["pruned_spurs"] >= 1
    deg = multigraph_degrees(list(plan.nodes.values()), list(plan.links.values()))
    assert sorted(deg.values()) == [1, 1, 1, 3]  # corridor ends, recess end, one tee
    xs = sorted(plan.nodes[n].x for n, d in deg.items() if d == 1 and plan.nodes[n].y < 4.2)
    assert xs[0] < 2.5 and xs[-1] > 12.5


def test_loading_is_deterministic(tmp_path: Path) -> None:
    y = write_map(tmp_path, plus_image())
    a, b = load_occupancy_grid(y), load_occupancy_grid(y)
    assert a.nodes == b.nodes
    assert a.links == b.links


def test_large_image_is_coarsened_and_stays_connected(tmp_path: Path) -> None:
    img = np.full((4000, 5000), OCC, np.uint8)
    for r in (500, 2000, 3500):
        img[r - 50 : r + 50, 300:4700] = FREE  # 2 m wide corridors at 0.02 m/px
    for c in (300, 2500, 4700):
        img[450:3550, c - 50 : c + 50] = FREE
    img[1000:1400, 1000:1100] = UNKNOWN
    y = write_map(tmp_path, img, resolution=0.02, origin=(-10.0, 5.0, 0.0))
    t0 = time.perf_counter()
    plan = load_occupancy_grid(y, max_side_px=2000)
    elapsed = time.perf_counter() - t0
    prov = plan.provenance
    assert prov["resolution_m"] == pytest.approx(0.02)
    assert prov["working_resolution_m"] == pytest.approx(0.06)  # ceil(5000 / 2000) = 3
    assert prov["image_size_px"] == [5000, 4000]
    assert any("coarsened by 3" in a for a in prov["assumptions"])
    g = graph_of(plan)
    assert nx.is_connected(g)
    deg = dict(g.degree())
    assert sorted(deg.values()) == [3, 3, 3, 3, 4]  # centre cross and four tees
    # centre of the middle crossing: col 2499.5, row 1999.5 at 0.02 m/px
    cx, cy = world_of_px(1999.5, 2499.5, 4000, 0.02, (-10.0, 5.0))
    hub = next(plan.nodes[n] for n, d in deg.items() if d == 4)
    assert math.hypot(hub.x - cx, hub.y - cy) < 0.15
    # area: 3 x 88 m x 2 m + 3 x 62 m x 2 m - 9 x 4 m² overlaps
    assert plan.floors[1].free_space.area == pytest.approx(3 * 176 + 3 * 124 - 36, rel=0.03)
    assert elapsed < 60.0


# ---------------------------------------------------------------------------- Willow


@pytest.fixture(scope="module")
def willow(shared_data: Path) -> FloorPlan:
    y = shared_data / WILLOW_YAML
    if not y.is_file():
        pytest.skip(f"{y} is absent from the shared data")
    return load_occupancy_grid(y)


@pytest.mark.shared_data
def test_willow_loads_quickly(shared_data: Path) -> None:
    y = shared_data / WILLOW_YAML
    if not y.is_file():
        pytest.skip(f"{y} is absent from the shared data")
    assert is_occupancy_yaml(y)
    t0 = time.perf_counter()
    plan = load_occupancy_grid(y)
    assert time.perf_counter() - t0 < 30.0
    assert plan.name == "willow-full-0.05"
    assert plan.provenance["working_resolution_m"] == pytest.approx(0.05)
    assert plan.provenance["image_size_px"] == [1165, 945]


@pytest.mark.shared_data
def test_willow_graph_is_connected_and_in_free_space(willow: FloorPlan) -> None:
    g = graph_of(willow)
    assert nx.is_connected(g)
    assert len(willow.nodes) >= 50
    assert len(willow.links) >= 50
    assert all(willow.is_free(n.x, n.y, 1) for n in willow.nodes.values())
    # link centre lines stay in free space too (allowing a pixel at simplified corners)
    fs = willow.floors[1].free_space.buffer(0.05)
    assert all(fs.covers(shapely.LineString(lk.coords)) for lk in willow.links.values())
    # the office is 58 x 47 m: its corridors and rooms' centre lines add up to hundreds of
    # metres, not thousands
    total = sum(lk.length_m for lk in willow.links.values())
    assert 300.0 < total < 2000.0
    assert willow.provenance["graph"]["total_length_m"] == pytest.approx(total, abs=0.01)
    widths = [lk.width_m for lk in willow.links.values()]
    assert min(widths) >= 0.6
    assert 0.9 < float(np.median(widths)) < 4.0
    json.dumps(willow.provenance)


@pytest.mark.shared_data
def test_willow_polygon_agrees_with_the_mask(willow: FloorPlan, shared_data: Path) -> None:
    spec = read_map_yaml(shared_data / WILLOW_YAML)
    free, unknown = read_grid(spec)
    assert free.shape == (945, 1165)
    assert 0.2 < unknown.mean() < 0.8
    cleaned, _ = clean_free_mask(free, spec.resolution_m)
    mp = willow.floors[1].free_space
    assert mp.area == pytest.approx(cleaned.sum() * 0.05**2, rel=0.02)
    free_in, occ_out = _agreement(cleaned, mp, 0.05, (0.0, 0.0))
    assert free_in >= 0.99
    assert occ_out >= 0.99
    # the office spans about 58 x 47 m
    minx, miny, maxx, maxy = mp.bounds
    assert maxx - minx == pytest.approx(58.0, abs=3.0)
    assert maxy - miny == pytest.approx(47.0, abs=3.0)


@pytest.mark.shared_data
def test_willow_route_between_far_nodes(willow: FloorPlan) -> None:
    from pingnav.building.route import plan_route

    nodes = list(willow.nodes.values())
    xy = np.array([(n.x, n.y) for n in nodes])
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    i, j = np.unravel_index(int(np.argmax(d)), d.shape)
    a, b = nodes[int(i)], nodes[int(j)]
    route = plan_route(willow, a.id, b.id)
    assert route.length_m >= float(d[i, j]) - 1e-6
    assert route.length_m > 30.0
    assert route.nodes[0] == a.id and route.nodes[-1] == b.id
    # a point end, snapped onto the nearest link
    pt = plan_route(willow, f"{a.x + 0.1},{a.y}", b.id)
    assert pt.length_m > 30.0


# ---------------------------------------------------------------------------- bad input


def _expect_error(path: Path, *words: str) -> MapError:
    with pytest.raises(MapError) as info:
        load_occupancy_grid(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg
    for w in words:
        assert w in msg, msg
    return info.value


def _yaml(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD_TAIL = "origin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


def test_unparseable_yaml(tmp_path: Path) -> None:
    err = _expect_error(_yaml(tmp_path, "image: [unclosed\nresolution: 0.05\n"), "not valid YAML")
    assert err.item is not None and err.item.startswith("line")


def test_yaml_that_is_not_a_mapping(tmp_path: Path) -> None:
    _expect_error(_yaml(tmp_path, "- image\n- resolution\n"), "not a map_server yaml")


def test_missing_yaml_file(tmp_path: Path) -> None:
    _expect_error(tmp_path / "nowhere.yaml", "does not exist")


@pytest.mark.parametrize("key", ["image", "resolution"])
def test_missing_required_key(tmp_path: Path, key: str) -> None:
    Image.fromarray(plus_image()).save(tmp_path / "m.pgm")
    lines = {"image": "image: m.pgm\n", "resolution": "resolution: 0.05\n"}
    text = "".join(v for k, v in lines.items() if k != key) + GOOD_TAIL
    err = _expect_error(_yaml(tmp_path, text), key, "missing")
    assert err.item == key


@pytest.mark.parametrize("value", ["0", "-0.05", "abc", ".nan"])
def test_bad_resolution(tmp_path: Path, value: str) -> None:
    Image.fromarray(plus_image()).save(tmp_path / "m.pgm")
    err = _expect_error(
        _yaml(tmp_path, f"image: m.pgm\nresolution: {value}\n" + GOOD_TAIL), "resolution"
    )
    assert err.item == "resolution"


def test_missing_image_names_the_image(tmp_path: Path) -> None:
    y = _yaml(tmp_path, "image: maps/absent.pgm\nresolution: 0.05\n" + GOOD_TAIL)
    _expect_error(y, str(tmp_path / "maps" / "absent.pgm"), "does not exist")


def test_corrupt_image(tmp_path: Path) -> None:
    (tmp_path / "m.pgm").write_bytes(b"this is not an image at all\x00\x01")
    y = _yaml(tmp_path, "image: m.pgm\nresolution: 0.05\n" + GOOD_TAIL)
    _expect_error(y, "cannot read image", str(tmp_path / "m.pgm"))


def test_truncated_image(tmp_path: Path) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5\n100 100\n255\n" + bytes(50))
    y = _yaml(tmp_path, "image: m.pgm\nresolution: 0.05\n" + GOOD_TAIL)
    _expect_error(y, "cannot read image", "m.pgm")


@pytest.mark.parametrize("fill", [OCC, UNKNOWN])
def test_image_without_free_space(tmp_path: Path, fill: int) -> None:
    y = write_map(tmp_path, np.full((50, 50), fill, np.uint8))
    err = _expect_error(y, "no free space")
    assert err.item == "image"


def test_free_space_only_in_specks(tmp_path: Path) -> None:
    img = np.full((50, 50), OCC, np.uint8)
    img[10:20, 10:20] = FREE  # 0.25 m²
    _expect_error(write_map(tmp_path, img), "no free space")


def test_free_space_too_narrow_for_the_graph(tmp_path: Path) -> None:
    img = np.full((60, 400), OCC, np.uint8)
    img[20:30, 20:380] = FREE  # 0.5 m wide: nothing is 0.3 m from both walls
    err = _expect_error(write_map(tmp_path, img), "wide enough")
    assert err.item == "graph"


@pytest.mark.parametrize(
    ("occ", "free", "item", "word"),
    [
        ("1.5", "0.196", "occupied_thresh", "between 0 and 1"),
        ("0.65", "-0.1", "free_thresh", "between 0 and 1"),
        ("0.5", "0.5", "free_thresh", "below occupied_thresh"),
        ("0.3", "0.6", "free_thresh", "below occupied_thresh"),
        ("high", "0.196", "occupied_thresh", "number"),
    ],
)
def test_bad_thresholds(tmp_path: Path, occ: str, free: str, item: str, word: str) -> None:
    Image.fromarray(plus_image()).save(tmp_path / "m.pgm")
    y = _yaml(
        tmp_path,
        f"image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
        f"occupied_thresh: {occ}\nfree_thresh: {free}\n",
    )
    err = _expect_error(y, item, word)
    assert err.item == item


@pytest.mark.parametrize(
    ("line", "item"),
    [
        ("mode: fuzzy\n", "mode"),
        ("negate: 2\n", "negate"),
        ("origin: [1, 2, 3, 4]\n", "origin"),
        ("origin: here\n", "origin"),
    ],
)
def test_bad_optional_keys(tmp_path: Path, line: str, item: str) -> None:
    Image.fromarray(plus_image()).save(tmp_path / "m.pgm")
    tail = "".join(ln + "\n" for ln in GOOD_TAIL.splitlines() if not ln.startswith(item))
    err = _expect_error(_yaml(tmp_path, "image: m.pgm\nresolution: 0.05\n" + tail + line), item)
    assert err.item == item
