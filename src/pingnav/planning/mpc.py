"""Instruction planning by model-predictive control (paper Sec. 3.3, Eq. 6).

Random shooting with time shifting: each decision scores ``n_candidates`` instruction
sequences of ``horizon_steps`` (40 x 0.5 s = 20 s by default):

1. the sequence the current default policy would produce (given by the caller, e.g.
   NavCog's instruction now and silence after it);
2. the previous decision's best sequence shifted by one step (silence appended; none
   after a skipped decision);
3. random sequences, drawn in one of two ways (``sampling``):

   - ``perturb`` (the default): random re-timings of the default policy's sequence. Each
     of its instructions moves by a uniform random shift of up to ``max_shift_steps``
     either way (earlier or later), is dropped with probability ``p_drop``, and with
     probability ``p_extra`` a sample also gets one instruction drawn uniformly from
     ``random_actions`` at a random free step. The samples stay near what the walker's
     data were recorded under (NavCog's instructions), where the learned model is
     trustworthy; a model's errors far from its data cannot then talk the planner into
     instructions no walker needs (with uniform sampling it did: see
     ``docs/planning.md``). When the default sequence is silent throughout, samples are
     drawn as with ``uniform``.
   - ``uniform``: at every step where no speech is playing, an instruction is drawn with
     probability ``p_instruction`` (uniformly from ``random_actions``: by default the
     vocabulary without silence), and the steps its utterance lasts stay silent.
4. with ``extra_words`` (none by default), one sequence per word: the word at the first
   free step, then the default's sequence (heading corrections the rules would not give).

Every candidate obeys the speech constraint (no instruction while one plays, including the
one playing now). All candidates are rolled out in one batch through the dynamics model
from the same warm state, each distinct prefix of them once
(:func:`pingnav.planning.batch.rollout_tree`: poses by ``integrate``, surroundings
recomputed along each rollout), the rewards of the predicted
poses are summed (``gamma = 1`` by default), and the first instruction of the best
sequence is returned, unless it beats the default policy's sequence by less than
``default_margin``. A decision where no candidate speaks at the first step is silence
without any rollout (``skip_silent_now``). The planner knows nothing of buildings: the
reward and the surroundings come in as functions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pingnav.dynamics.base import DynamicsModel
from pingnav.dynamics.rollout import Cursor, FeaturesFn
from pingnav.mdp.vocabulary import check_extra_words, index_of
from pingnav.planning.batch import (
    StepHandle,
    Steps,
    drive,
    prepare,
    rollout_tree,
    to_executor_state,
)

EXTRA_WHERE = ("anywhere", "straights")
"""Where the MPC offers its extra words (:attr:`MPCConfig.extra_where`)."""

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``(x, y, heading_rad, floor)`` of ``C x L`` predicted poses (floor per candidate) ->
``C x L`` rewards."""


