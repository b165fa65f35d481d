"""The PING agent (paper Algorithm 1): localize, plan, instruct, learn the user, repeat.

:class:`PINGAgent` is a :class:`~pingnav.planning.base.Policy`: it sees only the phone's
observations (the localizer's estimate, whether speech is playing). At every localizer
update (``dt_s`` = 0.5 s):

1. the estimate is logged with the instruction given at it (the user's transitions);
2. the next waypoint of the route is found (the reward's waypoint bookkeeping, on the
   estimate);
3. the dynamics model is warmed up on the last ``history_steps`` estimates and the MPC
   planner (:mod:`pingnav.planning.mpc`) chooses the instruction, scoring candidate
   sequences with the paper's reward (:mod:`pingnav.mdp.reward`); NavCog's instruction of
   the moment is the default candidate;
4. every ``update_every_s`` of walking (30 s) the personalized model (a
   :class:`~pingnav.personalization.schemes.Scheme`, Experts by default) is updated with
   the transitions logged since the last update (``mode="ping"``).

NavCog's rules (:class:`~pingnav.planning.navcog.NavCogPolicy`) run alongside. They keep
the route (re-planning it with A* when the walker is off path), drive the first
``warmup_s`` (30 s, while the first data arrive, as in the paper), elevator rides and
floor changes (the dynamics models do not predict floors), and the arrival announcement.

Modes: ``navcog`` (NavCog's rules alone), ``mpc`` (MPC over a fixed model: no updates),
``ping`` (MPC over the personalized model, updated online). The same class runs all
three, for ablations.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.dynamics.base import DynamicsModel
from pingnav.dynamics.rollout import Cursor, History
from pingnav.dynamics.spec import SurroundingsEncoder
from pingnav.dynamics.transitions import make_segment
from pingnav.mdp.actions import ENCODING_SIZE, Instruction
from pingnav.mdp.guidance import Observation, SpeechChannel
from pingnav.mdp.reward import RewardConfig, RouteReward
from pingnav.mdp.state import Pose
from pingnav.mdp.vocabulary import (
    FLOOR_CHANGE_INDEX,
    PLANNER_VOCABULARY,
    SILENCE_INDEX,
    encode_vocabulary,
    nearest_index,
    next_floor,
    realize,
)
from pingnav.planning.batch import (
    DeadlineExceeded,
    StepHandle,
    Steps,
    drive,
    prepare,
    step_once,
    warm_start_steps,
)
from pingnav.planning.mpc import Decision, MPCConfig, MPCPlanner
from pingnav.planning.navcog import NavCogPolicy

MODES = ("navcog", "mpc", "ping")

Logged = tuple[tuple[float, float, float, int], int]
"""A logged estimate (x, y, heading [rad], floor) and the vocabulary index said at it."""

TrainFn = Callable[[DynamicsModel, Any], tuple[DynamicsModel, Any]]
"""Trains a model on a batch elsewhere: ``(model, batch) -> (trained model, report)``."""


@dataclass(frozen=True)
class AgentConfig:
    """How the PING agent runs."""

    mode: str = "ping"
    """``navcog``, ``mpc`` (fixed model) or ``ping`` (personalized model, updated)."""
    dt_s: float = 0.5
    """Decision and logging period [s] (the localizer's and the model's step)."""
    warmup_s: float = 30.0
    """NavCog's rules guide this long first, while the first data arrive [s]."""
    update_every_s: float = 30.0
    """Walking time between model updates [s] (the paper: 30 s)."""
    history_steps: int = 20
    """Steps of estimates the model is warmed up on before each decision."""
    pending_s: float = 8.0
    """NavCog's latest utterance stays the planner's default (to give now or re-time)
    until it is given, NavCog says something newer, or this long has passed [s]."""
    plan_when_default_silent: bool = False
    """Plan also when NavCog's sequence is silent over the whole horizon (else the agent
    stays silent then, as NavCog would, without rollouts: a skipped decision,
    :meth:`MPCPlanner.skip`)."""
    defer_updates: bool = False
    """Leave a model update that falls due pending, for the caller to run with
    :meth:`PINGAgent.run_pending_update` (a service runs it after answering, outside the
    decision batch of all its sessions), instead of inside the tick that logged its last
    estimate. A pending update still runs before the next decision, so the decisions are
    the same either way."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    """The planner."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """The reward the planner maximizes."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, not {self.mode!r}")


