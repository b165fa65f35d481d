"""Dynamics models: the step contract, learning a known walker, rollouts, transitions,
and the errors on bad input."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pingnav.building.default import default_building
from pingnav.data.schema import Dataset, UserInfo, Walk, instructions_frame, samples_frame
from pingnav.dynamics.base import (
    MODEL_NAMES,
    DynamicsModel,
    State,
    load_model,
    make_model,
    save_model,
)
from pingnav.dynamics.baselines import KALMAN_GRID, Kalman, Linear, LinearConfig
from pingnav.dynamics.contract import ModelContractError, check_model, make_inputs
from pingnav.dynamics.evaluate import make_windows, predict_windows, window_errors
from pingnav.dynamics.registry import KINDS
from pingnav.dynamics.rollout import rollout, warm_start
from pingnav.dynamics.spec import FeatureSpec, ModelError
from pingnav.dynamics.transitions import TransitionSet, build_transitions
from pingnav.mdp.actions import ENCODING_SIZE, Direction, Instruction, InstructionType, decode
from pingnav.mdp.reparam import integrate, wrap

DT = 0.5
NONE = FeatureSpec(surroundings="none")
OBSTACLES = FeatureSpec(surroundings="obstacles")
SHORT_FIT: dict[str, dict[str, Any]] = {
    "lstm_reparam": {"n_updates": 15, "hidden": 16},
    "lstm_velocity": {"n_updates": 15, "hidden": 16, "layers": 2},
    "constant_velocity": {},
    "kalman": {},
    "linear": {"lags": 3},
}
"""Small configs for the contract tests (two LSTM layers on one of them)."""
LEARN = {"hidden": 20, "lr": 0.2, "clip_norm": 5.0, "n_updates": 300}
"""An LSTM that learns the circling walker in about a second."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ---------------------------------------------------------------------------- synthetic data
def _walk(
    wid: str,
    t: np.ndarray,
    pose: np.ndarray,
    events: list[tuple[float, float, Instruction]] | None = None,
    user: str = "walker",
) -> Walk:
    return Walk(
        wid, user, "r", samples_frame(t, pose, None, wid), instructions_frame(events or [], wid)
    )


def _dataset(walks: list[Walk], period: float | None = DT) -> Dataset:
    users = {w.user_id: UserInfo(w.user_id) for w in walks}
    return Dataset("synthetic", walks, users, sample_period_s=period)


def _circle(wid: str, rate: float, speed: float, h0: float, x0: float, y0: float) -> Walk:
    """40 s on a circle: constant speed and turn rate, heading along the velocity."""
    t = np.arange(0.0, 40.0 + 1e-9, DT)
    h = h0 + rate * t
    r = speed / rate
    x = x0 + r * (np.sin(h) - math.sin(h0))
    y = y0 - r * (np.cos(h) - math.cos(h0))
    return _walk(wid, t, np.stack([x, y, wrap(h), np.ones_like(t)], axis=1))


def circling(rates: list[float], speed: float = 1.0) -> TransitionSet:
    """One walker's walks at 1 m/s, each at a constant turn rate, from random starts."""
    rng = np.random.default_rng(7)
    walks = [
        _circle(f"w{i}", r, speed, rng.uniform(-3, 3), rng.uniform(-20, 20), rng.uniform(-20, 20))
        for i, r in enumerate(rates)
    ]
    return build_transitions(_dataset(walks), NONE)


@pytest.fixture(scope="module")
def both_ways() -> TransitionSet:
    """Circling at 0.2 rad/s, left on half the walks and right on the others."""
    return circling([0.2, -0.2] * 3)


@pytest.fixture(scope="module")
def left_only() -> TransitionSet:
    return circling([0.2] * 4)


def _corridor_walks() -> list[Walk]:
    """Three walks east along the basement corridor of the default building (walls at
    y = +-1.5 m), weaving a little, with a forward and a turn instruction."""
    walks = []
    for i, y0 in enumerate((-0.15, 0.0, 0.15)):
        t = np.arange(0.0, 15.0 + 1e-9, DT)
        x = 3.0 + 1.0 * t
        y = y0 + 0.1 * np.sin(0.6 * t + i)
        h = np.arctan2(np.gradient(y), np.gradient(x))
        pose = np.stack([x, y, h, np.full_like(t, -1.0)], axis=1)
        events = [
            (1.2, 2.4, Instruction(InstructionType.FORWARD, Direction.AHEAD, 15.0)),
            (9.7, 10.5, Instruction(InstructionType.TURN, Direction.LEFT, 90.0)),
        ]
        walks.append(_walk(f"c{i}", t, pose, events))
    return walks


