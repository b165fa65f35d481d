"""Simulated walkers: profiles, populations and the walker's reactions to instructions."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import FrozenInstanceError, replace

import numpy as np
import pytest
from mapkit import make_plan
from scipy import stats

from pingnav.building.default import default_building
from pingnav.building.model import FloorPlan, LinkKind
from pingnav.building.raster import FloorRaster, floor_rasters
from pingnav.building.route import plan_route, wrap_angle
from pingnav.experiments.calibration import CalibrationConfig, simulate_walk
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.walkers import (
    EventKind,
    ProfileError,
    Walker,
    WalkerConfig,
    WalkerMode,
    WalkerProfile,
    floors_between,
    sample_population,
    sample_profile,
    shared_rasters,
)
from pingnav.walkers.config import DEFAULT_WALKER_CONFIG

DT = 0.1
TURN_TYPES = ("turn", "diagonal_turn", "slight_turn")


@pytest.fixture(scope="module")
def plan() -> FloorPlan:
    return default_building()


@pytest.fixture(scope="module")
def rasters(plan: FloorPlan) -> dict[int, FloorRaster]:
    return shared_rasters(plan)


def steady(**overrides: float | str) -> WalkerProfile:
    """A profile without any randomness in what the tests look at."""
    base = WalkerProfile(
        preferred_speed_mps=1.0,
        reaction_sd_s=0.0,
        rotation_sd_frac=0.0,
        pause_prob=0.0,
        anticipation=0.0,
        over_rotation_sd_deg=0.0,
        vibration_reliance=0.0,
        vibration_reaction_sd_s=0.0,
        initial_heading_sd_deg=0.0,
        veer_bias_deg_per_step=0.0,
        veer_noise_deg_per_step=0.0,
        contact_stop_prob=0.0,
        info_pause_prob=0.0,
    )
    return replace(base, **overrides)  # type: ignore[arg-type]


def atrium_walker(plan: FloorPlan, profile: WalkerProfile, seed: int = 0) -> Walker:
    """A walker in the first floor's open atrium, heading east."""
    return Walker(plan, profile, Pose(30.0, 0.0, 0.0, 1), np.random.default_rng(seed))


def run(walker: Walker, seconds: float, schedule: dict[int, list[Instruction]] | None = None):
    """Step ``seconds``; ``schedule`` maps step index -> instructions starting then."""
    poses = [walker.pose]
    for k in range(round(seconds / DT)):
        ins = (schedule or {}).get(k)
        poses.append(walker.step(DT, ins))
    return poses


def events(walker: Walker, kind: EventKind):
    return [e for e in walker.events if e.kind is kind]


# ---------------------------------------------------------------------- profiles


def test_profiles_round_trip_through_dicts_and_json() -> None:
    rng = np.random.default_rng(3)
    profiles = [
        WalkerProfile(),
        sample_profile(rng),
        sample_profile(rng, aid="guide_dog"),
        *sample_population(rng, 5, wide=True),
    ]
    for p in profiles:
        d = p.to_dict()
        assert all(isinstance(v, (int, float, str)) for v in d.values())
        assert WalkerProfile.from_dict(d) == p
        assert WalkerProfile.from_dict(json.loads(json.dumps(d))) == p
    assert WalkerProfile.from_dict({"reaction_mean_s": 2}) == WalkerProfile(reaction_mean_s=2.0)


def test_profile_dicts_with_errors_are_refused() -> None:
    with pytest.raises(ProfileError, match=r"unknown field.*bogus"):
        WalkerProfile.from_dict({"bogus": 1.0})
    with pytest.raises(ProfileError, match="preferred_speed_mps"):
        WalkerProfile.from_dict({"preferred_speed_mps": "fast"})
    with pytest.raises(ProfileError, match="pause_prob"):
        WalkerProfile.from_dict({"pause_prob": 1.5}, source="manifest.json")
    with pytest.raises(ProfileError, match="mobility_aid"):
        WalkerProfile(mobility_aid="wheelchair")
    with pytest.raises(ProfileError, match="reaction_mean_s"):
        WalkerProfile(reaction_mean_s=-1.0)
    with pytest.raises(ProfileError, match=r"manifest\.json"):
        WalkerProfile.from_dict({"pause_prob": 1.5}, source="manifest.json")


def test_population_is_diverse_and_seeded() -> None:
    a = sample_population(np.random.default_rng(0), 27)
    b = sample_population(np.random.default_rng(0), 27)
    assert a == b
    assert sum(p.mobility_aid == "guide_dog" for p in a) == 3  # one in nine
    cane = [p for p in a if p.mobility_aid == "cane"]
    dog = [p for p in a if p.mobility_aid == "guide_dog"]
    assert np.mean([p.preferred_speed_mps for p in dog]) > np.mean(
        [p.preferred_speed_mps for p in cane]
    )
    for name in ("reaction_mean_s", "rotation_90_s", "turn_speed_factor", "veer_bias_deg_per_step"):
        assert np.std([getattr(p, name) for p in cane]) > 0.0, name
    for p in a:  # speed, step length and cadence agree
        assert p.cadence_steps_per_s == pytest.approx(p.preferred_speed_mps / p.step_length_m)


