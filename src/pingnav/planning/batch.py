"""Model calls of many planners at once: requests, their executor, and rollouts made of them.

A planner that runs inside a batch of guided walks does not call its dynamics model
itself: it *yields* requests (:class:`StepRequest`, :class:`SequenceRequest`,
:class:`FeaturesRequest`, :class:`MoveRequest`) from a generator and receives their
results. Whoever drives the generators (:func:`drive` for one planner alone; the batched
engine for many walks in lockstep) hands every pending request to :func:`execute`, which
serves compatible ones in one call:

- features of poses on the same encoder: one ego-centric lookup;
- steps of the very same model (the person-agnostic LSTM every walker shares): one step
  over the concatenated rows;
- steps of weighted-experts schemes that share their frozen experts (each walker's own
  scheme, adapted online, over the same pretrained experts): the shared experts' gates
  for all rows in one product, each walker's new-user model and combiner in one batched
  product over walkers (:class:`StepHandle`).

A request's result does not depend on what else is served with it, except for the
rounding of the batched matrix products.

Members of negligible weight (``prepare(model, member_tolerance=tol)``, ``tol > 0``): a
weighted-experts member ``j`` enters the scheme's normalized prediction only through its
block ``W_j`` of the folded output weights, ``W_j h_j`` with ``|h_j| < 1``, so leaving it
out changes each normalized output of a step by less than the L1 norm of its row of
``W_j``. The members with the smallest such bounds are left out while their bounds sum to
at most ``tol`` (of an output's standard deviation, per step): they are given zero
output weights, and when most members are left out they are not stepped
either (each member over the rows of the schemes that keep it). ``tol = 0`` (the
default) keeps every member: exact.

A state handed around by requests is in the executor's layout for that model
(:func:`initial_state`, :func:`to_executor_state`): the model's own for most models,
``(h, c)`` of ``B x n x H`` for stacked experts.

:func:`rollout_tree` predicts candidate instruction sequences of the MPC over their
shared prefixes: candidates that agree on their first ``j`` instructions share the first
``j`` predicted steps, so each distinct prefix is stepped once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import torch

from pingnav.dynamics.base import DynamicsModel, State, take_state
from pingnav.dynamics.lstm import lstm_cell
from pingnav.dynamics.rollout import (
    Cursor,
    History,
    _step_inputs,
    checked_history_steps,
    history_feature_poses,
    integrate_step,
    warm_inputs,
)
from pingnav.dynamics.spec import STEP_SIZE, ModelError

__all__ = [
    "FeaturesRequest",
    "MoveRequest",
    "Moved",
    "Request",
    "SequenceRequest",
    "StepHandle",
    "StepRequest",
    "drive",
    "execute",
    "gather_state",
    "initial_state",
    "prepare",
    "rollout_tree",
    "step_once",
    "to_executor_state",
    "warm_start_steps",
]

T = TypeVar("T")
FeaturesFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray | int], np.ndarray]


# ---------------------------------------------------------------------------- handles
@dataclass(eq=False)
class StepHandle:
    """A model made ready for batched steps (:func:`prepare`): valid while the model's
    weights do not change (make one per decision)."""

    model: DynamicsModel
    group: tuple[object, ...]
    """Handles with equal groups are served together."""
    stack: _ExpertsStack | None = None


@dataclass(eq=False)
class _ExpertsStack:
    """A weighted-experts scheme's folded weights (``Experts.stacked_weights()``), split into the
    shared experts (``m`` members, the same for every scheme over the same experts) and
    its own new-user member (``own``: 0 or 1); feature-major, as the scheme's own step."""

    m: int
    own: int
    hidden: int
    w_in_sh: torch.Tensor  # 4Hm x (D+1)
    w_hh_sh: torch.Tensor  # m x 4H x H
    w_in_own: torch.Tensor  # 4H x (D+1) (empty when own = 0)
    w_hh_own: torch.Tensor  # 4H x H
    w_out: torch.Tensor  # 3 x H(m+own)
    b_out: torch.Tensor  # 3 x 1
    out_mean: np.ndarray
    out_std: np.ndarray
    active: np.ndarray | None = None
    """Which of the ``m + own`` members are stepped (None: all; see the module docstring
    on ``member_tolerance``)."""
    dropped_bound: float = 0.0
    """The most the left-out members change a normalized output in one step."""