@pytest.fixture(scope="module")
def corridor() -> TransitionSet:
    return build_transitions(_dataset(_corridor_walks()), OBSTACLES, default_building())


# ---------------------------------------------------------------------------- the contract
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_every_model_keeps_the_contract_unfitted(name: str, tmp_path: Path) -> None:
    for spec in (NONE, OBSTACLES):
        model = make_model(name, spec, **SHORT_FIT[name])
        check_model(model, tmp_dir=tmp_path)
        assert (tmp_path / f"{name}-contract.npz").is_file()  # saved where asked


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_every_model_keeps_the_contract_fitted(
    name: str, both_ways: TransitionSet, tmp_path: Path
) -> None:
    model = make_model(name, NONE, **SHORT_FIT[name])
    fresh = make_model(name, NONE, **SHORT_FIT[name])
    model.fit(both_ways)
    check_model(model, seed=1, steps=5, tmp_dir=tmp_path)
    x = make_inputs(model, 2, 3, np.random.default_rng(0))
    learned = not np.array_equal(model.predict_sequence(x)[0], fresh.predict_sequence(x)[0])
    # the fit changed what every model with parameters predicts (the Kalman filter's
    # noise is chosen on the data); constant velocity has none
    assert learned == (name != "constant_velocity")
    if isinstance(model, Kalman):
        assert model.config.q in KALMAN_GRID["q"] and model.config.r in KALMAN_GRID["r"]


@pytest.mark.parametrize("name", ["lstm_reparam", "linear"])
def test_models_with_surroundings_keep_the_contract_fitted(
    name: str, corridor: TransitionSet
) -> None:
    model = make_model(name, OBSTACLES, **SHORT_FIT[name])
    model.fit(corridor)
    assert model.spec.n_features == 24 and model.input_size == 3 + ENCODING_SIZE + 24
    check_model(model, batch=4, steps=4, seed=2)