def test_wide_population_is_wider() -> None:
    narrow = sample_population(np.random.default_rng(1), 200, guide_dog_share=0.0)
    wide = sample_population(np.random.default_rng(1), 200, wide=True, guide_dog_share=0.0)
    for name in ("preferred_speed_mps", "reaction_mean_s", "veer_bias_deg_per_step"):
        assert np.std([getattr(p, name) for p in wide]) > 1.5 * np.std(
            [getattr(p, name) for p in narrow]
        ), name


def test_population_literature_figures() -> None:
    pop = sample_population(np.random.default_rng(5), 400, guide_dog_share=0.0)
    speeds = [p.preferred_speed_mps for p in pop]
    assert 1.0 < np.mean(speeds) < 1.2  # cane users' preferred pace (before slow-downs)
    assert np.mean([p.over_rotation_deg for p in pop]) == pytest.approx(13.4, abs=0.6)
    assert np.mean([p.over_rotation_slight_deg for p in pop]) == pytest.approx(17.4, abs=0.6)
    assert np.mean([p.vibration_reaction_mean_s for p in pop]) == pytest.approx(0.91, abs=0.05)
    dogs = sample_population(np.random.default_rng(5), 100, guide_dog_share=1.0)
    assert 1.1 < np.mean([p.preferred_speed_mps for p in dogs]) < 1.4


# ---------------------------------------------------------------------- walking


def test_without_veering_the_walker_walks_straight_down_a_corridor(plan: FloorPlan) -> None:
    w = Walker(plan, steady(), Pose(0.0, 0.0, 0.0, -1), np.random.default_rng(0))
    poses = [w.pose]
    while w.pose.x < 15.5:
        poses.append(w.step(DT))
        assert w.t_s < 30.0
    assert max(abs(p.y) for p in poses) < 0.1
    assert max(abs(wrap_angle(p.heading_rad)) for p in poses) < 1e-9
    assert not events(w, EventKind.CANE_CONTACT)
    # the pedometer: distance walked and heel strikes at the step length
    assert w.distance_m == pytest.approx(
        sum(a.distance_to(b) for a, b in itertools.pairwise(poses))
    )
    assert w.step_count == pytest.approx(w.distance_m / w.profile.step_length_m, abs=2)
    assert w.speed_mps == pytest.approx(1.0)


def test_veering_walker_touches_the_wall_and_realigns(plan: FloorPlan) -> None:
    # heading 12 deg toward the right wall of a 3 m corridor, no random veering
    p = steady(recovery_turn_deg=4.0, sidestep_m=0.2)
    w = Walker(plan, p, Pose(0.0, 0.0, math.radians(-12.0), -1), np.random.default_rng(0))
    run(w, 12.0)
    contacts = events(w, EventKind.CANE_CONTACT)
    assert contacts and contacts[0].info["side"] in ("right", "ahead")
    rec = events(w, EventKind.RECOVERED)
    assert rec and rec[0].t_s > contacts[0].t_s
    # re-aligned with the corridor, turned slightly away from the wall
    assert 0.0 < math.degrees(w.pose.heading_rad) < 10.0
    assert -1.5 + 0.25 <= w.pose.y < 0.0
    assert w.pose.x > 8.0


def test_wall_ahead_makes_it_wait_and_forward_resumes(plan: FloorPlan) -> None:
    w = Walker(plan, steady(wall_wait_s=30.0), Pose(40.0, 0.0, 0.0, -1), np.random.default_rng(0))
    run(w, 10.0)  # the basement's east corridor ends at x = 45.5
    assert events(w, EventKind.WAIT)
    assert w.speed_mps == 0.0
    x_wait = w.pose.x
    run(w, 1.0, {0: [Instruction(InstructionType.FORWARD, Direction.AHEAD, 10.0)]})
    assert events(w, EventKind.RESUME)
    run(w, 8.0)
    assert w.pose.x < x_wait - 2.0  # it turned to the free way and walks back


# ---------------------------------------------------------------------- turns


def test_reaction_time_sets_the_turn_onset(plan: FloorPlan) -> None:
    w = atrium_walker(plan, steady(reaction_mean_s=2.0))
    turn = Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
    poses = run(w, 10.0, {30: [turn]})  # onset at t = 3.0 s
    heard = [e for e in events(w, EventKind.HEARD) if e.info["type"] == "turn"]
    onset = events(w, EventKind.TURN_ONSET)
    assert heard[0].t_s == pytest.approx(3.0)
    assert onset[0].t_s - heard[0].t_s == pytest.approx(2.0, abs=0.3)
    # and the pose shows it: the heading holds until then and turns left after
    first_turned = next(k for k, q in enumerate(poses) if q.heading_rad > 0.02)
    assert first_turned * DT == pytest.approx(5.0, abs=0.3)


