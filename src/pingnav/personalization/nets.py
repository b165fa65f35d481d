"""The schemes that adapt one network: ``scratch``, ``finetune``, ``finetune_mh``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from pingnav.dynamics.base import DynamicsModel, State
from pingnav.dynamics.lstm import LSTMConfig, LSTMModel, LSTMNet, _chunks, masked_mse
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec
from pingnav.dynamics.transitions import TransitionSet
from pingnav.personalization.base import Scheme, SchemeConfig, _scheme_config, _sequences, _view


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
            loss = masked_mse(pred, ty[idx], tm[idx])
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
