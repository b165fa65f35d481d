"""A simulated blind walker that hears instructions and reacts as its profile says.

The walker never reads the route: it hears instructions (at their onset) and feels the
building with its cane (or its dog); its true pose advances by :meth:`Walker.step`.
``docs/walker.md`` specifies what it does. Its parts: :mod:`~pingnav.walkers.body` (shared
state, perception, random draws), :mod:`~pingnav.walkers.grid` (rasters, collisions),
:mod:`~pingnav.walkers.turns`, :mod:`~pingnav.walkers.cane`,
:mod:`~pingnav.walkers.recovery` and :mod:`~pingnav.walkers.lift`; its constants are a
:class:`~pingnav.walkers.config.WalkerConfig`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.raster import FloorRaster
from pingnav.building.route import wrap_angle as _wrap
from pingnav.mdp.actions import Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.walkers.body import Body, Draws, WalkerMode
from pingnav.walkers.cane import Cane
from pingnav.walkers.config import DEFAULT_WALKER_CONFIG, WalkerConfig
from pingnav.walkers.events import EventKind, WalkerEvent
from pingnav.walkers.grid import Grid, grid_of, shared_rasters
from pingnav.walkers.lift import Lift, connector_nodes, floors_between
from pingnav.walkers.profile import WalkerProfile
from pingnav.walkers.recovery import Recovery
from pingnav.walkers.turns import Turns

__all__ = [
    "EventKind",
    "Walker",
    "WalkerConfig",
    "WalkerEvent",
    "WalkerMode",
    "floors_between",
    "shared_rasters",
]

_TURN_TYPES = frozenset(
    {InstructionType.TURN, InstructionType.DIAGONAL_TURN, InstructionType.SLIGHT_TURN}
)
_LISTEN_TYPES = frozenset(
    {InstructionType.INFORMATION, InstructionType.LANDMARK, InstructionType.POI_DISTANCE}
)
_SLOW_TYPES = frozenset({InstructionType.APPROACHING, InstructionType.OBSTACLE})

_WALK = WalkerMode.WALK
_PAUSE = WalkerMode.PAUSE
_CONTACT = WalkerMode.CONTACT
_RECOVER = WalkerMode.RECOVER
_WAIT = WalkerMode.WAIT
_TO_LIFT = WalkerMode.TO_LIFT
_RIDE = WalkerMode.RIDE


class Walker:
    """A simulated walker in ``plan`` with ``profile``, starting at ``start`` (its true pose)
    at ``t0_s``.

    ``rng`` drives every random choice (the same seed gives the same trajectory).
    ``rasters`` (one :class:`FloorRaster` per floor) may be passed to share them between
    walkers; by default they are built once per plan (:func:`shared_rasters`). ``config``
    holds the constants every walker shares. Raises ValueError for a start off the plan's
    floors or not in free space.
    """

    def __init__(
        self,
        plan: FloorPlan,
        profile: WalkerProfile,
        start: Pose,
        rng: np.random.Generator,
        *,
        rasters: dict[int, FloorRaster] | None = None,
        t0_s: float = 0.0,
        config: WalkerConfig = DEFAULT_WALKER_CONFIG,
    ) -> None:
        self.plan = plan
        self.profile = profile
        self.config = config
        rs = rasters if rasters is not None else shared_rasters(plan)
        missing = [lv for lv in plan.levels if lv not in rs]
        if missing:
            raise ValueError(f"no raster for floor(s) {missing}")
        grids: dict[int, Grid] = {lv: grid_of(rs[lv]) for lv in plan.levels}
        if start.floor not in grids:
            raise ValueError(f"start floor {start.floor} is not a floor of the plan")
        grid = grids[start.floor]
        if grid.at(start.x, start.y) < 0.5 * grid.res:
            raise ValueError(f"start ({start.x:.2f}, {start.y:.2f}) is not in free space")
        connectors = connector_nodes(plan)
        b = Body(
            profile,
            config,
            grids,
            float(start.x),
            float(start.y),
            float(start.heading_rad),
            int(start.floor),
            float(t0_s),
        )
        self._body = b
        self._draws = Draws(rng)
        self._recovery = Recovery(b, profile)
        self._turns = Turns(b, profile, self._draws, self._recovery)
        self._cane = Cane(b, profile, self._draws, self._recovery, self._turns)
        self._lift = Lift(b, profile, self._recovery, self._turns, connectors)
        self.events: list[WalkerEvent] = b.events
        """What the walker did, in time order."""
        self._pose = Pose(b.x, b.y, _wrap(b.h), b.floor)

    # ------------------------------------------------------------------ read-outs
    @property
    def rng(self) -> np.random.Generator:
        """The generator of every random choice. Setting it starts a fresh stream (the
        normals buffered from the old one are dropped)."""
        return self._draws.rng

    @rng.setter
    def rng(self, value: np.random.Generator) -> None:
        self._draws.reset(value)

    @property
    def pose(self) -> Pose:
        """The true pose now."""
        return self._pose

    def assume_profile(self, profile: WalkerProfile) -> None:
        """From now on walk and react as ``profile`` says, where it is and as it is now
        (its turn or pause under way, its random stream): another person in this one's
        place. Used by the belief-space bound with a person it does not know
        (:mod:`pingnav.planning.oracle`)."""
        self.profile = profile
        self._body.take_profile(profile)
        for part in (self._recovery, self._turns, self._cane, self._lift):
            part.profile = profile

    def translate(self, dx_m: float, dy_m: float) -> bool:
        """Move the walker by (``dx_m``, ``dy_m``) [m] on its floor, every part of its
        state that is a place with it (the body, the cane's last contact), its heading,
        intentions and timers as they are: the same walker, somewhere else. Used by the
        belief-space bound (:mod:`pingnav.planning.oracle`) to walk copies of a walk from
        the localizer's hypotheses. Refused (False, nothing changed) while the walker is
        on its way to, or in, a lift, and where the new place is not free for its body."""
        b = self._body
        if b.mode is _TO_LIFT or b.mode is _RIDE:
            return False
        x, y = b.x + dx_m, b.y + dy_m
        if b.grid.at(x, y) < self.config.body_radius_m:
            return False
        b.x, b.y = x, y
        self._cane.contact_x += dx_m
        self._cane.contact_y += dy_m
        self._pose = Pose(b.x, b.y, _wrap(b.h), b.floor)
        return True

    @property
    def t_s(self) -> float:
        """Simulation time [s]."""
        return self._body.t

    @property
    def speed_mps(self) -> float:
        """Current walking speed [m/s]."""
        return self._body.v

    @property
    def distance_m(self) -> float:
        """Distance walked so far [m] (a perfect pedometer's)."""
        return self._body.distance

    @property
    def step_count(self) -> int:
        """Heel strikes so far."""
        return self._body.steps

    @property
    def mode(self) -> WalkerMode:
        """What the walker is doing now."""
        return self._body.mode

    @property
    def riding(self) -> bool:
        """True while in an elevator (or on the stairs between floors)."""
        return self._body.mode is _RIDE

    @property
    def turning(self) -> bool:
        """True while a turn's rotation is under way."""
        return self._turns.turning

    # ------------------------------------------------------------------ hearing
    def _hear(self, ins: Instruction, t: float) -> None:
        """Instruction ``ins`` begins at ``t`` [s]: log it and react (or ignore it)."""
        b = self._body
        typ = ins.type
        if typ is InstructionType.NONE:
            return
        b.emit(
            t,
            EventKind.HEARD,
            type=typ.value,
            direction=ins.direction.value,
            amount=ins.amount,
            floor=ins.floor,
            text=ins.text(),
            duration_s=ins.duration_s(),
        )
        if b.mode is _TO_LIFT or b.mode is _RIDE:
            b.emit(t, EventKind.IGNORED, type=typ.value, reason="riding")
            return
        if typ in _TURN_TYPES:
            self._turns.hear_turn(ins, t)
        elif typ is InstructionType.VIBRATE_HEADING_REACHED:
            self._turns.hear_heading_reached(t)
        elif typ is InstructionType.VIBRATE_TURN_ONSET:
            self._turns.hear_turn_onset(t)
        elif typ is InstructionType.FORWARD:
            self._hear_forward(ins, t)
        elif typ in _SLOW_TYPES:
            p = self.profile
            b.slow_from = t + b.cfg.min_reaction_s
            b.slow_until = t + b.cfg.min_reaction_s + p.approach_slow_s
            b.slow_factor = p.approach_slow_factor
            b.emit(
                t, EventKind.SLOW_DOWN, factor=p.approach_slow_factor, duration_s=p.approach_slow_s
            )
        elif typ is InstructionType.INFORMATION and ins.floor is not None:
            self._lift.hear_floor_change(ins.floor, t)
        elif typ in _LISTEN_TYPES:
            self._hear_listen(t)

    def _hear_listen(self, t: float) -> None:
        """Information, a landmark, a point of interest at ``t`` [s]: perhaps a listening
        pause."""
        b = self._body
        u = self._draws.uniform()
        length = max(b.cfg.min_listen_s, self._draws.exponential(self.profile.info_pause_s))
        if u < self.profile.info_pause_prob and not self.turning:
            b.listen_t = t + b.cfg.listen_delay_s
            b.listen_s = length

    def _hear_forward(self, ins: Instruction, t: float) -> None:
        """FORWARD at ``t`` [s]: a stopped walker goes on; an appended turn is remembered."""
        b = self._body
        mode = b.mode
        if mode is _PAUSE or mode is _CONTACT or mode is _WAIT:
            b.listen_t = math.inf
            if mode is _WAIT:
                self._recovery.go_on(t)
            elif mode is _CONTACT:
                b.mode_until = t
            else:
                b.walk()
            b.emit(t, EventKind.RESUME)
        then = ins.then
        if then is not None and then.is_turn:
            ahead = ins.amount if ins.amount is not None else math.inf
            self._turns.hear_appended(then, ahead)

    # ------------------------------------------------------------------ stepping
    def step(
        self, dt_s: float, instruction: Instruction | Sequence[Instruction] | None = None
    ) -> Pose:
        """Advance ``dt_s`` [s] (positive); ``instruction`` (or several) begins at this
        step's start. Returns the true pose at the end of the step."""
        if not dt_s > 0.0:
            raise ValueError("dt_s must be positive")
        b = self._body
        t0 = b.t
        t1 = t0 + dt_s
        if instruction is not None:
            if isinstance(instruction, Instruction):
                self._hear(instruction, t0)
            else:
                for ins in instruction:
                    self._hear(ins, t0)
        self._end_timed_mode(t0)
        self._lift.follow_request(t0)
        rot = self._turns.advance(t0, t1, b.mode)
        self._listening_pause(t0)
        # the mode and turn this step's motion is planned in (re-aligning, boarding or a
        # body contact may change b.mode or start a turn before the step ends)
        mode = b.mode
        turning = self._turns.turning
        target, rot = self._target_speed(mode, dt_s, t0, t1, rot)
        v = self._accelerate(target, dt_s)
        moved, side = self._move(mode, turning, rot, v, dt_s, t1)
        self._heel_strikes(rot, side, turning, dt_s)
        if b.mode is _WALK and not turning and moved > 0.0 and t1 >= b.refractory_until:
            self._cane.probe(t1)
        b.t = t1
        self._pose = Pose(b.x, b.y, _wrap(b.h), b.floor)
        return self._pose

    def _end_timed_mode(self, t0: float) -> None:
        """A mode whose time is up at ``t0`` [s] ends: a pause in walking, a contact's stop
        in re-aligning, a wait in going on, the walk to a door in boarding, a ride in
        leaving."""
        b = self._body
        mode = b.mode
        if mode is _WALK or not t0 >= b.mode_until:
            return
        if mode is _PAUSE:
            b.walk()
        elif mode is _CONTACT:
            self._recovery.start(self._recovery.target, t0)
        elif mode is _WAIT:
            self._recovery.go_on(t0)
        elif mode is _TO_LIFT:
            self._lift.enter(t0)
        elif mode is _RIDE:
            self._lift.exit(t0)

    def _listening_pause(self, t0: float) -> None:
        """A scheduled listening pause begins at ``t0`` [s] if the walker walks, not
        turning."""
        b = self._body
        if t0 >= b.listen_t:
            b.listen_t = math.inf
            if b.mode is _WALK and self._turns.turn is None:
                b.mode = _PAUSE
                b.mode_until = t0 + b.listen_s
                b.emit(t0, EventKind.PAUSE, duration_s=b.listen_s, reason="listen")

    def _target_speed(
        self, mode: WalkerMode, dt_s: float, t0: float, t1: float, rot: float
    ) -> tuple[float, float]:
        """The speed [m/s] the walker aims at in ``mode`` this step, and ``rot`` [rad] plus
        the rotation of re-aligning or steering to a door."""
        b = self._body
        vpref = b.vpref
        if mode is _WALK:
            target = vpref * self.profile.turn_speed_factor if self._turns.turning else vpref
        elif mode is _RECOVER:
            target, rot = self._recovery.advance(rot, dt_s, t1)
        elif mode is _TO_LIFT:
            target, lift_rot = self._lift.steer(dt_s, t0)
            rot += lift_rot
        else:
            target = 0.0
        if b.slow_from <= t0 < b.slow_until:
            target *= b.slow_factor
        return target, rot

    def _accelerate(self, target: float, dt_s: float) -> float:
        """The speed [m/s] after ``dt_s`` [s] of speeding up (or slowing down) to
        ``target``."""
        b = self._body
        v = b.v
        if target > v:
            v = min(target, v + b.acc * dt_s)
        elif target < v:
            v = max(target, v - b.cfg.decel_factor * b.acc * dt_s)
        return v

    def _move(
        self, mode: WalkerMode, turning: bool, rot: float, v: float, dt_s: float, t1: float
    ) -> tuple[float, float]:
        """Rotate by ``rot`` [rad] and move ahead at ``v`` [m/s] (plus a side step away from a
        wall while re-aligning), unless the move would enter a wall (a body contact).
        Returns the distance moved and the side step [m]; the speed is stored."""
        b = self._body
        cfg = b.cfg
        h_mid = b.h + 0.5 * rot
        b.h += rot
        moved = 0.0
        side = 0.0
        rec = self._recovery
        if mode is _RECOVER and rec.side_remaining > 0.0:
            side = rec.side_step(dt_s)
        if (v > 0.0 or side > 0.0) and b.mode is not _RIDE:
            d = v * dt_s
            x, y = b.x, b.y
            nx = x + d * math.cos(h_mid) + side * rec.side_x
            ny = y + d * math.sin(h_mid) + side * rec.side_y
            d = math.hypot(nx - x, ny - y)
            if b.grid.move_free(x, y, nx, ny, d, cfg.body_radius_m, b.safe_move_m):
                if b.mode is _WALK and not turning and d > 0.0:
                    b.track((nx - x) / d, (ny - y) / d, d)
                b.x, b.y = nx, ny
                moved = d
            else:
                v = 0.0
                rec.side_remaining = 0.0
                if b.mode is _WALK and not turning:
                    self._cane.contact(t1, "body", nx, ny)
        b.v = v
        b.distance += moved
        return moved, side

    def _heel_strikes(self, rot: float, side: float, turning: bool, dt_s: float) -> None:
        """The heel strikes of ``dt_s`` [s] and the veering at each (initial heading error
        after a reorientation); rotating on the spot (``rot``) or side-stepping takes pivot
        steps."""
        b = self._body
        cfg = b.cfg
        v = b.v
        vpref = b.vpref
        if v > cfg.walking_speed_share * vpref:
            rate = b.cadence * math.sqrt(v / vpref)
            if rot != 0.0 and rate < cfg.pivot_cadence_share * b.cadence:
                rate = cfg.pivot_cadence_share * b.cadence
        elif rot != 0.0 or side > 0.0:
            rate = cfg.pivot_cadence_share * b.cadence
        else:
            rate = 0.0
        if rate > 0.0:
            ph = b.phase + rate * dt_s
            while ph >= 1.0:
                ph -= 1.0
                b.steps += 1
                if b.mode is _WALK and not turning and v > 0.0:
                    dh = b.bias + b.noise * self._draws.normal()
                    if b.reorient:
                        dh += b.init_sd * self._draws.normal()
                        b.reorient = False
                    b.h += dh
            b.phase = ph
