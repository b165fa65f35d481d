"""The instruction vocabulary: the MDP's action set (paper Sec. 3, Eq. 2).

NavCog's ~100 utterances are clustered into types (:class:`InstructionType`), joined
with an ego-centric direction (:class:`Direction`) and a quantity (``amount``: metres for
distances, degrees for turns). An action is encoded as the concatenation of three one-hot
vectors ``a = [a_type, a_dir, a_amount]``; the amount is one-hot over
:data:`AMOUNT_BUCKETS`. Instructions are realized as the text NavCog speaks, with an
utterance duration of about 2.5 words per second (vibrations take a fixed short time).

``InstructionType.NONE`` is silence: the "say nothing" action of the planner and the
input of a dynamics model on steps without an instruction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from pingnav.building.route import spoken_distance

WORDS_PER_S = 2.5
"""Speech rate of NavCog's voice."""
VIBRATION_S = 0.4
"""Duration of one vibration pattern [s]."""


class InstructionType(StrEnum):
    NONE = "none"
    LANDMARK = "landmark"
    FORWARD = "forward"
    APPROACHING = "approaching"
    TURN = "turn"
    DIAGONAL_TURN = "diagonal_turn"
    SLIGHT_TURN = "slight_turn"
    OBSTACLE = "obstacle"
    INFORMATION = "information"
    POI_DISTANCE = "poi_distance"
    VIBRATE_TURN_ONSET = "vibrate_turn_onset"
    VIBRATE_HEADING_REACHED = "vibrate_heading_reached"


class Direction(StrEnum):
    NONE = "none"
    LEFT = "left"
    RIGHT = "right"
    AHEAD = "ahead"


INSTRUCTION_TYPES: tuple[InstructionType, ...] = tuple(InstructionType)
DIRECTIONS: tuple[Direction, ...] = tuple(Direction)

TURN_TYPES = frozenset(
    {InstructionType.TURN, InstructionType.DIAGONAL_TURN, InstructionType.SLIGHT_TURN}
)
VIBRATIONS = frozenset(
    {InstructionType.VIBRATE_TURN_ONSET, InstructionType.VIBRATE_HEADING_REACHED}
)


@dataclass(frozen=True)
class AmountBucket:
    """One slot of the amount one-hot: a unit, a half-open range and its representative."""

    name: str
    unit: str  # "", "m" or "deg"
    low: float
    high: float
    value: float


AMOUNT_BUCKETS: tuple[AmountBucket, ...] = (
    AmountBucket("none", "", 0.0, 0.0, 0.0),
    AmountBucket("0-5m", "m", 0.0, 5.0, 3.0),
    AmountBucket("5-10m", "m", 5.0, 10.0, 7.5),
    AmountBucket("10-20m", "m", 10.0, 20.0, 15.0),
    AmountBucket("20-50m", "m", 20.0, 50.0, 30.0),
    AmountBucket("50m+", "m", 50.0, math.inf, 60.0),
    AmountBucket("slight", "deg", 0.0, 35.0, 30.0),
    AmountBucket("diagonal", "deg", 35.0, 60.0, 45.0),
    AmountBucket("right-angle", "deg", 60.0, 120.0, 90.0),
    AmountBucket("big", "deg", 120.0, 150.0, 135.0),
    AmountBucket("u-turn", "deg", 150.0, math.inf, 180.0),
)

ENCODING_SIZE = len(INSTRUCTION_TYPES) + len(DIRECTIONS) + len(AMOUNT_BUCKETS)
"""Length of an encoded action vector."""

_DISTANCE_TYPES = frozenset(
    {InstructionType.FORWARD, InstructionType.POI_DISTANCE, InstructionType.APPROACHING}
)


