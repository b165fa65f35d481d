"""The HULOP MapService importer: the real CMU map (English keys), HULOP's own sample
(Japanese keys), small synthetic maps for the mapping rules, and malformed input."""

from __future__ import annotations

import copy
import json
import math
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from shapely.geometry import LineString, Point

from pingnav.building.graph import connected_components
from pingnav.building.hulop import OBSTACLE_RADIUS_M, is_hulop_file, load_hulop
from pingnav.building.model import DEFAULT_WIDTH_M, FloorPlan, LandmarkType, LinkKind
from pingnav.errors import MapError

DANGLING = {
    "EDITOR_link_1555092608788",
    "EDITOR_link_1555092616219",
    "EDITOR_link_1554925018944",
    "EDITOR_link_1495224008213",
    "EDITOR_link_1497843793554",
    "EDITOR_link_1555117754506",
    "EDITOR_link_1555512270212",
}
"""The 7 links of the CMU map whose nodes node_map.json lacks."""


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def cmu(cmu_dir: Path) -> FloorPlan:
    return load_hulop(cmu_dir)


@pytest.fixture(scope="module")
def cmu_raw_links(cmu_dir: Path) -> dict[str, dict[str, Any]]:
    feats = json.loads((cmu_dir / "features.json").read_text(encoding="utf-8"))
    return {f["properties"]["link_id"]: f for f in feats if "link_id" in f["properties"]}


@pytest.fixture(scope="module")
def sample_dir(shared_data: Path) -> Path:
    d = shared_data / "maps" / "hulop-sample"
    if not (d / "MapData-sample.geojson").is_file():
        pytest.skip(f"{d}/MapData-sample.geojson is absent from the shared data")
    return d


# --------------------------------------------------------------------------- CMU (real)


def test_cmu_floors_and_nodes(cmu: FloorPlan) -> None:
    assert cmu.levels == tuple(range(1, 10))
    assert len(cmu.nodes) == 2760  # the largest connected part
    assert all(f.name == f"floor {f.level}" for f in cmu.floors.values())
    assert cmu.name == "cmu-hulop"
    prov = cmu.provenance
    assert prov["format"] == "hulop-en"
    assert prov["projection"].startswith("+proj=aeqd ")
    lon0, lat0 = prov["centre_lon_lat"]
    assert -79.95 < lon0 < -79.94 and 40.44 < lat0 < 40.45  # CMU campus
    assert f"+lat_0={lat0:.9f}" in prov["projection"]
    json.dumps(dict(prov))  # JSON-serialisable


def test_cmu_drops_are_recorded(cmu: FloorPlan) -> None:
    prov = cmu.provenance
    dropped = prov["dropped"]
    assert dropped["link_missing_node"] == 7
    assert dropped["small_component"] == 5
    assert dropped["node_in_small_component"] == 12 + 4 + 4 + 3 + 3
    text = "\n".join(prov["import_warnings"])
    for lid in DANGLING:
        assert f"link {lid}" in text
    assert "12 node(s)" in text
    assert any("link width unknown" in a for a in prov["assumptions"])
    assert any("direction field ignored" in a for a in prov["assumptions"])
    assert prov["skipped"]["robot-only POI _cabot_speed_"] == 35


def test_cmu_links_only_on_the_largest_part(cmu: FloorPlan) -> None:
    assert not DANGLING & set(cmu.links)
    for lk in cmu.links.values():
        assert lk.start in cmu.nodes and lk.end in cmu.nodes
    comps = connected_components(cmu)
    assert len(comps) == 1 and len(comps[0]) == 2760


def test_cmu_link_geometry_starts_at_its_nodes(cmu: FloorPlan) -> None:
    for lk in cmu.links.values():
        a, b = cmu.nodes[lk.start], cmu.nodes[lk.end]
        assert lk.coords[0] == (a.x, a.y)
        assert lk.coords[-1] == (b.x, b.y)
        assert lk.length_m >= LineString(lk.coords).length - 1e-9
        assert lk.width_m == DEFAULT_WIDTH_M or lk.width_m > 0


