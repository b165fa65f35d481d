"""The dynamics-model interface, and saving/loading models (which class loads a saved
model is :mod:`pingnav.dynamics.registry`'s to say).

Every model predicts one step at a time with explicit recurrent state::

    state = model.initial_state(B)
    pred, state = model.step(inputs, state)   # inputs B x D, pred B x 3

``inputs`` rows are laid out as :mod:`pingnav.dynamics.spec` says; ``pred`` is the next
step in the model's output space (``model.space``). A state is a tuple of numpy arrays,
each with the batch on axis 0, so that a state can be repeated or indexed per sequence
(:func:`repeat_state`, :func:`take_state`); ``step`` never changes the state it is given.

Models are saved as one ``.npz`` file (no pickles): the arrays of the model plus a JSON
``__meta__`` entry with its name, output space, :class:`~pingnav.dynamics.spec.FeatureSpec`
and config. :func:`load_model` refuses a model whose feature spec differs from the one the
caller's pipeline provides.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pingnav.dynamics.registry import KINDS, check_listed, model_class
from pingnav.dynamics.spec import SPACES, STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import TransitionSet, step_inputs
from pingnav.fsio import atomic_path

State = tuple[np.ndarray, ...]
FORMAT = "pingnav-dynamics-model"
VERSION = 1
MODEL_NAMES = ("lstm_reparam", "lstm_velocity", "constant_velocity", "kalman", "linear")
"""The models of the prediction benchmark, by the names used in options and outputs."""


class DynamicsModel:
    """Base of every dynamics model: the step interface plus fitting and (de)serialization.

    Subclasses set ``name`` (listed in :data:`pingnav.dynamics.registry.KINDS`) and
    implement :meth:`initial_state`, :meth:`step`, :meth:`fit`, :meth:`arrays` and
    :meth:`from_arrays`; :meth:`warmup` and :meth:`predict_sequence` may be overridden for
    speed.
    """

    name: ClassVar[str] = ""

    def __init__(self, spec: FeatureSpec, space: str) -> None:
        if space not in SPACES:
            raise ModelError(f"space must be one of {', '.join(SPACES)}, not {space!r}")
        self.spec = spec
        self.space = space

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        check_listed(cls)

    # ------------------------------------------------------------------ interface
    @property
    def input_size(self) -> int:
        return self.spec.input_size

    def initial_state(self, batch: int) -> State:
        raise NotImplementedError

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        """``B x 3`` prediction of the next step and the new state, from ``B x D`` inputs."""
        raise NotImplementedError

    def fit(
        self, data: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        """Learn from ``data``; returns a summary (losses, time). Models without
        parameters to learn return at once."""
        raise NotImplementedError

    def config_dict(self) -> dict[str, Any]:
        return {}

    def arrays(self) -> dict[str, np.ndarray]:
        """The model's learned arrays, by name."""
        return {}

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    def warmup(self, inputs: np.ndarray, state: State | None = None) -> State:
        """The state after teacher-forced ``B x H x D`` inputs (``H`` may be 0)."""
        b = inputs.shape[0]
        st = self.initial_state(b) if state is None else state
        for k in range(inputs.shape[1]):
            _, st = self.step(inputs[:, k], st)
        return st

    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        """Teacher-forced one-step predictions ``B x T x 3`` for ``B x T x D`` inputs."""
        b, t = inputs.shape[:2]
        st = self.initial_state(b) if state is None else state
        out = np.zeros((b, t, STEP_SIZE))
        for k in range(t):
            out[:, k], st = self.step(inputs[:, k], st)
        return out, st

    def check_sequence(self, inputs: np.ndarray) -> np.ndarray:
        """``inputs`` as float32 ``B x T x D``, or a ModelError naming the shape."""
        x = np.asarray(inputs, dtype=np.float32)
        if x.ndim != 3 or x.shape[2] != self.input_size:
            raise ModelError(
                f"{self.name}: input sequences must be B x T x {self.input_size}, "
                f"not {'x'.join(map(str, x.shape))}"
            )
        return x

    def check_inputs(self, inputs: np.ndarray) -> np.ndarray:
        x = np.asarray(inputs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.input_size:
            raise ModelError(
                f"{self.name}: inputs must be B x {self.input_size}, "
                f"not {'x'.join(map(str, x.shape))}"
            )
        return x

    def one_step_mse(self, data: TransitionSet) -> float:
        """Mean squared one-step error (teacher-forced) over ``data``, in output units."""
        se, n = 0.0, 0
        for seg in data:
            if seg.n_steps < 2:
                continue
            x = step_inputs(seg, self.space)[None]
            y = seg.steps(self.space)[1:]
            p, _ = self.predict_sequence(x)
            se += float(((p[0] - y) ** 2).sum())
            n += y.size
        return se / max(n, 1)


def repeat_state(state: State, n: int) -> State:
    """Each sequence's state repeated ``n`` times (``B`` -> ``B * n``, sequence-major)."""
    return tuple(np.repeat(s, n, axis=0) for s in state)


def take_state(state: State, idx: np.ndarray) -> State:
    return tuple(s[idx] for s in state)


def make_model(name: str, spec: FeatureSpec, **config: Any) -> DynamicsModel:
    """A new, unfitted model by name (:data:`MODEL_NAMES`, or any kind of
    :data:`pingnav.dynamics.registry.KINDS`), with config overrides."""
    return model_class(name).create(spec, **config)  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------- save / load
def save_model(model: DynamicsModel, path: str | Path) -> Path:
    """Write ``model`` to ``path`` (``.npz``) atomically: temporary file, fsync, rename."""
    path = Path(path)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "name": model.name,
        "space": model.space,
        "spec": model.spec.to_dict(),
        "config": model.config_dict(),
    }
    arrays = dict(model.arrays())
    if "__meta__" in arrays:
        raise ModelError("an array may not be called __meta__")
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    with atomic_path(path, durable=True) as tmp, tmp.open("wb") as f:
        np.savez(f, **arrays)  # type: ignore[arg-type]
    return path


