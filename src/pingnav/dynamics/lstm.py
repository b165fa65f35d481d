"""LSTM dynamics models (PyTorch): on the reparameterized state or on velocities.

``lstm_reparam`` predicts ``s_hat^H = [rho, beta_dot, alpha_dot]`` (the paper's model),
``lstm_velocity`` predicts ``s_dot^H = [x_dot, y_dot, alpha_dot]`` (its comparison); both
are ``layers`` stacked LSTMs of ``hidden`` units and a linear head: 1 x 50 for a
person-specific model, 2 x 100 for a person-agnostic one (the paper's sizes).

Training (:meth:`LSTMModel.fit`): each segment's teacher-forced inputs and targets are cut
into chunks of ``tbptt_steps`` steps (half-overlapping); every update draws ``batch``
chunks, runs them from a zero state (truncated back-propagation through time over the
chunk) and takes an SGD-with-momentum step on the mean squared error of the three
standardized output components, with the gradient norm clipped. The previous-step inputs
and the targets are standardized with the training data's mean and SD, stored with the
model. Parameters are initialised from ``seed`` with a private ``torch.Generator``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import nn

from pingnav.dynamics.base import DynamicsModel, State
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec, ModelError
from pingnav.dynamics.transitions import TransitionSet, step_inputs
from pingnav.mdp.actions import ENCODING_SIZE, INSTRUCTION_TYPES


@dataclass(frozen=True)
class LSTMConfig:
    """Architecture and training of an LSTM dynamics model."""

    layers: int = 1
    """Stacked LSTM layers (1 person-specific, 2 person-agnostic)."""
    hidden: int = 50
    """Units per layer (50 person-specific, 100 person-agnostic)."""
    lr: float = 0.05
    """SGD learning rate."""
    momentum: float = 0.9
    """SGD momentum."""
    weight_decay: float = 0.0
    """L2 penalty on all weights."""
    n_updates: int = 1500
    """SGD updates in one :meth:`LSTMModel.fit`."""
    batch: int = 32
    """Chunks per update."""
    tbptt_steps: int = 40
    """Chunk length [steps]: back-propagation is truncated there."""
    clip_norm: float = 1.0
    """Gradient norm clip."""
    seed: int = 0
    """Seed of initialization and chunk sampling."""
    rollout_weight: float = 0.0
    """Weight of the free-run (multi-step) loss beside the one-step loss: each chunk is
    also run teacher-forced for ``rollout_warm_steps`` steps, then on its own predictions
    to its end, and the mean squared distance [m^2] between the poses integrated from the
    predicted and the true steps is added, times this weight (0: the one-step loss only,
    the paper's)."""
    rollout_warm_steps: int = 10
    """Teacher-forced steps before the free run of the rollout loss."""
    instruction_memory: bool = False
    """Also feed the net the last word heard and how long ago (:data:`MEMORY_SIZE` more
    inputs per step, carried in the state: :func:`memory_inputs`); False: the paper's
    inputs, where a word is seen at its onset step only."""

    def __post_init__(self) -> None:
        for f in ("layers", "hidden", "n_updates", "batch", "tbptt_steps"):
            if int(getattr(self, f)) < 1:
                raise ModelError(f"LSTM {f} must be at least 1, not {getattr(self, f)}")
        if not (self.lr > 0 and 0 <= self.momentum < 1 and self.clip_norm > 0):
            raise ModelError("LSTM lr and clip_norm must be positive and momentum in [0, 1)")
        if not (math.isfinite(self.rollout_weight) and self.rollout_weight >= 0):
            raise ModelError(f"LSTM rollout_weight must be >= 0, not {self.rollout_weight}")
        if not 1 <= self.rollout_warm_steps < self.tbptt_steps:
            raise ModelError(
                "LSTM rollout_warm_steps must be in [1, tbptt_steps), "
                f"not {self.rollout_warm_steps}"
            )


MEMORY_TAUS_S = (1.5, 5.0)
"""Time constants [s] of the instruction memory's decays of the last word's age."""
MEMORY_SIZE = ENCODING_SIZE + len(MEMORY_TAUS_S)
"""Net inputs the instruction memory adds: the last word heard (its encoding, held until
the next word) and ``exp(-age / tau)`` of its age for each of :data:`MEMORY_TAUS_S`."""
NO_WORD_AGE_S = 1e3
"""The age of "no word heard yet" (every decay is 0 there)."""


def memory_inputs(
    inputs: np.ndarray, mem: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """The instruction memory along ``inputs`` (``B x T x D``, laid out as
    :mod:`pingnav.dynamics.spec` says): the inputs with :data:`MEMORY_SIZE` columns
    appended (``B x T x (D + MEMORY_SIZE)``) and the memory after them. ``mem`` (``B x
    (ENCODING_SIZE + 1)``) holds the last word's encoding and its age [s] before the
    first step. A step whose instruction is a word (not silence, not padding) sets the
    word and age 0; any other step ages the memory by ``dt_s``."""
    x = np.asarray(inputs, dtype=np.float32)
    b, t, d = x.shape
    out = np.empty((b, t, d + MEMORY_SIZE), dtype=np.float32)
    out[..., :d] = x
    held = np.array(mem[:, :ENCODING_SIZE], dtype=np.float32)
    age = np.array(mem[:, ENCODING_SIZE], dtype=np.float64)
    act = x[..., STEP_SIZE : STEP_SIZE + ENCODING_SIZE]
    types = len(INSTRUCTION_TYPES)
    word = (act[..., 0] < 0.5) & (act[..., :types].sum(axis=-1) > 0.5)  # type NONE is first
    taus = np.asarray(MEMORY_TAUS_S)
    for k in range(t):
        w = word[:, k]
        age = np.where(w, 0.0, age + dt_s)
        held[w] = act[w, k]
        out[:, k, d : d + ENCODING_SIZE] = held
        out[:, k, d + ENCODING_SIZE :] = np.exp(-age[:, None] / taus)
    new = np.concatenate([held, age[:, None].astype(np.float32)], axis=1)
    return out, new


def empty_memory(batch: int) -> np.ndarray:
    """The instruction memory of "no word heard yet", ``B x (ENCODING_SIZE + 1)``."""
    m = np.zeros((batch, ENCODING_SIZE + 1), dtype=np.float32)
    m[:, ENCODING_SIZE] = NO_WORD_AGE_S
    return m


PERSON_SPECIFIC = LSTMConfig(layers=1, hidden=50)
PERSON_AGNOSTIC = LSTMConfig(layers=2, hidden=100)


class LSTMNet(nn.Module):
    """``layers`` x ``hidden`` LSTM (batch first) and a linear head to the 3 outputs."""

    def __init__(self, input_size: int, hidden: int, layers: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(input_size, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, STEP_SIZE)

    def forward(
        self, x: torch.Tensor, hc: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        y, hc2 = self.lstm(x, hc)
        return self.head(y), hc2

    def init_from(self, gen: torch.Generator) -> None:
        """PyTorch's default uniform initialization, drawn from ``gen``."""
        with torch.no_grad():
            for p in self.lstm.parameters():
                k = 1.0 / math.sqrt(self.lstm.hidden_size)
                p.uniform_(-k, k, generator=gen)
            k = 1.0 / math.sqrt(self.head.in_features)
            self.head.weight.uniform_(-k, k, generator=gen)
            self.head.bias.uniform_(-k, k, generator=gen)


class LSTMModel(DynamicsModel):
    """An LSTM dynamics model (see the module docstring); ``space`` picks the outputs."""

    def __init__(self, spec: FeatureSpec, space: str, config: LSTMConfig) -> None:
        super().__init__(spec, space)
        self.config = config
        self.net = LSTMNet(spec.input_size + self.n_memory, config.hidden, config.layers)
        self.net.init_from(torch.Generator().manual_seed(config.seed))
        self.net.eval()
        self.in_mean = np.zeros(STEP_SIZE, dtype=np.float32)
        self.in_std = np.ones(STEP_SIZE, dtype=np.float32)
        self.out_mean = np.zeros(STEP_SIZE, dtype=np.float32)
        self.out_std = np.ones(STEP_SIZE, dtype=np.float32)
        self._cells: list[nn.LSTMCell] | None = None
        self._weights: dict[int, tuple[tuple[object, ...], list[torch.Tensor], torch.Tensor]] = {}
        """Per layer, :meth:`_step_weights`' key, parameters and weights."""

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> LSTMModel:
        raise NotImplementedError  # the named subclasses say which space

    @property
    def n_memory(self) -> int:
        """The net's inputs beyond the spec's: :data:`MEMORY_SIZE` with the instruction
        memory, else 0."""
        return MEMORY_SIZE if self.config.instruction_memory else 0

    # ------------------------------------------------------------------ step interface
    def initial_state(self, batch: int) -> State:
        z = np.zeros((batch, self.config.layers, self.config.hidden), dtype=np.float32)
        if self.n_memory:
            return (z, z.copy(), empty_memory(batch))
        return (z, z.copy())

    def _with_memory(self, x: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        """``x`` (``B x T x D``) with the instruction memory appended when the model has
        one, and the memory's state after it (``()`` without)."""
        if not self.n_memory:
            return x, ()
        if len(state) != 3 or state[2].shape != (x.shape[0], ENCODING_SIZE + 1):
            raise ModelError(
                f"{self.name}: a model with instruction memory needs a state of three arrays, "
                f"the last {x.shape[0]} x {ENCODING_SIZE + 1}"
            )
        aug, mem = memory_inputs(x, state[2], self.spec.dt_s)
        return aug, (mem,)

    def _norm_in(self, x: np.ndarray) -> np.ndarray:
        x = x.astype(np.float32, copy=True)
        x[..., :STEP_SIZE] = (x[..., :STEP_SIZE] - self.in_mean) / self.in_std
        return x

    def _denorm_out(self, y: np.ndarray) -> np.ndarray:
        return np.asarray(y, dtype=np.float64) * self.out_std + self.out_mean

    def cells(self) -> list[nn.LSTMCell]:
        """One ``LSTMCell`` per layer sharing the LSTM's weights (fast single steps)."""
        if self._cells is None:
            cells = []
            for i in range(self.config.layers):
                c = nn.LSTMCell(
                    self.net.lstm.input_size if i == 0 else self.config.hidden, self.config.hidden
                )
                c.weight_ih = getattr(self.net.lstm, f"weight_ih_l{i}")
                c.weight_hh = getattr(self.net.lstm, f"weight_hh_l{i}")
                c.bias_ih = getattr(self.net.lstm, f"bias_ih_l{i}")
                c.bias_hh = getattr(self.net.lstm, f"bias_hh_l{i}")
                cells.append(c)
            self._cells = cells
        return self._cells

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        # One LSTM step computed feature-major (features x batch), read straight from the
        # nn.LSTM's parameters (nothing cached: training and loading need no care). A
        # layer's gates are one product ``[W_ih, b_ih + b_hh, W_hh] @ [x; 1; h]`` giving a
        # ``4H x B`` block whose gates are contiguous runs of rows, so the activations run
        # in place on contiguous memory. The new state is returned as batch-first views of
        # ``layers x hidden x batch`` arrays; a state in that layout (the one a previous
        # step returned) is read without a copy, any other one is copied once. Inputs in
        # Fortran order (``x^T`` contiguous, as rollouts build them) are read without a
        # transposition; the prediction is a Fortran-ordered ``B x 3`` array.
        x = self.check_inputs(inputs)
        b = x.shape[0]
        hh, layers = self.config.hidden, self.config.layers
        if self.n_memory:
            xm, mem = self._with_memory(x[:, None], state)
            x = xm[:, 0]
        else:
            mem = ()
        if len(state) != 2 + len(mem):
            raise ModelError(f"{self.name}: the state must be {2 + len(mem)} arrays")
        h0, c0 = state[:2]
        if h0.shape != (b, layers, hh) or c0.shape != (b, layers, hh):
            raise ModelError(
                f"{self.name}: the state must be two {b} x {layers} x {hh} arrays, not "
                f"{' and '.join('x'.join(map(str, s.shape)) for s in state[:2])}"
            )
        h0t = np.ascontiguousarray(h0.transpose(1, 2, 0), dtype=np.float32)  # L x H x B
        c0t = np.ascontiguousarray(c0.transpose(1, 2, 0), dtype=np.float32)
        h_new = np.empty((layers, hh, b), dtype=np.float32)
        c_new = np.empty((layers, hh, b), dtype=np.float32)
        below = x.T  # the layer's input, features x batch
        with torch.inference_mode():
            for i in range(layers):
                n_in = below.shape[0]
                xh = np.empty((n_in + 1 + hh, b), dtype=np.float32)
                xh[:n_in] = below
                if i == 0:  # the previous step's standardization (as _norm_in)
                    xh[:STEP_SIZE] -= self.in_mean[:, None]
                    xh[:STEP_SIZE] /= self.in_std[:, None]
                xh[n_in] = 1.0
                xh[n_in + 1 :] = h0t[i]
                g = torch.mm(self._step_weights(i), torch.from_numpy(xh))
                lstm_cell(
                    g.view(4, hh, b),
                    torch.from_numpy(c0t[i]),
                    torch.from_numpy(h_new[i]),
                    torch.from_numpy(c_new[i]),
                )
                below = h_new[i]
            head = self.net.head
            y = torch.addmm(head.bias[:, None], head.weight, torch.from_numpy(below))  # 3 x B
        new = (h_new.transpose(2, 0, 1), c_new.transpose(2, 0, 1), *mem)
        return self._denorm_out(y.numpy().T), new

    def _step_weights(self, i: int) -> torch.Tensor:
        """Layer ``i``'s ``[W_ih, b_ih + b_hh, W_hh]`` for :meth:`step`, kept while its
        parameters are the same tensors, unmodified (a tensor's version counter moves with
        every in-place change: an optimizer step, ``load_state_dict``)."""
        lstm = self.net.lstm
        ps = [getattr(lstm, f"{k}_l{i}") for k in ("weight_ih", "bias_ih", "bias_hh", "weight_hh")]
        key = tuple((id(q), q._version) for q in ps)
        cache = self.__dict__.setdefault("_weights", {})  # (absent from older pickles)
        hit = cache.get(i)
        if hit is not None and hit[0] == key:
            return hit[2]
        with torch.no_grad():
            w = torch.cat([ps[0], (ps[1] + ps[2])[:, None], ps[3]], dim=1)
        cache[i] = (key, ps, w)  # the parameters kept: their identities stay theirs
        return w

    def __getstate__(self) -> dict[str, Any]:
        # copies and pickles leave the step weights behind (their keys hold identities)
        state = self.__dict__.copy()
        state["_weights"] = {}
        return state

    def predict_sequence(
        self, inputs: np.ndarray, state: State | None = None
    ) -> tuple[np.ndarray, State]:
        b, t = inputs.shape[:2]
        st = self.initial_state(b) if state is None else state
        if t == 0:
            return np.zeros((b, 0, STEP_SIZE)), st
        xa, mem = self._with_memory(np.asarray(inputs, dtype=np.float32), st)
        x = torch.from_numpy(self._norm_in(xa))
        h0, c0 = (
            torch.from_numpy(np.ascontiguousarray(s)).transpose(0, 1).contiguous() for s in st[:2]
        )
        with torch.inference_mode():
            y, (h, c) = self.net(x, (h0, c0))
        new = (
            h.transpose(0, 1).contiguous().numpy(),
            c.transpose(0, 1).contiguous().numpy(),
            *mem,
        )
        return self._denorm_out(y.numpy()), new

    def warmup(self, inputs: np.ndarray, state: State | None = None) -> State:
        return self.predict_sequence(inputs, state)[1]

    # ------------------------------------------------------------------ training
    def fit(
        self, data: TransitionSet, *, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, Any]:
        self.spec.require(data.spec, what=f"model {self.name!r}")
        xs, ys = _sequences(data, self.space)
        if not xs:
            raise ModelError(f"{self.name}: no segment with two steps or more to learn from")
        allx = np.concatenate(xs)[:, :STEP_SIZE]
        ally = np.concatenate(ys)
        self.in_mean, self.in_std = _mean_std(allx)
        self.out_mean, self.out_std = _mean_std(ally)
        return self.train_on(xs, ys, self.config.n_updates, progress=progress)

    def train_on(
        self,
        xs: list[np.ndarray],
        ys: list[np.ndarray],
        n_updates: int,
        *,
        lr: float | None = None,
        optimizer: torch.optim.Optimizer | None = None,
        progress: Callable[[int, int], None] | None = None,
        seed: int | None = None,
    ) -> dict[str, Any]:
        """``n_updates`` SGD updates on chunks of the given sequences (already-set
        normalization); returns losses and time. Used by fit and by adaptation."""
        cfg = self.config
        t0 = time.perf_counter()
        cx, cy, cm = _chunks(xs, ys, cfg.tbptt_steps)
        if self.n_memory:  # each chunk from no word heard, as from the zero state
            cx = memory_inputs(cx, empty_memory(len(cx)), self.spec.dt_s)[0]
        cx = self._norm_in(cx)
        cy = ((cy - self.out_mean) / self.out_std).astype(np.float32)
        tx, ty, tm = torch.from_numpy(cx), torch.from_numpy(cy), torch.from_numpy(cm)
        opt = optimizer or torch.optim.SGD(
            self.net.parameters(),
            lr=cfg.lr if lr is None else lr,
            momentum=cfg.momentum,
            weight_decay=cfg.weight_decay,
        )
        rng = np.random.default_rng(cfg.seed if seed is None else seed)
        losses: list[float] = []
        self.net.train()
        for u in range(n_updates):
            idx = torch.from_numpy(rng.integers(0, len(cx), size=min(cfg.batch, len(cx))))
            pred, _ = self.net(tx[idx])
            loss = masked_mse(pred, ty[idx], tm[idx])
            if cfg.rollout_weight > 0:
                loss = loss + cfg.rollout_weight * self._free_run_loss(tx[idx], ty[idx], tm[idx])
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.net.parameters(), cfg.clip_norm)
            opt.step()
            losses.append(loss.item())
            if progress is not None:
                progress(u + 1, n_updates)
        self.net.eval()
        k = max(1, len(losses) // 10)
        return {
            "n_updates": n_updates,
            "n_chunks": len(cx),
            "loss_first": float(np.mean(losses[:k])) if losses else None,
            "loss_last": float(np.mean(losses[-k:])) if losses else None,
            "seconds": time.perf_counter() - t0,
        }

    def _free_run_loss(self, x: torch.Tensor, y: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        """The rollout loss of :attr:`LSTMConfig.rollout_weight` on normalized chunks
        ``x`` (``C x T x D'``), targets ``y`` (``C x T x 3``) and mask ``m`` (``C x T``):
        the mean squared distance [m^2] of the free-run poses from the true ones, both
        integrated from one pose after ``rollout_warm_steps`` teacher-forced steps (the
        surroundings and words stay as observed, as :func:`~pingnav.dynamics.rollout.
        free_run_sq_error` holds them)."""
        w, dt = self.config.rollout_warm_steps, self.spec.dt_s
        _, hc = self.net(x[:, :w])
        out_m, out_s = torch.from_numpy(self.out_mean), torch.from_numpy(self.out_std)
        in_m, in_s = torch.from_numpy(self.in_mean), torch.from_numpy(self.in_std)
        prev = x[:, w, :STEP_SIZE]
        zero = torch.zeros(x.shape[0])
        p = {"x": zero, "y": zero, "b": zero}
        q = {"x": zero, "y": zero, "b": zero}
        err = torch.zeros(x.shape[0])
        for j in range(w, x.shape[1]):
            inp = torch.cat([prev, x[:, j, STEP_SIZE:]], dim=1)[:, None]
            yj, hc = self.net(inp, hc)
            out = yj[:, 0] * out_s + out_m
            true = y[:, j] * out_s + out_m
            p = _integrate(self.space, out, p, dt)
            q = _integrate(self.space, true, q, dt)
            err = err + m[:, j] * ((p["x"] - q["x"]) ** 2 + (p["y"] - q["y"]) ** 2)
            prev = (out - in_m) / in_s
        n = m[:, w:].sum().clamp_min(1.0)
        return err.sum() / n

    # ------------------------------------------------------------------ (de)serialization
    def config_dict(self) -> dict[str, Any]:
        return asdict(self.config)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {f"net/{k}": v.detach().cpu().numpy() for k, v in self.net.state_dict().items()}
        out.update(
            in_mean=self.in_mean, in_std=self.in_std, out_mean=self.out_mean, out_std=self.out_std
        )
        return out

    @classmethod
    def from_arrays(
        cls, spec: FeatureSpec, config: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> DynamicsModel:
        m = cls.create(spec, **config)
        sd = {
            k[4:]: torch.from_numpy(np.array(v)) for k, v in arrays.items() if k.startswith("net/")
        }
        try:
            m.net.load_state_dict(sd)
        except RuntimeError as e:
            raise ValueError(str(e).splitlines()[0]) from None
        for k in ("in_mean", "in_std", "out_mean", "out_std"):
            setattr(m, k, np.asarray(arrays[k], dtype=np.float32))
        return m


class LSTMReparam(LSTMModel):
    """LSTM on the reparameterized state ``[rho, beta_dot, alpha_dot]``."""

    name = "lstm_reparam"

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> LSTMModel:
        return cls(spec, "reparam", replace(PERSON_SPECIFIC, **config))


class LSTMVelocity(LSTMModel):
    """LSTM on velocities ``[x_dot, y_dot, alpha_dot]``."""

    name = "lstm_velocity"

    @classmethod
    def create(cls, spec: FeatureSpec, **config: Any) -> LSTMModel:
        return cls(spec, "velocity", replace(PERSON_SPECIFIC, **config))


def _sequences(data: TransitionSet, space: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    xs, ys = [], []
    for seg in data:
        if seg.n_steps >= 2:
            xs.append(step_inputs(seg, space))
            ys.append(seg.steps(space)[1:].astype(np.float32))
    return xs, ys


def lstm_cell(g4: torch.Tensor, c0: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> None:
    """One LSTM cell step on pre-activation gates ``g4`` (``... x 4 x H x B``,
    feature-major, PyTorch's gate order: input, forget, cell, output; overwritten) and the
    previous cell state ``c0`` (``... x H x B``): the new cell state into ``c``, the new
    hidden state into ``h``. The one cell of the LSTM's step, the weighted experts'
    stacked step and the batched planner's executor (inference only: tensors without
    gradients). The tanh is NumPy's, on views of the same memory: this machine's PyTorch
    CPU tanh costs ten times its sigmoid (about 2 ns against 0.2 ns per value), NumPy's
    vectorized one about as much as the sigmoid; the two agree to float32 rounding."""
    g4[..., :2, :, :].sigmoid_()
    gi, gf, gc, go = g4.unbind(-3)
    cell = gc.numpy()
    np.tanh(cell, out=cell)
    go.sigmoid_()
    torch.mul(gf, c0, out=c)
    c.addcmul_(gi, gc)
    np.tanh(c.numpy(), out=h.numpy())
    h.mul_(go)


def _integrate(
    space: str, step: torch.Tensor, p: dict[str, torch.Tensor], dt: float
) -> dict[str, torch.Tensor]:
    """The pose ``p`` (``x``, ``y`` and, in the reparameterized space, the velocity
    direction ``b``) after the steps ``step`` (``C x 3``), as
    :func:`~pingnav.dynamics.rollout.integrate_step` integrates them (differentiable)."""
    if space == "reparam":
        b = p["b"] + step[:, 1] * dt
        d = torch.relu(step[:, 0]) * dt
        return {"x": p["x"] + d * torch.cos(b), "y": p["y"] + d * torch.sin(b), "b": b}
    return {"x": p["x"] + step[:, 0] * dt, "y": p["y"] + step[:, 1] * dt, "b": p["b"]}


def masked_mse(pred: torch.Tensor, ty: torch.Tensor, tm: torch.Tensor) -> torch.Tensor:
    """Mean squared error of ``pred`` against ``ty`` (``C x T x 3``) over the steps of
    mask ``tm`` (``C x T``; at least one step counted)."""
    return (((pred - ty) ** 2).mean(-1) * tm).sum() / tm.sum().clamp_min(1.0)


def _mean_std(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = a.mean(axis=0).astype(np.float32)
    s = a.std(axis=0).astype(np.float32)
    return m, np.where(s > 1e-6, s, 1.0).astype(np.float32)


def _chunks(
    xs: list[np.ndarray], ys: list[np.ndarray], length: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half-overlapping chunks of ``length`` steps (shorter sequences padded, masked)."""
    d = xs[0].shape[1]
    hop = max(1, length // 2)
    cx, cy, cm = [], [], []
    for x, y in zip(xs, ys, strict=True):
        n = len(x)
        starts = list(range(0, max(n - length, 0) + 1, hop))
        if n > length and starts[-1] != n - length:
            starts.append(n - length)
        for s in starts:
            e = min(s + length, n)
            px = np.zeros((length, d), dtype=np.float32)
            py = np.zeros((length, STEP_SIZE), dtype=np.float32)
            pm = np.zeros(length, dtype=np.float32)
            px[: e - s], py[: e - s], pm[: e - s] = x[s:e], y[s:e], 1.0
            cx.append(px)
            cy.append(py)
            cm.append(pm)
    return np.stack(cx), np.stack(cy), np.stack(cm)