@dataclass(frozen=True)
class MPCConfig:
    """Random-shooting MPC."""

    horizon_steps: int = 40
    """Planning horizon L [steps] (40 x 0.5 s = 20 s)."""
    n_candidates: int = 128
    """Instruction sequences scored per decision."""
    p_instruction: float = 0.08
    """Per free step, the chance that a random candidate starts an instruction."""
    gamma: float = 1.0
    """Discount of future rewards (the paper: 1)."""
    sampling: str = "perturb"
    """How random candidates are drawn: ``perturb`` (re-timings of the default sequence)
    or ``uniform`` (see the module docstring)."""
    max_shift_steps: int = 6
    """``perturb``: the largest shift of an instruction, either way [steps]."""
    p_drop: float = 0.15
    """``perturb``: the chance that an instruction of the default sequence is left out."""
    p_extra: float = 0.0
    """``perturb``: the chance that a sample gets one extra random instruction (0 by
    default: on validation walkers, seed 1000, 0.25 gave lower rewards and more
    unarrived walks than 0; ``docs/planning.md``)."""
    member_tolerance: float = 0.05
    """Weighted-experts members whose outputs, all together, can change a normalized
    prediction by at most this much per step are not rolled out
    (:func:`pingnav.planning.batch.prepare`); 0: every member, exact. Under the free-run
    combiner (``SchemeConfig.combiner_rule = "rollout"``) an adapted user's weights
    gather on a few members: at 0.05 about 2 of 10 are stepped, a PING decision costs
    about a third less, and on validation walkers (seeds 1000 and 1001) no metric moved
    beyond its 95% interval (``docs/engine.md``)."""
    skip_silent_now: bool = True
    """When no candidate speaks at the first step, the action is silence whatever the
    rollouts would score: they are skipped, and the next decision has no previous plan to
    shift (it would be about the next decision's own default). About half of PING's
    decisions are of this kind (the default's next word more than ``max_shift_steps``
    away). Where that is certain from the default's first ``max_shift_steps + 1`` steps
    (:meth:`MPCPlanner.silent_now_certain`), the agent stops computing the default there
    (:meth:`MPCPlanner.skip`); every decision takes one random stream
    (:meth:`MPCPlanner.decision_rng`), so that makes no difference to any decision.
    False: every decision is rolled out (the reference; ``docs/engine.md``)."""
    default_margin: float = 2.0
    """The default policy's sequence is kept unless another candidate's predicted return
    beats it by this much (reward units: 1 = one step of -1). A model's small errors then
    cannot talk the planner into instructions the walker does not need."""
    extra_words: tuple[str, ...] = ()
    """Vocabulary words (:data:`~pingnav.mdp.vocabulary.EXTRA_WORD_NAMES`) that each get
    one candidate at every decision: the word said at the first free step, then the
    default's sequence (what overlaps it left out).
    Words the rules would not say now, e.g. ``("slight_left", "slight_right")``: heading
    corrections; none by default (re-timings only)."""
    extra_where: str = "anywhere"
    """Where the ``extra_words`` candidates are offered: ``"anywhere"``, at every decision;
    ``"straights"``, only where the exploring guide gives its corrections (a straight
    stretch, :attr:`~pingnav.planning.exploring.ExploreConfig.min_leg_left_m` or more
    before the leg's end, :attr:`~pingnav.planning.exploring.ExploreConfig.add_gap_s`
    after the last word): a model trained on that guide's data has seen corrections only
    there. The agent tells the planner (:attr:`MPCPlanner.extra_allowed`)."""

    def __post_init__(self) -> None:
        if self.horizon_steps < 1 or self.n_candidates < 3 + len(self.extra_words):
            raise ValueError(
                f"horizon_steps must be >= 1 and n_candidates >= {3 + len(self.extra_words)}"
            )
        check_extra_words(self.extra_words)
        if self.extra_where not in EXTRA_WHERE:
            raise ValueError(f"extra_where must be one of {', '.join(EXTRA_WHERE)}")
        if not 0.0 <= self.p_instruction <= 1.0 or not 0.0 < self.gamma <= 1.0:
            raise ValueError("p_instruction must be in [0, 1] and gamma in (0, 1]")
        if self.sampling not in ("perturb", "uniform"):
            raise ValueError(f"sampling must be 'perturb' or 'uniform', not {self.sampling!r}")
        if self.max_shift_steps < 0 or not (0 <= self.p_drop <= 1 and 0 <= self.p_extra <= 1):
            raise ValueError("max_shift_steps must be >= 0 and p_drop, p_extra in [0, 1]")
        if not (math.isfinite(self.member_tolerance) and self.member_tolerance >= 0):
            raise ValueError(
                f"member_tolerance must be finite and >= 0, not {self.member_tolerance}"
            )


@dataclass
class Decision:
    """One MPC decision and what it cost."""

    action: int
    """Index into the vocabulary of the instruction to give now (0 = silence)."""
    best_return: float
    sequence: np.ndarray
    returns: np.ndarray
    seconds: dict[str, float] = field(default_factory=dict)
    """Wall time of its parts [s] (meaningful when it decided alone)."""
    predicted_pose: np.ndarray | None = None
    """``(L+1) x 3``: the model's prediction of the walker (x, y, heading) under the
    chosen sequence, from the pose it decided at."""
    rows: int = 0
    """Model rows stepped for its rollouts (distinct candidate prefixes, summed over the
    horizon; at most ``C x L``)."""
    skipped: bool = False
    """No candidate spoke at the first step, so nothing was rolled out
    (``MPCConfig.skip_silent_now``): ``best_return`` is NaN, ``returns`` empty and
    ``predicted_pose`` None."""
    fallback: bool = False
    """The answer was due before the planning was done (:meth:`MPCPlanner.fallback`):
    the action is the default policy's of the moment, nothing was scored."""


