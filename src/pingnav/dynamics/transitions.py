"""Transition datasets: a pingnav dataset cut into steps a dynamics model learns from.

Every walk is resampled to the model's ``dt_s`` (:func:`pingnav.data.schema.resample`),
then cut into *segments*: runs of samples with a known pose on one floor (an elevator ride
or a gap ends a segment). A segment of ``T + 1`` poses holds ``T`` steps, each in both
output spaces (:mod:`pingnav.dynamics.spec`), the instruction given at each pose, and the
ego-centric surroundings at each pose where the dataset has a map.

Poses: ``pose="auto"`` takes the true poses where every walk has them (simulated cohorts,
camera-tracked pedestrians), else the estimated ones (dead reckoning, a localizer).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.data.schema import Dataset, resample
from pingnav.dynamics.spec import FeatureSpec, ModelError, SurroundingsEncoder
from pingnav.mdp.actions import (
    ENCODING_SIZE,
    INSTRUCTION_TYPES,
    SILENCE,
    TURN_TYPES,
    encode_batch,
)
from pingnav.mdp.reparam import reparameterize, wrap

MIN_SEGMENT_STEPS = 2
"""Segments with fewer steps are dropped (they teach nothing)."""


@dataclass
class Segment:
    """``T + 1`` poses of one walker on one floor, ``dt_s`` apart, and what came with them."""

    user_id: str
    walk_id: str
    route_id: str
    floor: int
    t_s: np.ndarray
    """``(T+1,)`` times [s] from the walk's start."""
    pose: np.ndarray
    """``(T+1) x 3``: x [m], y [m], heading [rad]."""
    reparam: np.ndarray
    """``T x 3`` steps ``[rho, beta_dot, alpha_dot]``."""
    velocity: np.ndarray
    """``T x 3`` steps ``[x_dot, y_dot, alpha_dot]``."""
    beta_in: np.ndarray
    """``(T+1,)`` the velocity direction carried into each pose [rad] (integration reference)."""
    actions: np.ndarray
    """``(T+1) x 27`` float32: the instruction given at each pose (silence where none)."""
    turn_onset: np.ndarray
    """``(T+1,)`` bool: a turn instruction is given at this pose."""
    features: np.ndarray
    """``(T+1) x F`` float32 surroundings at each pose (F = 0 without a map)."""

    @property
    def n_steps(self) -> int:
        return len(self.pose) - 1

    def steps(self, space: str) -> np.ndarray:
        return self.reparam if space == "reparam" else self.velocity


@dataclass
class TransitionSet:
    """Segments of a dataset with the feature spec they were built with."""

    spec: FeatureSpec
    segments: list[Segment]
    pose_source: str
    dataset_name: str = ""

    @property
    def users(self) -> list[str]:
        return sorted({s.user_id for s in self.segments})

    @property
    def n_steps(self) -> int:
        return sum(s.n_steps for s in self.segments)

    def of_users(self, users: Sequence[str]) -> TransitionSet:
        keep = set(users)
        return TransitionSet(
            self.spec,
            [s for s in self.segments if s.user_id in keep],
            self.pose_source,
            self.dataset_name,
        )

    def where(self, pred: Callable[[Segment], bool]) -> TransitionSet:
        """The segments for which ``pred(segment)`` is true."""
        return TransitionSet(
            self.spec,
            [s for s in self.segments if pred(s)],
            self.pose_source,
            self.dataset_name,
        )

    def __iter__(self) -> Iterator[Segment]:
        return iter(self.segments)


def resolve_pose_source(ds: Dataset, pose: str) -> str:
    if pose not in ("auto", "true", "est"):
        raise ModelError(f"pose must be 'auto', 'true' or 'est', not {pose!r}")
    if pose != "auto":
        return pose
    if ds.walks and all(w.samples["true_x"].notna().all() for w in ds.walks):
        return "true"
    return "est"


def build_transitions(
    ds: Dataset,
    spec: FeatureSpec,
    plan: FloorPlan | None = None,
    *,
    pose: str = "auto",
) -> TransitionSet:
    """The :class:`TransitionSet` of ``ds`` at ``spec.dt_s``.

    ``plan``: the dataset's map, needed unless ``spec.surroundings`` is ``none``.
    """
    which = resolve_pose_source(ds, pose)
    period = ds.sample_period_s
    if period is None or not math.isclose(period, spec.dt_s, rel_tol=1e-6):
        ds = resample(ds, spec.dt_s)
    enc = SurroundingsEncoder(plan, spec)
    segments: list[Segment] = []
    for w in ds.walks:
        cols = w.samples
        p = np.column_stack(
            [cols[f"{which}_{c}"].to_numpy(dtype=float) for c in ("x", "y", "heading", "floor")]
        )
        t = cols["t_s"].to_numpy(dtype=float)
        if len(t) < 2:
            continue
        known = ~np.isnan(p[:, :3]).any(axis=1)
        floor = p[:, 3]
        # cut where the pose is unknown, the floor changes or the step is not dt_s
        cut = np.zeros(len(t), dtype=bool)
        cut[1:] = (
            ~np.isclose(np.diff(t), spec.dt_s, rtol=1e-3)
            | (np.nan_to_num(floor[1:], nan=-9999) != np.nan_to_num(floor[:-1], nan=-9999))
            | ~known[1:]
            | ~known[:-1]
        )
        starts = np.nonzero(cut)[0]
        bounds = [0, *starts.tolist(), len(t)]
        inst = w.instruction_list() if len(w.instructions) else []
        on = np.array([o for o, _, _ in inst], dtype=float)
        for a, b in itertools.pairwise(bounds):
            if not known[a]:
                a += 1
            if b - a - 1 < MIN_SEGMENT_STEPS:
                continue
            seg = _segment(w, which, t[a:b], p[a:b], inst, on, spec, enc)
            segments.append(seg)
    return TransitionSet(spec, segments, which, ds.name)


