"""The bounds of issue 14: attribution of large deviations, the timing grid, mpc_oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pingnav.engine.walk import WalkLog
from pingnav.experiments.attribution import attribute, count_contexts, deviation_runs
from pingnav.experiments.navigation import NavigationConfig, new_walk, walk_routes
from pingnav.mdp.actions import TURN_TYPES
from pingnav.planning.navcog import NavCogConfig
from pingnav.planning.oracle import OracleConfig, OraclePlanner, timing_configs
from pingnav.walkers.profile import WalkerProfile

CFG = NavigationConfig(trials=1, policies=("navcog", "mpc_oracle"), seed=1000, workers=1)


def _corner_route() -> tuple[object, object]:
    """Route1 of the embedded building and its first right-angle turn far from lifts."""
    _, routes = walk_routes(CFG)
    route = routes["route1"]
    fl = route.point_floors
    lifts = [route.points[k] for k in np.nonzero(fl[1:] != fl[:-1])[0].tolist()]
    for tr in route.turns:
        far = all(math.hypot(tr.x - p[0], tr.y - p[1]) > 12 for p in lifts)
        if abs(tr.angle_deg) >= 80 and far and tr.at_m > 10:
            return route, tr
    raise AssertionError("route1 has no right-angle turn away from floor changes")


def _log(route: object, poses: list[tuple[float, float, float, int]]) -> WalkLog:
    arr = np.array(poses, dtype=float)
    t = np.arange(len(arr)) * 0.1
    return WalkLog(t, arr, arr.copy(), [], True, route, "scripted")  # type: ignore[arg-type]


def test_deviation_runs_counts_runs_of_at_least_the_duration() -> None:
    off = np.array([0, 1, 1, 0, 1, 0, 1, 1, 1], dtype=bool)
    assert deviation_runs(off, 0.5, 1.0) == [(1, 3), (6, 9)]


def test_a_scripted_overshoot_is_one_late_turn() -> None:
    route, tr = _corner_route()
    poses = []
    s0 = tr.at_m - 10.0
    for s in np.arange(s0, tr.at_m, 0.1):  # up to the corner, on the route
        x, y, f, h = route.pose_at(float(s))  # type: ignore[attr-defined]
        poses.append((x, y, h, f))
    h_in = route.heading_at(tr.at_m - 1.0)  # type: ignore[attr-defined]
    for sign, heading in ((1, h_in), (-1, h_in + math.pi)):  # 5 m past the corner and back
        for d in np.arange(0.1, 5.0, 0.1):
            a = d if sign > 0 else 5.0 - d
            poses.append((tr.x + a * math.cos(h_in), tr.y + a * math.sin(h_in), heading, tr.floor))
    for s in np.arange(tr.at_m, tr.at_m + 10.0, 0.1):  # then on along the next leg
        x, y, f, h = route.pose_at(float(s))  # type: ignore[attr-defined]
        poses.append((x, y, h, f))
    devs = attribute(_log(route, poses))
    assert [d["context"] for d in devs] == ["late_turn"]
    assert devs[0]["max_distance_m"] == pytest.approx(4.9, abs=0.3)
    assert devs[0]["duration_s"] >= 5.0
    assert count_contexts(devs)["late_turn"] == 1


def test_an_early_cut_of_the_corner_is_an_early_turn() -> None:
    route, tr = _corner_route()
    h_out = route.heading_at(tr.at_m + 1.0)  # type: ignore[attr-defined]
    poses = []
    for s in np.arange(tr.at_m - 15.0, tr.at_m - 5.0, 0.1):
        x, y, f, h = route.pose_at(float(s))  # type: ignore[attr-defined]
        poses.append((x, y, h, f))
    x0, y0 = poses[-1][0], poses[-1][1]
    for d in np.arange(0.1, 5.0, 0.1):  # turned 5 m early, walking the next leg's way
        poses.append((x0 + d * math.cos(h_out), y0 + d * math.sin(h_out), h_out, tr.floor))
    assert [d["context"] for d in attribute(_log(route, poses))] == ["early_turn"]


def test_the_timing_grid_holds_the_default_rules() -> None:
    grid = timing_configs()
    assert len(grid) == len(set(grid)) == 8
    assert NavCogConfig() in grid


def _first_turn_onset(walk: object, limit_s: float = 120.0) -> float:
    while walk.t_s < limit_s and walk.step():  # type: ignore[attr-defined]
        turns = [e for e in walk.events if e.instruction.type in TURN_TYPES]  # type: ignore[attr-defined]
        if turns:
            return float(turns[0].onset_s)
    raise AssertionError("no turn instruction")


def test_mpc_oracle_turns_a_slow_reactor_earlier_and_never_draws_the_walks_noise() -> None:
    slow = WalkerProfile(reaction_mean_s=4.0, reaction_sd_s=0.0, anticipation=0.0, pause_prob=0.0)
    nav, _ = new_walk(0, "navcog", CFG, {}, "route1", profile=slow)
    t_rules = _first_turn_onset(nav)
    orc, planner = new_walk(0, "mpc_oracle", CFG, {}, "route1", profile=slow)
    assert isinstance(planner, OraclePlanner)
    # a decision's rollouts leave the real walk's random streams where they were
    parts = (orc.walker, orc.sensors, orc.localizer)
    for _ in range(30):
        orc.step()
    before = [p.rng.bit_generator.state for p in parts]
    obs = orc.begin()
    planner._t_next = 0.0  # a decision now
    n0 = planner.rollouts
    planner.act(obs)
    assert planner.rollouts > n0
    assert [p.rng.bit_generator.state for p in parts] == before
    orc.advance([])
    t_oracle = _first_turn_onset(orc)
    assert t_oracle < t_rules - 0.5, (t_oracle, t_rules, planner.decisions[-5:])


def test_oracle_config_rejects_no_replicates() -> None:
    with pytest.raises(ValueError):
        OracleConfig(replicates=0)


def test_the_oracle_can_be_widened_with_words_the_rules_would_not_say() -> None:
    from dataclasses import replace

    wide = replace(CFG, oracle=OracleConfig(extra_words=("slight_left", "slight_right")))
    walk, planner = new_walk(0, "mpc_oracle", wide, {}, "route1")
    assert isinstance(planner, OraclePlanner)
    for _ in range(400):  # 40 s: decisions past the start
        walk.step()
    labels = {c for d in planner.decisions for c, _ in d["candidates"]}
    assert {"say slight_turn left", "say slight_turn right"} <= labels
    plain, base = new_walk(0, "mpc_oracle", CFG, {}, "route1")
    for _ in range(400):
        plain.step()
    assert not any("slight_turn" in c for d in base.decisions for c, _ in d["candidates"])
    with pytest.raises(ValueError, match="extra_words: unknown or not allowed 'forward'"):
        OracleConfig(extra_words=("forward",))


def test_the_belief_bound_starts_its_copies_at_the_localizers_particles() -> None:
    from dataclasses import replace

    belief = replace(CFG, oracle=OracleConfig(start="belief"))
    walk, planner = new_walk(0, "mpc_oracle", belief, {}, "route1")
    assert isinstance(planner, OraclePlanner)
    for _ in range(300):
        walk.step()
    starts: list[tuple[int, float, float]] = []
    relocate = planner._relocate

    def spy(twin: object, seed: np.random.SeedSequence) -> None:
        relocate(twin, seed)  # type: ignore[arg-type]
        p = twin.walker.pose  # type: ignore[attr-defined]
        starts.append((int(seed.spawn_key[-1]), p.x, p.y))

    planner._relocate = spy  # type: ignore[method-assign]
    obs = walk.begin()
    assert obs is not None
    ps = walk.localizer.particles
    true = walk.walker.pose
    planner._t_next = 0.0  # a decision now
    n0, misses0 = planner.rollouts, planner.belief_misses
    planner.act(obs)
    assert len(starts) == planner.rollouts - n0 >= 2 * planner.config.replicates
    assert planner.belief_misses == misses0
    on_particle = [np.min(np.hypot(ps.x_m - x, ps.y_m - y)) < 1e-9 for _, x, y in starts]
    assert all(on_particle)
    assert all(math.hypot(x - true.x, y - true.y) > 1e-6 for _, x, y in starts)
    # one draw per replicate, the same for every candidate (common random numbers)
    by_rep: dict[int, set[tuple[float, float]]] = {}
    for r, x, y in starts:
        by_rep.setdefault(r, set()).add((x, y))
    assert len(by_rep) == planner.config.replicates
    assert all(len(v) == 1 for v in by_rep.values())
    with pytest.raises(ValueError, match="start 'truth'"):
        OracleConfig(start="truth")


def test_a_translated_walker_keeps_its_state_and_refuses_walls() -> None:
    from pingnav.walkers.body import WalkerMode

    walk, _ = new_walk(0, "navcog", CFG, {}, "route1")
    for _ in range(100):
        walk.step()
    w = walk.walker
    b = w._body
    p = w.pose
    w._cane.contact_x, w._cane.contact_y = p.x + 0.5, p.y
    assert w.translate(0.2, -0.1)
    q = w.pose
    assert (q.x, q.y, q.heading_rad, q.floor) == pytest.approx(
        (p.x + 0.2, p.y - 0.1, p.heading_rad, p.floor)
    )
    assert (w._cane.contact_x, w._cane.contact_y) == pytest.approx((p.x + 0.7, p.y - 0.1))
    # the nearest wall along +x: refused there, nothing moved
    d = next(d for d in np.arange(0.1, 50.0, 0.1) if b.grid.at(q.x + d, q.y) == 0.0)
    assert not w.translate(float(d), 0.0)
    assert w.pose == q
    assert not w.translate(1e4, 0.0)  # off the plan
    b.mode = WalkerMode.TO_LIFT  # on its way to a lift: not moved even into free space
    assert not w.translate(0.1, 0.0)
    assert w.pose == q


def test_a_walker_can_take_another_persons_profile_where_it_stands() -> None:
    from pingnav.walkers.profile import central_profile, sample_profile

    c = central_profile()
    assert c == central_profile()  # no random state: the population's centre
    slow = sample_profile(np.random.default_rng(3), wide=True)
    walk, _ = new_walk(0, "navcog", CFG, {}, "route1", profile=slow)
    for _ in range(100):
        walk.step()
    w = walk.walker
    p = w.pose
    w.assume_profile(c)
    assert w.profile is c and w.pose == p
    b = w._body
    assert (b.vpref, b.cadence) == (c.preferred_speed_mps, c.cadence_steps_per_s)
    assert all(part.profile is c for part in (w._turns, w._cane, w._lift, w._recovery))


def test_the_oracle_with_a_typical_person_walks_its_copies_as_the_centre(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dataclasses import replace

    from pingnav.engine.walk import GuidedWalk
    from pingnav.walkers.profile import central_profile

    typical = replace(CFG, oracle=OracleConfig(person="typical"))
    walk, planner = new_walk(0, "mpc_oracle", typical, {}, "route1")
    assert isinstance(planner, OraclePlanner)
    own = walk.walker.profile
    assert own != central_profile()
    for _ in range(300):
        walk.step()
    twins: list[GuidedWalk] = []
    copy = GuidedWalk.copy

    def spy(self: GuidedWalk, seed: np.random.SeedSequence | None = None) -> GuidedWalk:
        twin = copy(self, seed)
        twins.append(twin)
        return twin

    monkeypatch.setattr(GuidedWalk, "copy", spy)
    obs = walk.begin()
    assert obs is not None
    planner._t_next = 0.0  # a decision now
    planner.act(obs)
    assert twins and all(t.walker.profile == central_profile() for t in twins)
    assert walk.walker.profile is own  # the real walker is never touched
    with pytest.raises(ValueError, match="person 'me'"):
        OracleConfig(person="me")
