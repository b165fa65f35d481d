"""Baseline dynamics models: constant velocity, a Kalman filter, linear regression.

All three predict velocities ``[x_dot, y_dot, alpha_dot]`` (as the paper's baselines do).

- ``constant_velocity``: the next step repeats the last observed one's ``(x_dot, y_dot)``;
  the heading is held (``alpha_dot = 0``).
- ``kalman``: a constant-velocity Kalman filter on ``[x, y, x_dot, y_dot]`` that measures the
  position each step (the position the last step led to); it predicts the filtered
  velocity, the heading held. Its process noise (white acceleration, ``q`` [m^2/s^3]) and
  measurement noise (``r`` [m^2]) are chosen on the training data by the smallest
  one-step error over a grid. Predictions fed back to it act as measurements that agree
  with its own forecast, so in a rollout it runs on as a constant-velocity model.
- ``linear``: ridge regression of the next step from the same inputs as the LSTMs (the
  previous step, the instruction, the surroundings) plus the ``lags - 1`` steps before
  the previous one.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from pingnav.dynamics.base import DynamicsModel, State
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import TransitionSet, step_inputs


class ConstantVelocity(DynamicsModel):
    """Repeat the last step's velocity; hold the heading."""

    name = "constant_velocity"

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> ConstantVelocity:
        if config:
            raise ModelError(f"constant_velocity takes no config, not {sorted(config)}")
        return cls(spec, "velocity")

    def initial_state(self, batch: int) -> State:
        return ()

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs)
        out = x[:, :STEP_SIZE].astype(np.float64)
        out[:, 2] = 0.0
        return out, state

    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        out = self.check_sequence(inputs)[..., :STEP_SIZE].astype(np.float64)
        out[..., 2] = 0.0
        return out, ()

    def fit(
        self, data: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        self.spec.require(data.spec, what=f"model {self.name!r}")
        return {"seconds": 0.0}

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        return cls.create(spec)


@dataclass(frozen=True)
class KalmanConfig:
    """Noise of the constant-velocity Kalman filter (fitted when ``fit_noise``)."""

    q: float = 0.3
    """White-acceleration spectral density [m^2/s^3]."""
    r: float = 0.01
    """Position measurement variance [m^2]."""
    fit_noise: bool = True
    """Choose ``q`` and ``r`` on the training data over :data:`KALMAN_GRID`."""


KALMAN_GRID = {"q": (0.03, 0.1, 0.3, 1.0, 3.0, 10.0), "r": (1e-5, 1e-4, 1e-3, 0.01, 0.1)}


class Kalman(DynamicsModel):
    """Constant-velocity Kalman filter (see the module docstring)."""

    name = "kalman"

    def __init__(self, spec: FeatureSpec, config: KalmanConfig) -> None:
        super().__init__(spec, "velocity")
        self.config = config
        self._build()

    def _build(self) -> None:
        dt, q, r = self.spec.dt_s, self.config.q, self.config.r
        self.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        g = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]) * q
        self.Q = np.zeros((4, 4))
        self.Q[np.ix_([0, 2], [0, 2])] = g
        self.Q[np.ix_([1, 3], [1, 3])] = g
        self.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        self.R = np.eye(2) * r

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> Kalman:
        return cls(spec, replace(KalmanConfig(), **config))

    def initial_state(self, batch: int) -> State:
        """(mean B x 4, covariance B x 4 x 4, measured position B x 2, steps seen B)."""
        m = np.zeros((batch, 4))
        p = np.tile(np.diag([1e-6, 1e-6, 1.0, 1.0]), (batch, 1, 1))
        return (m, p, np.zeros((batch, 2)), np.zeros(batch))

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs).astype(np.float64)
        m, p, z, n = state
        z = z + x[:, :2] * self.spec.dt_s
        first = n == 0
        # predict, then update with the measured position
        m = m @ self.F.T
        p = self.F @ p @ self.F.T + self.Q
        s = self.H @ p @ self.H.T + self.R
        k = p @ self.H.T @ np.linalg.inv(s)
        innov = z - m[:, :2]
        m = m + np.einsum("bij,bj->bi", k, innov)
        p = (np.eye(4) - k @ self.H) @ p
        if first.any():  # the first step: start at the measured velocity
            m[first, 2:] = x[first, :2]
            m[first, :2] = z[first]
        out = np.zeros((len(x), STEP_SIZE))
        out[:, :2] = m[:, 2:]
        return out, (m, p, z, n + 1)

    def fit(
        self, data: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        self.spec.require(data.spec, what=f"model {self.name!r}")
        t0 = time.perf_counter()
        if not self.config.fit_noise:
            return {"seconds": 0.0, "q": self.config.q, "r": self.config.r}
        sample = _longest(data, 60)
        if not sample[1].any():
            raise ModelError("kalman: no segment with two steps or more to fit the noise on")
        best: tuple[float, float, float] | None = None
        grid = list(itertools.product(KALMAN_GRID["q"], KALMAN_GRID["r"]))
        for i, (q, r) in enumerate(grid):
            trial = Kalman(self.spec, replace(self.config, q=q, r=r))
            err = _pos_error(trial, sample)
            if best is None or err < best[0]:
                best = (err, q, r)
            if progress is not None:
                progress(i + 1, len(grid))
        assert best is not None
        self.config = replace(self.config, q=best[1], r=best[2])
        self._build()
        return {"seconds": time.perf_counter() - t0, "q": best[1], "r": best[2]}

    def config_dict(self) -> dict[str, Any]:
        return asdict(self.config)

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        return cls.create(spec, **config)


def _longest(data: TransitionSet, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` longest segments' velocity inputs, padded: ``S x T x D`` and a mask."""
    segs = sorted((s for s in data if s.n_steps >= 3), key=lambda s: -s.n_steps)[:n]
    if not segs:
        return np.zeros((0, 0, data.spec.input_size)), np.zeros((0, 0), dtype=bool)
    seqs = [step_inputs(s, "velocity") for s in segs]
    t = max(len(x) for x in seqs)
    x = np.zeros((len(seqs), t, seqs[0].shape[1]), dtype=np.float32)
    mask = np.zeros((len(seqs), t), dtype=bool)
    for i, q in enumerate(seqs):
        x[i, : len(q)] = q
        mask[i, : len(q)] = True
    return x, mask


def _pos_error(model: DynamicsModel, sample: tuple[np.ndarray, np.ndarray]) -> float:
    """Mean squared one-step velocity error over padded teacher-forced sequences."""
    x, mask = sample
    p, _ = model.predict_sequence(x[:, :-1])
    err = ((p[:, :, :2] - x[:, 1:, :2]) ** 2).sum(-1)
    m = mask[:, 1:]
    return float(err[m].mean()) if m.any() else float("inf")


@dataclass(frozen=True)
class LinearConfig:
    """Ridge regression of the next step."""

    lags: int = 4
    """Previous steps used as inputs (the previous one and ``lags - 1`` before it)."""
    ridge: float = 1e-2
    """L2 penalty per training row (intercept not penalized)."""

    def __post_init__(self) -> None:
        if self.lags < 1 or self.ridge < 0:
            raise ModelError("linear: lags must be at least 1 and ridge non-negative")


class Linear(DynamicsModel):
    """Ridge regression on lagged steps, instruction and surroundings."""

    name = "linear"

    def __init__(self, spec: FeatureSpec, config: LinearConfig) -> None:
        super().__init__(spec, "velocity")
        self.config = config
        n_in = spec.input_size + STEP_SIZE * (config.lags - 1) + 1
        self.w = np.zeros((n_in, STEP_SIZE))

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> Linear:
        return cls(spec, replace(LinearConfig(), **config))

    def initial_state(self, batch: int) -> State:
        """(the ``lags - 1`` steps before the previous one, B x (lags-1) x 3)."""
        return (np.zeros((batch, self.config.lags - 1, STEP_SIZE)),)

    def _design(self, x: np.ndarray, past: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [x, past.reshape(len(x), -1), np.ones((len(x), 1))], axis=1, dtype=np.float64
        )

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs)
        (past,) = state
        out = self._design(x, past) @ self.w
        if self.config.lags > 1:
            past = np.concatenate([x[:, None, :STEP_SIZE].astype(np.float64), past[:, :-1]], axis=1)
        return out, (past,)

    def fit(
        self, data: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        self.spec.require(data.spec, what=f"model {self.name!r}")
        t0 = time.perf_counter()
        rows, targets = [], []
        for seg in data:
            if seg.n_steps < 2:
                continue
            x = step_inputs(seg, "velocity")
            st = self.initial_state(1)
            pasts = np.zeros((len(x), self.config.lags - 1, STEP_SIZE))
            for k in range(len(x)):
                pasts[k] = st[0][0]
                _, st = self.step(x[k : k + 1], st)
            k0 = min(self.config.lags - 1, len(x) - 1)  # skip rows with zero-padded lags
            rows.append(self._design(x, pasts)[k0:])
            targets.append(seg.velocity[1:][k0:])
        if not rows:
            raise ModelError("linear: no segment with two steps or more to learn from")
        a, y = np.concatenate(rows), np.concatenate(targets)
        pen = np.eye(a.shape[1]) * self.config.ridge * len(a)
        pen[-1, -1] = 0.0
        self.w = np.linalg.solve(a.T @ a + pen, a.T @ y)
        if progress is not None:
            progress(1, 1)
        return {"seconds": time.perf_counter() - t0, "n_rows": len(a)}

    def config_dict(self) -> dict[str, Any]:
        return asdict(self.config)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"w": self.w}

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        m = cls.create(spec, **config)
        w = np.asarray(arrays["w"], dtype=float)
        if w.shape != m.w.shape:
            raise ValueError(f"weights are {w.shape}, the config needs {m.w.shape}")
        m.w = w
        return m