def test_cmu_projected_lengths_match_distance(
    cmu: FloorPlan, cmu_raw_links: dict[str, dict[str, Any]]
) -> None:
    walkways = [
        lk
        for lk in cmu.links.values()
        if lk.kind is LinkKind.WALKWAY and cmu_raw_links[lk.id]["properties"]["distance"] >= 5
    ]
    longest = sorted(walkways, key=lambda lk: -cmu_raw_links[lk.id]["properties"]["distance"])
    assert len(longest) >= 20
    for lk in longest[:20] + longest[-5:]:
        d = cmu_raw_links[lk.id]["properties"]["distance"]
        geo = LineString(lk.coords).length
        assert geo == pytest.approx(d, rel=0.10), lk.id


def test_cmu_elevators_and_stairs_join_floors(cmu: FloorPlan) -> None:
    elevators = [lk for lk in cmu.connectors() if lk.kind is LinkKind.ELEVATOR]
    # 22 elevator links in the file; 5 of them sit in parts cut off from the main graph
    assert 15 <= len(elevators) <= 22
    for lk in elevators:
        a, b = cmu.nodes[lk.start], cmu.nodes[lk.end]
        assert a.floor != b.floor
        assert lk.coords == ((a.x, a.y), (b.x, b.y))  # zero-length Point links
    stairs = [lk for lk in cmu.links.values() if lk.kind is LinkKind.STAIRS]
    assert len(stairs) == 26
    assert all(cmu.nodes[lk.start].floor != cmu.nodes[lk.end].floor for lk in stairs)
    floors_joined = {cmu.nodes[n].floor for lk in cmu.connectors() for n in (lk.start, lk.end)}
    assert floors_joined == set(range(1, 10))


def test_cmu_landmarks(cmu: FloorPlan) -> None:
    types = {lm.type for lm in cmu.landmarks}
    assert {
        LandmarkType.DOOR,
        LandmarkType.ELEVATOR,
        LandmarkType.STAIRS,
        LandmarkType.INFORMATION,
        LandmarkType.ENTRANCE,
        LandmarkType.RESTROOM,
        LandmarkType.CORNER,
    } <= types
    ids = [lm.id for lm in cmu.landmarks]
    assert len(ids) == len(set(ids))
    # a room's entrance sits exactly at its entrance node
    office = cmu.landmark("office 4501")
    assert office is not None and office.type is LandmarkType.ENTRANCE
    node = cmu.nodes["EDITOR_node_1495220288730"]
    assert (office.x, office.y, office.floor) == (node.x, node.y, node.floor)
    # unnamed toilets are named by building and room number
    restrooms = [lm for lm in cmu.landmarks if lm.type is LandmarkType.RESTROOM]
    assert len(restrooms) >= 40
    assert any(lm.name == "Newell-Simon Hall 4601" for lm in restrooms)
    # every node of an elevator link carries one elevator landmark
    elevator_nodes = {
        n for lk in cmu.links.values() if lk.kind is LinkKind.ELEVATOR for n in (lk.start, lk.end)
    }
    at_nodes = [lm for lm in cmu.landmarks if lm.id.startswith("elevator@")]
    assert {lm.id.removeprefix("elevator@") for lm in at_nodes} == elevator_nodes
    assert len(at_nodes) == len(elevator_nodes)
    info = [lm for lm in cmu.landmarks if lm.type is LandmarkType.INFORMATION]
    assert any(lm.name == "water fountain" for lm in info)
    for lm in cmu.landmarks:
        assert lm.floor in cmu.floors


def test_cmu_obstacles(cmu: FloorPlan) -> None:
    assert len(cmu.obstacles) == 25
    kinds = {ob.kind for ob in cmu.obstacles}
    assert "recycle bin" in kinds
    for ob in cmu.obstacles:
        assert ob.floor in cmu.floors
        assert ob.polygon.area == pytest.approx(math.pi * OBSTACLE_RADIUS_M**2, rel=0.03)


def test_cmu_free_space_covers_the_graph(cmu: FloorPlan) -> None:
    for n in cmu.nodes.values():
        assert cmu.floors[n.floor].free_space.covers(Point(n.x, n.y)), n.id
    # a point 30 m from every corridor is not free
    f4 = cmu.floors[4].free_space
    _, _, maxx, maxy = f4.bounds
    assert not cmu.is_free(maxx + 30.0, maxy + 30.0, 4)