def prepare(model: DynamicsModel, *, member_tolerance: float = 0.0) -> StepHandle:
    """The handle of ``model`` for batched steps (see the module docstring; a
    ``member_tolerance`` > 0 leaves out weighted-experts members of negligible weight)."""
    if not (math.isfinite(member_tolerance) and member_tolerance >= 0):
        raise ValueError(f"member_tolerance must be finite and >= 0, not {member_tolerance}")
    stack = _experts_stack(model)
    if stack is not None and member_tolerance > 0:
        stack = _without_negligible(stack, member_tolerance)
    if stack is not None:
        experts = tuple(id(e) for e in model.expert_models)  # type: ignore[attr-defined]
        group: tuple[object, ...] = ("experts", experts, stack.hidden, stack.own, model.input_size)
        return StepHandle(model, group, stack)
    return StepHandle(model, ("model", id(model)))


def _experts_stack(model: DynamicsModel) -> _ExpertsStack | None:
    """The split folded weights of a stackable weighted-experts scheme, else None."""
    stacked = getattr(model, "stacked_weights", None)
    if stacked is None or not getattr(model, "stacked", False):
        return None
    st = stacked()
    if st is None:
        return None
    own = 1 if getattr(model, "with_new_user", False) else 0
    n, hh = int(st.n), int(st.hidden)
    m = n - own
    rows = 4 * hh * m
    return _ExpertsStack(
        m=m,
        own=own,
        hidden=hh,
        w_in_sh=st.w_in[:rows],
        w_hh_sh=st.w_hh[:m],
        w_in_own=st.w_in[rows:],
        w_hh_own=st.w_hh[m:].reshape(-1, hh),
        w_out=st.w_out,
        b_out=st.b_out,
        out_mean=np.asarray(model.out_mean, dtype=np.float64),  # type: ignore[attr-defined]
        out_std=np.asarray(model.out_std, dtype=np.float64),  # type: ignore[attr-defined]
    )


def _without_negligible(s: _ExpertsStack, tol: float) -> _ExpertsStack:
    """``s`` without the members whose output bounds sum to at most ``tol`` (smallest
    first; at least one member stays)."""
    n, hh = s.m + s.own, s.hidden
    w_out = s.w_out.numpy().reshape(3, n, hh)
    bound = np.abs(w_out).sum(axis=2).max(axis=0).astype(np.float64)  # per member
    active = np.ones(n, dtype=bool)
    total = 0.0
    for j in np.argsort(bound, kind="stable"):
        if active.sum() == 1 or total + bound[j] > tol:
            break
        total += float(bound[j])
        active[j] = False
    if active.all():
        return s
    kept = np.where(active[None, :, None], w_out, 0.0).reshape(3, n * hh)
    return dataclasses.replace(
        s, w_out=torch.from_numpy(np.ascontiguousarray(kept)), active=active, dropped_bound=total
    )


def initial_state(handle: StepHandle, batch: int) -> State:
    """A zero state of ``batch`` rows in the executor's layout for ``handle``."""
    s = handle.stack
    if s is None:
        return handle.model.initial_state(batch)
    z = np.zeros((s.m + s.own, s.hidden, batch), dtype=np.float32)
    return (z, z.copy())