class PINGAgent:
    """The PING agent (see the module docstring)."""

    def __init__(
        self,
        model: DynamicsModel | None,
        config: AgentConfig,
        rng: np.random.Generator,
        *,
        navcog: NavCogPolicy | None = None,
    ) -> None:
        if config.mode != "navcog" and model is None:
            raise ValueError(f"mode {config.mode!r} needs a dynamics model")
        if config.mode == "ping" and not hasattr(model, "update"):
            raise ValueError("mode 'ping' needs a personalization scheme (with update())")
        self.model = model
        self.config = config
        self.rng = rng
        self.navcog = navcog or NavCogPolicy()
        self.name = {"navcog": "navcog", "mpc": "mpc", "ping": "ping"}[config.mode]
        self.vocab = encode_vocabulary()
        self.decisions: list[dict[str, Any]] = []
        self.updates: list[dict[str, Any]] = []
        self.update_batches: list[Any] = []
        """The batches of the online updates, in order (to replay them, e.g. to score the
        model after each update)."""
        self._plan: FloorPlan | None = None

    # ------------------------------------------------------------------ Policy
    @property
    def done(self) -> bool:
        return bool(self.navcog.done)

    @property
    def route(self) -> Route:
        return self.navcog.route

    def reset(self, route: Route, plan: FloorPlan) -> None:
        self._plan = plan
        self.navcog.reset(route, plan)
        self._route_seen: Route = route
        self._reward = RouteReward(route, plan, self.config.reward)
        self._next_wp = 0
        self._enc = (
            SurroundingsEncoder.shared(plan, self.model.spec)
            if self.model is not None and self.model.spec.n_features
            else None
        )
        self._t_next = 0.0
        self._poses: deque[tuple[float, float, float, int]] = deque(maxlen=4096)
        self._acts: deque[int] = deque(maxlen=4096)
        self._since_update: list[Logged] = []
        self._t_walk = 0.0
        self._planner: MPCPlanner | None = None
        self._pending: tuple[Instruction, float] | None = None
        self._last_word_s = -math.inf
        """When the agent last gave a spoken instruction [s] (``extra_where="straights"``)."""
        # the logged estimates of an update due, and the walking time it fell due at
        self._update_due: tuple[list[Logged], float] | None = None
        self._replay: list[Instruction] | None = None
        if self.model is not None and self.config.mode != "navcog":
            dur = np.array(
                [math.ceil(i.duration_s() / self.config.dt_s) for i in PLANNER_VOCABULARY]
            )
            self._planner = MPCPlanner(
                self.model,
                self.vocab,
                dur,
                self._reward_fn,
                self._enc,
                self.config.mpc,
                self.rng,
                random_actions=np.array(
                    [i for i in range(1, len(PLANNER_VOCABULARY)) if i != FLOOR_CHANGE_INDEX]
                ),
            )
        self.decisions.clear()
        self.updates.clear()
        self.update_batches.clear()

    def act(self, obs: Observation) -> list[Instruction]:
        """Instructions to start now (called at every simulation tick)."""
        return drive(self.act_steps(obs))

    def act_steps(
        self, obs: Observation, *, said: list[Instruction] | None = None
    ) -> Steps[list[Instruction]]:
        """:meth:`act` as requests for its model (:mod:`pingnav.planning.batch`), so that
        the agents of many walks can decide together.

        ``said``: replay a tick at which the agent said ``said`` (a resumed session): its
        state moves on as it did then (NavCog's rules beside it, the route's waypoints, the
        logged estimates and instructions, NavCog's pending utterance), but the planner is
        not asked (its decision is the spoken instruction of ``said``) and a model update
        that falls due only starts the next update's data (the update was made then). No
        model request is made.

        A driver whose answer is due may throw
        :class:`~pingnav.planning.batch.DeadlineExceeded` into it at a request: the
        decision in progress is then NavCog's choice of the moment (its utterance pending,
        or silence), logged with ``fallback`` (:meth:`MPCPlanner.fallback`)."""
        self._replay = said
        try:
            return (yield from self._act_steps(obs))
        finally:
            self._replay = None

    def run_pending_update(self) -> bool:
        """Run the model update left pending by ``defer_updates`` (see
        :class:`AgentConfig`); True when one ran."""
        due, self._update_due = self._update_due, None
        if due is None:
            return False
        self._update_model(*due)
        return True

    def take_pending_update(self) -> ModelUpdate | None:
        """The model update left pending by ``defer_updates``, taken out to run apart:
        :meth:`ModelUpdate.run` (in any thread) updates a twin of the model
        (:meth:`~pingnav.personalization.base.Scheme.twin`: its own trainable parts, the
        experts shared) while this agent goes on deciding with its model as it is, until
        :meth:`apply_update` puts the twin in its place. A caller that takes an update
        applies it before it takes the next (updates build on each other, in order).
        None when no update is pending."""
        due, self._update_due = self._update_due, None
        if due is None:
            return None
        assert self.model is not None
        return ModelUpdate(self, self.model.twin(), *due)  # type: ignore[attr-defined]

    def apply_update(self, update: ModelUpdate) -> None:
        """Put the model that ``update`` trained (after :meth:`ModelUpdate.run`) in
        place of this agent's: its next decision uses it, the update is logged in
        :attr:`updates` and :attr:`update_batches`."""
        if update.agent is not self or not update.ran:
            raise ValueError("apply_update takes an update of this agent, after it ran")
        if update.result is None:  # nothing to learn: the model stays as it is
            return
        self.model = update.model
        if self._planner is not None:
            self._planner.model = update.model
        self.update_batches.append(update.result[0])
        self.updates.append(update.result[1])

    @property
    def update_pending(self) -> bool:
        """Whether a model update waits for :meth:`run_pending_update`."""
        return self._update_due is not None

    def _act_steps(self, obs: Observation) -> Steps[list[Instruction]]:
        rules = self.navcog.act(obs)
        if self.navcog.route is not self._route_seen:  # NavCog re-planned the route (A*)
            self._route_seen = self.navcog.route
            self._reward = RouteReward(self._route_seen, self._plan, self.config.reward)
            self._next_wp = 0
            if self._planner is not None:
                self._planner.reset()
        e = obs.estimate
        tick = obs.t_s + 1e-9 >= self._t_next
        if tick:
            self._t_next = obs.t_s + self.config.dt_s - 1e-6
            _, self._next_wp = self._reward.step(e.x, e.y, e.heading_rad, e.floor, self._next_wp)
        rules_drive = (
            self.config.mode == "navcog" or obs.t_s < self.config.warmup_s or not self._mpc_leg(e)
        )
        if rules_drive:
            if tick:
                self._log((e.x, e.y, e.heading_rad, e.floor), rules)
            return self._said(obs, rules)
        spoken = [i for i in rules if not i.is_vibration]
        vib = [i for i in rules if i.is_vibration]
        # what the planner has no word for (the arrival, the re-route notice, landmarks)
        # is NavCog's to say, as it says it; the speaker is then NavCog's this tick
        own = [i for i in spoken if nearest_index(i) == SILENCE_INDEX]
        words = [i for i in spoken if nearest_index(i) != SILENCE_INDEX]
        if words:  # NavCog's latest utterance is the planner's default until given
            self._pending = (words[0], obs.t_s)
        if self._pending is not None and obs.t_s - self._pending[1] > self.config.pending_s:
            self._pending = None
        if own or not tick:  # between decisions NavCog's vibrations still play
            if tick:
                self._log((e.x, e.y, e.heading_rad, e.floor), own)
            return self._said(obs, vib + own)
        pending = None if self._pending is None else self._pending[0]
        decision = yield from self._decide(obs, [pending] if pending is not None else [])
        if (
            decision is not None
            and pending is not None
            and nearest_index(pending) == (nearest_index(decision))
        ):
            decision = pending  # NavCog's own words (its distances, its landmarks)
            self._pending = None
        out = [] if decision is None else [decision]
        self._log((e.x, e.y, e.heading_rad, e.floor), out)
        return self._said(obs, vib + out)

    # ------------------------------------------------------------------ internals
    def _mpc_leg(self, e: Any) -> bool:
        """MPC plans while the walker walks on the route's floor towards a waypoint on it."""
        wps = self._reward.route.waypoints
        if self._next_wp >= len(wps):
            return False
        wp = wps[self._next_wp]
        if wp.floor != e.floor:
            return False
        s = self.navcog.tracker.s_m
        return not any(abs(fc.at_m - s) < 5.0 for fc in self._reward.route.floor_changes)

    def _said(self, obs: Observation, out: list[Instruction]) -> list[Instruction]:
        """``out``, noting the time when it holds a spoken instruction."""
        if any(not i.is_vibration for i in out):
            self._last_word_s = obs.t_s
        return out

    def _on_a_straight(self, obs: Observation) -> bool:
        """Where the exploring guide gives its corrections under :class:`ExploreConfig`'s
        default bounds (:func:`~pingnav.planning.exploring.on_a_straight`), NavCog's
        pending word as the one waiting and the agent's last word as the last."""
        from pingnav.planning.exploring import ExploreConfig, on_a_straight

        return on_a_straight(
            ExploreConfig(),
            obs.t_s,
            self._last_word_s,
            self._pending is not None,
            self.navcog.tracker.leg_left_m,
        )

    def _log(self, pose: tuple[float, float, float, int], out: list[Instruction]) -> int:
        """Log the estimate and the instruction given at it; update the model when due."""
        spoken = [i for i in out if not i.is_vibration]
        idx = nearest_index(spoken[0]) if spoken else 0
        self._poses.append(pose)
        self._acts.append(idx)
        self._since_update.append((pose, idx))
        self._t_walk += self.config.dt_s
        if self.config.mode == "ping" and len(self._since_update) * self.config.dt_s >= (
            self.config.update_every_s
        ):
            logged = self._since_update
            self._since_update = logged[-1:]  # the last pose starts the next batch
            if self._replay is not None:  # replayed: the update was made then
                return idx
            self.run_pending_update()  # one not yet run comes first, in order
            self._update_due = (logged, self._t_walk)
            if not self.config.defer_updates:
                self.run_pending_update()
        return idx

    def _update_model(self, logged: list[Logged], t_walk_s: float) -> None:
        assert self.model is not None
        done = self._train(self.model, logged, t_walk_s)
        if done is not None:
            self.update_batches.append(done[1])
            self.updates.append(done[2])

    def _train(
        self,
        model: DynamicsModel,
        logged: list[Logged],
        t_walk_s: float,
        train: TrainFn | None = None,
    ) -> tuple[DynamicsModel, Any, dict[str, Any]] | None:
        """Update ``model`` on the estimates ``logged`` (due at walking time ``t_walk_s``)
        in place, or with ``train(model, batch)`` (which returns the updated model and its
        report, e.g. trained in another process): the updated model, the batch and the
        record of the update, or None when there was nothing to learn."""
        runs = _same_floor_runs(logged)
        segs = []
        for run in runs:
            if len(run) < 3:
                continue
            p = np.array([q[0][:3] for q in run])
            acts = self.vocab[np.array([q[1] for q in run])]
            segs.append(make_segment(p, acts, run[0][0][3], model.spec, self._enc))
        if not segs:
            return None
        from pingnav.personalization.schemes import segment_batch

        batch = segment_batch(segs)
        if train is None:
            rep = model.update(batch)  # type: ignore[attr-defined]
        else:
            model, rep = train(model, batch)
        record = {
            "t_walk_s": t_walk_s,
            "accepted": rep.accepted,
            "loss_before": rep.loss_before,
            "loss_after": rep.loss_after,
            "reason": rep.reason,
            "ms": rep.seconds * 1000.0,
        }
        return model, batch, record

    def _decide(self, obs: Observation, rules: list[Instruction]) -> Steps[Instruction | None]:
        assert self.model is not None and self._planner is not None
        if self._replay is not None:  # a replayed tick: what was said then
            return next((i for i in self._replay if not i.is_vibration), None)
        self.run_pending_update()  # decisions use the model updated by then, deferred or not
        h = self.config.history_steps
        e = obs.estimate
        recent = list(self._poses)[-h:]
        k = len(recent)
        while k > 0 and recent[k - 1][3] == e.floor:  # the unbroken run on this floor
            k -= 1
        hist = recent[k:]
        acts = list(self._acts)[-len(hist) :] if hist else []
        poses = [*hist, (e.x, e.y, e.heading_rad, e.floor)]
        if len(poses) < 2:
            return _first_spoken(rules)
        p = np.array([q[:3] for q in poses], dtype=float)[None]
        a = (
            self.vocab[np.array(acts, dtype=np.int64)][None]
            if acts
            else np.zeros((1, 0, ENCODING_SIZE))
        )
        if a.shape[1] != p.shape[1] - 1:
            a = np.zeros((1, p.shape[1] - 1, ENCODING_SIZE), dtype=np.float32)
            a[..., 0] = 1.0
        busy = (
            math.ceil(max(0.0, obs.speech_ends_s - obs.t_s) / self.config.dt_s)
            if obs.speaking
            else 0
        )
        if busy > 0:  # speech is playing: silence is the only action, nothing to plan
            return None
        t0 = time.perf_counter()
        draws = self._planner.draws
        if self.config.mpc.extra_where == "straights":
            self._planner.extra_allowed = self._on_a_straight(obs)
        d: Decision
        try:
            handle = prepare(self.model, member_tolerance=self.config.mpc.member_tolerance)
            cur = yield from warm_start_steps(
                handle,
                History(p, a, np.array([p[0, 0, 2]]), np.array([e.floor]), None),
                self._enc,
            )
            # silence now may be certain from the default's first steps (MPCPlanner.skip);
            # a default silent throughout is silence too, without a planner call
            early = not self.config.plan_when_default_silent
            default, whole = yield from self._navcog_sequence(obs, cur, rules, handle, early=early)
            if not whole or (early and not default.any()):
                d = self._planner.skip(default)
            else:
                d = yield from self._planner.decide_steps(
                    cur, busy_steps=busy, default=default, handle=handle
                )
        except DeadlineExceeded:  # the answer is due: NavCog's choice of the moment
            first = _first_spoken(rules)
            d = self._planner.fallback(
                nearest_index(first) if first is not None else 0,
                drawn=self._planner.draws > draws,
            )
        self.decisions.append(
            {
                "t_s": obs.t_s,
                "action": d.action,
                "return": d.best_return,
                "rows": d.rows,
                "predicted": d.predicted_pose,
                "skipped": d.skipped,
                "fallback": d.fallback,
                "total": time.perf_counter() - t0,
            }
        )
        if d.action == 0:
            return None
        tracker = self.navcog.tracker
        left = tracker.leg_left_m
        return realize(
            PLANNER_VOCABULARY[d.action],
            to_leg_end_m=None if left is None else max(left, 1.0),
            floor=next_floor(self._reward.route, e.floor, tracker.s_m),
        )

    def _navcog_sequence(
        self,
        obs: Observation,
        cur: Cursor,
        rules: list[Instruction],
        handle: StepHandle,
        *,
        early: bool = False,
    ) -> Steps[tuple[np.ndarray, bool]]:
        """What NavCog's rules would say along the model's prediction of the walker under
        them (the default policy's sequence, closed loop): a fork of the rule policy is
        fed the predicted poses as estimates, every decision step, and speaks through a
        speech channel of its own that starts where the real one is. Returned with True
        (the whole horizon); with ``early``, only its first steps and False as soon as they
        make the planner's silence now certain (:meth:`MPCPlanner.silent_now_certain`)."""
        n = self.config.mpc.horizon_steps
        reach = self.config.mpc.max_shift_steps + 1 if early else n + 1
        dt = self.config.dt_s
        twin = self.navcog.fork()
        seq = np.zeros(n, dtype=np.int64)
        first = _first_spoken(rules)
        seq[0] = nearest_index(first)
        speech = SpeechChannel(queue=False)
        speech.ends_s = obs.speech_ends_s if obs.speaking else -math.inf
        if first is not None:
            speech.ends_s = max(speech.ends_s, obs.t_s) + first.duration_s()
        c = cur
        floor = int(obs.estimate.floor)
        planner = self._planner
        assert planner is not None
        for j in range(1, n):
            if j == reach and planner.silent_now_certain(seq[:j]):
                return seq[:j], False
            c = yield from step_once(
                handle, c, self.vocab[seq[j - 1 : j]], self._enc, features=j < n - 1
            )
            x, y, a = c.pose[0]
            t = obs.t_s + j * dt
            said = twin.act(speech.observe(t, Pose(float(x), float(y), float(a), floor)))
            sp = _first_spoken(said)
            if sp is not None and speech.offer(t, [sp])[0]:
                seq[j] = nearest_index(sp)
        return seq, True

    def _reward_fn(
        self, x: np.ndarray, y: np.ndarray, h: np.ndarray, floor: np.ndarray
    ) -> np.ndarray:
        r, _ = self._reward.rollout_rewards(
            x, y, h, floor, np.full(len(x), self._next_wp, dtype=np.int64)
        )
        return r