def test_cmu_route_across_floors(cmu: FloorPlan) -> None:
    from pingnav.building.route import plan_route

    on3 = sorted(n.id for n in cmu.nodes.values() if n.floor == 3)
    on5 = sorted(n.id for n in cmu.nodes.values() if n.floor == 5)
    route = plan_route(cmu, on3[0], on5[-1])
    assert route.floors[0] == 3 and route.floors[-1] == 5
    assert len(set(route.floors)) > 1
    assert route.floor_changes
    assert route.length_m > 0


def test_cmu_strict_mode_names_a_dangling_link(cmu_dir: Path) -> None:
    with pytest.raises(MapError) as err:
        load_hulop(cmu_dir, strict=True)
    msg = str(err.value)
    assert "features.json" in msg
    assert any(f"link {lid}" in msg for lid in DANGLING)
    assert "missing from node_map.json" in msg


def test_cmu_load_from_features_file(cmu_dir: Path, cmu: FloorPlan) -> None:
    plan = load_hulop(cmu_dir / "features.json", name="cmu")
    assert plan.name == "cmu"
    assert set(plan.nodes) == set(cmu.nodes)


# --------------------------------------------------------------------------- HULOP sample (ja)


def test_japanese_sample(sample_dir: Path) -> None:
    plan = load_hulop(sample_dir)
    assert plan.provenance["format"] == "hulop-ja"
    assert len(plan.nodes) == 7 and len(plan.links) == 6
    assert plan.levels == (1,)
    lengths = sorted(lk.length_m for lk in plan.links.values())
    for got, want in zip(lengths, sorted([26.9, 2.8, 18.2, 17.4, 3.9, 3.3]), strict=True):
        assert got == pytest.approx(want, rel=0.05)
    # the projected geometry agrees with リンク延長 too
    for lk in plan.links.values():
        if lk.length_m > 10:
            assert LineString(lk.coords).length == pytest.approx(lk.length_m, rel=0.05)
    auditorium = plan.landmark("Auditorium")
    entrance = plan.landmark("Entrance")
    assert auditorium is not None and auditorium.type is LandmarkType.ENTRANCE
    assert entrance is not None and entrance.type is LandmarkType.ENTRANCE
    node = plan.nodes["EDITOR_node_1486112601650"]  # the auditorium's 対応ノードID
    assert (auditorium.x, auditorium.y) == (node.x, node.y)
    assert any(lm.type is LandmarkType.RESTROOM for lm in plan.landmarks)
    assert plan.provenance["dropped"] == {}


def test_is_hulop_file(cmu_dir: Path, sample_dir: Path, tmp_path: Path) -> None:
    assert is_hulop_file(cmu_dir)
    assert is_hulop_file(cmu_dir / "features.json")
    assert is_hulop_file(sample_dir)
    assert is_hulop_file(sample_dir / "MapData-sample.geojson")
    assert not is_hulop_file(cmu_dir / "node_map.json")
    plain = tmp_path / "plain.geojson"
    plain.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "geometry": None,
                        "properties": {"name": "x", "category": "park"},
                    }
                ],
            }
        )
    )
    assert not is_hulop_file(plain)
    (tmp_path / "notjson.json").write_text("link_id route_type")
    assert not is_hulop_file(tmp_path / "notjson.json")
    assert not is_hulop_file(tmp_path / "absent.json")
    escaped = tmp_path / "escaped.geojson"
    escaped.write_text(json.dumps({"features": [{"properties": {"リンクID": "a"}}]}))
    assert "\\u" in escaped.read_text()
    assert is_hulop_file(escaped)


# --------------------------------------------------------------------------- synthetic (en)

LON0, LAT0 = -79.945, 40.443
DLAT, DLON = 1e-4, 1e-4  # about 11.1 m north, 8.5 m east


