"""The guided-walk engine and batched planning: a batch of one is the walk alone, NavCog's
walks are the same batched or not, requests served together equal requests served alone,
prefix-shared rollouts equal plain ones, and a walk's copy goes on on its own."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pingnav.dynamics.base import take_state
from pingnav.dynamics.rollout import Cursor, History, rollout_from, warm_start
from pingnav.engine.batch import run_lockstep
from pingnav.experiments.navigation import (
    ROUTE_NAMES,
    BatchTask,
    NavigationConfig,
    TrialTask,
    fresh_experts,
    new_walk,
    run_batch,
    run_trial,
    train_models,
)
from pingnav.mdp.vocabulary import encode_vocabulary
from pingnav.planning.batch import (
    SPARSE_SHARE,
    StepRequest,
    drive,
    execute,
    prepare,
    rollout_tree,
    to_executor_state,
    warm_start_steps,
)
from pingnav.planning.mpc import MPCConfig

SMALL = NavigationConfig(
    trials=3,
    cohort_users=2,
    model_updates=20,
    mpc=MPCConfig(horizon_steps=10, n_candidates=16),
    max_time_s=60.0,
    workers=1,
    ping_agnostic="member",  # PING's members all 1 x 50: the stacked executor's case
)
PLANNER = dataclasses.replace(SMALL, ping_agnostic="planner")
"""PING with mpc_agnostic's 2 x 100 model as its person-agnostic member (the default):
members of two sizes, which do not stack."""
KEYS = ("reward", "on_path_fraction", "large_deviations", "arrived", "n_instructions")


@pytest.fixture(scope="module")
def models() -> dict[str, object]:
    return train_models(SMALL)


def _walk(models: dict[str, object], i: int, policy: str) -> object:
    return new_walk(i, policy, SMALL, models, ROUTE_NAMES[i % 3])[0]


def test_a_batch_of_one_is_the_walk_alone(models: dict[str, object]) -> None:
    for policy in ("ping", "mpc_agnostic", "navcog"):
        alone = _walk(models, 1, policy).run()  # type: ignore[attr-defined]
        (batched,) = run_lockstep([_walk(models, 1, policy)], execute)  # type: ignore[list-item]
        assert np.array_equal(alone.true, batched.true), policy
        assert np.array_equal(alone.est, batched.est), policy
        assert alone.events == batched.events, policy


def test_ping_over_members_of_two_sizes_walks_the_same_batched_or_not() -> None:
    models = train_models(PLANNER)
    pairs = [(i, "ping") for i in range(2)]
    batched = run_batch(BatchTask(pairs, PLANNER, models))
    for (i, p), row in zip(pairs, batched, strict=True):
        alone = run_trial(TrialTask(i, p, PLANNER, models))
        assert {k: row[k] for k in KEYS} == {k: alone[k] for k in KEYS}, (i, p)
        assert row["_log"] == alone["_log"], (i, p)


def test_navcog_walks_are_the_same_batched_or_not(models: dict[str, object]) -> None:
    pairs = [(i, p) for i in range(2) for p in ("navcog", "ping")]
    batched = run_batch(BatchTask(pairs, SMALL, models))
    for (i, p), row in zip(pairs, batched, strict=True):
        alone = run_trial(TrialTask(i, p, SMALL, models))
        if p == "navcog":
            assert row["_log"] == alone["_log"], (i, p)
        # planners served together differ at most by the rounding of batched products;
        # on these walks that changes no decision
        assert {k: row[k] for k in KEYS} == {k: alone[k] for k in KEYS}, (i, p)


def test_experts_of_many_walkers_step_together_as_alone(models: dict[str, object]) -> None:
    a, b = fresh_experts(models), fresh_experts(models)
    with torch.no_grad():  # b adapted: its own new-user model and combiner differ
        for p in b.trainable():
            p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(3)))
    rng = np.random.default_rng(0)
    xa = rng.standard_normal((5, a.input_size)).astype(np.float32)
    xb = rng.standard_normal((3, b.input_size)).astype(np.float32)
    sa = tuple(0.1 * rng.standard_normal(s.shape).astype(np.float32) for s in a.initial_state(5))
    sb = tuple(0.1 * rng.standard_normal(s.shape).astype(np.float32) for s in b.initial_state(3))
    ya, sa2 = a.step(xa, sa)
    yb, sb2 = b.step(xb, sb)
    ha, hb = prepare(a), prepare(b)
    assert ha.group == hb.group and ha.stack is not None
    (ra, rb) = execute(
        [
            StepRequest(ha, xa, to_executor_state(ha, sa)),
            StepRequest(hb, xb, to_executor_state(hb, sb)),
        ]
    )
    assert np.allclose(ra[0], ya, atol=1e-5) and np.allclose(rb[0], yb, atol=1e-5)
    assert np.allclose(ra[1][0], to_executor_state(ha, sa2)[0], atol=1e-5)
    assert np.allclose(rb[1][1], to_executor_state(hb, sb2)[1], atol=1e-5)


def test_members_of_negligible_weight_are_left_out_within_their_bound(
    models: dict[str, object],
) -> None:
    a, b = fresh_experts(models), fresh_experts(models)
    with torch.no_grad():  # a: every member weighs something, some of them little
        w = a.combiner.weight
        w.copy_(torch.randn(w.shape, generator=torch.Generator().manual_seed(5)))
        w[:, : w.shape[1] - 3] *= 1e-3  # all but the last member
    rng = np.random.default_rng(1)
    x = rng.standard_normal((6, a.input_size)).astype(np.float32)
    st = tuple(0.5 * rng.standard_normal(s.shape).astype(np.float32) for s in a.initial_state(6))
    exact = prepare(a)
    assert exact.stack is not None and exact.stack.active is None
    n = exact.stack.m + exact.stack.own
    (y_exact, _), (y_b, _) = execute(
        [
            StepRequest(exact, x, to_executor_state(exact, st)),
            StepRequest(prepare(b), x, to_executor_state(prepare(b), st)),
        ]
    )
    # each member's bound, as the module docstring defines it; tolerances that leave out
    # 1, 2, ... of them (smallest first)
    bound = np.sort(np.abs(exact.stack.w_out.numpy().reshape(3, n, -1)).sum(2).max(0))
    assert n >= 3 and prepare(a, member_tolerance=0.99 * bound[0]).stack.active is None
    left_out, sparse = [], []
    for tol in np.cumsum(bound[: n - 1]) * 1.0001:
        h = prepare(a, member_tolerance=float(tol))
        s = h.stack
        assert s is not None and s.active is not None
        assert 0 < s.dropped_bound <= tol and s.active.any() and not s.active.all()
        left_out.append(int((~s.active).sum()))
        ((y, (hn, cn)),) = execute([StepRequest(h, x, to_executor_state(h, st))])
        # each output moves by at most the left-out members' bound, in its units
        assert np.all(np.abs(y - y_exact) <= s.dropped_bound * s.out_std + 1e-5)
        if s.active.sum() <= SPARSE_SHARE * len(s.active):  # most left out: not stepped
            sparse.append(tol)
            assert not hn[~s.active].any() and not cn[~s.active].any()
        # served between schemes that keep every member, each answer is its own
        (rb, r, rb2) = execute(
            [
                StepRequest(prepare(b), x, to_executor_state(prepare(b), st)),
                StepRequest(h, x, to_executor_state(h, st)),
                StepRequest(prepare(b), x, to_executor_state(prepare(b), st)),
            ]
        )
        kept = s.active
        assert np.allclose(r[0], y, atol=1e-5)
        assert np.allclose(r[1][0][kept], hn[kept], atol=1e-5)  # the kept members' states
        assert np.allclose(rb[0], y_b, atol=1e-5) and np.allclose(rb2[0], y_b, atol=1e-5)
    assert left_out == list(range(1, n))
    assert sparse and len(sparse) < len(left_out)  # both ways of stepping were served
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="member_tolerance"):
            prepare(a, member_tolerance=bad)
        with pytest.raises(ValueError, match="member_tolerance"):
            MPCConfig(member_tolerance=bad)


@pytest.mark.parametrize("which", ["agnostic", "experts"])
def test_prefix_shared_rollout_equals_the_plain_one(models: dict[str, object], which: str) -> None:
    from pingnav.building.default import default_building
    from pingnav.dynamics.spec import SurroundingsEncoder

    model = models["agnostic"] if which == "agnostic" else fresh_experts(models)
    plan = default_building()
    enc = SurroundingsEncoder.shared(plan, model.spec)  # type: ignore[attr-defined]
    rng = np.random.default_rng(1)
    t = np.arange(9) * 0.5
    pose = np.stack([1.0 + 0.6 * t, 0.2 * np.sin(t), 0.1 * np.cos(t)], axis=1)[None]
    vocab = encode_vocabulary()
    hist = History(pose, vocab[np.zeros((1, 8), dtype=int)], np.array([0.0]), np.array([1]))
    seqs = np.zeros((12, 6), dtype=np.int64)  # re-timings of one instruction, and repeats
    seqs[np.arange(12), rng.integers(0, 6, 12)] = rng.integers(1, len(vocab), 12)
    seqs[6:] = seqs[:6]
    cur = warm_start(model, hist, enc)  # type: ignore[arg-type]
    plain = rollout_from(
        model,  # type: ignore[arg-type]
        Cursor(
            take_state(cur.state, np.zeros(12, dtype=int)),
            np.repeat(cur.last_step, 12, 0),
            np.repeat(cur.pose, 12, 0),
            np.repeat(cur.beta, 12, 0),
            np.repeat(cur.floor, 12, 0),
            np.repeat(cur.features, 12, 0),
        ),
        vocab[seqs],
        enc,
    )
    handle = prepare(model)  # type: ignore[arg-type]
    cur2 = drive(warm_start_steps(handle, hist, enc))
    tree = drive(rollout_tree(handle, cur2, seqs, vocab, enc))
    assert np.allclose(tree.pose, plain.pose, atol=1e-4)
    assert tree.rows < 12 * 6  # the repeated half and the shared prefixes are stepped once


def test_a_copy_goes_on_on_its_own(models: dict[str, object]) -> None:
    walk = _walk(models, 0, "navcog")
    for _ in range(40):
        walk.step()  # type: ignore[attr-defined]
    same = walk.copy()  # type: ignore[attr-defined]
    fresh = walk.copy(np.random.SeedSequence(99))  # type: ignore[attr-defined]
    for w in (walk, same, fresh):
        for _ in range(60):
            w.step()
    a, b, c = walk.log(), same.log(), fresh.log()  # type: ignore[attr-defined]
    assert np.array_equal(a.true, b.true)  # the same streams: the same future
    assert not np.array_equal(a.true, c.true)  # fresh noise: another future
    assert np.array_equal(a.true[:41], c.true[:41])  # the shared past
    assert walk.plan is fresh.plan  # type: ignore[attr-defined]


def test_unbatched_config_runs_the_reference_path(models: dict[str, object]) -> None:
    cfg = dataclasses.replace(SMALL, trials=1, batch=False)
    rows = run_batch(BatchTask([(0, "mpc_agnostic")], cfg, models))
    ref = run_trial(TrialTask(0, "mpc_agnostic", cfg, models))
    assert {k: rows[0][k] for k in KEYS} == {k: ref[k] for k in KEYS}


# ---------------------------------------------------------------------------- any building
CMU_ROUTE = ("EDITOR_node_1498751018814", "EDITOR_node_1495740151569")


def test_navigation_walks_the_cmu_map_and_the_willow_grid(shared_data: object) -> None:
    from pathlib import Path

    from pingnav.experiments.navigation import walk_routes

    base = Path(str(shared_data)) / "maps"
    cases = [
        (str(base / "cmu-hulop"), (CMU_ROUTE,)),
        (str(base / "willow" / "willow-full-0.05.yaml"), (("n70", "n95"),)),
    ]
    for map_spec, routes in cases:
        cfg = dataclasses.replace(
            SMALL, map=map_spec, routes=routes, policies=("navcog",), max_time_s=40.0
        )
        plan, named = walk_routes(cfg)
        assert plan.beacons and "beacons_placed" in plan.provenance  # neither map has any
        (name,) = named
        assert name == f"{routes[0][0]}:{routes[0][1]}"
        rows = run_batch(BatchTask([(0, "navcog")], cfg, {}))
        assert rows[0]["route"] == name and rows[0]["n_instructions"] > 0
        # the walker moved along the route, on the map's floor
        true = np.array(rows[0]["_log"]["true"])
        assert np.hypot(*(true[-1, :2] - true[0, :2])) > 5.0


def test_beacons_placed_by_the_rule_stand_on_corridor_walls() -> None:
    from pingnav.building.default import corridor_beacons, default_building

    plan = default_building()
    floor_of = {k: n.floor for k, n in plan.nodes.items()}
    placed = corridor_beacons(plan.links.values(), floor_of, 10.0)
    assert len(placed) > 50
    from shapely.geometry import LineString, Point

    walls = [(lk, LineString(lk.coords)) for lk in plan.links.values() if not lk.is_connector]
    for b in placed[:40]:
        d = min(
            abs(line.distance(Point(b.x, b.y)) - lk.width_m / 2.0)
            for lk, line in walls
            if floor_of[lk.start] == b.floor
        )
        assert d < 1e-6  # half a corridor width from some walkway's centre line


def test_map_options_of_the_cli(tmp_path: object, shared_data: object) -> None:
    from pathlib import Path

    from pingnav.cli import main

    grid = Path(str(shared_data)) / "maps" / "willow" / "willow-full-0.05.yaml"
    out = Path(str(tmp_path)) / "walk"
    code = main(
        ["simulate", "--map", str(grid), "--from", "n70", "--to", "n95", "--max-time", "30",
         "--out", str(out)]
    )  # fmt: skip
    assert code == 0 and (out / "metrics.json").is_file()
    assert main(["simulate", "--map", str(grid), "--out", str(out) + "2"]) == 2
    bad = ["experiment", "navigation", "--routes", "n70", "--out", str(out) + "3"]
    assert main(bad) == 2