def _segment(
    w: object,
    which: str,
    t: np.ndarray,
    p: np.ndarray,
    inst: list,
    on: np.ndarray,
    spec: FeatureSpec,
    enc: SurroundingsEncoder,
) -> Segment:
    from pingnav.data.schema import Walk

    assert isinstance(w, Walk)
    x, y, h = p[:, 0], p[:, 1], wrap(p[:, 2])
    fl = 0 if np.isnan(p[0, 3]) else int(p[0, 3])
    rep = reparameterize(x, y, h, spec.dt_s)
    vel = np.stack(
        [np.diff(x) / spec.dt_s, np.diff(y) / spec.dt_s, wrap(np.diff(h)) / spec.dt_s], axis=1
    )
    beta_in = h[0] + np.concatenate([[0.0], np.cumsum(rep[:, 1] * spec.dt_s)])
    chosen: list = [None] * len(t)
    turn = np.zeros(len(t), dtype=bool)
    if len(on):
        k = np.floor((on - t[0]) / spec.dt_s + 1e-9).astype(np.int64)
        for i in np.nonzero((k >= 0) & (k < len(t)))[0]:
            ki = int(k[i])
            if chosen[ki] is None:
                chosen[ki] = inst[i][2]
            if inst[i][2].type in TURN_TYPES:
                turn[ki] = True
    actions = encode_batch([c or SILENCE for c in chosen])
    assert actions.shape == (len(t), ENCODING_SIZE)
    feats = enc(x, y, h, fl)
    return Segment(
        user_id=w.user_id,
        walk_id=w.walk_id,
        route_id=w.route_id,
        floor=fl,
        t_s=t.copy(),
        pose=np.stack([x, y, h], axis=1),
        reparam=rep,
        velocity=vel,
        beta_in=wrap(beta_in),
        actions=actions,
        turn_onset=turn,
        features=feats,
    )


def step_inputs(seg: Segment, space: str) -> np.ndarray:
    """``(T-1) x D`` float32 teacher-forced inputs of a segment; targets ``steps[1:]``.

    Row ``j`` is the input at pose ``k = j + 1``: ``[step k-1, a_k, o_k]``; its target is
    step ``k``. (Pose 0 has no previous step, so step 0 is never a target.)
    """
    s = seg.steps(space)
    return np.concatenate([s[:-1], seg.actions[1:-1], seg.features[1:-1]], axis=1).astype(
        np.float32
    )


def slice_segment(seg: Segment, a: int, b: int) -> Segment:
    """Poses ``a .. b`` (inclusive) of a segment, with the steps between them."""
    if not 0 <= a < b <= seg.n_steps:
        raise ValueError(f"slice {a}..{b} is outside a segment of {seg.n_steps} steps")
    return Segment(
        seg.user_id,
        seg.walk_id,
        seg.route_id,
        seg.floor,
        seg.t_s[a : b + 1],
        seg.pose[a : b + 1],
        seg.reparam[a:b],
        seg.velocity[a:b],
        seg.beta_in[a : b + 1],
        seg.actions[a : b + 1],
        seg.turn_onset[a : b + 1],
        seg.features[a : b + 1],
    )


def make_segment(
    pose: np.ndarray,
    actions: np.ndarray,
    floor: int,
    spec: FeatureSpec,
    encoder: SurroundingsEncoder | None,
    *,
    user_id: str = "",
    walk_id: str = "",
    route_id: str = "",
    t0_s: float = 0.0,
) -> Segment:
    """A :class:`Segment` of ``(T+1) x 3`` poses (x, y, heading) ``spec.dt_s`` apart on one
    floor, with the ``(T+1) x 27`` instructions given at them (an agent's own log)."""
    p = np.asarray(pose, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or actions.shape != (len(p), ENCODING_SIZE):
        raise ModelError("a segment needs (T+1) x 3 poses, T >= 1, and (T+1) x 27 actions")
    x, y, h = p[:, 0], p[:, 1], wrap(p[:, 2])
    dt = spec.dt_s
    rep = reparameterize(x, y, h, dt)
    vel = np.stack([np.diff(x) / dt, np.diff(y) / dt, wrap(np.diff(h)) / dt], axis=1)
    beta_in = h[0] + np.concatenate([[0.0], np.cumsum(rep[:, 1] * dt)])
    feats = encoder(x, y, h, floor) if encoder is not None else np.zeros((len(p), 0), np.float32)
    nt = len(INSTRUCTION_TYPES)
    turn_index = [INSTRUCTION_TYPES.index(t) for t in TURN_TYPES]
    turn = np.isin(np.argmax(actions[:, :nt], axis=1), turn_index)
    return Segment(
        user_id,
        walk_id,
        route_id,
        int(floor),
        t0_s + dt * np.arange(len(p)),
        np.stack([x, y, h], axis=1),
        rep,
        vel,
        wrap(beta_in),
        np.asarray(actions, dtype=np.float32),
        turn,
        feats,
    )