def _node(nid: str, lon: float, lat: float, floor: int) -> dict[str, Any]:
    return {
        "type": "Feature",
        "_id": nid,
        "geometry": {"type": "Point", "coordinates": [lon, lat]},
        "properties": {"node_id": nid, "floor": floor, "lon": lon, "lat": lat},
    }


def _link(lid: str, a: str, b: str, coords: Any, **props: Any) -> dict[str, Any]:
    gtype = "Point" if coords and not isinstance(coords[0], list) else "LineString"
    return {
        "type": "Feature",
        "_id": lid,
        "geometry": {"type": gtype, "coordinates": coords},
        "properties": {
            "link_id": lid,
            "start_id": a,
            "end_id": b,
            "route_type": 1,
            "width": 99,
            "direction": 1,
            **props,
        },
    }


def _facility(fid: str, lon: float, lat: float, **props: Any) -> dict[str, Any]:
    return {
        "type": "Feature",
        "_id": fid,
        "geometry": {"type": "Point", "coordinates": [lon, lat]},
        "properties": {
            "facil_id": fid,
            "facil_type": 99,
            "name_en": "",
            "name_ja": "",
            "lon": lon,
            "lat": lat,
            **props,
        },
    }


A = (LON0, LAT0)
B = (LON0, LAT0 + DLAT)
C = (LON0 + DLON, LAT0 + DLAT)
E = (LON0 + DLON, LAT0)


