"""Bounds of the planner: MPC over the true simulator of the walker (``mpc_oracle``) and
the grid of NavCog timings the timing baselines choose from.

:class:`OraclePlanner` is a policy that guides one :class:`~pingnav.engine.walk.GuidedWalk`
(:meth:`OraclePlanner.attach`) as the PING agent's MPC would with a perfect model. NavCog's
rules run inside it (a :class:`_Guide`: the rules, plus the words the planner has moved).
Every ``decide_every_s``, when no speech plays, it rolls the walk out ``horizon_s`` ahead
with copies of the real walk (:meth:`GuidedWalk.copy`: walker, sensors, localizer and
speech as they are now, the noise re-seeded from the planner's own streams, never the
real walk's), ``replicates`` per candidate (the same replicate seeds for every candidate:
common random numbers), the rules guiding each copy after the candidate's first tick.
The candidates, like MPC's re-timings of NavCog's sequence:

- ``default``: what the rules say now;
- ``hold`` (when the rules speak now): the rules' word of now is held back (said at the
  next decision by default, held again by a later decision at most ``pending_s``);
- ``say X``: a word X that the rules say in the default rollouts within ``lookahead_s``
  (at most ``max_candidates`` of them, the first ones) is said now; the rules' later
  utterance of the same vocabulary word is then dropped (within ``suppress_s``);
- ``say W`` for each vocabulary word W of ``extra_words`` (none by default; for example
  ``("slight_left", "slight_right")``, heading corrections): a word the rules would not
  say, said now, which widens what the planner may say beyond re-timings.

Each rollout is scored with :class:`~pingnav.mdp.reward.RouteReward` on the copy's *true*
poses every 0.5 s (0 after arriving); the best mean return is taken when it beats the
default's by more than ``margin``.

What the copies know (:class:`OracleConfig`): by default everything, the walker where it
truly is. With ``start="belief"`` each replicate's copy has its walker moved
(:meth:`~pingnav.walkers.walker.Walker.translate`) to a position drawn by weight from the
localizer's particles on the estimate's floor, from the replicate's own stream (the same
draw for every candidate), and the reward's waypoint follows the estimate: the planner
knows where the walker is only as the localizer does. The copies still carry the
walker's true heading and internal state (a turn, a pause, a reaction under way), a
decision is the rules' default where the estimate's floor is not the walker's, and a
copy whose draws all land where the walker cannot stand stays at the true position
(``belief_misses``). With ``person="typical"`` the copies walk as the study
population's typical cane user (:func:`~pingnav.walkers.profile.central_profile`, put in
the walker's place by :meth:`~pingnav.walkers.walker.Walker.assume_profile`): a perfect
model class that does not know the person. Cost: one decision walks ``(1 + candidates) x
replicates`` copies ``horizon_s`` ahead (about 0.06 s of CPU per 15 s copy).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.mdp.actions import Instruction
from pingnav.mdp.guidance import Observation
from pingnav.mdp.reward import RouteReward
from pingnav.mdp.vocabulary import (
    SILENCE_INDEX,
    check_extra_words,
    index_of,
    instruction_of,
    nearest_index,
)
from pingnav.planning.navcog import NavCogConfig, NavCogPolicy
from pingnav.walkers.profile import central_profile

__all__ = [
    "ORACLE_PERSONS",
    "ORACLE_STARTS",
    "TIMING_GRID",
    "OracleConfig",
    "OraclePlanner",
    "timing_configs",
]

ORACLE_STARTS = ("true", "belief")
"""Where the oracle's copies start (:attr:`OracleConfig.start`)."""
ORACLE_PERSONS = ("own", "typical")
"""Who walks in the oracle's copies (:attr:`OracleConfig.person`)."""

TIMING_GRID: dict[str, tuple[float, ...]] = {
    "turn_lead_s": (1.0, 2.0, 3.0, 4.0),
    "approaching_distance_m": (6.0, 9.0),
}
"""The grid over NavCog's timing parameters that ``navcog_tuned`` and ``oracle_timing``
choose from (fields of :class:`NavCogConfig`; the defaults 2 s and 6 m are in it)."""


def timing_configs(base: NavCogConfig | None = None) -> list[NavCogConfig]:
    """Every configuration of :data:`TIMING_GRID` (over ``base``), in grid order."""
    from dataclasses import replace
    from itertools import product

    base = base or NavCogConfig()
    keys = list(TIMING_GRID)
    out: list[NavCogConfig] = [
        replace(base, **dict(zip(keys, vals, strict=True)))  # type: ignore[arg-type]
        for vals in product(*(TIMING_GRID[k] for k in keys))
    ]
    return out


