"""Training the weighted experts' members: one expert per earlier user (or cluster of
users) and the person-agnostic member; the combiner's Bayesian update.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pingnav.dynamics.lstm import LSTMConfig, LSTMModel, LSTMReparam, _sequences
from pingnav.dynamics.spec import ModelError
from pingnav.dynamics.transitions import TransitionSet
from pingnav.personalization.base import AGNOSTIC, SchemeConfig


def user_signature(data: TransitionSet) -> np.ndarray:
    """A user's motion in a few numbers (for clustering users into experts): mean and SD
    of speed, of |beta_dot| and of |alpha_dot|, and the share of near-still steps."""
    r = np.concatenate([s.reparam for s in data]) if data.segments else np.zeros((1, 3))
    return np.array(
        [
            r[:, 0].mean(),
            r[:, 0].std(),
            np.abs(r[:, 1]).mean(),
            np.abs(r[:, 2]).mean(),
            np.abs(r[:, 2]).std(),
            (r[:, 0] < 0.2).mean(),
        ]
    )


def cluster_users(data: TransitionSet, k: int, *, seed: int = 0) -> list[list[str]]:
    """Users grouped into ``k`` clusters (k-means on standardized :func:`user_signature`);
    every user on its own when there are ``k`` users or fewer."""
    users = data.users
    if len(users) <= k:
        return [[u] for u in users]
    from scipy.cluster.vq import kmeans2

    sig = np.stack([user_signature(data.of_users([u])) for u in users])
    sig = (sig - sig.mean(0)) / np.where(sig.std(0) > 1e-9, sig.std(0), 1.0)
    _, lab = kmeans2(sig, k, minit="++", seed=np.random.default_rng(seed))
    groups = [[u for u, g in zip(users, lab, strict=True) if g == c] for c in range(k)]
    return [g for g in groups if g]


def train_expert(
    data: TransitionSet, config: SchemeConfig, seed: int, base: LSTMModel | None = None
) -> LSTMModel:
    """One person-specific expert (1 x 50 LSTM on the reparameterized state): trained from
    a random start, or (``base``, the person-agnostic member) ``base`` fine-tuned on
    ``data`` (``config.expert_warm_updates`` x ``config.expert_warm_lr``, but never more
    updates than ``config.expert_updates``, which trained ``base``; ``base``'s units
    kept)."""
    if base is not None:
        m = copy.deepcopy(base)
        xs, ys = _sequences(data, m.space)
        if not xs:
            raise ModelError(f"{m.name}: no segment with two steps or more to learn from")
        n = min(config.expert_warm_updates, config.expert_updates)
        m.train_on(xs, ys, n, lr=config.expert_warm_lr, seed=seed)
        return m
    m = LSTMReparam(
        data.spec,
        "reparam",
        LSTMConfig(
            n_updates=config.expert_updates,
            seed=seed,
            rollout_weight=config.member_rollout_weight,
        ),
    )
    m.fit(data)
    return m


@dataclass(frozen=True)
class Member:
    """One frozen member of the weighted experts to train: its name, the earlier users it
    is trained on and its seed (the person-agnostic member: all of them, ``agnostic``)."""

    name: str
    users: tuple[str, ...]
    seed: int
    agnostic: bool = False


def expert_plan(prior: TransitionSet, config: SchemeConfig) -> list[Member]:
    """The members :func:`train_experts` trains on ``prior``, in order: one per earlier
    user, or per cluster beyond ``max_experts`` (seeds ``config.seed + 1 + i``); then,
    with ``config.agnostic_member``, the person-agnostic one (:data:`AGNOSTIC`, seed
    ``config.seed``). Experiments that train the members in parallel use it too."""
    groups = cluster_users(prior, config.max_experts, seed=config.seed)
    plan = [Member("+".join(g), tuple(g), config.seed + 1 + i) for i, g in enumerate(groups)]
    if config.agnostic_member:
        plan.append(Member(AGNOSTIC, tuple(prior.users), config.seed, agnostic=True))
    return plan


def train_member(
    prior: TransitionSet, config: SchemeConfig, member: Member, agnostic: LSTMModel | None = None
) -> LSTMModel:
    """The trained model of one member of :func:`expert_plan`; with
    ``config.expert_init="agnostic"``, a person-specific one needs ``agnostic``, the
    trained person-agnostic member (:func:`train_agnostic`), to start from."""
    if member.agnostic:
        return train_agnostic(prior, config)
    if config.expert_init == "agnostic" and agnostic is None:
        raise ModelError(
            f"expert {member.name!r} starts from the person-agnostic member: none given"
        )
    base = agnostic if config.expert_init == "agnostic" else None
    return train_expert(prior.of_users(list(member.users)), config, member.seed, base)


def train_experts(
    prior: TransitionSet,
    config: SchemeConfig,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[LSTMModel], list[str]]:
    """Experts for the earlier users (:func:`expert_plan`), trained one after the other:
    the models and their names."""
    plan = expert_plan(prior, config)
    agnostic = train_agnostic(prior, config) if config.expert_init == "agnostic" else None
    experts = []
    for i, member in enumerate(plan):
        if member.agnostic and agnostic is not None:
            experts.append(agnostic)
        else:
            experts.append(train_member(prior, config, member, agnostic))
        if progress is not None:
            progress(i + 1, len(plan))
    return experts, [m.name for m in plan]


def train_agnostic(prior: TransitionSet, config: SchemeConfig) -> LSTMModel:
    """The person-agnostic member of the weighted experts: an expert's LSTM (1 x 50)
    trained on all earlier users' data at once."""
    return train_expert(prior, config, config.seed)


def bayes_linear_update(
    w: np.ndarray, precision: np.ndarray, phi: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One step of Bayesian linear regression with a Gaussian prior: the prior mean ``w``
    (``O x F``, one row per output) and precision ``F x F`` (shared by the outputs), and
    observations ``phi`` (``N x F``) with targets ``y`` (``N x O``), give the posterior
    mean ``(P + phi^T phi)^-1 (P w^T + phi^T y)`` and precision ``P + phi^T phi``."""
    p2 = precision + phi.T @ phi
    w2 = np.linalg.solve(p2, precision @ w.T + phi.T @ y).T
    return w2, p2