@settings(max_examples=12, deadline=None)
@given(
    name=st.sampled_from(["kalman", "linear", "lstm_velocity"]),
    batch=st.integers(2, 5),
    steps=st.integers(2, 9),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_contract_holds_on_any_draw(
    name: str, batch: int, steps: int, seed: int, both_ways: TransitionSet
) -> None:
    model = make_model(name, NONE, **SHORT_FIT[name], **({"seed": 5} if "lstm" in name else {}))
    if name == "linear":  # nonzero weights
        model.fit(both_ways)
    check_model(model, batch=batch, steps=steps, seed=seed)


def test_contract_inputs_are_realistic() -> None:
    model = make_model("linear", OBSTACLES)
    x = make_inputs(model, 5, 7, np.random.default_rng(3))
    assert x.shape == (5, 7, model.input_size) and x.dtype == np.float32
    actions = x[..., 3 : 3 + ENCODING_SIZE].reshape(-1, ENCODING_SIZE)
    assert np.all(actions.sum(axis=1) == 3)  # one hot in each of the three blocks
    kinds = {decode(a).type for a in actions}
    assert InstructionType.NONE in kinds and len(kinds) >= 3
    feats = x[..., 3 + ENCODING_SIZE :]
    assert set(np.unique(feats)) == {0.0, 1.0}
    speed = np.hypot(x[..., 0], x[..., 1])
    assert speed.max() <= 1.5 + 1e-6 and (speed == 0).any()  # some standing still
    again = make_inputs(model, 5, 7, np.random.default_rng(3))
    assert np.array_equal(x, again)


class _Wrapped(DynamicsModel):
    """A linear model with random weights; subclasses break one rule of the contract."""

    def __init__(self) -> None:
        inner = Linear(NONE, LinearConfig(lags=3))
        inner.w = np.random.default_rng(0).normal(0, 0.3, inner.w.shape)
        super().__init__(inner.spec, inner.space)
        self.inner = inner

    def initial_state(self, batch: int) -> State:
        return self.inner.initial_state(batch)

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        return self.inner.step(inputs, state)


class _MutatesState(_Wrapped):
    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        pred, new = self.inner.step(inputs, state)
        state[0][:] = new[0]
        return pred, state


class _RowsSeeEachOther(_Wrapped):
    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        pred, new = self.inner.step(inputs, state)
        return pred - pred.mean(axis=0), new


class _Noisy(_Wrapped):
    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        pred, new = self.inner.step(inputs, state)
        return pred + np.random.default_rng().normal(0, 1e-3, pred.shape), new


class _ForgetsState(_Wrapped):
    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        return super().predict_sequence(inputs, None)  # restarts: ignores the state given


class _BadShape(_Wrapped):
    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        pred, new = self.inner.step(inputs, state)
        return pred[:, :2], new


class _BadState(_Wrapped):
    def initial_state(self, batch: int) -> State:
        return (np.zeros((2, batch)),)


class _AnyWidth(_Wrapped):
    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = np.zeros((len(inputs), self.input_size), dtype=np.float32)
        w = min(np.shape(inputs)[-1], self.input_size)
        x[:, :w] = np.atleast_2d(inputs)[:, :w]
        return self.inner.step(x, state)


class _NaN(_Wrapped):
    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        pred, new = self.inner.step(inputs, state)
        pred[0, 1] = np.nan
        return pred, new


@pytest.mark.parametrize(
    ("cls", "needle"),
    [
        (_MutatesState, "step changed state[0] it was given"),
        (_RowsSeeEachOther, "rows must not see each other"),
        (_Noisy, "not deterministic"),
        (_ForgetsState, "from the state it returned differs from one step at a time"),
        (_BadShape, "prediction has shape (3, 2)"),
        (_BadState, "the batch (3) must be on axis 0"),
        (_AnyWidth, "step accepted 3 x 31 inputs"),
        (_NaN, "prediction is not finite"),
    ],
)
def test_contract_catches_violations(cls: type[_Wrapped], needle: str) -> None:
    check_model(_Wrapped(), check_save=False)  # the unbroken wrapper keeps the contract
    with pytest.raises(ModelContractError) as e:
        check_model(cls(), check_save=False)
    assert needle in str(e.value)
    assert isinstance(e.value, ModelError)


class _Unsaved(Linear):
    """A linear model that saves no weights (so it loads back with zeros)."""

    name = ""  # not in the registry; the test lists it there for a while

    def arrays(self) -> dict[str, np.ndarray]:
        return {"w": np.zeros_like(self.w)}


def test_contract_catches_a_model_that_does_not_load_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    model = _Unsaved(NONE, LinearConfig(lags=2))
    model.w = np.random.default_rng(1).normal(0, 0.3, model.w.shape)
    with pytest.raises(ModelContractError, match=r"load_model raised ModelError: .*unknown model"):
        check_model(model, tmp_dir=tmp_path)  # (saved under a name no class has)
    monkeypatch.setattr(_Unsaved, "name", "unsaved_linear")
    monkeypatch.setitem(KINDS, "unsaved_linear", f"{__name__}:_Unsaved")
    with pytest.raises(ModelContractError, match="predictions differ from the saved model's"):
        check_model(model, tmp_dir=tmp_path)
    assert (tmp_path / "unsaved_linear-contract.npz").is_file()


# ---------------------------------------------------------------------------- learning
def _target_variance(data: TransitionSet, space: str) -> float:
    y = np.concatenate([s.steps(space)[1:] for s in data])
    return float(y.var(axis=0).mean())


@pytest.mark.parametrize(
    ("name", "config", "fixture"),
    [
        ("lstm_reparam", LEARN, "both_ways"),
        # circling left or right is not linear in the last step (the turn's sign multiplies
        # the velocity), so the linear model gets the walker who always turns left
        ("linear", {"lags": 1, "ridge": 1e-6}, "left_only"),
    ],
)
def test_a_model_learns_a_constant_turn_rate(
    name: str, config: dict[str, Any], fixture: str, request: pytest.FixtureRequest
) -> None:
    data: TransitionSet = request.getfixturevalue(fixture)
    assert len(data.segments) >= 4 and all(s.n_steps == 80 for s in data)
    rho_beta_alpha = np.concatenate([s.reparam[1:] for s in data])
    assert np.allclose(np.abs(rho_beta_alpha[:, 1:]), 0.2)  # the walker's turn rate
    model = make_model(name, NONE, **config)
    model.fit(data)
    var = _target_variance(data, model.space)
    assert var > 0.01
    assert model.one_step_mse(data) < 1e-2 * var

    w = make_windows(data, history_steps=4, horizon_steps=20, stride_steps=2)  # 10 s ahead
    assert len(w) > 100
    err = window_errors(model, w)
    cv = window_errors(make_model("constant_velocity", NONE), w)
    # over 10 s the walker covers 10 m of a 5 m-radius circle: straight on ends ~9 m off
    assert cv.epe_m.min() > 5.0
    assert err.epe_m.max() < 0.3
    assert err.heading_err_deg.max() < 5.0 < cv.heading_err_deg.min()


# ---------------------------------------------------------------------------- determinism
def _arrays(m: DynamicsModel) -> dict[str, np.ndarray]:
    return m.arrays()


def test_lstm_rollouts_are_deterministic(both_ways: TransitionSet) -> None:
    cfg = {"hidden": 16, "n_updates": 40}
    a, b, c = (make_model("lstm_reparam", NONE, **cfg, seed=s) for s in (3, 3, 4))
    assert all(np.array_equal(v, _arrays(b)[k]) for k, v in _arrays(a).items())
    assert not np.array_equal(
        _arrays(a)["net/lstm.weight_ih_l0"], _arrays(c)["net/lstm.weight_ih_l0"]
    )
    for m in (a, b, c):
        m.fit(both_ways)
    wa, wb, wc = _arrays(a), _arrays(b), _arrays(c)
    assert wa.keys() == wb.keys() and all(np.array_equal(wa[k], wb[k]) for k in wa)
    assert not np.array_equal(wa["net/head.weight"], wc["net/head.weight"])
    w = make_windows(both_ways, 4, 10, stride_steps=5)
    pa, pb, pc = (predict_windows(m, w) for m in (a, b, c))
    assert np.array_equal(pa, pb)
    assert np.array_equal(pa, predict_windows(a, w))  # and again
    assert np.abs(pa - pc).max() > 1e-4


# ---------------------------------------------------------------------------- rollout
class _Replay(DynamicsModel):
    """Replays known steps: row ``b``'s ``k``-th step call returns ``steps[b, k + 1]``."""

    def __init__(self, spec: FeatureSpec, space: str, steps: np.ndarray) -> None:
        super().__init__(spec, space)
        self.steps = steps

    def initial_state(self, batch: int) -> State:
        return (np.zeros(batch, dtype=np.int64),)

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs)
        (k,) = state
        # the teacher-forced input is the step before the one asked for
        assert np.allclose(x[:, :3], self.steps[np.arange(len(x)), k], atol=1e-5)
        return self.steps[np.arange(len(x)), k + 1].copy(), (k + 1,)


