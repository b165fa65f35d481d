"""The navigation environment and the planner's vocabulary."""

from __future__ import annotations

import importlib
import itertools
import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pingnav.envs
from pingnav.building.default import ROUTES, default_building
from pingnav.building.route import plan_route
from pingnav.envs.navigation import NavigationEnv
from pingnav.mdp.actions import ENCODING_SIZE, Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.mdp.vocabulary import (
    PLANNER_VOCABULARY,
    VOCABULARY_NAMES,
    encode_vocabulary,
    index_of,
    instruction_of,
    nearest_index,
    next_floor,
    realize,
)
from pingnav.planning.base import Observation
from pingnav.planning.navcog import NavCogPolicy
from pingnav.walkers.profile import sample_profile


# ---------------------------------------------------------------------------- vocabulary
def test_vocabulary() -> None:
    assert PLANNER_VOCABULARY[0].type is InstructionType.NONE
    assert len(VOCABULARY_NAMES) == len(PLANNER_VOCABULARY)
    enc = encode_vocabulary()
    assert enc.shape == (len(PLANNER_VOCABULARY), ENCODING_SIZE) and enc.dtype == np.float32
    assert len({row.tobytes() for row in enc}) == len(PLANNER_VOCABULARY)  # all distinct
    for i, ins in enumerate(PLANNER_VOCABULARY):
        assert np.array_equal(enc[i], ins.encode())
        assert instruction_of(i) == ins
        assert not ins.is_vibration
    enc[0, 0] = 7.0  # a copy
    assert encode_vocabulary()[0, 0] == 1.0
    with pytest.raises(IndexError):
        instruction_of(len(PLANNER_VOCABULARY))
    assert instruction_of(index_of("u_turn")).amount == 180.0


def test_nearest_index() -> None:
    t = InstructionType
    left, right = Direction.LEFT, Direction.RIGHT
    then = Instruction.turn(90.0)
    assert nearest_index(None) == 0
    assert nearest_index(Instruction(t.VIBRATE_TURN_ONSET)) == 0
    assert nearest_index(Instruction(t.FORWARD, Direction.AHEAD, 23.0, then=then)) == 1
    assert nearest_index(Instruction(t.POI_DISTANCE, amount=5.0)) == 1
    assert nearest_index(Instruction(t.TURN, right, 90.0)) == index_of("turn_right")
    assert nearest_index(Instruction(t.TURN, left, 135.0)) == index_of("turn_left")
    assert nearest_index(Instruction(t.TURN, right, 180.0)) == index_of("u_turn")
    assert nearest_index(Instruction(t.SLIGHT_TURN, left, 25.0)) == index_of("slight_left")
    assert nearest_index(Instruction(t.SLIGHT_TURN, right, 50.0)) == index_of("diagonal_right")
    assert nearest_index(Instruction(t.DIAGONAL_TURN, left)) == index_of("diagonal_left")
    assert nearest_index(Instruction(t.APPROACHING)) == index_of("approaching_left")
    assert nearest_index(Instruction(t.APPROACHING, right)) == index_of("approaching_right")
    assert nearest_index(Instruction(t.INFORMATION, floor=3)) == index_of("floor_change")
    assert nearest_index(Instruction(t.LANDMARK, subject="door")) == 0


def test_realize_fills_in_distance_and_floor() -> None:
    route = plan_route(default_building(), *ROUTES["route1"])  # -1 -> (elevator) -> 3
    assert next_floor(route, -1, 10.0) == 3 and next_floor(route, 3, 70.0) == 3
    fwd = instruction_of(index_of("forward"))
    assert realize(fwd, to_leg_end_m=23.4).amount == 23.4
    assert realize(fwd, to_leg_end_m=0.2).amount == 1.0
    assert realize(fwd).amount == 10.0
    lift = realize(instruction_of(index_of("floor_change")), floor=3)
    assert lift.floor == 3 and lift.text() == "Take the elevator to floor 3"
    turn = instruction_of(index_of("turn_left"))
    assert realize(turn, to_leg_end_m=5.0, floor=3) is turn