@dataclass(frozen=True)
class OracleConfig:
    """The oracle planner's budget and rules (see the module docstring)."""

    horizon_s: float = 15.0
    """Each rollout walks this far ahead [s]."""
    replicates: int = 2
    """Noise replicates (copies with fresh streams) per candidate."""
    max_candidates: int = 2
    """Upcoming words of the rules that may be said now, per decision."""
    hold: bool = True
    """Also consider holding back the rules' word of now."""
    decide_every_s: float = 1.0
    """A decision this often at most [s] (only when no speech plays)."""
    lookahead_s: float = 8.0
    """Words the rules say in the default rollouts up to this far ahead may be said now [s]."""
    margin: float = 0.5
    """A candidate replaces the default only when its mean return beats the default's by
    more than this (reward units; the model is true, so the margin only guards against the
    replicates' noise: one 0.5 s step on the path instead of off it)."""
    suppress_s: float = 12.0
    """A word said early drops the rules' own utterance of it for this long [s]."""
    pending_s: float = 8.0
    """A held word is forgotten after this long [s]."""
    warmup_s: float = 0.0
    """The rules alone for this long after the start [s]."""
    extra_words: tuple[str, ...] = ()
    """Vocabulary words (:data:`~pingnav.mdp.vocabulary.EXTRA_WORD_NAMES`) also tried at
    every decision, said now."""
    start: str = "true"
    """Where the copies start: ``"true"``, the walker where it is (the bound of a planner
    that knows the walker and where it is); ``"belief"``, the walker moved to a position
    drawn from the localizer's particles, one draw per replicate (the bound of a planner
    that knows the walker, its heading and state, but, like every real planner, only what
    the localizer knows of where it is). See the module docstring."""
    person: str = "own"
    """Who walks in the copies: ``"own"``, the walker itself (its profile); ``"typical"``,
    the centre of the study's cane population
    (:func:`~pingnav.walkers.profile.central_profile`)
    in its place, as it is now: the bound of a planner whose model is the simulator but
    not this person's (what personalizing a perfect model class could add)."""

    def __post_init__(self) -> None:
        if self.replicates < 1 or self.max_candidates < 0 or self.horizon_s <= 0:
            raise ValueError("replicates >= 1, max_candidates >= 0 and horizon_s > 0")
        if self.person not in ORACLE_PERSONS:
            raise ValueError(f"person {self.person!r} is not one of {', '.join(ORACLE_PERSONS)}")
        if self.start not in ORACLE_STARTS:
            raise ValueError(f"start {self.start!r} is not one of {', '.join(ORACLE_STARTS)}")
        check_extra_words(self.extra_words)


@dataclass
class _Guide:
    """NavCog's rules with the planner's changes: words said early (dropped from the
    rules' later speech) and a held word (said at the next decision by default)."""

    rules: NavCogPolicy
    given: list[tuple[int, float]] = field(default_factory=list)
    held: tuple[Instruction, float] | None = None

    def fork(self) -> _Guide:
        return _Guide(self.rules.fork(), list(self.given), self.held)

    def act(self, obs: Observation, choice: str | Instruction | None, cfg: OracleConfig) -> Any:
        """Instructions now under ``choice`` (``None``: between decisions, ``"default"``,
        ``"hold"`` or a word to say now); the rules' spoken words of now are returned too."""
        out = self.rules.act(obs)
        t = obs.t_s
        self.given = [(i, t0) for i, t0 in self.given if t - t0 <= cfg.suppress_s]
        words = []
        for ins in out:
            k = nearest_index(ins)
            if ins.is_vibration or k == SILENCE_INDEX:
                continue
            hit = next((g for g in self.given if g[0] == k), None)
            if hit is not None:
                self.given.remove(hit)
            else:
                words.append(ins)
        keep = [i for i in out if i.is_vibration or nearest_index(i) == SILENCE_INDEX]
        if self.held is not None and t - self.held[1] > cfg.pending_s:
            self.held = None
        if choice is None:
            return keep + words, words
        if choice == "hold":
            if words:
                self.held = (words[0], t)
            return keep, words
        if isinstance(choice, Instruction):
            if not words or nearest_index(words[0]) != nearest_index(choice):
                self.given.append((nearest_index(choice), t))
            if words and nearest_index(words[0]) != nearest_index(choice):
                self.held = (words[0], t)
            return [*keep, choice], words
        if not words and self.held is not None and not obs.speaking:
            words = [self.held[0]]
            self.held = None
        return keep + words, words


