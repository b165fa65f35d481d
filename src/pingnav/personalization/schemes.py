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
  outputs. By default the combiner starts with all weight on the person-agnostic member
  and an update is closed-form: the posterior mean of a Bayesian linear regression of the
  targets on the members' outputs (``combiner_rule="bayes"``, ``combiner_form="full"``,
  a strong prior at the start, ``prior_steps``); the new-user model learns its own MSE by
  SGD.
  The paper's rule (``combiner_rule="sgd"``: SGD on the MSE plus
  ``lambda / 2 ||theta_l||^2`` over ``theta_l = [theta_W, theta_{M+1}]``, from the mean of
  the experts) is kept as an option. Why: docs/personalization.md.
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

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from pingnav.dynamics.base import DynamicsModel, State
from pingnav.dynamics.lstm import LSTMConfig, LSTMModel, LSTMNet, LSTMReparam, _chunks, _mean_std
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import Segment, TransitionSet, step_inputs

SCHEME_NAMES = ("scratch", "finetune", "finetune_mh", "experts", "experts_ns")
"""The personalization schemes, by the names used in options and outputs."""

COMBINER_RULES = ("sgd", "bayes")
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
    finetune_iters: int | None = None
    """SGD iterations per update of ``finetune`` and ``finetune_mh`` (None:
    ``adapt_iters``); tuned on validation walks as carefully as the experts' rule."""
    finetune_lr: float | None = None
    """Learning rate of ``finetune`` and ``finetune_mh`` (None: ``adapt_lr``)."""
    combiner_rule: str = "bayes"
    """How an update changes the experts' combiner: ``sgd`` (the paper's Alg. 2: SGD on
    the MSE with the new-user model) or ``bayes`` (the posterior mean of a Bayesian
    linear regression of the targets on the members' outputs, with a Gaussian prior at
    the combiner's start: a closed form, the new-user model then learns its own MSE)."""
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


