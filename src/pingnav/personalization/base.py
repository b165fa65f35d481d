"""The personalization schemes' config and their common base class (:class:`Scheme`).

See :mod:`pingnav.personalization.schemes` for the schemes and docs/personalization.md
for why they are as they are.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from pingnav.dynamics.base import DynamicsModel
from pingnav.dynamics.lstm import (
    LSTMConfig,
    LSTMModel,
    LSTMNet,
    LSTMReparam,
    _chunks,
    _mean_std,
    masked_mse,
)
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import Segment, TransitionSet, step_inputs

SCHEME_NAMES = ("scratch", "finetune", "finetune_mh", "experts", "experts_ns")
"""The personalization schemes, by the names used in options and outputs."""

COMBINER_RULES = ("sgd", "bayes", "rollout")
"""How an update of the weighted experts changes the combiner (``SchemeConfig``)."""
COMBINER_STARTS = ("mean", "agnostic")
"""Where the weighted experts' combiner starts (``SchemeConfig``)."""
AGNOSTIC = "all earlier users"
"""The name of the person-agnostic member of the weighted experts."""

Batch = list[tuple[np.ndarray, np.ndarray]]
"""Sequences of one update: (inputs ``T x D``, targets ``T x 3``) each, teacher-forced."""


@dataclass(frozen=True)
class SchemeConfig:
    """Sizes, pretraining and adaptation of a personalization scheme."""

    pretrain_updates: int = 1500
    """SGD updates when pretraining a model on earlier users' data."""
    expert_updates: int = 1500
    """SGD updates when training one person-specific expert."""
    max_experts: int = 8
    """Experts at most; with more earlier users, users are clustered into this many."""
    adapt_iters: int = 2
    """SGD iterations per update on the new batch (chosen on validation data without any
    test route: see docs/personalization.md)."""
    adapt_lr: float = 0.003
    """Learning rate of the adaptation updates (chosen with ``adapt_iters``)."""
    momentum: float = 0.9
    """SGD momentum (pretraining and adaptation)."""
    l2: float = 1e-4
    """lambda: the L2 penalty on the adapted parameters."""
    clip_norm: float = 1.0
    """Gradient norm clip."""
    explode_factor: float = 10.0
    """An update that multiplies the batch loss by more than this is rejected."""
    holdout_frac: float = 0.0
    """Share of each batch's steps (its last ones, in walking order) held back from the
    update to check it: an update that raises the one-step loss on them is undone
    (0: no check)."""
    finetune_iters: int | None = 1
    """SGD iterations per update of ``finetune`` and ``finetune_mh`` (None:
    ``adapt_iters``); tuned on validation walks as carefully as the experts' rule
    (docs/personalization.md: 1 x 0.0003; the paper's rate drifts on real walkers)."""
    finetune_lr: float | None = 0.0003
    """Learning rate of ``finetune`` and ``finetune_mh`` (None: ``adapt_lr``)."""
    combiner_rule: str = "rollout"
    """How an update changes the experts' combiner: ``sgd`` (the paper's Alg. 2: SGD on
    the MSE with the new-user model), ``bayes`` (the posterior mean of a Bayesian
    linear regression of the targets on the members' outputs, with a Gaussian prior at
    the combiner's start: a closed form, the new-user model then learns its own MSE) or
    ``rollout`` (each member, the new-user model too, weighed by the position errors of
    its free runs over the batches so far, scored before it learns from each batch: a
    convex mix, ``softmax(log prior - errors / (2 rollout_sigma_m^2))``; the new-user
    model learns its own MSE). ``rollout`` starts on the prior mix, not on
    ``combiner_start``."""
    rollout_sigma_m: float = 4.0
    """``rollout``: the scale [m] of the members' free-run position errors in their
    weights, ``softmax(log prior - sum of mean squared errors / (2 sigma^2))``: the
    smaller, the faster the weights follow the errors."""
    rollout_prior: float = 0.8
    """``rollout``: the prior weight of the person-agnostic member (the other members
    share the rest equally; all equal without one)."""
    rollout_gate: float = 0.0
    """``rollout``: a member other than the person-agnostic one gets weight only once its
    free runs have beaten that member's at this confidence: a one-sided paired t-test,
    over the batches so far (each batch one pair: the two members' mean errors per
    window, both scored before the update that learns from the batch), of at least
    ``rollout_gate_batches`` batches; until then it has weight 0 and the mix is over the
    members that passed and the person-agnostic one (which alone has all the weight at
    the start). 0: no gate (every member is weighed from the start); without a
    person-agnostic member the gate has no reference and is off."""
    rollout_gate_batches: int = 3
    """``rollout_gate``: the fewest batches the gate's test is made on."""
    rollout_warm_s: float = 5.0
    """``rollout``: the teacher-forced warm-up of each free-run window [s]."""
    rollout_horizon_s: float = 20.0
    """``rollout``: the free run of each window [s] (windows start every second)."""
    expert_init: str = "agnostic"
    """How a person-specific expert is trained: ``scratch`` (the paper: from a random
    start on its users' data alone) or ``agnostic`` (the person-agnostic member
    fine-tuned on its users' data, ``expert_warm_updates`` x ``expert_warm_lr``)."""
    expert_warm_updates: int = 300
    """``expert_init="agnostic"``: SGD updates of an expert's fine-tuning (at most
    ``expert_updates``, which trained the member it starts from)."""
    expert_warm_lr: float = 0.01
    """``expert_init="agnostic"``: the learning rate of an expert's fine-tuning."""
    member_rollout_weight: float = 0.0
    """Weight of the free-run (multi-step) loss in the members' training
    (:attr:`pingnav.dynamics.lstm.LSTMConfig.rollout_weight`; experts fine-tuned from
    the person-agnostic member keep its weight); 0: the one-step loss only."""
    combiner_form: str = "full"
    """``bayes``: which weights of the combiner an update changes: ``full`` (every output
    from every member's 3 outputs, and a bias) or ``diagonal`` (each output from the same
    output of every member, and a bias; the other weights stay at their start) or
    ``speed`` (as ``diagonal``, for the speed ``rho`` only)."""
    prior_steps: float = 3000.0
    """``bayes``: the prior precision on the combiner, as a number of steps of evidence
    (in standardized units): the larger, the longer the start holds."""
    agnostic_member: bool = True
    """:func:`train_experts` also trains one person-agnostic member on all earlier users
    (named :data:`AGNOSTIC`)."""
    combiner_start: str = "agnostic"
    """Where the combiner starts: ``mean`` (of the person-specific experts) or
    ``agnostic`` (all weight on the person-agnostic member, the mean when there is none)."""
    seed: int = 0
    """Seed of initialization and pretraining."""

    def __post_init__(self) -> None:
        if self.combiner_rule not in COMBINER_RULES:
            raise ModelError(
                f"unknown combiner rule {self.combiner_rule!r}; known: {', '.join(COMBINER_RULES)}"
            )
        if self.combiner_start not in COMBINER_STARTS:
            raise ModelError(
                f"unknown combiner start {self.combiner_start!r}; known: "
                f"{', '.join(COMBINER_STARTS)}"
            )
        if self.combiner_form not in ("full", "diagonal", "speed"):
            raise ModelError(
                f"unknown combiner form {self.combiner_form!r}; known: full, diagonal, speed"
            )
        if not (0.0 <= self.holdout_frac < 1.0 and self.prior_steps > 0):
            raise ModelError("holdout_frac must be in [0, 1) and prior_steps positive")
        if self.expert_init not in ("scratch", "agnostic"):
            raise ModelError(f"unknown expert start {self.expert_init!r}; known: scratch, agnostic")
        if not (self.expert_warm_updates >= 1 and self.expert_warm_lr > 0):
            raise ModelError("expert_warm_updates must be at least 1 and expert_warm_lr positive")
        if not (math.isfinite(self.member_rollout_weight) and self.member_rollout_weight >= 0):
            raise ModelError(
                f"member_rollout_weight must be >= 0, not {self.member_rollout_weight}"
            )
        if not (
            self.rollout_sigma_m > 0
            and 0.0 < self.rollout_prior < 1.0
            and self.rollout_warm_s > 0
            and self.rollout_horizon_s > 0
        ):
            raise ModelError(
                "rollout_sigma_m, rollout_warm_s and rollout_horizon_s must be positive and "
                "rollout_prior in (0, 1)"
            )
        if not (0.0 <= self.rollout_gate < 1.0 and self.rollout_gate_batches >= 2):
            raise ModelError(
                f"rollout_gate must be in [0, 1) and rollout_gate_batches at least 2, not "
                f"{self.rollout_gate} and {self.rollout_gate_batches}"
            )


