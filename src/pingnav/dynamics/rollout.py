"""Multi-step prediction: warm a model up on an observed history, then feed it its own
predictions, recomputing the surroundings along the predicted path.

Indexing (``H`` observed steps, ``N`` predicted): the history holds poses ``0 .. H`` and
the instructions given at poses ``0 .. H-1``; ``planned`` holds those to be given at poses
``H .. H+N-1`` (``planned[:, 0]`` is the instruction given now). The model is warmed up
teacher-forced on the inputs at poses ``1 .. H-1`` and then predicts steps ``H .. H+N-1``;
each predicted step is turned into the next pose (``integrate`` for the reparameterized
space, Euler steps for velocities), where the surroundings are recomputed by
``features_fn`` (the same encoder the model was trained with). Without ``features_fn``,
the last observed surroundings are held.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pingnav.dynamics.base import DynamicsModel, State
from pingnav.dynamics.spec import STEP_SIZE, ModelError
from pingnav.mdp.actions import ENCODING_SIZE
from pingnav.mdp.reparam import reparameterize, wrap

FeaturesFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray | int], np.ndarray]
"""``(x, y, heading_rad, floor) -> N x F`` surroundings (a
:class:`~pingnav.dynamics.spec.SurroundingsEncoder`)."""


@dataclass
class History:
    """What was observed of ``B`` walkers before a prediction."""

    pose: np.ndarray
    """``B x (H+1) x 3``: x, y [m], heading [rad]."""
    actions: np.ndarray
    """``B x H x 27``: the instructions given at poses ``0 .. H-1``."""
    beta0: np.ndarray
    """``(B,)`` velocity direction carried into pose 0 [rad]."""
    floor: np.ndarray
    """``(B,)`` floors."""
    features: np.ndarray | None = None
    """``B x (H+1) x F`` surroundings at the poses, or None to compute them."""

    @property
    def n_steps(self) -> int:
        return int(self.pose.shape[1]) - 1


@dataclass
class Prediction:
    """``B`` predicted futures of ``N`` steps."""

    pose: np.ndarray
    """``B x (N+1) x 3``: the last observed pose, then the ``N`` predicted ones."""
    steps: np.ndarray
    """``B x N x 3``: the predicted steps in the model's space."""
    state: State
    """The model's state after the last predicted step."""
    beta: np.ndarray | None = None
    """``(B,)`` the velocity direction carried into the last pose [rad] (reparam space;
    None in the velocity space)."""

    def cursor(self, floor: np.ndarray, features: np.ndarray) -> Cursor:
        """Where to continue from: the last predicted pose, with ``features`` there."""
        beta = self.beta
        if beta is None:
            d = self.pose[:, -1, :2] - self.pose[:, -2, :2]
            beta = np.arctan2(d[:, 1], d[:, 0])
        return Cursor(self.state, self.steps[:, -1], self.pose[:, -1].copy(), beta, floor, features)


@dataclass
class Cursor:
    """Where a rollout starts: the model's state and the last observed step and pose."""

    state: State
    last_step: np.ndarray  # B x 3 in the model's space (the step that led to the pose)
    pose: np.ndarray  # B x 3
    beta: np.ndarray  # B: velocity direction carried into the pose
    floor: np.ndarray  # B
    features: np.ndarray  # B x F at the pose


def history_steps(model: DynamicsModel, h: History) -> np.ndarray:
    """``B x H x 3`` observed steps in the model's output space."""
    x, y, a = h.pose[..., 0], h.pose[..., 1], h.pose[..., 2]
    dt = model.spec.dt_s
    if model.space == "reparam":
        return reparameterize(x, y, a, dt, beta_ref_rad=h.beta0)
    return np.stack(
        [np.diff(x, axis=1) / dt, np.diff(y, axis=1) / dt, wrap(np.diff(a, axis=1)) / dt], axis=-1
    )


def warm_start(model: DynamicsModel, h: History, features_fn: FeaturesFn | None = None) -> Cursor:
    """Run the model over the history; the :class:`Cursor` to roll out from."""
    b, n = h.pose.shape[0], h.n_steps
    steps = checked_history_steps(model, h)
    feats = h.features
    nf = model.spec.n_features
    if feats is None:
        if nf and features_fn is None:
            raise ModelError(
                f"model {model.name!r} uses surroundings; "
                "give the history's features or a features_fn"
            )
        if nf:
            assert features_fn is not None
            feats = features_fn(*history_feature_poses(h)).reshape(b, n + 1, nf)
        else:
            feats = np.zeros((b, n + 1, 0), dtype=np.float32)
    if feats.shape[-1] != nf:
        raise ModelError(
            f"model {model.name!r} takes {nf} surroundings features, "
            f"the history has {feats.shape[-1]}"
        )
    inputs, beta = warm_inputs(model, h, steps, feats)
    state = model.warmup(inputs)
    return Cursor(state, steps[:, -1], h.pose[:, -1].copy(), beta, h.floor, feats[:, -1])


