"""One guided walk, stepped a tick at a time: walker, sensors, localizer, policy, speech.

The loop, every ``dt_s`` (0.1 s): the state is logged; the walk ends when the walker has
arrived (or the policy announced arrival ``after_done_s`` ago, or time is up); the policy
sees only the localizer's estimate and the speaker (:class:`~pingnav.mdp.guidance.
Observation`) and may start instructions, which the speech channel delivers (utterances
never overlap: one asked for while another plays waits, or is dropped where the channel
drops); the walker moves, hearing the instructions that start now; every
``localizer_period_s`` the phone's sensors are read and the localizer updates its
estimate.

:class:`GuidedWalk` owns that loop. :meth:`GuidedWalk.run` walks it to the end;
:meth:`GuidedWalk.begin` and :meth:`GuidedWalk.advance` split a tick around the policy's
decision, for drivers that decide for many walks together (:mod:`pingnav.engine.batch`)
or for an agent in place of the policy (the Gymnasium environment).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import shapely
from shapely.geometry import LineString

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.mdp.actions import Instruction
from pingnav.mdp.guidance import InstructionEvent, Observation, Policy, SpeechChannel
from pingnav.mdp.state import Pose

__all__ = [
    "GuidedWalk",
    "InstructionEvent",
    "WalkConfig",
    "WalkLog",
    "route_deviation",
    "walk_metrics",
]


class WalkerLike(Protocol):
    @property
    def pose(self) -> Pose: ...
    @property
    def distance_m(self) -> float: ...
    def step(
        self, dt_s: float, instruction: Instruction | list[Instruction] | None = None
    ) -> Pose: ...


class SensorsLike(Protocol):
    def read(self, t_s: float, true_pose: Pose, distance_m: float) -> Any: ...


class LocalizerLike(Protocol):
    def update(self, frame: Any) -> Pose: ...


@dataclass(frozen=True)
class WalkConfig:
    """How a guided walk is simulated."""

    dt_s: float = 0.1
    """Simulation step of the walker and the policy [s] (NavCog updates at about 10 Hz)."""
    localizer_period_s: float = 0.5
    """Sensor reads and localizer updates every this many seconds."""
    max_time_s: float = 900.0
    """Give up after this long [s]."""
    arrive_radius_m: float = 3.0
    """The walk has arrived when the true position comes this close to the goal on its
    floor [m]. NavCog announces arrival from the estimate (mean error about 1.8 m), and a
    cane user finds a door within a few metres, so 3 m counts as arrived."""
    stop_when_done: bool = True
    """End when the walker arrived, or ``after_done_s`` after the policy says it is done
    (announced arrival)."""
    after_done_s: float = 5.0
    """A walker told it has arrived goes on for this long [s] looking for the door (the
    announcement comes from the estimate, about 1.8 m off on average)."""


@dataclass
class WalkLog:
    """What a guided walk produced. Arrays are sampled every ``dt_s``."""

    t_s: np.ndarray
    true: np.ndarray  # N x 4: x, y, heading, floor
    est: np.ndarray  # N x 4
    events: list[InstructionEvent]
    arrived: bool
    route: Route
    policy: str
    metrics: dict[str, Any] = field(default_factory=dict)


class GuidedWalk:
    """A walker on ``route`` in ``plan`` guided by ``policy`` (None: whoever drives the
    walk gives the instructions to :meth:`advance`), with the localizer in the loop.

    ``queue_speech``: an utterance asked for while another plays waits for it (True, the
    app's speaker) or is dropped (False). The first estimate is made at once (t = 0).
    """

    def __init__(
        self,
        plan: FloorPlan,
        route: Route,
        walker: WalkerLike,
        sensors: SensorsLike,
        localizer: LocalizerLike,
        policy: Policy | None = None,
        config: WalkConfig | None = None,
        *,
        queue_speech: bool = True,
    ) -> None:
        self.plan = plan
        self.route = route
        self.walker = walker
        self.sensors = sensors
        self.localizer = localizer
        self.policy = policy
        self.config = cfg = config or WalkConfig()
        if policy is not None:
            policy.reset(route, plan)
        self.speech = SpeechChannel(queue=queue_speech)
        self.events: list[InstructionEvent] = []
        self.i = 0
        """Ticks walked."""
        self.pose: Pose = walker.pose
        self.estimate: Pose = localizer.update(sensors.read(0.0, self.pose, walker.distance_m))
        self.arrived = False
        self.finished = False
        """The walk has ended (:meth:`begin` returns None from then on)."""
        self._done_at = math.inf
        self._n_max = math.ceil(cfg.max_time_s / cfg.dt_s) + 1
        self._loc_every = max(1, round(cfg.localizer_period_s / cfg.dt_s))
        self._t: list[float] = []
        self._true: list[tuple[float, float, float, int]] = []
        self._est: list[tuple[float, float, float, int]] = []

    @property
    def t_s(self) -> float:
        """Time now [s]."""
        return self.i * self.config.dt_s

    # ------------------------------------------------------------------ one tick
    def at_goal(self, pose: Pose) -> bool:
        """``pose`` is within the arrival radius of the goal, on its floor."""
        g = self.route.goal
        return pose.floor == g.floor and (
            math.hypot(pose.x - g.x, pose.y - g.y) <= self.config.arrive_radius_m
        )

    def record(self) -> None:
        """Log the state now (once per tick; again is a no-op)."""
        if len(self._t) > self.i:
            return
        p, e = self.pose, self.estimate
        self._t.append(self.t_s)
        self._true.append((p.x, p.y, p.heading_rad, p.floor))
        self._est.append((e.x, e.y, e.heading_rad, e.floor))

    def begin(self) -> Observation | None:
        """Start a tick: log the state, end the walk when it is over (None), else the
        policy's observation."""
        if self.finished:
            return None
        if self.i >= self._n_max:
            self.finished = True
            return None
        cfg = self.config
        t = self.t_s
        self.record()
        if self.at_goal(self.pose):
            self.arrived = True
        if getattr(self.policy, "done", False) and self._done_at == math.inf:
            self._done_at = t
        if cfg.stop_when_done and (self.arrived or t >= self._done_at + cfg.after_done_s):
            self.finished = True
            return None
        return self.speech.observe(t, self.estimate)

    def advance(self, instructions: list[Instruction] | None = None) -> list[Instruction]:
        """End the tick: deliver ``instructions`` (through the speech channel), move the
        walker one ``dt_s`` and localize when due. Returns the utterances dropped."""
        started, dropped = self.speech.offer(self.t_s, instructions or [])
        self.events.extend(started)
        self.move([e.instruction for e in started])
        return dropped

    def advance_for(
        self, n_steps: int, instructions: list[Instruction] | None = None
    ) -> tuple[list[InstructionEvent], list[Instruction]]:
        """Deliver ``instructions`` now, then move up to ``n_steps`` ticks, logging each
        and stopping once arrived (an agent's step of several ticks). Returns the events
        started and the utterances dropped."""
        started, dropped = self.speech.offer(self.t_s, instructions or [])
        self.events.extend(started)
        heard = [e.instruction for e in started]
        for k in range(n_steps):
            if self.arrived:
                break
            self.move(heard if k == 0 else None)
            self.record()
            self.arrived = self.at_goal(self.pose)
        return started, dropped

    def move(self, heard: list[Instruction] | None = None) -> Pose:
        """Move the walker one ``dt_s`` hearing ``heard`` (already delivered), and
        localize when due."""
        cfg = self.config
        self.pose = self.walker.step(cfg.dt_s, heard or None)
        self.i += 1
        if self.i % self._loc_every == 0:
            frame = self.sensors.read(self.t_s, self.pose, self.walker.distance_m)
            self.estimate = self.localizer.update(frame)
        return self.pose

    def step(self) -> bool:
        """One tick with the walk's own policy; False once the walk has ended."""
        obs = self.begin()
        if obs is None:
            return False
        assert self.policy is not None, "a walk without a policy is advanced by its driver"
        self.advance(self.policy.act(obs))
        return True

    def run(self) -> WalkLog:
        """Walk to the end; the log with its metrics."""
        while self.step():
            pass
        return self.log()

    # ------------------------------------------------------------------ results
    def log(self) -> WalkLog:
        """The walk so far as a :class:`WalkLog` (with its metrics)."""
        log = WalkLog(
            np.array(self._t, dtype=float),
            np.array(self._true, dtype=float).reshape(-1, 4),
            np.array(self._est, dtype=float).reshape(-1, 4),
            list(self.events),
            self.arrived,
            self.route,
            getattr(self.policy, "name", "agent"),
        )
        log.metrics = walk_metrics(self.plan, log, self.walker)
        return log

    # ------------------------------------------------------------------ copies
    def copy(self, seed: np.random.SeedSequence | None = None) -> GuidedWalk:
        """An independent copy of the walk as it is now (walker, sensors, localizer,
        policy, speech, log); the plan, the route and the rasters are shared. With
        ``seed``, the copy's walker, sensors and localizer draw fresh noise from streams
        spawned from it (in that order), never the noise this walk will draw."""
        memo: dict[int, Any] = {id(self.plan): self.plan, id(self.route): self.route}
        for part in (self.walker, self.sensors, self.localizer):
            for v in vars(part).values():
                if _static(v):
                    memo[id(v)] = v
                elif isinstance(v, dict) and v and all(_static(u) for u in v.values()):
                    memo[id(v)] = v
        twin = copy.deepcopy(self, memo)
        if seed is not None:
            s_walker, s_sensors, s_loc = seed.spawn(3)
            twin.reseed(s_walker, s_sensors, s_loc)
        return twin

    def reseed(
        self,
        walker: np.random.SeedSequence,
        sensors: np.random.SeedSequence,
        localizer: np.random.SeedSequence,
    ) -> None:
        """New random streams for the walker, the sensors and the localizer."""
        parts: tuple[tuple[Any, np.random.SeedSequence], ...] = (
            (self.walker, walker),
            (self.sensors, sensors),
            (self.localizer, localizer),
        )
        for part, s in parts:
            if hasattr(part, "rng"):  # the walker's setter also drops its buffered draws
                part.rng = np.random.default_rng(s)


def _static(v: object) -> bool:
    """Shared, never-changing parts of a walk (maps, grids, rasters, lookup tables)."""
    name = type(v).__name__
    return name in _STATIC_TYPES or (isinstance(v, np.ndarray) and not v.flags.writeable)


_STATIC_TYPES = frozenset(
    {
        "FloorPlan",
        "Route",
        "_Grid",
        "FloorRaster",
        "_Connectors",
        "PathLossModel",
        "SensorConfig",
        "LocalizerConfig",
        "WalkerProfile",
        "CorridorGraph",
    }
)


def walk_metrics(plan: FloorPlan, log: WalkLog, walker: WalkerLike) -> dict[str, Any]:
    """The documented metrics of a guided walk.

    - ``duration_s``: simulated time until the end of the walk;
    - ``path_length_m``: distance the walker walked (true);
    - ``localization_error_mean_m``: mean planar distance between true and estimated
      position over samples where both are on the same floor (``floor_error_rate``: share of
      samples whose estimated floor is wrong);
    - ``n_instructions``: instruction events delivered (speech and vibrations;
      ``n_spoken`` the spoken ones);
    - ``arrived``: the walker came within the arrival radius of the goal;
    - ``max_deviation_m``: largest distance of the true position from the route on its
      floor; ``on_path_fraction``: share of samples within 1.5 m of the route.
    """
    same = log.true[:, 3] == log.est[:, 3]
    err = np.hypot(log.true[:, 0] - log.est[:, 0], log.true[:, 1] - log.est[:, 1])
    dev = route_deviation(log.route, log.true)
    return {
        "duration_s": round(float(log.t_s[-1]), 3),
        "path_length_m": round(float(walker.distance_m), 3),
        "localization_error_mean_m": round(float(err[same].mean()) if same.any() else math.nan, 4),
        "floor_error_rate": round(float(1.0 - same.mean()), 4),
        "n_instructions": len(log.events),
        "n_spoken": sum(not e.instruction.is_vibration for e in log.events),
        "arrived": bool(log.arrived),
        "max_deviation_m": round(float(np.nanmax(dev)) if np.isfinite(dev).any() else math.nan, 4),
        "on_path_fraction": round(float(np.mean(dev <= 1.5)), 4),
        "route_length_m": round(log.route.length_m, 3),
    }


def route_deviation(route: Route, poses: np.ndarray) -> np.ndarray:
    """Distance [m] of each pose (N x 4) from the route's polyline on the pose's floor."""
    out = np.full(len(poses), np.inf)
    pts, fl = route.points, route.point_floors
    for level in np.unique(poses[:, 3]).tolist():
        on = np.nonzero((fl[:-1] == level) & (fl[1:] == level))[0]
        if len(on) == 0:
            continue
        segs = [LineString([pts[k], pts[k + 1]]) for k in on if np.any(pts[k] != pts[k + 1])]
        if not segs:
            continue
        line = shapely.union_all(segs)
        sel = poses[:, 3] == level
        out[sel] = shapely.distance(line, shapely.points(poses[sel, 0], poses[sel, 1]))
    return out