def test_left_turn_of_90_deg_changes_heading_by_90_plus_over_rotation(plan: FloorPlan) -> None:
    w = atrium_walker(plan, steady(over_rotation_deg=10.0))
    run(w, 8.0, {10: [Instruction(InstructionType.TURN, Direction.LEFT, 90.0)]})
    end = events(w, EventKind.TURN_END)[0]
    assert end.info["cause"] == "own"
    assert end.info["rotated_deg"] == pytest.approx(100.0, abs=0.01)
    assert math.degrees(w.pose.heading_rad) == pytest.approx(100.0, abs=0.01)
    # sampled users: within their over-rotation's spread of 90 deg
    for p in sample_population(np.random.default_rng(7), 10, guide_dog_share=0.0):
        p = replace(p, vibration_reliance=0.0, veer_noise_deg_per_step=0.0, anticipation=0.0)
        w = atrium_walker(plan, p, seed=1)
        run(w, 12.0, {5: [Instruction(InstructionType.TURN, Direction.LEFT, 90.0)]})
        change = events(w, EventKind.TURN_END)[0].info["rotated_deg"]
        bound = 3.0 * p.over_rotation_sd_deg + 0.5
        assert abs(change - 90.0 - p.over_rotation_deg) <= bound


def test_right_turn_turns_clockwise(plan: FloorPlan) -> None:
    w = atrium_walker(plan, steady(over_rotation_deg=0.0))
    run(w, 8.0, {5: [Instruction(InstructionType.TURN, Direction.RIGHT, 90.0)]})
    assert math.degrees(w.pose.heading_rad) == pytest.approx(-90.0, abs=0.01)
    assert w.pose.y < -1.0


def test_slight_turns_over_rotate_more_than_right_angles(plan: FloorPlan) -> None:
    rng = np.random.default_rng(11)
    over: dict[str, list[float]] = {"slight": [], "right": []}
    for i, p in enumerate(sample_population(rng, 30, guide_dog_share=0.0)):
        p = replace(p, vibration_reliance=0.0)  # turns judged by the walker alone
        w = atrium_walker(plan, p, seed=i)
        for k, amount in enumerate((30.0, 90.0, 45.0, 90.0)):
            kind = InstructionType.SLIGHT_TURN if amount < 60 else InstructionType.TURN
            side = Direction.LEFT if k % 2 else Direction.RIGHT
            n0 = len(w.events)
            run(w, 12.0, {0: [Instruction(kind, side, amount)]})
            end = next(e for e in w.events[n0:] if e.kind is EventKind.TURN_END)
            over["slight" if amount < 60 else "right"].append(abs(end.info["rotated_deg"]) - amount)
    assert np.mean(over["slight"]) > np.mean(over["right"]) + 1.5
    assert np.mean(over["right"]) == pytest.approx(13.4, abs=3.0)


def test_vibration_reliant_user_stops_after_the_heading_reached_vibration(
    plan: FloorPlan,
) -> None:
    p = steady(vibration_reliance=1.0, vibration_reaction_mean_s=0.8, over_rotation_deg=5.0)
    turn = Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
    vib = Instruction(InstructionType.VIBRATE_HEADING_REACHED)

    # without the vibration it keeps turning past its own estimate, to its limit
    w0 = atrium_walker(plan, p)
    run(w0, 10.0, {0: [turn]})
    end0 = events(w0, EventKind.TURN_END)[0]
    assert end0.info["cause"] == "limit"
    assert end0.info["rotated_deg"] == pytest.approx(90.0 + 5.0 + p.vibration_wait_deg, abs=0.01)

    # with it (sent once 60 deg are turned) it slows to a stop over its reaction time
    w = atrium_walker(plan, p)
    w.step(DT, turn)
    t_vib = None
    while w.t_s < 10.0:
        if t_vib is None and w.turning and math.degrees(w.pose.heading_rad) >= 60.0:
            t_vib = w.t_s
            w.step(DT, vib)
        else:
            w.step(DT)
    assert t_vib is not None
    end = events(w, EventKind.TURN_END)[0]
    assert end.info["cause"] == "vibration"
    assert end.t_s - t_vib == pytest.approx(0.8, abs=0.05)
    assert 60.0 < end.info["rotated_deg"] < 90.0 < end0.info["rotated_deg"]


def test_a_new_turn_replaces_the_one_in_progress(plan: FloorPlan) -> None:
    p = steady(reaction_mean_s=0.5, over_rotation_deg=0.0, over_rotation_slight_deg=0.0)
    w = atrium_walker(plan, p)
    left = Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
    right = Instruction(InstructionType.SLIGHT_TURN, Direction.RIGHT, 30.0)
    run(w, 8.0, {0: [left], 8: [right]})
    ends = events(w, EventKind.TURN_END)
    assert [e.info["cause"] for e in ends] == ["replaced", "own"]
    first = ends[0].info["rotated_deg"]
    assert 0.0 < first < 90.0
    assert math.degrees(w.pose.heading_rad) == pytest.approx(first - 30.0, abs=0.01)