def to_executor_state(handle: StepHandle, state: State) -> State:
    """A state of the model's own layout in the executor's: the same for most models;
    ``(h, c)`` of ``n x H x B`` (feature-major, the batch last) for stacked experts."""
    s = handle.stack
    if s is None:
        return state
    n = s.m + s.own
    if len(state) == 2 and state[0].ndim == 3 and state[0].shape[:2] == (n, s.hidden):
        return state
    if len(state) != 2 * n:
        raise ModelError(f"a state of {len(state)} arrays is not one of {n} stacked members")
    h = np.stack([state[2 * i][:, 0, :].T for i in range(n)]).astype(np.float32)
    c = np.stack([state[2 * i + 1][:, 0, :].T for i in range(n)]).astype(np.float32)
    return (h, c)


def gather_state(handle: StepHandle, state: State, idx: np.ndarray) -> State:
    """The rows ``idx`` of an executor state (repeated or reordered)."""
    if handle.stack is None:
        return take_state(state, idx)
    return (state[0][:, :, idx], state[1][:, :, idx])


# ---------------------------------------------------------------------------- requests
@dataclass(eq=False)
class StepRequest:
    """One step of ``handle``'s model: ``inputs`` ``B x D`` -> (``B x 3``, new state)."""

    handle: StepHandle
    inputs: np.ndarray
    state: State


@dataclass(eq=False)
class SequenceRequest:
    """``T`` teacher-forced steps: ``inputs`` ``B x T x D`` -> the state after them."""

    handle: StepHandle
    inputs: np.ndarray
    state: State


@dataclass(eq=False)
class FeaturesRequest:
    """Surroundings of ``N`` poses (``encoder(x, y, heading_rad, floor)``) -> ``N x F``."""

    encoder: FeaturesFn
    x: np.ndarray
    y: np.ndarray
    heading_rad: np.ndarray
    floor: np.ndarray


@dataclass(eq=False)
class MoveRequest:
    """One step of ``handle``'s model from poses ``(x, y, heading_rad, beta)`` (``B``
    each), the poses integrated from it and, with ``features_fn``, the surroundings
    there on ``floor``: a :class:`Moved`. (A step and the features after it in one
    round.)"""

    handle: StepHandle
    inputs: np.ndarray
    state: State
    x: np.ndarray
    y: np.ndarray
    heading_rad: np.ndarray
    beta: np.ndarray
    floor: np.ndarray
    features_fn: FeaturesFn | None


@dataclass
class Moved:
    """The result of a :class:`MoveRequest`."""

    out: np.ndarray
    state: State
    x: np.ndarray
    y: np.ndarray
    heading_rad: np.ndarray
    beta: np.ndarray
    features: np.ndarray | None


Request = StepRequest | SequenceRequest | FeaturesRequest | MoveRequest
Steps = Generator[Request, Any, T]
"""A computation that yields requests and returns a ``T``."""


class DeadlineExceeded(Exception):
    """Thrown into a computation (``gen.throw``) by a driver whose answer is due: the
    computation gives at once the answer it can give without further requests (a PING
    agent: NavCog's choice of the moment, :meth:`~pingnav.agent.PINGAgent.act_steps`)."""


def drive(gen: Steps[T]) -> T:
    """Run ``gen`` alone, serving each request as it comes."""
    try:
        req = next(gen)
        while True:
            req = gen.send(execute([req])[0])
    except StopIteration as stop:
        value: T = stop.value
        return value


def execute(requests: list[Request]) -> list[Any]:
    """The results of ``requests``, in order, compatible ones served in one call."""
    out: list[Any] = [None] * len(requests)
    groups: dict[tuple[object, ...], list[int]] = {}
    for i, r in enumerate(requests):
        if isinstance(r, FeaturesRequest):
            key: tuple[object, ...] = ("features", id(r.encoder))
        else:
            key = (type(r).__name__, *r.handle.group)
            if isinstance(r, SequenceRequest):
                key = (*key, r.inputs.shape[1])
        groups.setdefault(key, []).append(i)
    for idx in groups.values():
        same: list[Any] = [requests[i] for i in idx]
        res: list[Any]
        if isinstance(same[0], FeaturesRequest):
            res = _features(same)
        elif isinstance(same[0], StepRequest):
            res = _steps(same)
        elif isinstance(same[0], MoveRequest):
            res = _moves(same)
        else:
            res = _sequences(same)
        for i, value in zip(idx, res, strict=True):
            out[i] = value
    return out