def _random_walk_data() -> TransitionSet:
    """Two walks turning at random, standing still now and then (velocity direction
    carried across the stops), heading off the velocity."""
    rng = np.random.default_rng(11)
    walks = []
    for i in range(2):
        n = 40
        speed = rng.uniform(0.2, 1.4, n) * (rng.random(n) > 0.25)
        beta = np.cumsum(rng.normal(0.0, 0.5, n)) + rng.uniform(-3, 3)
        x = np.concatenate([[0.0], np.cumsum(speed * DT * np.cos(beta))])
        y = np.concatenate([[0.0], np.cumsum(speed * DT * np.sin(beta))])
        h = wrap(np.concatenate([[beta[0]], beta]) + rng.normal(0, 0.3, n + 1))
        t = np.arange(n + 1) * DT
        walks.append(_walk(f"rw{i}", t, np.stack([x, y, h, np.zeros_like(t)], axis=1)))
    return build_transitions(_dataset(walks), NONE)


@pytest.mark.parametrize("space", ["reparam", "velocity"])
def test_rollout_of_the_true_steps_reproduces_the_poses(space: str) -> None:
    data = _random_walk_data()
    assert (np.concatenate([s.reparam[:, 0] for s in data]) == 0).sum() >= 5  # stops
    hh, n = 3, 8
    w = make_windows(data, hh, n)
    assert len(w) == 2 * (40 - hh - n + 1)
    steps = np.stack(
        [
            data.segments[s].steps(space)[k - hh : k + n]
            for s, k in zip(w.segment, w.k0, strict=True)
        ]
    )
    model = _Replay(NONE, space, steps)
    pred = rollout(model, w.history, w.planned)
    assert np.allclose(pred.steps, steps[:, hh:], atol=1e-12)
    assert np.allclose(pred.pose[..., :2], w.truth[..., :2], atol=1e-9)
    assert np.allclose(wrap(pred.pose[..., 2] - w.truth[..., 2]), 0.0, atol=1e-9)
    if space == "reparam":
        # the direction carried into the start pose, and integrate() on the same steps
        beta = np.array([data.segments[s].beta_in[k] for s, k in zip(w.segment, w.k0, strict=True)])
        cur = warm_start(_Replay(NONE, space, steps), w.history)
        assert np.allclose(wrap(cur.beta - beta), 0.0, atol=1e-9)
        x, y, a = integrate(
            w.truth[:, 0, 0], w.truth[:, 0, 1], w.truth[:, 0, 2], steps[:, hh:], DT, beta
        )
        assert np.allclose(pred.pose[..., 0], x, atol=1e-9)
        assert np.allclose(pred.pose[..., 1], y, atol=1e-9)
        assert np.allclose(wrap(pred.pose[..., 2] - a), 0.0, atol=1e-9)


