"""A contract checker for dynamics models, in the spirit of Gymnasium's ``env_checker``:
:func:`check_model` runs a model through the interface of :mod:`pingnav.dynamics.base`
on realistic random inputs (from ``np.random.default_rng(seed)``) and raises
:class:`ModelContractError` at the first of nine rules it breaks. The rules, in order,
are in ``docs/dynamics.md`` ("The model contract").
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from pingnav.dynamics.base import DynamicsModel, State, load_model, save_model
from pingnav.dynamics.spec import SPACES, STEP_SIZE, FeatureSpec, ModelError
from pingnav.mdp.actions import (
    ENCODING_SIZE,
    SILENCE,
    Direction,
    Instruction,
    InstructionType,
    encode_batch,
)

RTOL = 1e-5
"""Relative tolerance of the pass-through and independence checks (float32 models
compute a batch or a whole sequence in another order than single steps)."""

INSTRUCTIONS: tuple[Instruction, ...] = (
    Instruction(InstructionType.FORWARD, Direction.AHEAD, 12.0),
    Instruction(InstructionType.TURN, Direction.LEFT, 90.0),
    Instruction(InstructionType.TURN, Direction.RIGHT, 90.0),
    Instruction(InstructionType.SLIGHT_TURN, Direction.RIGHT, 30.0),
    Instruction(InstructionType.DIAGONAL_TURN, Direction.LEFT, 45.0),
    Instruction(InstructionType.LANDMARK, Direction.LEFT, subject="door"),
    Instruction(InstructionType.APPROACHING),
    Instruction(InstructionType.VIBRATE_HEADING_REACHED),
)
"""The instructions the random inputs give on the steps that are not silent."""

T = TypeVar("T")


class ModelContractError(ModelError):
    """A dynamics model breaks the step interface of :mod:`pingnav.dynamics.base`."""


def check_model(
    model: DynamicsModel,
    *,
    batch: int = 3,
    steps: int = 6,
    seed: int = 0,
    tmp_dir: str | Path | None = None,
    check_save: bool = True,
) -> None:
    """Check ``model`` against the dynamics-model contract (see the module docstring).

    ``batch`` sequences of ``steps`` steps are drawn from ``seed``. The model is saved
    under ``tmp_dir`` (a temporary folder when None, removed afterwards) unless
    ``check_save`` is false, which skips rule 9 (for a model class that is not in the
    registry, such as a test double). Raises :class:`ModelContractError` at the first
    violation; returns None when every rule holds. The model itself is not changed.
    """
    if batch < 2 or steps < 2:
        raise ValueError("check_model needs batch >= 2 and steps >= 2")
    c = _Checker(model)
    rng = np.random.default_rng(seed)
    c.identity()
    seq = make_inputs(model, batch, steps, rng)
    c.initial_state(batch)
    c.initial_state(1)
    c.step_shapes(seq[:, 0])
    c.no_mutation(seq)
    c.determinism(seq)
    c.pass_through(seq)
    c.independence(seq)
    c.input_width(seq[:, 0])
    if not check_save:
        return
    if tmp_dir is not None:
        c.save_load(seq, Path(tmp_dir))
    else:
        with tempfile.TemporaryDirectory(prefix="pingnav-contract-") as d:
            c.save_load(seq, Path(d))


def make_inputs(
    model: DynamicsModel, batch: int, steps: int, rng: np.random.Generator
) -> np.ndarray:
    """``batch x steps x D`` float32 realistic inputs for ``model`` (module docstring)."""
    dt = model.spec.dt_s
    speed = rng.uniform(0.3, 1.5, (batch, steps)) * (rng.random((batch, steps)) > 0.15)
    beta_dot = rng.normal(0.0, 0.3, (batch, steps))
    alpha_dot = beta_dot + rng.normal(0.0, 0.1, (batch, steps))
    if model.space == "reparam":
        prev = np.stack([speed, beta_dot, alpha_dot], axis=-1)
    else:
        beta = rng.uniform(-math.pi, math.pi, (batch, 1)) + np.cumsum(beta_dot * dt, axis=1)
        prev = np.stack([speed * np.cos(beta), speed * np.sin(beta), alpha_dot], axis=-1)
    which = rng.integers(0, len(INSTRUCTIONS), (batch, steps))
    silent = rng.random((batch, steps)) < 0.6
    chosen = [
        SILENCE if silent[b, k] else INSTRUCTIONS[which[b, k]]
        for b in range(batch)
        for k in range(steps)
    ]
    actions = encode_batch(chosen).reshape(batch, steps, ENCODING_SIZE)
    feats = rng.integers(0, 2, (batch, steps, model.spec.n_features)).astype(np.float32)
    x = np.concatenate([prev.astype(np.float32), actions, feats], axis=-1)
    assert x.shape == (batch, steps, model.spec.input_size)
    return np.ascontiguousarray(x, dtype=np.float32)


# ---------------------------------------------------------------------------- the checks
class _Checker:
    def __init__(self, model: DynamicsModel) -> None:
        self.model = model
        self.label = f"model {getattr(model, 'name', '') or type(model).__name__!r}"

    def fail(self, problem: str) -> ModelContractError:
        return ModelContractError(problem, item=self.label)

    def call(self, what: str, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)``; an exception becomes a contract error naming ``what``."""
        try:
            return fn(*args)
        except ModelContractError:
            raise
        except Exception as e:
            raise self.fail(f"{what} raised {type(e).__name__}: {e}") from e

    # ------------------------------------------------------------------ 1, 2, 3
    def identity(self) -> None:
        m = self.model
        if m.space not in SPACES:
            raise self.fail(f"space is {m.space!r}, not one of {', '.join(SPACES)}")
        if not isinstance(m.spec, FeatureSpec):
            raise self.fail(f"spec is a {type(m.spec).__name__}, not a FeatureSpec")
        if m.input_size != m.spec.input_size:
            raise self.fail(
                f"input_size is {m.input_size}, its feature spec says {m.spec.input_size}"
            )

    def initial_state(self, b: int) -> State:
        st = self.call(f"initial_state({b})", self.model.initial_state, b)
        if not isinstance(st, tuple):
            raise self.fail(f"initial_state({b}) is a {type(st).__name__}, not a tuple")
        for i, s in enumerate(st):
            if not isinstance(s, np.ndarray):
                raise self.fail(
                    f"initial_state({b})[{i}] is a {type(s).__name__}, not a numpy array"
                )
            if s.ndim < 1 or s.shape[0] != b:
                raise self.fail(
                    f"initial_state({b})[{i}] has shape {s.shape}: the batch ({b}) must be "
                    "on axis 0"
                )
        return st

    def step(self, x: np.ndarray, st: State, what: str = "step") -> tuple[np.ndarray, State]:
        out = self.call(what, self.model.step, x, st)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise self.fail(f"{what} must return (prediction, state), not {type(out).__name__}")
        pred, new = out
        b = x.shape[0]
        if not isinstance(pred, np.ndarray):
            raise self.fail(f"{what} prediction is a {type(pred).__name__}, not a numpy array")
        if pred.shape != (b, STEP_SIZE):
            raise self.fail(
                f"{what} prediction has shape {pred.shape} for {b} x {x.shape[1]} inputs, "
                f"not ({b}, {STEP_SIZE})"
            )
        if not np.issubdtype(pred.dtype, np.floating):
            raise self.fail(f"{what} prediction has dtype {pred.dtype}, not a float type")
        if not np.isfinite(pred).all():
            raise self.fail(f"{what} prediction is not finite: {pred.tolist()}")
        self.same_structure(st, new, what)
        return pred, new

    def same_structure(self, old: State, new: State, what: str) -> None:
        if not isinstance(new, tuple) or len(new) != len(old):
            n = len(new) if isinstance(new, tuple) else type(new).__name__
            raise self.fail(
                f"{what} returned a state of {n} arrays; it was given a tuple of {len(old)}"
            )
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            if not isinstance(b, np.ndarray):
                raise self.fail(f"{what} state[{i}] is a {type(b).__name__}, not a numpy array")
            if a.shape != b.shape or a.dtype != b.dtype:
                raise self.fail(
                    f"{what} state[{i}] is {b.dtype} {b.shape}; it was given {a.dtype} {a.shape}"
                )

    def step_shapes(self, x: np.ndarray) -> None:
        st = self.initial_state(len(x))
        _, st = self.step(x, st, "step from the initial state")
        self.step(x, st, "step from a stepped state")

    # ------------------------------------------------------------------ 4, 5
    def no_mutation(self, seq: np.ndarray) -> None:
        m = self.model
        st = self.initial_state(len(seq))
        _, st = self.step(seq[:, 0], st)
        keep = _copy(st)
        x = seq[:, 1].copy()
        self.step(x, st)
        for i, (a, b) in enumerate(zip(keep, st, strict=True)):
            if not np.array_equal(a, b, equal_nan=True):
                raise self.fail(f"step changed state[{i}] it was given (it must copy)")
        if not np.array_equal(x, seq[:, 1]):
            raise self.fail("step changed the inputs it was given")
        xs = seq.copy()
        self.call("predict_sequence", m.predict_sequence, xs, st)
        for i, (a, b) in enumerate(zip(keep, st, strict=True)):
            if not np.array_equal(a, b, equal_nan=True):
                raise self.fail(f"predict_sequence changed state[{i}] it was given")
        if not np.array_equal(xs, seq):
            raise self.fail("predict_sequence changed the inputs it was given")

    def determinism(self, seq: np.ndarray) -> None:
        st = self.initial_state(len(seq))
        _, st = self.step(seq[:, 0], st)
        p1, s1 = self.step(seq[:, 1], st)
        p2, s2 = self.step(seq[:, 1], st)
        if not np.array_equal(p1, p2):
            raise self.fail(
                "step is not deterministic: the same inputs and state gave predictions "
                f"{p1.tolist()} then {p2.tolist()}"
            )
        for i, (a, b) in enumerate(zip(s1, s2, strict=True)):
            if not np.array_equal(a, b, equal_nan=True):
                raise self.fail(f"step is not deterministic: state[{i}] differs between calls")
        q1, _ = self.predict(seq, None)
        q2, _ = self.predict(seq, None)
        if not np.array_equal(q1, q2):
            raise self.fail("predict_sequence is not deterministic: same inputs, other outputs")

    # ------------------------------------------------------------------ 6, 7
    def predict(self, seq: np.ndarray, st: State | None) -> tuple[np.ndarray, State]:
        b, t = seq.shape[:2]
        out = self.call("predict_sequence", self.model.predict_sequence, seq, st)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise self.fail("predict_sequence must return (predictions, state)")
        pred, new = out
        if not isinstance(pred, np.ndarray) or pred.shape != (b, t, STEP_SIZE):
            shape = getattr(pred, "shape", type(pred).__name__)
            raise self.fail(
                f"predict_sequence on {b} x {t} x D inputs gave {shape}, not "
                f"({b}, {t}, {STEP_SIZE})"
            )
        if not np.isfinite(pred).all():
            raise self.fail("predict_sequence gave predictions that are not finite")
        self.same_structure(self.initial_state(b), new, "predict_sequence")
        return pred, new

    def stepped(self, seq: np.ndarray) -> tuple[np.ndarray, State]:
        b, t = seq.shape[:2]
        st = self.initial_state(b)
        out = np.zeros((b, t, STEP_SIZE))
        for k in range(t):
            out[:, k], st = self.step(seq[:, k], st)
        return out, st

    def pass_through(self, seq: np.ndarray) -> None:
        t = seq.shape[1]
        ref, ref_st = self.stepped(seq)
        whole, whole_st = self.predict(seq, None)
        self.close(whole, ref, "predict_sequence over the whole sequence", "one step at a time")
        self.close_state(whole_st, ref_st, "predict_sequence's final state")
        cut = t // 2
        first, mid = self.predict(seq[:, :cut], None)
        rest, end = self.predict(seq[:, cut:], mid)
        split = np.concatenate([first, rest], axis=1)
        self.close(
            split,
            ref,
            f"predict_sequence over steps 0-{cut - 1} then {cut}-{t - 1} from the state it "
            "returned",
            "one step at a time",
        )
        self.close_state(end, ref_st, "the final state of the split sequence")
        warm = self.call("warmup", self.model.warmup, seq, None)
        self.same_structure(self.initial_state(len(seq)), warm, "warmup")
        self.close_state(warm, ref_st, "warmup's state")

    def independence(self, seq: np.ndarray) -> None:
        together, _ = self.stepped(seq)
        for i in range(len(seq)):
            alone, _ = self.stepped(seq[i : i + 1])
            self.close(
                together[i : i + 1],
                alone,
                f"row {i} of a batch of {len(seq)}",
                "the same sequence alone (rows must not see each other)",
            )

    def close(self, got: np.ndarray, want: np.ndarray, what: str, ref: str) -> None:
        if not _close(got, want):
            k = np.unravel_index(np.argmax(np.abs(got - want)), got.shape)
            raise self.fail(
                f"{what} differs from {ref}: at index {tuple(int(i) for i in k)}, "
                f"{got[k]!r} vs {want[k]!r} (relative tolerance {RTOL:g})"
            )

    def close_state(self, got: State, want: State, what: str) -> None:
        for i, (a, b) in enumerate(zip(got, want, strict=True)):
            if not _close(np.asarray(a, dtype=float), np.asarray(b, dtype=float)):
                raise self.fail(
                    f"{what}[{i}] differs from the state after stepping one step at a time "
                    f"(relative tolerance {RTOL:g})"
                )

    # ------------------------------------------------------------------ 8
    def input_width(self, x: np.ndarray) -> None:
        d = x.shape[1]
        bad = {
            f"{len(x)} x {d + 1}": np.concatenate([x, np.zeros((len(x), 1), np.float32)], axis=1),
            f"{len(x)} x {d - 1}": np.ascontiguousarray(x[:, :-1]),
            f"1-D ({d})": np.ascontiguousarray(x[0]),
        }
        for shape, arr in bad.items():
            st = self.initial_state(len(x))
            try:
                self.model.step(arr, st)
            except ModelError:
                continue
            except Exception as e:
                raise self.fail(
                    f"step on {shape} inputs (it takes {len(x)} x {d}) raised "
                    f"{type(e).__name__}, not ModelError: {e}"
                ) from e
            raise self.fail(f"step accepted {shape} inputs; it takes B x {d}")

    # ------------------------------------------------------------------ 9
    def save_load(self, seq: np.ndarray, folder: Path) -> None:
        m = self.model
        path = folder / f"{m.name or 'model'}-contract.npz"
        self.call("save_model", save_model, m, path)
        back = self.call("load_model", load_model, path, m.spec)
        if type(back) is not type(m) or back.name != m.name:
            raise self.fail(
                f"load_model gave a {type(back).__name__} ({back.name!r}), "
                f"not a {type(m).__name__} ({m.name!r})"
            )
        if back.space != m.space:
            raise self.fail(f"the loaded model's space is {back.space!r}, not {m.space!r}")
        if back.spec != m.spec:
            raise self.fail(f"the loaded model's feature spec is {back.spec}, not {m.spec}")
        want, want_st = self.predict(seq, None)
        got, got_st = _Checker(back).predict(seq, None)
        if not np.array_equal(got, want):
            raise self.fail("the loaded model's predictions differ from the saved model's")
        for i, (a, b) in enumerate(zip(got_st, want_st, strict=True)):
            if not np.array_equal(a, b, equal_nan=True):
                raise self.fail(f"the loaded model's state[{i}] differs from the saved model's")
        other = _other_spec(m.spec)
        try:
            load_model(path, expect_spec=other)
        except ModelError as e:
            if "feature spec" not in str(e):
                raise self.fail(
                    f"load_model with another feature spec raised ModelError {str(e)!r}, "
                    "which does not name the 'feature spec'"
                ) from e
        except Exception as e:
            raise self.fail(
                f"load_model with another feature spec raised {type(e).__name__}, "
                f"not ModelError: {e}"
            ) from e
        else:
            raise self.fail(
                f"load_model accepted the model saved with {m.spec} as one with {other}"
            )


def _other_spec(spec: FeatureSpec) -> FeatureSpec:
    """A feature spec that differs from ``spec`` (in the surroundings)."""
    s = "obstacles" if spec.surroundings == "none" else "none"
    return FeatureSpec(spec.dt_s, s, spec.n_sectors, spec.ring_edges_m)


def _copy(st: State) -> State:
    return tuple(np.array(s, copy=True) for s in st)


def _close(got: np.ndarray, want: np.ndarray) -> bool:
    """Equal to :data:`RTOL` relative to the larger of 1 and ``want``'s largest value."""
    if got.shape != want.shape:
        return False
    if got.size == 0:
        return True
    scale = max(1.0, float(np.nanmax(np.abs(want))))
    return bool(np.allclose(got, want, rtol=RTOL, atol=RTOL * scale, equal_nan=True))