def test_pausing_user_stops_before_turning(plan: FloorPlan) -> None:
    """P1's habit: once it has decided to turn, it stops, hesitates, then turns."""
    w = atrium_walker(plan, steady(reaction_mean_s=2.5, pause_prob=1.0, pause_mean_s=1.5))
    speeds = []
    schedule = {20: [Instruction(InstructionType.TURN, Direction.LEFT, 90.0)]}
    for k in range(120):
        w.step(DT, schedule.get(k))
        speeds.append((w.t_s, w.speed_mps))
    pause = events(w, EventKind.PAUSE)[0]
    onset = events(w, EventKind.TURN_ONSET)[0]
    assert pause.info["reason"] == "turn"
    assert pause.t_s == pytest.approx(2.0 + 2.5, abs=DT)  # at its decision time
    assert onset.t_s == pytest.approx(pause.t_s + pause.info["duration_s"], abs=DT + 1e-9)
    # it decelerates (at 1.5 m/s^2) to a stop, or as far as the pause lets it
    slowest = min(v for t, v in speeds if pause.t_s < t <= onset.t_s)
    assert slowest <= max(0.0, 1.0 - 1.5 * pause.info["duration_s"]) + 0.1
    # without the habit, the same user turns at its decision time
    w2 = atrium_walker(plan, steady(reaction_mean_s=2.5))
    run(w2, 8.0, schedule)
    assert events(w2, EventKind.TURN_ONSET)[0].t_s == pytest.approx(4.5, abs=DT)


def test_anticipating_user_turns_at_the_opening_before_its_reaction_time(
    plan: FloorPlan,
) -> None:
    # the basement's west end: walking north from (-16, -5), the corridor to the stairs
    # opens on the right at y = -1.5
    start = Pose(-16.0, -5.0, math.pi / 2, -1)
    p = steady(reaction_mean_s=4.0, anticipation=1.0)
    right = Instruction(InstructionType.TURN, Direction.RIGHT, 90.0)
    w = Walker(plan, p, start, np.random.default_rng(0))
    poses = run(w, 12.0, {0: [right]})
    onset = events(w, EventKind.TURN_ONSET)[0]
    assert onset.info["anticipated"]
    assert onset.t_s < 4.0
    assert -2.0 < poses[round(onset.t_s / DT)].y < 0.0  # at the opening
    # the same user without anticipation turns when its reaction time is up
    w2 = Walker(plan, replace(p, anticipation=0.0), start, np.random.default_rng(0))
    run(w2, 12.0, {0: [right]})
    assert events(w2, EventKind.TURN_ONSET)[0].t_s == pytest.approx(4.0, abs=DT)


def test_walled_in_at_its_reaction_time_a_walker_walks_on_to_the_opening(
    plan: FloorPlan,
) -> None:
    start = Pose(-16.0, -6.0, math.pi / 2, -1)
    w = Walker(plan, steady(reaction_mean_s=1.0), start, np.random.default_rng(0))
    poses = run(w, 12.0, {0: [Instruction(InstructionType.TURN, Direction.RIGHT, 90.0)]})
    onset = events(w, EventKind.TURN_ONSET)[0]
    assert onset.t_s > 3.0  # not at 1 s, beside the wall
    assert -2.5 < poses[round(onset.t_s / DT)].y < 0.0
    assert w.pose.x > -15.0  # and went down the corridor to the east


def test_a_turn_taken_too_early_into_a_wall_trails_the_wall_to_the_opening(
    plan: FloorPlan,
) -> None:
    """Regression (route1, seed 1): the basement's lockers corridor (y = -15, 2 m wide) runs
    east; the north corridor x = 30 opens on its left over x = 28.75..31.25. Told "Turn
    left" at x = 21, the walker feels for the opening for 4 m, turns anyway at x ~ 25 and
    faces the wall. It must not walk back west: it turns back east (its heading before the
    turn), trails the wall and takes the turn where the cane finds the opening."""
    w = Walker(plan, steady(), Pose(21.0, -15.0, 0.0, -1), np.random.default_rng(0))
    poses = run(w, 25.0, {0: [Instruction(InstructionType.TURN, Direction.LEFT, 90.0)]})
    retry = events(w, EventKind.TURN_RETRY)
    assert len(retry) == 1 and retry[0].info["direction"] == "left"
    assert retry[0].info["amount_deg"] == 90.0
    onsets = events(w, EventKind.TURN_ONSET)
    assert len(onsets) == 2
    first_end = events(w, EventKind.TURN_END)[0]
    assert poses[round(first_end.t_s / DT)].x < 28.5  # the first turn was too early
    k_retry, k_onset = round(retry[0].t_s / DT), round(onsets[1].t_s / DT)
    x_retry = poses[k_retry].x
    back = events(w, EventKind.RECOVERED)[0]
    assert back.t_s > retry[0].t_s
    # it turned back east (not west) and trailed the wall, the turn still pending ...
    for q in poses[round(back.t_s / DT) : k_onset]:
        assert abs(wrap_angle(q.heading_rad)) < math.radians(30.0)
    assert min(q.x for q in poses[k_retry:]) > x_retry - 0.2
    # ... to the opening, where it turned left, up the north corridor
    assert 28.75 < poses[k_onset].x < 31.25
    assert 28.75 < w.pose.x < 31.25 and w.pose.y > -8.0
    assert not events(w, EventKind.WAIT)


