"""The MPC planner and the PING agent.

The planner is checked against an oracle: a toy dynamics model (defined here) whose
walker walks straight on at 1 m/s, ignoring every instruction but "turn left" and "turn
right", which turn it 90 deg at once (within the step of the instruction), on an L-shaped
corridor whose left turn is at x = 20 m. With a strict reward (a 0.2 m path band) the best
moment to say "turn left" is exactly when the walker is at the corner; any other moment
leaves it walking beside the second leg. Then: the speech constraint of every candidate,
``default_margin``, determinism, and the agent in guided walks (a forced detour re-plans
the route and the reward follows it; modes ``mpc`` and ``ping`` decide, log and update).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest
import torch
from mapkit import make_plan

from pingnav.agent import AgentConfig, PINGAgent
from pingnav.building.default import ROUTES, default_building
from pingnav.building.model import FloorPlan
from pingnav.building.route import Route, plan_route
from pingnav.dynamics.base import DynamicsModel, State, make_model
from pingnav.dynamics.rollout import Cursor, History, rollout_from, warm_start
from pingnav.dynamics.spec import STEP_SIZE, FeatureSpec
from pingnav.dynamics.transitions import TransitionSet, build_transitions
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.mdp.actions import ENCODING_SIZE, Instruction
from pingnav.mdp.reward import RewardConfig, RouteReward
from pingnav.mdp.state import Pose
from pingnav.mdp.vocabulary import PLANNER_VOCABULARY, encode_vocabulary, index_of
from pingnav.personalization.schemes import SchemeConfig, make_scheme
from pingnav.planning.base import Observation
from pingnav.planning.batch import DeadlineExceeded, execute
from pingnav.planning.mpc import Decision, MPCConfig, MPCPlanner
from pingnav.simulation import WalkConfig, WalkLog, run_guided_walk

DT = 0.5
VOCAB = encode_vocabulary()
DUR = np.array([math.ceil(i.duration_s() / DT) for i in PLANNER_VOCABULARY])
SILENCE = 0
LEFT = index_of("turn_left")
RIGHT = index_of("turn_right")
REACTIVE = (LEFT, RIGHT)
"""The instructions the toy walker follows."""
CORNER_X = 20.0
FLOOR = 1
STRICT = RewardConfig(path_band_m=0.2, off_path_scale_m=0.2)
"""A reward that tells 0.5 m apart (the default 1.5 m band cannot: turning one step early
or late would stay within it)."""
SEARCH = MPCConfig(n_candidates=2048, p_instruction=0.14, default_margin=0.0, sampling="uniform")
"""Uniform random shooting (the search itself, free of any default) with enough candidates
(the toy model is cheap) that, at each of the first steps, some candidate starts "turn
left" there and has no other turn within the horizon (about ten expected; p = 0.14
maximizes their number)."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ---------------------------------------------------------------------------- toy model
class ToyTurner(DynamicsModel):
    """Walks at 1 m/s; "turn left" / "turn right" turn it (velocity and heading) 90 deg
    within the instruction's step; every other instruction is ignored. No parameters;
    the (unused) state is one zero per sequence."""

    def __init__(self) -> None:
        super().__init__(FeatureSpec(surroundings="none"), "reparam")

    def initial_state(self, batch: int) -> State:
        return (np.zeros((batch, 1)),)

    def step(self, inputs: np.ndarray, state: State) -> tuple[np.ndarray, State]:
        x = self.check_inputs(inputs)
        a = x[:, STEP_SIZE : STEP_SIZE + ENCODING_SIZE]
        sign = np.all(a == VOCAB[LEFT], axis=1) * 1.0 - np.all(a == VOCAB[RIGHT], axis=1)
        rate = sign * (math.pi / 2) / DT
        return np.stack([np.ones(len(x)), rate, rate], axis=1), (state[0].copy(),)

    def fit(self, data: TransitionSet, *, progress: Any = None) -> dict[str, Any]:
        return {}


def l_plan() -> tuple[FloorPlan, Route]:
    """a(0,0) -> b(20,0) -> c(20,40) on floor 1: a left turn at x = 20 m. (The goal is
    out of the planning horizon's reach in these tests: near it, walking past it costs
    more than circling, and the toy walker circles.)"""
    plan = make_plan(
        [("a", 0, 0, FLOOR), ("b", CORNER_X, 0, FLOOR), ("c", CORNER_X, 40, FLOOR)],
        [("a", "b"), ("b", "c")],
    )
    return plan, plan_route(plan, "a", "c")


@pytest.fixture(scope="module")
def corridor() -> tuple[FloorPlan, Route]:
    return l_plan()


class Reward:
    """The strict reward from the walker's next waypoint (kept by the caller, as the
    agent does)."""

    def __init__(self, route: Route) -> None:
        self.rr = RouteReward(route, None, STRICT)
        self.next_wp = 0

    def __call__(
        self, x: np.ndarray, y: np.ndarray, h: np.ndarray, floor: np.ndarray
    ) -> np.ndarray:
        return self.rr.rollout_rewards(x, y, h, floor, self.next_wp)[0]

    def walked(self, pose: tuple[float, float, float]) -> None:
        _, self.next_wp = self.rr.step(*pose, FLOOR, self.next_wp)


def planner(
    route: Route,
    seed: int = 0,
    config: MPCConfig = SEARCH,
    reward: Reward | None = None,
    **kw: Any,
) -> MPCPlanner:
    return MPCPlanner(
        ToyTurner(),
        VOCAB,
        DUR,
        reward or Reward(route),
        None,
        config,
        np.random.default_rng(seed),
        **kw,
    )


def cursor_of(poses: list[tuple[float, float, float]], actions: list[int]) -> Cursor:
    """The toy model warmed up on observed poses and the instructions given at them."""
    p = np.array(poses, dtype=float)[None]
    a = VOCAB[np.array(actions, dtype=np.int64)][None]
    model = ToyTurner()
    return warm_start(model, History(p, a, np.array([p[0, 0, 2]]), np.array([FLOOR]), None))


