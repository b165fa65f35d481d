"""What a simulated walker did: :class:`WalkerEvent` records of :class:`EventKind`."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class EventKind(StrEnum):
    """What a :class:`WalkerEvent` records."""

    HEARD = "heard"
    """An instruction began (info: type, direction, amount, floor, text, duration_s)."""
    TURN_ONSET = "turn_onset"
    """Rotation began (info: direction, amount_deg, anticipated, reliant, self_initiated)."""
    TURN_END = "turn_end"
    """Rotation ended (info: rotated_deg signed, amount_deg, cause: own, vibration, limit,
    replaced)."""
    PAUSE = "pause"
    """The walker stopped on purpose (info: duration_s, reason: turn or listen)."""
    CANE_CONTACT = "cane_contact"
    """The cane (or dog) met a wall or obstacle (info: side: left, ahead, right, body)."""
    RECOVERED = "recovered"
    """Re-aligned after a contact or a wait (info: heading_change_deg)."""
    WAIT = "wait"
    """Stopped at a wall straight ahead, waiting for an instruction (info: duration_s)."""
    RESUME = "resume"
    """FORWARD made a stopped walker go on."""
    SLOW_DOWN = "slow_down"
    """Slowing after approaching / obstacle (info: factor, duration_s)."""
    IGNORED = "ignored"
    """An instruction had no effect (info: type, reason)."""
    TO_ELEVATOR = "to_elevator"
    """Heading for a connector's door to ride to another floor (info: via, distance_m,
    remembered: whether the message was heard earlier, out of reach)."""
    ELEVATOR_ENTER = "elevator_enter"
    """Entered a connector (info: via, from_floor, to_floor, ride_s)."""
    ELEVATOR_EXIT = "elevator_exit"
    """Left a connector on the new floor (info: via, floor)."""
    TURN_RETRY = "turn_retry"
    """A turn ended facing a wall across the path (it was taken too early): the walker turns
    back toward its heading before the turn and trails the wall to the opening, the turn
    pending (info: direction, amount_deg, retry)."""


@dataclass(frozen=True)
class WalkerEvent:
    """One thing the walker did, at time ``t_s`` [s]."""

    t_s: float
    kind: EventKind
    info: dict[str, Any] = field(default_factory=dict)