def _moves(reqs: list[MoveRequest]) -> list[Moved]:
    stepped = _steps([StepRequest(r.handle, r.inputs, r.state) for r in reqs])
    moved = []
    for r, (out, st) in zip(reqs, stepped, strict=True):
        x, y, a, beta = integrate_step(r.handle.model, out, r.x, r.y, r.heading_rad, r.beta)
        moved.append(Moved(out, st, x, y, a, beta, None))
    want: dict[int, list[int]] = {}
    for i, r in enumerate(reqs):
        if r.features_fn is not None:
            want.setdefault(id(r.features_fn), []).append(i)
    for idx in want.values():
        asks = []
        for i in idx:
            fn = reqs[i].features_fn
            assert fn is not None
            m = moved[i]
            asks.append(FeaturesRequest(fn, m.x, m.y, m.heading_rad, reqs[i].floor))
        for i, f in zip(idx, _features(asks), strict=True):
            moved[i].features = f
    return moved


def _features(reqs: list[FeaturesRequest]) -> list[np.ndarray]:
    if len(reqs) == 1:
        r = reqs[0]
        return [r.encoder(r.x, r.y, r.heading_rad, r.floor)]
    sizes = [len(r.x) for r in reqs]
    cat = [np.concatenate([getattr(r, k) for r in reqs]) for k in ("x", "y", "heading_rad")]
    fl = np.concatenate([np.broadcast_to(r.floor, len(r.x)) for r in reqs])
    f = reqs[0].encoder(cat[0], cat[1], cat[2], fl)
    return list(np.split(f, np.cumsum(sizes)[:-1]))


def _split_rows(arrays: State, sizes: list[int]) -> list[State]:
    cuts = np.cumsum(sizes)[:-1]
    parts = [np.split(a, cuts) for a in arrays]
    return [tuple(p[k] for p in parts) for k in range(len(sizes))]


def _steps(reqs: list[StepRequest]) -> list[tuple[np.ndarray, State]]:
    sizes = [len(r.inputs) for r in reqs]
    h0 = reqs[0].handle
    if h0.stack is not None:
        return _experts_steps(reqs)
    if len(reqs) == 1:
        y, st = h0.model.step(reqs[0].inputs, reqs[0].state)
        return [(y, st)]
    x = np.concatenate([r.inputs for r in reqs])
    st = tuple(np.concatenate(a) for a in zip(*(r.state for r in reqs), strict=True))
    y, st2 = h0.model.step(x, st)
    ys = np.split(y, np.cumsum(sizes)[:-1])
    return list(zip(ys, _split_rows(st2, sizes), strict=True))


def _sequences(reqs: list[SequenceRequest]) -> list[State]:
    h0 = reqs[0].handle
    if h0.stack is None:
        if len(reqs) == 1:
            return [h0.model.warmup(reqs[0].inputs, reqs[0].state)]
        x = np.concatenate([r.inputs for r in reqs])
        st = tuple(np.concatenate(a) for a in zip(*(r.state for r in reqs), strict=True))
        return _split_rows(h0.model.warmup(x, st), [len(r.inputs) for r in reqs])
    states = [r.state for r in reqs]
    for t in range(reqs[0].inputs.shape[1]):
        step = [
            StepRequest(r.handle, np.ascontiguousarray(r.inputs[:, t]), s)
            for r, s in zip(reqs, states, strict=True)
        ]
        states = [st for _, st in _experts_steps(step)]
    return states