def straight_cursor(x0: float, n: int = 4) -> Cursor:
    """Walking east along y = 0 at 1 m/s, at ``x0`` now."""
    return cursor_of([(x0 - DT * (n - k), 0.0, 0.0) for k in range(n + 1)], [SILENCE] * n)


# ---------------------------------------------------------------------------- the oracle
def test_toy_model_turns_only_when_told() -> None:
    cur = straight_cursor(CORNER_X)
    seqs = np.zeros((4, 6), dtype=np.int64)
    seqs[1, 0], seqs[2, 0], seqs[3, 0] = LEFT, RIGHT, index_of("u_turn")
    c = len(seqs)
    rep = Cursor(
        tuple(np.repeat(s, c, axis=0) for s in cur.state),
        np.repeat(cur.last_step, c, axis=0),
        np.repeat(cur.pose, c, axis=0),
        np.repeat(cur.beta, c, axis=0),
        np.repeat(cur.floor, c, axis=0),
        np.repeat(cur.features, c, axis=0),
    )
    pose = rollout_from(ToyTurner(), rep, VOCAB[seqs]).pose
    assert pose[0, -1] == pytest.approx([CORNER_X + 3.0, 0.0, 0.0])
    assert pose[1, 1] == pytest.approx([CORNER_X, 0.5, math.pi / 2])  # turned at once
    assert pose[1, -1] == pytest.approx([CORNER_X, 3.0, math.pi / 2])
    assert pose[2, -1] == pytest.approx([CORNER_X, -3.0, -math.pi / 2])
    assert np.array_equal(pose[3], pose[0])  # anything else: straight on


def test_planner_says_turn_left_at_the_corner_and_no_turn_before(
    corridor: tuple[FloorPlan, Route],
) -> None:
    _, route = corridor
    at_corner = planner(route).decide(straight_cursor(CORNER_X))
    assert at_corner.action == LEFT
    # the best sequence turns now and never again (another turn would leave the path)
    assert not np.isin(at_corner.sequence[1:], REACTIVE).any()
    # one step early: not now, but at the next step (at the corner)
    early = planner(route).decide(straight_cursor(CORNER_X - DT))
    assert early.action not in REACTIVE
    turns = np.nonzero(np.isin(early.sequence, REACTIVE))[0]
    assert turns[0] == 1 and early.sequence[1] == LEFT
    assert early.best_return == pytest.approx(at_corner.best_return, abs=1.0)
    # one step late the walker cannot follow the route any more: worse by far
    late = planner(route).decide(straight_cursor(CORNER_X + DT))
    assert late.best_return < at_corner.best_return - 10.0
    # far before the turn: no turn now
    assert planner(route).decide(straight_cursor(10.0)).action not in REACTIVE
    only_turns = planner(route, random_actions=np.array(REACTIVE))
    assert only_turns.decide(straight_cursor(10.0)).action == SILENCE


def closed_loop(
    route: Route, seed: int, n_steps: int = 34, **kw: Any
) -> tuple[list[Decision], list[tuple[float, float, float]]]:
    """The toy walker guided by the planner, deciding every step, from x = 12 m east;
    the decisions and the poses (the decision ``k`` was made at pose ``4 + k``)."""
    reward = Reward(route)
    mpc = planner(route, seed, reward=reward, **kw)
    model = ToyTurner()
    poses = [(12.0 - DT * (4 - k), 0.0, 0.0) for k in range(5)]
    acts = [SILENCE] * 4
    busy = 0  # steps the utterance playing now still lasts
    decisions = []
    for _ in range(n_steps):
        cur = cursor_of(poses[-6:], acts[-5:])
        d = mpc.decide(cur, busy_steps=busy)
        decisions.append(d)
        assert busy == 0 or d.action == SILENCE  # never over an utterance still playing
        busy = int(DUR[d.action]) - 1 if d.action else max(busy - 1, 0)
        nxt = rollout_from(model, cur, VOCAB[[[d.action]]]).pose[0, 1]
        poses.append((float(nxt[0]), float(nxt[1]), float(nxt[2])))
        acts.append(d.action)
        reward.walked(poses[-1])
    assert reward.next_wp == (1 if poses[-1][1] > 1.0 else 0)  # (2 m past the corner)
    return decisions, poses


def test_closed_loop_turns_exactly_at_the_corner(corridor: tuple[FloorPlan, Route]) -> None:
    _, route = corridor
    k = round((CORNER_X - 12.0) / DT)  # the decision made at the corner
    decisions, poses = closed_loop(route, 3)
    actions = [d.action for d in decisions]
    assert [i for i, a in enumerate(actions) if a in REACTIVE] == [k]
    assert actions[k] == LEFT and poses[4 + k][:2] == pytest.approx((CORNER_X, 0.0))
    # the walker then walks up the second leg, on it
    assert all(p[0] == pytest.approx(CORNER_X) for p in poses[5 + k :])
    assert poses[-1][1] == pytest.approx(DT * (len(actions) - k))
    assert poses[-1][2] == pytest.approx(math.pi / 2)
    # with turns alone to choose from: silence, "turn left" at the corner, silence
    only, _ = closed_loop(route, 3, random_actions=np.array(REACTIVE))
    assert [d.action for d in only] == [SILENCE] * k + [LEFT] + [SILENCE] * (len(only) - k - 1)


