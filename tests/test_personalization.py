"""Personalization schemes: the step contract and saved state of every scheme, the
experts' combiner on toy walkers, the new-user model of the weighted experts, the guard
against exploding updates, and checkpoints that survive being killed mid-write."""

from __future__ import annotations

import copy
import math
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest
import torch

from pingnav.data.schema import Dataset, UserInfo, Walk, instructions_frame, samples_frame
from pingnav.dynamics.base import DynamicsModel, load_model, save_model
from pingnav.dynamics.contract import check_model, make_inputs
from pingnav.dynamics.evaluate import make_windows, predict_windows, window_errors
from pingnav.dynamics.lstm import LSTMModel
from pingnav.dynamics.rollout import free_run_sq_error, sequence_windows
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import Segment, TransitionSet, build_transitions, slice_segment
from pingnav.experiments.adaptation import stream_batches
from pingnav.mdp.reparam import wrap
from pingnav.personalization.schemes import (
    AGNOSTIC,
    PAPER_RULE,
    SCHEME_NAMES,
    Batch,
    Experts,
    Scheme,
    SchemeConfig,
    bayes_linear_update,
    expert_plan,
    hold_out,
    make_scheme,
    segment_batch,
    train_agnostic,
    train_expert,
    train_experts,
    train_member,
)

DT = 0.5
NONE = FeatureSpec(surroundings="none")
USERS = ("A", "B", "C")
RATES = {"A": 0.3, "B": -0.3, "C": 0.0}
"""The earlier users' constant turn rates [rad/s] (all at 1 m/s, heading along the velocity)."""
ADAPT = replace(
    PAPER_RULE,
    adapt_iters=20,
    adapt_lr=0.02,
    momentum=0.9,
    l2=1e-4,
    clip_norm=1.0,
    explode_factor=10.0,
)
"""Adaptation pinned here, not taken from the defaults (which are tuned for long streams of
real walking: a gentle closed-form update of the speed weights over many batches). These
tests characterise the paper's rule (SGD on the combiner and the new-user model, from the
experts' mean); they adapt on four 30 s batches of toy walkers, so each update takes 20
iterations at 0.02: enough for the combiner and the new-user model to learn a toy walker
in those four batches."""
SMALL = replace(ADAPT, pretrain_updates=60, expert_updates=100)
"""Pretraining just long enough to change every scheme (the contract tests)."""
EXPERT = replace(ADAPT, expert_updates=250)
"""Experts that learn their user's constant turn rate (one-step MSE ~1e-5)."""
BATCH_STEPS = 60
"""30 s of walking per update."""
K = TypeVar("K")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ---------------------------------------------------------------------------- synthetic data
def _walk(
    wid: str,
    user: str,
    rho: np.ndarray,
    beta_dot: np.ndarray,
    alpha_dot: np.ndarray,
    rng: np.random.Generator,
) -> Walk:
    """The walk of the given steps (speed, velocity-direction and heading rates) from a
    random start; heading starts along the velocity."""
    x0, y0 = rng.uniform(-20.0, 20.0, 2)
    h0 = rng.uniform(-3.0, 3.0)
    beta = h0 + np.cumsum(beta_dot * DT)
    x = x0 + np.concatenate([[0.0], np.cumsum(rho * DT * np.cos(beta))])
    y = y0 + np.concatenate([[0.0], np.cumsum(rho * DT * np.sin(beta))])
    h = h0 + np.concatenate([[0.0], np.cumsum(alpha_dot * DT)])
    t = np.arange(len(rho) + 1) * DT
    pose = np.stack([x, y, wrap(h), np.zeros_like(t)], axis=1)
    return Walk(wid, user, "r", samples_frame(t, pose, None, wid), instructions_frame([], wid))


def _transitions(walks: list[Walk]) -> TransitionSet:
    users = {w.user_id: UserInfo(w.user_id) for w in walks}
    return build_transitions(Dataset("synthetic", walks, users, sample_period_s=DT), NONE)


def turning(user: str, rate: float, n_walks: int, steps: int, seed: int) -> TransitionSet:
    """Walks at 1 m/s with a constant turn rate (circles, heading along the velocity)."""
    rng = np.random.default_rng(seed)
    ones = np.ones(steps)
    return _transitions(
        [_walk(f"{user}{i}", user, ones, rate * ones, rate * ones, rng) for i in range(n_walks)]
    )


def swaying(user: str, n_walks: int, steps: int, seed: int) -> TransitionSet:
    """Walks straight on at 1 m/s while the heading sways +-0.3 rad every step (a heading
    rate of +-0.6 rad/s alternating in sign): unlike every walker whose heading follows
    the velocity, and not a mix of them (the experts all have alpha_dot = beta_dot)."""
    rng = np.random.default_rng(seed)
    k = np.arange(steps)
    walks = []
    for i in range(n_walks):
        sway = 0.6 * np.where(k % 2 == 0, 1.0, -1.0) * rng.choice([-1.0, 1.0])
        walks.append(_walk(f"{user}{i}", user, np.ones(steps), np.zeros(steps), sway, rng))
    return _transitions(walks)


def stream(data: TransitionSet, steps: int = BATCH_STEPS) -> list[list[Segment]]:
    """``data`` in walking order cut into batches of ``steps`` target steps (the
    adaptation experiment's own stream)."""
    return stream_batches(data, steps)


@pytest.fixture(scope="module")
def prior() -> TransitionSet:
    """Three earlier users, three 30 s walks each."""
    sets = [turning(u, RATES[u], 3, 60, seed=i + 1) for i, u in enumerate(USERS)]
    return TransitionSet(NONE, [s for d in sets for s in d], "true", "synthetic")


@pytest.fixture(scope="module")
def experts(prior: TransitionSet) -> list[LSTMModel]:
    """One person-specific expert per earlier user."""
    return [train_expert(prior.of_users([u]), EXPERT, seed=i + 1) for i, u in enumerate(USERS)]


@pytest.fixture(scope="module")
def pretrained(prior: TransitionSet) -> dict[str, Scheme]:
    out = {}
    for name in SCHEME_NAMES:
        sc = make_scheme(name, NONE, SMALL)
        sc.pretrain(prior)
        out[name] = sc
    return out