def _experts_steps(reqs: list[StepRequest]) -> list[tuple[np.ndarray, State]]:
    """One step of K weighted-experts schemes over the same experts (module docstring):
    feature-major (features x rows) as ``Experts._step_stacked``, the shared experts'
    gates of all rows in one product, each scheme's own member and output apart. When
    the schemes leave most members out (``active``, :data:`SPARSE_SHARE`), each member is
    stepped over the rows of the schemes that keep it only (:func:`_sparse_gates`; a
    left-out member's state is then zero); else every member is stepped and a left-out
    one's output weights are zero."""
    s0 = reqs[0].handle.stack
    assert s0 is not None
    m, own, hh = s0.m, s0.own, s0.hidden
    n = m + own
    sizes = [len(r.inputs) for r in reqs]
    total = sum(sizes)
    d = reqs[0].inputs.shape[1]
    x1 = np.empty((d + 1, total), dtype=np.float32)  # [x^T; 1]: the bias is a column
    lo = 0
    for r, b in zip(reqs, sizes, strict=True):
        x1[:d, lo : lo + b] = r.inputs.T
        lo += b
    x1[d] = 1.0
    if len(reqs) == 1:
        h0, c0 = reqs[0].state
    else:
        h0 = np.concatenate([r.state[0] for r in reqs], axis=2)
        c0 = np.concatenate([r.state[1] for r in reqs], axis=2)
    sparse = _sparse_pays(reqs, sizes)
    alloc = np.zeros if sparse else np.empty
    h_new = alloc((n, hh, total), dtype=np.float32)
    c_new = alloc((n, hh, total), dtype=np.float32)
    y_all = np.empty((total, STEP_SIZE), dtype=np.float64)
    with torch.inference_mode():
        tx = torch.from_numpy(x1)
        th = torch.from_numpy(np.ascontiguousarray(h0))
        tc = torch.from_numpy(np.ascontiguousarray(c0))
        if sparse:
            _sparse_gates(reqs, sizes, tx, th, tc, torch.from_numpy(h_new), torch.from_numpy(c_new))
        else:
            g = torch.empty((n, 4 * hh, total))
            if m:
                torch.mm(s0.w_in_sh, tx, out=g[:m].view(m * 4 * hh, total))
                g[:m].baddbmm_(s0.w_hh_sh, th[:m])
            if own:
                lo = 0
                for r, b in zip(reqs, sizes, strict=True):
                    s = r.handle.stack
                    assert s is not None
                    part = torch.mm(s.w_in_own, tx[:, lo : lo + b])
                    part.addmm_(s.w_hh_own, th[m, :, lo : lo + b])
                    g[m, :, lo : lo + b] = part
                    lo += b
            g4 = g.view(n, 4, hh, total)
            lstm_cell(g4, tc, torch.from_numpy(h_new), torch.from_numpy(c_new))
        flat = torch.from_numpy(h_new).view(n * hh, total)
        lo = 0
        for r, b in zip(reqs, sizes, strict=True):
            s = r.handle.stack
            assert s is not None
            y = torch.addmm(s.b_out, s.w_out, flat[:, lo : lo + b])  # 3 x b, normalized
            y_all[lo : lo + b] = y.numpy().T * s.out_std + s.out_mean
            lo += b
    out: list[tuple[np.ndarray, State]] = []
    lo = 0
    for b in sizes:
        out.append((y_all[lo : lo + b], (h_new[:, :, lo : lo + b], c_new[:, :, lo : lo + b])))
        lo += b
    return out


SPARSE_SHARE = 0.6
"""Members are stepped over the rows of the schemes that keep them only when that is at
most this share of every member over every row; else every member is stepped and a
left-out one only has zero output weights (the gathers of the sparse step cost more
than the products they save when few members are left out: measured along the
evaluation's walks, where the adapted combiners keep 9 of 10 members at tolerance 0.05)."""