def checked_history_steps(model: DynamicsModel, h: History) -> np.ndarray:
    """The observed steps of ``h`` in ``model``'s space (:func:`history_steps`), after
    checking that it has at least one and an action per step."""
    b, n = h.pose.shape[0], h.n_steps
    if n < 1:
        raise ModelError("a history needs at least two poses (one observed step)")
    if h.actions.shape != (b, n, ENCODING_SIZE):
        raise ModelError(f"history actions must be B x H x {ENCODING_SIZE}")
    return history_steps(model, h)


def history_feature_poses(h: History) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every pose of ``h`` flattened (``x``, ``y``, ``heading_rad``, ``floor``, each
    ``B(H+1)``): where its surroundings are looked up."""
    flat = h.pose.reshape(-1, 3)
    return flat[:, 0], flat[:, 1], flat[:, 2], np.repeat(h.floor, h.n_steps + 1)


def warm_inputs(
    model: DynamicsModel, h: History, steps: np.ndarray, feats: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The teacher-forced inputs ``B x (H-1) x D`` (float32) of a warm-up on ``h``
    (its ``steps`` and surroundings ``feats``) and the velocity direction at its end."""
    inputs = np.concatenate([steps[:, :-1], h.actions[:, 1:], feats[:, 1:-1]], axis=-1)
    if model.space == "reparam":
        beta = h.beta0 + model.spec.dt_s * steps[..., 1].sum(axis=1)
    else:  # velocity space: the direction of the last moving step
        beta = _last_direction(h.pose, h.beta0)
    return inputs.astype(np.float32), wrap(beta)


def rollout_from(
    model: DynamicsModel,
    cur: Cursor,
    planned: np.ndarray,
    features_fn: FeaturesFn | None = None,
    *,
    timer: dict[str, float] | None = None,
) -> Prediction:
    """Predict ``N = planned.shape[1]`` steps from ``cur`` (see the module docstring).
    ``timer`` (when given) accumulates seconds under ``features`` and ``model``."""
    b, n = planned.shape[:2]
    if planned.shape != (b, n, ENCODING_SIZE) or b != len(cur.pose):
        raise ModelError(
            f"planned instructions must be B x N x {ENCODING_SIZE} with B = {len(cur.pose)}"
        )
    pose = np.zeros((b, n + 1, 3))
    pose[:, 0] = cur.pose
    steps = np.zeros((b, n, STEP_SIZE))
    st, prev, feat = cur.state, cur.last_step, cur.features
    beta = cur.beta.copy()
    x, y, a = cur.pose[:, 0].copy(), cur.pose[:, 1].copy(), cur.pose[:, 2].copy()
    recompute = features_fn is not None and model.spec.n_features > 0
    t_feat = t_model = 0.0
    for j in range(n):
        if j > 0 and recompute:
            t0 = time.perf_counter()
            assert features_fn is not None
            feat = features_fn(x, y, a, cur.floor)
            t_feat += time.perf_counter() - t0
        t0 = time.perf_counter()
        inp = _step_inputs(prev, planned[:, j], feat)
        out, st = model.step(inp, st)
        t_model += time.perf_counter() - t0
        x, y, a, beta = integrate_step(model, out, x, y, a, beta)
        pose[:, j + 1, 0], pose[:, j + 1, 1], pose[:, j + 1, 2] = x, y, a
        steps[:, j] = out
        prev = out
    if timer is not None:
        timer["features"] = timer.get("features", 0.0) + t_feat
        timer["model"] = timer.get("model", 0.0) + t_model
    return Prediction(pose, steps, st, beta if model.space == "reparam" else None)