class MPCPlanner:
    """Plans over a vocabulary of instructions (``vocab``: V x 27 encodings, row 0 silence;
    ``durations_steps``: V, how many steps each utterance occupies the speaker)."""

    def __init__(
        self,
        model: DynamicsModel,
        vocab: np.ndarray,
        durations_steps: np.ndarray,
        reward_fn: RewardFn,
        features_fn: FeaturesFn | None,
        config: MPCConfig,
        rng: np.random.Generator,
        *,
        random_actions: np.ndarray | None = None,
    ) -> None:
        if vocab.ndim != 2 or len(vocab) != len(durations_steps) or len(vocab) < 2:
            raise ValueError("vocab must be V x 27 with V durations, V >= 2")
        self.model = model
        self.vocab = np.asarray(vocab, dtype=np.float32)
        self.dur = np.maximum(np.asarray(durations_steps, dtype=np.int64), 1)
        self.dur[0] = 0
        self.reward_fn = reward_fn
        self.features_fn = features_fn
        self.config = config
        self.rng = rng
        self.draws = 0
        """Random streams taken so far (:meth:`decision_rng`)."""
        self.extra_allowed = True
        """Whether this decision offers the ``extra_words`` candidates (set by the agent
        before each decision under ``extra_where="straights"``)."""
        self.previous: np.ndarray | None = None
        self.discount = config.gamma ** np.arange(config.horizon_steps)
        self.random_actions = (
            np.arange(1, len(self.vocab))
            if random_actions is None
            else np.asarray(random_actions, dtype=np.int64)
        )

    def reset(self) -> None:
        self.previous = None

    # ------------------------------------------------------------------ candidates
    def sanitize(self, seq: np.ndarray, busy_steps: int) -> np.ndarray:
        """``seq`` with every instruction that would overlap speech replaced by silence."""
        out = np.array(seq, dtype=np.int64)
        free_at = int(busy_steps)
        for j in range(len(out)):
            if out[j] == 0:
                continue
            if j < free_at:
                out[j] = 0
            else:
                free_at = j + int(self.dur[out[j]])
        return out

    def random_sequences(
        self, n: int, busy_steps: int, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """``n x L`` random candidates obeying the speech constraint, drawn from ``rng``
        (default: the planner's own)."""
        cfg = self.config
        g = self.rng if rng is None else rng
        length = cfg.horizon_steps
        draws = g.random((n, length)) < cfg.p_instruction
        picks = self.random_actions[g.integers(0, len(self.random_actions), size=(n, length))]
        seqs = np.where(draws, picks, 0)
        seqs[:, : max(0, min(busy_steps, length))] = 0
        # drop instructions that start while an earlier one still plays
        for j in range(length):
            col = seqs[:, j]
            on = col > 0
            if not on.any():
                continue
            ends = j + self.dur[col[on]]
            rows = np.nonzero(on)[0]
            for r, e in zip(rows.tolist(), ends.tolist(), strict=True):
                seqs[r, j + 1 : min(e, length)] = 0
        return seqs

    def perturbed_sequences(
        self,
        n: int,
        busy_steps: int,
        default: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """``n x L`` random re-timings of ``default`` (see ``sampling`` in the module
        docstring), obeying the speech constraint, drawn from ``rng`` (default: the
        planner's own)."""
        cfg = self.config
        g = self.rng if rng is None else rng
        length = cfg.horizon_steps
        pos = np.nonzero(default[:length])[0]
        acts = default[pos]
        lo = min(max(busy_steps, 0), length - 1)
        shift = g.integers(-cfg.max_shift_steps, cfg.max_shift_steps + 1, (n, len(pos)))
        keep = g.random((n, len(pos))) >= cfg.p_drop
        extra = g.random(n) < cfg.p_extra
        extra_at = g.integers(lo, length, n)
        extra_act = self.random_actions[g.integers(0, len(self.random_actions), n)]
        seqs = np.zeros((n, length), dtype=np.int64)
        at = np.clip(pos[None, :] + shift, lo, length - 1)
        rows = np.arange(n)
        for k in range(len(pos)):  # earlier instructions win a shared step
            put = keep[:, k] & (seqs[rows, at[:, k]] == 0)
            seqs[rows[put], at[put, k]] = acts[k]
        put = extra & (seqs[rows, extra_at] == 0)
        seqs[rows[put], extra_at[put]] = extra_act[put]
        return self.sanitize_batch(seqs, busy_steps)

    def sanitize_batch(self, seqs: np.ndarray, busy_steps: int) -> np.ndarray:
        """:meth:`sanitize` of every row of ``seqs`` (``n x L``) at once."""
        out = np.array(seqs, dtype=np.int64)
        free_at = np.full(len(out), int(busy_steps))
        for j in range(out.shape[1]):
            col = out[:, j]
            on = col > 0
            if not on.any():
                continue
            blocked = on & (j < free_at)
            out[blocked, j] = 0
            start = on & ~blocked
            free_at[start] = j + self.dur[col[start]]
        return out

    def candidates(
        self,
        busy_steps: int,
        default: np.ndarray | None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """``C x L`` sequences: the default policy's first (silence when there is none),
        then the shifted previous best, all silence, and random ones (drawn from ``rng``,
        default: the planner's own)."""
        cfg = self.config
        length = cfg.horizon_steps
        d = np.zeros(length, dtype=np.int64)
        if default is not None:
            d[: min(len(default), length)] = np.asarray(default)[:length]
        rows = [self.sanitize(d, busy_steps)]
        if self.previous is not None:
            shifted = np.concatenate([self.previous[1:], [0]])
            rows.append(self.sanitize(shifted, busy_steps))
        rows.append(np.zeros(length, dtype=np.int64))  # silence throughout
        first = min(max(int(busy_steps), 0), length - 1)
        extra = cfg.extra_words if self.extra_allowed else ()
        for name in extra:  # the word at the first free step, then the default
            row = rows[0].copy()
            row[first] = index_of(name)
            rows.append(self.sanitize(row, busy_steps))
        n_rand = cfg.n_candidates - len(rows)
        if cfg.sampling == "perturb" and rows[0].any():
            rand = self.perturbed_sequences(n_rand, busy_steps, rows[0], rng)
        else:
            rand = self.random_sequences(n_rand, busy_steps, rng)
        return np.concatenate([np.stack(rows), rand])

    # ------------------------------------------------------------------ decide
    def silent_now_certain(self, head: np.ndarray) -> bool:
        """Whether no candidate can speak at the first step (the speaker free now)
        whatever the default policy's sequence holds after ``head`` (its first steps) and
        whatever is drawn: with ``skip_silent_now``, the decision can then be skipped
        before the rest of the default is computed (:meth:`skip`). True when ``head``
        covers the first ``max_shift_steps + 1`` steps and is silent there, the shifted
        previous plan is silent at its first step, and the random candidates are
        re-timings of the default without extra instructions (``perturb`` sampling,
        ``p_extra`` 0, no ``extra_words``). The caller must not plan when the default is
        silent throughout (``uniform`` candidates are drawn then; the agent stays
        silent)."""
        cfg = self.config
        reach = min(cfg.max_shift_steps + 1, cfg.horizon_steps)
        return (
            cfg.skip_silent_now
            and cfg.sampling == "perturb"
            and cfg.p_extra == 0.0
            and not (cfg.extra_words and self.extra_allowed)
            and len(head) >= reach
            and not np.asarray(head[:reach]).any()
            and (self.previous is None or len(self.previous) < 2 or self.previous[1] == 0)
        )

    def decision_rng(self) -> np.random.Generator:
        """The random stream of one decision: a generator seeded by one draw from the
        planner's own. Every decision takes one, whether it draws candidates or is
        skipped (:meth:`skip`), so the planner's stream moves on by one draw a decision
        whatever the decision computed: a decision skipped before its default was
        complete leaves the next decisions' candidates as they would have been."""
        self.draws += 1
        return np.random.default_rng(int(self.rng.integers(0, 2**63 - 1)))

    def skip(self, head: np.ndarray) -> Decision:
        """A decision that is silence without rollouts: the one :meth:`silent_now_certain`
        makes certain, or one whose default is silent throughout (the agent does not plan
        then). Its random stream is taken and left unused (:meth:`decision_rng`), and
        the next decision has no previous plan, as after a skip in :meth:`decide_steps`.
        ``sequence``: ``head`` (the default's steps known) padded with silence."""
        self.decision_rng()
        seq = np.zeros(self.config.horizon_steps, dtype=np.int64)
        k = min(len(head), len(seq))
        seq[:k] = np.asarray(head)[:k]
        return self._skipped(seq, 0.0)

    def fallback(self, action: int, *, drawn: bool) -> Decision:
        """A decision whose answer was due before its planning was done: ``action`` (the
        default policy's of the moment) without scores. The next decision has no previous
        plan, as after a skip. ``drawn``: whether the interrupted decision already took its
        random stream (:meth:`decision_rng`); else it is taken now, one per decision."""
        if not drawn:
            self.decision_rng()
        self.previous = None
        seq = np.zeros(self.config.horizon_steps, dtype=np.int64)
        seq[0] = action
        return Decision(
            action=int(action),
            best_return=math.nan,
            sequence=seq,
            returns=np.zeros(0),
            fallback=True,
        )

    def _skipped(self, sequence: np.ndarray, candidates_s: float) -> Decision:
        """A skipped decision (silence, nothing rolled out) over ``sequence``; the next
        decision has no previous plan (the default shifted would be about its own)."""
        self.previous = None
        return Decision(
            action=0,
            best_return=math.nan,
            sequence=sequence,
            returns=np.zeros(0),
            seconds={
                "candidates": candidates_s,
                "rollout": 0.0,
                "reward": 0.0,
                "total": candidates_s,
            },
            skipped=True,
        )

    def decide(
        self, cursor: Cursor, *, busy_steps: int = 0, default: np.ndarray | None = None
    ) -> Decision:
        """The instruction to give now from the walker's warm ``cursor`` (batch of 1).

        ``busy_steps``: steps until the utterance playing now ends; ``default``: the
        default policy's sequence (vocabulary indices).
        """
        return drive(self.decide_steps(cursor, busy_steps=busy_steps, default=default))

    def decide_steps(
        self,
        cursor: Cursor,
        *,
        busy_steps: int = 0,
        default: np.ndarray | None = None,
        handle: StepHandle | None = None,
    ) -> Steps[Decision]:
        """:meth:`decide` as requests (:mod:`pingnav.planning.batch`), for planners that
        decide together; ``handle``: the model's, when the caller made one already
        (``cursor.state`` then in the executor's layout)."""
        t0 = time.perf_counter()
        seqs = self.candidates(busy_steps, default, self.decision_rng())
        if self.config.skip_silent_now and not seqs[:, 0].any():  # silence now, whatever
            return self._skipped(seqs[0].copy(), time.perf_counter() - t0)
        c = len(seqs)
        handle = handle or prepare(self.model, member_tolerance=self.config.member_tolerance)
        cur = Cursor(
            to_executor_state(handle, cursor.state),
            cursor.last_step,
            cursor.pose,
            cursor.beta,
            cursor.floor,
            cursor.features,
        )
        t1 = time.perf_counter()
        tree = yield from rollout_tree(handle, cur, seqs, self.vocab, self.features_fn)
        t2 = time.perf_counter()
        p = tree.pose[:, 1:]
        r = self.reward_fn(p[..., 0], p[..., 1], p[..., 2], np.repeat(cursor.floor[:1], c))
        ret = (r * self.discount[None, : r.shape[1]]).sum(axis=1)
        best = int(np.argmax(ret))
        if ret[best] - ret[0] < self.config.default_margin:  # row 0: the default policy
            best = 0
        self.previous = seqs[best]
        t3 = time.perf_counter()
        return Decision(
            action=int(seqs[best, 0]),
            best_return=float(ret[best]),
            sequence=seqs[best].copy(),
            returns=ret,
            seconds={
                "candidates": t1 - t0,
                "rollout": t2 - t1,
                "reward": t3 - t2,
                "total": t3 - t0,
            },
            rows=tree.rows,
            predicted_pose=tree.pose[best].copy(),
        )