# ---------------------------------------------------------------------------- speech
def test_no_instruction_while_one_plays(corridor: tuple[FloorPlan, Route]) -> None:
    _, route = corridor
    mpc = planner(route, seed=1, config=MPCConfig(n_candidates=400, p_instruction=0.5))
    assert mpc.dur[0] == 0 and (mpc.dur[1:] >= 1).all()

    def obeys(seq: np.ndarray, busy: int) -> bool:
        free_at = busy
        for j, a in enumerate(seq.tolist()):
            if a == 0:
                continue
            if j < free_at:
                return False
            free_at = j + int(mpc.dur[a])
        return True

    for busy in (0, 1, 3, 7, 45):
        seqs = mpc.random_sequences(400, busy)
        assert seqs.shape == (400, mpc.config.horizon_steps)
        assert not seqs[:, : min(busy, seqs.shape[1])].any()
        assert all(obeys(s, busy) for s in seqs)
        if busy < 10:  # (p = 0.5: plenty of instructions, so the check is not vacuous)
            assert (seqs > 0).sum() > 1000
        cand = mpc.candidates(busy, np.array([LEFT, LEFT, RIGHT]))
        assert len(cand) == mpc.config.n_candidates
        assert all(obeys(s, busy) for s in cand)
    # sanitize: overlapping instructions become silence, the rest is kept
    seq = np.array([LEFT, RIGHT, 0, RIGHT, index_of("forward"), LEFT, 0, 0, LEFT])
    # turn_left lasts 2 steps, turn_right 2, forward 3
    assert mpc.sanitize(seq, 0).tolist() == [LEFT, 0, 0, RIGHT, 0, LEFT, 0, 0, LEFT]
    assert mpc.sanitize(seq, 2).tolist() == [0, 0, 0, RIGHT, 0, LEFT, 0, 0, LEFT]
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = rng.integers(0, len(VOCAB), size=12) * (rng.random(12) < 0.5)
        b = int(rng.integers(0, 5))
        out = mpc.sanitize(s, b)
        assert obeys(out, b)
        assert ((out == s) | (out == 0)).all()  # only silenced, never changed
        first = next((j for j in range(b, len(s)) if s[j]), None)
        if first is not None:  # the first instruction once the speaker is free is kept
            assert out[first] == s[first] and not out[:first].any()
    # the batched form agrees with the one-row form
    many = rng.integers(0, len(VOCAB), size=(50, 12)) * (rng.random((50, 12)) < 0.5)
    for b in (0, 2, 5):
        rows = mpc.sanitize_batch(many, b)
        assert all(np.array_equal(rows[r], mpc.sanitize(many[r], b)) for r in range(50))


def test_busy_speaker_delays_the_turn(corridor: tuple[FloorPlan, Route]) -> None:
    _, route = corridor
    cur = straight_cursor(CORNER_X)
    free = planner(route).decide(cur)
    d = planner(route).decide(cur, busy_steps=3)
    assert free.action == LEFT and d.action == SILENCE and d.skipped  # nobody speaks now
    # rolled out all the same, the best waits for the speaker and is too late for the corner
    full = planner(route, config=replace(SEARCH, skip_silent_now=False))
    d = full.decide(cur, busy_steps=3)
    assert d.action == SILENCE and not d.skipped and not d.sequence[:3].any()
    assert d.best_return < free.best_return - 10.0
    # every candidate waits for the utterance playing now, the default's included
    assert not planner(route).candidates(3, np.array([LEFT]))[:, :3].any()
    mpc = planner(route, config=replace(SEARCH, default_margin=1e9))
    d2 = mpc.decide(cur, busy_steps=2, default=np.array([LEFT]))
    assert d2.action == SILENCE and not d2.sequence.any()  # sanitized to silence


# ---------------------------------------------------------------------------- the default
def test_default_margin_keeps_the_default(corridor: tuple[FloorPlan, Route]) -> None:
    _, route = corridor
    forward = index_of("forward")
    cur = straight_cursor(CORNER_X)
    free = planner(route).decide(cur, default=np.array([forward]))
    assert free.action == LEFT and free.best_return - free.returns[0] > 10.0
    huge = replace(SEARCH, default_margin=1e9)
    kept = planner(route, config=huge).decide(cur, default=np.array([forward]))
    assert kept.action == forward
    assert kept.best_return == kept.returns[0]
    assert kept.sequence.tolist() == [forward] + [0] * (huge.horizon_steps - 1)
    # without a default, the default row is silence
    assert planner(route, config=huge).decide(cur).action == SILENCE
    # a margin just below the advantage lets the better sequence through, just above not
    gain = free.best_return - free.returns[0]
    below = replace(SEARCH, default_margin=gain - 1e-6)
    above = replace(SEARCH, default_margin=gain + 1e-6)
    assert planner(route, config=below).decide(cur, default=np.array([forward])).action == LEFT
    assert planner(route, config=above).decide(cur, default=np.array([forward])).action == forward


def test_perturbed_sampling_re_times_the_default(corridor: tuple[FloorPlan, Route]) -> None:
    """The default says "turn left" 3 steps after the corner: re-timings of it find the
    corner, and every candidate is a shift or a drop of the default's instruction."""
    _, route = corridor
    cfg = MPCConfig(n_candidates=64, default_margin=0.0, p_extra=0.0)
    late = np.zeros(cfg.horizon_steps, dtype=np.int64)
    late[3] = LEFT
    mpc = planner(route, config=cfg)
    cand = mpc.candidates(0, late)
    assert cand[0].tolist() == late.tolist()
    moved = cand[2:]  # after the default and all silence (no previous plan yet)
    assert set(np.unique(moved).tolist()) <= {SILENCE, LEFT}
    assert ((moved == LEFT).sum(axis=1) <= 1).all()
    at = [int(np.nonzero(r)[0][0]) for r in moved if r.any()]
    assert min(at) == 0 and max(at) <= 3 + cfg.max_shift_steps and len(set(at)) > 3
    d = mpc.decide(straight_cursor(CORNER_X), default=late)
    assert d.action == LEFT  # now, not 3 steps late
    # extras: some samples get one more instruction from the random actions
    extra = planner(route, config=replace(cfg, p_extra=1.0, p_drop=1.0))
    rows = extra.candidates(0, late)[2:]
    assert ((rows > 0).sum(axis=1) == 1).all()
    with pytest.raises(ValueError, match="sampling"):
        MPCConfig(sampling="cem")


