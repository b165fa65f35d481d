"""The planner's action set (paper Sec. 3): :data:`PLANNER_VOCABULARY`, twelve
representative instructions (silence, forward, turns, approaching, floor change);
:func:`realize` fills in what an executor must (the forward distance, the next floor),
:func:`encode_vocabulary` gives their ``V x 27`` encodings and :func:`nearest_index` maps
any instruction to the closest entry. The table is in ``docs/mdp.md`` ("The planner's
vocabulary").
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np

from pingnav.building.route import Route
from pingnav.mdp.actions import (
    ENCODING_SIZE,
    SILENCE,
    Direction,
    Instruction,
    InstructionType,
)

__all__ = [
    "EXTRA_WORD_NAMES",
    "FORWARD_AMOUNT_M",
    "PLANNER_VOCABULARY",
    "VOCABULARY_NAMES",
    "check_extra_words",
    "encode_vocabulary",
    "index_of",
    "instruction_of",
    "nearest_index",
    "next_floor",
    "realize",
]

FORWARD_AMOUNT_M = 10.0
"""The amount [m] of the vocabulary's forward instruction (its 10-20 m bucket)."""

_T = InstructionType
_L, _R = Direction.LEFT, Direction.RIGHT

PLANNER_VOCABULARY: tuple[Instruction, ...] = (
    SILENCE,
    Instruction(_T.FORWARD, Direction.AHEAD, FORWARD_AMOUNT_M),
    Instruction(_T.TURN, _L, 90.0),
    Instruction(_T.TURN, _R, 90.0),
    Instruction(_T.SLIGHT_TURN, _L, 30.0),
    Instruction(_T.SLIGHT_TURN, _R, 30.0),
    Instruction(_T.DIAGONAL_TURN, _L, 45.0),
    Instruction(_T.DIAGONAL_TURN, _R, 45.0),
    Instruction(_T.TURN, _L, 180.0),
    Instruction(_T.APPROACHING, _L),
    Instruction(_T.APPROACHING, _R),
    Instruction(_T.INFORMATION),
)
"""The planner's instructions; index 0 is silence (see the module docstring)."""

VOCABULARY_NAMES: tuple[str, ...] = (
    "silence",
    "forward",
    "turn_left",
    "turn_right",
    "slight_left",
    "slight_right",
    "diagonal_left",
    "diagonal_right",
    "u_turn",
    "approaching_left",
    "approaching_right",
    "floor_change",
)
"""A short name of each entry of :data:`PLANNER_VOCABULARY`."""

SILENCE_INDEX = 0
FORWARD_INDEX = 1
U_TURN_INDEX = 8
FLOOR_CHANGE_INDEX = 11

_TURN_ENTRIES = {
    (ins.type, ins.direction, ins.amount): i
    for i, ins in enumerate(PLANNER_VOCABULARY)
    if ins.is_turn
}


def instruction_of(index: int) -> Instruction:
    """The vocabulary's instruction number ``index`` (``IndexError`` outside it)."""
    i = int(index)
    if not 0 <= i < len(PLANNER_VOCABULARY):
        raise IndexError(f"action {index} is not in 0..{len(PLANNER_VOCABULARY) - 1}")
    return PLANNER_VOCABULARY[i]


EXTRA_WORD_NAMES: frozenset[str] = frozenset(VOCABULARY_NAMES) - {
    "silence",
    "forward",
    "floor_change",
}
"""The words a planner may be given to say beyond the rules' (``extra_words`` of
:class:`~pingnav.planning.mpc.MPCConfig` and :class:`~pingnav.planning.oracle.OracleConfig`):
every entry but silence, forward (which needs a distance) and the floor change."""


def check_extra_words(words: tuple[str, ...]) -> None:
    """``ValueError`` naming every word of ``words`` not in :data:`EXTRA_WORD_NAMES`."""
    bad = [w for w in words if w not in EXTRA_WORD_NAMES]
    if bad:
        raise ValueError(
            f"extra_words: unknown or not allowed {', '.join(map(repr, bad))}; allowed: "
            f"{', '.join(sorted(EXTRA_WORD_NAMES))}"
        )


