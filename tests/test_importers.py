"""Importers of real trajectory data: ETH/UCY and generic CSV (from real files)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pingnav.data.importers import ethucy_splits, import_csv, import_ethucy
from pingnav.data.schema import DatasetError, load_dataset, save_dataset


@pytest.fixture(scope="module")
def ethucy_dir(shared_data: Path) -> Path:
    return shared_data / "ethucy"


def _count_tracks(path: Path) -> int:
    ids = {line.split()[1] for line in path.read_text().splitlines() if line.strip()}
    return len(ids)


def test_ethucy_keeps_track_counts(ethucy_dir: Path) -> None:
    files = ["biwi_eth", "biwi_hotel_train", "crowds_zara01"]
    ds = import_ethucy(ethucy_dir, files)
    for f in files:
        expected = _count_tracks(ethucy_dir / f"{f}.txt")
        assert ds.provenance["tracks_per_file"][f] == expected
        assert sum(w.route_id == f for w in ds.walks) == expected
    n_rows = sum(len((ethucy_dir / f"{f}.txt").read_text().split("\n")) - 1 for f in files)
    assert ds.n_samples == n_rows
    # 10 frame units = 0.4 s
    w = next(w for w in ds.walks if w.walk_id == "biwi_eth/1")
    assert np.allclose(np.diff(w.samples["t_s"]), 0.4)
    assert w.samples["true_x"].iloc[0] == pytest.approx(8.46)
    assert ds.users["biwi_eth/1"].meta["scene"] == "eth"


def test_ethucy_splits_are_the_standard_protocol() -> None:
    sp = ethucy_splits()
    assert sp["univ"]["test"] == ["students001", "students003"]
    assert "biwi_eth_train" not in sp["eth"]["train"] and "biwi_hotel_train" in sp["eth"]["train"]
    assert "students001_train" not in sp["univ"]["train"]


def test_ethucy_round_trips_through_the_schema(ethucy_dir: Path, tmp_path: Path) -> None:
    ds = import_ethucy(ethucy_dir, ["biwi_hotel_val"])
    back = load_dataset(save_dataset(ds, tmp_path / "hotel"))
    assert len(back.walks) == len(ds.walks) and back.n_samples == ds.n_samples
    assert back.provenance["splits"]["hotel"]["test"] == ["biwi_hotel"]


def test_ethucy_bad_line(tmp_path: Path) -> None:
    (tmp_path / "x.txt").write_text("10\t1\t1.0\t2.0\n20\t1\t1.5\n")
    with pytest.raises(DatasetError, match=r"x\.txt: line 2: expected 4 columns"):
        import_ethucy(tmp_path, ["x"])


def test_csv_from_a_real_file(ethucy_dir: Path, tmp_path: Path) -> None:
    """A CSV in centimetres and milliseconds, with a header, made from real ETH rows."""
    rows = [r.split() for r in (ethucy_dir / "biwi_hotel_val.txt").read_text().splitlines()[:400]]
    lines = ["time_ms;who;x_cm;y_cm"]
    for frame, ped, x, y in rows:
        lines.append(
            f"{float(frame) * 40:.0f};p{float(ped):g};{float(x) * 100:.1f};{float(y) * 100:.1f}"
        )
    path = tmp_path / "walks.csv"
    path.write_text("\n".join(lines) + "\n")
    ds = import_csv(
        path, columns=["t", "person", "x", "y"], delimiter=";", units="cm", time_units="ms"
    )
    peds = {f"p{float(r[1]):g}" for r in rows}
    assert set(ds.users) == peds
    first = rows[0]
    w = ds.walks_of(f"p{float(first[1]):g}")[0]
    assert w.samples["est_x"].iloc[0] == pytest.approx(float(first[2]), abs=1e-6)
    assert w.samples["t_s"].iloc[0] == 0.0
    dt = np.diff(w.samples["t_s"])
    assert np.allclose(dt[dt > 0][:3], 0.4)
    assert all(math.isfinite(v) for v in w.samples["est_heading"])


@pytest.mark.parametrize(
    ("text", "kwargs", "needle"),
    [
        ("t,p,x,y\n0,a,1,2\n1,a,nope,2\n", {}, "line 3: column 'x' value 'nope'"),
        ("0,a,1,2\n0,a,1,3\n", {}, "line 2: person 'a' has two rows at t = 0"),
        ("0,a,1\n", {}, "has 3 columns"),
        ("0,a,1,2\n", {"units": "furlong"}, "unknown unit 'furlong'"),
        ("0,a,1,2\n", {"columns": ["t", "x", "y", "z"]}, "--columns must name"),
    ],
)
def test_csv_bad_input(tmp_path: Path, text: str, kwargs: dict, needle: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DatasetError) as e:
        import_csv(p, **kwargs)
    assert "bad.csv" in str(e.value) and needle in str(e.value)


def test_weallwalk_first_turn_recovered(shared_data: Path) -> None:
    from pingnav.data.importers import import_weallwalk

    ds = import_weallwalk(shared_data / "weallwalk", subjects=[2], groups=["WC"])
    w = next(w for w in ds.walks if w.walk_id == "T1_ID2_WC")
    onset, _, ins = w.instruction_list()[0]
    assert ins.direction.value == "right" and ins.amount == pytest.approx(90.0)
    t = w.samples["t_s"].to_numpy()
    h = np.unwrap(w.samples["est_heading"].to_numpy())
    before, after = np.searchsorted(t, onset - 1.0), np.searchsorted(t, onset + 8.0)
    assert np.degrees(h[after] - h[before]) == pytest.approx(-90.0, abs=15.0)
    # dead reckoning: 0.6 m per heel strike for cane users, stated in the assumptions
    assert ds.provenance["step_length_m"]["WC"] == 0.6
    assert any("0.6 m" in a for a in ds.assumptions)
    assert np.isnan(w.samples["true_x"]).all() and np.isfinite(w.samples["est_x"]).all()


def test_weallwalk_cli_import(shared_data: Path, tmp_path: Path) -> None:
    from pingnav.cli import main

    code = main(
        [
            "data",
            "import",
            "weallwalk",
            str(shared_data / "weallwalk"),
            "--subjects",
            "2,11",
            "--out",
            str(tmp_path / "ww"),
        ]
    )
    assert code == 0
    ds = load_dataset(tmp_path / "ww")
    assert set(ds.users) == {"ID2_WC", "ID11_NA"}


def test_csv_person_ids_are_kept_exactly(tmp_path) -> None:
    """A NUL at the end of an id (found by the importer fuzz test): numpy's string
    comparison drops trailing NULs, which left a person with no rows."""
    from pingnav.data.importers import import_csv

    p = tmp_path / "w.csv"
    p.write_text("t,person,x,y\n0,a\x00,0,0\n1,a\x00,1,0\n2,b,2,0\n3,b,3,0\n")
    ds = import_csv(p)
    assert sorted(len(w.samples) for w in ds.walks) == [2, 2]
