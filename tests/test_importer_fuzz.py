"""Mutated maps, CSVs, data.mat files and manifests fed to the importers: any failure is
one of the project's own errors (a ``PingnavError``), never another exception."""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pingnav.errors import PingnavError

SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

CSV = b"t,person,x,y\n0,a,0,0\n1,a,1,0\n2,a,2,0.5\n0,b,5,5\n0.5,b,5,6\n"


def _mutate(data: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    """Apply (kind, position, byte) edits: 0 replaces, 1 inserts, 2 deletes a byte."""
    b = bytearray(data)
    for kind, pos, val in edits:
        if not b:
            b.append(val)
            continue
        i = pos % len(b)
        if kind == 0:
            b[i] = val
        elif kind == 1:
            b.insert(i, val)
        else:
            del b[i]
    return bytes(b)


EDITS = st.lists(
    st.tuples(st.integers(0, 2), st.integers(0, 10**6), st.integers(0, 255)), min_size=1, max_size=8
)
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats() | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=6,
)


def _only_own_errors(load: Callable[[Path], Any], path: Path) -> None:
    try:
        load(path)
    except PingnavError as e:
        assert str(e)  # a message, one line
        assert "\n" not in str(e)


@pytest.fixture(scope="module")
def originals(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from pingnav.building.default import default_building
    from pingnav.building.native import save_native
    from pingnav.data.importers import import_csv
    from pingnav.data.pingmat import export_pingmat
    from pingnav.data.schema import save_dataset

    d = tmp_path_factory.mktemp("orig")
    (d / "w.csv").write_bytes(CSV)
    ds = import_csv(d / "w.csv")
    save_dataset(ds, d / "ds")
    export_pingmat(ds, d / "data.mat")
    save_native(default_building(), d / "map.geojson")
    return {"csv": d / "w.csv", "ds": d / "ds", "mat": d / "data.mat", "map": d / "map.geojson"}


def _scratch() -> Path:
    return Path(tempfile.mkdtemp(prefix="pingnav-fuzz-"))


@SETTINGS
@given(edits=EDITS)
def test_mutated_csv(originals: dict[str, Path], edits: list[tuple[int, int, int]]) -> None:
    from pingnav.data.importers import import_csv

    d = _scratch()
    try:
        p = d / "w.csv"
        p.write_bytes(_mutate(CSV, edits))
        _only_own_errors(import_csv, p)
    finally:
        shutil.rmtree(d)


@SETTINGS
@given(edits=EDITS)
def test_mutated_data_mat(originals: dict[str, Path], edits: list[tuple[int, int, int]]) -> None:
    from pingnav.data.pingmat import import_pingmat

    d = _scratch()
    try:
        p = d / "data.mat"
        p.write_bytes(_mutate(originals["mat"].read_bytes(), edits))
        _only_own_errors(import_pingmat, p)
    finally:
        shutil.rmtree(d)


MAT_FIELDS = ("gtpos", "gttime", "gtroute", "gtfloor", "logtime", "logposition", "logorientation")


@SETTINGS
@given(
    field=st.sampled_from(MAT_FIELDS),
    value=st.one_of(
        st.lists(st.floats(), max_size=6).map(np.array),
        st.lists(st.lists(st.floats(), min_size=1, max_size=3), max_size=4).map(
            lambda v: np.array(v, dtype=object)
        ),
        st.text(max_size=4),
    ),
)
def test_data_mat_fields_replaced(originals: dict[str, Path], field: str, value: Any) -> None:
    from pingnav.data.pingmat import import_pingmat

    mat = scipy.io.loadmat(originals["mat"], squeeze_me=True, struct_as_record=False)
    rec = np.atleast_1d(mat["trajdata"])[0]
    fields = {f: getattr(rec, f) for f in rec._fieldnames}
    fields[field] = value
    d = _scratch()
    try:
        scipy.io.savemat(d / "data.mat", {"trajdata": fields})
        _only_own_errors(import_pingmat, d / "data.mat")
    finally:
        shutil.rmtree(d)


@SETTINGS
@given(path=st.lists(st.sampled_from(["walks", "users", "map", 0, "n_samples", "walk_id",
                                      "user_id", "units", "sample_period_s", "spec", "kind"]),
                     min_size=1, max_size=3),
       value=JSON_VALUES)  # fmt: skip
# ids that cannot go into a set (found by this test: a TypeError, not a DatasetError)
@example(path=["users", 0, "user_id"], value=[])
@example(path=["walks", 0, "walk_id"], value={})
def test_manifest_values_replaced(originals: dict[str, Path], path: list[Any], value: Any) -> None:
    from pingnav.data.schema import load_dataset

    m = json.loads((originals["ds"] / "manifest.json").read_text())
    node: Any = m
    for key in path[:-1]:
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            break
    if isinstance(node, dict):
        node[path[-1] if isinstance(path[-1], str) else "walks"] = value
    elif isinstance(node, list) and node:
        node[0] = value
    d = _scratch()
    try:
        shutil.copytree(originals["ds"], d / "ds")
        (d / "ds" / "manifest.json").write_text(json.dumps(m))
        _only_own_errors(load_dataset, d / "ds")
    finally:
        shutil.rmtree(d)


@SETTINGS
@given(edits=EDITS)
def test_mutated_manifest_bytes(
    originals: dict[str, Path], edits: list[tuple[int, int, int]]
) -> None:
    from pingnav.data.schema import load_dataset

    d = _scratch()
    try:
        shutil.copytree(originals["ds"], d / "ds")
        p = d / "ds" / "manifest.json"
        p.write_bytes(_mutate(p.read_bytes(), edits))
        _only_own_errors(load_dataset, d / "ds")
    finally:
        shutil.rmtree(d)


@SETTINGS
@given(edits=EDITS)
def test_mutated_map(originals: dict[str, Path], edits: list[tuple[int, int, int]]) -> None:
    from pingnav.building.io import load_map

    text = originals["map"].read_bytes()
    d = _scratch()
    try:
        p = d / "map.geojson"
        # mutate the body (the file's opening keeps it recognisable as a native map)
        p.write_bytes(text[:200] + _mutate(text[200:], edits))
        _only_own_errors(lambda q: load_map(str(q)), p)
    finally:
        shutil.rmtree(d)
