"""An exploring guide: NavCog's rules with their words re-timed, dropped or added at random,
within fixed, safe bounds (the planning issue's counterfactual data).

Every model of pingnav learns from walks guided by NavCog's fixed rules, so none has seen
what another instruction, or the same one at another time, does to a walker. A cohort
recorded under :class:`ExploringPolicy` has: the policy runs NavCog's rules as they are
(the *base* rules) and a second copy of them that speaks ``lead_s`` earlier (the *lead*
rules: its ``turn_lead_s`` and approaching distance larger), and changes each word of
the base rules, with its own random stream:

- **early** (probability ``p_early``, turn and approaching words only): the lead rules'
  word is said when they say it, and the base rules' utterance of the same word within
  ``lead_s + 2`` s is dropped: the word comes up to ``lead_s`` earlier;
- **late** (``p_late``): the word is held back by a delay drawn uniformly from
  ``(0, max_delay_s]``;
- **dropped** (``p_drop``): only "proceed" and "approaching" words, never a turn, the
  floor change, the arrival or a re-route notice;
- **added** (``add_rate_per_min`` on average): a "proceed" word with the distance left
  on the leg, only on a straight stretch (``min_leg_left_m`` or more before the leg's end,
  at least ``add_gap_s`` after the last word);
- **corrections** (``correction_rate_per_min`` on average, 0 by default): a heading
  correction the rules would not give, "slight left" or "slight right" (30 deg, the side
  drawn at random), where a "proceed" could be added (the same straight-stretch bounds);
  the rules' own veering corrections and re-routing then bring the walker back.

Safety: a turn, the floor change and the arrival are never dropped, only moved within
``[-lead_s, +max_delay_s]``; nothing is said that the rules would not say, except the
added "proceed" and the corrections on a straight stretch.
:attr:`ExploringPolicy.changes` records every change (time, kind, word), so a test can
check the bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.mdp.actions import Instruction, InstructionType
from pingnav.mdp.guidance import Observation
from pingnav.mdp.vocabulary import (
    FORWARD_INDEX,
    PLANNER_VOCABULARY,
    index_of,
    nearest_index,
    realize,
)
from pingnav.planning.navcog import NavCogConfig, NavCogPolicy

__all__ = ["ExploreConfig", "ExploringPolicy", "on_a_straight"]

_TIMED = (InstructionType.TURN, InstructionType.SLIGHT_TURN, InstructionType.DIAGONAL_TURN)
_DROPPABLE = (InstructionType.FORWARD, InstructionType.APPROACHING)
_CORRECTIONS = (index_of("slight_left"), index_of("slight_right"))


@dataclass(frozen=True)
class ExploreConfig:
    """How much the exploring guide departs from NavCog's rules (module docstring)."""

    p_early: float = 0.25
    """Probability that a turn or approaching word is said early (by the lead rules)."""
    lead_s: float = 3.0
    """How much earlier the lead rules speak [s] (their turn lead is the base's plus this;
    their approaching distance the base's plus this times 1 m/s)."""
    p_late: float = 0.25
    """Probability that a word is held back."""
    max_delay_s: float = 3.0
    """The longest hold [s]."""
    p_drop: float = 0.15
    """Probability that a "proceed" or "approaching" word is dropped."""
    add_rate_per_min: float = 1.0
    """Added "proceed" words per minute on straight stretches (on average)."""
    min_leg_left_m: float = 8.0
    """An added word needs at least this much of the leg left [m]."""
    add_gap_s: float = 5.0
    """An added word comes at least this long after the last word [s]."""
    correction_rate_per_min: float = 0.0
    """Added heading corrections ("slight left" or "slight right") per minute on straight
    stretches (on average; 0: none, the cohort the first exploring models learned from)."""
    base: NavCogConfig = field(default_factory=NavCogConfig)
    """The rules explored around."""

    def __post_init__(self) -> None:
        for name in ("p_early", "p_late", "p_drop"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], not {v}")
        if self.p_early + self.p_late > 1.0:
            raise ValueError("p_early + p_late must be at most 1")
        if (
            self.lead_s < 0
            or self.max_delay_s < 0
            or self.add_rate_per_min < 0
            or self.correction_rate_per_min < 0
        ):
            raise ValueError(
                "lead_s, max_delay_s, add_rate_per_min and correction_rate_per_min must be >= 0"
            )


@dataclass
class _Held:
    instruction: Instruction
    say_at_s: float


