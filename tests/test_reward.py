"""The navigation reward: known answers, waypoint advance, batched = pose by pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pingnav.building.default import ROUTES, default_building
from pingnav.building.graph import Endpoint
from pingnav.building.model import LinkKind
from pingnav.building.route import Route, Waypoint, plan_route
from pingnav.mdp.reward import RewardConfig, RouteReward, next_waypoint_index


def straight_route() -> Route:
    """A 20 m corridor along +x on floor 0, waypoints at 5 m and at the goal."""
    pts = np.array([[0.0, 0.0], [20.0, 0.0]])
    wps = (
        Waypoint(5.0, 5.0, 0.0, 0, 0.0, "test"),
        Waypoint(20.0, 20.0, 0.0, 0, 0.0, "destination"),
    )
    return Route(
        start=Endpoint("a", 0.0, 0.0, 0, node="a"),
        goal=Endpoint("b", 20.0, 0.0, 0, node="b"),
        nodes=("a", "b"),
        links=("a--b",),
        link_lengths_m=(20.0,),
        link_kinds=(LinkKind.WALKWAY,),
        points=pts,
        point_floors=np.array([0, 0]),
        cum_m=np.array([0.0, 20.0]),
        turns=(),
        floor_changes=(),
        landmarks=(),
        waypoints=wps,
    )


@pytest.fixture(scope="module")
def route1() -> Route:
    return plan_route(default_building(), *ROUTES["route1"])


def test_known_answers_on_a_straight_route() -> None:
    rr = RouteReward(straight_route())
    east = 0.0
    assert rr.step(10.0, 0.0, east, 0, 0) == (-1.0, 0)  # on the path
    assert rr.step(10.0, 1.5, east, 0, 0) == (-1.0, 0)  # at the band's edge
    assert rr.step(10.0, 3.0, east, 0, 0) == (pytest.approx(-2.0), 0)  # 3 m off
    assert rr.step(10.0, -4.5, east, 0, 0) == (pytest.approx(-3.0), 0)
    assert rr.step(10.0, 30.0, east, 0, 0) == (-5.0, 0)  # capped
    # 5 m from the start, beyond the end of the path
    assert rr.step(-3.0, 4.0, east, 0, 0) == (pytest.approx(-1.0 - 3.5 / 1.5), 0)
    assert rr.step(10.0, 0.0, east, 7, 0) == (-5.0, 0)  # a floor without the route
    # the next waypoint with the right heading: 0, and the next one becomes current
    assert rr.step(5.5, 0.5, 0.3, 0, 0) == (0.0, 1)
    # the wrong heading, the wrong floor, too far, or not the next waypoint: no
    assert rr.step(5.5, 0.5, math.radians(50.0), 0, 0) == (-1.0, 0)
    assert rr.step(5.5, 0.5, math.pi, 0, 0) == (-1.0, 0)
    assert rr.step(5.0, 0.0, 0.0, 1, 0) == (-5.0, 0)
    assert rr.step(6.6, 0.0, 0.0, 0, 0) == (-1.0, 0)  # 1.6 m from it, on the path
    assert rr.step(20.0, 0.0, 0.0, 0, 0) == (-1.0, 0)  # the destination is not next yet
    assert rr.step(20.0, 0.0, 0.0, 0, 1) == (0.0, 2)
    # past the last waypoint only the path term applies
    assert rr.step(20.0, 0.0, 0.0, 0, 2) == (-1.0, 2)
    assert rr.step(20.0, 0.0, 0.0, 0, 99) == (-1.0, 2)


def test_heading_tolerance_wraps_around() -> None:
    rr = RouteReward(straight_route())
    assert rr.step(5.0, 0.0, 2.0 * math.pi - 0.2, 0, 0) == (0.0, 1)
    assert rr.step(5.0, 0.0, -math.radians(44.0), 0, 0) == (0.0, 1)
    strict = RouteReward(straight_route(), config=RewardConfig(heading_tolerance_deg=10.0))
    assert strict.step(5.0, 0.0, math.radians(20.0), 0, 0) == (-1.0, 0)


def test_known_answers_on_route1(route1: Route) -> None:
    rr = RouteReward(route1, default_building())
    w0, w1 = route1.waypoints[0], route1.waypoints[1]
    assert (w0.x, w0.y, w0.floor) == (14.0, -15.0, -1)
    # the first leg runs along y = -15 on the basement, heading east
    assert rr.step(20.0, -15.0, math.pi, -1, 0) == (-1.0, 0)
    assert rr.step(20.0, -18.0, 0.0, -1, 0) == (pytest.approx(-2.0), 0)
    assert rr.step(w0.x + 0.5, w0.y - 0.5, w0.heading_rad, w0.floor, 0) == (0.0, 1)
    assert rr.step(w0.x, w0.y, w0.heading_rad + math.pi / 2, w0.floor, 0) == (-1.0, 0)
    assert rr.step(w1.x, w1.y, w1.heading_rad, w1.floor, 1) == (0.0, 2)
    # the elevator passes floor 1: the route's vertex there is its path on that floor
    assert rr.step(0.5, 0.0, 0.0, 1, 0) == (-1.0, 0)
    assert rr.floors == (-1, 1, 3)
    assert float(rr.path_distance(25.0, 7.0, 3)) == pytest.approx(0.0)


def test_next_waypoint_index(route1: Route) -> None:
    at = [w.at_m for w in route1.waypoints]
    assert next_waypoint_index(route1, 0.0) == 0
    assert next_waypoint_index(route1, at[0]) == 0  # at a waypoint it is still ahead
    assert next_waypoint_index(route1, at[0] + 0.1) == 1
    assert next_waypoint_index(route1, at[3] + 0.1) == 4
    assert next_waypoint_index(route1, route1.length_m) == len(at) - 1
    assert next_waypoint_index(route1, route1.length_m + 1.0) == len(at)


def _poses_near_route(route: Route, rng: np.random.Generator, b: int, n: int) -> tuple:
    """B rollouts of L poses walking along the route from random starts, noisy."""
    s0 = rng.uniform(0.0, route.length_m - 5.0, b)
    x = np.empty((b, n))
    y = np.empty((b, n))
    h = np.empty((b, n))
    floor = np.empty(b, dtype=int)
    for i in range(b):
        floor[i] = route.pose_at(float(s0[i]))[2]
        for t in range(n):
            px, py, _, ph = route.pose_at(float(s0[i]) + 0.6 * t)
            x[i, t] = px + rng.normal(0.0, 0.6)
            y[i, t] = py + rng.normal(0.0, 0.6)
            h[i, t] = ph + rng.normal(0.0, 0.5)
    k0 = np.array([next_waypoint_index(route, float(s)) for s in s0])
    return x, y, h, floor, k0


def test_batched_equals_the_single_step_loop(route1: Route) -> None:
    rr = RouteReward(route1)
    rng = np.random.default_rng(3)
    x, y, h, floor, k0 = _poses_near_route(route1, rng, 24, 30)
    floor[::5] = 1  # some sequences on the floor the elevator passes
    floor[1::7] = 9  # and some on a floor without the route
    rewards, k = rr.rollout_rewards(x, y, h, floor, k0)
    assert rewards.shape == (24, 30) and k.shape == (24,)
    assert (k > k0).sum() >= 5  # the rollouts reach waypoints, some several
    assert ((k - k0) >= 2).any()
    for i in range(24):
        ki = int(k0[i])
        for t in range(30):
            r, ki = rr.step(float(x[i, t]), float(y[i, t]), float(h[i, t]), int(floor[i]), ki)
            assert r == rewards[i, t]
        assert ki == k[i]
    assert np.all((rewards <= 0.0) & (rewards >= -5.0))
    # per-pose floors and one index for all give the same as per-sequence arguments
    per_pose = np.repeat(floor[:, None], 30, axis=1)
    r2, k2 = rr.rollout_rewards(x, y, h, per_pose, k0)
    assert np.array_equal(r2, rewards) and np.array_equal(k2, k)
    r3, k3 = rr.rollout_rewards(x[:1], y[:1], h[:1], int(floor[0]), int(k0[0]))
    assert np.array_equal(r3, rewards[:1]) and np.array_equal(k3, k[:1])


def test_rollout_rewards_refuses_bad_shapes() -> None:
    rr = RouteReward(straight_route())
    with pytest.raises(ValueError):
        rr.rollout_rewards(np.zeros(3), np.zeros(3), np.zeros(3), 0, 0)
    with pytest.raises(ValueError):
        rr.rollout_rewards(
            np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(3, dtype=int), 0
        )
    r, k = rr.rollout_rewards(np.zeros((2, 0)), np.zeros((2, 0)), np.zeros((2, 0)), 0, 0)
    assert r.shape == (2, 0) and list(k) == [0, 0]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"waypoint_radius_m": 0.0},
        {"path_band_m": -1.0},
        {"off_path_scale_m": math.inf},
        {"heading_tolerance_deg": 200.0},
        {"max_penalty": 0.5},
    ],
)
def test_config_is_validated(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        RewardConfig(**kwargs)