class _Recorder(_Wrapped):
    def __init__(self) -> None:
        super().__init__()
        self.seen: list[np.ndarray] = []

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        self.seen.append(inputs.copy())
        return super().step(inputs, state)


def test_rollout_pads_planned_instructions_with_silence() -> None:
    data = _random_walk_data()
    w = make_windows(data, 3, 8)
    model = _Recorder()
    short = rollout(model, w.history, w.planned[:, :2], horizon_steps=6)
    assert short.pose.shape == (len(w), 7, 3) and short.steps.shape == (len(w), 6, 3)
    futures = model.seen[2:]  # after the two teacher-forced warm-up steps
    assert len(futures) == 6
    for j, x in enumerate(futures):
        given = x[:, 3 : 3 + ENCODING_SIZE]
        if j < 2:
            assert np.array_equal(given, w.planned[:, j])
        else:
            assert all(decode(a).type == InstructionType.NONE for a in given)
    with pytest.raises(ModelError, match="horizon_steps must be at least 1"):
        rollout(model, w.history, w.planned, horizon_steps=0)


# ---------------------------------------------------------------------------- transitions
def test_transitions_on_a_map_have_obstacle_features(corridor: TransitionSet) -> None:
    assert OBSTACLES.n_features == 24
    assert len(corridor.segments) == 3 and corridor.pose_source == "true"
    for seg in corridor:
        assert seg.floor == -1 and seg.n_steps == 30
        assert seg.features.shape == (31, 24) and seg.features.dtype == np.float32
        assert set(np.unique(seg.features)) == {0.0, 1.0}
        grid = seg.features.reshape(31, 8, 3)  # sector x ring; sector 0 ahead, 2 left, 6 right
        assert (grid[:, :, 0] == 0).all()  # no wall within 1 m of the corridor's middle
        assert (grid[:, 2, 1] == 1).all() and (grid[:, 6, 1] == 1).all()  # walls 1-2 m aside
        # the instructions at the poses where they start (onset in [t_k, t_k + dt))
        kinds = [decode(a).type for a in seg.actions]
        assert kinds[2] == InstructionType.FORWARD and kinds[19] == InstructionType.TURN
        assert sum(k != InstructionType.NONE for k in kinds) == 2
        assert np.nonzero(seg.turn_onset)[0].tolist() == [19]


def test_transitions_without_a_map() -> None:
    ds = _dataset(_corridor_walks())
    data = build_transitions(ds, NONE)
    assert NONE.n_features == 0 and NONE.input_size == 3 + ENCODING_SIZE
    assert all(s.features.shape == (31, 0) for s in data)
    with pytest.raises(ModelError, match="surroundings='obstacles' needs a map"):
        build_transitions(ds, OBSTACLES)
    with pytest.raises(ModelError, match="surroundings='full' needs a map"):
        build_transitions(ds, FeatureSpec(surroundings="full"))