def test_an_early_turn_with_no_opening_ahead_is_given_up_never_walked_back(
    plan: FloorPlan,
) -> None:
    """Walking east along the basement's main corridor (3 m wide), told "Turn left" where
    the left wall goes on to the corridor's end: it turns into the wall, turns back east,
    trails the wall for at most WalkerConfig.trail_search_m, gives the turn up and walks on east; it
    never turns back west by itself while the way east is open."""
    w = Walker(plan, steady(), Pose(26.0, 0.0, 0.0, -1), np.random.default_rng(0))
    poses = run(w, 20.0, {0: [Instruction(InstructionType.TURN, Direction.LEFT, 90.0)]})
    retry = events(w, EventKind.TURN_RETRY)
    assert len(retry) == 1
    gave_up = [e for e in events(w, EventKind.IGNORED) if e.info["reason"] == "no opening"]
    assert len(gave_up) == 1
    k_retry = round(retry[0].t_s / DT)
    trail = poses[k_retry + 1 : round(gave_up[0].t_s / DT)]
    assert 4.0 < trail[-1].x - poses[k_retry].x < 6.0
    for q in poses[k_retry:]:
        assert abs(wrap_angle(q.heading_rad)) < math.radians(120.0)
    assert w.pose.x > 40.0
    assert len(events(w, EventKind.TURN_ONSET)) == 1


def test_a_turn_over_rotated_into_the_wall_at_the_opening_is_corrected_not_retried(
    plan: FloorPlan,
) -> None:
    """Walking south down the first floor's x = -15 corridor into the main corridor (y = 0),
    told "Turn left" at the junction, a vibration-reliant walker with no vibration turns
    133 deg and faces the main corridor's north wall. The way it was told to take (east)
    is open: it re-aligns with it at once (no wait, no turning back to trail the wall)."""
    p = steady(vibration_reliance=1.0, vibration_wait_deg=30.0, reaction_mean_s=1.0)
    w = Walker(plan, p, Pose(-15.0, 8.0, -math.pi / 2, 1), np.random.default_rng(0))
    run(w, 20.0, {40: [Instruction(InstructionType.TURN, Direction.LEFT, 90.0)]})
    end = events(w, EventKind.TURN_END)[0]
    assert end.info["rotated_deg"] > 120.0
    contact = next(e for e in events(w, EventKind.CANE_CONTACT) if e.t_s >= end.t_s)
    assert contact.info["side"] == "ahead" and contact.t_s - end.t_s < 0.5
    rec = next(e for e in events(w, EventKind.RECOVERED) if e.t_s > contact.t_s)
    assert rec.t_s - contact.t_s < 2.0
    assert -120.0 < rec.info["heading_change_deg"] < -45.0  # back to the right, toward east
    assert not events(w, EventKind.WAIT) and not events(w, EventKind.TURN_RETRY)
    assert w.pose.x > -8.0 and abs(w.pose.y) < 1.5


def test_a_blocked_walker_goes_on_along_the_cross_corridor_not_back(plan: FloorPlan) -> None:
    """Walking north up the basement's x = 30 corridor into the T-junction with the main
    corridor (its north wall at y = 1.5), it stops at the wall and, with no instruction,
    goes on by itself east or west, the free ways closest to where it walked, not back
    south."""
    p = steady(wall_wait_s=1.0)
    w = Walker(plan, p, Pose(30.0, -8.0, math.pi / 2, -1), np.random.default_rng(0))
    poses = run(w, 20.0)
    wait = events(w, EventKind.WAIT)
    assert len(wait) == 1
    rec = next(e for e in events(w, EventKind.RECOVERED) if e.t_s > wait[0].t_s)
    assert abs(rec.info["heading_change_deg"]) == pytest.approx(90.0, abs=25.0)
    for q in poses[round(rec.t_s / DT) :]:
        assert abs(wrap_angle(q.heading_rad - math.pi / 2)) < math.radians(120.0)
    assert abs(w.pose.x - 30.0) > 6.0 and abs(w.pose.y) < 1.5


def test_approaching_slows_the_walker(plan: FloorPlan) -> None:
    p = steady(approach_slow_factor=0.5, approach_slow_s=3.0)
    a = Walker(plan, p, Pose(-14.0, 0.0, 0.0, -1), np.random.default_rng(0))
    b = Walker(plan, p, Pose(-14.0, 0.0, 0.0, -1), np.random.default_rng(0))
    run(a, 3.0)
    run(b, 3.0)
    sa = run(a, 3.0, {0: [Instruction(InstructionType.APPROACHING)]})
    sb = run(b, 3.0)
    assert a.speed_mps == pytest.approx(0.5)
    assert b.speed_mps == pytest.approx(1.0)
    assert sa[-1].x < sb[-1].x - 0.8
    run(a, 3.0)
    assert a.speed_mps == pytest.approx(1.0)