PAPER_RULE = SchemeConfig(
    combiner_rule="sgd",
    combiner_form="full",
    agnostic_member=False,
    combiner_start="mean",
    expert_init="scratch",
    finetune_iters=None,
    finetune_lr=None,
)
"""The paper's weighted experts (the defaults before issue 18): the experts' mean to start
with, SGD on the combiner and the new-user model, no person-agnostic member."""


@dataclass
class UpdateReport:
    """What one update did."""

    accepted: bool
    loss_before: float
    loss_after: float
    reason: str = ""
    seconds: float = 0.0


def segment_batch(segments: Sequence[Segment]) -> Batch:
    """The teacher-forced (inputs, targets) of segments in the reparameterized space."""
    return [
        (step_inputs(s, "reparam"), s.reparam[1:].astype(np.float32))
        for s in segments
        if s.n_steps >= 2
    ]


def hold_out(mask: torch.Tensor, frac: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(fit, held-back) masks ``C x T`` of a batch's step mask: the last ``frac`` of its
    steps in walking order (row by row) are held back, the rest fit; at least one step
    of each, or nothing held back when ``frac`` is 0 or the batch is too short."""
    n = int(mask.sum())
    k = round(frac * n)
    if frac <= 0 or n < 2:
        return mask, torch.zeros_like(mask)
    k = min(max(k, 1), n - 1)
    order = torch.cumsum(mask.flatten(), 0).view_as(mask)  # 1..n over the valid steps
    hold = (order > n - k) & (mask > 0)
    return mask * (~hold), mask * hold


class Scheme(DynamicsModel):
    """Base of the schemes: a torch module over ``B x T x D`` inputs, adapted by SGD."""

    scheme: ClassVar[str] = ""

    def __init__(self, spec: FeatureSpec, config: SchemeConfig) -> None:
        super().__init__(spec, "reparam")
        self.config = config
        self.in_mean = np.zeros(STEP_SIZE, dtype=np.float32)
        self.in_std = np.ones(STEP_SIZE, dtype=np.float32)
        self.out_mean = np.zeros(STEP_SIZE, dtype=np.float32)
        self.out_std = np.ones(STEP_SIZE, dtype=np.float32)
        self.n_updates = 0
        self.events: list[dict[str, Any]] = []
        self._opt: torch.optim.SGD | None = None

    # -------------------------------------------------------------- to be provided
    def pretrain(
        self, prior: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        """Learn what can be learned from earlier users (their transitions)."""
        raise NotImplementedError

    def trainable(self) -> list[nn.Parameter]:
        """The parameters an update changes."""
        raise NotImplementedError

    def forward_norm(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized predictions ``B x T x 3`` of normalized inputs, from a zero state."""
        raise NotImplementedError

    def penalty(self) -> torch.Tensor:
        """Regularization added to the update loss."""
        return torch.zeros(())

    # -------------------------------------------------------------- shared
    def fit(
        self, data: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        """Pretraining on ``data`` (so that a scheme can stand in for any model)."""
        return self.pretrain(data, progress=progress)

    def set_units(self, prior: TransitionSet) -> None:
        segs = [s for s in prior if s.n_steps >= 2]
        if not segs:
            raise ModelError(f"{self.name}: no earlier user's segment with two steps or more")
        self.spec.require(prior.spec, what=f"scheme {self.name!r}")
        x = np.concatenate([s.reparam[:-1] for s in segs])
        y = np.concatenate([s.reparam[1:] for s in segs])
        self.in_mean, self.in_std = _mean_std(x)
        self.out_mean, self.out_std = _mean_std(y)

    def norm_in(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32).copy()
        x[..., :STEP_SIZE] = (x[..., :STEP_SIZE] - self.in_mean) / self.in_std
        return x

    def norm_out(self, y: np.ndarray) -> np.ndarray:
        return ((np.asarray(y, dtype=np.float32) - self.out_mean) / self.out_std).astype(np.float32)

    def optimizer(self) -> torch.optim.SGD:
        """The adaptation optimizer, made on first use with the learning rate of
        :meth:`adapt_rule` (a later change of the config does not reach it)."""
        if self._opt is None:
            self._opt = torch.optim.SGD(
                self.trainable(), lr=self.adapt_rule()[1], momentum=self.config.momentum
            )
        return self._opt

    def _batch_tensors(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        n = max(len(x) for x, _ in batch)
        xs, ys = [x for x, _ in batch], [y for _, y in batch]
        cx, cy, cm = _chunks(xs, ys, n)
        return (
            torch.from_numpy(self.norm_in(cx)),
            torch.from_numpy(self.norm_out(cy)),
            torch.from_numpy(cm),
        )

    def _loss(self, tx: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> torch.Tensor:
        return masked_mse(self.forward_norm(tx), ty, tm)

    def adapt_rule(self) -> tuple[int, float]:
        """(SGD iterations, learning rate) of an update."""
        return self.config.adapt_iters, self.config.adapt_lr

    def _fit(self, tx: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> str:
        """Change the trainable parameters to fit the steps of mask ``tm``; the reason
        the update must be undone, or ''."""
        return self._sgd(self.trainable(), lambda: self._loss(tx, ty, tm) + self.penalty())

    def _sgd(self, params: list[nn.Parameter], loss_fn: Callable[[], torch.Tensor]) -> str:
        """:meth:`adapt_rule`'s SGD iterations on ``loss_fn`` over ``params``; the reason
        the update must be undone, or ''."""
        opt = self.optimizer()
        for _ in range(self.adapt_rule()[0]):
            loss = loss_fn()
            opt.zero_grad()
            loss.backward()
            gn = nn.utils.clip_grad_norm_(params, self.config.clip_norm)
            if not (math.isfinite(loss.item()) and math.isfinite(float(gn))):
                return "non-finite loss or gradient"
            opt.step()
        return ""

    def _saved(self) -> Any:
        """What :meth:`_restore` needs to undo an update."""
        return (
            [p.detach().clone() for p in self.trainable()],
            copy.deepcopy(self.optimizer().state_dict()),
        )

    def _restore(self, saved: Any) -> None:
        with torch.no_grad():
            for p, s in zip(self.trainable(), saved[0], strict=True):
                p.copy_(s)
        self.optimizer().load_state_dict(saved[1])

    def update(self, batch: Batch) -> UpdateReport:
        """Adapt to one batch of the new user's transitions (then discard it). With
        ``holdout_frac``, the batch's last steps are held back and the update is undone
        when their loss rises."""
        t0 = time.perf_counter()
        batch = [(x, y) for x, y in batch if len(x)]
        if not batch:
            return UpdateReport(False, math.nan, math.nan, "empty batch")
        tx, ty, tm = self._batch_tensors(batch)
        fit_m, hold_m = hold_out(tm, self.config.holdout_frac)
        saved = self._saved()
        with torch.no_grad():
            before = float(self._loss(tx, ty, fit_m))
            hold_before = float(self._loss(tx, ty, hold_m)) if hold_m.any() else math.nan
        reason = self._fit(tx, ty, fit_m)
        with torch.no_grad():
            after = float(self._loss(tx, ty, fit_m))
            hold_after = float(self._loss(tx, ty, hold_m)) if hold_m.any() else math.nan
        if not reason and not math.isfinite(after):
            reason = "non-finite loss after the update"
        if (
            not reason
            and math.isfinite(before)
            and after > self.config.explode_factor * max(before, 1e-6)
        ):
            reason = f"loss exploded ({before:.3g} -> {after:.3g})"
        if not reason and not all(bool(torch.isfinite(p).all()) for p in self.trainable()):
            reason = "non-finite weights"
        if not reason and hold_after > hold_before:
            reason = f"held-back loss rose ({hold_before:.4g} -> {hold_after:.4g})"
        if reason:
            self._restore(saved)
            event = "held back" if reason.startswith("held-back") else "rejected"
            self.events.append({"update": self.n_updates, "event": event, "reason": reason})
            return UpdateReport(False, before, before, reason, time.perf_counter() - t0)
        self.n_updates += 1
        return UpdateReport(True, before, after, "", time.perf_counter() - t0)

    def twin(self) -> Scheme:
        """A copy that an update can change apart from this scheme (in another thread,
        while this one goes on predicting): its own trainable modules, optimizer state,
        units and counters; what no update changes (:meth:`_frozen`, e.g. the experts)
        shared, caches (:attr:`_caches`) left behind."""
        memo: dict[int, Any] = {id(m): m for m in self._frozen()}
        for name in self._caches:
            value = getattr(self, name)
            if value is not None:
                memo[id(value)] = None
        return copy.deepcopy(self, memo)

    _caches: ClassVar[tuple[str, ...]] = ()
    """Attributes that hold caches, which a :meth:`twin` starts without (None)."""

    def _frozen(self) -> list[object]:
        """The parts no update changes, which a :meth:`twin` shares."""
        return []

    # -------------------------------------------------------------- (de)serialization
    def config_dict(self) -> dict[str, Any]:
        return {"scheme": asdict(self.config), **self.extra_config()}

    def extra_config(self) -> dict[str, Any]:
        return {}

    def modules(self) -> dict[str, nn.Module]:
        """Every torch module of the scheme, by name (saved and restored)."""
        raise NotImplementedError

    def arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for name, mod in self.modules().items():
            for k, v in mod.state_dict().items():
                out[f"{name}/{k}"] = v.detach().cpu().numpy().copy()
        out.update(
            in_mean=self.in_mean, in_std=self.in_std, out_mean=self.out_mean, out_std=self.out_std
        )
        out["counters"] = np.array([self.n_updates], dtype=np.int64)
        if self._opt is not None:
            for i, st in self._opt.state_dict()["state"].items():
                buf = st.get("momentum_buffer")
                if buf is not None:
                    out[f"opt/{i}"] = buf.detach().cpu().numpy().copy()
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        for name, mod in self.modules().items():
            sd = {
                k[len(name) + 1 :]: torch.from_numpy(np.array(v))
                for k, v in arrays.items()
                if k.startswith(f"{name}/")
            }
            try:
                mod.load_state_dict(sd)
            except RuntimeError as e:
                raise ValueError(str(e).splitlines()[0]) from None
        for k in ("in_mean", "in_std", "out_mean", "out_std"):
            setattr(self, k, np.asarray(arrays[k], dtype=np.float32))
        self.n_updates = int(arrays["counters"][0])
        bufs = {int(k[4:]): v for k, v in arrays.items() if k.startswith("opt/")}
        if bufs:
            opt = self.optimizer()
            osd: dict[str, Any] = dict(opt.state_dict())
            osd["state"] = {
                i: {"momentum_buffer": torch.from_numpy(np.array(v))} for i, v in bufs.items()
            }
            opt.load_state_dict(osd)


# ---------------------------------------------------------------------------- single nets


def _view(owner: Scheme, net: LSTMNet, layers: int, hidden: int) -> LSTMModel:
    """An :class:`LSTMModel` sharing ``net`` and ``owner``'s units (cached on the net)."""
    m: LSTMModel | None = getattr(net, "_pingnav_view", None)
    if m is None:
        m = LSTMReparam.__new__(LSTMReparam)
        DynamicsModel.__init__(m, owner.spec, "reparam")
        m.config = LSTMConfig(layers=layers, hidden=hidden)
        m.net = net
        m._cells = None
        object.__setattr__(net, "_pingnav_view", m)
    m.in_mean, m.in_std, m.out_mean, m.out_std = (
        owner.in_mean,
        owner.in_std,
        owner.out_mean,
        owner.out_std,
    )
    return m


def _scheme_config(d: dict[str, Any]) -> SchemeConfig:
    try:
        return replace(SchemeConfig(), **d)
    except TypeError as e:
        raise ModelError(f"not a scheme config: {e}") from None


def _sequences(data: TransitionSet) -> tuple[list[np.ndarray], list[np.ndarray]]:
    b = segment_batch(list(data))
    return [x for x, _ in b], [y for _, y in b]
