"""The LSTM's two options beyond the paper: the instruction memory (the last word heard
and its age as inputs) and the free-run (multi-step) loss."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pingnav.dynamics.base import make_model
from pingnav.dynamics.contract import check_model, make_inputs
from pingnav.dynamics.lstm import (
    MEMORY_SIZE,
    MEMORY_TAUS_S,
    LSTMConfig,
    _chunks,
    _sequences,
    empty_memory,
    memory_inputs,
)
from pingnav.dynamics.rollout import free_run_sq_error
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.mdp.actions import ENCODING_SIZE, SILENCE, Direction, Instruction, InstructionType
from pingnav.personalization.base import SchemeConfig
from pingnav.personalization.training import train_expert
from tests.test_dynamics import circling

NONE = FeatureSpec(surroundings="none")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _inputs(words: list[Instruction | None]) -> np.ndarray:
    """``1 x T x D`` inputs (no surroundings) with the given word (or silence) per step."""
    x = np.zeros((1, len(words), NONE.input_size), dtype=np.float32)
    for k, w in enumerate(words):
        x[0, k, STEP_SIZE : STEP_SIZE + ENCODING_SIZE] = (w or SILENCE).encode()
    return x


def test_the_memory_holds_the_last_word_and_ages_it() -> None:
    left = Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
    ahead = Instruction(InstructionType.FORWARD, Direction.AHEAD, 10.0)
    x = _inputs([None, left, None, None, ahead, None])
    out, mem = memory_inputs(x, empty_memory(1), dt_s=0.5)
    d = NONE.input_size
    assert out.shape == (1, 6, d + MEMORY_SIZE)
    assert np.array_equal(out[..., :d], x)  # the inputs themselves unchanged
    held, decay = out[0, :, d : d + ENCODING_SIZE], out[0, :, d + ENCODING_SIZE :]
    assert not held[0].any() and not decay[0].any()  # no word heard yet
    for k in (1, 2, 3):
        assert np.array_equal(held[k], left.encode())
    assert np.array_equal(held[4], ahead.encode()) and np.array_equal(held[5], ahead.encode())
    ages = {1: 0.0, 2: 0.5, 3: 1.0, 4: 0.0, 5: 0.5}
    for k, age in ages.items():
        assert np.allclose(decay[k], np.exp(-age / np.asarray(MEMORY_TAUS_S)))
    # the state after the sequence carries on: one more silent step ages "ahead" to 1 s
    more, _ = memory_inputs(_inputs([None]), mem, dt_s=0.5)
    assert np.allclose(more[0, 0, d + ENCODING_SIZE :], np.exp(-1.0 / np.asarray(MEMORY_TAUS_S)))


def test_a_model_with_memory_keeps_the_contract(tmp_path: Path) -> None:
    data = circling([0.2, -0.2])
    model = make_model("lstm_reparam", NONE, hidden=12, n_updates=10, instruction_memory=True)
    check_model(model, tmp_dir=tmp_path)  # step = sequence, state, save and load back
    model.fit(data)
    check_model(model, seed=1, tmp_dir=tmp_path)
    assert model.net.lstm.input_size == NONE.input_size + MEMORY_SIZE
    assert len(model.initial_state(2)) == 3
    # a word three steps back changes the prediction through the memory alone
    x = make_inputs(model, 1, 5, np.random.default_rng(0))
    x[0, :, STEP_SIZE : STEP_SIZE + ENCODING_SIZE] = SILENCE.encode()
    said = x.copy()
    said[0, 1, STEP_SIZE : STEP_SIZE + ENCODING_SIZE] = Instruction(
        InstructionType.TURN, Direction.LEFT, 90.0
    ).encode()
    a, _ = model.predict_sequence(x)
    b, _ = model.predict_sequence(said)
    assert np.array_equal(a[0, :1], b[0, :1]) and not np.allclose(a[0, 4], b[0, 4])


def test_the_free_run_loss_is_the_reference_free_run() -> None:
    """The differentiable rollout loss equals the NumPy free run of
    :func:`free_run_sq_error` on the same windows (every step counted)."""
    data = circling([0.2, -0.2, 0.1])
    for space in ("reparam", "velocity"):
        name = "lstm_reparam" if space == "reparam" else "lstm_velocity"
        model = make_model(name, NONE, hidden=12, n_updates=30, rollout_weight=0.5)
        model.fit(data)
        xs, ys = _sequences(data, space)
        cx, cy, cm = _chunks(xs, ys, 20)
        assert cm.all()  # whole chunks only: the reference has no mask
        w = model.config.rollout_warm_steps
        ref = free_run_sq_error(model, cx, cy[:, w:], w).mean()  # targets: the free steps
        nx = torch.from_numpy(model._norm_in(cx))
        ny = torch.from_numpy(((cy - model.out_mean) / model.out_std).astype(np.float32))
        with torch.no_grad():
            got = model._free_run_loss(nx, ny, torch.from_numpy(cm)).item()
        assert got == pytest.approx(ref, rel=1e-4)


def test_the_rollout_loss_changes_training_and_stays_deterministic() -> None:
    data = circling([0.2, -0.2])
    cfg = {"hidden": 12, "n_updates": 20, "seed": 2}
    a = make_model("lstm_reparam", NONE, **cfg)
    b, c = (make_model("lstm_reparam", NONE, **cfg, rollout_weight=1.0) for _ in range(2))
    for m in (a, b, c):
        m.fit(data)
    x = make_inputs(a, 2, 4, np.random.default_rng(0))
    pa, pb, pc = (m.predict_sequence(x)[0] for m in (a, b, c))
    assert np.array_equal(pb, pc) and not np.allclose(pa, pb)


def test_experts_train_with_the_members_rollout_weight() -> None:
    data = circling([0.2, -0.2])
    cfg = SchemeConfig(expert_updates=5, expert_warm_updates=3, member_rollout_weight=0.5)
    base = train_expert(data, cfg, seed=1)
    assert base.config.rollout_weight == 0.5
    tuned = train_expert(data, cfg, seed=2, base=base)  # fine-tuned: keeps its weight
    assert tuned.config.rollout_weight == 0.5


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"rollout_weight": -1.0}, "rollout_weight"),
        ({"rollout_weight": float("nan")}, "rollout_weight"),
        ({"rollout_warm_steps": 40}, "rollout_warm_steps"),
        ({"rollout_warm_steps": 0}, "rollout_warm_steps"),
    ],
)
def test_bad_training_options_are_refused(kw: dict[str, float], needle: str) -> None:
    with pytest.raises(ModelError, match=needle):
        LSTMConfig(**kw)  # type: ignore[arg-type]


def test_a_bad_member_rollout_weight_is_refused() -> None:
    with pytest.raises(ModelError, match="member_rollout_weight"):
        SchemeConfig(member_rollout_weight=-0.1)


def test_the_navigation_evaluation_and_its_cli_agree_on_the_weights() -> None:
    from click.testing import CliRunner

    from pingnav.cli import cli
    from pingnav.cli.experiments import ROLLOUT_WEIGHT
    from pingnav.experiments.navigation import NavigationConfig, NavigationError

    assert NavigationConfig().rollout_weight == ROLLOUT_WEIGHT
    assert NavigationConfig().member_rollout_weight == 0.0
    for bad in ({"rollout_weight": -1.0}, {"member_rollout_weight": float("inf")}):
        with pytest.raises(NavigationError, match=next(iter(bad))):
            NavigationConfig(**bad)  # type: ignore[arg-type]
    res = CliRunner().invoke(
        cli, ["experiment", "navigation", "--out", "x", "--member-rollout-weight", "-2"]
    )
    assert res.exit_code == 2 and "--member-rollout-weight" in res.output
