"""The weighted experts (``experts``, ``experts_ns``) and their stacked step."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from pingnav.dynamics.base import DynamicsModel, State
from pingnav.dynamics.lstm import (
    LSTMConfig,
    LSTMModel,
    LSTMNet,
    LSTMReparam,
    _chunks,
    lstm_cell,
    masked_mse,
)
from pingnav.dynamics.rollout import free_run_sq_error, sequence_windows
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import TransitionSet
from pingnav.personalization.base import (
    AGNOSTIC,
    Batch,
    Scheme,
    SchemeConfig,
    UpdateReport,
    _scheme_config,
    _view,
)
from pingnav.personalization.training import bayes_linear_update, train_experts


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
        self._stack: tuple[tuple[object, ...], list[object], Stacked | None] | None = None
        self._stack_last: tuple[State, np.ndarray, np.ndarray] | None = None
        self._cached: torch.Tensor | None = None  # the experts' outputs on the batch
        self.rollout_loss: np.ndarray | None = None
        """``rollout``: each member's (the experts', then the new-user model's) sum over
        every free-run window seen of its mean squared position error [m^2], scored on each
        batch before the update that learns from it; None: no window yet."""
        self._batch_errs: np.ndarray | None = None  # the batch being fitted's, members x windows
        self.rollout_batches: np.ndarray | None = None
        """``rollout``: batches x members, each member's mean free-run error per window
        [m^2] on each batch (the pairs of :attr:`SchemeConfig.rollout_gate`'s test); None:
        no window yet."""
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
            if self.config.combiner_rule == "rollout" and m:  # the prior mix
                k = self.combiner.in_features // STEP_SIZE
                w = self._rollout_weights(np.zeros(k), np.zeros((0, k)))
            elif self.config.combiner_start == "agnostic" and start:
                w[:, start[0] * STEP_SIZE : (start[0] + 1) * STEP_SIZE] = torch.eye(STEP_SIZE)
            else:
                for i in range(m):
                    w[:, i * STEP_SIZE : (i + 1) * STEP_SIZE] = torch.eye(STEP_SIZE) / m
            if m == 0 and self.with_new_user:
                w[:, :STEP_SIZE] = torch.eye(STEP_SIZE)
            self.combiner.weight.copy_(w)
            self.combiner.bias.zero_()
        self.precision = None
        self.rollout_loss = None
        self.rollout_batches = None

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> Experts:
        n = int(config.pop("n_experts", 0))
        return cls(spec, _scheme_config(config), n)

    def extra_config(self) -> dict[str, Any]:
        # each member's LSTM configuration, so that members of other sizes (a 2 x 100
        # person-agnostic model beside 1 x 50 experts) are rebuilt as they were
        return {
            "n_experts": len(self.expert_models),
            "expert_names": self.expert_names,
            "expert_configs": [e.config_dict() for e in self.expert_models],
        }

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
    _caches = ("_stack", "_stack_last", "_cached", "_batch_errs")

    def _frozen(self) -> list[object]:
        return list(self.expert_models)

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

    def _rollout_prior(self, k: int) -> np.ndarray:
        """``rollout``: the members' prior weights (``rollout_prior`` on the person-agnostic
        member, the rest shared equally; all equal without one)."""
        agn = [i for i, n in enumerate(self.expert_names) if n == AGNOSTIC]
        if not agn or k == 1:
            return np.full(k, 1.0 / k)
        p = np.full(k, (1.0 - self.config.rollout_prior) / (k - 1))
        p[agn[0]] = self.config.rollout_prior
        return p

    def gate_open(self, batches: np.ndarray | None = None) -> np.ndarray:
        """``(members,)``: which members may have weight under ``rollout_gate``
        (:class:`~pingnav.personalization.base.SchemeConfig`), from the per-batch mean
        free-run errors ``batches`` (default :attr:`rollout_batches`): the person-agnostic
        member always; another once the one-sided paired t-test over at least
        ``rollout_gate_batches`` batches says, at ``rollout_gate`` confidence, that its
        errors are below the person-agnostic member's. All True without a gate or
        without a person-agnostic member."""
        from scipy import stats

        k = self.combiner.in_features // STEP_SIZE
        agn = [i for i, n in enumerate(self.expert_names) if n == AGNOSTIC]
        gate = self.config.rollout_gate
        if gate <= 0.0 or not agn or k == 1:
            return np.ones(k, dtype=bool)
        ok = np.zeros(k, dtype=bool)
        ok[agn[0]] = True
        rows = self.rollout_batches if batches is None else batches
        n = 0 if rows is None else len(rows)
        if rows is None or n < self.config.rollout_gate_batches:
            return ok
        d = rows[:, agn[0], None] - rows  # > 0: the member erred less than the agnostic one
        mean, sd = d.mean(axis=0), d.std(axis=0, ddof=1)
        crit = float(stats.t.ppf(gate, n - 1))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(sd > 0, mean / (sd / np.sqrt(n)), np.where(mean > 0, np.inf, 0.0))
        return ok | (t > crit)

    def _rollout_weights(self, loss: np.ndarray, batches: np.ndarray | None = None) -> torch.Tensor:
        """``rollout``: the combiner whose block of member ``k`` is ``w_k`` times the
        identity, ``w = softmax(log prior - loss / (2 sigma^2))``: a convex mix of the
        members' steps, as much as each one's free runs have earned; under the gate
        (:meth:`gate_open`, on ``batches``) over the members it lets in."""
        k = len(loss)
        logit = np.log(self._rollout_prior(k)) - loss / (2.0 * self.config.rollout_sigma_m**2)
        logit = np.where(self.gate_open(batches), logit, -np.inf)
        wk = np.exp(logit - logit.max())
        wk /= wk.sum()
        w = torch.zeros((STEP_SIZE, STEP_SIZE * k), dtype=torch.float32)
        for i in range(k):
            w[:, i * STEP_SIZE : (i + 1) * STEP_SIZE] = float(wk[i]) * torch.eye(STEP_SIZE)
        return w

    def _free_run_losses(self, batch: Batch) -> np.ndarray | None:
        """``rollout``: members x windows, every member's free-run error on each of the
        batch's windows (:func:`~pingnav.dynamics.rollout.free_run_sq_error`), None when no
        piece of the batch is long enough for one window."""
        dt = self.spec.dt_s
        warm = max(1, round(self.config.rollout_warm_s / dt))
        win = sequence_windows(
            batch, warm, max(1, round(self.config.rollout_horizon_s / dt)), max(1, round(1.0 / dt))
        )
        if win is None:
            return None
        return np.stack([free_run_sq_error(m, *win, warm) for m in self._member_models()])

    def update(self, batch: Batch) -> UpdateReport:
        # the frozen experts' outputs on the batch are computed once, not per iteration
        batch = [(x, y) for x, y in batch if len(x)]
        if not batch:
            return super().update(batch)
        if self.config.combiner_rule == "rollout":
            # scored before the update learns from the batch (prequential)
            self._batch_errs = self._free_run_losses(batch)
        n = max(len(x) for x, _ in batch)
        cx, _, _ = _chunks([x for x, _ in batch], [y for _, y in batch], n)
        self._cached = self._expert_norm(cx)
        try:
            return super().update(batch)
        finally:
            self._cached = None
            self._batch_errs = None

    def _fit(self, tx: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> str:
        if self.config.combiner_rule == "sgd":
            return super()._fit(tx, ty, tm)
        reason = self._fit_new_user(tx, ty, tm) if self.with_new_user else ""
        if reason:
            return reason
        if self.config.combiner_rule == "rollout":
            return self._fit_rollout()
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

    def _fit_rollout(self) -> str:
        """``rollout``: the members' free-run errors on the batch are added to their sums
        and the combiner set from them (:meth:`_rollout_weights`); the bias stays 0."""
        if self._batch_errs is None:
            return ""
        part = self._batch_errs.sum(axis=1)
        loss = part if self.rollout_loss is None else self.rollout_loss + part
        row = self._batch_errs.mean(axis=1)[None]
        rows = row if self.rollout_batches is None else np.concatenate([self.rollout_batches, row])
        if not (np.isfinite(loss).all() and np.isfinite(rows).all()):
            return "non-finite free-run error"
        with torch.no_grad():
            self.combiner.weight.copy_(self._rollout_weights(loss, rows))
            self.combiner.bias.zero_()
        self.rollout_loss = loss
        self.rollout_batches = rows
        return ""

    def _fit_new_user(self, tx: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> str:
        """``bayes``: SGD on the new-user model's own one-step MSE (as ``scratch``)."""
        params = list(self.new_user.parameters())

        def loss() -> torch.Tensor:
            l2 = 0.5 * self.config.l2 * sum((p**2).sum() for p in params)
            return masked_mse(self.new_user(tx)[0], ty, tm) + l2

        return self._sgd(params, loss)

    def _saved(self) -> Any:
        return (
            *super()._saved(),
            None if self.precision is None else self.precision.copy(),
            None if self.rollout_loss is None else self.rollout_loss.copy(),
            None if self.rollout_batches is None else self.rollout_batches.copy(),
        )

    def _restore(self, saved: Any) -> None:
        super()._restore(saved)
        self.precision, self.rollout_loss, self.rollout_batches = saved[2], saved[3], saved[4]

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
        if self.rollout_loss is not None:
            out["combiner_rollout_loss"] = self.rollout_loss.copy()
        if self.rollout_batches is not None:
            out["combiner_rollout_batches"] = self.rollout_batches.copy()
        return out

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        n = int(config.get("n_experts", 0))
        m = cls(spec, _scheme_config(config.get("scheme", {})), n)
        m.expert_names = list(config.get("expert_names", m.expert_names))
        saved = config.get("expert_configs")
        if isinstance(saved, list) and len(saved) == n:  # (files from before: all 1 x 50)
            try:
                m.expert_models = [LSTMReparam.create(spec, **c) for c in saved]
            except (TypeError, ValueError) as err:
                raise ModelError(f"bad expert_configs in the model's config ({err})") from None
        n_in = STEP_SIZE * (n + (1 if cls.with_new_user else 0))
        m.combiner = nn.Linear(max(n_in, STEP_SIZE), STEP_SIZE)
        m.load_arrays(arrays)
        for i, e in enumerate(m.expert_models):
            for k in ("in_mean", "in_std", "out_mean", "out_std"):
                setattr(e, k, np.asarray(arrays[f"expert{i}_{k}"], dtype=np.float32))
        if "combiner_precision" in arrays:
            m.precision = np.array(arrays["combiner_precision"], dtype=np.float64)
        if "combiner_rollout_loss" in arrays:
            m.rollout_loss = np.array(arrays["combiner_rollout_loss"], dtype=np.float64)
        if "combiner_rollout_batches" in arrays:
            m.rollout_batches = np.array(arrays["combiner_rollout_batches"], dtype=np.float64)
        return m

    # ------------------------------------------------------------------ step interface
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

    def _member_models(self) -> list[DynamicsModel]:
        """The members as models, in the combiner's order: the experts, then the new-user
        model."""
        out: list[DynamicsModel] = list(self.expert_models)
        if self.with_new_user:
            out.append(self._new_user_model())
        return out

    def _split(self, state: State) -> list[State]:
        return [tuple(state[2 * i : 2 * i + 2]) for i in range(len(state) // 2)]

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs)
        if not self.stacked:
            return self._step_members(x, state)
        st = self.stacked_weights()
        if st is not None:
            return self._step_stacked(st, x, state)
        return self._step_members(x, state, stackable=False)  # known: no second look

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

    def stacked_weights(self) -> Stacked | None:
        """The members' weights folded for the stacked step (:class:`Stacked`), rebuilt
        when a weight changed; None when the members cannot be stacked (they must be
        one-layer LSTMs of one size)."""
        key, refs = self._stack_key()
        if self._stack is None or self._stack[0] != key:
            members = self._stack_members()
            folded = None
            if members is not None:
                folded = _fold(members, self.combiner, self.out_mean, self.out_std)
            self._stack = (key, refs, folded)
        return self._stack[2]

    def _step_stacked(self, st: Stacked, x: np.ndarray, state: State) -> tuple[np.ndarray, State]:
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
            h = torch.from_numpy(h_new)
            lstm_cell(g.view(n, 4, hh, b), torch.from_numpy(c0), h, torch.from_numpy(c_new))
            y = torch.addmm(st.b_out, st.w_out, h.view(n * hh, b))  # 3 x B, normalized
        hs = h_new.transpose(0, 2, 1)[:, :, None]  # n x B x 1 x H views
        cs = c_new.transpose(0, 2, 1)[:, :, None]
        out = tuple(a for hc in zip(hs, cs, strict=True) for a in hc)
        self._stack_last = (out, h_new, c_new)
        return y.numpy().T.astype(np.float64) * self.out_std + self.out_mean, out

    def _live(self, stackable: bool | None = None) -> np.ndarray:
        """``(members,)``: which members the combiner reads (a block of weights not all
        0); the others' steps change nothing the scheme outputs and are skipped, when
        the members cannot be stacked (else all run, as the stacked step runs them, so
        that the step's and :meth:`predict_sequence`'s states agree). ``stackable``:
        whether they can, when the caller knows (None: :meth:`stacked_weights` says)."""
        w = self.combiner.weight.detach()
        k = w.shape[1] // STEP_SIZE
        if stackable is None:
            stackable = self.stacked_weights() is not None
        if stackable:
            return np.ones(k, dtype=bool)
        return (w.view(STEP_SIZE, k, STEP_SIZE).abs().sum(dim=(0, 2)) > 0).numpy()

    def _step_members(
        self, x: np.ndarray, state: State, *, stackable: bool | None = None
    ) -> tuple[np.ndarray, State]:
        """One step of each member after the other, then the combiner (the reference).
        A member the combiner does not read (:meth:`_live`: members that cannot be
        stacked) is not stepped: its output is 0 and its state stays as it was.
        ``stackable``: as :meth:`_live`'s (the stacked step passes False, having looked)."""
        parts, new = self._split(state), []
        outs = []
        live = self._live(stackable)
        for i, (e, st) in enumerate(zip(self._member_models(), parts, strict=False)):
            if not live[i]:
                outs.append(np.zeros((len(x), STEP_SIZE), np.float32))
                new += list(st)
                continue
            p, s2 = e.step(x, st)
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
        live = self._live()
        for i, (e, s) in enumerate(zip(self._member_models(), parts, strict=False)):
            if not live[i]:  # not read by the combiner: not run (as in _step_members)
                outs.append(np.zeros((*x.shape[:2], STEP_SIZE), np.float32))
                new += list(s)
                continue
            p, s2 = e.predict_sequence(x, s)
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
class Stacked:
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
) -> Stacked:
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
    return Stacked(
        n=len(members),
        hidden=members[0][0].lstm.hidden_size,
        w_in=f32(np.concatenate(w_in)),
        w_hh=f32(np.stack(w_hh)),
        w_out=f32(np.concatenate(w_out, axis=1)),
        b_out=f32(cb[:, None]),
    )


# ---------------------------------------------------------------------------- helpers
