"""A Gymnasium environment: guide a simulated blind walker along a route with instructions.

:class:`NavigationEnv` runs the engine's guided walk (:class:`pingnav.engine.walk.GuidedWalk`)
with an agent in the policy's place: one :meth:`NavigationEnv.step` is one 0.5 s decision
(an index into :data:`~pingnav.mdp.vocabulary.PLANNER_VOCABULARY`), observed as the app
sees the walk (:data:`OBS_FIELDS`). ``docs/envs.md`` specifies the actions, the
observation, the reward, the episode's end and the seeding.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from pingnav.building.default import ROUTES, default_building
from pingnav.building.model import FloorPlan
from pingnav.building.route import Route, plan_route, wrap_angle
from pingnav.dynamics.spec import FeatureSpec, SurroundingsEncoder
from pingnav.engine.walk import GuidedWalk, WalkConfig, WalkLog
from pingnav.mdp.actions import Instruction, InstructionType
from pingnav.mdp.reward import RewardConfig, RouteReward, next_waypoint_index
from pingnav.mdp.state import Pose
from pingnav.mdp.vocabulary import PLANNER_VOCABULARY, instruction_of, next_floor, realize
from pingnav.planning.base import RouteTracker, TrackPoint
from pingnav.sensing.particle_filter import Localizer
from pingnav.sensing.phone import PhoneSensors, SensorConfig
from pingnav.walkers.profile import WalkerProfile, sample_profile
from pingnav.walkers.walker import Walker, shared_rasters

__all__ = ["OBS_FIELDS", "OBS_SIZE", "OFFSET_CLIP_M", "NavigationEnv"]

N_OBSTACLE_BINS = 24
OFFSET_CLIP_M = 50.0
"""The lateral offset is clipped to +- this [m] (and is this off the route's floors)."""

OBS_FIELDS: tuple[str, ...] = (
    "est_x",
    "est_y",
    "est_cos_heading",
    "est_sin_heading",
    "est_floor",
    "progress",
    "offset_m",
    "heading_error_rad",
    "waypoint_distance_m",
    "waypoint_cos_bearing",
    "waypoint_sin_bearing",
    "speaking",
    "speech_left_s",
    "since_instruction_s",
    *(f"obstacle_{i}" for i in range(N_OBSTACLE_BINS)),
)
"""Names of the observation's entries, in order (``docs/envs.md`` says what each is)."""
OBS_SIZE = len(OBS_FIELDS)

_FEATURES = FeatureSpec(surroundings="obstacles")
POSITION_BOUND_M = 10_000.0
"""Positions and distances in the observation are clipped to this size [m]."""
SPEECH_BOUND_S = 60.0
"""The time until the speech ends is clipped to this [s]."""


def _bounds(levels: tuple[int, ...], max_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The observation's bounds (finite: the entries are clipped to them)."""
    low = np.zeros(OBS_SIZE, dtype=np.float32)
    high = np.ones(OBS_SIZE, dtype=np.float32)
    idx = {n: i for i, n in enumerate(OBS_FIELDS)}

    def put(name: str, lo: float, hi: float) -> None:
        low[idx[name]], high[idx[name]] = lo, hi

    put("est_x", -POSITION_BOUND_M, POSITION_BOUND_M)
    put("est_y", -POSITION_BOUND_M, POSITION_BOUND_M)
    for n in ("est_cos_heading", "est_sin_heading", "waypoint_cos_bearing", "waypoint_sin_bearing"):
        put(n, -1.0, 1.0)
    put("est_floor", float(min(levels)), float(max(levels)))
    put("offset_m", -OFFSET_CLIP_M, OFFSET_CLIP_M)
    put("heading_error_rad", -math.pi, math.pi)
    put("waypoint_distance_m", 0.0, POSITION_BOUND_M)
    put("speech_left_s", 0.0, SPEECH_BOUND_S)
    put("since_instruction_s", 0.0, max_time_s)
    return low, high


class NavigationEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Guide a simulated walker along a route (``docs/envs.md`` specifies it).

    ``plan``: the building (default: the embedded one). ``route``: a route name (of
    ``routes``) or a planned :class:`Route` to always use; else each reset draws one of
    ``routes`` (default: :data:`~pingnav.building.default.ROUTES`, the default building's;
    name -> (start, goal) or a planned Route). ``profile``: the walker's profile to always
    use; else each reset draws one with ``sample_profile(rng, aid=aid, wide=wide)``.
    ``walk`` gives ``dt_s``, ``localizer_period_s`` and ``arrive_radius_m`` (its
    ``max_time_s`` is replaced by ``max_time_s``).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - Gymnasium's attribute

    def __init__(
        self,
        *,
        plan: FloorPlan | None = None,
        route: str | Route | None = None,
        routes: Mapping[str, tuple[str, str] | Route] | None = None,
        profile: WalkerProfile | None = None,
        wide: bool = False,
        aid: str = "cane",
        decision_period_s: float = 0.5,
        max_time_s: float = 600.0,
        walk: WalkConfig | None = None,
        reward_config: RewardConfig | None = None,
        sensor_config: SensorConfig | None = None,
        n_particles: int = 500,
        fill_forward_distance: bool = True,
        resync_waypoints: bool = True,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None:
            raise ValueError(f"NavigationEnv renders nothing (render_mode={render_mode!r})")
        self.plan: FloorPlan = plan if plan is not None else default_building()
        if routes is None:
            if plan is not None and not isinstance(route, Route):
                raise ValueError("a plan of one's own needs `routes` or a planned `route`")
            routes = ROUTES
        self._route_specs: dict[str, tuple[str, str] | Route] = dict(routes)
        self._routes: dict[str, Route] = {}
        self._rewards: dict[int, tuple[Route, RouteReward]] = {}
        self._fixed_route: Route | None = None
        self._fixed_name: str | None = None
        if isinstance(route, Route):
            self._fixed_route = route
        elif route is not None:
            self._fixed_name = self._check_name(route)
        if self._fixed_route is None and not self._route_specs:
            raise ValueError("no route to walk: give `route` or a non-empty `routes`")
        self.walk_config = replace(walk or WalkConfig(), max_time_s=float(max_time_s))
        dt = self.walk_config.dt_s
        self._n_sub = round(decision_period_s / dt)
        if self._n_sub < 1 or abs(self._n_sub * dt - decision_period_s) > 1e-9:
            raise ValueError(
                f"decision_period_s={decision_period_s} must be a positive multiple of dt_s={dt}"
            )
        self.decision_period_s = float(decision_period_s)
        self._loc_every = max(1, round(self.walk_config.localizer_period_s / dt))
        self.max_time_s = float(max_time_s)
        self.reward_config = reward_config or RewardConfig()
        self.sensor_config = sensor_config or SensorConfig()
        self.n_particles = int(n_particles)
        self.profile_fixed = profile
        self.wide = bool(wide)
        self.aid = aid
        self.fill_forward_distance = bool(fill_forward_distance)
        self.resync_waypoints = bool(resync_waypoints)
        self._rasters = shared_rasters(self.plan)
        self._encoder = SurroundingsEncoder.shared(self.plan, _FEATURES)
        low, high = _bounds(tuple(self.plan.levels), self.max_time_s)
        self._low, self._high = low, high
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Discrete(len(PLANNER_VOCABULARY))
        # set by reset()
        self.route: Route = self._fixed_route or self._planned(
            self._fixed_name or next(iter(self._route_specs))
        )
        self.route_name: str = self._fixed_name or ("custom" if self._fixed_route else "")
        self.profile: WalkerProfile | None = None
        self._walk: GuidedWalk | None = None
        self._ready = False

    # ------------------------------------------------------------------ the walk
    @property
    def _w(self) -> GuidedWalk:
        if self._walk is None:
            raise RuntimeError("call reset() first")
        return self._walk

    @property
    def walker(self) -> Walker | None:
        """The walker of the episode (None before the first reset)."""
        return None if self._walk is None else self._walk.walker  # type: ignore[return-value]

    @property
    def sensors(self) -> PhoneSensors | None:
        """The phone's sensors of the episode."""
        return None if self._walk is None else self._walk.sensors  # type: ignore[return-value]

    @property
    def localizer(self) -> Any:
        """The localizer of the episode (anything with ``update(frame) -> Pose``; may be
        replaced between steps)."""
        return None if self._walk is None else self._walk.localizer

    @localizer.setter
    def localizer(self, value: Any) -> None:
        if self._walk is None:
            raise RuntimeError("call reset() before replacing the localizer")
        self._walk.localizer = value

    # ------------------------------------------------------------------ routes
    def _check_name(self, name: str) -> str:
        if name not in self._route_specs:
            known = ", ".join(sorted(self._route_specs)) or "none"
            raise ValueError(f"unknown route {name!r} (known: {known})")
        return name

    def _planned(self, name: str) -> Route:
        r = self._routes.get(name)
        if r is None:
            spec = self._route_specs[self._check_name(name)]
            r = spec if isinstance(spec, Route) else plan_route(self.plan, *spec)
            self._routes[name] = r
        return r

    def _reward_of(self, route: Route) -> RouteReward:
        hit = self._rewards.get(id(route))
        if hit is not None and hit[0] is route:
            return hit[1]
        rr = RouteReward(route, self.plan, self.reward_config)
        self._rewards[id(route)] = (route, rr)
        return rr

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a walk. ``options`` may give ``route`` (a name of the routes, or a planned
        Route) and ``profile`` (a :class:`WalkerProfile`) for this episode."""
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = set(opts) - {"route", "profile"}
        if unknown:
            raise ValueError(f"unknown reset option(s): {', '.join(sorted(unknown))}")
        entropy = int(self.np_random.integers(0, 2**63 - 1))
        s_route, s_profile, s_walker, s_sensors, s_loc = np.random.SeedSequence(entropy).spawn(5)
        # the route
        r_opt = opts.get("route")
        if isinstance(r_opt, Route):
            route, name = r_opt, "custom"
        elif r_opt is not None:
            name = self._check_name(str(r_opt))
            route = self._planned(name)
        elif self._fixed_route is not None:
            route, name = self._fixed_route, "custom"
        elif self._fixed_name is not None:
            name = self._fixed_name
            route = self._planned(name)
        else:
            names = list(self._route_specs)
            name = names[int(np.random.default_rng(s_route).integers(len(names)))]
            route = self._planned(name)
        # the walker
        p_opt = opts.get("profile")
        if p_opt is not None and not isinstance(p_opt, WalkerProfile):
            raise TypeError(f"options['profile'] must be a WalkerProfile, not {type(p_opt)}")
        profile = p_opt or self.profile_fixed
        if profile is None:
            profile = sample_profile(np.random.default_rng(s_profile), aid=self.aid, wide=self.wide)
        x, y, floor, heading = route.pose_at(0.0)
        start = Pose(x, y, heading, floor)
        self.route, self.route_name, self.profile = route, name, profile
        walker = Walker(
            self.plan, profile, start, np.random.default_rng(s_walker), rasters=self._rasters
        )
        sensors = PhoneSensors(self.plan, self.sensor_config, np.random.default_rng(s_sensors))
        localizer = Localizer(
            self.plan,
            self.sensor_config,
            np.random.default_rng(s_loc),
            n_particles=self.n_particles,
            start=start,
        )
        self._walk = GuidedWalk(
            self.plan,
            route,
            walker,
            sensors,
            localizer,
            None,
            self.walk_config,
            queue_speech=False,
        )
        self._reward = self._reward_of(route)
        self._tracker = RouteTracker(route, self.plan)
        self._true_tracker = RouteTracker(route, self.plan)
        self._origin = (float(route.points[0][0]), float(route.points[0][1]))
        self._length = max(float(route.length_m), 1e-9)
        self._wp_at = np.array([w.at_m for w in route.waypoints], dtype=float)
        self._last_instruction_t = 0.0
        self._next_wp = 0
        walk = self._w
        walk.record()
        walk.arrived = walk.at_goal(walk.pose)
        self._tp = self._tracker.update(walk.estimate)
        self._true_tp = self._true_tracker.update(walk.pose)
        self._ready = True
        info = self._info(
            started=None, action=None, dropped=False, reward=0.0, reached=False, path=math.nan
        )
        return self._observe(), info

    def step(
        self, action: np.int64 | int | np.integer[Any]
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Speak ``action`` (an index into the planner's vocabulary; dropped while speech
        plays) and advance the walk by one decision period. Returns the observation, the
        reward, ``terminated`` (arrived), ``truncated`` (out of time) and ``info``."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        assert self.walker is not None and self.sensors is not None
        a = int(action)
        if not self.action_space.contains(np.int64(a)):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        walk = self._w
        t = walk.t_s
        asked = instruction_of(a)
        offered = [] if asked.type is InstructionType.NONE else [self._realize(asked)]
        events, drops = walk.advance_for(self._n_sub, offered)
        started: Instruction | None = events[0].instruction if events else None
        dropped = bool(drops)
        if started is not None:
            self._last_instruction_t = t
        t = walk.t_s
        pose = walk.pose
        self._tp = self._tracker.update(walk.estimate)
        self._true_tp = self._true_tracker.update(pose)
        k0 = self._next_wp
        reward, k = self._reward.step(pose.x, pose.y, pose.heading_rad, pose.floor, k0)
        reached = k > k0
        if self.resync_waypoints and self._true_tp.on_route_floor:
            behind = next_waypoint_index(
                self.route, self._true_tp.s_m - self.reward_config.waypoint_radius_m
            )
            k = max(k, behind)
        self._next_wp = k
        path = float(self._reward.path_distance(pose.x, pose.y, pose.floor))
        terminated = walk.arrived
        truncated = (not terminated) and t >= self.max_time_s - 1e-9
        info = self._info(
            started=started, action=a, dropped=dropped, reward=reward, reached=reached, path=path
        )
        return self._observe(), float(reward), terminated, truncated, info

    # ------------------------------------------------------------------ pieces
    def _at_goal(self, pose: Pose) -> bool:
        g = self.route.goal
        return pose.floor == g.floor and (
            math.hypot(pose.x - g.x, pose.y - g.y) <= self.walk_config.arrive_radius_m
        )

    def _realize(self, ins: Instruction) -> Instruction:
        """The instruction as spoken: forward with the distance left to the leg's end,
        the floor change with the route's next floor (``docs/envs.md``)."""
        tp = self._tp
        fill = self.fill_forward_distance and tp.on_route_floor
        return realize(
            ins,
            to_leg_end_m=float(tp.to_leg_end_m) if fill else None,
            floor=next_floor(self.route, self._w.estimate.floor, tp.s_m),
        )

    def _observe(self) -> np.ndarray:
        e = self._w.estimate
        tp: TrackPoint = self._tp
        t = self._w.t_s
        route = self.route
        obs = np.zeros(OBS_SIZE, dtype=np.float32)
        obs[0] = e.x - self._origin[0]
        obs[1] = e.y - self._origin[1]
        obs[2] = math.cos(e.heading_rad)
        obs[3] = math.sin(e.heading_rad)
        obs[4] = e.floor
        obs[5] = min(max(tp.s_m / self._length, 0.0), 1.0)
        off = tp.offset_m if math.isfinite(tp.offset_m) else OFFSET_CLIP_M
        obs[6] = min(max(off, -OFFSET_CLIP_M), OFFSET_CLIP_M)
        obs[7] = wrap_angle(tp.heading_error_rad)
        j = int(np.searchsorted(self._wp_at, tp.s_m - 1e-6, side="right"))
        if route.waypoints:
            w = route.waypoints[min(j, len(route.waypoints) - 1)]
            dx, dy = w.x - e.x, w.y - e.y
            dist = math.hypot(dx, dy)
            obs[8] = dist
            if dist > 1e-9:
                b = math.atan2(dy, dx) - e.heading_rad
                obs[9], obs[10] = math.cos(b), math.sin(b)
            else:
                obs[9], obs[10] = 1.0, 0.0
        else:  # pragma: no cover - planned routes always have the destination waypoint
            obs[9] = 1.0
        speech_end = self._w.speech.ends_s
        speaking = t < speech_end
        obs[11] = 1.0 if speaking else 0.0
        obs[12] = (speech_end - t) if speaking else 0.0
        obs[13] = t - self._last_instruction_t
        bins = self._encoder(
            np.array([e.x]), np.array([e.y]), np.array([e.heading_rad]), int(e.floor)
        )
        obs[14:] = bins[0]
        np.clip(obs, self._low, self._high, out=obs)
        return obs

    def _info(
        self,
        *,
        started: Instruction | None,
        action: int | None,
        dropped: bool,
        reward: float,
        reached: bool,
        path: float,
    ) -> dict[str, Any]:
        p, e = self._w.pose, self._w.estimate
        if math.isnan(path):
            path = float(self._reward.path_distance(p.x, p.y, p.floor))
        return {
            "t_s": self._w.t_s,
            "true_pose": _row(p),
            "estimate": _row(e),
            "action": action,
            "instruction": started,
            "dropped": dropped,
            "reward": float(reward),
            "reward_path": float(self._reward.path_reward(path)),
            "reward_path_distance_m": path,
            "reward_waypoint_reached": bool(reached),
            "next_waypoint": int(self._next_wp),
            "arrived": bool(self._w.arrived),
            "progress_m": float(self._true_tp.s_m),
            "progress": min(max(self._true_tp.s_m / self._length, 0.0), 1.0),
            "est_progress_m": float(self._tp.s_m),
            "route": self.route_name,
        }

    # ------------------------------------------------------------------ for drawing
    def walker_log(self) -> WalkLog:
        """The walk so far: true and estimated poses (x, y, heading, floor) every ``dt_s``
        and the instruction events, as a :class:`WalkLog` (with its metrics)."""
        if not self._ready:
            raise RuntimeError("call reset() before walker_log()")
        assert self.walker is not None
        return self._w.log()


def _row(p: Pose) -> tuple[float, float, float, int]:
    return (float(p.x), float(p.y), float(p.heading_rad), int(p.floor))