def test_silent_first_step_skips_the_rollouts(corridor: tuple[FloorPlan, Route]) -> None:
    """The default's word is further away than any re-timing can bring it: no candidate
    speaks now, so the decision is silence without a rollout (``skip_silent_now``), the
    same action as when every candidate is rolled out, and the default is the sequence the
    next decision shifts; a word within reach of a shift is rolled out as before."""
    _, route = corridor
    cfg = MPCConfig(n_candidates=64, default_margin=0.0)
    far = np.zeros(cfg.horizon_steps, dtype=np.int64)
    far[cfg.max_shift_steps + 4] = LEFT
    cur = straight_cursor(CORNER_X - 12.0)
    skip = planner(route, 3, config=cfg)
    d = skip.decide(cur, default=far)
    full = planner(route, 3, config=replace(cfg, skip_silent_now=False))
    ref = full.decide(cur, default=far)
    assert d.skipped and not ref.skipped
    assert d.action == ref.action == SILENCE
    assert d.rows == 0 and ref.rows > 0 and len(d.returns) == 0 and d.predicted_pose is None
    assert math.isnan(d.best_return) and d.sequence.tolist() == far.tolist()
    # no previous plan for the next decision; the planner's stream moved on by one
    # decision's draw, as the rolled-out one's did
    assert skip.previous is None and full.previous is not None
    assert skip.rng.bit_generator.state == full.rng.bit_generator.state
    near = np.zeros(cfg.horizon_steps, dtype=np.int64)
    near[cfg.max_shift_steps - 2] = LEFT
    d2 = planner(route, 3, config=cfg).decide(cur, default=near)
    assert not d2.skipped and d2.rows > 0 and len(d2.returns) == cfg.n_candidates


def test_silence_certain_from_the_default_head(corridor: tuple[FloorPlan, Route]) -> None:
    """Silence now is certain from the default's first ``max_shift_steps + 1`` steps
    when they are silent, the shifted previous plan is silent now and only re-timings are
    drawn: the decision is then skipped, leaving no previous plan and the random stream
    where a decision on the full default leaves it (which is skipped too). Anything that
    could speak now (a word within reach, the previous plan, extra instructions, uniform
    sampling, the shortcut off) is not certain."""
    _, route = corridor
    cfg = MPCConfig(n_candidates=64, default_margin=0.0)
    reach = cfg.max_shift_steps + 1
    head = np.zeros(reach, dtype=np.int64)
    mpc = planner(route, 3, config=cfg)
    assert mpc.silent_now_certain(head)
    assert not mpc.silent_now_certain(head[:-1])  # too short to tell
    near = head.copy()
    near[-1] = LEFT
    assert not mpc.silent_now_certain(near)
    for other in (
        replace(cfg, p_extra=0.1),
        replace(cfg, sampling="uniform"),
        replace(cfg, skip_silent_now=False),
    ):
        assert not planner(route, 3, config=other).silent_now_certain(head)
    mpc.previous = np.array([0, LEFT] + [0] * (cfg.horizon_steps - 2))
    assert not mpc.silent_now_certain(head)
    mpc.previous = np.array([LEFT, 0] + [0] * (cfg.horizon_steps - 2))
    assert mpc.silent_now_certain(head)
    d = mpc.skip(head)
    assert d.skipped and d.action == SILENCE and d.rows == 0 and mpc.previous is None
    assert len(d.sequence) == cfg.horizon_steps and not d.sequence.any()
    # the full default, decided: skipped too, and the same random stream left behind
    far = np.zeros(cfg.horizon_steps, dtype=np.int64)
    far[reach + 3] = LEFT
    late = planner(route, 3, config=cfg)
    late.previous = np.array([LEFT, 0] + [0] * (cfg.horizon_steps - 2))
    full = late.decide(straight_cursor(CORNER_X - 12.0), default=far)
    assert full.skipped and full.action == SILENCE and late.previous is None
    assert late.rng.bit_generator.state == mpc.rng.bit_generator.state


# ---------------------------------------------------------------------------- determinism
def test_same_seed_same_decisions(corridor: tuple[FloorPlan, Route]) -> None:
    _, route = corridor
    a, pa = closed_loop(route, 7, n_steps=20)
    b, pb = closed_loop(route, 7, n_steps=20)
    c, _ = closed_loop(route, 8, n_steps=20)
    assert pa == pb
    for da, db in zip(a, b, strict=True):
        assert da.action == db.action and da.skipped == db.skipped
        assert np.array_equal([da.best_return], [db.best_return], equal_nan=True)
        assert np.array_equal(da.sequence, db.sequence)
        assert np.array_equal(da.returns, db.returns)
    assert not all(np.array_equal(da.returns, dc.returns) for da, dc in zip(a, c, strict=True))
    # time shifting: the previous best, shifted by one step, is candidate 1
    mpc = planner(route, 7)
    d = mpc.decide(straight_cursor(15.0))
    cand = mpc.candidates(0, None)
    assert cand[1].tolist() == [*d.sequence[1:].tolist(), 0]


# ---------------------------------------------------------------------------- guided walks
class PerfectSensing:
    """Sensors and localizer in one: the estimate is the true pose."""

    def read(self, t_s: float, true_pose: Pose, distance_m: float) -> Pose:
        return true_pose

    def update(self, frame: Pose) -> Pose:
        return frame


class ScriptedWalker:
    """Walks a polyline at 1 m/s whatever it is told, then stands at its end."""

    def __init__(self, points: list[tuple[float, float]], floor: int) -> None:
        self.points = np.array(points, dtype=float)
        self.floor = floor
        seg = np.diff(self.points, axis=0)
        self.cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
        self._s = 0.0
        self._pose = self._at(0.0)

    def _at(self, s: float) -> Pose:
        s = min(s, float(self.cum[-1]))
        k = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.points) - 2)
        d = self.points[k + 1] - self.points[k]
        f = (s - self.cum[k]) / max(self.cum[k + 1] - self.cum[k], 1e-12)
        p = self.points[k] + f * d
        return Pose(float(p[0]), float(p[1]), math.atan2(d[1], d[0]), self.floor)

    @property
    def pose(self) -> Pose:
        return self._pose

    @property
    def distance_m(self) -> float:
        return min(self._s, float(self.cum[-1]))

    def step(self, dt_s: float, instruction: Instruction | list[Instruction] | None = None) -> Pose:
        self._s += 1.0 * dt_s
        self._pose = self._at(self._s)
        return self._pose