def _sparse_pays(reqs: list[StepRequest], sizes: list[int]) -> bool:
    """Whether :func:`_sparse_gates` serves ``reqs`` (see :data:`SPARSE_SHARE`)."""
    stacks = [r.handle.stack for r in reqs]
    if all(s is None or s.active is None for s in stacks):
        return False
    s0 = stacks[0]
    assert s0 is not None
    n = s0.m + s0.own
    kept = sum(
        b * (n if s is None or s.active is None else int(s.active.sum()))
        for s, b in zip(stacks, sizes, strict=True)
    )
    return kept <= SPARSE_SHARE * n * sum(sizes)


def _sparse_gates(
    reqs: list[StepRequest],
    sizes: list[int],
    tx: torch.Tensor,
    th: torch.Tensor,
    tc: torch.Tensor,
    h_new: torch.Tensor,
    c_new: torch.Tensor,
) -> None:
    """The step of :func:`_experts_steps` when members are left out: every member over
    the columns (rows of the batch) of the schemes that keep it, the gates of all of them
    side by side in one cell step, the new states scattered back (the others stay
    zero)."""
    s0 = reqs[0].handle.stack
    assert s0 is not None
    m, own, hh = s0.m, s0.own, s0.hidden
    d1 = tx.shape[0]
    w_in_sh = s0.w_in_sh.view(m, 4 * hh, d1)
    bounds = np.cumsum([0, *sizes])
    n = m + own
    keep = np.ones((len(reqs), n), dtype=bool)  # per scheme, the members it keeps
    for k, r in enumerate(reqs):
        a = r.handle.stack.active  # type: ignore[union-attr]
        if a is not None:
            keep[k] = a
    owner = np.repeat(np.arange(len(reqs)), sizes)  # per column, its scheme
    parts: list[tuple[int, Any]] = []  # (member, columns: a slice or an index tensor)
    gates: list[torch.Tensor] = []
    for j in range(m):
        on = np.flatnonzero(keep[:, j])
        if not len(on):
            continue
        if len(on) == len(reqs):
            cols: Any = slice(None)
        elif on[-1] - on[0] + 1 == len(on):  # neighbours: one run of columns
            cols = slice(int(bounds[on[0]]), int(bounds[on[-1] + 1]))
        else:
            cols = torch.from_numpy(np.flatnonzero(keep[owner, j]))
        g = torch.mm(w_in_sh[j], tx[:, cols])
        g.addmm_(s0.w_hh_sh[j], th[j][:, cols])
        parts.append((j, cols))
        gates.append(g)
    if own:
        for k, r in enumerate(reqs):
            if not keep[k, m]:
                continue
            s = r.handle.stack
            assert s is not None
            cols = slice(int(bounds[k]), int(bounds[k + 1]))
            g = torch.mm(s.w_in_own, tx[:, cols])
            g.addmm_(s.w_hh_own, th[m][:, cols])
            parts.append((m, cols))
            gates.append(g)
    if not gates:
        return
    widths = [g.shape[1] for g in gates]
    g4 = torch.cat([g.view(4, hh, -1) for g in gates], dim=2)
    c0 = torch.cat([tc[j][:, cols] for j, cols in parts], dim=1)
    h = torch.empty((hh, g4.shape[2]))
    c = torch.empty((hh, g4.shape[2]))
    lstm_cell(g4, c0, h, c)
    lo = 0
    for (j, cols), w in zip(parts, widths, strict=True):
        h_new[j][:, cols] = h[:, lo : lo + w]
        c_new[j][:, cols] = c[:, lo : lo + w]
        lo += w


# ---------------------------------------------------------------------------- rollouts
@dataclass
class TreeRollout:
    """Predicted poses of ``C`` candidate sequences (``C x (L+1) x 3``, the cursor's
    pose first) and how many model rows were stepped (``rows``, against ``C x L``)."""

    pose: np.ndarray
    rows: int
    seconds: dict[str, float] = field(default_factory=dict)


