"""The simulated cohort: a valid dataset, deterministic, with its documented metrics."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pandas as pd
import pytest

from pingnav.cli import main
from pingnav.data.schema import load_dataset, save_dataset
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.simulation import WalkConfig

SMALL = CohortConfig(
    seed=3,
    n_users=2,
    guide_dog_users=1,
    routes=("route3",),
    repeats=1,
    walk=WalkConfig(max_time_s=90.0),
)


def test_small_cohort_is_a_valid_dataset(tmp_path: Path) -> None:
    ds, m = generate_cohort(SMALL)
    assert {"n_users", "duration_s", "n_samples", "localization_error_mean_m"} <= set(m)
    assert m["n_users"] == 2 and m["n_samples"] == ds.n_samples
    back = load_dataset(save_dataset(ds, tmp_path / "c"))
    assert back.sample_period_s == 0.5 and back.map_kind == "embedded"
    assert [u.meta["mobility_aid"] for u in back.users.values()] == ["cane", "guide_dog"]
    w = back.walks[0]
    dt = w.samples["t_s"].diff().dropna()
    assert (dt - 0.5).abs().max() < 1e-9
    assert w.samples["true_x"].notna().all() and w.samples["est_x"].notna().all()
    assert len(w.instructions) > 0 and set(w.instructions["type"]) >= {"forward"}


def test_cohort_is_deterministic_and_users_are_independent() -> None:
    a, _ = generate_cohort(SMALL)
    b, _ = generate_cohort(SMALL)
    pd.testing.assert_frame_equal(a.walks[0].samples, b.walks[0].samples)
    # a third user does not change the first two
    c, _ = generate_cohort(dataclasses.replace(SMALL, n_users=3, guide_dog_users=0))
    assert a.users["P1"].profile == c.users["P1"].profile
    pd.testing.assert_frame_equal(a.walks[0].samples, c.walks[0].samples)


def test_cli_cohort_generate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["cohort", "generate", "--users", "1", "--repeats", "1", "--out", str(tmp_path / "c")]
    )
    assert code == 0
    m = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert m["n_users"] == 1 and m["n_walks"] == 5
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == m
    assert load_dataset(tmp_path / "c").n_samples == m["n_samples"]


def test_an_exploring_cohort_is_recorded_under_the_exploring_guide() -> None:
    """The counterfactual cohort (issue 14): the same users and walk seeds, the words
    re-timed, dropped and added by the exploring guide; deterministic for its seed."""
    from pingnav.engine.cohort import CohortConfig, generate_cohort
    from pingnav.planning.exploring import ExploreConfig

    base = CohortConfig(n_users=1, guide_dog_users=0, routes=("route1",))
    explored = CohortConfig(
        n_users=1, guide_dog_users=0, routes=("route1",), explore=ExploreConfig()
    )
    ds_rules, _ = generate_cohort(base)
    ds_a, _ = generate_cohort(explored)
    ds_b, _ = generate_cohort(explored)
    assert ds_rules.provenance["policy"] == "navcog"
    assert ds_a.provenance["policy"] == "exploring"
    assert ds_a.users == ds_rules.users  # the same simulated user
    w_rules, w_a, w_b = ds_rules.walks[0], ds_a.walks[0], ds_b.walks[0]
    said = [(t, ins.type) for t, _, ins in w_a.instruction_list()]
    assert said == [(t, ins.type) for t, _, ins in w_b.instruction_list()]
    assert said != [(t, ins.type) for t, _, ins in w_rules.instruction_list()]