def test_several_instructions_may_start_on_one_step(plan: FloorPlan) -> None:
    w = atrium_walker(plan, steady())
    w.step(
        DT,
        [
            Instruction(InstructionType.INFORMATION, subject="Cafe ahead"),
            Instruction(InstructionType.TURN, Direction.LEFT, 90.0),
        ],
    )
    assert [e.info["type"] for e in events(w, EventKind.HEARD)] == ["information", "turn"]
    run(w, 6.0)
    assert events(w, EventKind.TURN_END)


def test_speech_duration_and_silence(plan: FloorPlan) -> None:
    w = atrium_walker(plan, steady())
    w.step(DT, Instruction(InstructionType.NONE))
    assert not w.events
    w.step(DT, Instruction(InstructionType.TURN, Direction.LEFT, 90.0))
    heard = events(w, EventKind.HEARD)[0]
    assert heard.info["text"] == "Turn left"
    assert heard.info["duration_s"] == pytest.approx(0.8)


# ---------------------------------------------------------------------- elevator


def test_elevator_ride_changes_floor(plan: FloorPlan) -> None:
    p = steady(elevator_board_s=10.0, elevator_per_floor_s=3.0)
    w = Walker(plan, p, Pose(2.5, 0.0, math.pi, -1), np.random.default_rng(0))
    ride = 10.0 + 3.0 * floors_between(-1, 3)
    assert floors_between(-1, 3) == 3
    riding = []
    sched = {0: [Instruction(InstructionType.INFORMATION, floor=3)]}
    for k in range(round((ride + 8.0) / DT)):
        w.step(DT, sched.get(k))
        riding.append(w.riding)
    enter = events(w, EventKind.ELEVATOR_ENTER)[0]
    leave = events(w, EventKind.ELEVATOR_EXIT)[0]
    assert enter.info == {"via": "elevator", "from_floor": -1, "to_floor": 3, "ride_s": ride}
    assert leave.t_s - enter.t_s == pytest.approx(ride, abs=DT + 1e-9)
    assert any(riding) and not riding[-1]
    assert w.pose.floor == 3
    assert math.hypot(w.pose.x, w.pose.y) < 4.0  # left the lobby of the third floor
    assert w.distance_m > 2.0


def test_elevator_message_far_from_an_elevator_is_ignored(plan: FloorPlan) -> None:
    w = Walker(plan, steady(), Pose(20.0, 0.0, 0.0, -1), np.random.default_rng(0))
    run(w, 3.0, {0: [Instruction(InstructionType.INFORMATION, floor=3)]})
    assert w.pose.floor == -1
    assert events(w, EventKind.IGNORED)[0].info["reason"] == "no connector near"


@pytest.mark.parametrize("heading", [math.pi, 0.0])
def test_elevator_message_is_followed_within_reach_of_the_estimate(
    plan: FloorPlan, heading: float
) -> None:
    """Regression (route1, seed 1): NavCog says "Take the elevator" when its estimate is
    near the elevator; the walker itself may be 3-6 m away (here 6.5 m, walking toward it
    or away). It walks to the door and rides, instead of walking past."""
    w = Walker(plan, steady(), Pose(6.5, 0.5, heading, -1), np.random.default_rng(0))
    run(w, 45.0, {0: [Instruction(InstructionType.INFORMATION, floor=3)]})
    go = events(w, EventKind.TO_ELEVATOR)
    assert len(go) == 1 and go[0].info["distance_m"] == pytest.approx(6.52, abs=0.01)
    assert not go[0].info["remembered"]
    enter = events(w, EventKind.ELEVATOR_ENTER)
    assert enter and enter[0].info["via"] == "elevator" and enter[0].info["to_floor"] == 3
    assert enter[0].t_s < 15.0  # it walked there (no time-out)
    assert w.pose.floor == 3
    assert not events(w, EventKind.IGNORED)


def test_elevator_message_heard_out_of_reach_is_remembered_a_while(plan: FloorPlan) -> None:
    """14 m from the elevator the message is out of reach, but remembered for
    WalkerConfig.elevator_memory_s: walking toward the elevator, the walker comes within
    reach 6 s later and rides; walking away, it does not, and the request lapses."""
    toward = Walker(plan, steady(), Pose(14.0, 0.0, math.pi, -1), np.random.default_rng(0))
    run(toward, 40.0, {0: [Instruction(InstructionType.INFORMATION, floor=3)]})
    assert events(toward, EventKind.IGNORED)[0].info["reason"] == "no connector near"
    go = events(toward, EventKind.TO_ELEVATOR)
    assert len(go) == 1 and go[0].info["remembered"]
    assert 5.0 < go[0].t_s < 7.5 and go[0].info["distance_m"] <= 8.0
    assert toward.pose.floor == 3

    away = Walker(plan, steady(), Pose(14.0, 0.0, 0.0, -1), np.random.default_rng(0))
    run(away, 60.0, {0: [Instruction(InstructionType.INFORMATION, floor=3)]})
    assert not events(away, EventKind.TO_ELEVATOR)
    assert away.pose.floor == -1  # back past the elevator after 10 s, it does not ride