class ModelUpdate:
    """A PING agent's model update taken out to run apart
    (:meth:`PINGAgent.take_pending_update`): :meth:`run` trains :attr:`model`, a twin of
    the agent's model, on the estimates logged for it; :meth:`PINGAgent.apply_update`
    then puts it in place."""

    def __init__(
        self, agent: PINGAgent, model: DynamicsModel, logged: list[Logged], t_walk_s: float
    ) -> None:
        self.agent = agent
        self.model = model
        self.logged = logged
        self.t_walk_s = t_walk_s
        self.ran = False
        self.result: tuple[Any, dict[str, Any]] | None = None
        """The batch and the record of the update (None: nothing to learn)."""

    def run(self, train: TrainFn | None = None) -> None:
        """Train the twin (it touches neither the agent nor its model: any thread), in
        place or with ``train(model, batch)``, which returns the trained model and its
        :class:`~pingnav.personalization.base.UpdateReport` (e.g. from another process:
        :class:`pingnav.service.trainer.Trainer`)."""
        if self.ran:
            raise ValueError("this model update already ran")
        done = self.agent._train(self.model, self.logged, self.t_walk_s, train)
        if done is not None:
            self.model, batch, record = done
            self.result = (batch, record)
        self.ran = True


def _first_spoken(out: list[Instruction]) -> Instruction | None:
    return next((i for i in out if not i.is_vibration), None)


def _same_floor_runs(
    logged: list[Logged],
) -> list[list[Logged]]:
    runs: list[list[Logged]] = []
    for q in logged:
        if runs and runs[-1][-1][0][3] == q[0][3]:
            runs[-1].append(q)
        else:
            runs.append([q])
    return runs
