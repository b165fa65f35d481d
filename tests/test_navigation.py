"""The navigation evaluation end to end on a small budget, and a trial's determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pingnav.experiments.navigation import (
    POLICIES,
    NavigationConfig,
    NavigationError,
    TrialTask,
    balanced_shares,
    run_navigation,
    run_trial,
    train_models,
)
from pingnav.planning.mpc import MPCConfig

SMALL = NavigationConfig(
    trials=2,
    cohort_users=2,
    model_updates=20,
    mpc=MPCConfig(horizon_steps=8, n_candidates=8),
    max_time_s=150.0,
    workers=1,
)


@pytest.fixture(scope="module")
def models() -> dict[str, object]:
    return train_models(SMALL)


def test_short_navigation_experiment_end_to_end(tmp_path: Path) -> None:
    m = run_navigation(SMALL, tmp_path)
    assert set(m["policies"]) == set(POLICIES)
    for p, r in m["policies"].items():
        assert r["n_trials"] == 2, p
        assert 0.0 <= r["on_path_fraction"] <= 1.0 and 0.0 <= r["arrival_rate"] <= 1.0
        assert r["reward_mean"] < 0 and r["n_instructions_mean"] > 0
    assert m["policies"]["navcog"]["decision_ms_median"] is None
    assert m["policies"]["ping"]["decision_ms_median"] is not None
    comp = m["comparisons"]["ping_vs_navcog"]["large_deviations"]
    assert {"mean", "ci95", "n"} <= set(comp) and comp["n"] == 2
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["policies"] == json.loads(json.dumps(m["policies"]))
    for f in ("report.md", "config.json", "navigation.png", "example_trials.png"):
        assert (tmp_path / f).stat().st_size > 0
    # the same walkers for every policy: trial i walks the same route under each
    routes = {(t["trial"], t["policy"]): t["route"] for t in m["trials"]}
    assert all(routes[(i, p)] == routes[(i, "navcog")] for i in range(2) for p in POLICIES)


def test_a_trial_is_deterministic_for_its_seed(models: dict[str, object]) -> None:
    a = run_trial(TrialTask(1, "ping", SMALL, models))
    b = run_trial(TrialTask(1, "ping", SMALL, models))
    keys = ("reward", "on_path_fraction", "large_deviations", "arrived", "n_instructions")
    assert {k: a[k] for k in keys} == {k: b[k] for k in keys}
    assert a["_log"]["true"] == b["_log"]["true"]
    other = run_trial(TrialTask(0, "ping", SMALL, models))
    assert other["_log"]["true"] != a["_log"]["true"]


def test_chained_training_gives_the_same_experts() -> None:
    """With the 2 x 100 model to train, the agnostic member and the experts that start
    from it train as one chain beside it; they are the very models trained in two
    rounds (the plan without the 2 x 100 model)."""
    from dataclasses import replace

    import torch

    # PING's own 1 x 50 person-agnostic member (with the planner's model in its place,
    # the 2 x 100 model is trained for PING too, and there is no second round)
    own = replace(SMALL, ping_agnostic="member")
    models = train_models(own)
    apart = train_models(replace(own, policies=("navcog", "ping")))
    assert "agnostic" in models and "agnostic" not in apart
    assert models["expert_names"] == apart["expert_names"]
    for a, b in zip(models["experts"], apart["experts"], strict=True):  # type: ignore[call-overload]
        for (ka, ta), (kb, tb) in zip(
            a.net.state_dict().items(), b.net.state_dict().items(), strict=True
        ):
            assert ka == kb and torch.equal(ta, tb)


def test_unknown_policy_is_refused() -> None:
    with pytest.raises(NavigationError, match="unknown policies nope"):
        NavigationConfig(policies=("navcog", "nope"))


def test_population_option_draws_the_study_walkers(tmp_path: Path) -> None:
    """``--population study`` walks the study's walkers (the config says so), other
    profiles than the wide population's for the same seeds."""
    from click.testing import CliRunner

    from pingnav.cli import cli
    from pingnav.experiments.navigation import trial_profile

    base = ["experiment", "navigation", "--policies", "navcog", "--trials", "1"]
    for pop in ("study", "wide"):
        out = tmp_path / pop
        r = CliRunner().invoke(cli, [*base, "--population", pop, "--out", str(out)])
        assert r.exit_code == 0, r.output
        cfg = json.loads((out / "config.json").read_text())
        assert cfg["wide"] is (pop == "wide")
    study, wide = NavigationConfig(wide=False), NavigationConfig(wide=True)
    assert trial_profile(study, 0) != trial_profile(wide, 0)