def test_walker_config_varies_the_shared_constants(plan: FloorPlan) -> None:
    """WalkerConfig is frozen; its defaults are the calibrated walker's. With a longer
    elevator reach, the message heard 14 m from the elevator (out of the default 8 m reach)
    sends the walker there at once; WalkerMode says when it rides."""
    cfg = WalkerConfig()
    assert cfg == DEFAULT_WALKER_CONFIG and cfg.elevator_reach_m == 8.0
    with pytest.raises(FrozenInstanceError):
        cfg.elevator_reach_m = 15.0  # type: ignore[misc]
    far = replace(cfg, elevator_reach_m=15.0)
    w = Walker(plan, steady(), Pose(14.0, 0.0, 0.0, -1), np.random.default_rng(0), config=far)
    assert w.config is far and w.mode is WalkerMode.WALK
    modes = []
    sched = {0: [Instruction(InstructionType.INFORMATION, floor=3)]}
    for k in range(600):
        w.step(DT, sched.get(k))
        modes.append(w.mode)
    go = events(w, EventKind.TO_ELEVATOR)
    assert len(go) == 1 and go[0].t_s == 0.0 and not go[0].info["remembered"]
    assert go[0].info["distance_m"] == pytest.approx(14.0, abs=0.5)
    assert WalkerMode.TO_LIFT in modes and WalkerMode.RIDE in modes
    assert w.pose.floor == 3 and w.mode is WalkerMode.WALK and not w.riding


def test_walk_to_the_elevator_follows_the_corridor_round_a_corner() -> None:
    """An L (2 m wide): the elevator e at (0, 0) at the foot of a corridor going north to
    (0, 6), then west. From (-5, 6), 7.8 m away, the straight line to the door crosses the
    wall; the walker goes along the corridor, round the corner, and never through a wall."""
    lplan = make_plan(
        [("e", 0, 0, 1), ("k", 0, 6, 1), ("w", -8, 6, 1), ("e2", 0, 0, 2), ("g", 8, 0, 2)],
        [("e", "k"), ("k", "w"), ("e2", "g")],
        connectors=[("e", "e2", LinkKind.ELEVATOR, 0.0)],
        width=2.0,
    )
    w = Walker(lplan, steady(), Pose(-5.0, 6.0, 0.0, 1), np.random.default_rng(0))
    poses = [w.pose]
    sched = {0: [Instruction(InstructionType.INFORMATION, floor=2)]}
    for k in range(400):
        poses.append(w.step(DT, sched.get(k)))
    enter = events(w, EventKind.ELEVATOR_ENTER)
    assert enter and enter[0].t_s < 25.0  # walked there, well before the time-out
    assert w.pose.floor == 2
    on1 = np.array([(q.x, q.y) for q in poses if q.floor == 1])
    fine = floor_rasters(lplan, 0.05)[1]
    assert fine.segment_free(on1[:-1, 0], on1[:-1, 1], on1[1:, 0], on1[1:, 1]).all()
    assert on1[:, 1].max() > 5.0 and on1[:, 0].max() < 1.1  # along the corridors


# ---------------------------------------------------------------------- determinism, walls


def _random_instruction(rng: np.random.Generator, levels: tuple[int, ...]) -> Instruction:
    t = [it for it in InstructionType][int(rng.integers(len(InstructionType)))]
    d = [Direction.LEFT, Direction.RIGHT, Direction.AHEAD, Direction.NONE][int(rng.integers(4))]
    if t in (InstructionType.TURN, InstructionType.DIAGONAL_TURN, InstructionType.SLIGHT_TURN):
        return Instruction(t, d, float(rng.choice([30.0, 45.0, 90.0, 135.0, 180.0])))
    if t is InstructionType.FORWARD:
        then = Instruction.turn(float(rng.choice([-90.0, 90.0]))) if rng.random() < 0.5 else None
        return Instruction(t, Direction.AHEAD, float(rng.uniform(2.0, 30.0)), then=then)
    if t is InstructionType.INFORMATION and rng.random() < 0.5:
        return Instruction(t, floor=int(rng.choice(levels)))
    return Instruction(t, d)