class ExploringPolicy:
    """NavCog's rules, explored around (module docstring); deterministic for ``rng``."""

    name = "exploring"

    def __init__(self, config: ExploreConfig | None, rng: np.random.Generator) -> None:
        self.config = c = config or ExploreConfig()
        self.rng = rng
        self.rules = NavCogPolicy(c.base)
        lead_cfg = replace(
            c.base,
            turn_lead_s=c.base.turn_lead_s + c.lead_s,
            approaching_distance_m=c.base.approaching_distance_m + c.lead_s,
        )
        self.lead = NavCogPolicy(lead_cfg)
        self.changes: list[dict[str, Any]] = []
        """Every change made: ``{"t_s", "kind", "word", "rules_t_s"}`` (``rules_t_s``: when
        the base rules said or would say it; None for an added word)."""
        self._held: list[_Held] = []
        self._early: list[tuple[int, float]] = []  # (word, until when the base's is dropped)
        self._last_word_s = -np.inf
        self._t_prev: float | None = None

    # ------------------------------------------------------------------ Policy
    @property
    def route(self) -> Route:
        return self.rules.route

    @property
    def tracker(self) -> Any:
        return self.rules.tracker

    def reset(self, route: Route, plan: FloorPlan) -> None:
        self.rules.reset(route, plan)
        self.lead.reset(route, plan)
        self.changes = []
        self._held, self._early = [], []
        self._last_word_s = -np.inf
        self._t_prev = None

    def act(self, obs: Observation) -> list[Instruction]:
        c, t = self.config, obs.t_s
        dt = 0.1 if self._t_prev is None else max(t - self._t_prev, 0.0)
        self._t_prev = t
        base = self.rules.act(obs)
        lead = self.lead.act(obs)
        out: list[Instruction] = []
        for ins in lead:  # the lead rules' turn / approaching words: said early, sometimes
            timed = ins.type in _TIMED or ins.type is InstructionType.APPROACHING
            if ins.is_vibration or not timed:
                continue
            if self.rng.random() < c.p_early:
                k = nearest_index(ins)
                self._early.append((k, t + c.lead_s + 2.0))
                out.append(ins)
                self.changes.append({"t_s": t, "kind": "early", "word": k, "rules_t_s": None})
        self._early = [(k, until) for k, until in self._early if until >= t]
        for ins in base:
            if ins.is_vibration:
                out.append(ins)
                continue
            k = nearest_index(ins)
            hit = next((e for e in self._early if e[0] == k), None)
            if hit is not None:  # said early already
                self._early.remove(hit)
                self._mark_rules_time(k, t)
                continue
            u = self.rng.random()
            if ins.type in _DROPPABLE and u < c.p_drop:
                self.changes.append({"t_s": t, "kind": "drop", "word": k, "rules_t_s": t})
                continue
            if self.rng.random() < c.p_late and c.max_delay_s > 0:
                delay = float(self.rng.uniform(0.0, c.max_delay_s)) or c.max_delay_s
                self._held.append(_Held(ins, t + delay))
                self.changes.append({"t_s": t + delay, "kind": "late", "word": k, "rules_t_s": t})
                continue
            out.append(ins)
        due = [h for h in self._held if h.say_at_s <= t + 1e-9]
        self._held = [h for h in self._held if h.say_at_s > t + 1e-9]
        out += [h.instruction for h in due]
        spoken = [i for i in out if not i.is_vibration]
        if spoken:
            self._last_word_s = t
        elif self._may_add(obs, dt):
            word = self._added()
            if word is not None:
                out.append(word)
                self._last_word_s = t
                self.changes.append(
                    {"t_s": t, "kind": "add", "word": FORWARD_INDEX, "rules_t_s": None}
                )
        elif self._may_add(obs, dt, c.correction_rate_per_min):
            k = _CORRECTIONS[int(self.rng.integers(0, 2))]
            out.append(PLANNER_VOCABULARY[k])
            self._last_word_s = t
            self.changes.append({"t_s": t, "kind": "correct", "word": k, "rules_t_s": None})
        return out

    def fork(self) -> ExploringPolicy:
        """An independent copy (rules, pending changes and random stream)."""
        import copy

        return copy.deepcopy(self)

    # ------------------------------------------------------------------ internals
    def _mark_rules_time(self, k: int, t: float) -> None:
        for ch in reversed(self.changes):
            if ch["kind"] == "early" and ch["word"] == k and ch["rules_t_s"] is None:
                ch["rules_t_s"] = t
                return

    def _may_add(self, obs: Observation, dt_s: float, rate_per_min: float | None = None) -> bool:
        """Whether a word is added now, at ``rate_per_min`` (default ``add_rate_per_min``)
        where the bounds allow one; no draw is taken at a rate of 0."""
        c = self.config
        rate = c.add_rate_per_min if rate_per_min is None else rate_per_min
        if rate <= 0:
            return False
        waiting = obs.speaking or bool(self._held)
        if not on_a_straight(c, obs.t_s, self._last_word_s, waiting, self.rules.tracker.leg_left_m):
            return False
        return bool(self.rng.random() < rate / 60.0 * dt_s)

    def _added(self) -> Instruction | None:
        left = self.rules.tracker.leg_left_m
        if left is None:
            return None
        return realize(PLANNER_VOCABULARY[FORWARD_INDEX], to_leg_end_m=left)


def on_a_straight(
    config: ExploreConfig,
    t_s: float,
    last_word_s: float,
    waiting: bool,
    leg_left_m: float | None,
) -> bool:
    """Where the exploring guide may add a word (a "proceed" or a correction) at ``t_s``:
    no word waiting to be said (``waiting``), ``add_gap_s`` or more since the last word
    (at ``last_word_s``), ``min_leg_left_m`` or more of the leg ahead (``leg_left_m``,
    None: no leg). The PING agent offers its extra words by the same rule
    (``MPCConfig.extra_where="straights"``)."""
    if waiting or t_s - last_word_s < config.add_gap_s:
        return False
    return leg_left_m is not None and leg_left_m >= config.min_leg_left_m