@pytest.fixture(scope="module")
def sway_adapt() -> list[list[Segment]]:
    """Four 30 s batches of the swaying walker."""
    b = stream(swaying("S", 4, 61, seed=5))
    assert len(b) == 4 and all(sum(s.n_steps - 1 for s in x) == BATCH_STEPS for x in b)
    return b


@pytest.fixture(scope="module")
def sway_test() -> TransitionSet:
    return swaying("S", 2, 60, seed=6)


def with_experts(name: str, prior: TransitionSet, experts: list[LSTMModel]) -> Experts:
    sc = make_scheme(name, NONE, EXPERT)
    assert isinstance(sc, Experts)
    sc.set_units(prior)
    sc.set_experts(experts, list(USERS))
    return sc


# ---------------------------------------------------------------------------- state helpers
def weights_of(sc: Scheme) -> dict[str, np.ndarray]:
    """Every torch tensor of the scheme's modules (state_dict), by name."""
    return {
        f"{n}/{k}": v.detach().numpy().copy()
        for n, mod in sc.modules().items()
        for k, v in mod.state_dict().items()
    }


def momentum_of(sc: Scheme) -> dict[int, np.ndarray]:
    """The adaptation optimizer's momentum buffers, by parameter index."""
    st = sc.optimizer().state_dict()["state"]
    return {i: s["momentum_buffer"].detach().numpy().copy() for i, s in st.items()}


