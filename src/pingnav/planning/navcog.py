"""NavCog3's fixed rule policy: the static baseline of the paper.

The rules and numbers are those of ``navcog3-rules.md`` (NavCog3's ``NavNavigator.m``);
every number is a field of :class:`NavCogConfig`. At each localization update the policy
projects the estimate onto the route (:class:`~pingnav.planning.base.RouteTracker`) and
walks a small state machine over the route's steps (legs to walk, floor changes to ride):

- start of a leg (route start, after a ride, after a re-route): a heading error over
  ``change_heading_deg`` asks for a turn first ("turn around" over ``turn_around_deg``,
  "turn left/right" over ``turn_side_deg``, else "bear left/right" as a slight turn), and
  the leg starts once the error is under ``adjust_heading_margin_deg`` (a heading-reached
  vibration);
- "Proceed N meters[, and <turn>]" (``<destination> is in N meters`` on the last leg);
- the countdown "N meters" at marks ``floor((d - 7) / 15) * 15``, spoken when the
  remaining distance d falls below mark + 2 and the mark is above 2;
- "Approaching" when d < min(6 + max((v - 1) * 2, 0), L / 2) and the heading error is
  under 45 deg (3 m on escalator/stair legs; none on legs shorter than 6 m);
- the turn command when d < max(min(2 v, L / 4), 0.6) (2 m on escalator/stair legs): a
  turn-onset vibration and the turn's speech; the next leg starts when the heading error
  to it is under 20 deg (a heading-reached vibration);
- at a floor change the same distance triggers "Take the elevator to floor N"; the next
  leg starts when the estimate appears on floor N;
- points of interest, landmarks and obstacles within 4 m ahead on the leg, at most once
  per 20 s each; veering corrections; re-routing when off the route;
- the wrong way (BACK_DETECTION): more than ``back_detection_m`` back from the furthest
  progress along the route, heading more than ``back_detection_heading_deg`` off the route
  at the walker's position (near a corner, off the previous leg's direction too) for
  ``back_detection_s``: "Make a u-turn" (TURN 180, counted in
  :attr:`NavCogPolicy.wrong_ways`), also instead of a turn awaited; facing the route
  again, "Proceed N meters[, and <turn>]";
- walking back onto an earlier leg (the tracker back on it, more than ``back_leg_m``
  behind the current leg's start, not heading along the current leg): the navigation steps
  back to that leg, so the turn it missed is approached and commanded again; a walker
  facing the wrong way there is left to the wrong-way rule, any other one is checked for
  its heading and told to proceed;
- REPEAT_ACTION: a turn or heading request not followed is repeated every
  ``repeat_action_s``; walking a leg, after ``repeat_action_s`` with neither speech nor
  progress (``progress_m`` along the route) "Proceed N meters[, and <turn>]" is repeated,
  or the heading asked for when it is more than ``change_heading_deg`` off (rides are
  left alone: waiting for and riding the elevator does not show in the estimate);
- arrival within ``arrival_distance_m`` of the goal along the route: "You have arrived"
  and :attr:`NavCogPolicy.done`.

As in NavCog, an update raises at most one of these events (checked in the order: heading
request or turn awaited, proceed, wrong way, arrival / turn / floor change, approaching,
countdown, landmarks, veering, repeat for want of progress); "approaching" is not given on
the last leg (the destination's distance and the arrival message cover it).

Speech never overlaps: while an utterance plays (``obs.speaking``, or the policy's own
estimate of when its last utterance ends, by :meth:`Instruction.duration_s`) only
vibrations are emitted. Speech that comes up meanwhile waits in a short queue ordered by
priority (:attr:`NavCogPolicy.queue_size` messages; lower ones beyond it are dropped, as
are repeats of what is already waiting); low-priority messages (approaching, countdown,
landmarks, veering) go stale after ``stale_after_s``, and every
waiting message is dropped when the navigation step it belongs to is over (a turn made, a
floor reached, a re-route). Priorities, high to low: arrival, re-route notice, turn /
floor change, heading request, proceed, approaching, countdown, veering, landmarks. A
landmark counts as announced only once it is actually spoken.

The policy is deterministic: no randomness, and its state depends only on the
observations since :meth:`NavCogPolicy.reset`.
"""