def _random_walk(plan: FloorPlan, profile: WalkerProfile, seed: int, seconds: float = 60.0):
    rng = np.random.default_rng(seed)
    nodes = list(plan.nodes.values())
    n = nodes[int(rng.integers(len(nodes)))]
    w = Walker(
        plan,
        profile,
        Pose(n.x, n.y, float(rng.uniform(-math.pi, math.pi)), n.floor),
        np.random.default_rng(rng.integers(2**32)),
    )
    poses = [w.pose]
    next_t = float(rng.uniform(0.5, 4.0))
    for _ in range(round(seconds / DT)):
        ins = None
        if w.t_s >= next_t:
            ins = _random_instruction(rng, plan.levels)
            next_t = w.t_s + float(rng.uniform(1.0, 8.0))
        poses.append(w.step(DT, ins))
    return w, poses


def test_same_seed_same_trajectory_different_seed_different(plan: FloorPlan) -> None:
    p = sample_profile(np.random.default_rng(2), wide=True)
    w1, a = _random_walk(plan, p, 5)
    w2, b = _random_walk(plan, p, 5)
    _, c = _random_walk(plan, p, 6)
    assert a == b
    assert w1.events == w2.events
    assert a != c
    start = Pose(-14.0, 0.0, 0.0, -1)
    x = run(Walker(plan, p, start, np.random.default_rng(1)), 20.0)
    y = run(Walker(plan, p, start, np.random.default_rng(2)), 20.0)
    assert x != y


def test_no_walker_crosses_a_wall(plan: FloorPlan, rasters: dict[int, FloorRaster]) -> None:
    fine = floor_rasters(plan, 0.05)
    profiles = sample_population(np.random.default_rng(2024), 100, wide=True)
    floor_changes = 0
    for i, p in enumerate(profiles):
        w, poses = _random_walk(plan, p, 1000 + i)
        xy = np.array([(q.x, q.y) for q in poses])
        fl = np.array([q.floor for q in poses])
        same = fl[1:] == fl[:-1]
        floor_changes += int((~same).sum())
        assert int((~same).sum()) == len(events(w, EventKind.ELEVATOR_EXIT))
        for level in np.unique(fl):
            m = same & (fl[:-1] == level)
            ok = fine[int(level)].segment_free(
                xy[:-1, 0][m], xy[:-1, 1][m], xy[1:, 0][m], xy[1:, 1][m]
            )
            assert ok.all(), f"walk {i} crosses a wall on floor {level}"
    assert floor_changes > 0  # some walks did ride


def test_walkers_share_rasters(plan: FloorPlan, rasters: dict[int, FloorRaster]) -> None:
    assert shared_rasters(plan) is rasters
    w = Walker(plan, steady(), Pose(0.0, 0.0, 0.0, 1), np.random.default_rng(0), rasters=rasters)
    assert w.pose == Pose(0.0, 0.0, 0.0, 1)
    with pytest.raises(ValueError, match="free space"):
        Walker(plan, steady(), Pose(0.0, 10.0, 0.0, 1), np.random.default_rng(0))
    with pytest.raises(ValueError, match="floor"):
        Walker(plan, steady(), Pose(0.0, 0.0, 0.0, 2), np.random.default_rng(0))
    with pytest.raises(ValueError, match="dt_s"):
        w.step(0.0)


# ---------------------------------------------------------------------- the population's timing


@pytest.mark.slow
def test_population_turn_timing_matches_the_paper(plan: FloorPlan) -> None:
    """Guided as NavCog guides (the turn ~1 s of walking before the corner, the
    heading-reached vibration within 20 deg), the population's reaction (instruction onset
    -> turn onset) and whole-turn time (-> end of rotation) are the paper's 1.37 s and
    3.54 s, and they differ between users (the paper: F(8,236)=2.15, p=.032)."""
    cfg = CalibrationConfig(weallwalk_root="", out_dir="", seed=0)
    routes = [plan_route(plan, a, b) for a, b in cfg.sim_routes]
    streams = np.random.SeedSequence(42).spawn(17)
    profiles = sample_population(np.random.default_rng(streams[0]), 16, guide_dog_share=0.0)
    reaction: list[list[float]] = []
    task: list[float] = []
    for i, p in enumerate(profiles):
        mine: list[float] = []
        for route, child in zip(routes, streams[1 + i].spawn(len(routes)), strict=True):
            _, w = simulate_walk(plan, p, route, np.random.default_rng(child), cfg, "x")
            heard = onset = None
            for e in w.events:
                if e.kind is EventKind.HEARD and e.info["type"] in TURN_TYPES:
                    heard, onset = e.t_s, None
                elif e.kind is EventKind.TURN_ONSET and heard is not None:
                    onset = e.t_s
                    mine.append(onset - heard)
                elif e.kind is EventKind.TURN_END and onset is not None and heard is not None:
                    task.append(e.t_s - heard)
                    heard = onset = None
        reaction.append(mine)
    pooled = [r for mine in reaction for r in mine]
    assert np.mean(pooled) == pytest.approx(1.37, abs=0.3)
    assert np.std(pooled) == pytest.approx(1.08, abs=0.4)
    assert np.mean(task) == pytest.approx(3.54, abs=0.35)
    assert stats.f_oneway(*[r for r in reaction if len(r) > 2]).pvalue < 0.05