def _two_floor_walk(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """0-10 s on floor 1, the elevator to floor 3 by 10.5 s, walking on to 20 s, a 5 s gap,
    then 25-35 s; 1 m/s along x."""
    t = np.concatenate([np.arange(0.0, 20.0 + 1e-9, dt), np.arange(25.0, 35.0 + 1e-9, dt)])
    floor = np.where(t <= 10.0, 1.0, 3.0)
    return t, np.stack([t * 1.0, np.zeros_like(t), np.zeros_like(t), floor], axis=1)


def test_segments_split_at_floor_changes_gaps_and_unknown_poses() -> None:
    t, pose = _two_floor_walk(DT)
    pose[t == 30.0, :3] = np.nan  # and one unknown pose
    # (pose="auto" would take the estimated poses, as one true pose is unknown: none here)
    data = build_transitions(_dataset([_walk("w", t, pose)]), NONE, pose="true")
    got = [(s.floor, s.t_s[0], s.t_s[-1]) for s in data]
    assert got == [(1, 0.0, 10.0), (3, 10.5, 20.0), (3, 25.0, 29.5), (3, 30.5, 35.0)]
    for s in data:
        assert s.walk_id == "w" and np.allclose(np.diff(s.t_s), DT)
        assert not np.isnan(s.pose).any()
        assert s.reparam.shape == (s.n_steps, 3) and np.allclose(s.reparam[:, 0], 1.0)
    assert data.n_steps == 20 + 19 + 9 + 9


def test_segments_of_resampled_walks_split_at_gaps() -> None:
    t, pose = _two_floor_walk(0.25)  # resampled to 0.5 s, split at the gap
    data = build_transitions(_dataset([_walk("w", t, pose)], period=0.25), NONE)
    got = [(s.walk_id, s.floor, s.t_s[0], s.t_s[-1]) for s in data]
    assert got == [("w#0", 1, 0.0, 10.0), ("w#0", 3, 10.5, 20.0), ("w#1", 3, 25.0, 35.0)]
    assert all(np.allclose(np.diff(s.t_s), DT) for s in data)


# ---------------------------------------------------------------------------- bad input
def test_windows_longer_than_every_segment_are_refused(both_ways: TransitionSet) -> None:
    with pytest.raises(ModelError) as e:
        make_windows(both_ways, history_steps=60, horizon_steps=21)
    msg = str(e.value)
    assert "no window of 60 observed + 21 predicted steps fits" in msg
    assert "the longest segment of synthetic has 80 steps (40 s)" in msg
    assert len(make_windows(both_ways, 60, 20)) == len(both_ways.segments)  # just fits


def test_load_with_another_feature_spec_names_the_file(tmp_path: Path) -> None:
    path = save_model(make_model("linear", NONE), tmp_path / "m.npz")
    assert load_model(path, expect_spec=NONE).spec == NONE
    with pytest.raises(ModelError) as e:
        load_model(path, expect_spec=OBSTACLES)
    msg = str(e.value)
    assert str(path) in msg and "feature spec" in msg
    assert "surroundings='none' (pipeline: 'obstacles')" in msg


def test_load_refuses_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no such model file") as e:
        load_model(tmp_path / "absent.npz")
    assert str(tmp_path / "absent.npz") in str(e.value)
    text = tmp_path / "notes.npz"
    text.write_text("not a model\n")
    with pytest.raises(ModelError, match="not a pingnav model file") as e:
        load_model(text)
    assert str(text) in str(e.value)
    plain = tmp_path / "plain.npz"
    np.savez(plain, w=np.zeros(3))
    with pytest.raises(ModelError, match=r"not a pingnav model file \(no __meta__\)"):
        load_model(plain)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_fitting_on_other_features_is_refused(name: str, corridor: TransitionSet) -> None:
    model = make_model(name, NONE, **SHORT_FIT[name])
    before = {k: v.copy() for k, v in model.arrays().items()}
    with pytest.raises(ModelError) as e:
        model.fit(corridor)  # built with obstacle features
    msg = str(e.value)
    assert "feature spec" in msg and "surroundings='none' (pipeline: 'obstacles')" in msg
    after = model.arrays()
    assert all(np.array_equal(before[k], after[k]) for k in before)  # left as it was
