"""The instruction vocabulary: encoding round trips, realization, durations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pingnav.mdp.actions import (
    AMOUNT_BUCKETS,
    DIRECTIONS,
    ENCODING_SIZE,
    INSTRUCTION_TYPES,
    SILENCE,
    WORDS_PER_S,
    Direction,
    Instruction,
    InstructionType,
    decode,
    encode_batch,
)


def _every_instruction() -> list[Instruction]:
    out = []
    for t, d in itertools.product(INSTRUCTION_TYPES, DIRECTIONS):
        for b in AMOUNT_BUCKETS:
            amount = None if b.unit == "" else (b.low + min(b.high, b.low + 20.0)) / 2.0
            out.append(Instruction(t, d, amount))
    return out


def test_encoding_is_three_one_hots() -> None:
    v = Instruction(InstructionType.TURN, Direction.LEFT, 90.0).encode()
    nt, nd = len(INSTRUCTION_TYPES), len(DIRECTIONS)
    assert v.shape == (ENCODING_SIZE,) and v.dtype == np.float32
    assert v[:nt].sum() == 1 and v[nt : nt + nd].sum() == 1 and v[nt + nd :].sum() == 1
    assert v[INSTRUCTION_TYPES.index(InstructionType.TURN)] == 1
    assert AMOUNT_BUCKETS[int(np.argmax(v[nt + nd :]))].name == "right-angle"


def test_round_trip_for_every_instruction() -> None:
    for ins in _every_instruction():
        back = decode(ins.encode())
        assert back == ins.canonical(), ins
        assert np.array_equal(back.encode(), ins.encode())


def test_amounts_fall_in_their_buckets() -> None:
    assert Instruction(InstructionType.FORWARD, amount=17.0).canonical().amount == 15.0
    assert Instruction(InstructionType.FORWARD, amount=4.0).canonical().amount == 3.0
    assert (
        Instruction(InstructionType.SLIGHT_TURN, Direction.RIGHT, 30.0).canonical().amount == 30.0
    )
    assert Instruction(InstructionType.TURN, Direction.LEFT, 170.0).canonical().amount == 180.0
    # types without an amount drop it
    assert Instruction(InstructionType.OBSTACLE, Direction.LEFT, 3.0).canonical().amount is None


@pytest.mark.parametrize(
    ("ins", "text"),
    [
        (Instruction(InstructionType.APPROACHING, Direction.LEFT), "Approaching"),
        (Instruction(InstructionType.TURN, Direction.LEFT, 90.0), "Turn left"),
        (Instruction(InstructionType.TURN, Direction.RIGHT, 135.0), "Make a big right turn"),
        (Instruction(InstructionType.TURN, Direction.RIGHT, 170.0), "Make a u-turn"),
        (
            Instruction(InstructionType.SLIGHT_TURN, Direction.RIGHT, 30.0),
            "Make a slight right turn",
        ),
        (
            Instruction(InstructionType.DIAGONAL_TURN, Direction.LEFT, 45.0),
            "Turn diagonally to the left",
        ),
        (
            Instruction(InstructionType.FORWARD, amount=17.0, then=Instruction.turn(90.0)),
            "Proceed 15 meters, and turn left",
        ),
        (Instruction(InstructionType.FORWARD, amount=57.0), "Proceed 50 meters"),
        (
            Instruction(InstructionType.OBSTACLE, Direction.RIGHT, subject="Bench"),
            "Bench on your right",
        ),
        (
            Instruction(InstructionType.LANDMARK, Direction.AHEAD, subject="Elevator"),
            "Elevator in front of you",
        ),
        (
            Instruction(InstructionType.POI_DISTANCE, amount=12.0, subject="Cafe"),
            "Cafe is in 10 meters",
        ),
        (Instruction(InstructionType.INFORMATION, floor=3), "Take the elevator to floor 3"),
        (Instruction(InstructionType.VIBRATE_TURN_ONSET), ""),
    ],
)
def test_realization(ins: Instruction, text: str) -> None:
    assert ins.text() == text


def test_durations_follow_the_speech_rate() -> None:
    ins = Instruction(InstructionType.FORWARD, amount=17.0, then=Instruction.turn(90.0))
    assert ins.duration_s() == pytest.approx(
        len("Proceed 15 meters, and turn left".split()) / WORDS_PER_S
    )
    assert Instruction(InstructionType.VIBRATE_HEADING_REACHED).duration_s() == pytest.approx(0.4)
    assert SILENCE.duration_s() == 0.0


@pytest.mark.parametrize(
    ("angle", "style", "kind"),
    [
        (10.0, "navcog", InstructionType.FORWARD),
        (30.0, "navcog", InstructionType.SLIGHT_TURN),
        (45.0, "navcog", InstructionType.SLIGHT_TURN),
        (45.0, "ping", InstructionType.DIAGONAL_TURN),
        (-90.0, "navcog", InstructionType.TURN),
        (140.0, "navcog", InstructionType.TURN),
    ],
)
def test_turn_factory(angle: float, style: str, kind: InstructionType) -> None:
    ins = Instruction.turn(angle, style=style)
    assert ins.type is kind
    if kind is not InstructionType.FORWARD:
        assert ins.direction is (Direction.LEFT if angle > 0 else Direction.RIGHT)
        assert ins.amount == pytest.approx(abs(angle))


def test_batch_and_bad_vectors() -> None:
    batch = encode_batch([None, Instruction(InstructionType.TURN, Direction.LEFT, 90.0)])
    assert batch.shape == (2, ENCODING_SIZE)
    assert decode(batch[0]) == SILENCE
    with pytest.raises(ValueError, match="entries"):
        decode(np.zeros(3))