# ---------------------------------------------------------------------------- registration
def test_make_after_import() -> None:
    assert pingnav.envs.NavigationEnv is NavigationEnv
    importlib.reload(pingnav.envs)  # registering twice is avoided
    env = gymnasium.make("pingnav/Navigation-v0", route="route3", max_time_s=5.0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert env.unwrapped.route_name == "route3"  # type: ignore[attr-defined]
    _, r, terminated, _, _ = env.step(0)
    assert math.isfinite(float(r)) and not terminated
    env.close()


def test_env_checker_passes() -> None:
    env = gymnasium.make("pingnav/Navigation-v0", max_time_s=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning either
        check_env(env.unwrapped)
    env.close()


# ---------------------------------------------------------------------------- behaviour
def _run(env: NavigationEnv, seed: int, actions: list[int]) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        out.append(obs)
        rewards.append(float(r))
        if terminated or truncated:
            break
    return np.stack(out), np.array(rewards)


def test_deterministic_for_a_seed() -> None:
    actions = [int(a) for a in np.random.default_rng(0).integers(0, 12, 40)]
    a = NavigationEnv(max_time_s=30.0)
    b = NavigationEnv(max_time_s=30.0)
    oa, ra = _run(a, 11, actions)
    ob, rb = _run(b, 11, actions)
    assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
    assert a.route_name == b.route_name
    oa2, ra2 = _run(a, 11, actions)  # the same env again
    assert np.array_equal(oa, oa2) and np.array_equal(ra, ra2)
    oc, _ = _run(b, 12, actions)
    assert not np.array_equal(oa[: len(oc)], oc[: len(oa)])


def test_silent_episode_truncates_with_the_documented_reward() -> None:
    env = NavigationEnv(route="route1", max_time_s=20.0)
    obs, info = env.reset(seed=4)
    assert env.observation_space.contains(obs)
    n, rewards = 0, []
    while True:
        obs, r, terminated, truncated, info = env.step(0)
        n += 1
        rewards.append(float(r))
        assert env.observation_space.contains(obs)
        assert info["instruction"] is None and not info["dropped"]
        assert float(r) == (0.0 if info["reward_waypoint_reached"] else info["reward_path"])
        if terminated or truncated:
            break
    assert truncated and not terminated and n == 40 and info["t_s"] == pytest.approx(20.0)
    assert all(-5.0 <= r <= 0.0 for r in rewards)
    log = env.walker_log()
    assert log.true.shape == log.est.shape == (201, 4) and log.events == []
    assert log.t_s[-1] == pytest.approx(20.0)


def _navcog_action(policy: NavCogPolicy, env: NavigationEnv, obs: np.ndarray, t: float) -> int:
    """NavCog's instruction for the estimate read back from the observation, mapped to the
    nearest vocabulary entry."""
    ox, oy = env.route.points[0]
    est = Pose(
        float(obs[0]) + float(ox),
        float(obs[1]) + float(oy),
        math.atan2(float(obs[3]), float(obs[2])),
        round(float(obs[4])),
    )
    out = policy.act(Observation(t, est, bool(obs[11]), t + float(obs[12])))
    spoken = [i for i in out if not i.is_vibration]
    return nearest_index(spoken[0]) if spoken else 0


def test_navcog_guided_episode_runs_to_the_end() -> None:
    env = NavigationEnv(route="route3", max_time_s=240.0)
    obs, info = env.reset(seed=2)
    policy = NavCogPolicy()
    policy.reset(env.route, env.plan)
    rewards: list[float] = []
    while True:
        obs, r, terminated, truncated, info = env.step(
            _navcog_action(policy, env, obs, info["t_s"])
        )
        rewards.append(float(r))
        if terminated or truncated:
            break
    assert np.all(np.isfinite(rewards)) and all(-5.0 <= r <= 0.0 for r in rewards)
    assert terminated == info["arrived"] and terminated != truncated
    log = env.walker_log()
    assert len(log.events) > 5
    kinds = {e.instruction.type for e in log.events}
    assert InstructionType.FORWARD in kinds and InstructionType.INFORMATION in kinds
    for e in log.events:  # spoken as realized: distances and floors filled in
        if e.instruction.type is InstructionType.INFORMATION:
            assert e.instruction.floor == -1
    spoken = sorted((e.onset_s, e.end_s) for e in log.events)
    assert all(b[0] >= a[1] - 1e-9 for a, b in itertools.pairwise(spoken))
    assert info["next_waypoint"] > 3 and info["progress"] > 0.3


def test_speech_does_not_overlap_and_forward_says_the_distance() -> None:
    env = NavigationEnv(route="route1", max_time_s=20.0)
    env.reset(seed=1)
    fwd = index_of("forward")
    obs, _, _, _, info = env.step(fwd)
    started = info["instruction"]
    assert started is not None and started.type is InstructionType.FORWARD
    assert started.amount != 10.0 and started.amount == pytest.approx(
        18.0 - info["est_progress_m"], abs=3.0
    )
    assert started.duration_s() > 0.5 and obs[11] == 1.0 and obs[12] > 0.0
    obs, _, _, _, info = env.step(index_of("turn_left"))
    assert info["dropped"] and info["instruction"] is None
    assert [e.instruction for e in env.walker_log().events] == [started]


class _ShiftedLocalizer:
    """Reports the truth shifted by (4, -3) m and turned by 0.5 rad."""

    def __init__(self, env: NavigationEnv) -> None:
        self.env = env

    def update(self, frame: object) -> Pose:
        assert self.env.walker is not None
        p = self.env.walker.pose
        return Pose(p.x + 4.0, p.y - 3.0, p.heading_rad + 0.5, p.floor)


def test_observation_is_the_estimate_not_the_truth() -> None:
    env = NavigationEnv(route="route2", max_time_s=20.0)
    env.reset(seed=5)
    env.localizer = _ShiftedLocalizer(env)
    ox, oy = env.route.points[0]
    for _ in range(4):
        obs, _, _, _, info = env.step(0)
    tx, ty, th, _ = info["true_pose"]
    ex, ey, eh, _ = info["estimate"]
    assert (ex, ey) == pytest.approx((tx + 4.0, ty - 3.0))
    assert obs[0] == pytest.approx(ex - ox, abs=1e-4) and obs[1] == pytest.approx(ey - oy, abs=1e-4)
    assert obs[2] == pytest.approx(math.cos(eh), abs=1e-6)
    assert obs[3] == pytest.approx(math.sin(eh), abs=1e-6)
    assert abs(obs[0] - (tx - ox)) > 3.0 and abs(obs[1] - (ty - oy)) > 2.0
    true_bins = env._encoder(np.array([tx]), np.array([ty]), np.array([th]), 3)[0]
    est_bins = env._encoder(np.array([ex]), np.array([ey]), np.array([eh]), 3)[0]
    assert np.array_equal(obs[14:], est_bins) and not np.array_equal(est_bins, true_bins)
    # the reward is the truth's: the walker is on the route, the estimate 5 m off it
    assert info["reward_path_distance_m"] < 1.5 and abs(obs[6]) > 2.0


def test_reset_options_and_exposed_state() -> None:
    env = NavigationEnv(max_time_s=10.0)
    profile = sample_profile(np.random.default_rng(9), wide=True)
    _, info = env.reset(seed=0, options={"route": "route3", "profile": profile})
    assert env.route_name == info["route"] == "route3" and env.profile is profile
    assert env.walker is not None and env.walker.profile is profile
    assert (info["true_pose"][0], info["true_pose"][1]) == pytest.approx(tuple(env.route.points[0]))
    assert env.plan is env.walker.plan
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"route": "nowhere"})
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"speed": 2.0})
    with pytest.raises(ValueError):
        NavigationEnv(decision_period_s=0.25)
    # routes drawn by the seed cover the building's routes
    names = {env.reset(seed=s)[1]["route"] for s in range(12)}
    assert names == {"route1", "route2", "route3"}