def _small_en() -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Floor 1: A-B-C; elevator C->D; floor 2: D-E. Returns (features, node_map)."""
    nodes = {
        "A": _node("A", *A, 1),
        "B": _node("B", *B, 1),
        "C": _node("C", *C, 1),
        "D": _node("D", *C, 2),
        "E": _node("E", *E, 2),
    }
    feats = [
        # drawn end -> start: the importer reverses it
        _link("L1", "A", "B", [list(B), list(A)], distance=11.1),
        _link("L2", "B", "C", [list(B), [C[0] - DLON / 2, C[1]], list(C)], distance=20, width=2),
        _link("L3", "C", "D", list(C), distance=0, route_type=4),
        _link("L4", "D", "E", [list(C), list(E)], distance=11.1),
        _facility(
            "OBS",
            A[0],
            A[1] + DLAT / 2,
            hulop_major_category="_nav_poi_",
            hulop_sub_category="_nav_obstacle_",
            hulop_minor_category="bench",
            hulop_height=1,
        ),
        _facility(
            "SPEED",
            *A,
            hulop_major_category="_nav_poi_",
            hulop_sub_category="_cabot_speed_",
            hulop_height=1,
        ),
        _facility(
            "ROOM",
            B[0] - DLON / 4,
            B[1],
            name_en="office 101",
            ent1_node="B",
            ent1_fl=1,
            ent2_node="E",
            ent2_fl=2,
        ),
        _facility(
            "WC",
            A[0] - DLON / 4,
            A[1],
            facil_type=10,
            address="110",
            hulop_building="Test Hall",
            ent1_node="A",
            ent1_fl=1,
        ),
        _facility(
            "INFO7",
            *A,
            hulop_major_category="_nav_poi_",
            hulop_sub_category="_nav_info_",
            hulop_height=7,
            name_en="nowhere",
        ),
        _facility(
            "DOOR",
            *B,
            hulop_major_category="_nav_poi_",
            hulop_sub_category="_nav_door_",
            hulop_height=1,
        ),
    ]
    return feats, nodes


def _write_en(folder: Path, feats: Any, nodes: Any | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "features.json").write_text(json.dumps(feats), encoding="utf-8")
    if nodes is not None:
        (folder / "node_map.json").write_text(json.dumps(nodes), encoding="utf-8")
    return folder


def test_small_english_map_mapping(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    plan = load_hulop(_write_en(tmp_path / "small", feats, nodes))
    assert plan.levels == (1, 2)
    assert set(plan.nodes) == set("ABCDE")
    a, b, c, d = (plan.nodes[k] for k in "ABCD")
    # frame: metres, x east, y north, centred on the nodes' mean lon/lat
    assert b.y - a.y == pytest.approx(11.1, rel=0.01)
    assert c.x - b.x == pytest.approx(8.46, rel=0.01)
    assert abs(a.x - b.x) < 1e-3  # a meridian runs north
    assert sum(n.x for n in plan.nodes.values()) / 5 == pytest.approx(0.0, abs=0.5)
    l1, l2, l3 = plan.links["L1"], plan.links["L2"], plan.links["L3"]
    assert l1.coords == ((a.x, a.y), (b.x, b.y))  # reversed to run start -> end
    assert len(l2.coords) == 3 and l2.coords[0] == (b.x, b.y) and l2.coords[-1] == (c.x, c.y)
    assert l2.length_m == 20.0  # the map's distance exceeds the geometry
    assert l1.length_m == pytest.approx(11.1, rel=0.01)
    assert l2.width_m == 1.5  # width class 2 (1-2 m)
    assert l1.width_m == DEFAULT_WIDTH_M  # 99 = unknown
    assert l3.kind is LinkKind.ELEVATOR and l3.coords == ((c.x, c.y), (d.x, d.y))
    assert plan.connectors() == (l3,)
    # landmarks
    by_id = {lm.id: lm for lm in plan.landmarks}
    assert by_id["ROOM"].type is LandmarkType.ENTRANCE and by_id["ROOM"].name == "office 101"
    assert (by_id["ROOM"].x, by_id["ROOM"].y, by_id["ROOM"].floor) == (b.x, b.y, 1)
    assert by_id["ROOM#2"].floor == 2 and by_id["ROOM#2"].name == "office 101"
    assert by_id["WC"].type is LandmarkType.RESTROOM and by_id["WC"].name == "Test Hall 110"
    assert by_id["DOOR"].type is LandmarkType.DOOR
    assert by_id["elevator@C"].floor == 1 and by_id["elevator@D"].floor == 2
    assert "SPEED" not in by_id and "INFO7" not in by_id
    # obstacle
    (obs,) = plan.obstacles
    assert obs.kind == "bench" and obs.floor == 1
    assert obs.polygon.centroid.distance(Point(a.x, (a.y + b.y) / 2)) < 0.05
    prov = plan.provenance
    assert prov["dropped"] == {"place_floor_without_nodes": 1}
    assert any("INFO7" in w and "floor 7" in w for w in prov["import_warnings"])
    assert prov["skipped"] == {"robot-only POI _cabot_speed_": 1}
    # free space: corridors 3 m (or 1.5 m) wide around the links
    f1 = plan.floors[1].free_space
    assert f1.covers(Point(a.x + 1.4, (a.y + b.y) / 2))
    assert not f1.covers(Point(a.x + 1.6, (a.y + b.y) / 2))


def test_small_english_map_strict_and_lenient_drops(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    feats.append(_link("EDITOR_link_123", "E", "GHOST", [list(E), list(A)], distance=3))
    folder = _write_en(tmp_path / "m", feats, nodes)
    plan = load_hulop(folder)
    assert "EDITOR_link_123" not in plan.links
    assert plan.provenance["dropped"]["link_missing_node"] == 1
    with pytest.raises(MapError) as err:
        load_hulop(folder, strict=True)
    msg = str(err.value)
    assert str(folder / "features.json") in msg
    assert "link EDITOR_link_123" in msg and "'GHOST'" in msg


def test_small_component_dropped_or_strict_error(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    far = (LON0 + 0.01, LAT0)
    nodes["X"] = _node("X", *far, 1)
    nodes["Y"] = _node("Y", far[0], far[1] + DLAT, 1)
    feats.append(_link("LX", "X", "Y", [list(far), [far[0], far[1] + DLAT]], distance=11))
    feats.append(_facility("NEARX", *far, name_en="island room", ent1_node="X", ent1_fl=1))
    folder = _write_en(tmp_path / "m", feats, nodes)
    plan = load_hulop(folder)
    assert "X" not in plan.nodes and "LX" not in plan.links
    assert plan.provenance["dropped"]["small_component"] == 1
    # its floor survives, so the landmark stays (at its entrance node's position)
    assert plan.landmark("island room") is not None
    with pytest.raises(MapError, match="disconnected"):
        load_hulop(folder, strict=True)


def _island(feats: list[Any], nodes: dict[str, Any], ids: str, east: float) -> None:
    """A chain of nodes ``ids`` on floor 1, ``east`` degrees of longitude away."""
    pts = [(LON0 + east, LAT0 + k * DLAT) for k in range(len(ids))]
    for nid, p in zip(ids, pts, strict=True):
        nodes[nid] = _node(nid, *p, 1)
    for (a, pa), (b, pb) in pairwise(zip(ids, pts, strict=True)):
        feats.append(_link(f"L{a}{b}", a, b, [list(pa), list(pb)], distance=11.1))


def test_equal_parts_keep_the_smallest_node_id(tmp_path: Path) -> None:
    # the main part A..E has 5 nodes; an island V..Z of 5 ties with it and loses (A < V);
    # parts are reported largest first, equal ones smallest id first, their nodes in id order
    feats, nodes = _small_en()
    _island(feats, nodes, "ZYXWV", 0.01)
    _island(feats, nodes, "QP", 0.02)
    _island(feats, nodes, "NM", 0.03)
    plan = load_hulop(_write_en(tmp_path / "m", feats, nodes))
    assert set(plan.nodes) == set("ABCDE")
    prov = plan.provenance
    assert prov["dropped"]["small_component"] == 3
    assert prov["dropped"]["node_in_small_component"] == 9
    assert prov["dropped"]["link_in_small_component"] == 6
    parts = [w for w in prov["import_warnings"] if "graph part" in w]
    assert [w.split("'")[1] for w in parts] == ["V", "M", "P"]
    assert "5 node(s) and 4 link(s) on floor(s) 1 cut off from the main part of 5" in parts[0]
    assert list(prov["dropped_nodes"]) == list("VWXYZMNPQ")


def test_walkway_joining_floors_is_dropped(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    feats.append(_link("BAD", "A", "E", [list(A), list(E)], distance=8.5))
    plan = load_hulop(_write_en(tmp_path / "m", feats, nodes))
    assert "BAD" not in plan.links
    assert plan.provenance["dropped"]["link_joins_floors"] == 1


def test_node_features_inside_the_features_file(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    path = tmp_path / "map.geojson"
    path.write_text(
        json.dumps({"type": "FeatureCollection", "features": feats + list(nodes.values())})
    )
    assert is_hulop_file(path)
    plan = load_hulop(path)
    assert plan.name == "map" and len(plan.nodes) == 5 and len(plan.links) == 4


# --------------------------------------------------------------------------- malformed input


def _error(path: Path, **kw: Any) -> str:
    with pytest.raises(MapError) as err:
        load_hulop(path, **kw)
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_invalid_json(tmp_path: Path) -> None:
    path = tmp_path / "features.json"
    path.write_text('[{"type": "Feature",\n "properties": {"link_id": }}]')
    msg = _error(path)
    assert str(path) in msg and "not valid JSON" in msg and "line 2 column" in msg


@pytest.mark.parametrize("data", [{"type": "Topology"}, 42, "features"])
def test_not_a_feature_list(tmp_path: Path, data: Any) -> None:
    path = tmp_path / "features.json"
    path.write_text(json.dumps(data))
    msg = _error(path)
    assert str(path) in msg and "not a GeoJSON feature list or FeatureCollection" in msg


def test_empty_feature_list(tmp_path: Path) -> None:
    path = tmp_path / "features.json"
    path.write_text("[]")
    msg = _error(path)
    assert str(path) in msg and "features" in msg and "empty" in msg
    coll = tmp_path / "empty.geojson"
    coll.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    assert "empty" in _error(coll)


def test_non_numeric_distance(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    feats[1]["properties"]["distance"] = "twenty"
    msg = _error(_write_en(tmp_path / "m", feats, nodes))
    assert "features.json" in msg and "link L2" in msg and "distance 'twenty'" in msg


def test_link_without_end_id(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    del feats[0]["properties"]["end_id"]
    msg = _error(_write_en(tmp_path / "m", feats, nodes))
    assert "link L1" in msg and "end_id" in msg


@pytest.mark.parametrize("coords", [[["a", 40.4], [-79.9, 40.4]], [[1.0], [2.0]], "xy"])
def test_coordinates_not_numbers(tmp_path: Path, coords: Any) -> None:
    feats, nodes = _small_en()
    feats[0]["geometry"]["coordinates"] = coords
    msg = _error(_write_en(tmp_path / "m", feats, nodes))
    assert "features.json" in msg and "link L1" in msg and "coordinates" in msg


def test_malformed_properties_never_escape_as_python_errors(tmp_path: Path) -> None:
    feats, nodes = _small_en()
    bad = copy.deepcopy(feats)
    bad[6]["properties"]["ent1_fl"] = [1]
    msg = _error(_write_en(tmp_path / "a", bad, nodes))
    assert "facility ROOM" in msg and "ent1_fl" in msg
    bad_nodes = copy.deepcopy(nodes)
    bad_nodes["B"]["properties"]["floor"] = "first"
    msg = _error(_write_en(tmp_path / "b", feats, bad_nodes))
    assert "node_map.json" in msg and "node B" in msg and "floor 'first'" in msg


def test_no_nodes_at_all(tmp_path: Path) -> None:
    feats, _nodes = _small_en()
    msg = _error(_write_en(tmp_path / "m", feats))  # no node_map.json
    assert "features.json" in msg and "no nodes" in msg


def test_folder_without_map(tmp_path: Path) -> None:
    msg = _error(tmp_path)
    assert str(tmp_path) in msg and "features.json" in msg


# --------------------------------------------------------------------------- synthetic (ja)


def _ja_map() -> dict[str, Any]:
    def node(nid: str, lon: float, lat: float) -> dict[str, Any]:
        return {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [lon, lat]},
            "properties": {"category": "ノード情報", "ノードID": nid, "高さ": "1"},
        }

    def link(lid: str, a: str, b: str, pa: list[float], pb: list[float], d: str) -> dict[str, Any]:
        return {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [pa, pb]},
            "properties": {
                "category": "リンクの情報",
                "リンクID": lid,
                "起点ノードID": a,
                "終点ノードID": b,
                "リンク延長": d,
                "経路の種類": "12",
                "有効幅員": "1",
            },
        }

    return {
        "type": "FeatureCollection",
        "features": [
            node("n1", 0.0, 0.0),
            node("n2", 0.0, 1e-4),
            link("k1", "n1", "n2", [0.0, 0.0], [0.0, 1e-4], "11.1"),
        ],
    }


def test_small_japanese_map(tmp_path: Path) -> None:
    path = tmp_path / "ja.geojson"
    path.write_text(json.dumps(_ja_map(), ensure_ascii=False), encoding="utf-8")
    plan = load_hulop(path)
    (lk,) = plan.links.values()
    assert lk.kind is LinkKind.STAIRS and lk.width_m == 1.25
    assert lk.length_m == pytest.approx(11.1, rel=0.01)


def test_unknown_japanese_category(tmp_path: Path) -> None:
    data = _ja_map()
    data["features"].append(
        {"type": "Feature", "geometry": None, "properties": {"category": "駐車場の情報"}}
    )
    path = tmp_path / "ja.geojson"
    path.write_text(json.dumps(data, ensure_ascii=False), encoding="utf-8")
    msg = _error(path)
    assert str(path) in msg and "feature #3" in msg and "駐車場の情報" in msg


def test_japanese_non_numeric_length(tmp_path: Path) -> None:
    data = _ja_map()
    data["features"][2]["properties"]["リンク延長"] = "11,1m"
    path = tmp_path / "ja.geojson"
    path.write_text(json.dumps(data, ensure_ascii=False), encoding="utf-8")
    msg = _error(path)
    assert "link k1" in msg and "リンク延長" in msg and "'11,1m'" in msg


def test_japanese_link_to_missing_node_strict(tmp_path: Path) -> None:
    data = _ja_map()
    data["features"][2]["properties"]["終点ノードID"] = "n9"
    path = tmp_path / "ja.geojson"
    path.write_text(json.dumps(data, ensure_ascii=False), encoding="utf-8")
    msg = _error(path, strict=True)
    assert str(path) in msg and "link k1" in msg and "'n9'" in msg
