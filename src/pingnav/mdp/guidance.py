"""What a guidance policy sees and says: the observation, the policy interface and the
speech channel that delivers its instructions.

These live low in the package (beside the instruction vocabulary) so that everything
that guides a walk (the engine, the environment, the cohort generator, the agent) can use
them without reaching up into :mod:`pingnav.planning`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from pingnav.mdp.actions import Instruction
from pingnav.mdp.state import Pose

if TYPE_CHECKING:
    from pingnav.building.model import FloorPlan
    from pingnav.building.route import Route

__all__ = ["InstructionEvent", "Observation", "Policy", "SpeechChannel"]


@dataclass(frozen=True)
class Observation:
    """What a policy observes at one update.

    ``estimate`` is the localizer's estimate (the only position a policy sees);
    ``speaking`` tells whether an utterance is still playing, until ``speech_ends_s``.
    """

    t_s: float
    """Time of the update [s]."""
    estimate: Pose
    """The localizer's pose estimate (x, y [m], heading [rad], floor)."""
    speaking: bool = False
    """An utterance is still playing."""
    speech_ends_s: float = 0.0
    """When the playing utterance ends [s]; meaningful only while ``speaking``."""


@runtime_checkable
class Policy(Protocol):
    """An instruction policy: told the route once, asked at every simulation tick."""

    name: str

    def reset(self, route: Route, plan: FloorPlan) -> None:
        """Start guiding along ``route`` in ``plan``, forgetting any earlier route."""
        ...

    def act(self, obs: Observation) -> list[Instruction]:
        """The instructions to start now, in order (usually none)."""
        ...


@dataclass(frozen=True)
class InstructionEvent:
    """An instruction as it was delivered: when it started and ended [s]."""

    onset_s: float
    end_s: float
    instruction: Instruction


class SpeechChannel:
    """The phone's one speaker: utterances never overlap; vibrations start at once.

    An utterance offered while another plays is *queued* (``queue=True``: it starts as
    soon as the speaker is free, in order, once) or *dropped* (``queue=False``: the
    environment's rule, where the agent must ask again).
    """

    def __init__(self, *, queue: bool = True) -> None:
        self.queue_mode = bool(queue)
        self.ends_s = -math.inf
        """When the utterance playing now ends [s] (``-inf`` before the first)."""
        self.queue: list[Instruction] = []

    def speaking(self, t_s: float) -> bool:
        """An utterance is still playing at ``t_s``."""
        return t_s < self.ends_s

    def observe(self, t_s: float, estimate: Pose) -> Observation:
        """The observation of a policy at ``t_s`` with this speaker."""
        return Observation(t_s, estimate, self.speaking(t_s), self.ends_s)

    def offer(
        self, t_s: float, instructions: list[Instruction]
    ) -> tuple[list[InstructionEvent], list[Instruction]]:
        """Deliver what can start at ``t_s`` (the queue first, then ``instructions``):
        returns the events started now and the utterances dropped (none when queuing)."""
        started: list[InstructionEvent] = []
        dropped: list[Instruction] = []
        waiting = self.queue
        for ins in [*waiting, *instructions]:
            if ins.is_vibration:
                started.append(InstructionEvent(t_s, t_s + ins.duration_s(), ins))
            elif t_s >= self.ends_s:
                self.ends_s = t_s + ins.duration_s()
                started.append(InstructionEvent(t_s, self.ends_s, ins))
            elif not self.queue_mode:
                dropped.append(ins)
            elif ins not in waiting:
                waiting.append(ins)
        if waiting:
            begun = [e.instruction for e in started]
            self.queue = [q for q in waiting if q not in begun]
        return started, dropped
