"""The NavCog rule policy's speech: message priorities and the waiting messages
(:class:`SpeechEvent`) of :mod:`pingnav.planning.navcog`'s queue."""

from __future__ import annotations

from pingnav.mdp.actions import Instruction, InstructionType

# priorities of speech (higher wins the single waiting slot)
P_ARRIVAL = 9
P_REROUTE = 8
P_ACTION = 7
P_HEADING = 6
P_PROCEED = 5
P_APPROACHING = 4
P_COUNTDOWN = 3
P_VEER = 2
P_POI = 1
STALE_BELOW = P_PROCEED
"""Messages of lower priority than this go stale while waiting."""

VIB_ONSET = Instruction(InstructionType.VIBRATE_TURN_ONSET)
VIB_REACHED = Instruction(InstructionType.VIBRATE_HEADING_REACHED)


class SpeechEvent:
    """A speech instruction waiting for its turn: its ``priority``, the instruction, when it
    goes stale [s], the navigation step (``gen``) it belongs to and the landmark ``key``
    ("" for none)."""

    __slots__ = ("expires_s", "gen", "instr", "key", "priority")

    def __init__(
        self, priority: int, instr: Instruction, expires_s: float, gen: int, key: str
    ) -> None:
        self.priority = priority
        self.instr = instr
        self.expires_s = expires_s
        self.gen = gen
        self.key = key


def same_message(a: SpeechEvent, b: SpeechEvent) -> bool:
    """Two messages say the same (the same instruction, or about the same landmark)."""
    return a.instr == b.instr or (bool(a.key) and a.key == b.key)