def index_of(name: str) -> int:
    """The index of the entry called ``name`` (:data:`VOCABULARY_NAMES`)."""
    try:
        return VOCABULARY_NAMES.index(name)
    except ValueError:
        raise KeyError(f"no vocabulary entry {name!r}") from None


@cache
def _encodings() -> np.ndarray:
    m = np.stack([ins.encode() for ins in PLANNER_VOCABULARY]).astype(np.float32)
    m.setflags(write=False)
    return m


def encode_vocabulary() -> np.ndarray:
    """``V x 27`` float32: row ``i`` is ``PLANNER_VOCABULARY[i].encode()`` (a copy)."""
    out = _encodings().copy()
    assert out.shape == (len(PLANNER_VOCABULARY), ENCODING_SIZE)
    return out


def nearest_index(ins: Instruction | None) -> int:
    """The vocabulary entry closest to ``ins``.

    - silence, vibrations, landmark / obstacle messages, plain information: silence (0);
    - forward ("Proceed N meters[, and <turn>]", "Go straight") and the distance to a
      point of interest: forward (1);
    - a turn of more than 150 deg: the u-turn; any other turn: the entry of its side whose
      angle is nearest (30, 45 or 90 deg; the turn types' default angles when it has no
      amount), the type breaking ties; a smaller turn without a side: silence;
    - approaching: the entry of its side (left without one: the walker slows down alike);
    - an elevator / stairs message (information with a floor): the floor change.
    """
    if ins is None:
        return SILENCE_INDEX
    t = ins.type
    if t in (_T.FORWARD, _T.POI_DISTANCE):
        return FORWARD_INDEX
    if t is _T.INFORMATION:
        return FLOOR_CHANGE_INDEX if ins.floor is not None else SILENCE_INDEX
    if t is _T.APPROACHING:
        return index_of("approaching_right" if ins.direction is _R else "approaching_left")
    if ins.is_turn:
        default = {_T.TURN: 90.0, _T.DIAGONAL_TURN: 45.0, _T.SLIGHT_TURN: 30.0}[t]
        a = abs(ins.amount) if ins.amount is not None else default
        if a > 150.0:
            return U_TURN_INDEX
        if ins.direction not in (_L, _R):
            return SILENCE_INDEX  # a walker cannot follow a turn without a side
        best = min(
            (
                (abs(a - amount), ty is not t, i)
                for (ty, d, amount), i in _TURN_ENTRIES.items()
                if d is ins.direction and amount is not None and amount <= 150.0
            ),
        )
        return best[2]
    return SILENCE_INDEX


def next_floor(route: Route, floor: int, s_m: float, *, behind_m: float = 5.0) -> int:
    """The floor ``route`` goes to next from ``floor`` at progress ``s_m`` [m]: that of the
    first floor change leaving ``floor`` at most ``behind_m`` behind the progress, else of
    the last one leaving it, else the goal's floor."""
    leaving = [fc for fc in route.floor_changes if fc.from_floor == floor]
    if not leaving:
        return int(route.goal.floor)
    ahead = [fc for fc in leaving if fc.at_m >= s_m - behind_m]
    return int((ahead[0] if ahead else leaving[-1]).to_floor)


def realize(
    ins: Instruction, *, to_leg_end_m: float | None = None, floor: int | None = None
) -> Instruction:
    """A vocabulary instruction as it is spoken: forward with the distance left to the
    leg's end (``to_leg_end_m``, at least 1 m; the fixed ``FORWARD_AMOUNT_M`` when None),
    the floor change with ``floor`` (the next floor, :func:`next_floor`); others as they are.
    """
    if ins.type is _T.FORWARD:
        amount = FORWARD_AMOUNT_M if to_leg_end_m is None else max(float(to_leg_end_m), 1.0)
        return replace(ins, amount=amount)
    if ins.type is _T.INFORMATION and ins.floor is None and floor is not None:
        return replace(ins, floor=int(floor))
    return ins
