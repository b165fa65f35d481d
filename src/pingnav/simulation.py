"""A guided walk: a walker on a route under a policy, with the localizer in the loop.

The loop, every ``dt_s`` (0.1 s): the walker moves (hearing the instructions that start
now); every ``localizer_period_s`` the phone's sensors are read and the localizer updates
its estimate; the policy sees only the estimate (and whether speech is still playing) and
may start instructions. Speech does not overlap: an utterance asked for while one plays
waits for it to end; vibrations start at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import shapely
from shapely.geometry import LineString

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.mdp.actions import Instruction
from pingnav.mdp.state import Pose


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


class PolicyLike(Protocol):
    name: str

    def reset(self, route: Route, plan: FloorPlan) -> None: ...
    def act(self, obs: Any) -> list[Instruction]: ...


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


@dataclass(frozen=True)
class InstructionEvent:
    """An instruction as it was delivered: when it started and ended [s]."""

    onset_s: float
    end_s: float
    instruction: Instruction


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


def run_guided_walk(
    plan: FloorPlan,
    route: Route,
    walker: WalkerLike,
    policy: PolicyLike,
    sensors: SensorsLike,
    localizer: LocalizerLike,
    config: WalkConfig | None = None,
) -> WalkLog:
    """Run one guided walk to the end (arrival, the policy done, or the time limit)."""
    from pingnav.planning.base import Observation

    cfg = config or WalkConfig()
    policy.reset(route, plan)
    n_max = math.ceil(cfg.max_time_s / cfg.dt_s) + 1
    ts = np.empty(n_max)
    true = np.empty((n_max, 4))
    est = np.empty((n_max, 4))
    events: list[InstructionEvent] = []
    queue: list[Instruction] = []
    speech_end = -math.inf
    pose = walker.pose
    estimate = localizer.update(sensors.read(0.0, pose, walker.distance_m))
    goal = route.goal
    loc_every = max(1, round(cfg.localizer_period_s / cfg.dt_s))
    arrived = False
    done_at = math.inf
    t = 0.0
    i = 0
    for i in range(n_max):
        t = i * cfg.dt_s
        ts[i] = t
        true[i] = (pose.x, pose.y, pose.heading_rad, pose.floor)
        est[i] = (estimate.x, estimate.y, estimate.heading_rad, estimate.floor)
        if (
            pose.floor == goal.floor
            and math.hypot(pose.x - goal.x, pose.y - goal.y) <= cfg.arrive_radius_m
        ):
            arrived = True
        if getattr(policy, "done", False) and done_at == math.inf:
            done_at = t
        if cfg.stop_when_done and (arrived or t >= done_at + cfg.after_done_s):
            break
        speaking = t < speech_end
        obs = Observation(t_s=t, estimate=estimate, speaking=speaking, speech_ends_s=speech_end)
        starting: list[Instruction] = []
        for ins in [*queue, *policy.act(obs)]:
            if ins.is_vibration:
                starting.append(ins)
                events.append(InstructionEvent(t, t + ins.duration_s(), ins))
            elif t >= speech_end:
                starting.append(ins)
                speech_end = t + ins.duration_s()
                events.append(InstructionEvent(t, speech_end, ins))
            elif ins not in queue:
                queue.append(ins)
        queue = [q for q in queue if q not in starting]
        pose = walker.step(cfg.dt_s, starting or None)
        if (i + 1) % loc_every == 0:
            estimate = localizer.update(sensors.read(t + cfg.dt_s, pose, walker.distance_m))
    n = i + 1
    log = WalkLog(
        ts[:n].copy(), true[:n].copy(), est[:n].copy(), events, arrived, route, policy.name
    )
    log.metrics = walk_metrics(plan, log, walker)
    return log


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