PAPER_RULE = SchemeConfig(
    combiner_rule="sgd", combiner_form="full", agnostic_member=False, combiner_start="mean"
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


def _masked_mse(pred: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> torch.Tensor:
    """Mean squared error of ``pred`` against ``ty`` (``C x T x 3``) over mask ``tm``."""
    return (((pred - ty) ** 2).mean(-1) * tm).sum() / tm.sum().clamp_min(1.0)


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
        return _masked_mse(self.forward_norm(tx), ty, tm)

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
class _NetScheme(Scheme):
    """A scheme whose model is one LSTM net with a head (scratch, finetune)."""

    layers: ClassVar[int] = 1
    hidden: ClassVar[int] = 50

    def __init__(self, spec: FeatureSpec, config: SchemeConfig) -> None:
        super().__init__(spec, config)
        self.net = LSTMNet(spec.input_size, self.hidden, self.layers)
        self.net.init_from(torch.Generator().manual_seed(config.seed))
        self.net.eval()

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> _NetScheme:
        return cls(spec, _scheme_config(config))

    def trainable(self) -> list[nn.Parameter]:
        return list(self.net.parameters())

    def forward_norm(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)[0]

    def modules(self) -> dict[str, nn.Module]:
        return {"net": self.net}

    def _as_lstm_model(self) -> LSTMModel:
        """An :class:`LSTMModel` view sharing this scheme's net and units."""
        return _view(self, self.net, self.layers, self.hidden)

    def initial_state(self, batch: int) -> State:
        z = np.zeros((batch, self.layers, self.hidden), dtype=np.float32)
        return (z, z.copy())

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        return self._as_lstm_model().step(inputs, state)

    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        return self._as_lstm_model().predict_sequence(inputs, state)

    def warmup(self, inputs: np.ndarray, state: State | None = None) -> State:
        return self.predict_sequence(inputs, state)[1]

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        m = cls.create(spec, **config.get("scheme", {}))
        m.load_arrays(arrays)
        return m


class Scratch(_NetScheme):
    """A person-specific LSTM (1 x 50) learned from the new user's data only."""

    name = "scratch"

    def pretrain(
        self, prior: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        self.set_units(prior)  # units only: nothing of the earlier users' dynamics is learned
        return {"seconds": 0.0}


def _finetune_rule(config: SchemeConfig) -> tuple[int, float]:
    """(SGD iterations, learning rate) of the fine-tuning schemes."""
    return (
        config.adapt_iters if config.finetune_iters is None else config.finetune_iters,
        config.adapt_lr if config.finetune_lr is None else config.finetune_lr,
    )


class FineTune(_NetScheme):
    """A person-agnostic LSTM (2 x 100) pretrained on all earlier users, then fine-tuned."""

    name = "finetune"
    layers = 2
    hidden = 100

    def adapt_rule(self) -> tuple[int, float]:
        return _finetune_rule(self.config)

    def pretrain(
        self, prior: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        self.set_units(prior)
        m = self._as_lstm_model()
        m.config = replace(
            m.config,
            n_updates=self.config.pretrain_updates,
            momentum=self.config.momentum,
            seed=self.config.seed,
        )
        xs, ys = _sequences(prior)
        return m.train_on(xs, ys, self.config.pretrain_updates, progress=progress)


# ---------------------------------------------------------------------------- multi-head
class MultiHeadNet(nn.Module):
    """A shared LSTM trunk with one linear head per earlier user, plus the new user's."""

    def __init__(self, input_size: int, hidden: int, layers: int, n_heads: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(input_size, hidden, num_layers=layers, batch_first=True)
        self.heads = nn.ModuleList([nn.Linear(hidden, STEP_SIZE) for _ in range(n_heads)])
        self.new_head = nn.Linear(hidden, STEP_SIZE)


class FineTuneMH(Scheme):
    """Multi-head pretraining over a shared trunk; a new head and the trunk are adapted."""

    name = "finetune_mh"
    layers = 2
    hidden = 100

    def __init__(self, spec: FeatureSpec, config: SchemeConfig, n_heads: int = 1) -> None:
        super().__init__(spec, config)
        self._build(n_heads)

    def adapt_rule(self) -> tuple[int, float]:
        return _finetune_rule(self.config)

    def _build(self, n_heads: int) -> None:
        self.n_heads = n_heads
        self.net = MultiHeadNet(self.spec.input_size, self.hidden, self.layers, n_heads)
        gen = torch.Generator().manual_seed(self.config.seed)
        with torch.no_grad():
            for p in self.net.parameters():
                k = 1.0 / math.sqrt(self.hidden)
                p.uniform_(-k, k, generator=gen)
        self.net.eval()
        self._opt = None

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> FineTuneMH:
        n = int(config.pop("n_heads", 1))
        return cls(spec, _scheme_config(config), n)

    def extra_config(self) -> dict[str, Any]:
        return {"n_heads": self.n_heads}

    def pretrain(
        self, prior: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        t0 = time.perf_counter()
        self.set_units(prior)
        users = prior.users
        if len(users) != self.n_heads:
            self._build(len(users))
        cfg = LSTMConfig(tbptt_steps=40, batch=32)
        xs, ys, labels = [], [], []
        for ui, u in enumerate(users):
            a, b = _sequences(prior.of_users([u]))
            xs += a
            ys += b
            labels += [ui] * len(a)
        cx_l, cy_l, cm_l, cl_l = [], [], [], []
        for x, y, lab in zip(xs, ys, labels, strict=True):
            cx, cy, cm = _chunks([x], [y], cfg.tbptt_steps)
            cx_l.append(cx)
            cy_l.append(cy)
            cm_l.append(cm)
            cl_l.append(np.full(len(cx), lab))
        tx = torch.from_numpy(self.norm_in(np.concatenate(cx_l)))
        ty = torch.from_numpy(self.norm_out(np.concatenate(cy_l)))
        tm = torch.from_numpy(np.concatenate(cm_l))
        tl = torch.from_numpy(np.concatenate(cl_l))
        opt = torch.optim.SGD(
            [p for n, p in self.net.named_parameters() if not n.startswith("new_head")],
            lr=cfg.lr,
            momentum=self.config.momentum,
        )
        rng = np.random.default_rng(self.config.seed)
        self.net.train()
        losses = []
        for it in range(self.config.pretrain_updates):
            idx = torch.from_numpy(rng.integers(0, len(tx), size=min(cfg.batch, len(tx))))
            h, _ = self.net.lstm(tx[idx])
            outs = torch.stack([hd(h) for hd in self.net.heads], dim=2)  # B x T x U x 3
            pred = outs[torch.arange(len(idx)), :, tl[idx]]
            m = tm[idx]
            loss = (((pred - ty[idx]) ** 2).mean(-1) * m).sum() / m.sum().clamp_min(1.0)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.net.parameters(), cfg.clip_norm)
            opt.step()
            losses.append(loss.item())
            if progress is not None:
                progress(it + 1, self.config.pretrain_updates)
        self.net.eval()
        with torch.no_grad():  # the new head starts as the mean of the earlier users' heads
            heads = [h for h in self.net.heads if isinstance(h, nn.Linear)]
            self.net.new_head.weight.copy_(torch.stack([h.weight for h in heads]).mean(0))
            self.net.new_head.bias.copy_(torch.stack([h.bias for h in heads]).mean(0))
        k = max(1, len(losses) // 10)
        return {
            "seconds": time.perf_counter() - t0,
            "loss_last": float(np.mean(losses[-k:])) if losses else None,
            "n_heads": self.n_heads,
        }

    def trainable(self) -> list[nn.Parameter]:
        return list(self.net.lstm.parameters()) + list(self.net.new_head.parameters())

    def forward_norm(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.net.lstm(x)
        return self.net.new_head(h)

    def modules(self) -> dict[str, nn.Module]:
        return {"net": self.net}

    def initial_state(self, batch: int) -> State:
        z = np.zeros((batch, self.layers, self.hidden), dtype=np.float32)
        return (z, z.copy())

    def _run(self, x: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        tx = torch.from_numpy(self.norm_in(x))
        h0, c0 = (
            torch.from_numpy(np.ascontiguousarray(s)).transpose(0, 1).contiguous() for s in state
        )
        with torch.inference_mode():
            h, (hn, cn) = self.net.lstm(tx, (h0, c0))
            y = self.net.new_head(h)
        out = y.numpy().astype(np.float64) * self.out_std + self.out_mean
        return out, (
            hn.transpose(0, 1).contiguous().numpy(),
            cn.transpose(0, 1).contiguous().numpy(),
        )

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        y, st = self._run(self.check_inputs(inputs)[:, None], state)
        return y[:, 0], st

    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        st = self.initial_state(inputs.shape[0]) if state is None else state
        if inputs.shape[1] == 0:
            return np.zeros((inputs.shape[0], 0, STEP_SIZE)), st
        return self._run(np.asarray(inputs, dtype=np.float32), st)

    def warmup(self, inputs: np.ndarray, state: State | None = None) -> State:
        return self.predict_sequence(inputs, state)[1]

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        m = cls(spec, _scheme_config(config.get("scheme", {})), int(config.get("n_heads", 1)))
        m.load_arrays(arrays)
        return m


# ---------------------------------------------------------------------------- experts
class Experts(Scheme):
    """Weighted experts: frozen person-specific experts, a new-user model, a combiner."""

    name = "experts"
    with_new_user: ClassVar[bool] = True

    def __init__(self, spec: FeatureSpec, config: SchemeConfig, n_experts: int = 0) -> None:
        super().__init__(spec, config)
        self.expert_models: list[LSTMModel] = [
            LSTMReparam(spec, "reparam", LSTMConfig(seed=config.seed + 1 + i))
            for i in range(n_experts)
        ]
        self.expert_names: list[str] = [f"expert{i}" for i in range(n_experts)]
        self.new_user = LSTMNet(spec.input_size, 50, 1)
        self.new_user.init_from(torch.Generator().manual_seed(config.seed))
        self.new_user.eval()
        n_in = STEP_SIZE * (n_experts + (1 if self.with_new_user else 0))
        self.combiner = nn.Linear(max(n_in, STEP_SIZE), STEP_SIZE)
        self._init_combiner()
        self.stacked = True
        """Step all members at once when they allow it (:meth:`step`); False: always one
        member after the other (the reference the stacked step is checked against)."""
        self._stack: tuple[tuple[object, ...], list[object], _Stacked | None] | None = None
        self._stack_last: tuple[State, np.ndarray, np.ndarray] | None = None
        self._cached: torch.Tensor | None = None  # the experts' outputs on the batch
        self.precision: np.ndarray | None = None
        """``bayes``: the posterior precision of the combiner's weights that updates
        change, one matrix per block (``1 x (3K + 1) x (3K + 1)``, shared by the 3
        outputs, for the ``full`` form over K members' outputs and 1; ``3 x (K + 1) x
        (K + 1)``, one per output, for ``diagonal``); None: the prior."""

    def _init_combiner(self) -> None:
        m = len(self.expert_models)
        start = [i for i, n in enumerate(self.expert_names) if n == AGNOSTIC]
        with torch.no_grad():
            w = torch.zeros_like(self.combiner.weight)
            if self.config.combiner_start == "agnostic" and start:
                w[:, start[0] * STEP_SIZE : (start[0] + 1) * STEP_SIZE] = torch.eye(STEP_SIZE)
            else:
                for i in range(m):
                    w[:, i * STEP_SIZE : (i + 1) * STEP_SIZE] = torch.eye(STEP_SIZE) / m
            if m == 0 and self.with_new_user:
                w[:, :STEP_SIZE] = torch.eye(STEP_SIZE)
            self.combiner.weight.copy_(w)
            self.combiner.bias.zero_()
        self.precision = None

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> Experts:
        n = int(config.pop("n_experts", 0))
        return cls(spec, _scheme_config(config), n)

    def extra_config(self) -> dict[str, Any]:
        return {"n_experts": len(self.expert_models), "expert_names": self.expert_names}

    # ------------------------------------------------------------------ building
    def set_experts(self, experts: Sequence[LSTMModel], names: Sequence[str]) -> None:
        """Use already-trained person-specific models as the (frozen) experts."""
        for e in experts:
            if e.space != "reparam":
                raise ModelError("experts must predict the reparameterized state")
            e.spec.require(self.spec, what="an expert")
        self.expert_models = list(experts)
        self.expert_names = list(names)
        n_in = STEP_SIZE * (len(experts) + (1 if self.with_new_user else 0))
        self.combiner = nn.Linear(n_in, STEP_SIZE)
        self._init_combiner()
        self._opt = None

    def pretrain(
        self, prior: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        """Train one expert per earlier user (or cluster of users): see
        :func:`train_experts`; reuse experts across folds with :meth:`set_experts`."""
        t0 = time.perf_counter()
        self.set_units(prior)
        experts, names = train_experts(prior, self.config, progress=progress)
        self.set_experts(experts, names)
        return {"seconds": time.perf_counter() - t0, "experts": names}

    # ------------------------------------------------------------------ model
    def trainable(self) -> list[nn.Parameter]:
        ps = list(self.combiner.parameters())
        if self.with_new_user:
            ps += list(self.new_user.parameters())
        return ps

    def penalty(self) -> torch.Tensor:
        return 0.5 * self.config.l2 * sum((p**2).sum() for p in self.trainable())  # type: ignore[return-value]

    def _expert_norm(self, x_raw: np.ndarray) -> torch.Tensor:
        """Frozen experts' predictions of raw inputs ``B x T x D``, in the scheme's units:
        ``B x T x 3M``."""
        outs = []
        for e in self.expert_models:
            p, _ = e.predict_sequence(x_raw)
            outs.append(self.norm_out(p))
        return (
            torch.from_numpy(np.concatenate(outs, axis=-1))
            if outs
            else torch.zeros((*x_raw.shape[:2], 0))
        )

    def _members_norm(self, experts_norm: torch.Tensor, x_norm: torch.Tensor) -> torch.Tensor:
        """Every member's output side by side ``B x T x 3K`` (the experts', then the
        new-user model's), in the scheme's units."""
        parts = [experts_norm]
        if self.with_new_user:
            parts.append(self.new_user(x_norm)[0])
        return self._members_out(torch.cat(parts, dim=-1))

    def _combine(self, experts_norm: torch.Tensor, x_norm: torch.Tensor) -> torch.Tensor:
        return self.combiner(self._members_norm(experts_norm, x_norm))

    def _members_out(self, z: torch.Tensor) -> torch.Tensor:
        """The members' outputs side by side; zeros of the combiner's width when there are
        none (experts_ns before its experts are set: the combiner's bias predicts)."""
        if z.shape[-1] == 0:
            return torch.zeros((*z.shape[:-1], self.combiner.in_features))
        return z

    def _experts_of(self, x: torch.Tensor) -> torch.Tensor:
        """The frozen experts' outputs on normalized inputs (those of the batch being
        fitted are computed once per update)."""
        if self._cached is not None and self._cached.shape[:2] == x.shape[:2]:
            return self._cached
        raw = x.numpy().copy()
        raw[..., :STEP_SIZE] = raw[..., :STEP_SIZE] * self.in_std + self.in_mean
        return self._expert_norm(raw)

    def forward_norm(self, x: torch.Tensor) -> torch.Tensor:
        return self._combine(self._experts_of(x), x)

    def update(self, batch: Batch) -> UpdateReport:
        # the frozen experts' outputs on the batch are computed once, not per iteration
        batch = [(x, y) for x, y in batch if len(x)]
        if not batch:
            return super().update(batch)
        n = max(len(x) for x, _ in batch)
        cx, _, _ = _chunks([x for x, _ in batch], [y for _, y in batch], n)
        self._cached = self._expert_norm(cx)
        try:
            return super().update(batch)
        finally:
            self._cached = None

    def _fit(self, tx: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> str:
        if self.config.combiner_rule == "sgd":
            return super()._fit(tx, ty, tm)
        reason = self._fit_new_user(tx, ty, tm) if self.with_new_user else ""
        if reason:
            return reason
        with torch.no_grad():
            z = self._members_norm(self._experts_of(tx), tx)
        rows = tm > 0
        z_np, y = z[rows].double().numpy(), ty[rows].double().numpy()
        weight = self.combiner.weight.detach().double().numpy().copy()
        bias = self.combiner.bias.detach().double().numpy().copy()
        # the blocks of weights each update changes: (output rows, input columns)
        if self.config.combiner_form == "full":
            blocks = [(list(range(STEP_SIZE)), list(range(z_np.shape[1])))]
        else:
            outs = range(STEP_SIZE) if self.config.combiner_form == "diagonal" else [0]
            blocks = [([d], list(range(d, z_np.shape[1], STEP_SIZE))) for d in outs]
        prec = self.precision
        if prec is None:
            prec = np.stack([self.config.prior_steps * np.eye(len(c) + 1) for _, c in blocks])
        prec2 = np.empty_like(prec)
        for i, (r, c) in enumerate(blocks):
            phi = np.concatenate([z_np[:, c], np.ones((len(z_np), 1))], axis=1)
            w = np.concatenate([weight[np.ix_(r, c)], bias[r, None]], axis=1)
            w2, prec2[i] = bayes_linear_update(w, prec[i], phi, y[:, r])
            weight[np.ix_(r, c)], bias[r] = w2[:, :-1], w2[:, -1]
        if not (np.isfinite(weight).all() and np.isfinite(prec2).all()):
            return "non-finite combiner"
        with torch.no_grad():
            self.combiner.weight.copy_(torch.from_numpy(weight))
            self.combiner.bias.copy_(torch.from_numpy(bias))
        self.precision = prec2
        return ""

    def _fit_new_user(self, tx: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> str:
        """``bayes``: SGD on the new-user model's own one-step MSE (as ``scratch``)."""
        params = list(self.new_user.parameters())

        def loss() -> torch.Tensor:
            l2 = 0.5 * self.config.l2 * sum((p**2).sum() for p in params)
            return _masked_mse(self.new_user(tx)[0], ty, tm) + l2

        return self._sgd(params, loss)

    def _saved(self) -> Any:
        return (*super()._saved(), None if self.precision is None else self.precision.copy())

    def _restore(self, saved: Any) -> None:
        super()._restore(saved)
        self.precision = saved[2]

    def weights(self) -> np.ndarray:
        """``(M [+1],)``: the combiner's mean absolute weight on each member (the
        experts, then the new-user model), over the member's whole 3 x 3 block (a fresh
        combiner gives ``1 / (3M)`` to each expert: ``1 / M`` on the diagonal only)."""
        w = self.combiner.weight.detach().abs().numpy()
        k = w.shape[1] // STEP_SIZE
        return np.array([w[:, i * STEP_SIZE : (i + 1) * STEP_SIZE].mean() for i in range(k)])

    def modules(self) -> dict[str, nn.Module]:
        mods: dict[str, nn.Module] = {"combiner": self.combiner, "new_user": self.new_user}
        for i, e in enumerate(self.expert_models):
            mods[f"expert{i}"] = e.net
        return mods

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        for i, e in enumerate(self.expert_models):
            for k in ("in_mean", "in_std", "out_mean", "out_std"):
                out[f"expert{i}_{k}"] = getattr(e, k)
        if self.precision is not None:
            out["combiner_precision"] = self.precision.copy()
        return out

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        n = int(config.get("n_experts", 0))
        m = cls(spec, _scheme_config(config.get("scheme", {})), n)
        m.expert_names = list(config.get("expert_names", m.expert_names))
        n_in = STEP_SIZE * (n + (1 if cls.with_new_user else 0))
        m.combiner = nn.Linear(max(n_in, STEP_SIZE), STEP_SIZE)
        m.load_arrays(arrays)
        for i, e in enumerate(m.expert_models):
            for k in ("in_mean", "in_std", "out_mean", "out_std"):
                setattr(e, k, np.asarray(arrays[f"expert{i}_{k}"], dtype=np.float32))
        if "combiner_precision" in arrays:
            m.precision = np.array(arrays["combiner_precision"], dtype=np.float64)
        return m

    # ------------------------------------------------------------------ step interface
    def _members(self) -> list[DynamicsModel | None]:
        return [*self.expert_models, None] if self.with_new_user else list(self.expert_models)

    def initial_state(self, batch: int) -> State:
        st: list[np.ndarray] = []
        for e in self.expert_models:
            st += list(e.initial_state(batch))
        if self.with_new_user:
            z = np.zeros((batch, 1, 50), dtype=np.float32)
            st += [z, z.copy()]
        return tuple(st)

    def _new_user_model(self) -> LSTMModel:
        return _view(self, self.new_user, 1, 50)

    def _split(self, state: State) -> list[State]:
        return [tuple(state[2 * i : 2 * i + 2]) for i in range(len(state) // 2)]

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs)
        st = self._stacked() if self.stacked else None
        if st is not None:
            return self._step_stacked(st, x, state)
        return self._step_members(x, state)

    # The stacked step. When every member (the experts, then the new-user model) is a
    # 1-layer LSTM of one hidden size H with a linear head, the n members' step is one
    # product of the stacked input weights with the inputs (each member's input
    # standardization folded into its weights and bias), one batched product of the n
    # recurrent matrices with the n hidden states, the gates' activations in place and
    # one product of an output matrix that folds the members' heads, their output units,
    # the scheme's units and the combiner (all folded in float64, then float32).
    # Everything is feature-major (features x batch), as in LSTMModel.step; the new state
    # is returned as batch-first views of two n x H x B arrays, and a state that is the
    # very tuple the previous step returned is read from those arrays without a copy.
    #
    # The folded weights are cached under a key made of the identity and the version
    # counter (``Tensor._version``, bumped by every in-place change: optimizer steps,
    # ``copy_`` when an update is undone, ``load_state_dict``) of every parameter of the
    # members and the combiner, and of the bytes of every member's and the scheme's units:
    # any change of the weights or the units, or of the members themselves, rebuilds it.
    # (A write through ``.data``, which bypasses the version counter, is not seen.)

    def _stack_members(self) -> list[tuple[LSTMNet, tuple[np.ndarray, ...]]] | None:
        """``(net, (in_mean, in_std, out_mean, out_std))`` of every member, or None when
        they cannot be stacked (none, more than one layer, sizes that differ)."""
        members: list[tuple[LSTMNet, tuple[np.ndarray, ...]]] = []
        for e in self.expert_models:
            if not isinstance(e, LSTMModel):
                return None
            members.append((e.net, (e.in_mean, e.in_std, e.out_mean, e.out_std)))
        if self.with_new_user:
            units = (self.in_mean, self.in_std, self.out_mean, self.out_std)
            members.append((self.new_user, units))
        if not members:
            return None
        hidden = members[0][0].lstm.hidden_size
        for net, _ in members:
            lstm, head = net.lstm, net.head
            if not (
                isinstance(lstm, nn.LSTM)
                and isinstance(head, nn.Linear)
                and lstm.num_layers == 1
                and lstm.hidden_size == hidden
                and lstm.input_size == self.input_size
                and lstm.bias
                and not lstm.bidirectional
                and lstm.proj_size == 0
                and head.in_features == hidden
                and head.out_features == STEP_SIZE
                and head.bias is not None
            ):
                return None
        if self.combiner.in_features != STEP_SIZE * len(members):
            return None
        return members

    def _stack_key(self) -> tuple[tuple[object, ...], list[object]]:
        """What the stacked weights are folded from: the identity of every member, its
        net, the net's modules and their parameters, each parameter's version, the bytes
        of every member's units and the scheme's; cheap to make (it is made every step).
        Also the objects whose identities it holds (kept with the cache, so that none of
        those identities can be reused by another object while it is kept)."""
        key: list[object] = [
            self.in_mean.tobytes(),
            self.in_std.tobytes(),
            self.out_mean.tobytes(),
            self.out_std.tobytes(),
        ]
        mods: list[nn.Module] = [self.combiner]
        refs: list[object] = [*self.expert_models, self.new_user]
        for e in self.expert_models:
            net = getattr(e, "net", None)
            key += (id(e), id(net))
            refs.append(net)
            for u in (e.in_mean, e.in_std, e.out_mean, e.out_std):
                key.append(u.tobytes() if isinstance(u, np.ndarray) else u)
            if isinstance(net, nn.Module):
                mods += [m for m in net._modules.values() if m is not None]
        if self.with_new_user:
            key.append(id(self.new_user))
            mods += [m for m in self.new_user._modules.values() if m is not None]
        refs += mods
        for mod in mods:
            key.append(id(mod))
            for t in mod._parameters.values():
                key += (id(t), None if t is None else t._version)
                refs.append(t)
        return tuple(key), refs

    def _stacked(self) -> _Stacked | None:
        """The folded weights of the members (see above), rebuilt when stale; None when
        the members cannot be stacked."""
        key, refs = self._stack_key()
        if self._stack is None or self._stack[0] != key:
            members = self._stack_members()
            folded = None
            if members is not None:
                folded = _fold(members, self.combiner, self.out_mean, self.out_std)
            self._stack = (key, refs, folded)
        return self._stack[2]

    def _step_stacked(self, st: _Stacked, x: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        n, hh, b = st.n, st.hidden, x.shape[0]
        if len(state) != 2 * n or any(s.shape != (b, 1, hh) for s in state):
            raise ModelError(
                f"{self.name}: the state must be {2 * n} arrays of {b} x 1 x {hh}, not "
                f"{', '.join('x'.join(map(str, np.shape(s))) for s in state)}"
            )
        last = self._stack_last
        if (
            last is not None
            and len(last[0]) == len(state)
            and all(a is s for a, s in zip(last[0], state, strict=True))
        ):
            h0, c0 = last[1], last[2]
        else:
            h0 = np.empty((n, hh, b), dtype=np.float32)
            c0 = np.empty((n, hh, b), dtype=np.float32)
            for i in range(n):
                h0[i] = state[2 * i][:, 0, :].T
                c0[i] = state[2 * i + 1][:, 0, :].T
        h_new = np.empty((n, hh, b), dtype=np.float32)
        c_new = np.empty((n, hh, b), dtype=np.float32)
        d = x.shape[1]
        x1 = np.empty((d + 1, b), dtype=np.float32)  # [x^T; 1]: the bias is a column
        x1[:d] = x.T
        x1[d] = 1.0
        with torch.inference_mode():
            g = torch.mm(st.w_in, torch.from_numpy(x1)).view(n, 4 * hh, b)
            g.baddbmm_(st.w_hh, torch.from_numpy(h0))
            g4 = g.view(n, 4, hh, b)
            g4[:, :2].sigmoid_()
            gi, gf, gc, go = g4.unbind(1)  # PyTorch's gate order: input, forget, cell, output
            gc.tanh_()
            go.sigmoid_()
            c = torch.from_numpy(c_new)
            torch.mul(gf, torch.from_numpy(c0), out=c)
            c.addcmul_(gi, gc)
            h = torch.from_numpy(h_new)
            torch.tanh(c, out=h)
            h.mul_(go)
            y = torch.addmm(st.b_out, st.w_out, h.view(n * hh, b))  # 3 x B, normalized
        hs = h_new.transpose(0, 2, 1)[:, :, None]  # n x B x 1 x H views
        cs = c_new.transpose(0, 2, 1)[:, :, None]
        out = tuple(a for hc in zip(hs, cs, strict=True) for a in hc)
        self._stack_last = (out, h_new, c_new)
        return y.numpy().T.astype(np.float64) * self.out_std + self.out_mean, out

    def _step_members(self, x: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        """One step of each member after the other, then the combiner (the reference)."""
        parts, new = self._split(state), []
        outs = []
        for e, st in zip(self.expert_models, parts, strict=False):
            p, s2 = e.step(x, st)
            outs.append(self.norm_out(p))
            new += list(s2)
        if self.with_new_user:
            nu = self._new_user_model()
            p, s2 = nu.step(x, parts[-1])
            outs.append(self.norm_out(p))
            new += list(s2)
        z = np.concatenate(outs, axis=1) if outs else np.zeros((len(x), 0), np.float32)
        with torch.inference_mode():
            y = self.combiner(self._members_out(torch.from_numpy(z))).numpy()
        return y.astype(np.float64) * self.out_std + self.out_mean, tuple(new)

    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        b = inputs.shape[0]
        st = self.initial_state(b) if state is None else state
        parts, new, outs = self._split(st), [], []
        x = np.asarray(inputs, dtype=np.float32)
        for e, s in zip(self.expert_models, parts, strict=False):
            p, s2 = e.predict_sequence(x, s)
            outs.append(self.norm_out(p))
            new += list(s2)
        if self.with_new_user:
            p, s2 = self._new_user_model().predict_sequence(x, parts[-1])
            outs.append(self.norm_out(p))
            new += list(s2)
        z = np.concatenate(outs, axis=-1) if outs else np.zeros((*x.shape[:2], 0), np.float32)
        with torch.inference_mode():
            y = self.combiner(self._members_out(torch.from_numpy(z))).numpy()
        return y.astype(np.float64) * self.out_std + self.out_mean, tuple(new)

    def warmup(self, inputs: np.ndarray, state: State | None = None) -> State:
        return self.predict_sequence(inputs, state)[1]


class ExpertsNS(Experts):
    """Weighted experts without the new-user model."""

    name = "experts_ns"
    with_new_user = False


@dataclass(frozen=True)
class _Stacked:
    """The members of :class:`Experts` folded for the stacked step (see ``Experts.step``)."""

    n: int
    """Members."""
    hidden: int
    """Units of each member's LSTM."""
    w_in: torch.Tensor
    """``4Hn x (D + 1)``: every member's input weights, its input standardization folded
    in, and its biases (both of them and the standardization's shift) as the last column."""
    w_hh: torch.Tensor
    """``n x 4H x H``: the recurrent weights."""
    w_out: torch.Tensor
    """``3 x Hn``: heads, output units and combiner, to the scheme's normalized output."""
    b_out: torch.Tensor
    """``3 x 1``."""


def _fold(
    members: list[tuple[LSTMNet, tuple[np.ndarray, ...]]],
    combiner: nn.Linear,
    out_mean: np.ndarray,
    out_std: np.ndarray,
) -> _Stacked:
    """The stacked weights of ``members`` (each ``(net, (in_mean, in_std, out_mean,
    out_std))``) and the combiner, the scheme's output units ``out_mean``, ``out_std``.

    A member computes its gates from ``(x[:3] - im) / is`` and the rest of ``x``: its
    first three input columns are divided by ``is`` and ``W[:, :3] @ (im / is)`` leaves
    its bias. Its prediction ``(Wh h + bh) * os + om`` enters the combiner in the scheme's
    units, ``z = (os / OS) (Wh h + bh) + (om - OM) / OS``, so the combiner's block ``C``
    of the member gives ``C diag(os / OS) Wh`` on its hidden state and
    ``C ((os / OS) bh + (om - OM) / OS)`` added to the combiner's bias."""

    def f64(t: object) -> np.ndarray:
        assert isinstance(t, torch.Tensor)
        return t.detach().cpu().double().numpy()

    def f32(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

    om_s, os_s = out_mean.astype(np.float64), out_std.astype(np.float64)
    cw, cb = f64(combiner.weight), f64(combiner.bias).copy()
    w_in, w_hh, w_out = [], [], []
    for m, (net, (im, is_, om, os_)) in enumerate(members):
        lstm, head = net.lstm, net.head
        w = f64(lstm.weight_ih_l0).copy()
        b = f64(lstm.bias_ih_l0) + f64(lstm.bias_hh_l0)
        inv = 1.0 / is_.astype(np.float64)
        b -= w[:, :STEP_SIZE] @ (im.astype(np.float64) * inv)
        w[:, :STEP_SIZE] *= inv
        w_in.append(np.concatenate([w, b[:, None]], axis=1))
        w_hh.append(f64(lstm.weight_hh_l0))
        c = cw[:, STEP_SIZE * m : STEP_SIZE * (m + 1)]
        scale = os_.astype(np.float64) / os_s
        w_out.append(c @ (scale[:, None] * f64(head.weight)))
        cb += c @ (scale * f64(head.bias) + (om.astype(np.float64) - om_s) / os_s)
    return _Stacked(
        n=len(members),
        hidden=members[0][0].lstm.hidden_size,
        w_in=f32(np.concatenate(w_in)),
        w_hh=f32(np.stack(w_hh)),
        w_out=f32(np.concatenate(w_out, axis=1)),
        b_out=f32(cb[:, None]),
    )


# ---------------------------------------------------------------------------- helpers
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


def train_expert(data: TransitionSet, config: SchemeConfig, seed: int) -> LSTMModel:
    """One person-specific expert (1 x 50 LSTM on the reparameterized state)."""
    m = LSTMReparam(data.spec, "reparam", LSTMConfig(n_updates=config.expert_updates, seed=seed))
    m.fit(data)
    return m


def train_experts(
    prior: TransitionSet,
    config: SchemeConfig,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[LSTMModel], list[str]]:
    """Experts for the earlier users: one per user, or per cluster beyond ``max_experts``;
    then, with ``config.agnostic_member``, one person-agnostic member (:data:`AGNOSTIC`)."""
    groups = cluster_users(prior, config.max_experts, seed=config.seed)
    n = len(groups) + int(config.agnostic_member)
    experts, names = [], []
    for i, g in enumerate(groups):
        experts.append(train_expert(prior.of_users(g), config, config.seed + 1 + i))
        names.append("+".join(g))
        if progress is not None:
            progress(i + 1, n)
    if config.agnostic_member:
        experts.append(train_agnostic(prior, config))
        names.append(AGNOSTIC)
        if progress is not None:
            progress(n, n)
    return experts, names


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


SCHEMES: dict[str, type[Scheme]] = {
    c.name: c for c in (Scratch, FineTune, FineTuneMH, Experts, ExpertsNS)
}


def make_scheme(name: str, spec: FeatureSpec, config: SchemeConfig | None = None) -> Scheme:
    """A new scheme by name (:data:`SCHEME_NAMES`)."""
    cls = SCHEMES.get(name)
    if cls is None:
        raise ModelError(f"unknown scheme {name!r}; known: {', '.join(SCHEME_NAMES)}")
    return cls.create(spec, **asdict(config or SchemeConfig()))  # type: ignore[attr-defined]