@dataclass
class Tick:
    t_s: float
    route: Route
    reward_route: Route
    out: list[Instruction]


class Recorder:
    """The agent as a policy, recording which route it and its reward follow per tick."""

    def __init__(self, agent: PINGAgent) -> None:
        self.agent = agent
        self.name = agent.name
        self.ticks: list[Tick] = []
        self.planner_resets = 0

    @property
    def done(self) -> bool:
        return self.agent.done

    def reset(self, route: Route, plan: FloorPlan) -> None:
        self.agent.reset(route, plan)
        mpc = self.agent._planner
        if mpc is not None:  # count the planner's resets (its time-shifted plan dropped)
            reset = mpc.reset

            def counted() -> None:
                self.planner_resets += 1
                reset()

            mpc.reset = counted  # type: ignore[method-assign]

    def act(self, obs: Observation) -> list[Instruction]:
        out = self.agent.act(obs)
        self.ticks.append(Tick(obs.t_s, self.agent.route, self.agent._reward.route, out))
        return out


def test_forced_detour_re_plans_and_the_reward_follows() -> None:
    # the route a -> m -> b -> c; the walker takes the side corridor m -> n for 25 m
    plan = make_plan(
        [("a", 0, 0, 1), ("m", 20, 0, 1), ("b", 40, 0, 1), ("c", 40, 20, 1), ("n", 20, 30, 1)],
        [("a", "m"), ("m", "b"), ("b", "c"), ("m", "n")],
    )
    route = plan_route(plan, "a", "c")
    assert route.nodes == ("a", "m", "b", "c")
    walker = ScriptedWalker([(0.0, 0.0), (20.0, 0.0), (20.0, 25.0)], 1)
    cfg = AgentConfig(mode="mpc", warmup_s=5.0, mpc=MPCConfig(n_candidates=32))
    agent = PINGAgent(ToyTurner(), cfg, np.random.default_rng(0))
    rec = Recorder(agent)
    sensing = PerfectSensing()
    log = run_guided_walk(plan, route, walker, rec, sensing, sensing, WalkConfig(max_time_s=45.0))
    assert agent.navcog.reroutes >= 1
    assert agent.route is not route and agent.route.goal == route.goal
    # the reward always follows the route NavCog follows, from the tick it changes
    assert all(t.reward_route is t.route for t in rec.ticks)
    first = next(t for t in rec.ticks if t.route is not route)
    # it left the route at t = 20 s, northwards: more than 6 m off for 1 s
    assert 26.0 <= first.t_s <= 28.5
    new = first.route
    k = round(first.t_s / 0.1)
    assert (new.start.x, new.start.y) == pytest.approx((log.true[k, 0], log.true[k, 1]), abs=0.6)
    assert new.nodes[-3:] == ("m", "b", "c")  # back south to m, then on as before
    # MPC decided before the detour and goes on deciding on the new route
    times = [d["t_s"] for d in agent.decisions]
    assert min(times) >= cfg.warmup_s
    assert any(t < first.t_s for t in times) and any(t > first.t_s + 1.0 for t in times)
    # each re-route dropped the planner's time-shifted plan (made for the old route)
    assert rec.planner_resets == agent.navcog.reroutes


@pytest.mark.parametrize("mode", ["navcog", "mpc"])
def test_arrival_is_announced(mode: str) -> None:
    plan, route = l_plan()
    walker = ScriptedWalker([(0.0, 0.0), (CORNER_X, 0.0), (CORNER_X, 40.0)], FLOOR)
    cfg = AgentConfig(mode=mode, warmup_s=5.0, mpc=MPCConfig(n_candidates=32))
    agent = PINGAgent(ToyTurner() if mode == "mpc" else None, cfg, np.random.default_rng(0))
    sensing = PerfectSensing()
    # arrival counted within 0.3 m: NavCog announces it 2 m before the goal (estimate)
    walk = WalkConfig(arrive_radius_m=0.3, max_time_s=80.0)
    log = run_guided_walk(plan, route, walker, agent, sensing, sensing, walk)
    assert agent.done and log.arrived  # NavCog emitted "You have arrived" ...
    said = [e.instruction.subject for e in log.events if not e.instruction.is_vibration]
    assert "You have arrived" in said  # ... and the walker heard it


@pytest.fixture(scope="module")
def cohort() -> tuple[FloorPlan, TransitionSet]:
    """Two simulated users, one walk of route 3 each (obstacle features)."""
    plan = default_building()
    ds, _ = generate_cohort(CohortConfig(seed=0, n_users=2, guide_dog_users=0, routes=("route3",)))
    return plan, build_transitions(ds, FeatureSpec(), plan)


@pytest.fixture(scope="module")
def tiny_model(cohort: tuple[FloorPlan, TransitionSet]) -> DynamicsModel:
    _, ts = cohort
    m = make_model("lstm_reparam", FeatureSpec(), n_updates=50)
    m.fit(ts.of_users([ts.users[0]]))
    return m


def guided_walk(
    plan: FloorPlan,
    model: DynamicsModel | None,
    mode: str,
    seed: int,
    max_time_s: float,
    mpc: MPCConfig | None = None,
    *,
    defer_updates: bool = False,
    wrap: Any = None,
) -> tuple[WalkLog, PINGAgent]:
    """A walk of route 2 with the real walker, phone sensors and localizer, every random
    stream spawned from ``seed`` (as ``pingnav simulate`` does)."""
    from pingnav.sensing.particle_filter import Localizer
    from pingnav.sensing.phone import PhoneSensors, SensorConfig
    from pingnav.walkers.profile import sample_profile
    from pingnav.walkers.walker import Walker

    route = plan_route(plan, *ROUTES["route2"])
    s_profile, s_walker, s_sensors, s_loc, s_agent = np.random.SeedSequence(seed).spawn(5)
    profile = sample_profile(np.random.default_rng(s_profile))
    x, y, floor, heading = route.pose_at(0.0)
    start = Pose(x, y, heading, floor)
    walker = Walker(plan, profile, start, np.random.default_rng(s_walker))
    sc = SensorConfig()
    sensors = PhoneSensors(plan, sc, np.random.default_rng(s_sensors))
    loc = Localizer(plan, sc, np.random.default_rng(s_loc), start=start)
    cfg = AgentConfig(mode=mode, mpc=mpc or MPCConfig(), defer_updates=defer_updates)
    agent = PINGAgent(model, cfg, np.random.default_rng(s_agent))
    policy = agent if wrap is None else wrap(agent)
    log = run_guided_walk(
        plan, route, walker, policy, sensors, loc, WalkConfig(max_time_s=max_time_s)
    )
    return log, agent