from __future__ import annotations

import math
from collections import deque

from pingnav.building.graph import CorridorGraph, Endpoint
from pingnav.building.model import FloorPlan, LinkKind
from pingnav.building.route import FloorChange, Route, plan_route, wrap_angle
from pingnav.errors import NoRoute, RouteError
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.planning.base import Leg, Observation, RouteTracker, TrackPoint
from pingnav.planning.navcog_config import DEFAULT_CONFIG, NavCogConfig
from pingnav.planning.navcog_route import destination_name, route_items
from pingnav.planning.navcog_speech import (
    P_ACTION,
    P_APPROACHING,
    P_ARRIVAL,
    P_COUNTDOWN,
    P_HEADING,
    P_POI,
    P_PROCEED,
    P_REROUTE,
    P_VEER,
    STALE_BELOW,
    VIB_ONSET,
    VIB_REACHED,
    SpeechEvent,
    same_message,
)

__all__ = ["DEFAULT_CONFIG", "NavCogConfig", "NavCogPolicy"]

_RAD = math.pi / 180.0


class NavCogPolicy:
    """NavCog3's rule policy (see the module docstring); implements
    :class:`~pingnav.planning.base.Policy`.

    After :meth:`reset`, call :meth:`act` at every localization update (about 10 Hz).
    :attr:`done` turns true when "You have arrived" is emitted; :attr:`route` is the route
    followed (a new one after each re-route, :attr:`reroutes` counts them).
    """

    name = "navcog"
    queue_size = 3
    """Speech messages that may wait while an utterance plays (more are dropped)."""

    def __init__(self, config: NavCogConfig = DEFAULT_CONFIG) -> None:
        self.config = config
        self._plan: FloorPlan | None = None
        self._route: Route | None = None
        self._graph: CorridorGraph | None = None
        self._speeds: deque[tuple[float, float, float, int]] = deque(
            maxlen=max(int(config.speed_window), 1) + 1
        )
        self._step_i = -1
        self.done = False
        """True once "You have arrived" has been emitted."""
        self.reroutes = 0
        """Re-routes since :meth:`reset`."""
        self.wrong_ways = 0
        """Wrong-way detections ("turn around") since :meth:`reset`."""
        self.speed_mps = 0.0
        """The walking speed estimate of the last update [m/s]."""

    # ------------------------------------------------------------------ public API
    @property
    def route(self) -> Route:
        """The route being followed."""
        if self._route is None:
            raise RuntimeError("NavCogPolicy.reset(route, plan) was not called")
        return self._route

    @property
    def tracker(self) -> RouteTracker:
        """The route tracker of the route being followed."""
        if self._route is None:
            raise RuntimeError("NavCogPolicy.reset(route, plan) was not called")
        return self._tracker

    @property
    def step_index(self) -> int:
        """Index of the current step in ``tracker.steps`` (-1 before the first update)."""
        return self._step_i

    def reset(self, route: Route, plan: FloorPlan) -> None:
        """Start guiding along ``route``; the goal is kept across re-routes."""
        self._plan = plan
        self._graph = None
        self._goal: Endpoint = route.goal
        self._dest_name = destination_name(plan, route)
        self._poi_last: dict[str, float] = {}
        """Per landmark key: when it was last announced [s]."""
        self._poi_near: set[str] = set()
        """Landmarks announced and not left since (farther than the announce distance)."""
        self._speeds.clear()
        self._speech_end = -math.inf
        self._said_t = -math.inf
        """Onset of the policy's last utterance [s]."""
        self._queue: list[SpeechEvent] = []
        self._veer_last = -math.inf
        self._last_reroute = -math.inf
        self._off_since: float | None = None
        self._gen = 0
        self.done = False
        self.reroutes = 0
        self.wrong_ways = 0
        self.speed_mps = 0.0
        self._arrival_queued = False
        self._load(route)

    def act(self, obs: Observation) -> list[Instruction]:
        """Instructions to start at this update, in order (vibrations first)."""
        if self.done or self._route is None:
            return []
        out: list[Instruction] = []
        events: list[SpeechEvent] = []
        t = obs.t_s
        e = obs.estimate
        v = self._update_speed(t, e)
        if not self._arrival_queued:
            tp = self._tracker.update(e)
            if self._step_i < 0:
                self._start(t, e, tp, out, events)
            else:
                self._update_step(t, e, tp, v, out, events)
        return self._emit(t, obs.speaking, out, events)

    def fork(self) -> NavCogPolicy:
        """A copy that goes on on its own from here (the route's static tables shared):
        what a planner runs ahead on predicted estimates (every decision of an MPC
        agent). A shallow copy whose containers are copied (the speed window, the
        landmark memory, the speech queue: their items are immutable or never changed in
        place) and whose route tracker is forked; the same as a deep copy that shares the
        plan, the route and its tables, at a fraction of its cost."""
        import copy

        twin = copy.copy(self)
        static: set[int] = set()
        if self._route is not None:
            static = {id(self._steps), id(self._leg_step), id(self._items)}
            twin._tracker = self._tracker.fork()
        for k, v in vars(self).items():
            if isinstance(v, list | dict | set | deque) and id(v) not in static:
                setattr(twin, k, copy.copy(v))
        return twin

    # ------------------------------------------------------------------ route set-up
    def _load(self, route: Route) -> None:
        assert self._plan is not None
        c = self.config
        self._route = route
        self._tracker = RouteTracker(
            route, self._plan, back_leg_m=c.back_leg_m, back_margin_m=c.back_leg_margin_m
        )
        self._steps = self._tracker.steps
        self._leg_step = [i for i, st in enumerate(self._steps) if isinstance(st, Leg)]
        """Per leg index, its index in ``_steps``."""
        self._first_step = 0
        self._items = route_items(self._plan, route, self._tracker, c)
        self._step_i = -1
        self._new_step_state()

    def _new_step_state(self) -> None:
        self._gen += 1
        self._activated = False
        self._approached = False
        self._mark = 0.0
        self._waiting_turn = False
        self._bearing = False
        self._check_heading = False
        self._cmd: Instruction | None = None
        self._cmd_vibrate = False
        self._cmd_t = -math.inf
        self._max_s = -math.inf
        """Furthest progress along the route since the leg started [m]."""
        self._wrong_since: float | None = None
        """Since when the heading has been more than ``back_detection_heading_deg`` off."""
        self._prog_s = -math.inf
        self._prog_t = -math.inf
        """Progress mark (``progress_m`` steps) and when it was last passed [s]."""
        self._stall_t = -math.inf
        """When the last repeat for want of progress was asked for [s]."""

    def _start(
        self, t: float, e: Pose, tp: TrackPoint, out: list[Instruction], ev: list[SpeechEvent]
    ) -> None:
        first = 0
        steps = self._steps
        if (
            len(steps) > 1
            and isinstance(steps[0], Leg)
            and isinstance(steps[1], Leg)
            and steps[0].turn is not None
            and steps[0].length_m < self.config.ignore_first_leg_m
        ):
            first = 1
        self._first_step = first
        self._enter(first, t, e, tp, out, ev, after_turn=False)

    def _enter(
        self,
        i: int,
        t: float,
        e: Pose,
        tp: TrackPoint,
        out: list[Instruction],
        ev: list[SpeechEvent],
        *,
        after_turn: bool,
    ) -> None:
        """Begin step ``i``: announce a ride, or start a leg (checking the heading first
        unless the leg follows a completed turn)."""
        self._step_i = i
        self._new_step_state()
        if i >= len(self._steps):
            self._arrive(t, ev)
            return
        step = self._steps[i]
        if isinstance(step, FloorChange):
            to = step.to_floor
            subject = (
                "" if step.via is LinkKind.ELEVATOR else f"Take the {step.via.value} to floor {to}"
            )
            self._say(
                ev,
                t,
                P_ACTION,
                Instruction(InstructionType.INFORMATION, subject=subject, floor=to),
            )
            return
        if after_turn:
            self._activate(step, t, tp, ev)
        else:
            self._check_heading = True
            self._walk(step, t, e, tp, 0.0, out, ev)

    # ------------------------------------------------------------------ per update
    def _update_step(
        self,
        t: float,
        e: Pose,
        tp: TrackPoint,
        v: float,
        out: list[Instruction],
        ev: list[SpeechEvent],
    ) -> None:
        step = self._steps[self._step_i] if self._step_i < len(self._steps) else None
        if step is None:
            self._arrive(t, ev)
        elif isinstance(step, FloorChange):
            self._ride(step, t, e, tp, out, ev)
        else:
            self._walk(step, t, e, tp, v, out, ev)

    def _ride(
        self,
        fc: FloorChange,
        t: float,
        e: Pose,
        tp: TrackPoint,
        out: list[Instruction],
        ev: list[SpeechEvent],
    ) -> None:
        if e.floor == fc.to_floor:
            self._enter(self._step_i + 1, t, e, tp, out, ev, after_turn=False)
        elif e.floor == fc.from_floor and tp.distance_m > self.config.reroute_m:
            self._off_route(t, e, out, ev)
        else:  # waiting for the ride, or riding past other floors
            self._off_since = None

    def _walk(
        self,
        leg: Leg,
        t: float,
        e: Pose,
        tp: TrackPoint,
        v: float,
        out: list[Instruction],
        ev: list[SpeechEvent],
    ) -> None:
        c = self.config
        if not tp.on_route_floor or e.floor != leg.floor or tp.distance_m > c.reroute_m:
            self._off_route(t, e, out, ev)
            return
        self._off_since = None
        if tp.leg < leg.index and self._goes_back_to(tp, leg, e):
            leg = self._step_back(tp.leg, tp)
        s = tp.s_m
        d = leg.end_m - s
        on_leg = tp.leg == leg.index
        if on_leg:
            err = tp.heading_error_rad
        else:
            h = leg.heading_start_rad if tp.leg < leg.index else leg.heading_end_rad
            err = wrap_angle(e.heading_rad - h)
        abs_err = abs(err) / _RAD
        # the heading against the route at the walker's position, for the wrong-way rule
        if self._facing_back(e, tp):
            if self._wrong_since is None:
                self._wrong_since = t
        else:
            self._wrong_since = None
        if self._check_heading:
            self._check_heading = False
            if abs_err > c.change_heading_deg:
                self._request_heading(err, t, ev)
                return
            self._activate(leg, t, tp, ev)
            return
        if self._bearing:
            if abs_err < c.adjust_heading_margin_deg:
                out.append(VIB_REACHED)
                self._bearing = False
                self._cmd = None
                self._activate(leg, t, tp, ev)
            else:
                self._repeat(t, out, ev, err)
            return
        if self._activated:
            if s > self._max_s:
                self._max_s = s
            if s >= self._prog_s + c.progress_m:
                self._prog_s = s
                self._prog_t = t
        if self._waiting_turn:
            nh = leg.next_heading_rad if leg.next_heading_rad is not None else tp.route_heading_rad
            if abs(wrap_angle(e.heading_rad - nh)) / _RAD < c.adjust_heading_margin_deg:
                out.append(VIB_REACHED)
                self._enter(self._step_i + 1, t, e, tp, out, ev, after_turn=True)
            elif (
                s >= leg.end_m + c.skip_turn_after_m
                and tp.leg > leg.index
                and abs(tp.heading_error_rad) / _RAD < c.approaching_heading_deg
            ):
                self._enter(self._step_i + 1, t, e, tp, out, ev, after_turn=True)
            elif self._wrong_way(t, s, on_leg):  # walked back along the leg instead of turning
                self._waiting_turn = False
                self._approached = False
                self._turn_around(err, t, ev)
            else:
                self._repeat(t, out, ev, err)
            return
        if not self._activated:
            if tp.distance_m < c.off_route_m:
                self._activate(leg, t, tp, ev)
            return
        if self._wrong_way(t, s, on_leg):
            self._turn_around(err, t, ev)
            return
        length = leg.length_m
        if leg.is_last:
            if d < c.arrival_distance_m:
                self._arrive(t, ev)
                return
        else:
            if leg.on_connector:
                turn_at = c.connector_turn_m
            else:
                turn_at = max(min(c.turn_lead_s * v, length / 4.0), c.min_turn_distance_m)
            if d < turn_at:
                self._approached = True
                self._mark = 0.0
                if leg.turn is None:  # a floor change (or, defensively, nothing) follows
                    self._enter(self._step_i + 1, t, e, tp, out, ev, after_turn=True)
                    return
                out.append(VIB_ONSET)
                cmd = Instruction.turn(leg.turn.angle_deg, style="navcog")
                self._waiting_turn = True
                self._cmd, self._cmd_vibrate, self._cmd_t = cmd, True, t
                self._say(ev, t, P_ACTION, cmd)
                return
            if not self._approached and length >= c.no_approaching_distance_m:
                if leg.on_connector:
                    approach_at = c.connector_approaching_m
                else:
                    extra = max((v - 1.0) * c.approaching_speed_gain_s, 0.0)
                    approach_at = min(c.approaching_distance_m + extra, length / 2.0)
                if d < approach_at and abs_err < c.approaching_heading_deg:
                    self._approached = True
                    turn = leg.turn
                    direction = (
                        Direction.NONE
                        if turn is None
                        else (Direction.LEFT if turn.angle_deg > 0 else Direction.RIGHT)
                    )
                    self._say(
                        ev, t, P_APPROACHING, Instruction(InstructionType.APPROACHING, direction)
                    )
                    return
        # countdown
        if self._mark > c.approached_distance_m and d < self._mark + c.approached_distance_m:
            self._say(
                ev,
                t,
                P_COUNTDOWN,
                Instruction(InstructionType.FORWARD, Direction.AHEAD, self._mark),
            )
            self._mark = self._next_mark(d)
            return
        if self._announce(leg, t, e, s, ev):
            return
        if self._veer(t, tp, out, ev):
            return
        self._stalled(leg, t, s, err, ev)

    # ------------------------------------------------------------------ rules
    def _next_mark(self, d: float) -> float:
        c = self.config
        return (
            math.floor((d - c.countdown_skip_m) / c.countdown_interval_m) * c.countdown_interval_m
        )

    def _activate(self, leg: Leg, t: float, tp: TrackPoint, ev: list[SpeechEvent]) -> None:
        """Start walking ``leg``: "Proceed N meters[, and <turn>]" (or the destination's
        distance on the last leg) and the first countdown mark."""
        self._activated = True
        s = max(tp.s_m, leg.start_m) if tp.on_route_floor else leg.start_m
        d = max(leg.end_m - s, 0.0)
        self._say(ev, t, P_PROCEED, self._proceed(leg, d))
        self._mark = self._next_mark(d)
        self._max_s = s
        self._prog_s, self._prog_t = s, t

    def _proceed(self, leg: Leg, d: float) -> Instruction:
        """ "Proceed N meters[, and <turn>]" for ``d`` metres left of ``leg`` (on the last
        leg "<destination> is in N meters")."""
        c = self.config
        if leg.is_last:
            return Instruction(InstructionType.POI_DISTANCE, amount=d, subject=self._dest_name)
        then = None
        if leg.turn is not None and c.no_andturn_distance_m < d < c.max_andturn_distance_m:
            then = Instruction.turn(leg.turn.angle_deg, style="navcog")
        return Instruction(InstructionType.FORWARD, Direction.AHEAD, d, then=then)

    def heading_instruction(self, err: float) -> Instruction:
        """A turn towards the route's heading (``err`` = estimate - route, rad)."""
        c = self.config
        a = abs(err) / _RAD
        direction = Direction.RIGHT if err > 0 else Direction.LEFT
        if a > c.turn_around_deg:
            return Instruction(InstructionType.TURN, direction, 180.0)
        if a > c.turn_side_deg:
            return Instruction(InstructionType.TURN, direction, 90.0)
        return Instruction(InstructionType.SLIGHT_TURN, direction, a)

    def _request_heading(
        self, err: float, t: float, ev: list[SpeechEvent], cmd: Instruction | None = None
    ) -> None:
        """Ask for a turn towards the route's heading (``err`` = estimate - route, rad), or
        for ``cmd``; the leg goes on once the heading error is under the margin."""
        if cmd is None:
            cmd = self.heading_instruction(err)
        self._bearing = True
        self._cmd, self._cmd_vibrate, self._cmd_t = cmd, False, t
        self._say(ev, t, P_HEADING, cmd)

    def _repeat(
        self, t: float, out: list[Instruction], ev: list[SpeechEvent], err: float | None = None
    ) -> None:
        """Repeat the pending command after ``repeat_action_s``: a turn as it was, a heading
        request as the heading error ``err`` now asks."""
        if self._cmd is not None and t - self._cmd_t >= self.config.repeat_action_s:
            if self._cmd_vibrate:
                out.append(VIB_ONSET)
            elif err is not None:
                self._cmd = self.heading_instruction(err)
            self._cmd_t = t
            self._say(ev, t, P_ACTION if self._cmd_vibrate else P_HEADING, self._cmd)

    def _wrong_way(self, t: float, s: float, on_leg: bool) -> bool:
        """BACK_DETECTION: more than ``back_detection_m`` back from the furthest progress,
        heading more than ``back_detection_heading_deg`` off the route for at least
        ``back_detection_s`` (``on_leg``: the tracker is on the current step's leg)."""
        c = self.config
        since = self._wrong_since
        return (
            on_leg
            and since is not None
            and t - since >= c.back_detection_s - 1e-9
            and self._max_s - s > c.back_detection_m
        )

    def _facing_back(self, e: Pose, tp: TrackPoint) -> bool:
        """Heading more than ``back_detection_heading_deg`` off the route at the walker's
        position (the tracker's leg). Within ``back_leg_m`` of that leg's start (the
        corner, where the estimate cannot tell the legs apart) the previous leg's direction
        counts too."""
        c = self.config
        lim = c.back_detection_heading_deg
        if abs(tp.heading_error_rad) / _RAD > lim:
            return True
        k = tp.leg
        if k <= 0 or self._leg_step[k - 1] < self._first_step:
            return False
        legs = self._tracker.legs
        if tp.s_m > legs[k].start_m + c.back_leg_m or legs[k - 1].part != legs[k].part:
            return False
        return abs(wrap_angle(e.heading_rad - legs[k - 1].heading_end_rad)) / _RAD > lim

    def _turn_around(self, err: float, t: float, ev: list[SpeechEvent]) -> None:
        """The wrong way: "turn around" (TURN 180 deg, to the side ``err`` asks); the leg
        goes on ("Proceed ...") once the walker faces the route."""
        self.wrong_ways += 1
        self._wrong_since = None
        direction = Direction.RIGHT if err > 0 else Direction.LEFT
        self._request_heading(err, t, ev, Instruction(InstructionType.TURN, direction, 180.0))

    def _goes_back_to(self, tp: TrackPoint, leg: Leg, e: Pose) -> bool:
        """The tracker is on an earlier leg than ``leg``, the current step: step back to it
        when the walker is clearly back there (more than ``back_leg_m`` behind ``leg``'s
        start; not so at a corner the tracker has not left yet), unless that leg is before
        the first announced one or the walker heads along ``leg`` (the estimate lagging
        behind a turn just made)."""
        c = self.config
        j = tp.leg
        if self._check_heading or self._leg_step[j] < self._first_step:
            return False
        if leg.start_m - tp.s_m <= c.back_leg_m:
            return False
        if self._tracker.legs[j].part != leg.part:  # pragma: no cover - tracker keeps parts
            return False
        off = abs(wrap_angle(e.heading_rad - leg.heading_start_rad)) / _RAD
        return off > c.step_back_heading_deg

    def _step_back(self, j: int, tp: TrackPoint) -> Leg:
        """Make the earlier leg ``j`` the current step again, its end turn still to make.

        The furthest progress, the wrong-way and progress timers and a pending heading
        request carry over (so the wrong-way rule measures from where the walker turned
        back); a walker facing the wrong way is left to that rule, any other one is checked
        for its heading and told to proceed (at this update)."""
        keep = (
            self._max_s,
            self._wrong_since,
            self._prog_s,
            self._prog_t,
            self._stall_t,
            self._bearing,
            self._cmd,
            self._cmd_t,
        )
        self._step_i = self._leg_step[j]
        self._new_step_state()  # (drops what the later step had waiting)
        (
            self._max_s,
            self._wrong_since,
            self._prog_s,
            self._prog_t,
            self._stall_t,
            self._bearing,
            self._cmd,
            self._cmd_t,
        ) = keep
        self._activated = True
        if not self._bearing:  # (a turn command of the later step is over)
            self._cmd, self._cmd_t = None, -math.inf
            behind = abs(tp.heading_error_rad) / _RAD > self.config.back_detection_heading_deg
            self._check_heading = not behind
        return self._tracker.legs[j]

    def _stalled(self, leg: Leg, t: float, s: float, err: float, ev: list[SpeechEvent]) -> None:
        """REPEAT_ACTION while walking a leg: after ``repeat_action_s`` without speech or
        progress, repeat "Proceed N meters" (or ask for the heading when it is off)."""
        c = self.config
        quiet = max(self._prog_t, self._said_t, self._stall_t)
        if t - quiet < c.repeat_action_s - 1e-9:
            return
        self._stall_t = t
        if abs(err) / _RAD > c.change_heading_deg:
            self._request_heading(err, t, ev)
        else:
            self._say(ev, t, P_PROCEED, self._proceed(leg, max(leg.end_m - s, 0.0)))

    def _arrive(self, t: float, ev: list[SpeechEvent]) -> None:
        if not self._arrival_queued:
            self._arrival_queued = True
            instr = Instruction(InstructionType.INFORMATION, subject="You have arrived")
            self._say(ev, t, P_ARRIVAL, instr, key="arrival")

    def _announce(self, leg: Leg, t: float, e: Pose, s: float, ev: list[SpeechEvent]) -> bool:
        """Landmarks and obstacles within reach ahead on ``leg``; one per update."""
        items = self._items[leg.index]
        if not items:
            return False
        c = self.config
        reach = c.poi_announce_distance_m
        near = self._poi_near
        found = False
        for it in items:
            ahead = it.at_m - s
            if 0.0 <= ahead <= reach:
                if found or it.key in near:
                    continue
                if t - self._poi_last.get(it.key, -math.inf) < c.poi_announce_interval_s:
                    continue
                if not it.near_end_ok and leg.end_m - it.at_m < reach:
                    continue
                rel = wrap_angle(math.atan2(it.y - e.y, it.x - e.x) - e.heading_rad) / _RAD
                if rel > c.poi_side_deg:
                    direction = Direction.LEFT
                elif rel < -c.poi_side_deg:
                    direction = Direction.RIGHT
                else:
                    direction = Direction.AHEAD
                instr = Instruction(it.type, direction, subject=it.subject)
                self._say(ev, t, P_POI, instr, key=it.key)
                found = True
            elif ahead < -reach or ahead > reach:
                near.discard(it.key)  # left behind: may be announced again after the interval
        return found

    def _veer(
        self, t: float, tp: TrackPoint, out: list[Instruction], ev: list[SpeechEvent]
    ) -> bool:
        """A veering correction when due (True when given)."""
        c = self.config
        if t - self._veer_last < c.veer_interval_s:
            return False
        width = c.veer_narrow_width_m if tp.width_m < c.veer_narrow_link_m else c.veer_width_m
        off = tp.offset_m
        if abs(off) <= c.veer_offset_ratio * width:
            return False
        err = tp.heading_error_rad / _RAD
        if not (c.veer_heading_min_deg <= abs(err) <= c.veer_heading_max_deg):
            return False
        if (err > 0.0) != (off > 0.0):  # already heading back towards the route
            return False
        self._veer_last = t
        out.append(VIB_ONSET)
        direction = Direction.RIGHT if off > 0.0 else Direction.LEFT
        amount = min(abs(err), c.veer_amount_max_deg)
        self._say(ev, t, P_VEER, Instruction(InstructionType.SLIGHT_TURN, direction, amount))
        return True

    def _off_route(self, t: float, e: Pose, out: list[Instruction], ev: list[SpeechEvent]) -> None:
        """Re-plan from the estimate once it has been off the route long enough."""
        c = self.config
        if self._off_since is None:
            self._off_since = t
        if (
            t - self._off_since < c.reroute_delay_s
            or t - self._last_reroute < c.off_route_interval_s
        ):
            return
        self._last_reroute = t
        route = self._replan(e)
        if route is None:
            return
        self.reroutes += 1
        self._off_since = None
        self._load(route)
        tp = self._tracker.update(e)
        self._start(t, e, tp, out, ev)
        if c.announce_reroute:  # after _start: it belongs to the new route's first step
            notice = Instruction(InstructionType.INFORMATION, subject="Rerouting")
            self._say(ev, t, P_REROUTE, notice)

    def _replan(self, e: Pose) -> Route | None:
        """A route from the estimate to the goal: ``plan_route(plan, "x,y,floor", goal)``;
        an estimate inside a wall is snapped to the nearest corridor instead."""
        assert self._plan is not None
        if self._graph is None:
            self._graph = CorridorGraph(self._plan)
        spec = f"{e.x},{e.y},{e.floor}"
        try:
            return plan_route(self._graph, spec, self._goal)
        except NoRoute:
            return None
        except RouteError:
            pass
        try:
            start = self._graph.snap(e.x, e.y, e.floor, spec=spec, check_free=False)
            return plan_route(self._graph, start, self._goal)
        except RouteError:
            return None

    # ------------------------------------------------------------------ speech
    def _say(
        self, ev: list[SpeechEvent], t: float, priority: int, instr: Instruction, key: str = ""
    ) -> None:
        expires = t + self.config.stale_after_s if priority < STALE_BELOW else math.inf
        ev.append(SpeechEvent(priority, instr, expires, self._gen, key))

    def _emit(
        self, t: float, speaking: bool, out: list[Instruction], ev: list[SpeechEvent]
    ) -> list[Instruction]:
        """Vibrations now; at most one utterance, and none while one plays."""
        queue = self._queue
        if not queue and not ev:
            return out
        gen = self._gen
        # this update's messages first, so that among equal priorities the newest wins
        cands = [x for x in ev if x.gen == gen]
        cands.extend(x for x in queue if x.gen == gen and t <= x.expires_s)
        cands.sort(key=lambda x: -x.priority)
        if not (speaking or t < self._speech_end) and cands:
            chosen = cands.pop(0)
            out.append(chosen.instr)
            self._said_t = t
            self._speech_end = t + chosen.instr.duration_s()
            self._spoken(chosen, t)
            cands = [x for x in cands if not same_message(x, chosen)]
        kept: list[SpeechEvent] = []
        for x in cands:
            if len(kept) == self.queue_size:
                break
            if not any(same_message(x, y) for y in kept):
                kept.append(x)
        self._queue = kept
        return out

    def _spoken(self, ev: SpeechEvent, t: float) -> None:
        if ev.key == "arrival":
            self.done = True
        elif ev.key:
            self._poi_last[ev.key] = t
            self._poi_near.add(ev.key)

    # ------------------------------------------------------------------ speed
    def _update_speed(self, t: float, e: Pose) -> float:
        buf = self._speeds
        if buf and buf[-1][3] != e.floor:
            buf.clear()
        buf.append((t, e.x, e.y, e.floor))
        v = 0.0
        if len(buf) >= 2:
            t0, x0, y0, _ = buf[0]
            dt = t - t0
            if dt > 0.0:
                v = math.hypot(e.x - x0, e.y - y0) / dt
                c = self.config
                if v > c.max_speed_mps:
                    v = c.max_speed_mps
                elif v < c.min_speed_mps:
                    v = 0.0
        self.speed_mps = v
        return v
