"""The native GeoJSON format: exact round trips and clear errors for bad files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mapkit import two_floors

from pingnav.building.default import default_building
from pingnav.building.io import load_map
from pingnav.building.native import dumps, load_native, plan_to_geojson, save_native
from pingnav.errors import MapError


def test_default_building_round_trips_exactly(tmp_path: Path) -> None:
    plan = default_building()
    path = tmp_path / "default.geojson"
    save_native(plan, path)
    back = load_native(path)
    assert dumps(back) == dumps(plan)
    assert back.nodes == plan.nodes
    assert back.links == plan.links
    assert back.landmarks == plan.landmarks
    assert back.beacons == plan.beacons
    for level, floor in plan.floors.items():
        assert back.floors[level].free_space.equals_exact(floor.free_space, 0.0)
    for a, b in zip(back.obstacles, plan.obstacles, strict=True):
        assert a.id == b.id and a.polygon.equals_exact(b.polygon, 0.0)
    assert dict(back.provenance) == dict(plan.provenance)
    # the dispatcher recognises the file
    assert dumps(load_map(path)) == dumps(plan)


def test_round_trip_of_a_hand_made_map(tmp_path: Path) -> None:
    plan = two_floors()
    save_native(plan, tmp_path / "m.geojson")
    assert dumps(load_native(tmp_path / "m.geojson")) == dumps(plan)


def _write(tmp_path: Path, obj: object, name: str = "bad.geojson") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(obj) if not isinstance(obj, str) else obj)
    return p


def _base() -> dict:
    return plan_to_geojson(two_floors())


def test_invalid_json_names_file_and_position(tmp_path: Path) -> None:
    p = _write(tmp_path, '{"type": "FeatureCollection", "features": [')
    with pytest.raises(MapError) as e:
        load_map(p)
    assert str(p) in str(e.value) and "invalid JSON at line 1" in str(e.value)


def test_unknown_feature_kind(tmp_path: Path) -> None:
    obj = _base()
    obj["features"][3]["properties"]["kind"] = "teleporter"
    with pytest.raises(MapError) as e:
        load_native(_write(tmp_path, obj))
    msg = str(e.value)
    assert (
        "bad.geojson" in msg and "feature 3" in msg and "unknown feature kind 'teleporter'" in msg
    )


def test_link_to_missing_node(tmp_path: Path) -> None:
    obj = _base()
    link = next(f for f in obj["features"] if f["properties"]["kind"] == "link")
    link["properties"]["end"] = "ghost"
    with pytest.raises(MapError) as e:
        load_native(_write(tmp_path, obj))
    assert f"link {link['properties']['id']}" in str(e.value) and "missing node 'ghost'" in str(
        e.value
    )


def test_disconnected_graph(tmp_path: Path) -> None:
    obj = _base()
    obj["features"] = [
        f
        for f in obj["features"]
        if not (f["properties"]["kind"] == "link" and f["properties"]["link_kind"] == "elevator")
    ]
    with pytest.raises(MapError, match="graph: the corridor graph is disconnected"):
        load_native(_write(tmp_path, obj))


def test_unknown_link_kind_and_bad_numbers(tmp_path: Path) -> None:
    obj = _base()
    link = next(f for f in obj["features"] if f["properties"]["kind"] == "link")
    link["properties"]["link_kind"] = "slide"
    with pytest.raises(MapError, match="link_kind 'slide' is unknown"):
        load_native(_write(tmp_path, obj))
    obj = _base()
    node = next(f for f in obj["features"] if f["properties"]["kind"] == "node")
    node["geometry"]["coordinates"] = ["1", 2]
    with pytest.raises(MapError, match=r"\(node a\): point coordinates"):
        load_native(_write(tmp_path, obj))


def test_not_a_pingnav_map(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="is not a pingnav map"):
        load_native(_write(tmp_path, {"type": "FeatureCollection", "features": []}))


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="no such file or folder"):
        load_map(tmp_path / "absent.geojson")


def test_a_polygon_without_coordinates_is_one_clear_error(tmp_path: Path) -> None:
    """Found by the map fuzz test: a (Multi)Polygon whose "coordinates" key is missing."""
    obj = _base()
    i, feat = next(
        (i, f)
        for i, f in enumerate(obj["features"])
        if f["geometry"]["type"] in ("Polygon", "MultiPolygon")
    )
    feat["geometry"]["oordinates"] = feat["geometry"].pop("coordinates")
    with pytest.raises(MapError) as e:
        load_native(_write(tmp_path, obj))
    assert f"feature {i}" in str(e.value) and "needs a list of coordinates" in str(e.value)
