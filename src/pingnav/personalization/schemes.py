"""Personalization schemes: adapting a dynamics model to a new user (paper Sec. 3.2, Alg. 2).

Every scheme predicts the reparameterized state ``[rho, beta_dot, alpha_dot]`` through the
ordinary step interface (:class:`~pingnav.dynamics.base.DynamicsModel`), so a planner can
roll any of them out. Each starts from what was learned on earlier users
(:meth:`Scheme.pretrain`) and takes :meth:`Scheme.update` with each new batch of the new
user's transitions (the paper: 30 s of walking; the batch is then discarded).

- ``scratch``: a person-specific LSTM (1 x 50) trained from nothing on the new user's data.
- ``finetune``: a person-agnostic LSTM (2 x 100) pretrained on all earlier users, then
  fine-tuned, all weights.
- ``finetune_mh``: the same trunk pretrained with one output head per earlier user; a new
  head (initialised as the mean of the earlier heads) and the trunk are fine-tuned.
- ``experts``: the paper's weighted experts: M frozen person-specific LSTMs (one per earlier
  user, or per cluster of users when there are more than ``max_experts``), by default one
  more frozen member trained on all earlier users (person-agnostic, :data:`AGNOSTIC`), a
  new-user LSTM from scratch and a fully connected combiner ``theta_W`` over their
  outputs. By default each person-specific expert is the person-agnostic member
  fine-tuned on its users (``expert_init="agnostic"``), and the combiner is a convex mix
  of the members that weighs each by the position errors of its free runs on the
  batches seen so far, scored before it learns from each (``combiner_rule="rollout"``:
  ``softmax(log prior - errors / (2 rollout_sigma_m^2))``, most of the prior on the
  person-agnostic member); the new-user model learns its own MSE by SGD.
  Also kept: ``combiner_rule="bayes"`` (the posterior mean of a Bayesian linear
  regression of the targets on the members' outputs, from a start on the person-agnostic
  member) and the paper's rule, :data:`PAPER_RULE` (``combiner_rule="sgd"``: SGD on the
  MSE plus ``lambda / 2 ||theta_l||^2`` over ``theta_l = [theta_W, theta_{M+1}]``, from
  the mean of experts trained from scratch). Why: docs/personalization.md.
- ``experts_ns``: the same without the new-user model.

Units: all schemes standardize inputs and outputs with the earlier users' pooled mean and
SD (a choice of units, the same for every scheme). An update runs ``adapt_iters`` SGD
iterations (with momentum, state kept across updates) over the batch's sequences, each run
from a zero recurrent state.

Robustness: an update whose loss or gradient is not finite, or that leaves the batch loss
more than ``explode_factor`` times higher than before it, is rejected: the weights and
optimizer state from before the update are restored and the event is logged
(:attr:`Scheme.events`). With ``holdout_frac``, the batch's last steps are held back and
an update that raises their loss is undone the same way.
"""

from __future__ import annotations

from dataclasses import asdict

from pingnav.dynamics.spec import FeatureSpec, ModelError
from pingnav.personalization.base import (
    AGNOSTIC,
    COMBINER_RULES,
    COMBINER_STARTS,
    PAPER_RULE,
    SCHEME_NAMES,
    Batch,
    Scheme,
    SchemeConfig,
    UpdateReport,
    hold_out,
    segment_batch,
)
from pingnav.personalization.experts import Experts, ExpertsNS
from pingnav.personalization.nets import FineTune, FineTuneMH, MultiHeadNet, Scratch
from pingnav.personalization.training import (
    Member,
    bayes_linear_update,
    cluster_users,
    expert_plan,
    train_agnostic,
    train_expert,
    train_experts,
    train_member,
    user_signature,
)

__all__ = [
    "AGNOSTIC",
    "COMBINER_RULES",
    "COMBINER_STARTS",
    "PAPER_RULE",
    "SCHEMES",
    "SCHEME_NAMES",
    "Batch",
    "Experts",
    "ExpertsNS",
    "FineTune",
    "FineTuneMH",
    "Member",
    "MultiHeadNet",
    "Scheme",
    "SchemeConfig",
    "Scratch",
    "UpdateReport",
    "bayes_linear_update",
    "cluster_users",
    "expert_plan",
    "hold_out",
    "make_scheme",
    "segment_batch",
    "train_agnostic",
    "train_expert",
    "train_experts",
    "train_member",
    "user_signature",
]


SCHEMES: dict[str, type[Scheme]] = {
    c.name: c for c in (Scratch, FineTune, FineTuneMH, Experts, ExpertsNS)
}


def make_scheme(name: str, spec: FeatureSpec, config: SchemeConfig | None = None) -> Scheme:
    """A new scheme by name (:data:`SCHEME_NAMES`)."""
    cls = SCHEMES.get(name)
    if cls is None:
        raise ModelError(f"unknown scheme {name!r}; known: {', '.join(SCHEME_NAMES)}")
    return cls.create(spec, **asdict(config or SchemeConfig()))  # type: ignore[attr-defined]