class OraclePlanner:
    """``mpc_oracle``: MPC with copies of the real walk as its model (module docstring).

    ``seed`` roots the rollouts' noise streams (one child per decision and replicate).
    ``decisions`` lists each decision's time, choice, candidate returns and ``total``
    (its wall time [s]); ``rollouts`` counts the copies walked.
    """

    name = "mpc_oracle"

    def __init__(
        self,
        config: OracleConfig | None = None,
        seed: np.random.SeedSequence | None = None,
        rules: NavCogConfig | None = None,
    ) -> None:
        self.config = config or OracleConfig()
        self._seed = seed if seed is not None else np.random.SeedSequence(0)
        self._rules_config = rules or NavCogConfig()
        self._guide = _Guide(NavCogPolicy(self._rules_config))
        self._walk: Any = None
        self._reward: RouteReward | None = None
        self._k = 0
        self._t_next = 0.0
        self._t_reward = 0.0
        self.decisions: list[dict[str, Any]] = []
        self.rollouts = 0
        self.belief_misses = 0
        self._belief: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._typical = central_profile()

    # ------------------------------------------------------------------ policy
    @property
    def done(self) -> bool:
        return bool(self._guide.rules.done)

    @property
    def route(self) -> Route:
        return self._guide.rules.route

    def attach(self, walk: Any) -> None:
        """Guide ``walk`` (a :class:`~pingnav.engine.walk.GuidedWalk` whose policy this is)."""
        self._walk = walk

    def reset(self, route: Route, plan: FloorPlan) -> None:
        self._guide = _Guide(NavCogPolicy(self._rules_config))
        self._guide.rules.reset(route, plan)
        self._reward = RouteReward(route, plan)
        self._k = 0
        self._t_next = 0.0
        self._t_reward = 0.0
        self.decisions = []
        self.rollouts = 0
        self.belief_misses = 0
        self._belief = None

    def act(self, obs: Observation) -> list[Instruction]:
        """Instructions to start now (every simulation tick)."""
        c = self.config
        assert self._walk is not None, "attach the walk first"
        t = obs.t_s
        if t + 1e-9 >= self._t_reward:  # the next waypoint (of the true pose, or the
            # estimate's from the belief), every 0.5 s
            self._t_reward = t + 0.5 - 1e-6
            assert self._reward is not None
            p = obs.estimate if c.start == "belief" else self._walk.pose
            _, self._k = self._reward.step(p.x, p.y, p.heading_rad, p.floor, self._k)
        if obs.speaking or t < c.warmup_s or t + 1e-9 < self._t_next:
            return list(self._guide.act(obs, None if obs.speaking else "default", c)[0])
        self._t_next = t + c.decide_every_s - 1e-6
        choice = self._decide(obs)
        return list(self._guide.act(obs, choice, c)[0])

    # ------------------------------------------------------------------ planning
    def _decide(self, obs: Observation) -> str | Instruction:
        c = self.config
        t0 = time.perf_counter()
        seeds = self._seed.spawn(c.replicates)
        if c.start == "belief":
            self._belief = self._hypotheses(obs)
            if self._belief is None:  # the localizer's floor is not the walker's
                self.decisions.append(
                    {
                        "t_s": round(obs.t_s, 2),
                        "choice": "default",
                        "belief": "other floor",
                        "total": 0.0,
                    }
                )
                return "default"
        base, said = self._score("default", obs, seeds, collect=True)
        now = any(t <= obs.t_s + 1e-9 for t, _ in said)
        cands: list[str | Instruction] = ["hold"] if c.hold and now else []
        seen: set[int] = set()
        for ins in [w for t, w in said if t > obs.t_s + 1e-9]:
            k = nearest_index(ins)
            if k not in seen and len(seen) < c.max_candidates:
                seen.add(k)
                cands.append(ins)
        for name in c.extra_words:  # words the rules would not say now
            k = index_of(name)
            if k not in seen:
                seen.add(k)
                cands.append(instruction_of(k))
        rows: list[tuple[float, str | Instruction]] = []
        for cand in cands:
            score, _ = self._score(cand, obs, seeds)
            rows.append((score, cand))
        best: str | Instruction = "default"
        if rows:
            top = max(rows, key=lambda r: r[0])
            if top[0] > base + c.margin:
                best = top[1]
        self.decisions.append(
            {
                "t_s": round(obs.t_s, 2),
                "default": round(base, 2),
                "candidates": [(_label(cd), round(s, 2)) for s, cd in rows],
                "choice": _label(best),
                "total": time.perf_counter() - t0,
            }
        )
        return best

    def _score(
        self,
        choice: str | Instruction,
        obs: Observation,
        seeds: list[np.random.SeedSequence],
        *,
        collect: bool = False,
    ) -> tuple[float, list[tuple[float, Instruction]]]:
        """Mean return of ``choice`` over the replicates; with ``collect`` the rules'
        words (time, word) said now and within the lookahead in those rollouts."""
        total, words = 0.0, list[tuple[float, Instruction]]()
        for s in seeds:
            ret, said = self._rollout(
                choice, obs, np.random.SeedSequence(s.entropy, spawn_key=s.spawn_key)
            )
            total += ret
            if collect:
                words += [(t, w) for t, w in said if t <= obs.t_s + self.config.lookahead_s]
        return total / len(seeds), words

    def _rollout(
        self, choice: str | Instruction, obs: Observation, seed: np.random.SeedSequence
    ) -> tuple[float, list[tuple[float, Instruction]]]:
        """One copy of the walk ``horizon_s`` ahead under ``choice`` now and the rules
        after: its return on the true poses, and the rules' words (time, word)."""
        c = self.config
        walk = self._walk
        policy, walk.policy = walk.policy, None  # the copy is driven here, without us
        try:
            twin = walk.copy(seed)
        finally:
            walk.policy = policy
        if c.start == "belief":
            self._relocate(twin, seed)
        if c.person == "typical":
            twin.walker.assume_profile(self._typical)
        guide = self._guide.fork()
        assert self._reward is not None
        rr, k = self._reward, self._k
        self.rollouts += 1
        n = max(1, round(c.horizon_s / twin.config.dt_s))
        every = max(1, round(0.5 / twin.config.dt_s))
        ret, said = 0.0, list[tuple[float, Instruction]]()
        o: Observation | None = obs
        for i in range(n):
            if i > 0:
                o = twin.begin()
            if o is None:
                break  # arrived (or ended): no more cost
            out, words = guide.act(o, choice if i == 0 else None, c)
            said += [(o.t_s, w) for w in words]
            twin.advance(out)
            if (i + 1) % every == 0:
                p = twin.pose
                r, k = rr.step(p.x, p.y, p.heading_rad, p.floor, k)
                ret += 0.0 if twin.at_goal(p) else r
        return ret, said

    # ------------------------------------------------------------------ belief start
    def _hypotheses(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The localizer's particles on its estimate's floor (x, y and normalized
        weights), or None when that floor is not the walker's (no copy can start there)."""
        if obs.estimate.floor != self._walk.pose.floor:
            return None
        ps = self._walk.localizer.particles
        on = ps.floor == obs.estimate.floor
        w = ps.weight[on]
        tot = float(w.sum())
        w = w / tot if tot > 0 else np.full(int(on.sum()), 1.0 / max(int(on.sum()), 1))
        return ps.x_m[on], ps.y_m[on], w

    def _relocate(self, twin: Any, seed: np.random.SeedSequence) -> None:
        """Move ``twin``'s walker to a particle drawn by weight from its replicate's own
        stream (the same draw for every candidate: common random numbers), redrawing up to
        ``_BELIEF_TRIES`` times where the walker cannot stand; ``belief_misses`` counts
        the copies (rollouts, as ``rollouts`` counts them) that stayed at the true
        position."""
        assert self._belief is not None
        xs, ys, w = self._belief
        rng = np.random.default_rng(
            np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, _BELIEF_KEY))
        )
        p = twin.walker.pose
        for i in rng.choice(len(w), size=_BELIEF_TRIES, p=w):
            if twin.walker.translate(float(xs[i]) - p.x, float(ys[i]) - p.y):
                twin.pose = twin.walker.pose
                return
        self.belief_misses += 1


_BELIEF_KEY = 3
"""Spawn key of a replicate's particle draw (the copy's own streams are its keys 0-2)."""
_BELIEF_TRIES = 10
"""Particles drawn for a copy before it stays where the walker is."""


def _label(choice: str | Instruction) -> str:
    return (
        choice if isinstance(choice, str) else f"say {choice.type.value} {choice.direction.value}"
    )