def test_default_cut_short_changes_no_decision(
    cohort: tuple[FloorPlan, TransitionSet],
    tiny_model: DynamicsModel,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The agent stops NavCog's default sequence after its first steps where they make
    silence certain (``MPCPlanner.silent_now_certain``); computing every default in full
    and letting the planner skip gives the very same walk and decisions."""
    plan, _ = cohort
    a, agent_a = guided_walk(plan, tiny_model, "mpc", 5, 70.0)
    monkeypatch.setattr(MPCPlanner, "silent_now_certain", lambda *_a, **_k: False)
    b, agent_b = guided_walk(plan, tiny_model, "mpc", 5, 70.0)
    assert np.array_equal(a.true, b.true) and np.array_equal(a.est, b.est)
    assert [(e.onset_s, e.instruction) for e in a.events] == [
        (e.onset_s, e.instruction) for e in b.events
    ]
    keys = ("t_s", "action", "skipped", "rows")
    da = [tuple(d[k] for k in keys) for d in agent_a.decisions]
    assert da == [tuple(d[k] for k in keys) for d in agent_b.decisions]
    assert sum(d["skipped"] for d in agent_a.decisions) > 0
    assert sum(not d["skipped"] for d in agent_a.decisions) > 0


def test_mpc_walk_decides_after_the_warm_up_and_is_deterministic(
    cohort: tuple[FloorPlan, TransitionSet], tiny_model: DynamicsModel
) -> None:
    plan, _ = cohort
    a, agent_a = guided_walk(plan, tiny_model, "mpc", 4, 50.0)
    b, agent_b = guided_walk(plan, tiny_model, "mpc", 4, 50.0)
    assert agent_a.name == "mpc" and a.policy == "mpc"
    decisions = agent_a.decisions
    assert len(decisions) >= 20  # every 0.5 s from 30 s on (off the floor changes)
    assert min(d["t_s"] for d in decisions) >= 30.0
    assert all(d["total"] > 0.0 for d in decisions)
    # rolled out, a finite return; skipped (no candidate spoke now), silence
    assert all(np.isfinite(d["return"]) != d["skipped"] for d in decisions)
    assert all(d["action"] == 0 for d in decisions if d["skipped"])
    assert 0 < sum(d["skipped"] for d in decisions) < len(decisions)
    assert all(0 <= d["action"] < len(PLANNER_VOCABULARY) for d in decisions)
    assert not agent_a.updates  # mode mpc: the model stays fixed
    # the same seed: the same walk, the same instructions, the same decisions
    assert np.array_equal(a.true, b.true) and np.array_equal(a.est, b.est)
    assert [(e.onset_s, e.instruction) for e in a.events] == [
        (e.onset_s, e.instruction) for e in b.events
    ]
    assert [(d["t_s"], d["action"], d["return"], d["skipped"]) for d in decisions] == [
        (d["t_s"], d["action"], d["return"], d["skipped"]) for d in agent_b.decisions
    ]
    # NavCog alone on the same seed says the same for the first 30 s (it drives them)
    c, agent_c = guided_walk(plan, None, "navcog", 4, 50.0)
    assert not agent_c.decisions
    first = [(e.onset_s, e.instruction) for e in a.events if e.onset_s < 30.0]
    assert first == [(e.onset_s, e.instruction) for e in c.events if e.onset_s < 30.0]
    assert np.array_equal(a.true[:300], c.true[:300])


def test_ping_updates_the_experts_every_30_s(cohort: tuple[FloorPlan, TransitionSet]) -> None:
    plan, ts = cohort
    scheme = make_scheme("experts", FeatureSpec(), SchemeConfig(expert_updates=50))
    scheme.pretrain(ts)
    # one expert per user, and the person-agnostic member (the default since issue 18)
    members = 2 + int(SchemeConfig().agnostic_member)
    assert len(scheme.expert_models) == members  # type: ignore[attr-defined]
    before = [p.detach().clone() for p in scheme.trainable()]
    # (64 candidates: the experts' decisions are what is slow, and not what is tested)
    log, agent = guided_walk(plan, scheme, "ping", 5, 75.0, MPCConfig(n_candidates=64))
    assert agent.name == "ping" and agent.decisions
    ups = agent.updates
    assert len(ups) == 2  # at 30 s and 60 s of walking
    assert [u["t_walk_s"] for u in ups] == pytest.approx([30.0, 60.0], abs=0.51)
    for u in ups:
        assert isinstance(u["accepted"], bool) and (u["accepted"] or u["reason"])
        assert math.isfinite(u["loss_before"]) and u["ms"] > 0.0
    accepted = sum(u["accepted"] for u in ups)
    assert scheme.n_updates == accepted
    changed = any(not torch.equal(p, q) for p, q in zip(before, scheme.trainable(), strict=True))
    assert changed == (accepted > 0)
    assert log.metrics["duration_s"] >= 60.0


class UpdatesAfterEachTick:
    """A PING agent whose deferred updates are run after the tick they fell due at (as
    the service runs them after the answer)."""

    def __init__(self, agent: PINGAgent) -> None:
        self.agent = agent
        self.ran_at: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.agent, name)

    def act(self, obs: Any) -> list[Any]:
        out = self.agent.act(obs)
        if self.agent.update_pending:
            assert self.agent.run_pending_update() and not self.agent.update_pending
            self.ran_at.append(obs.t_s)
        return out


def test_deferred_updates_decide_as_immediate_ones(cohort: tuple[FloorPlan, TransitionSet]) -> None:
    plan, ts = cohort
    scheme = make_scheme("experts", FeatureSpec(), SchemeConfig(expert_updates=20))
    scheme.pretrain(ts)
    mpc = MPCConfig(n_candidates=32)
    now_log, now = guided_walk(plan, copy.deepcopy(scheme), "ping", 6, 65.0, mpc)
    wrapped: list[UpdatesAfterEachTick] = []

    def wrap(agent: PINGAgent) -> UpdatesAfterEachTick:
        wrapped.append(UpdatesAfterEachTick(agent))
        return wrapped[0]

    after_log, after = guided_walk(
        plan, copy.deepcopy(scheme), "ping", 6, 65.0, mpc, defer_updates=True, wrap=wrap
    )
    # the caller ran each update, after the tick it fell due at
    assert len(wrapped[0].ran_at) == len(now.updates) == 2
    # ... left pending and never run by the caller, the next decision runs it first
    late_log, late = guided_walk(
        plan, copy.deepcopy(scheme), "ping", 6, 65.0, mpc, defer_updates=True
    )
    for log, agent in ((after_log, after), (late_log, late)):
        assert [(e.onset_s, e.instruction) for e in log.events] == [
            (e.onset_s, e.instruction) for e in now_log.events
        ]
        assert [(d["t_s"], d["action"], d["return"]) for d in agent.decisions] == [
            (d["t_s"], d["action"], d["return"]) for d in now.decisions
        ]
        keys = ("t_walk_s", "accepted", "loss_before", "loss_after")
        ran = [[u[k] for k in keys] for u in agent.updates]
        assert ran == [[u[k] for k in keys] for u in now.updates][: len(ran)]
        # (an update that fell due after the walk's last decision is still pending)
        assert len(ran) + int(agent.update_pending) == len(now.updates)
        if agent.update_pending:
            assert agent is late  # the caller that runs them leaves none


class UpdatesApart:
    """A PING agent whose deferred updates are taken out after the tick they fell due
    at and run on a twin of the model (as the service runs them beside its decisions),
    then put in place ``lag`` decisions later; the model each decision used is noted."""

    def __init__(self, agent: PINGAgent, lag: int) -> None:
        self.agent = agent
        self.lag = lag
        self.job: Any = None
        self.apply_after = 0
        self.applied_at: list[float] = []
        self.used: list[Any] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.agent, name)

    def act(self, obs: Any) -> list[Any]:
        a = self.agent
        if self.job is not None and len(a.decisions) >= self.apply_after:
            a.apply_update(self.job)
            assert a.model is self.job.model
            self.job = None
            self.applied_at.append(obs.t_s)
        n = len(a.decisions)
        out = a.act(obs)
        if len(a.decisions) > n:
            self.used.append(a.model)
        if a.update_pending:
            assert self.job is None  # 30 s apart: the last one is in place
            old = a.model
            self.job = a.take_pending_update()
            assert not a.update_pending and self.job.model is not old
            self.job.run()
            assert a.model is old  # the agent's own model is not the one updated
            self.apply_after = len(a.decisions) + self.lag
        return out


def test_updates_run_apart_on_a_twin_decide_as_immediate_ones_once_in_place(
    cohort: tuple[FloorPlan, TransitionSet],
) -> None:
    """An update taken out (``take_pending_update``) and put in place before the next
    decision decides as one made at once; put in place later, the decisions meanwhile use
    the model as it was, and the update itself is the same."""
    plan, ts = cohort
    scheme = make_scheme("experts", FeatureSpec(), SchemeConfig(expert_updates=20))
    scheme.pretrain(ts)
    mpc = MPCConfig(n_candidates=32)
    now_log, now = guided_walk(plan, copy.deepcopy(scheme), "ping", 6, 65.0, mpc)
    keys = ("t_walk_s", "accepted", "loss_before", "loss_after")
    for lag in (0, 4):
        wrapped: list[UpdatesApart] = []

        def wrap(
            agent: PINGAgent, lag: int = lag, wrapped: list[UpdatesApart] = wrapped
        ) -> UpdatesApart:
            wrapped.append(UpdatesApart(agent, lag))
            return wrapped[0]

        log, agent = guided_walk(
            plan, copy.deepcopy(scheme), "ping", 6, 65.0, mpc, defer_updates=True, wrap=wrap
        )
        w = wrapped[0]
        assert len(w.applied_at) >= 1
        first = [[u[k] for k in keys] for u in agent.updates][:1]
        assert first == [[u[k] for k in keys] for u in now.updates][:1]
        same = [(d["t_s"], d["action"], d["return"]) for d in agent.decisions]
        ref = [(d["t_s"], d["action"], d["return"]) for d in now.decisions]
        if lag == 0:
            assert same == ref and len(agent.updates) == len(now.updates)
            assert [(e.onset_s, e.instruction) for e in log.events] == [
                (e.onset_s, e.instruction) for e in now_log.events
            ]
        else:  # the same up to the update's place, the old model until then
            t_in = w.applied_at[0]
            before = [d for d in same if d[0] < t_in]
            assert before == [d for d in ref if d[0] < t_in]
            models = {id(m) for m in w.used[: len(before)]}
            assert len(models) == 1 and w.used[len(before)] is not w.used[0]
            assert sum(1 for d in agent.decisions if d["t_s"] >= w.applied_at[0]) > 0


class LateAt:
    """Drives an agent's ``act_steps`` alone, throwing ``DeadlineExceeded`` in at the
    ``at``-th model request of each tick (as the service's batcher does once a decision's
    budget is spent); what NavCog's rules said at each tick is noted."""

    def __init__(self, agent: PINGAgent, at: int) -> None:
        self.agent = agent
        self.at = at
        self.navcog_said: list[Instruction] = []
        act = agent.navcog.act

        def noted(obs: Any) -> list[Instruction]:
            out = act(obs)
            self.navcog_said += out
            return out

        agent.navcog.act = noted  # type: ignore[method-assign]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.agent, name)

    def act(self, obs: Any) -> list[Any]:
        gen = self.agent.act_steps(obs)
        try:
            req = next(gen)
            n = 1
            while True:
                if n == self.at:
                    req = gen.throw(DeadlineExceeded())
                else:
                    req = gen.send(execute([req])[0])
                n += 1
        except StopIteration as stop:
            out: list[Any] = stop.value
            return out


def test_a_decision_past_its_deadline_gives_navcogs_choice(
    cohort: tuple[FloorPlan, TransitionSet], tiny_model: DynamicsModel
) -> None:
    """Told at its first request that its answer is due, every decision is a fallback:
    the agent then says only what NavCog's rules said, and nothing the planner would
    have chosen; told late in the planning (in the rollouts), the decisions that got that
    far fall back, the shorter ones (skipped: silence certain) are made as usual, and
    every decision takes one random stream either way."""
    plan, _ = cohort
    for at in (1, 60):
        wrapped: list[LateAt] = []

        def wrap(agent: PINGAgent, at: int = at, wrapped: list[LateAt] = wrapped) -> LateAt:
            wrapped.append(LateAt(agent, at))
            return wrapped[0]

        log, agent = guided_walk(plan, tiny_model, "mpc", 5, 70.0, wrap=wrap)
        fell = [d for d in agent.decisions if d["fallback"]]
        assert agent._planner is not None
        assert agent._planner.draws == len(agent.decisions) > 20
        assert all(math.isnan(d["return"]) and d["predicted"] is None for d in fell)
        said = [e.instruction for e in log.events if e.onset_s >= 30.0]
        if at == 1:
            assert len(fell) == len(agent.decisions)
            assert said and all(i in wrapped[0].navcog_said for i in said)
        else:
            assert 0 < len(fell) < len(agent.decisions)
            assert all(d["skipped"] for d in agent.decisions if not d["fallback"])


def test_agent_modes_need_the_right_model(tiny_model: DynamicsModel) -> None:
    with pytest.raises(ValueError, match="needs a dynamics model"):
        PINGAgent(None, AgentConfig(mode="mpc"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="personalization scheme"):
        PINGAgent(tiny_model, AgentConfig(mode="ping"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="mode must be"):
        AgentConfig(mode="greedy")


def test_extra_words_each_get_one_candidate_said_at_the_first_free_step() -> None:
    cfg = MPCConfig(horizon_steps=20, n_candidates=16, extra_words=("slight_left", "slight_right"))
    p = planner(l_plan()[1], config=cfg)
    default = np.zeros(20, dtype=np.int64)
    default[6] = LEFT
    for busy in (0, 3):
        seqs = p.candidates(busy, default, np.random.default_rng(0))
        assert seqs.shape == (16, 20)
        for k, name in zip((2, 3), ("slight_left", "slight_right"), strict=True):
            row = seqs[k]  # after the default and the silence (no previous plan)
            assert row[busy] == index_of(name) and not row[:busy].any()
            assert np.array_equal(row, p.sanitize(row, busy))  # the speech constraint
    assert not p.silent_now_certain(np.zeros(20, dtype=np.int64))
    with pytest.raises(ValueError, match="extra_words: unknown or not allowed 'forward'"):
        MPCConfig(extra_words=("forward",))


def test_extra_words_only_on_straights_where_the_exploring_guide_gave_them(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pingnav.planning.exploring import ExploreConfig

    cfg = MPCConfig(
        horizon_steps=20, n_candidates=16, extra_words=("slight_left", "slight_right"),
        extra_where="straights",
    )  # fmt: skip
    p = planner(l_plan()[1], config=cfg)
    p.extra_allowed = False  # not on a straight: no extra candidates, as without words
    default = np.zeros(20, dtype=np.int64)
    default[6] = LEFT
    seqs = p.candidates(0, default, np.random.default_rng(0))
    assert not np.isin(seqs, [index_of("slight_left"), index_of("slight_right")]).any()
    assert p.silent_now_certain(np.zeros(20, dtype=np.int64))
    with pytest.raises(ValueError, match="extra_where must be one of"):
        MPCConfig(extra_where="turns")
    # the agent offers them only far from the leg's end, add_gap_s after its last word
    plan, route = l_plan()
    walker = ScriptedWalker([(0.0, 0.0), (CORNER_X, 0.0), (CORNER_X, 40.0)], FLOOR)
    agent = PINGAgent(ToyTurner(), AgentConfig(mode="mpc", warmup_s=2.0, mpc=cfg),
                      np.random.default_rng(0))  # fmt: skip
    now = [0.0]
    spoken: list[float] = []  # when the agent gave a word (from its own outputs)
    seen: list[tuple[float, bool, float, bool]] = []
    decide = MPCPlanner.decide_steps

    def spy(self: MPCPlanner, *a: Any, **k: Any) -> Any:
        tr = agent.navcog.tracker
        left = tr.legs[tr.leg].end_m - tr.s_m
        seen.append((now[0], self.extra_allowed, left, agent._pending is not None))
        return decide(self, *a, **k)

    monkeypatch.setattr(MPCPlanner, "decide_steps", spy)

    class Watch:
        name = "watch"

        def reset(self, r: Route, p: FloorPlan) -> None:
            agent.reset(r, p)

        def act(self, obs: Observation) -> list[Instruction]:
            now[0] = obs.t_s
            out = agent.act(obs)
            if any(not i.is_vibration for i in out):
                spoken.append(obs.t_s)
            return out

    sensing = PerfectSensing()
    run_guided_walk(plan, route, walker, Watch(), sensing, sensing, WalkConfig(max_time_s=40.0))
    bounds = ExploreConfig()
    assert {a for _, a, _, _ in seen} == {True, False}
    for t, allowed, left, pending in seen:
        last = max((s for s in spoken if s < t - 1e-9), default=-math.inf)
        on = not pending and t - last >= bounds.add_gap_s and left >= bounds.min_leg_left_m
        assert allowed == on, (t, allowed, left, pending, last)
