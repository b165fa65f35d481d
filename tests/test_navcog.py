"""NavCog3's rule policy and the route tracker, on hand-made maps with known answers.

Walkers are scripted: they follow the route at a fixed speed, sampled at 10 Hz, with
perfect localization (the estimate is the true pose); at a turn they stop and rotate at
90 deg/s. Expected trigger distances come from the rules (navcog3-rules.md); a rule that
fires "when d falls below X" must fire at the first update with d < X, i.e. with d in
[X - one step, X).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from mapkit import l_corridor, make_plan, two_floors, zigzag

from pingnav.building.default import ROUTES, default_building
from pingnav.building.model import FloorPlan, Landmark, LandmarkType, LinkKind, Obstacle
from pingnav.building.route import FloorChange, Route, plan_route, wrap_angle
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.planning import (
    Leg,
    NavCogConfig,
    NavCogPolicy,
    Observation,
    Policy,
    RouteTracker,
)

DT = 0.1
"""Update period [s] (10 Hz)."""
T = InstructionType


# ---------------------------------------------------------------------------- maps
def long_l(landmarks: Iterable[Landmark] = (), width: float = 3.0) -> FloorPlan:
    """a(0,0) -> b(40,0) -> c(40,20): 40 m east, a left turn, 20 m north."""
    return make_plan(
        [("a", 0, 0, 1), ("b", 40, 0, 1), ("c", 40, 20, 1)],
        [("a", "b"), ("b", "c")],
        landmarks=list(landmarks),
        width=width,
    )


def straight(length: float, width: float) -> FloorPlan:
    return make_plan([("a", 0, 0, 1), ("b", length, 0, 1)], [("a", "b")], width=width)


# ---------------------------------------------------------------------------- walkers
Sample = tuple[float, Pose, float]
"""(time [s], true pose = estimate, distance along the route [m])."""


def _rotate(h: float, target: float, rate_deg_s: float) -> Iterable[float]:
    """Headings from ``h`` to ``target`` turning at ``rate_deg_s``, one per update."""
    while True:
        diff = wrap_angle(target - h)
        if abs(diff) < 1e-9:
            return
        h += math.copysign(min(abs(diff), math.radians(rate_deg_s) * DT), diff)
        yield h


def walk_route(
    route: Route,
    *,
    speed: float = 1.0,
    turn_rate_deg_s: float = 90.0,
    ride_s: float = 3.0,
    tail_s: float = 3.0,
    heading0: float | None = None,
) -> list[Sample]:
    """A walker following ``route`` exactly: walking at ``speed``, stopping to rotate at
    turns, waiting ``ride_s`` at a floor change and rotating to the new leg after it."""
    total = float(route.cum_m[-1])
    stops: list[tuple[float, str, float, int]] = []  # (at_m, kind, heading / ride, floor)
    for tn in route.turns:
        stops.append((tn.at_m, "turn", route.heading_at(tn.at_m + 1e-6), 0))
    for fc in route.floor_changes:
        ride = sum(
            ln for lid, ln in zip(route.links, route.link_lengths_m, strict=True) if lid in fc.links
        )
        stops.append((fc.at_m, "ride", ride, fc.to_floor))
    stops.sort(key=lambda x: x[0])
    out: list[Sample] = []
    t, s, floor = 0.0, 0.0, route.start.floor
    h = route.heading_at(0.0) if heading0 is None else heading0

    def emit() -> None:
        x, y, _, _ = route.pose_at(s)
        out.append((round(t, 6), Pose(x, y, h, floor), s))

    if heading0 is not None:  # face the route first
        emit()
        for h_next in _rotate(h, route.heading_at(0.0), turn_rate_deg_s):
            h = h_next
            t += DT
            emit()
        t += DT
    k = 0
    while True:
        emit()
        if k < len(stops) and s >= stops[k][0] - 1e-9:
            at, kind, value, to_floor = stops[k]
            s = at
            if kind == "ride":
                for _ in range(round(ride_s / DT)):
                    t += DT
                    emit()
                s, floor = at + value, to_floor
                value = route.heading_at(s + 1e-6)
                t += DT
                emit()
            for h_next in _rotate(h, value, turn_rate_deg_s):
                h = h_next
                t += DT
                emit()
            k += 1
            t += DT
            continue
        if s >= total - 1e-9:
            break
        nxt = stops[k][0] if k < len(stops) else total
        s = min(s + speed * DT, nxt, total)
        t += DT
    for _ in range(round(tail_s / DT)):
        t += DT
        emit()
    return out


def path_samples(
    points: list[tuple[float, float]], *, speed: float = 1.0, floor: int = 1, t0: float = 0.0
) -> list[Sample]:
    """A walker along a polyline (not necessarily the route), heading where it goes;
    the third element is the distance walked."""
    out: list[Sample] = []
    t, walked = t0, 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        seg = math.hypot(x1 - x0, y1 - y0)
        h = math.atan2(y1 - y0, x1 - x0)
        n = max(round(seg / (speed * DT)), 1)
        for i in range(n):
            f = i / n
            out.append(
                (round(t, 6), Pose(x0 + f * (x1 - x0), y0 + f * (y1 - y0), h, floor), walked)
            )
            t += DT
            walked += seg / n
    return out


# ---------------------------------------------------------------------------- running
@dataclass(frozen=True)
class Said:
    t: float
    s: float
    pose: Pose
    instr: Instruction


def run(
    policy: NavCogPolicy,
    route: Route,
    plan: FloorPlan,
    samples: list[Sample],
    *,
    always_speaking: bool = False,
) -> list[Said]:
    """Feed the samples at 10 Hz with a speech model (an utterance lasts its
    ``duration_s``) and check that speech never overlaps and at most one starts at once."""
    policy.reset(route, plan)
    ends = -math.inf
    log: list[Said] = []
    for t, pose, s in samples:
        speaking = always_speaking or t < ends - 1e-9
        out = policy.act(Observation(t, pose, speaking, ends))
        speech = [i for i in out if not i.is_vibration]
        assert len(speech) <= 1, out
        if speech:
            assert not speaking, f"speech {speech[0].text()!r} at {t} overlaps one until {ends}"
            ends = t + speech[0].duration_s()
        log.extend(Said(t, s, pose, i) for i in out)
    return log


def of(log: list[Said], kind: InstructionType) -> list[Said]:
    return [x for x in log if x.instr.type is kind]


def assert_crossed(d: float, threshold: float, step: float = DT) -> None:
    """``d`` is the first sampled distance below ``threshold`` (one step of tolerance)."""
    assert threshold - step - 1e-6 <= d < threshold, (d, threshold)


# ---------------------------------------------------------------------------- tracker
def test_legs_and_steps_of_the_l_corridor() -> None:
    r = plan_route(l_corridor(), "a", "c")
    tr = RouteTracker(r, l_corridor())
    assert [(lg.start_m, lg.end_m) for lg in tr.legs] == [(0.0, 10.0), (10.0, 15.0)]
    first, last = tr.legs
    assert first.turn is not None and first.turn.angle_deg == pytest.approx(90.0)
    assert first.next_heading_rad == pytest.approx(math.pi / 2)
    assert not first.is_last and last.is_last and last.turn is None
    assert first.next_turn is first.turn and last.next_turn is None
    assert tr.steps == tr.legs


def test_steps_of_a_two_floor_route_include_the_ride() -> None:
    plan = two_floors()
    tr = RouteTracker(plan_route(plan, "a", "g"), plan)
    kinds = [type(s).__name__ for s in tr.steps]
    assert kinds == ["Leg", "FloorChange", "Leg"]
    fc = tr.steps[1]
    assert isinstance(fc, FloorChange) and (fc.from_floor, fc.to_floor) == (1, 2)
    assert tr.legs[0].floor_change is fc and tr.legs[1].floor == 2
    assert [lg.part for lg in tr.legs] == [0, 1]


def test_projection_offset_heading_and_distances() -> None:
    plan = l_corridor()
    tr = RouteTracker(plan_route(plan, "a", "c"), plan)
    p = tr.update(Pose(5.0, 1.0, math.radians(10), 1))
    assert (p.s_m, p.offset_m, p.leg) == pytest.approx((5.0, 1.0, 0))
    assert p.route_heading_rad == pytest.approx(0.0)
    assert p.heading_error_rad == pytest.approx(math.radians(10))
    assert p.to_leg_end_m == pytest.approx(5.0) and p.to_next_turn_m == pytest.approx(5.0)
    assert p.width_m == pytest.approx(3.0)
    p = tr.update(Pose(5.5, -2.0, 0.0, 1))
    assert (p.s_m, p.offset_m) == pytest.approx((5.5, -2.0))  # right of the route
    p = tr.update(Pose(11.0, 3.0, math.pi / 2, 1))  # east of the northbound leg: right
    assert (p.s_m, p.offset_m, p.leg) == pytest.approx((13.0, -1.0, 1))
    assert p.heading_error_rad == pytest.approx(0.0)
    assert p.next_turn is None and math.isinf(p.to_next_turn_m)


def test_noise_near_a_corner_does_not_drag_progress_back_a_leg() -> None:
    plan = long_l()
    tr = RouteTracker(plan_route(plan, "a", "c"), plan)
    for x in range(0, 41):
        tr.update(Pose(float(x), 0.0, 0.0, 1))
    tr.update(Pose(40.0, 2.0, math.pi / 2, 1))
    assert tr.leg == 1
    # nearer to the first leg (0.3 m) than to the second (0.5 m): stays on the second
    p = tr.update(Pose(39.5, 0.3, math.pi / 2, 1))
    assert p.leg == 1 and p.s_m == pytest.approx(40.3) and p.distance_m == pytest.approx(0.5)


def test_walking_back_shows_as_falling_progress_and_returns_to_the_leg_behind() -> None:
    plan = long_l()
    tr = RouteTracker(plan_route(plan, "a", "c"), plan)
    for x in range(0, 21):
        tr.update(Pose(float(x), 0.0, 0.0, 1))
    p = tr.update(Pose(14.0, 0.0, math.pi, 1))
    assert p.s_m == pytest.approx(14.0) and abs(p.heading_error_rad) == pytest.approx(math.pi)
    # on the second leg, then clearly back on the first (7 m from the second leg)
    for x in range(14, 41):
        tr.update(Pose(float(x), 0.0, 0.0, 1))
    tr.update(Pose(40.0, 5.0, math.pi / 2, 1))
    assert tr.leg == 1
    p = tr.update(Pose(36.0, 0.0, math.pi, 1))  # 4 m from the second leg: not yet
    assert p.leg == 1
    p = tr.update(Pose(33.0, 0.0, math.pi, 1))
    assert p.leg == 0 and p.s_m == pytest.approx(33.0)


def test_u_shaped_route_return_corridor_does_not_capture_the_estimate() -> None:
    plan = make_plan(
        [("a", 0, 0, 1), ("b", 20, 0, 1), ("c", 20, 4, 1), ("d", 0, 4, 1)],
        [("a", "b"), ("b", "c"), ("c", "d")],
    )
    tr = RouteTracker(plan_route(plan, "a", "d"), plan)
    assert len(tr.legs) == 3
    for x in range(0, 10):
        tr.update(Pose(float(x), 0.0, 0.0, 1))
    p = tr.update(Pose(10.0, 2.1, 0.0, 1))  # 1.9 m from the return corridor, 2.1 from ours
    assert p.leg == 0 and p.s_m == pytest.approx(10.0) and p.offset_m == pytest.approx(2.1)
    assert tr.project(10.0, 2.1, 1)[0] == pytest.approx(34.0)  # the nearest point overall


def test_floor_changes_jump_to_the_route_part_on_the_new_floor() -> None:
    plan = two_floors()
    tr = RouteTracker(plan_route(plan, "a", "g"), plan)
    p = tr.update(Pose(9.0, 0.0, 0.0, 1))
    assert (p.leg, p.s_m) == pytest.approx((0, 9.0))
    p = tr.update(Pose(9.0, 0.0, 0.0, 3))  # a floor the route does not visit
    assert not p.on_route_floor and math.isinf(p.distance_m) and p.s_m == pytest.approx(9.0)
    p = tr.update(Pose(10.0, 1.0, math.pi / 2, 2))
    assert p.on_route_floor and p.leg == 1 and p.s_m == pytest.approx(11.0)
    p = tr.update(Pose(9.5, 0.0, 0.0, 1))  # back on floor 1: where it was there
    assert p.leg == 0 and p.s_m == pytest.approx(9.5)


@settings(max_examples=150, deadline=None)
@given(
    st.floats(-5.0, 45.0),
    st.floats(-25.0, 10.0),
    st.booleans(),
)
def test_tracker_agrees_with_brute_force_and_numpy(x: float, y: float, vector: bool) -> None:
    """Fresh, with every leg in its window and no jump penalty, the tracker's projection
    is the nearest point of the route (brute force); numpy and the loop agree."""
    plan = zigzag()
    route = plan_route(plan, "s", "v4")
    tr = RouteTracker(
        route,
        plan,
        legs_ahead=99,
        max_jump_m=math.inf,
        back_leg_m=math.inf,
        vector_min_segments=0 if vector else 10**6,
    )
    p = tr.update(Pose(x, y, 0.0, 1))
    _, d_ref = tr.project(x, y, 1)
    assert p.distance_m == pytest.approx(d_ref, abs=1e-9)
    px, py, _, _ = route.pose_at(p.s_m)
    assert math.hypot(px - x, py - y) == pytest.approx(d_ref, abs=1e-6)
    other = RouteTracker(
        route,
        plan,
        legs_ahead=99,
        max_jump_m=math.inf,
        back_leg_m=math.inf,
        vector_min_segments=10**6 if vector else 0,
    )
    q = other.update(Pose(x, y, 0.0, 1))
    # (at a corner the two legs tie; either may be chosen, with its own offset sign)
    assert (q.s_m, abs(q.offset_m)) == pytest.approx((p.s_m, abs(p.offset_m)), abs=1e-9)


# ---------------------------------------------------------------------------- policy: L
def test_navcog_policy_is_a_policy() -> None:
    assert isinstance(NavCogPolicy(), Policy)
    assert NavCogPolicy().name == "navcog"


def test_short_l_corridor_sequence() -> None:
    plan = l_corridor()
    r = plan_route(plan, "a", "c")
    pol = NavCogPolicy()
    log = run(pol, r, plan, walk_route(r))
    first = log[0]
    assert first.t == 0.0 and first.instr.text() == "Proceed 10 meters, and turn left"
    (appr,) = of(log, T.APPROACHING)
    assert_crossed(10.0 - appr.s, 5.0)  # min(6, L / 2) with L = 10
    (turn,) = of(log, T.TURN)
    assert_crossed(10.0 - turn.s, 2.0)  # max(min(2 v, L / 4), 0.6) = 2
    arrive = log[-1]
    assert arrive.instr.text() == "You have arrived" and pol.done
    assert_crossed(15.0 - arrive.s, 2.0)
    assert not of(log, T.FORWARD)[1:]  # a 10 m leg has no countdown mark


@pytest.fixture(scope="module")
def long_l_log() -> tuple[NavCogPolicy, list[Said]]:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    pol = NavCogPolicy()
    return pol, run(pol, r, plan, walk_route(r))


def test_long_l_starts_with_proceed_and_turn(long_l_log: tuple[NavCogPolicy, list[Said]]) -> None:
    _, log = long_l_log
    first = log[0].instr
    assert log[0].t == 0.0
    assert (first.type, first.amount) == (T.FORWARD, 40.0)
    assert first.then == Instruction(T.TURN, Direction.LEFT, 90.0)
    assert first.text() == "Proceed 40 meters, and turn left"


def test_countdown_marks_at_30_and_15_m(long_l_log: tuple[NavCogPolicy, list[Said]]) -> None:
    _, log = long_l_log
    marks = [x for x in of(log, T.FORWARD)[1:] if x.s < 40.0]
    assert [x.instr.amount for x in marks] == [30.0, 15.0]
    assert_crossed(40.0 - marks[0].s, 32.0)  # mark + APPROACHED (2)
    assert_crossed(40.0 - marks[1].s, 17.0)
    assert marks[0].instr.text() == "Proceed 30 meters"


def test_approaching_at_6_m(long_l_log: tuple[NavCogPolicy, list[Said]]) -> None:
    _, log = long_l_log
    (appr,) = of(log, T.APPROACHING)
    assert appr.instr.direction is Direction.LEFT
    assert_crossed(40.0 - appr.s, 6.0)


def test_turn_command_at_2_m_vibration_first(long_l_log: tuple[NavCogPolicy, list[Said]]) -> None:
    _, log = long_l_log
    i = next(k for k, x in enumerate(log) if x.instr.type is T.VIBRATE_TURN_ONSET)
    onset, turn = log[i], log[i + 1]
    assert turn.instr == Instruction(T.TURN, Direction.LEFT, 90.0) and turn.t == onset.t
    assert turn.instr.text() == "Turn left"
    assert_crossed(40.0 - onset.s, 2.0)


def test_heading_reached_within_20_deg_of_the_next_leg(
    long_l_log: tuple[NavCogPolicy, list[Said]],
) -> None:
    _, log = long_l_log
    (reached,) = of(log, T.VIBRATE_HEADING_REACHED)
    err = abs(wrap_angle(reached.pose.heading_rad - math.pi / 2))
    assert math.degrees(err) < 20.0
    # the update before it was still more than 20 deg off (rotation steps of 9 deg)
    assert math.degrees(err) >= 20.0 - 9.0 - 1e-6
    nxt = log[log.index(reached) + 1]
    assert nxt.t == reached.t and nxt.instr.type is T.POI_DISTANCE
    assert nxt.instr.amount == pytest.approx(20.0)
    assert nxt.instr.text() == "Destination is in 20 meters"


def test_arrival_at_the_goal(long_l_log: tuple[NavCogPolicy, list[Said]]) -> None:
    pol, log = long_l_log
    last = log[-1]
    assert last.instr == Instruction(T.INFORMATION, subject="You have arrived")
    assert_crossed(60.0 - last.s, 2.0)
    assert pol.done
    assert pol.act(Observation(999.0, last.pose)) == []


@pytest.mark.parametrize(
    ("speed", "approach_m", "turn_m"),
    [
        (1.5, 7.0, 3.0),  # 6 + (1.5 - 1) * 2; min(2 * 1.5, 40 / 4)
        (0.5, 6.0, 1.0),  # 6 + 0; min(2 * 0.5, 10) = 1 > 0.6
        (0.25, 6.0, 0.6),  # min(0.5, 10) < 0.6
    ],
)
def test_thresholds_follow_the_walking_speed(
    speed: float, approach_m: float, turn_m: float
) -> None:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    log = run(NavCogPolicy(), r, plan, walk_route(r, speed=speed))
    (appr,) = of(log, T.APPROACHING)
    (onset,) = of(log, T.VIBRATE_TURN_ONSET)
    assert_crossed(40.0 - appr.s, approach_m, speed * DT)
    assert_crossed(40.0 - onset.s, turn_m, speed * DT)


def test_no_approaching_on_legs_shorter_than_6_m() -> None:
    plan = make_plan([("a", 0, 0, 1), ("b", 5, 0, 1), ("c", 5, 20, 1)], [("a", "b"), ("b", "c")])
    r = plan_route(plan, "a", "c")
    log = run(NavCogPolicy(), r, plan, walk_route(r))
    assert not of(log, T.APPROACHING)
    first = log[0].instr
    assert first.text() == "Proceed 5 meters, and turn left"  # 5 > 4: with the turn
    (onset,) = of(log, T.VIBRATE_TURN_ONSET)
    assert_crossed(5.0 - onset.s, 1.25)  # min(2 v, L / 4) = 1.25


def test_no_and_turn_when_4_m_or_less() -> None:
    plan = make_plan([("a", 0, 0, 1), ("b", 4, 0, 1), ("c", 4, 20, 1)], [("a", "b"), ("b", "c")])
    r = plan_route(plan, "a", "c")
    log = run(NavCogPolicy(), r, plan, walk_route(r))
    assert log[0].instr.text() == "Proceed 4 meters" and log[0].instr.then is None


# ---------------------------------------------------------------------------- start heading
def _start_facing(offset_deg: float, *, turn: bool = True) -> list[Said]:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    h0 = math.radians(offset_deg)
    if turn:
        samples = walk_route(r, heading0=h0)
    else:
        samples = [(k * DT, Pose(0.0, 0.0, h0, 1), 0.0) for k in range(400)]
    return run(NavCogPolicy(), r, plan, samples)


@pytest.mark.parametrize(
    ("offset_deg", "expected"),
    [
        (90.0, Instruction(T.TURN, Direction.RIGHT, 90.0)),
        (-90.0, Instruction(T.TURN, Direction.LEFT, 90.0)),
        (150.0, Instruction(T.TURN, Direction.RIGHT, 180.0)),
        (-150.0, Instruction(T.TURN, Direction.LEFT, 180.0)),
        (45.0, Instruction(T.SLIGHT_TURN, Direction.RIGHT, 45.0)),
    ],
)
def test_start_heading_error_asks_for_a_turn_first(
    offset_deg: float, expected: Instruction
) -> None:
    log = _start_facing(offset_deg)
    first = log[0]
    assert first.t == 0.0
    assert first.instr.type is expected.type and first.instr.direction is expected.direction
    assert first.instr.amount == pytest.approx(expected.amount)
    texts = {90.0: "Turn right", 150.0: "Make a u-turn", 45.0: "Make a slight right turn"}
    if offset_deg in texts:
        assert first.instr.text() == texts[offset_deg]
    # "proceed" only once the walker faces the route (within 20 deg), after the vibration
    # (and after the request has been spoken)
    reached = of(log, T.VIBRATE_HEADING_REACHED)[0]  # (the next one is at the turn)
    assert math.degrees(abs(wrap_angle(reached.pose.heading_rad))) < 20.0
    assert math.degrees(abs(wrap_angle(reached.pose.heading_rad))) >= 20.0 - 9.0 - 1e-6
    k = next(i for i, x in enumerate(log) if x.instr.type is T.FORWARD)
    assert log[k - 1] == reached
    assert log[k].t == pytest.approx(max(reached.t, first.instr.duration_s()))
    assert log[k].instr.text() == "Proceed 40 meters, and turn left"


def test_small_start_heading_error_proceeds_at_once() -> None:
    log = _start_facing(25.0)
    assert log[0].t == 0.0 and log[0].instr.text() == "Proceed 40 meters, and turn left"


def test_unheeded_heading_request_is_repeated_every_15_s() -> None:
    log = _start_facing(90.0, turn=False)
    times = [x.t for x in log if x.instr.type is T.TURN]
    assert times == pytest.approx([0.0, 15.0, 30.0])
    assert not of(log, T.FORWARD)


# ---------------------------------------------------------------------------- off route
def test_off_route_beyond_6_m_re_routes_from_the_estimate() -> None:
    # the route goes a -> b -> c; the walker takes the side corridor at m northwards
    plan = make_plan(
        [("a", 0, 0, 1), ("m", 20, 0, 1), ("b", 40, 0, 1), ("c", 40, 20, 1), ("n", 20, 15, 1)],
        [("a", "m"), ("m", "b"), ("b", "c"), ("m", "n")],
    )
    r = plan_route(plan, "a", "c")
    pol = NavCogPolicy()
    samples = path_samples([(0.0, 0.0), (20.0, 0.0), (20.0, 12.0), (20.0, 12.1)])
    log = run(pol, r, plan, samples)
    assert pol.reroutes == 1
    (info,) = [x for x in of(log, T.INFORMATION) if x.instr.subject == "Rerouting"]
    # farther than 6 m for 1 s (reroute_delay_s) before re-planning
    assert info.pose.y == pytest.approx(7.0, abs=DT + 1e-6)
    new = pol.route
    assert new is not r and new.goal == r.goal
    assert (new.start.x, new.start.y, new.start.floor) == pytest.approx(
        (info.pose.x, info.pose.y, 1)
    )
    assert new.nodes[1:] == ("m", "b", "c")
    # the new route starts southwards; the walker faces north: turn around
    after = [x.instr for x in log if x.t >= info.t and not x.instr.is_vibration]
    assert after[0] is info.instr
    assert after[1].type is T.TURN and after[1].amount == 180.0


def test_re_route_from_an_estimate_inside_a_wall_snaps_to_the_corridor() -> None:
    plan = long_l()  # a 3 m wide corridor: y = 7 is inside the wall
    r = plan_route(plan, "a", "c")
    pol = NavCogPolicy()
    samples = path_samples([(0.0, 0.0), (10.0, 0.0), (10.0, 9.0), (10.0, 9.1)])
    run(pol, r, plan, samples)
    assert pol.reroutes == 1
    assert (pol.route.start.x, pol.route.start.y) == pytest.approx((10.0, 0.0))
    assert pol.route.goal == r.goal


def test_walking_the_wrong_way_asks_to_turn_around() -> None:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    samples = path_samples([(0.0, 0.0), (20.0, 0.0), (10.0, 0.0)])
    # turn around at x = 10 and walk on
    samples += [
        (
            samples[-1][0] + DT * (k + 1),
            Pose(10.0, 0.0, math.pi - math.radians(9 * (k + 1)), 1),
            0.0,
        )
        for k in range(20)
    ]
    t = samples[-1][0]
    samples += path_samples([(10.0, 0.0), (30.0, 0.0)], t0=t + DT)
    log = run(NavCogPolicy(), r, plan, samples)
    turns = [x for x in log if x.instr.type is T.TURN]
    assert turns and turns[0].instr.amount == 180.0
    assert turns[0].pose.heading_rad == pytest.approx(math.pi)
    assert 20.0 - turns[0].pose.x == pytest.approx(5.0, abs=DT + 1e-6)  # 5 m back
    k = log.index(next(x for x in log if x.instr.type is T.VIBRATE_HEADING_REACHED))
    assert log[k + 1].instr.type is T.FORWARD
    assert log[k + 1].instr.amount == pytest.approx(40.0 - log[k + 1].pose.x)


# ---------------------------------------------------------------------------- veering
def _veer_run(
    width: float,
    heading_deg: float,
    *,
    start_offset: float = 0.0,
    until_offset: float = 5.9,
    stop_below: float = -math.inf,
) -> list[Said]:
    plan = straight(60.0, width)
    r = plan_route(plan, "a", "b")
    h = math.radians(heading_deg)
    samples: list[Sample] = [
        (k * DT, Pose(k * DT, start_offset, 0.0, 1), k * DT) for k in range(20)
    ]
    x, y, t = 2.0, start_offset, 2.0
    while abs(y) < until_offset and y > stop_below:
        samples.append((round(t, 6), Pose(x, y, h, 1), x))
        x += math.cos(h) * DT
        y += math.sin(h) * DT
        t += DT
    return run(NavCogPolicy(), r, plan, samples)


def test_veering_correction_past_the_width_at_most_every_5_s() -> None:
    log = _veer_run(8.0, 30.0)  # a wide link: veering width 3 m
    vib = of(log, T.VIBRATE_TURN_ONSET)
    assert len(vib) == 2
    assert vib[0].pose.y > 3.0 and vib[0].pose.y - 0.5 * DT <= 3.0 + 1e-6
    assert vib[1].t - vib[0].t == pytest.approx(5.0)
    fixes = of(log, T.SLIGHT_TURN)
    assert fixes and all(x.instr.direction is Direction.RIGHT for x in fixes)
    assert all(0.0 < (x.instr.amount or 0.0) <= 30.0 for x in fixes)
    assert fixes[0].t == vib[0].t
    assert fixes[0].instr.text() == "Make a slight right turn"


def test_veering_on_a_narrow_link_uses_1_m() -> None:
    log = _veer_run(1.5, -40.0, until_offset=1.6)
    (vib,) = of(log, T.VIBRATE_TURN_ONSET)
    assert vib.pose.y < -1.0 and vib.pose.y + math.sin(math.radians(40)) * DT >= -1.0 - 1e-6
    (fix,) = of(log, T.SLIGHT_TURN)
    assert fix.instr.direction is Direction.LEFT


@pytest.mark.parametrize("heading_deg", [10.0, 70.0])
def test_no_veering_correction_outside_20_to_60_deg(heading_deg: float) -> None:
    log = _veer_run(8.0, heading_deg)
    assert not of(log, T.VIBRATE_TURN_ONSET) and not of(log, T.SLIGHT_TURN)


def test_no_veering_correction_when_heading_back_to_the_route() -> None:
    log = _veer_run(8.0, -30.0, start_offset=4.0, stop_below=0.5)  # converging
    assert log and not of(log, T.VIBRATE_TURN_ONSET)


# ---------------------------------------------------------------------------- speech
def test_while_speaking_only_vibrations_then_the_most_urgent() -> None:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    samples = walk_route(r)
    cut = next(k for k, (_, _, s) in enumerate(samples) if s >= 38.5)
    log = run(NavCogPolicy(), r, plan, samples[:cut], always_speaking=True)
    assert log and all(x.instr.is_vibration for x in log)
    # as soon as the speech ends, the waiting turn command (most urgent) comes first
    pol = NavCogPolicy()
    pol.reset(r, plan)
    for t, pose, _ in samples[:cut]:
        pol.act(Observation(t, pose, True, t + 1.0))
    t, pose, _ = samples[cut]
    out = pol.act(Observation(t, pose, False, 0.0))
    assert out == [Instruction(T.TURN, Direction.LEFT, 90.0)]


def test_the_policy_tracks_its_own_speech_when_obs_does_not() -> None:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    pol = NavCogPolicy()
    pol.reset(r, plan)
    ends = -math.inf
    for t, pose, _ in walk_route(r):
        for i in pol.act(Observation(t, pose)):  # never "speaking"
            if not i.is_vibration:
                assert t >= ends - 1e-9
                ends = t + i.duration_s()
    assert pol.done


# ---------------------------------------------------------------------------- floors
def test_two_floor_route_elevator_information_with_the_floor() -> None:
    plan = two_floors()
    r = plan_route(plan, "a", "g")
    pol = NavCogPolicy()
    log = run(pol, r, plan, walk_route(r))
    (info,) = [x for x in of(log, T.INFORMATION) if x.instr.floor is not None]
    assert info.instr.floor == 2 and info.instr.text() == "Take the elevator to floor 2"
    assert_crossed(10.0 - info.s, 2.0)
    assert info.pose.floor == 1
    after = [x for x in log if x.t > info.t]
    assert after[0].pose.floor == 2  # nothing more until the estimate is on floor 2
    assert after[0].instr == Instruction(T.TURN, Direction.LEFT, 90.0)
    proceed = next(x for x in after if x.instr.type is T.POI_DISTANCE)
    assert proceed.instr.text() == "front desk is in 8 meters"
    assert pol.done and log[-1].instr.subject == "You have arrived"


def test_default_building_routes_complete() -> None:
    plan = default_building()
    for start, goal in ROUTES.values():
        r = plan_route(plan, start, goal)
        pol = NavCogPolicy()
        log = run(pol, r, plan, walk_route(r))
        assert pol.done, (start, goal)
        rides = [x.instr for x in of(log, T.INFORMATION) if x.instr.floor is not None]
        assert [i.floor for i in rides] == [fc.to_floor for fc in r.floor_changes]
        assert len(of(log, T.VIBRATE_TURN_ONSET)) == len(r.turns)
        assert pol.reroutes == 0


# ---------------------------------------------------------------------------- landmarks
def _poi_plan() -> FloorPlan:
    door = Landmark("door", LandmarkType.DOOR, 20.0, 2.4, 1, "room 1")
    plan = long_l([door], width=5.0)
    box = shapely.box(29.7, -0.3, 30.3, 0.3)
    return dataclasses.replace(plan, obstacles=(Obstacle("bin", 1, box, "bin"),))


def test_landmark_and_obstacle_4_m_ahead_announced_once() -> None:
    plan = _poi_plan()
    r = plan_route(plan, "a", "c")
    log = run(NavCogPolicy(), r, plan, walk_route(r))
    (door,) = of(log, T.LANDMARK)
    assert door.instr == Instruction(T.LANDMARK, Direction.LEFT, subject="room 1")
    assert door.instr.text() == "room 1 on your left"  # atan(2.4 / 4) = 31 deg > 30
    assert 20.0 - door.s == pytest.approx(4.0, abs=DT + 1e-6)
    (obstacle,) = of(log, T.OBSTACLE)
    assert obstacle.instr == Instruction(T.OBSTACLE, Direction.AHEAD, subject="bin")
    assert 30.0 - obstacle.s == pytest.approx(4.0, abs=DT + 1e-6)


def test_landmark_repeats_only_after_20_s() -> None:
    plan = _poi_plan()
    r = plan_route(plan, "a", "c")
    # walk past the door, back (facing forward) and past it again twice
    pts = [(10.0, 0.0), (25.0, 0.0), (12.0, 0.0), (25.0, 0.0), (12.0, 0.0)]
    samples: list[Sample] = []
    t = 0.0
    for (x0, _), (x1, _) in itertools.pairwise(pts):
        n = round(abs(x1 - x0) / DT)
        for k in range(n):
            x = x0 + (x1 - x0) * k / n
            samples.append((round(t, 6), Pose(x, 0.0, 0.0, 1), x))
            t += DT
    log = run(NavCogPolicy(), r, plan, samples)
    times = [x.t for x in of(log, T.LANDMARK)]
    # first pass: x = 16 at t = 6; walking back (facing forward) it re-enters the 4 m at
    # x = 20, t = 20 (14 s later): not again; forward again past x = 16 at t = 32 (26 s
    # later, and left behind since): again; back once more at t = 46-50: too soon
    assert len(times) == 2
    assert times[0] == pytest.approx(6.0, abs=DT + 1e-6)
    assert times[1] - times[0] >= 20.0


def test_deterministic() -> None:
    plan = _poi_plan()
    r = plan_route(plan, "a", "c")
    samples = walk_route(r, speed=1.3)
    a = run(NavCogPolicy(), r, plan, samples)
    b = run(NavCogPolicy(), r, plan, samples)
    assert a == b
    pol = NavCogPolicy(NavCogConfig())
    assert run(pol, r, plan, samples) == a
    assert run(pol, r, plan, samples) == a  # reset() forgets the previous run


def test_short_first_leg_is_skipped() -> None:
    plan = long_l()
    r = plan_route(plan, "38.5,0,1", "c")
    assert len(RouteTracker(r, plan).legs) == 2
    log = run(NavCogPolicy(), r, plan, walk_route(r))
    spoken = [x.instr for x in log if not x.instr.is_vibration]
    # facing east at the start; the first announced leg goes north: turn left first
    assert spoken[0] == Instruction(T.TURN, Direction.LEFT, 90.0)
    assert spoken[1].type is T.POI_DISTANCE and spoken[1].amount == pytest.approx(20.0)


def test_leg_kinds_use_connector_thresholds() -> None:
    plan = make_plan(
        [("a", 0, 0, 1), ("b", 20, 0, 1), ("c", 20, 10, 1)],
        [("a", "b")],
        connectors=[("b", "c", LinkKind.STAIRS, 10.0)],
    )
    r = plan_route(plan, "a", "c")
    legs = RouteTracker(r, plan).legs
    assert [lg.kind for lg in legs] == [LinkKind.WALKWAY, LinkKind.STAIRS]
    assert isinstance(legs[1], Leg) and legs[1].on_connector


# ---------------------------------------------------------------------------- walking back
Move = tuple[str, float] | tuple[str, float, float]
"""("walk", x, y): straight there at 1 m/s; ("face", heading [rad]): rotate on the spot
at 90 deg/s (the shorter way); ("stand", seconds)."""


def scripted(moves: list[Move], *, x: float = 0.0, y: float = 0.0, h: float = 0.0) -> list[Sample]:
    """A scripted walker with perfect localization, sampled at 10 Hz (the third element is
    the distance walked)."""
    t, walked = 0.0, 0.0
    out: list[Sample] = [(0.0, Pose(x, y, h, 1), 0.0)]

    def emit() -> None:
        out.append((round(t, 6), Pose(x, y, h, 1), walked))

    for mv in moves:
        if mv[0] == "walk":
            x0, y0 = x, y
            x1, y1 = mv[1], mv[2]  # type: ignore[misc]
            seg = math.hypot(x1 - x0, y1 - y0)
            h = math.atan2(y1 - y0, x1 - x0)
            n = max(round(seg / DT), 1)
            for i in range(1, n + 1):
                x, y = x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n
                walked += seg / n
                t += DT
                emit()
        elif mv[0] == "face":
            for h_next in _rotate(h, mv[1], 90.0):
                h = h_next
                t += DT
                emit()
        else:
            for _ in range(round(mv[1] / DT)):
                t += DT
                emit()
    return out


def _t_at(samples: list[Sample], pred: object) -> float:
    """Time of the first sample whose pose satisfies ``pred``."""
    assert callable(pred)
    return next(t for t, pose, _ in samples if pred(pose))


def _spoken(log: list[Said]) -> list[Said]:
    return [x for x in log if not x.instr.is_vibration]


def test_tracker_of_the_policy_follows_a_walker_back_onto_the_previous_leg() -> None:
    """With the policy's settings (3 m, 1 m margin) the tracker returns to the previous leg
    3 m behind the corner, not on noise near it; progress is along the whole route."""
    plan = long_l()
    c = NavCogConfig()
    tr = RouteTracker(
        plan_route(plan, "a", "c"), plan, back_leg_m=c.back_leg_m, back_margin_m=c.back_leg_margin_m
    )
    for x in range(0, 41):
        tr.update(Pose(float(x), 0.0, 0.0, 1))
    tr.update(Pose(40.0, 1.0, math.pi / 2, 1))
    assert tr.leg == 1
    p = tr.update(Pose(38.0, 0.5, math.pi, 1))  # 2 m behind the corner: still the north leg
    assert p.leg == 1 and p.s_m == pytest.approx(40.5)
    p = tr.update(Pose(37.5, 2.5, math.pi, 1))  # 3.5 m from either leg: no margin
    assert p.leg == 1
    p = tr.update(Pose(36.5, 0.2, math.pi, 1))  # 3.5 m from the north leg, 0.2 from ours
    assert p.leg == 0 and p.s_m == pytest.approx(36.5)
    assert abs(p.heading_error_rad) == pytest.approx(math.pi)  # against the first leg
    p = tr.update(Pose(30.0, 0.0, math.pi, 1))
    assert p.leg == 0 and p.s_m == pytest.approx(30.0) and p.to_leg_end_m == pytest.approx(10.0)


def test_walking_back_along_the_previous_leg_after_a_turn() -> None:
    """The walker makes the turn (heading reached), then walks 10 m back along the first
    leg: "turn around" once 5 m back; facing the route again it is guided to the turn it
    left ("Proceed 10 meters, and turn left", approaching, the turn) and on to the goal."""
    plan = long_l()
    r = plan_route(plan, "a", "c")
    moves: list[Move] = [
        ("walk", 40.0, 0.0),
        ("face", math.pi / 2),
        ("stand", 1.0),
        ("face", math.pi),
        ("walk", 30.0, 0.0),
        ("face", -math.pi / 2),
        ("face", 0.0),
        ("walk", 40.0, 0.0),
        ("face", math.pi / 2),
        ("walk", 40.0, 20.0),
        ("stand", 3.0),
    ]
    samples = scripted(moves)
    pol = NavCogPolicy()
    log = run(pol, r, plan, samples)
    t_back = _t_at(samples, lambda p: p.x < 40.0 - 1e-9 and p.heading_rad > 3.0)
    # the turn at the corner, first time
    first_turn = of(log, T.TURN)[0]
    assert first_turn.instr == Instruction(T.TURN, Direction.LEFT, 90.0)
    reached = of(log, T.VIBRATE_HEADING_REACHED)
    assert reached[0].t < t_back
    # walking back: "Make a u-turn" just past 5 m back, within a few seconds
    (around,) = [x for x in of(log, T.TURN) if x.instr.amount == 180.0]
    assert around.instr == Instruction(T.TURN, Direction.LEFT, 180.0)
    assert around.instr.text() == "Make a u-turn"
    assert 40.0 - around.pose.x == pytest.approx(5.0, abs=DT + 1e-6)
    assert around.t - t_back < 6.0
    assert pol.wrong_ways == 1 and pol.reroutes == 0
    # nothing else is said between the turn and the u-turn request but the leg's message
    between = [x.instr for x in _spoken(log) if first_turn.t < x.t < around.t]
    assert [i.type for i in between] == [T.POI_DISTANCE]
    # facing east again: guided back to the missed turn
    after = [x for x in log if x.t > around.t]
    assert after[0].instr.type is T.VIBRATE_HEADING_REACHED
    assert abs(wrap_angle(after[0].pose.heading_rad)) < math.radians(20.0)
    proceed = after[1]
    assert proceed.t == after[0].t and proceed.instr.type is T.FORWARD
    assert proceed.instr.then == Instruction(T.TURN, Direction.LEFT, 90.0)
    assert proceed.instr.amount == pytest.approx(10.0)
    assert proceed.instr.text() == "Proceed 10 meters, and turn left"
    (appr,) = [x for x in of(after, T.APPROACHING)]
    assert appr.instr.direction is Direction.LEFT
    assert 40.0 - appr.pose.x == pytest.approx(6.0, abs=DT + 1e-6)
    (onset,) = of(after, T.VIBRATE_TURN_ONSET)
    (again,) = of(after, T.TURN)
    assert again.t == onset.t and again.instr == Instruction(T.TURN, Direction.LEFT, 90.0)
    assert 40.0 - again.pose.x == pytest.approx(2.0, abs=DT + 1e-6)
    # the turn made again, and on to the goal
    dest = [x for x in of(after, T.POI_DISTANCE) if x.t > again.t]
    assert dest and dest[0].instr.amount == pytest.approx(20.0)
    assert pol.done and log[-1].instr.subject == "You have arrived"


def test_walking_back_instead_of_making_the_turn() -> None:
    """Told to turn left, the walker turns right round (never facing north) and walks back
    along the leg: the turn is given up, "turn around", then the leg and the turn again."""
    plan = long_l()
    r = plan_route(plan, "a", "c")
    moves: list[Move] = [
        ("walk", 39.0, 0.0),
        ("face", -math.pi / 2),
        ("face", math.pi),
        ("walk", 29.0, 0.0),
        ("face", -math.pi / 2),
        ("face", 0.0),
        ("walk", 40.0, 0.0),
        ("face", math.pi / 2),
        ("walk", 40.0, 20.0),
        ("stand", 3.0),
    ]
    pol = NavCogPolicy()
    log = run(pol, r, plan, scripted(moves))
    turns = of(log, T.TURN)
    assert turns[0].instr == Instruction(T.TURN, Direction.LEFT, 90.0)
    assert turns[1].instr.amount == 180.0
    assert 39.0 - turns[1].pose.x == pytest.approx(5.0, abs=DT + 1e-6)
    assert pol.wrong_ways == 1
    nxt = [x.instr for x in _spoken(log) if x.t > turns[1].t]
    assert nxt[0].text() == "Proceed 10 meters, and turn left"  # 11 m from x = 29
    assert nxt[1].type is T.APPROACHING
    assert nxt[2] == Instruction(T.TURN, Direction.LEFT, 90.0)
    assert len(of(log, T.VIBRATE_TURN_ONSET)) == 2
    assert pol.done and pol.reroutes == 0


def _stairs_plan() -> FloorPlan:
    """a(0,0) -> b(20,0) -> c(20,10) -> d(40,10) -> e(40,30): left, right, left."""
    return make_plan(
        [("a", 0, 0, 1), ("b", 20, 0, 1), ("c", 20, 10, 1), ("d", 40, 10, 1), ("e", 40, 30, 1)],
        [("a", "b"), ("b", "c"), ("c", "d"), ("d", "e")],
    )


def test_walking_back_over_two_legs_is_followed_leg_by_leg() -> None:
    """After the second turn the walker goes back over both earlier legs; told to turn
    around it keeps going, then turns round on the first leg: both turns are given again."""
    plan = _stairs_plan()
    r = plan_route(plan, "a", "e")
    moves: list[Move] = [
        ("walk", 20.0, 0.0),
        ("face", math.pi / 2),
        ("walk", 20.0, 10.0),
        ("face", 0.0),
        ("walk", 22.0, 10.0),
        ("face", math.pi),
        ("walk", 20.0, 10.0),
        ("face", -math.pi / 2),
        ("walk", 20.0, 0.0),
        ("face", math.pi),
        ("walk", 10.0, 0.0),
        ("face", -math.pi / 2),
        ("face", 0.0),
        ("walk", 20.0, 0.0),
        ("face", math.pi / 2),
        ("walk", 20.0, 10.0),
        ("face", 0.0),
        ("walk", 40.0, 10.0),
        ("face", math.pi / 2),
        ("walk", 40.0, 30.0),
        ("stand", 3.0),
    ]
    pol = NavCogPolicy()
    log = run(pol, r, plan, scripted(moves))
    around = [x for x in of(log, T.TURN) if x.instr.amount == 180.0]
    assert pol.wrong_ways == 1 and pol.reroutes == 0
    # 5 m back from the furthest progress (2 m into the third leg): 3 m down the second
    assert around[0].pose.x == pytest.approx(20.0)
    assert around[0].pose.y == pytest.approx(7.0, abs=DT + 1e-6)
    # not heeded: repeated (as the heading now asks) 15 s later, on the first leg
    assert len(around) == 2 and around[1].t - around[0].t == pytest.approx(15.0)
    assert around[1].pose.y == pytest.approx(0.0) and around[1].pose.x < 20.0
    texts = [x.instr.text() for x in _spoken(log) if x.t > around[1].t]
    assert texts[0] == "Proceed 10 meters, and turn left"
    assert "Turn left" in texts and "Turn right" in texts
    assert texts.index("Turn left") < texts.index("Turn right")
    assert len(of(log, T.VIBRATE_TURN_ONSET)) == 2 + 2 + 1
    assert pol.done


def test_an_estimate_lagging_behind_a_turn_just_made_does_not_undo_it() -> None:
    """The walker turned north at the corner; the estimate stays 3.5 m back on the first
    leg for a while (facing north): no step back, no turn around, no second turn."""
    plan = long_l()
    r = plan_route(plan, "a", "c")
    samples = scripted([("walk", 40.0, 0.0), ("face", math.pi / 2), ("stand", 0.5)])
    t = samples[-1][0]
    lag = [(round(t + DT * (k + 1), 6), Pose(36.5, 0.3, math.pi / 2, 1), 0.0) for k in range(30)]
    rest = scripted([("walk", 40.0, 20.0), ("stand", 3.0)], x=40.0, y=0.0, h=math.pi / 2)
    t0 = lag[-1][0] + DT
    samples += lag + [(round(t0 + ts, 6), p, s) for ts, p, s in rest]
    pol = NavCogPolicy()
    log = run(pol, r, plan, samples)
    assert len(of(log, T.TURN)) == 1 and pol.wrong_ways == 0
    forward = of(log, T.FORWARD)
    assert forward[0].instr.then is not None  # "Proceed 40 meters, and turn left"
    assert all(x.instr.then is None for x in forward[1:])  # the countdown only
    assert [x.instr.type for x in _spoken(log) if x.t > of(log, T.TURN)[0].t] == [
        T.POI_DISTANCE,
        T.INFORMATION,
    ]
    assert pol.done and pol.reroutes == 0
    # the tracker did go back to the first leg; the navigation stayed on the second
    pol.reset(r, plan)
    states = set()
    for ts, pose, _ in samples:
        pol.act(Observation(ts, pose))
        if (ts, pose, 0.0) in lag:
            states.add((pol.tracker.leg, pol.step_index))
    assert states == {(0, 1)}


# ---------------------------------------------------------------------------- not progressing
def test_standing_still_after_proceed_repeats_it_every_15_s() -> None:
    """A walker stopped at the start (at a wall ahead, say) facing the route for 30 s:
    "Proceed 40 meters, and turn left" again at 15 s and 30 s."""
    plan = long_l()
    r = plan_route(plan, "a", "c")
    log = run(NavCogPolicy(), r, plan, scripted([("stand", 31.0)]))
    spoken = _spoken(log)
    assert [x.t for x in spoken] == pytest.approx([0.0, 15.0, 30.0])
    assert all(x.instr.text() == "Proceed 40 meters, and turn left" for x in spoken)


def test_a_walker_stopping_on_the_way_hears_the_remaining_distance_15_s_later() -> None:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    samples = scripted([("walk", 12.0, 0.0), ("stand", 31.0), ("walk", 40.0, 0.0)])
    log = run(NavCogPolicy(), r, plan, samples)
    t_stop = _t_at(samples, lambda p: p.x >= 12.0 - 1e-9)
    repeats = [x for x in of(log, T.FORWARD) if t_stop < x.t < t_stop + 31.0]
    # the last progress mark (2 m steps) was passed at 12 m
    assert [x.t - t_stop for x in repeats] == pytest.approx([15.0, 30.0], abs=DT + 1e-6)
    assert all(x.instr.text() == "Proceed 25 meters, and turn left" for x in repeats)
    assert all(x.instr.amount == pytest.approx(28.0) for x in repeats)
    # walking on, the usual messages, and no more repeats
    assert len(of(log, T.APPROACHING)) == 1 and len(of(log, T.TURN)) == 1


def test_standing_still_facing_a_side_wall_asks_for_the_heading_at_15_s() -> None:
    """Told to proceed, the walker turns to the wall beside it and stands: at 15 s it is
    asked to turn back (repeated at 30 s); facing the route, "Proceed" again."""
    plan = long_l()
    r = plan_route(plan, "a", "c")
    moves: list[Move] = [("stand", 1.0), ("face", math.pi / 2), ("stand", 31.0), ("face", 0.0)]
    log = run(NavCogPolicy(), r, plan, scripted(moves))
    spoken = _spoken(log)
    assert spoken[0].t == 0.0 and spoken[0].instr.type is T.FORWARD
    assert [x.t for x in spoken[1:3]] == pytest.approx([15.0, 30.0])
    assert all(x.instr == Instruction(T.TURN, Direction.RIGHT, 90.0) for x in spoken[1:3])
    k = log.index(of(log, T.VIBRATE_HEADING_REACHED)[0])
    assert log[k + 1].instr.text() == "Proceed 40 meters, and turn left"


@pytest.mark.parametrize("name", ["walk_route", "wrong_way", "standing"])
def test_walking_back_and_stalls_are_deterministic(name: str) -> None:
    plan = long_l()
    r = plan_route(plan, "a", "c")
    if name == "walk_route":
        samples = walk_route(r, speed=1.3)
    elif name == "wrong_way":
        samples = scripted([("walk", 40.0, 0.0), ("face", math.pi), ("walk", 25.0, 0.0)])
    else:
        samples = scripted([("stand", 40.0)])
    pol = NavCogPolicy()
    assert run(pol, r, plan, samples) == run(pol, r, plan, samples)


def _deep_fork(policy: NavCogPolicy) -> NavCogPolicy:
    """The reference fork: a deep copy sharing the plan, the route and its tables."""
    import copy

    p: Any = policy
    static = (p._plan, p._graph, p._route, p._goal, p.config, p._steps, p._leg_step, p._items)
    memo: dict[int, Any] = {id(v): v for v in static if v is not None}
    return copy.deepcopy(policy, memo)


def test_fork_goes_on_alone_as_a_deep_copy_would() -> None:
    """A fork fed other estimates (off to one side, turned) says what a deep copy would,
    and the policy it was forked from goes on as if never forked: the MPC agent forks
    NavCog at every decision for its closed-loop default sequence."""
    plan = default_building()
    route = plan_route(plan, *ROUTES["route1"])
    samples = walk_route(route)
    pol, ref = NavCogPolicy(), NavCogPolicy()
    pol.reset(route, plan)
    ref.reset(route, plan)
    ends = -math.inf
    said: list[tuple[float, Instruction]] = []
    forks = 0
    for k, (t, pose, _) in enumerate(samples):
        speaking = t < ends - 1e-9
        out = pol.act(Observation(t, pose, speaking, ends))
        assert out == ref.act(Observation(t, pose, speaking, ends))
        speech = [i for i in out if not i.is_vibration]
        if speech:
            ends = t + speech[0].duration_s()
        said += [(t, i) for i in out]
        if k % 40 == 20:  # run a fork and a deep copy ahead on other estimates
            forks += 1
            twin, deep = pol.fork(), _deep_fork(pol)
            for t2, p2, _ in samples[k + 1 : k + 81]:
                off = Pose(p2.x + 0.9, p2.y - 0.6, p2.heading_rad + 0.5, p2.floor)
                assert twin.act(Observation(t2, off, False, ends)) == deep.act(
                    Observation(t2, off, False, ends)
                )
            assert twin.speed_mps == deep.speed_mps and twin.done == deep.done
            tr, tr_ref = pol.tracker, ref.tracker  # the original's progress untouched
            assert (tr.leg, tr.s_m) == (tr_ref.leg, tr_ref.s_m)
            assert vars(tr).keys() == vars(tr_ref).keys()
            for name, v in vars(tr).items():
                if isinstance(v, dict | int | float):
                    assert v == vars(tr_ref)[name], name
    assert forks > 10 and len(said) > 10 and pol.done
