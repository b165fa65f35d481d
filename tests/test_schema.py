"""The trajectory dataset format: round trip, validation of bad input, resampling."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pingnav.data.schema import (
    Dataset,
    DatasetError,
    UserInfo,
    Walk,
    instructions_frame,
    load_dataset,
    resample,
    samples_frame,
    save_dataset,
)
from pingnav.mdp.actions import Direction, Instruction, InstructionType


def _walk(wid: str = "u1-r1", n: int = 21, dt: float = 0.25, user: str = "u1") -> Walk:
    t = np.arange(n) * dt
    true = np.stack([t * 1.0, np.zeros(n), np.full(n, 0.0), np.ones(n)], axis=1)
    est = true + np.array([0.3, -0.2, 0.05, 0.0])
    ev = [
        (1.0, 2.2, Instruction(InstructionType.FORWARD, amount=12.0)),
        (3.0, 3.4, Instruction(InstructionType.TURN, Direction.LEFT, 90.0)),
    ]
    return Walk(wid, user, "route1", samples_frame(t, true, est, wid), instructions_frame(ev, wid))


def _dataset(*walks: Walk) -> Dataset:
    users = {w.user_id: UserInfo(w.user_id, {"speed_mps": 1.0}) for w in walks}
    return Dataset("toy", list(walks), users, map_kind="embedded", map_spec="default")


def test_round_trip(tmp_path: Path) -> None:
    ds = _dataset(_walk(), _walk("u2-r1", user="u2"))
    save_dataset(ds, tmp_path / "ds")
    back = load_dataset(tmp_path / "ds")
    assert [w.walk_id for w in back.walks] == ["u1-r1", "u2-r1"]
    pd.testing.assert_frame_equal(back.walks[0].samples, ds.walks[0].samples)
    pd.testing.assert_frame_equal(back.walks[0].instructions, ds.walks[0].instructions)
    assert back.users["u1"].profile == {"speed_mps": 1.0}
    events = back.walks[0].instruction_list()
    assert events[1][2] == Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
    # saving again over it replaces it whole
    save_dataset(_dataset(_walk()), tmp_path / "ds")
    assert len(load_dataset(tmp_path / "ds").walks) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def _corrupt(tmp_path: Path, fn: str, edit: object) -> Path:
    folder = save_dataset(_dataset(_walk()), tmp_path / "ds")
    if fn.endswith(".json"):
        m = json.loads((folder / fn).read_text())
        edit(m)  # type: ignore[operator]
        (folder / fn).write_text(json.dumps(m))
    else:
        df = pd.read_parquet(folder / fn)
        df = edit(df)  # type: ignore[operator]
        df.to_parquet(folder / fn, index=False)
    return folder


def _set(df: pd.DataFrame, row: int, col: str, value: object) -> pd.DataFrame:
    df.loc[row, col] = value
    return df


@pytest.mark.parametrize(
    ("fn", "edit", "needle"),
    [
        ("samples.parquet", lambda d: _set(d, 5, "t_s", 0.5), "row 5: timestamps not sorted"),
        ("samples.parquet", lambda d: _set(d, 5, "t_s", 1.0), "row 5: duplicate timestamp"),
        ("samples.parquet", lambda d: _set(d, 3, "est_x", math.inf), "row 3: est_x is inf"),
        (
            "samples.parquet",
            lambda d: _set(d, 4, "true_y", math.nan),
            "row 4: true pose is partly NaN",
        ),
        (
            "samples.parquet",
            lambda d: _set(d, 7, "est_heading", 90.0),
            "row 7: est_heading 90 is beyond",
        ),
        (
            "instructions.parquet",
            lambda d: _set(d, 1, "type", "teleport"),
            "row 1: unknown instruction type",
        ),
        (
            "instructions.parquet",
            lambda d: _set(d, 0, "direction", "up"),
            "row 0: unknown direction",
        ),
        ("manifest.json", lambda m: m["units"].update(heading="deg"), "heading unit is 'deg'"),
        (
            "manifest.json",
            lambda m: m.update(map={"kind": "file", "spec": "gone.geojson"}),
            "'gone.geojson' it names is missing",
        ),
    ],
)
def test_bad_input_names_file_and_row(tmp_path: Path, fn: str, edit: object, needle: str) -> None:
    folder = _corrupt(tmp_path, fn, edit)
    with pytest.raises(DatasetError) as e:
        load_dataset(folder)
    assert fn in str(e.value) and needle in str(e.value)


def test_missing_manifest(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"manifest\.json: missing"):
        load_dataset(tmp_path / "empty")


def test_resample_to_half_seconds() -> None:
    ds = resample(_dataset(_walk(n=21, dt=0.25)), 0.5)
    w = ds.walks[0]
    assert np.allclose(w.samples["t_s"], np.arange(0, 5.01, 0.5))
    assert np.allclose(w.samples["true_x"], np.arange(0, 5.01, 0.5))
    assert ds.sample_period_s == 0.5 and len(w.instructions) == 2


def test_gap_splits_and_is_not_interpolated() -> None:
    w = _walk(n=21, dt=0.25)
    t = w.samples["t_s"].to_numpy().copy()
    t[10:] += 3.0  # a 3.25 s gap after t = 2.25
    w.samples["t_s"] = t
    ds = resample(_dataset(w), 0.5)
    assert [x.walk_id for x in ds.walks] == ["u1-r1#0", "u1-r1#1"]
    first, second = ds.walks
    assert first.samples["t_s"].max() <= 2.25 and second.samples["t_s"].min() >= 5.5
    assert len(first.instructions) + len(second.instructions) == 2


def test_heading_interpolates_across_the_wrap() -> None:
    t = np.array([0.0, 1.0])
    poses = np.array([[0, 0, math.pi - 0.1, 1], [1, 0, -math.pi + 0.1, 1]], dtype=float)
    w = Walk("w", "u", "r", samples_frame(t, None, poses, "w"), instructions_frame([], "w"))
    mid = resample(_dataset(w), 0.5).walks[0].samples["est_heading"].iloc[1]
    assert abs(abs(mid) - math.pi) < 1e-9