def warm_start_steps(
    handle: StepHandle, h: History, features_fn: FeaturesFn | None
) -> Steps[Cursor]:
    """:func:`~pingnav.dynamics.rollout.warm_start` as requests: the cursor to roll out
    from after the model ran teacher-forced over the history (state in the executor's
    layout)."""
    model = handle.model
    b, n = h.pose.shape[0], h.n_steps
    steps = checked_history_steps(model, h)
    nf = model.spec.n_features
    feats = h.features
    if feats is None:
        if nf:
            if features_fn is None:
                raise ModelError(f"model {model.name!r} uses surroundings; give a features_fn")
            f = yield FeaturesRequest(features_fn, *history_feature_poses(h))
            feats = np.asarray(f).reshape(b, n + 1, nf)
        else:
            feats = np.zeros((b, n + 1, 0), dtype=np.float32)
    state = initial_state(handle, b)
    inputs, beta = warm_inputs(model, h, steps, feats)
    if n > 1:
        state = yield SequenceRequest(handle, inputs, state)
    return Cursor(state, steps[:, -1], h.pose[:, -1].copy(), beta, h.floor, feats[:, -1])


def step_once(
    handle: StepHandle,
    cur: Cursor,
    action: np.ndarray,
    features_fn: FeaturesFn | None,
    *,
    features: bool = True,
) -> Steps[Cursor]:
    """One predicted step from ``cur`` under ``action`` (``B x 27``): the next cursor,
    with the surroundings recomputed there (unless ``features`` is False: the cursor
    then keeps the old ones, for a last step nothing continues from)."""
    model = handle.model
    inp = _step_inputs(cur.last_step, action, cur.features)
    p = cur.pose
    fn = features_fn if features and model.spec.n_features else None
    m = yield MoveRequest(
        handle, inp, cur.state, p[:, 0], p[:, 1], p[:, 2], cur.beta, cur.floor, fn
    )
    feats = cur.features if m.features is None else m.features
    return Cursor(
        m.state, m.out, np.stack([m.x, m.y, m.heading_rad], axis=1), m.beta, cur.floor, feats
    )


def rollout_tree(
    handle: StepHandle,
    cur: Cursor,
    seqs: np.ndarray,
    vocab: np.ndarray,
    features_fn: FeaturesFn | None,
) -> Steps[TreeRollout]:
    """Roll out the ``C x L`` vocabulary-index sequences ``seqs`` from ``cur`` (batch of
    one) over their shared prefixes; the same poses as rolling each out on its own (up
    to the rounding of batched products)."""
    model = handle.model
    c, length = seqs.shape
    v = len(vocab)
    recompute = features_fn is not None and model.spec.n_features > 0
    pose = np.empty((c, length + 1, 3))
    pose[:, 0] = cur.pose[0]
    node = np.zeros(c, dtype=np.int64)
    st, prev, feat = cur.state, cur.last_step, cur.features
    x, y, a, beta = cur.pose[:, 0], cur.pose[:, 1], cur.pose[:, 2], cur.beta
    floor = np.asarray(cur.floor)[:1]
    rows = 0
    for j in range(length):
        key = node * v + seqs[:, j]
        uniq, inv = np.unique(key, return_inverse=True)
        parent, act = uniq // v, uniq % v
        held = j == 0 or not recompute  # the cursor's own surroundings (one row)
        inp = _step_inputs(prev[parent], vocab[act], feat[0 * parent if held else parent])
        fn = features_fn if recompute and j < length - 1 else None
        m = yield MoveRequest(
            handle,
            inp,
            gather_state(handle, st, parent),
            x[parent],
            y[parent],
            a[parent],
            beta[parent],
            np.repeat(floor, len(parent)),
            fn,
        )
        st, prev, x, y, a, beta = m.state, m.out, m.x, m.y, m.heading_rad, m.beta
        if m.features is not None:
            feat = m.features
        pose[:, j + 1, 0], pose[:, j + 1, 1], pose[:, j + 1, 2] = x[inv], y[inv], a[inv]
        node = inv
        rows += len(uniq)
    return TreeRollout(pose, rows)
