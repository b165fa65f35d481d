"""The stream's messages (WebSocket ``/v1/sessions/{id}/stream``), JSON text frames.

From the app:

- ``{"type": "estimate", "t_s", "x", "y", "floor", "heading_rad", "speaking"}``: the
  localizer's estimate (time since the walk began [s], position [m], floor, heading
  [rad, counter-clockwise from +x], whether speech is playing), about every 0.5 s;
- ``{"type": "event", "event": "speech_done" | "paused" | "resumed" | "ended", "t_s"}``.

From the service:

- ``{"type": "hello", "session", "resumed", "last_t_s", "policy", "route"}`` on connect;
- ``{"type": "decision", "seq", "t_s", "instructions": [...], "done_at_s"}`` for every
  estimate: the instructions to start at the ticks until the next estimate, each with
  ``at_s`` (when to start it), ``type``, ``direction``, ``amount``, ``subject``,
  ``floor``, ``then``, ``text`` (NavCog's words) and ``duration_s``; ``done_at_s`` is
  when the policy announced the arrival (null before); ``decision_ms`` the policy's
  computation (``update_wait_ms`` of it waited for the session's model update;
  ``"fallback": true`` when PING's decision was NavCog's choice, its time budget spent),
  ``commit_ms`` the database's (when there was a commit) and ``service_ms``
  the service's time from receiving the estimate to sending this answer [ms]. The first
  estimate after a (re)connect that repeats the latest one answered (an app re-sending
  the estimate whose answer it lost) gets that answer again, with ``"repeated": true``;
- ``{"type": "error", "field", "problem"}`` for a message that is refused (the connection
  stays open);
- ``{"type": "ended", "reason"}`` when the session is over.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from pingnav.mdp.actions import Direction, Instruction, InstructionType

EVENTS = ("speech_done", "paused", "resumed", "ended")


class BadMessage(Exception):
    """A message from the app that is refused: ``field`` and ``problem``."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem

    def frame(self) -> dict[str, Any]:
        return {"type": "error", "field": self.field, "problem": self.problem}


@dataclass(frozen=True)
class Estimate:
    """One localizer estimate from the app."""

    t_s: float
    """Time since the walk began [s]."""
    x: float
    """Position [m]."""
    y: float
    """Position [m]."""
    floor: int
    """Floor level."""
    heading_rad: float
    """Heading [rad], counter-clockwise from +x."""
    speaking: bool
    """An utterance is playing on the phone."""


@dataclass(frozen=True)
class AppEvent:
    """An event from the app."""

    event: str
    """One of :data:`EVENTS`."""
    t_s: float
    """When it happened [s of the walk]."""


def parse(text: str | bytes, *, max_bytes: int, floors: set[int]) -> Estimate | AppEvent:
    """The message of one frame, or :class:`BadMessage` naming the field and problem."""
    if len(text) > max_bytes:
        raise BadMessage("frame", f"is {len(text)} bytes, more than {max_bytes}")
    try:
        obj = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BadMessage("frame", f"is not JSON ({e.msg if hasattr(e, 'msg') else e})") from None
    if not isinstance(obj, dict):
        raise BadMessage("frame", "is not a JSON object")
    kind = obj.get("type")
    if kind == "estimate":
        floor = _int(obj, "floor")
        if floor not in floors:
            known = ", ".join(map(str, sorted(floors)))
            raise BadMessage("floor", f"{floor} is not a floor of the map (floors {known})")
        return Estimate(
            _number(obj, "t_s"),
            _number(obj, "x"),
            _number(obj, "y"),
            floor,
            _number(obj, "heading_rad"),
            _bool(obj, "speaking"),
        )
    if kind == "event":
        ev = obj.get("event")
        if ev not in EVENTS:
            raise BadMessage("event", f"must be one of {', '.join(EVENTS)}, not {ev!r}")
        return AppEvent(str(ev), _number(obj, "t_s"))
    raise BadMessage("type", f"must be 'estimate' or 'event', not {kind!r}")


def _number(obj: dict[str, Any], key: str) -> float:
    if key not in obj:
        raise BadMessage(key, "is missing")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise BadMessage(key, f"must be a number, not {type(v).__name__}")
    if not math.isfinite(v):
        raise BadMessage(key, f"must be finite, not {v}")
    return float(v)


def _int(obj: dict[str, Any], key: str) -> int:
    if key not in obj:
        raise BadMessage(key, "is missing")
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise BadMessage(key, f"must be an integer, not {type(v).__name__}")
    return int(v)


def _bool(obj: dict[str, Any], key: str) -> bool:
    if key not in obj:
        raise BadMessage(key, "is missing")
    v = obj[key]
    if not isinstance(v, bool):
        raise BadMessage(key, f"must be true or false, not {type(v).__name__}")
    return v


# ---------------------------------------------------------------------------- instructions
def instruction_wire(ins: Instruction) -> dict[str, Any]:
    """``ins`` as the stream sends it (every field, so the app can rebuild it exactly)."""
    return {
        "type": ins.type.value,
        "direction": ins.direction.value,
        "amount": ins.amount,
        "subject": ins.subject,
        "floor": ins.floor,
        "then": None if ins.then is None else instruction_wire(ins.then),
        "text": ins.text(),
        "duration_s": ins.duration_s(),
    }


def instruction_from_wire(d: dict[str, Any]) -> Instruction:
    """The instruction of :func:`instruction_wire`'s object."""
    return Instruction(
        InstructionType(d["type"]),
        Direction(d["direction"]),
        d["amount"],
        d.get("subject", ""),
        None if d.get("then") is None else instruction_from_wire(d["then"]),
        d.get("floor"),
    )
