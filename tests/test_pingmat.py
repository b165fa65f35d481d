"""The data.mat layout of the paper's release: export and import round trip, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io

from pingnav.cli import main
from pingnav.data.pingmat import export_pingmat, import_pingmat
from pingnav.data.schema import DatasetError, load_dataset, save_dataset
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.simulation import WalkConfig


@pytest.fixture(scope="module")
def cohort():  # type: ignore[no-untyped-def]
    ds, _ = generate_cohort(CohortConfig(seed=1, n_users=2, walk=WalkConfig(max_time_s=60.0)))
    return ds


def test_round_trip(cohort, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = export_pingmat(cohort, tmp_path / "data.mat")
    mat = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    ctx = np.atleast_1d(mat["contextdata"])
    assert sorted(int(c.floorid) for c in ctx) == [-1, 1, 3]
    assert {
        "gtpos",
        "estpos",
        "gttime",
        "gtroute",
        "gtfloor",
        "logtime",
        "logposition",
        "logorientation",
    } <= set(np.atleast_1d(mat["trajdata"])[0]._fieldnames)
    back = import_pingmat(path)
    assert [w.route_id for w in back.walks] == [w.route_id for w in cohort.walks]
    for a, b in zip(cohort.walks, back.walks, strict=True):
        assert len(a.samples) == len(b.samples)
        assert np.allclose(a.pose_array("est"), b.pose_array("est"), atol=1e-9)
        # the true positions pass through the 1 s ground truth
        assert np.nanmax(np.abs(a.pose_array("true")[:, :2] - b.pose_array("true")[:, :2])) < 0.6
        ia = [(round(on, 6), i.type, i.direction) for on, _, i in a.instruction_list()]
        ib = [(round(on, 6), i.type, i.direction) for on, _, i in b.instruction_list()]
        assert ia == ib


def test_cli_export_import(cohort, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    save_dataset(cohort, tmp_path / "ds")
    assert (
        main(["data", "export", "pingmat", str(tmp_path / "ds"), "--out", str(tmp_path / "d.mat")])
        == 0
    )
    assert (
        main(
            ["data", "import", "pingmat", str(tmp_path / "d.mat"), "--out", str(tmp_path / "back")]
        )
        == 0
    )
    assert len(load_dataset(tmp_path / "back").walks) == len(cohort.walks)


def test_bad_files(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a mat file")
    with pytest.raises(DatasetError, match=r"junk\.mat: cannot read"):
        import_pingmat(junk)
    empty = tmp_path / "empty.mat"
    scipy.io.savemat(empty, {"x": np.zeros(3)})
    with pytest.raises(DatasetError, match="has no 'trajdata'"):
        import_pingmat(empty)


def test_round_trip_keeps_every_sample(tmp_path: Path) -> None:
    """export pingmat then import pingmat: the same number of samples in every walk (the
    last log samples after a walk's last whole second used to be lost)."""
    from pingnav.data.pingmat import export_pingmat, import_pingmat
    from pingnav.engine.cohort import CohortConfig, generate_cohort

    ds, _ = generate_cohort(CohortConfig(n_users=1, guide_dog_users=0, routes=("route1",)))
    export_pingmat(ds, tmp_path / "data.mat")
    back = import_pingmat(tmp_path / "data.mat")
    assert [len(w.samples) for w in back.walks] == [len(w.samples) for w in ds.walks]
    assert back.n_samples == ds.n_samples