@dataclass(frozen=True)
class Instruction:
    """One instruction.

    ``amount`` is metres for forward / approaching / point-of-interest distances and
    absolute degrees for turns; ``None`` when it has none. ``subject`` names the landmark,
    obstacle or point of interest spoken of, or carries the text of an information
    message. ``then`` is a turn appended to a forward instruction ("Proceed 15 meters,
    and turn left"). ``floor`` is the destination floor of an elevator/stairs message.
    """

    type: InstructionType
    direction: Direction = Direction.NONE
    amount: float | None = None
    subject: str = ""
    then: Instruction | None = None
    floor: int | None = None

    # ------------------------------------------------------------------ factories
    @staticmethod
    def turn(angle_deg: float, *, style: str = "navcog") -> Instruction:
        """The turn instruction for a signed heading change (positive left).

        ``style="navcog"`` speaks NavCog3's classes (22.5-60 deg: slight);
        ``style="ping"`` splits off diagonal turns (35-60 deg), as the paper's clusters do.
        """
        a = abs(angle_deg)
        d = Direction.LEFT if angle_deg > 0 else Direction.RIGHT
        if a <= 22.5:
            return Instruction(InstructionType.FORWARD, Direction.AHEAD)
        if a <= 60.0:
            kind = (
                InstructionType.DIAGONAL_TURN
                if style == "ping" and a > 35.0
                else InstructionType.SLIGHT_TURN
            )
            return Instruction(kind, d, a)
        return Instruction(InstructionType.TURN, d, a)

    # ------------------------------------------------------------------ realization
    @property
    def is_vibration(self) -> bool:
        return self.type in VIBRATIONS

    @property
    def is_turn(self) -> bool:
        return self.type in TURN_TYPES

    def text(self) -> str:
        """What NavCog says (empty for vibrations and silence)."""
        t, d = self.type, self.direction.value
        if t in (InstructionType.NONE, *VIBRATIONS):
            return ""
        if t is InstructionType.FORWARD:
            if self.amount is None:
                return "Go straight"
            base = f"Proceed {spoken_distance(self.amount)} meters"
            if self.then is not None and self.then.is_turn:
                return f"{base}, and {_lower_first(self.then.text())}"
            return base
        if t is InstructionType.APPROACHING:
            return "Approaching"
        if t is InstructionType.TURN:
            a = self.amount if self.amount is not None else 90.0
            if a > 150.0:
                return "Make a u-turn"
            if a > 120.0:
                return f"Make a big {d} turn"
            return f"Turn {d}"
        if t is InstructionType.DIAGONAL_TURN:
            return f"Turn diagonally to the {d}"
        if t is InstructionType.SLIGHT_TURN:
            return f"Make a slight {d} turn"
        where = _where(self.direction)
        if t is InstructionType.OBSTACLE:
            return f"{self.subject or 'Obstacle'} {where}"
        if t is InstructionType.LANDMARK:
            return f"{self.subject or 'Landmark'} {where}"
        if t is InstructionType.POI_DISTANCE:
            n = spoken_distance(self.amount or 0.0)
            return f"{self.subject or 'Destination'} is in {n} meters"
        if t is InstructionType.INFORMATION:
            if self.subject:
                return self.subject
            if self.floor is not None:
                return f"Take the elevator to floor {self.floor}"
            return "Information"
        raise AssertionError(t)  # pragma: no cover

    def duration_s(self) -> float:
        """How long the utterance (or vibration) lasts [s]."""
        if self.type is InstructionType.NONE:
            return 0.0
        if self.is_vibration:
            return VIBRATION_S
        words = len(self.text().split())
        return max(words, 1) / WORDS_PER_S

    # ------------------------------------------------------------------ encoding
    def amount_bucket(self) -> int:
        """Index into :data:`AMOUNT_BUCKETS` of this instruction's amount."""
        if self.amount is None:
            return 0
        unit = "deg" if self.is_turn else ("m" if self.type in _DISTANCE_TYPES else "")
        if unit == "":
            return 0
        a = abs(self.amount)
        for i, b in enumerate(AMOUNT_BUCKETS):
            if b.unit == unit and b.low <= a < b.high:
                return i
        return 0  # pragma: no cover - the buckets cover [0, inf)

    def encode(self) -> np.ndarray:
        """``[a_type, a_dir, a_amount]`` one-hots, float32 of length :data:`ENCODING_SIZE`."""
        v = np.zeros(ENCODING_SIZE, dtype=np.float32)
        v[INSTRUCTION_TYPES.index(self.type)] = 1.0
        v[len(INSTRUCTION_TYPES) + DIRECTIONS.index(self.direction)] = 1.0
        v[len(INSTRUCTION_TYPES) + len(DIRECTIONS) + self.amount_bucket()] = 1.0
        return v

    def canonical(self) -> Instruction:
        """What :func:`decode` gives back: type, direction, and the amount's bucket value."""
        b = AMOUNT_BUCKETS[self.amount_bucket()]
        return Instruction(self.type, self.direction, None if b.unit == "" else b.value)

    def with_amount(self, amount: float | None) -> Instruction:
        return replace(self, amount=amount)


SILENCE = Instruction(InstructionType.NONE)


def decode(vec: np.ndarray) -> Instruction:
    """The instruction of an encoded action vector (argmax of each one-hot block)."""
    v = np.asarray(vec, dtype=float).reshape(-1)
    if v.shape[0] != ENCODING_SIZE:
        raise ValueError(f"an action vector has {ENCODING_SIZE} entries, not {v.shape[0]}")
    nt, nd = len(INSTRUCTION_TYPES), len(DIRECTIONS)
    t = INSTRUCTION_TYPES[int(np.argmax(v[:nt]))]
    d = DIRECTIONS[int(np.argmax(v[nt : nt + nd]))]
    b = AMOUNT_BUCKETS[int(np.argmax(v[nt + nd :]))]
    return Instruction(t, d, None if b.unit == "" else b.value)


def encode_batch(instructions: list[Instruction | None]) -> np.ndarray:
    """``N x ENCODING_SIZE`` float32; ``None`` encodes as silence."""
    return (
        np.stack([(i or SILENCE).encode() for i in instructions])
        if instructions
        else (np.zeros((0, ENCODING_SIZE), dtype=np.float32))
    )


def _where(d: Direction) -> str:
    if d is Direction.LEFT:
        return "on your left"
    if d is Direction.RIGHT:
        return "on your right"
    return "in front of you"


def _lower_first(s: str) -> str:
    return s[:1].lower() + s[1:]