def integrate_step(
    model: DynamicsModel,
    out: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    a: np.ndarray,
    beta: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The next poses ``(x, y, heading, beta)`` from predicted steps ``out`` (``B x 3`` in
    the model's space; ``beta`` is carried in the reparameterized space only)."""
    dt = model.spec.dt_s
    if model.space == "reparam":
        beta = beta + out[:, 1] * dt
        d = np.maximum(out[:, 0], 0.0) * dt
        x = x + d * np.cos(beta)
        y = y + d * np.sin(beta)
    else:
        x = x + out[:, 0] * dt
        y = y + out[:, 1] * dt
    return x, y, wrap(a + out[:, 2] * dt), beta


def rollout(
    model: DynamicsModel,
    history: History,
    planned: np.ndarray,
    horizon_steps: int | None = None,
    features_fn: FeaturesFn | None = None,
) -> Prediction:
    """Warm up on ``history`` and predict ``horizon_steps`` steps (all of ``planned`` when
    None; silence after ``planned`` ends)."""
    n = planned.shape[1] if horizon_steps is None else int(horizon_steps)
    if n < 1:
        raise ModelError("horizon_steps must be at least 1")
    if planned.shape[1] < n:
        from pingnav.mdp.actions import SILENCE

        pad = np.broadcast_to(
            SILENCE.encode(), (planned.shape[0], n - planned.shape[1], ENCODING_SIZE)
        )
        planned = np.concatenate([planned, pad], axis=1)
    cur = warm_start(model, history, features_fn)
    return rollout_from(model, cur, planned[:, :n], features_fn)


def _step_inputs(prev: np.ndarray, action: np.ndarray, feat: np.ndarray) -> np.ndarray:
    """``[prev, action, feat]`` as one ``B x D`` float32 array: the values of concatenating
    and casting, filled in place in Fortran order (the transposed layout a model's
    feature-major step reads without copying)."""
    if not (prev.ndim == action.ndim == feat.ndim == 2 and len(prev) == len(action) == len(feat)):
        return np.concatenate([prev, action, feat], axis=1).astype(np.float32)
    a, b = prev.shape[1], prev.shape[1] + action.shape[1]
    inp_t = np.empty((b + feat.shape[1], len(prev)), dtype=np.float32)
    inp_t[:a] = prev.T
    inp_t[a:b] = action.T
    inp_t[b:] = feat.T
    return inp_t.T


def _last_direction(pose: np.ndarray, beta0: np.ndarray) -> np.ndarray:
    dx, dy = np.diff(pose[..., 0], axis=1), np.diff(pose[..., 1], axis=1)
    moving = np.hypot(dx, dy) > 1e-9
    ang = np.arctan2(dy, dx)
    out = beta0.astype(float).copy()
    for k in range(ang.shape[1]):
        out = np.where(moving[:, k], ang[:, k], out)
    return out


def sequence_windows(
    seqs: list[tuple[np.ndarray, np.ndarray]], warm_steps: int, horizon_steps: int, stride: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The windows of teacher-forced sequences (inputs ``T x D``, targets ``T x 3``) with
    ``warm_steps`` inputs to warm up on and ``horizon_steps`` steps to predict, one every
    ``stride`` steps: inputs ``B x (W+N) x D`` and targets ``B x N x 3`` (of the predicted
    steps); None when no sequence is long enough."""
    xs, ys = [], []
    w, n = int(warm_steps), int(horizon_steps)
    for x, y in seqs:
        for s in range(w, len(x) - n + 1, max(1, int(stride))):
            xs.append(x[s - w : s + n])
            ys.append(y[s : s + n])
    if not xs:
        return None
    return np.stack(xs).astype(np.float32), np.stack(ys).astype(np.float32)


def free_run_sq_error(
    model: DynamicsModel, inputs: np.ndarray, targets: np.ndarray, warm_steps: int
) -> np.ndarray:
    """Per window (:func:`sequence_windows`), the mean squared position error [m^2] of the
    model's free run against the true steps: warmed up teacher-forced on the first
    ``warm_steps`` inputs, then fed its own predictions (the first free step reads the
    true last step, as :func:`rollout_from`) with the windows' own instructions and
    surroundings (held as observed: sequences carry no map), both step sequences
    integrated from one pose."""
    b, total, _ = inputs.shape
    n = total - warm_steps
    st = model.initial_state(b)
    for j in range(warm_steps):
        _, st = model.step(inputs[:, j], st)
    prev = inputs[:, warm_steps, :STEP_SIZE]
    z = np.zeros(b)
    px = py = pa = pb = z
    tx = ty = ta = tb = z
    err = np.zeros(b)
    for j in range(n):
        inp = inputs[:, warm_steps + j].copy()
        inp[:, :STEP_SIZE] = prev
        out, st = model.step(inp, st)
        px, py, pa, pb = integrate_step(model, out, px, py, pa, pb)
        tx, ty, ta, tb = integrate_step(model, targets[:, j], tx, ty, ta, tb)
        err += (px - tx) ** 2 + (py - ty) ** 2
        prev = out
    return err / max(n, 1)