def test_the_batches_share_every_policy() -> None:
    """Each batch of the lockstep engine gets its share of every policy (two policies on
    two workers once gave one worker all the oracle's walks), and the default (3 policies,
    2 workers) is shared as before: pair j to batch j mod 2."""
    for policies, n in ((["navcog", "mpc_oracle"], 2), (list(POLICIES), 2), (list(POLICIES), 4)):
        pairs = [(i, p) for i in range(10) for p in policies]
        shares = balanced_shares(pairs, n)
        assert sorted(q for s in shares for q in s) == sorted(pairs)
        for s in shares:
            assert s == [q for q in pairs if q in s]  # in their order
            for p in policies:
                assert abs(sum(1 for _, x in s if x == p) - 10 / n) <= 1
    pairs = [(i, p) for i in range(7) for p in POLICIES]
    assert len(POLICIES) == 3
    assert balanced_shares(pairs, 2) == [pairs[0::2], pairs[1::2]]


def test_ping_can_take_the_planner_model_as_its_agnostic_member_and_a_gate() -> None:
    """``ping_agnostic="planner"``: mpc_agnostic's model in the member's place (trained
    even when mpc_agnostic is not walked); ``ping_gate``: the walks' experts gated."""
    from dataclasses import replace

    from click.testing import CliRunner

    from pingnav.cli import cli
    from pingnav.cli.experiments import PING_AGNOSTIC, PING_GATE
    from pingnav.experiments.navigation import fresh_experts
    from pingnav.personalization.base import AGNOSTIC

    cfg = replace(SMALL, policies=("navcog", "ping"), ping_agnostic="planner", ping_gate=0.9)
    models = train_models(cfg)
    i = models["expert_names"].index(AGNOSTIC)  # type: ignore[attr-defined]
    member = models["experts"][i]  # type: ignore[index]
    assert member.config.layers == 2 and member.config.hidden == 100  # the planner's model
    assert member.config.rollout_weight == cfg.rollout_weight
    others = [e for j, e in enumerate(models["experts"]) if j != i]  # type: ignore[arg-type]
    assert all(e.config.layers == 1 and e.config.hidden == 50 for e in others)
    sc = fresh_experts(models)
    assert sc.config.rollout_gate == 0.9
    w = sc.weights()
    assert w[i] > 0 and np.all(np.delete(w, i) == 0.0)  # the gate: all on the agnostic member
    res = run_trial(TrialTask(0, "ping", cfg, models))
    assert res["n_instructions"] > 0
    d = NavigationConfig()
    assert (d.ping_agnostic, d.ping_gate) == (PING_AGNOSTIC, PING_GATE)
    for bad, match in (({"ping_agnostic": "own"}, "ping_agnostic must be one of"),
                       ({"ping_gate": 1.0}, "ping_gate must be in")):  # fmt: skip
        with pytest.raises(NavigationError, match=match):
            NavigationConfig(**bad)  # type: ignore[arg-type]
    r = CliRunner().invoke(cli, ["experiment", "navigation", "--out", "x", "--ping-gate", "1"])
    assert r.exit_code == 2 and "--ping-gate" in r.output


def test_bad_oracle_options_are_one_line_and_write_nothing(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from pingnav.cli import cli

    out = tmp_path / "nav"
    r = CliRunner().invoke(
        cli, ["experiment", "navigation", "--out", str(out), "--oracle-words", "forward"]
    )
    assert r.exit_code == 2 and "--oracle-words" in r.output and "'forward'" in r.output
    assert "Traceback" not in r.output and not out.exists()
    r = CliRunner().invoke(
        cli, ["experiment", "navigation", "--out", str(out), "--oracle-start", "truth"]
    )
    assert r.exit_code == 2 and "--oracle-start" in r.output