def same(a: Mapping[K, np.ndarray], b: Mapping[K, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def predictions(m: DynamicsModel, data: TransitionSet) -> list[np.ndarray]:
    return [m.predict_sequence(x[None])[0][0] for x, _ in segment_batch(list(data))]


# ---------------------------------------------------------------------------- 1. contract
@pytest.mark.parametrize("name", SCHEME_NAMES)
def test_every_scheme_keeps_the_contract_and_its_adapted_state_across_save_load(
    name: str,
    pretrained: dict[str, Scheme],
    sway_adapt: list[list[Segment]],
    sway_test: TransitionSet,
    tmp_path: Path,
) -> None:
    sc = pretrained[name]
    assert sc.name == name and sc.space == "reparam" and sc.n_updates == 0
    check_model(sc, tmp_dir=tmp_path)  # save and load through the model registry
    x = make_inputs(sc, 3, 6, np.random.default_rng(4))
    fresh = make_scheme(name, NONE, SMALL)
    # pretraining changed what every scheme predicts (scratch: only its units)
    assert not np.array_equal(sc.predict_sequence(x)[0], fresh.predict_sequence(x)[0])
    if isinstance(sc, Experts):
        assert sc.expert_names == list(USERS)
        assert len(sc.weights()) == 3 + (name == "experts")

    for b in sway_adapt[:2]:
        rep = sc.update(segment_batch(b))
        assert rep.accepted and rep.reason == ""
        assert math.isfinite(rep.loss_after) and rep.loss_after < rep.loss_before
    assert sc.n_updates == 2 and sc.events == []
    check_model(sc, seed=1, tmp_dir=tmp_path)

    path = save_model(sc, tmp_path / f"{name}.npz")
    back = load_model(path, expect_spec=NONE)
    assert isinstance(back, Scheme) and type(back) is type(sc)
    assert back.n_updates == 2 and back.config == sc.config
    saved = sc.arrays()
    assert any(k.startswith("opt/") for k in saved)  # momentum buffers are saved
    assert same(back.arrays(), saved)
    assert same(momentum_of(back), momentum_of(sc)) and len(momentum_of(sc)) > 0
    assert all(
        np.array_equal(p, q)
        for p, q in zip(predictions(back, sway_test), predictions(sc, sway_test), strict=True)
    )
    assert back.one_step_mse(sway_test) == sc.one_step_mse(sway_test)

    # the next update continues exactly where the saved one left off; without the
    # momentum buffers (a reload that dropped them) it would not
    forgetful = type(sc).from_arrays(
        NONE, sc.config_dict(), {k: v for k, v in saved.items() if not k.startswith("opt/")}
    )
    assert isinstance(forgetful, Scheme) and same(weights_of(forgetful), weights_of(sc))
    nxt = segment_batch(sway_adapt[2])
    for m in (sc, back, forgetful):
        assert m.update(nxt).accepted
    assert back.n_updates == sc.n_updates == 3
    assert same(weights_of(back), weights_of(sc))
    assert same(momentum_of(back), momentum_of(sc))
    assert not same(weights_of(forgetful), weights_of(sc))


@pytest.mark.parametrize("name", SCHEME_NAMES)
def test_a_twin_updates_apart_and_as_the_scheme_itself_would(
    name: str, pretrained: dict[str, Scheme], sway_adapt: list[list[Segment]]
) -> None:
    sc = copy.deepcopy(pretrained[name])  # the fixture is shared with other tests
    assert sc.update(segment_batch(sway_adapt[0])).accepted  # momentum to carry over
    x = make_inputs(sc, 2, 5, np.random.default_rng(8))
    sc.predict_sequence(x)  # fill the caches a twin leaves behind
    w0, m0, y0 = weights_of(sc), momentum_of(sc), sc.predict_sequence(x)[0]
    tw = sc.twin()
    assert type(tw) is type(sc) and same(weights_of(tw), w0) and same(momentum_of(tw), m0)
    if isinstance(sc, Experts):
        assert isinstance(tw, Experts)
        assert all(a is b for a, b in zip(tw.expert_models, sc.expert_models, strict=True))
        assert tw.combiner is not sc.combiner and tw.new_user is not sc.new_user
    nxt = segment_batch(sway_adapt[1])
    assert tw.update(nxt).accepted and tw.n_updates == sc.n_updates + 1
    assert not same(weights_of(tw), w0)
    # the scheme itself is untouched: weights, momentum, predictions
    assert same(weights_of(sc), w0) and same(momentum_of(sc), m0)
    assert np.array_equal(sc.predict_sequence(x)[0], y0)
    # and updating it in place with the same batch gives what the twin got
    assert sc.update(nxt).accepted
    assert same(weights_of(sc), weights_of(tw)) and same(momentum_of(sc), momentum_of(tw))
    assert np.array_equal(sc.predict_sequence(x)[0], tw.predict_sequence(x)[0])


def test_an_update_trained_in_the_trainer_process_is_the_update_in_place(
    prior: TransitionSet, experts: list[LSTMModel], sway_adapt: list[list[Segment]]
) -> None:
    """The service's trainer (:mod:`pingnav.service.trainer`) updates a twin in its own
    process; what comes back is the update made in place, over the very same experts
    (the objects the service's sessions share), and the scheme sent is not touched."""
    from pingnav.service.trainer import Trainer

    sc = with_experts("experts", prior, experts)
    assert sc.update(segment_batch(sway_adapt[0])).accepted
    here = sc.twin()
    nxt = segment_batch(sway_adapt[1])
    trainer = Trainer(experts, nice=0)
    try:
        sent = sc.twin()
        w_sent = weights_of(sent)
        back, rep = trainer.train(sent, nxt)
        again, _ = trainer.train(back, segment_batch(sway_adapt[2]))  # the worker goes on
    finally:
        trainer.close()
    assert same(weights_of(sent), w_sent)  # the scheme sent stays as it was
    mine = here.update(nxt)
    assert rep.accepted == mine.accepted and rep.loss_before == mine.loss_before
    assert isinstance(back, Experts) and back.n_updates == here.n_updates
    assert all(a is b for a, b in zip(back.expert_models, experts, strict=True))
    for k, v in weights_of(here).items():
        assert np.allclose(weights_of(back)[k], v, rtol=1e-5, atol=1e-7), k
    for k, v in momentum_of(here).items():
        assert np.allclose(momentum_of(back)[k], v, rtol=1e-5, atol=1e-7), k
    assert again.n_updates == here.n_updates + 1 and again.expert_models[0] is experts[0]


def test_unfitted_schemes_keep_the_contract_too(tmp_path: Path) -> None:
    for name in SCHEME_NAMES:
        check_model(make_scheme(name, NONE, SMALL), tmp_dir=tmp_path)


# ---------------------------------------------------------------------------- 2. combiner
@pytest.mark.parametrize("name", ["experts", "experts_ns"])
def test_the_combiner_turns_to_the_expert_of_the_walker(
    name: str, prior: TransitionSet, experts: list[LSTMModel]
) -> None:
    for e, u in zip(experts, USERS, strict=True):  # each expert knows its own walker
        assert e.one_step_mse(prior.of_users([u])) < 1e-3
    sc = with_experts(name, prior, experts)
    w0 = sc.weights()
    # the experts' mean to start with: 1/M on the diagonal of each member's 3 x 3 block,
    # which weights() averages (with the zeros off it) to 1/(3M)
    assert np.allclose(w0[:3], 1.0 / (3 * len(USERS)))
    if name == "experts":
        assert w0[3] == 0.0  # the new-user model has no say yet
    walker_b = turning("B", RATES["B"], 4, 61, seed=21)  # new walks of user B
    held_out = turning("B", RATES["B"], 2, 60, seed=22)
    mse0 = sc.one_step_mse(held_out)
    batches = stream(walker_b)
    assert len(batches) == 4
    for b in batches:
        assert sc.update(segment_batch(b)).accepted
    w = sc.weights()
    others = np.delete(w, 1)
    assert w[1] > 1.4 * w0[1]  # B's expert gained weight ...
    assert w[1] > 1.4 * others.max()  # ... and has more than any other member
    assert np.all(np.abs(w[[0, 2]] - w0[[0, 2]]) < 0.3 * w0[0])  # A's and C's kept theirs
    assert sc.one_step_mse(held_out) < 0.01 * mse0


# ---------------------------------------------------------------------------- 3. new user
def test_the_new_user_model_learns_what_no_mix_of_experts_can(
    prior: TransitionSet,
    experts: list[LSTMModel],
    sway_adapt: list[list[Segment]],
    sway_test: TransitionSet,
) -> None:
    # (ADAPT: with 20 iterations at 0.02 per update, four updates teach the new-user model)
    with_nu = with_experts("experts", prior, experts)
    without = with_experts("experts_ns", prior, experts)
    mse0 = with_nu.one_step_mse(sway_test)
    assert without.one_step_mse(sway_test) == pytest.approx(mse0)  # new-user weight 0
    for b in sway_adapt:
        batch = segment_batch(b)
        assert with_nu.update(batch).accepted and without.update(batch).accepted
    mse_nu, mse_ns = with_nu.one_step_mse(sway_test), without.one_step_mse(sway_test)
    assert mse_nu < 0.05 * mse0  # learned the sway
    assert mse_ns > 0.5 * mse0  # the experts' outputs cannot make it
    assert mse_nu < 0.1 * mse_ns
    w = with_nu.weights()
    assert w[3] == w.max()  # the new-user model carries the prediction


# ---------------------------------------------------------------------------- 4. the guard
def _nan_targets(batch: Batch) -> Batch:
    (x, y), *rest = batch
    y = y.copy()
    y[len(y) // 2, 0] = np.nan
    return [(x, y), *rest]


def _inf_inputs(batch: Batch) -> Batch:
    (x, y), *rest = batch
    x = x.copy()
    x[3, 1] = np.inf
    return [(x, y), *rest]


@pytest.mark.parametrize("scheme", ["scratch", "experts"])
@pytest.mark.parametrize("bad", ["nan_targets", "inf_inputs", "absurd_lr"])
def test_a_bad_update_is_rejected_and_undone(
    scheme: str,
    bad: str,
    prior: TransitionSet,
    experts: list[LSTMModel],
    sway_adapt: list[list[Segment]],
) -> None:
    if scheme == "experts":
        sc: Scheme = with_experts(scheme, prior, experts)
    else:
        sc = make_scheme(scheme, NONE, EXPERT)
        sc.pretrain(prior)
    good = [segment_batch(b) for b in sway_adapt]
    assert sc.update(good[0]).accepted  # momentum to keep
    w1, m1, p1 = weights_of(sc), momentum_of(sc), sc.arrays()
    assert len(m1) == len(sc.trainable())
    lr = sc.config.adapt_lr
    opt = sc.optimizer()
    if bad == "absurd_lr":  # SGD steps are taken (and explode), then must be undone
        for g in opt.param_groups:
            g["lr"] = 1e6
        batch = good[1]
    else:
        batch = _nan_targets(good[1]) if bad == "nan_targets" else _inf_inputs(good[1])
    rep = sc.update(batch)
    assert not rep.accepted
    # (an absurd rate blows the loss up, or past float range after a few steps)
    want = r"loss exploded|non-finite loss" if bad == "absurd_lr" else r"non-finite loss or grad"
    assert re.match(want, rep.reason), rep.reason
    assert sc.events == [{"update": 1, "event": "rejected", "reason": rep.reason}]
    assert sc.n_updates == 1
    assert same(weights_of(sc), w1) and same(momentum_of(sc), m1) and same(sc.arrays(), p1)
    assert all(torch.isfinite(p).all() for p in sc.trainable())

    for g in sc.optimizer().param_groups:
        g["lr"] = lr
    rep = sc.update(good[1])  # a good update after the bad one goes through
    assert rep.accepted and rep.loss_after < rep.loss_before
    assert sc.n_updates == 2 and len(sc.events) == 1
    assert not same(weights_of(sc), w1)


def test_an_absurd_adaptation_rate_is_refused_from_the_first_update(
    prior: TransitionSet, sway_adapt: list[list[Segment]], tmp_path: Path
) -> None:
    sc = make_scheme("finetune_mh", NONE, replace(SMALL, pretrain_updates=20, adapt_lr=1e6))
    sc.pretrain(prior)
    w0 = weights_of(sc)
    saved = save_model(sc, tmp_path / "before.npz")
    for k, b in enumerate(sway_adapt[:2]):
        rep = sc.update(segment_batch(b))
        assert not rep.accepted and rep.loss_after == rep.loss_before
        assert re.match(r"loss exploded|non-finite", rep.reason), rep.reason
        assert len(sc.events) == k + 1 and sc.events[k]["update"] == 0
    assert sc.n_updates == 0 and same(weights_of(sc), w0)
    assert momentum_of(sc) == {}  # no momentum left behind either
    assert same(load_model(saved).arrays(), sc.arrays())


# ---------------------------------------------------------------------------- 5. checkpoints
CHILD = r"""
import os, sys
import torch
torch.set_num_threads(1)
from pingnav.dynamics.base import save_model
from pingnav.dynamics.spec import FeatureSpec
from pingnav.personalization.schemes import SchemeConfig, make_scheme

path = sys.argv[1]
versions = [
    make_scheme("finetune", FeatureSpec(surroundings="none"), SchemeConfig(seed=s))
    for s in (11, 12)
]
versions[1].n_updates = 1
sys.stdout.write("ready\n")
sys.stdout.flush()
for _ in sys.stdin:  # one saver per line: it saves once, says its pid, then saves on
    pid = os.fork()
    if pid == 0:
        try:
            save_model(versions[0], path)
            sys.stdout.write(f"{os.getpid()}\n")
            sys.stdout.flush()
            i = 1
            while True:
                save_model(versions[i % 2], path)
                i += 1
        finally:
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    sys.stdout.write(f"{status}\n")
    sys.stdout.flush()
"""
"""A process that builds two versions of a scheme once (importing torch takes seconds),
then forks a saver each time it is asked: the saver writes the versions in turn to the
same path as fast as it can until it is killed."""


def _line(proc: subprocess.Popen[bytes], timeout: float = 60.0) -> str:
    assert proc.stdout is not None
    fd, buf = proc.stdout.fileno(), b""
    end = time.monotonic() + timeout
    while not buf.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
        assert ready, f"no word from the saving process in {timeout} s"
        chunk = os.read(fd, 1)
        assert chunk, f"the saving process ended (exit code {proc.poll()})"
        buf += chunk
    return buf.decode().strip()


def test_a_checkpoint_killed_mid_save_is_always_whole(tmp_path: Path) -> None:
    folder = tmp_path / "ckpt"
    folder.mkdir()
    path = folder / "scheme.npz"
    versions = []
    for s in (11, 12):
        v = make_scheme("finetune", NONE, SchemeConfig(seed=s))
        v.n_updates = s - 11
        versions.append(v.arrays())
    assert not same(versions[0], versions[1])
    temp = re.compile(rf"^\.{re.escape(path.name)}\..+\.npz$")  # save_model's temporary files
    rng = np.random.default_rng(2024)
    leftovers, saver = 0, 0
    err_file = tmp_path / "child.err"
    with err_file.open("wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(path)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=err,
        )
    assert proc.stdin is not None
    try:
        assert _line(proc) == "ready"
        for _ in range(5):
            proc.stdin.write(b"go\n")
            proc.stdin.flush()
            saver = int(_line(proc))  # it has saved once: the file exists
            assert path.is_file()
            time.sleep(rng.uniform(0.05, 0.3))
            try:
                os.kill(saver, signal.SIGKILL)
            except ProcessLookupError:
                pytest.fail(f"the saver died before the kill: {err_file.read_text()}")
            status = int(_line(proc))
            saver = 0
            assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
            loaded = load_model(path, expect_spec=NONE)  # the checkpoint itself loads ...
            assert isinstance(loaded, Scheme) and loaded.name == "finetune"
            got = loaded.arrays()
            which = [i for i, v in enumerate(versions) if same(got, v)]
            assert len(which) == 1  # ... as one of the two versions, exactly
            assert loaded.config.seed == 11 + which[0] and loaded.n_updates == which[0]
            others = [p.name for p in folder.iterdir() if p != path]
            assert all(temp.match(n) for n in others), others  # nothing else was written
            leftovers = len(others)
        proc.stdin.close()
        assert proc.wait(timeout=30) == 0
    finally:
        if saver:
            try:
                os.kill(saver, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the kills came mid-write (a save is ~99% writing): the temporary files were left
    assert leftovers >= 1


# ---------------------------------------------------------------------------- 6. bad asks
def test_unknown_schemes_and_empty_batches(
    prior: TransitionSet, sway_adapt: list[list[Segment]]
) -> None:
    with pytest.raises(ModelError, match=r"unknown scheme 'experts_mh'; known: scratch, "):
        make_scheme("experts_mh", NONE)
    sc = make_scheme("scratch", NONE, EXPERT)
    sc.pretrain(prior)
    assert sc.update(segment_batch(sway_adapt[0])).accepted
    before, m = weights_of(sc), momentum_of(sc)
    d = NONE.input_size
    empty = np.zeros((0, d), np.float32), np.zeros((0, 3), np.float32)
    for batch in ([], [empty], segment_batch([slice_segment(sway_adapt[1][0], 0, 1)])):
        rep = sc.update(batch)
        assert not rep.accepted and rep.reason == "empty batch"
        assert sc.n_updates == 1 and sc.events == []
        assert same(weights_of(sc), before) and same(momentum_of(sc), m)


def test_segment_batch_gives_teacher_forced_sequences(sway_adapt: list[list[Segment]]) -> None:
    segs = sway_adapt[0]
    batch = segment_batch([*segs, slice_segment(segs[0], 0, 1)])  # a one-step piece: dropped
    assert len(batch) == len(segs)
    for (x, y), s in zip(batch, segs, strict=True):
        assert x.shape == (s.n_steps - 1, NONE.input_size) and y.shape == (s.n_steps - 1, 3)
        assert x.dtype == y.dtype == np.float32
        assert np.allclose(x[1:, :3], y[:-1])  # the input carries the previous target
        assert np.allclose(y, s.reparam[1:])


# ---------------------------------------------------------------------------- 7. fast step
@pytest.mark.parametrize("name", ["experts", "experts_ns"])
def test_the_stacked_step_is_the_members_step_after_every_change(
    name: str, prior: TransitionSet, experts: list[LSTMModel], sway_adapt: list[list[Segment]]
) -> None:
    own: list[LSTMModel] = []  # copies of the experts: changed below, not shared
    for e in experts:
        c = type(e).from_arrays(e.spec, e.config_dict(), e.arrays())
        assert isinstance(c, LSTMModel)
        own.append(c)
    sc = with_experts(name, prior, own)
    good = [segment_batch(b) for b in sway_adapt]
    for b in good[:2]:
        assert sc.update(b).accepted
    rng = np.random.default_rng(7)
    seq = make_inputs(sc, 6, 8, rng)
    warm = sc.warmup(make_inputs(sc, 6, 5, rng))  # a state from predict_sequence

    def run(stacked: bool) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        sc.stacked = stacked
        st, ys = warm, []
        for k in range(seq.shape[1]):  # inputs in C and in Fortran order
            y, st = sc.step(np.asfortranarray(seq[:, k]) if k % 2 else seq[:, k], st)
            ys.append(y)
        sc.stacked = True
        return np.stack(ys, axis=1), st

    def stacked_vs_members() -> np.ndarray:
        """The stacked step's predictions, checked against the members' step."""
        assert sc.stacked_weights() is not None  # the fast path is the one taken
        keep = [s.copy() for s in warm]
        ys, st = run(True)
        ref, ref_st = run(False)
        assert all(np.array_equal(a, b) for a, b in zip(keep, warm, strict=True))
        assert np.abs(ys - ref).max() <= 1e-5 * max(1.0, np.abs(ref).max())
        for a, b in zip(st, ref_st, strict=True):
            assert a.shape == b.shape and a.dtype == b.dtype
            assert np.abs(a - b).max() <= 1e-5
        return ys

    before = stacked_vs_members()
    assert sc.update(good[2]).accepted  # another update: the stacked weights follow
    updated = stacked_vs_members()
    assert not np.allclose(updated, before, atol=1e-4)
    opt = sc.optimizer()
    lr = opt.param_groups[0]["lr"]
    for g in opt.param_groups:  # steps taken, then undone
        g["lr"] = 1e6
    assert not sc.update(good[3]).accepted
    for g in opt.param_groups:
        g["lr"] = lr
    assert np.array_equal(stacked_vs_members(), updated)
    with torch.no_grad():  # direct changes of the weights
        sc.combiner.bias.add_(0.1)
        own[0].net.lstm.weight_hh_l0.mul_(0.5)
    changed = stacked_vs_members()
    assert not np.allclose(changed, updated, atol=1e-4)
    sc.out_mean[0] += 0.1  # of the units, in place or not
    own[1].in_std = own[1].in_std * 2.0
    assert not np.allclose(stacked_vs_members(), changed, atol=1e-4)

    # members of other sizes: one after the other, as before
    small = type(own[0])(NONE, "reparam", replace(own[0].config, hidden=20))
    sc.set_experts([*own[:2], small], ["A", "B", "small"])
    assert sc.stacked_weights() is None
    y, st = sc.step(seq[:, 0], sc.initial_state(6))
    assert y.shape == (6, 3) and st[4].shape == (6, 1, 20)


# ---------------------------------------------------------------------------- 6. the start
# and the Bayesian combiner (issue 18)
BAYES = replace(
    EXPERT,
    agnostic_member=True,
    combiner_start="agnostic",
    combiner_rule="bayes",
    prior_steps=30.0,
    holdout_frac=0.2,
)
"""The weighted experts with a person-agnostic member to start from, the closed-form
combiner and the held-back check."""
ROLL = replace(BAYES, combiner_rule="rollout", rollout_sigma_m=1.0, rollout_prior=0.8)
"""The free-run combiner: each member weighed by its free runs' errors on the batches."""


@pytest.fixture(scope="module")
def agnostic(prior: TransitionSet) -> LSTMModel:
    """The person-agnostic member: one expert's LSTM on every earlier user."""
    return train_agnostic(prior, EXPERT)


def with_agnostic(
    name: str,
    prior: TransitionSet,
    experts: list[LSTMModel],
    agnostic: LSTMModel,
    cfg: SchemeConfig = BAYES,
) -> Experts:
    sc = make_scheme(name, NONE, cfg)
    assert isinstance(sc, Experts)
    sc.set_units(prior)
    sc.set_experts([*experts, agnostic], [*USERS, AGNOSTIC])
    return sc


def test_the_start_is_as_good_as_the_best_single_member_on_held_out_walks(
    prior: TransitionSet, experts: list[LSTMModel], agnostic: LSTMModel
) -> None:
    # new walks of the earlier users, none of them seen in training
    held = [turning(u, RATES[u], 2, 60, seed=40 + i) for i, u in enumerate(USERS)]
    data = TransitionSet(NONE, [s for d in held for s in d], "true", "synthetic")
    sc = with_agnostic("experts", prior, experts, agnostic)
    w = sc.weights()
    assert w[3] == pytest.approx(1.0 / 3) and np.all(w[[0, 1, 2, 4]] == 0.0)  # all on it
    windows = make_windows(data, 10, 40, 5)

    def scores(m: DynamicsModel) -> tuple[float, float]:
        return m.one_step_mse(data), float(window_errors(m, windows).epe_m.mean())

    start = scores(sc)
    singles = [scores(e) for e in [*experts, agnostic]]
    assert start[0] <= min(s[0] for s in singles) + 1e-9
    assert start[1] <= min(s[1] for s in singles) + 1e-6
    mean_start = with_experts("experts", prior, experts)  # the old start: the experts' mean
    assert start[1] < scores(mean_start)[1]


def test_the_bayesian_update_is_the_ridge_solution_of_all_data_seen() -> None:
    rng = np.random.default_rng(3)
    w0 = rng.normal(size=(3, 5))
    lam = 7.0
    phis = [rng.normal(size=(20, 5)) for _ in range(3)]
    ys = [rng.normal(size=(20, 3)) for _ in range(3)]
    w, p = w0, lam * np.eye(5)
    for phi, y in zip(phis, ys, strict=True):
        w, p = bayes_linear_update(w, p, phi, y)
    phi_all, y_all = np.concatenate(phis), np.concatenate(ys)
    # a second method: ridge towards w0, all at once, by least squares on augmented rows
    aug_x = np.concatenate([phi_all, np.sqrt(lam) * np.eye(5)])
    aug_y = np.concatenate([y_all, np.sqrt(lam) * w0.T])
    ridge = np.linalg.lstsq(aug_x, aug_y, rcond=None)[0].T
    assert np.allclose(w, ridge, atol=1e-10)
    assert np.allclose(p, lam * np.eye(5) + phi_all.T @ phi_all)


def _held_back_loss(sc: Scheme, batch: Batch) -> float:
    tx, ty, tm = sc._batch_tensors(batch)
    with torch.no_grad():
        return float(sc._loss(tx, ty, hold_out(tm, sc.config.holdout_frac)[1]))


def _mixed_batches(new: str = "D", rate: float = 0.15, other: str = "B") -> list[Batch]:
    """Batches of a new walker (D, between A and C), and batches whose held-back end is
    another walker (B)."""
    b = [segment_batch(x) for x in stream(turning(new, rate, 4, 61, seed=31))]
    a = segment_batch(stream(turning(other, RATES[other], 1, 61, seed=32))[0])
    mixed = [
        (np.concatenate([x[:48], xa[48:]]), np.concatenate([y[:48], ya[48:]]))
        for (x, y), (xa, ya) in zip(b[0], a, strict=False)
    ]
    return [b[0], mixed, b[1], mixed, b[2], b[3]]


@pytest.mark.parametrize(
    "kind", ["experts_bayes", "experts_diagonal", "experts_sgd", "experts_rollout", "finetune"]
)
def test_an_update_never_raises_the_held_back_loss_it_was_checked_against(
    kind: str,
    prior: TransitionSet,
    experts: list[LSTMModel],
    agnostic: LSTMModel,
    pretrained: dict[str, Scheme],
) -> None:
    if kind == "finetune":
        sc: Scheme = make_scheme("finetune", NONE, replace(SMALL, holdout_frac=0.2))
        sc.set_units(prior)
        sc.load_arrays(pretrained["finetune"].arrays())
    else:
        rule = {"experts_sgd": "sgd", "experts_rollout": "rollout"}.get(kind, "bayes")
        form = "diagonal" if kind == "experts_diagonal" else "full"
        cfg = replace(BAYES, combiner_rule=rule, combiner_form=form)
        sc = with_agnostic("experts", prior, experts, agnostic, cfg)
    accepted = 0
    # the free-run rule moves between members: its new walker is one of them (A), since
    # towards none of them (D) every move is rightly held back
    mixed = _mixed_batches("A", RATES["A"], "B") if kind == "experts_rollout" else _mixed_batches()
    for batch in mixed:
        before = _held_back_loss(sc, batch)
        w_before = weights_of(sc)
        rep = sc.update(batch)
        after = _held_back_loss(sc, batch)
        assert after <= before
        if rep.accepted:
            accepted += 1
        else:
            assert same(weights_of(sc), w_before)  # undone
    assert accepted >= 1
    if kind != "experts_diagonal":  # (the diagonal combiner cannot fit D's end worse here)
        assert any(e["event"] == "held back" for e in sc.events)


@pytest.mark.parametrize("rule", ["bayes", "rollout"])
def test_the_closed_form_rules_are_deterministic_and_survive_save_load(
    rule: str,
    prior: TransitionSet,
    experts: list[LSTMModel],
    agnostic: LSTMModel,
    sway_adapt: list[list[Segment]],
    sway_test: TransitionSet,
    tmp_path: Path,
) -> None:
    # the state each rule keeps across updates: the posterior precision, or the sums of
    # the members' free-run errors
    cfg, kept = (BAYES, "precision") if rule == "bayes" else (ROLL, "rollout_loss")
    a, b = (with_agnostic("experts", prior, experts, agnostic, cfg) for _ in range(2))
    for batch in sway_adapt[:2]:
        ra, rb = a.update(segment_batch(batch)), b.update(segment_batch(batch))
        assert ra.accepted == rb.accepted
    sa, sb = getattr(a, kept), getattr(b, kept)
    assert sa is not None and sb is not None
    assert same(weights_of(a), weights_of(b)) and np.array_equal(sa, sb)
    if rule == "bayes":
        assert not np.array_equal(sa[0], BAYES.prior_steps * np.eye(sa.shape[1]))
    back = load_model(save_model(a, tmp_path / f"{rule}.npz"), expect_spec=NONE)
    assert isinstance(back, Experts) and getattr(back, kept) is not None
    assert np.array_equal(getattr(back, kept), sa)
    nxt = segment_batch(sway_adapt[2])
    a.update(nxt)
    back.update(nxt)
    assert same(weights_of(back), weights_of(a))
    assert back.one_step_mse(sway_test) == a.one_step_mse(sway_test)


def test_bad_rule_settings_are_one_clear_error() -> None:
    with pytest.raises(ModelError, match="unknown combiner rule 'adam'"):
        SchemeConfig(combiner_rule="adam")
    with pytest.raises(ModelError, match="unknown combiner start"):
        SchemeConfig(combiner_start="best")
    with pytest.raises(ModelError, match="holdout_frac"):
        SchemeConfig(holdout_frac=1.0)


# ---------------------------------------------------------------------------- 7. experts
# fine-tuned from the person-agnostic member, and the free-run combiner (issue 18)
WARM = replace(EXPERT, agnostic_member=True, expert_init="agnostic", expert_warm_updates=150)
"""Experts that start from the person-agnostic member."""


def test_free_run_errors_are_those_of_the_rollout_module(experts: list[LSTMModel]) -> None:
    # without surroundings, the free run of sequence windows is the rollout of the
    # windows the evaluation makes (history of 11 poses = 10 teacher-forced inputs)
    data = TransitionSet(
        NONE,
        [*turning("A", 0.2, 1, 70, seed=50).segments, *swaying("S", 1, 70, seed=51).segments],
        "true",
        "synthetic",
    )
    m = experts[0]
    win = sequence_windows(segment_batch(list(data)), 10, 20, 5)
    assert win is not None
    ours = free_run_sq_error(m, *win, 10)
    w = make_windows(data, 11, 20, 5)
    pred = predict_windows(m, w)
    ref = ((pred[:, 1:, :2] - w.truth[:, 1:, :2]) ** 2).sum(axis=2).mean(axis=1)
    assert len(ours) == len(ref) > 10 and ref.max() > 0.01
    assert np.allclose(ours, ref, rtol=1e-3, atol=1e-5)
    assert sequence_windows(segment_batch(list(data)), 10, 200, 5) is None  # none that long


def test_experts_can_start_from_the_agnostic_member(prior: TransitionSet) -> None:
    models, names = train_experts(prior, WARM)
    assert names == [*USERS, AGNOSTIC]
    agn = train_agnostic(prior, WARM)
    assert all(
        np.array_equal(a, b)
        for a, b in zip(predictions(models[-1], prior), predictions(agn, prior), strict=True)
    )
    again, _ = train_experts(prior, WARM)  # deterministic
    for a, b in zip(models, again, strict=True):
        assert same(weights_of_model(a), weights_of_model(b))
    for i, u in enumerate(USERS):
        held = turning(u, RATES[u], 2, 60, seed=70 + i)
        own, base = models[i].one_step_mse(held), agn.one_step_mse(held)
        assert np.array_equal(models[i].out_std, agn.out_std)  # the member's units kept
        assert own < base, (u, own, base)  # it learned its user from the agnostic start
    with pytest.raises(ModelError, match="starts from the person-agnostic member"):
        train_member(prior, WARM, expert_plan(prior, WARM)[0])


def weights_of_model(m: LSTMModel) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in m.net.state_dict().items()}


def test_the_free_run_combiner_turns_to_the_member_whose_free_runs_are_best(
    prior: TransitionSet, experts: list[LSTMModel]
) -> None:
    # the prior favours a wrong member (A's expert in the agnostic member's place): the
    # free runs of B's walks must move the weight to B's own expert
    cfg = replace(ROLL, holdout_frac=0.0)
    sc = with_agnostic("experts", prior, experts, experts[0], cfg)
    w0 = sc.weights() * STEP_SIZE
    assert w0[3] == pytest.approx(0.8) and w0[:3] == pytest.approx([0.2 / 4] * 3)
    test = turning("B", RATES["B"], 2, 60, seed=81)
    windows = make_windows(test, 10, 40, 5)
    before = float(window_errors(sc, windows).epe_m.mean())
    batches = stream(turning("B", RATES["B"], 3, 61, seed=80))
    frozen = np.zeros(4)  # the frozen members' free-run errors, batch by batch
    for batch in batches:
        seqs = segment_batch(batch)
        win = sequence_windows(seqs, 10, 40, 2)
        assert win is not None
        frozen += [free_run_sq_error(m, *win, 10).sum() for m in [*experts, experts[0]]]
        assert sc.update(seqs).accepted
    loss = sc.rollout_loss
    assert loss is not None and np.allclose(loss[:4], frozen, rtol=1e-5)
    prior_w = np.array([0.05, 0.05, 0.05, 0.8, 0.05])
    logit = np.log(prior_w) - loss / (2 * cfg.rollout_sigma_m**2)
    expect = np.exp(logit - logit.max()) / np.exp(logit - logit.max()).sum()
    w = sc.weights() * STEP_SIZE
    assert np.allclose(w, expect, atol=1e-6)
    assert int(np.argmax(w)) == 1 and w[1] > 0.9, w  # B's own expert
    after = float(window_errors(sc, windows).epe_m.mean())
    b_alone = float(window_errors(experts[1], windows).epe_m.mean())
    assert after < 0.5 * before and after <= 1.1 * b_alone + 1e-3


def test_bad_warm_and_free_run_settings_are_one_clear_error() -> None:
    with pytest.raises(ModelError, match="unknown expert start 'random'"):
        SchemeConfig(expert_init="random")
    for bad in (
        {"rollout_prior": 1.0},
        {"rollout_prior": math.nan},
        {"rollout_sigma_m": 0.0},
        {"rollout_horizon_s": -1.0},
    ):
        with pytest.raises(ModelError, match="rollout_prior in"):
            SchemeConfig(**bad)  # type: ignore[arg-type]
    with pytest.raises(ModelError, match="expert_warm_updates"):
        SchemeConfig(expert_warm_updates=0)


# ---------------------------------------------------------------------------- 8. the gate
GATED = replace(ROLL, holdout_frac=0.0, rollout_gate=0.95, rollout_gate_batches=3)
"""The free-run combiner with the gate: no weight off the person-agnostic member before
a one-sided paired t-test over 3 batches or more says another member erred less."""


def test_the_gate_is_a_one_sided_paired_t_test_over_batches(
    prior: TransitionSet, experts: list[LSTMModel], agnostic: LSTMModel
) -> None:
    from scipy import stats

    sc = with_agnostic("experts", prior, experts, agnostic, GATED)
    rng = np.random.default_rng(3)
    base = rng.uniform(4.0, 9.0, size=6)  # the agnostic member's (index 3) mean errors
    rows = np.stack(
        [
            base + rng.normal(0, 0.2, 6),  # A: no better
            base - 2.0 + rng.normal(0, 0.2, 6),  # B: better in every batch
            base - 0.5 + rng.normal(0, 3.0, 6),  # C: better on average, by noise
            base,
            base + 1.0 + rng.normal(0, 0.2, 6),  # the new-user model: worse
        ],
        axis=1,
    )
    for n in range(1, 7):
        got = sc.gate_open(rows[:n])
        want = np.zeros(5, dtype=bool)
        want[3] = True
        if n >= 3:
            for k in (0, 1, 2, 4):
                p = stats.ttest_rel(rows[:n, 3], rows[:n, k], alternative="greater").pvalue
                want[k] = p < 0.05
        assert np.array_equal(got, want), (n, got, want)
    assert sc.gate_open(rows)[1] and not sc.gate_open(rows)[2]
    assert sc.gate_open(rows[:2]).sum() == 1  # fewer than 3 batches: the agnostic alone
    off = with_agnostic("experts", prior, experts, agnostic, replace(GATED, rollout_gate=0.0))
    assert off.gate_open(rows[:1]).all()  # no gate: every member from the start


def test_the_gated_combiner_leaves_the_agnostic_member_only_for_one_that_earned_it(
    prior: TransitionSet, experts: list[LSTMModel], tmp_path: Path
) -> None:
    # as the ungated test above: the prior favours a wrong member (A's expert in the
    # agnostic member's place); B's walks must move the weight to B's own expert, but
    # only once B's expert has beaten it in 3 batches
    sc = with_agnostic("experts", prior, experts, experts[0], GATED)
    w0 = sc.weights() * STEP_SIZE
    assert w0[3] == 1.0 and np.all(w0[[0, 1, 2, 4]] == 0.0)  # the start: all on it
    batches = stream(turning("B", RATES["B"], 5, 61, seed=80))
    assert len(batches) >= 4
    seen = []
    for i, batch in enumerate(batches):
        rep = sc.update(segment_batch(batch))
        assert rep.accepted
        rows = sc.rollout_batches
        assert rows is not None and rows.shape == (i + 1, 5)
        seen.append(sc.weights() * STEP_SIZE)
        if i < 2:  # too few batches for the test: nothing moves
            assert seen[-1][3] == 1.0
        open_ = sc.gate_open()
        assert np.all(seen[-1][~open_] == 0.0)
        loss = sc.rollout_loss
        assert loss is not None
        logit = np.where(
            open_,
            np.log([0.05, 0.05, 0.05, 0.8, 0.05]) - loss / (2 * GATED.rollout_sigma_m**2),
            -np.inf,
        )
        expect = np.exp(logit - logit.max()) / np.exp(logit - logit.max()).sum()
        assert np.allclose(seen[-1], expect, atol=1e-6)
    assert int(np.argmax(seen[-1])) == 1 and seen[-1][1] > 0.9, seen[-1]  # B's own expert
    # the gate's evidence survives save and load, and the loaded scheme decides the same
    path = tmp_path / "gated.npz"
    save_model(sc, path)
    back = load_model(path)
    assert isinstance(back, Experts)
    assert np.array_equal(back.rollout_batches, sc.rollout_batches)
    assert np.array_equal(back.gate_open(), sc.gate_open())


def test_members_the_combiner_does_not_read_are_not_run(
    prior: TransitionSet, experts: list[LSTMModel], agnostic: LSTMModel
) -> None:
    def refuse(*_: object) -> object:
        raise AssertionError("a member with weight 0 was run")

    # members of two sizes (a 2 x 100 person-agnostic model beside 1 x 50 experts, as
    # PING's ``ping_agnostic="planner"``) cannot be stacked: they run one by one
    big = type(agnostic)(NONE, "reparam", replace(agnostic.config, hidden=20, layers=2))
    sc = with_agnostic("experts", prior, experts, big, GATED)
    assert sc.stacked_weights() is None
    ref = copy.deepcopy(sc)
    refusing = []
    for e in experts:
        r = copy.copy(e)
        r.step = r.predict_sequence = refuse  # type: ignore[method-assign]
        refusing.append(r)
    sc.expert_models = [*refusing, big]
    rng = np.random.default_rng(5)
    seq = make_inputs(sc, 4, 6, rng)
    y, _ = sc.predict_sequence(seq)  # only the agnostic member (all the weight) runs
    y_ref, _ = ref.predict_sequence(seq)
    assert np.allclose(y, y_ref, atol=1e-6)
    assert np.allclose(y, big.predict_sequence(seq)[0], atol=1e-5)
    y1, _ = sc.step(seq[:, 0], sc.initial_state(4))
    y1_ref, _ = ref.step(seq[:, 0], ref.initial_state(4))
    assert np.allclose(y1, y1_ref, atol=1e-6)
    assert np.allclose(y1, big.step(seq[:, 0], big.initial_state(4))[0], atol=1e-5)
    check_model(ref)  # the skipped members' states: predict_sequence's are the steps'


def test_bad_gate_settings_are_one_clear_error() -> None:
    for bad in ({"rollout_gate": 1.0}, {"rollout_gate": -0.1}, {"rollout_gate_batches": 1},
                {"rollout_gate": math.nan}):  # fmt: skip
        with pytest.raises(ModelError, match="rollout_gate must be in"):
            SchemeConfig(**bad)  # type: ignore[arg-type]