def load_model(path: str | Path, expect_spec: FeatureSpec | None = None) -> DynamicsModel:
    """A model saved by :func:`save_model`; refuses one whose feature spec is not
    ``expect_spec`` (when given), naming the difference. The class that loads it is the
    registry's (:func:`pingnav.dynamics.registry.model_class`), whatever was imported."""
    path = Path(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ModelError("not a pingnav model file (not an .npz archive)", file=path)
        with loaded as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ModelError("no such model file", file=path) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise ModelError(f"not a pingnav model file ({e})", file=path) from None
    try:
        meta = json.loads(arrays.pop("__meta__").tobytes().decode("utf-8"))
    except (KeyError, ValueError):
        raise ModelError("not a pingnav model file (no __meta__)", file=path) from None
    if not isinstance(meta, dict):
        raise ModelError("not a pingnav model file (__meta__ is not a JSON object)", file=path)
    if meta.get("format") != FORMAT:
        raise ModelError("not a pingnav model file", file=path)
    if meta.get("version") != VERSION:
        raise ModelError(f"model format version {meta.get('version')} is not {VERSION}", file=path)
    if str(meta.get("name")) not in KINDS:
        raise ModelError(f"unknown model {meta.get('name')!r}", file=path)
    cls = model_class(str(meta["name"]))
    try:
        spec = FeatureSpec.from_dict(meta.get("spec") or {})
    except ModelError as e:
        raise ModelError(e.problem, file=path, item="feature spec") from None
    if expect_spec is not None:
        try:
            spec.require(expect_spec, what=f"model {meta['name']!r}")
        except ModelError as e:
            raise ModelError(e.problem, file=path, item="feature spec") from None
    try:
        return cls.from_arrays(spec, meta.get("config") or {}, arrays)
    except (KeyError, ValueError) as e:
        raise ModelError(f"model arrays do not fit its config ({e})", file=path) from None
