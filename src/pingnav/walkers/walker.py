"""A simulated blind walker that hears instructions and reacts as its profile says.

The walker never reads the route: it hears instructions (at their onset) and feels the
building with its cane (or its dog). Its true pose advances by :meth:`Walker.step`.

What it does (the numbers are the :class:`~pingnav.walkers.profile.WalkerProfile`'s):

- **Walking ahead** at the preferred speed (speed changes are rate-limited). Heel strikes
  come at the cadence; at each one the heading changes by the constant per-step bias plus
  a random per-step error, and after every reorientation the first heel strike adds an
  initial heading error (Kallie, Schrater and Legge 2007). Slower walking shortens steps
  and slows the cadence alike (each by the square root of the speed ratio); rotating on
  the spot takes pivot steps (:data:`PIVOT_CADENCE_SHARE` of the cadence).
- **Walls**: cane probes (straight ahead at the reach and half of it, and at
  +-``cane_sweep_deg``) look the floor raster up; a probe in a wall or obstacle is a
  cane contact. A wall met at a shallow angle (:data:`SHALLOW_COS`) is followed: the
  walker re-aligns with it (perpendicular to the gradient of the clearance field) turned
  ``recovery_turn_deg`` away; met steeply, at a corner or an obstacle, it turns to the
  heading closest to the one it walked before (its direction of travel over the last
  :data:`REF_HEADING_M`) that leaves :data:`WAY_ON_M` of free way, preferring the side
  away from it. It also side-steps ``sidestep_m`` away. With probability
  ``contact_stop_prob`` it first stops (exponential, ``contact_pause_mean_s``) and
  re-aligns on the spot; otherwise it does so walking on at ``recovery_speed_factor`` of
  its pace. A wall across its path
  (blocked ahead and at +-35 deg) makes it stop and wait ``wall_wait_s`` for an
  instruction (FORWARD ends the wait), then go on by itself the free way closest to the
  heading it walked before (ties: the side of its general direction of travel over
  :data:`TRAVEL_HEADING_M`). Choosing a way by itself, it thus never turns back (more than
  120 deg) unless every other way is blocked. No move ever enters a wall: each is
  checked against the raster's clearance (a body radius of :data:`BODY_RADIUS_M`),
  sampled along the segment when it is long.
- **Turn instructions** (TURN, DIAGONAL_TURN, SLIGHT_TURN with a direction and an amount
  in degrees): the user decides to turn a log-normal time after the instruction's onset
  (at least :data:`MIN_REACTION_S`, at most 3 SD above its mean). If a wall is still on
  the instructed side (within :data:`SIDE_WALL_M`), it walks on until the cane finds the
  opening (at most :data:`OPENING_SEARCH_M`); a pausing user then stops for a while; then
  it rotates. An anticipating user starts as soon as a probe to the instructed side finds
  the opening (:data:`OPENING_M` of free space), even before the speech ends; any user
  starts when its cane meets a wall across its path. While rotating it walks at
  ``turn_speed_factor`` of its speed. It rotates the amount plus its over-rotation
  (larger for slight and diagonal turns) at its angular speed or, relying on the
  vibration, keeps turning until VIBRATE_HEADING_REACHED (up to ``vibration_wait_deg``
  past its own estimate). On that vibration any user still rotating slows to a stop over
  its vibration reaction time. A turn heard while another is pending or in progress
  replaces it. VIBRATE_TURN_ONSET makes a pending or announced turn start after the
  vibration reaction time.
- **A turn taken too early**: a wall across its path within :data:`EARLY_TURN_M` after a
  turn (up to :data:`EARLY_TURN_MAX_DEG`) ends means it turned before the opening. It
  turns back, on the spot, to the free way closest to its heading before the turn (when
  one is within :data:`TRAIL_MAX_DEG`: the corridor goes on), keeps the turn pending
  (side and amount), trails the wall for at most :data:`TRAIL_SEARCH_M` and takes the turn
  where the cane finds the opening beside it; finding none, it gives the turn up and
  walks on (at most :data:`MAX_TURN_RETRIES` retries of one instruction).
- **FORWARD** resumes walking if stopped and remembers an appended turn ("Proceed 15 m,
  and turn left"), which an anticipating user takes by itself where it finds the opening
  (the later "Turn left" is then ignored). **APPROACHING** and **OBSTACLE** slow it down
  for a while; **INFORMATION**, **LANDMARK** and **POI_DISTANCE** may make it stop briefly
  to listen.
- **Elevator**: an INFORMATION instruction with ``floor`` set, within
  :data:`ELEVATOR_REACH_M` of the nearest elevator node on the walker's floor (NavCog
  speaks it when its *estimate* is near; without an elevator, within
  :data:`STAIRS_REACH_M` of a stairs or escalator node), makes it walk to the node (straight
  while that line is free, else along the free direction closest to the bearing), ride
  (standing; the ``riding`` flag is set) for ``elevator_board_s + elevator_per_floor_s x
  floors`` (stairs: ``stairs_per_floor_s x floors``), and appear at the connector's node on
  floor N facing its freest direction. Heard out of reach, the request is remembered for
  :data:`ELEVATOR_MEMORY_S`: coming within reach in that time, it goes and rides.
- It never stops by itself for long: with nothing to hear it keeps walking.

Every reaction is logged in :attr:`Walker.events` as a :class:`WalkerEvent`.

Speed: one :meth:`Walker.step` is scalar Python (a few raster look-ups in flat arrays,
random numbers drawn in blocks); the rasters and their flat copies are built once per
plan and shared by every walker.
"""

from __future__ import annotations

import math
import weakref
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from pingnav.building.model import FloorPlan, LinkKind
from pingnav.building.raster import FloorRaster, floor_rasters
from pingnav.building.route import wrap_angle as _wrap
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.state import Pose
from pingnav.walkers.profile import WalkerProfile

BODY_RADIUS_M = 0.25
"""The walker's centre keeps this far from walls and obstacles [m] (half a shoulder)."""
MIN_REACTION_S = 0.4
"""No reaction to an instruction comes sooner than this after its onset [s]."""
OPENING_M = 2.5
"""Free space to the instructed side that an anticipating walker takes for the opening [m]."""
SIDE_WALL_M = 1.5
"""When its reaction time is up, a walker whose probe toward the turn meets a wall within
this distance [m] walks on, feeling for the opening, ..."""
PAUSE_CV = 0.5
"""Within-user SD of the pause before a turn over its mean (log-normal: a hesitation of
about the user's usual length, not a heavy-tailed wait), ..."""
PAUSE_MAX_FACTOR = 2.5
"""... and at most this many times the user's mean pause."""
OPENING_SEARCH_M = 4.0
"""... for at most this far [m], then turns anyway."""
SHALLOW_COS = math.cos(math.radians(45.0))
"""A wall met within 45 deg of its direction is followed; met more steeply (a corner, a
side corridor's wall), the walker turns the least that frees its way."""
WAY_ON_M = 3.0
"""Going on from a wall, a walker takes the way closest to the heading it walked before
that leaves this much passable space ahead [m]."""
ELEVATOR_REACH_M = 8.0
"""An elevator message is followed within this distance [m] of the nearest elevator node on
the walker's floor: NavCog speaks it when its *estimate* is near the elevator, and the true
walker may then be 3-6 m away (localization error, and it walks on during the speech)."""
STAIRS_REACH_M = 3.0
"""Without an elevator in reach, the message is followed within this distance [m] of a
stairs or escalator node."""
ELEVATOR_MEMORY_S = 10.0
"""An elevator message heard out of reach is remembered this long [s]: coming within reach
in that time still makes the walker go and ride."""
LIFT_LOOK_M = 1.5
"""Walking to the elevator door, the walker heads straight for it while this much of that
line [m] (or all of it, when nearer) is passable; else it follows the free direction
closest to the bearing."""
EARLY_TURN_M = 1.5
"""A wall across its path met within this distance [m] of where a turn's rotation ended
tells the walker it turned too early, ..."""
TRAIL_FREE_M = 1.5
"""... so it turns back to the free direction (passable this far [m]) closest to its
heading before the turn (if one is within :data:`TRAIL_MAX_DEG` of it: the corridor goes
on), keeping the turn pending, ..."""
TRAIL_MAX_DEG = 45.0
"""The way back may be at most this far [deg] from the heading before the turn."""
EARLY_TURN_MAX_DEG = 120.0
"""Only turns up to this amount [deg] are retried so (a sharper turn met by a wall was
over-rotated, not early)."""
TRAIL_SEARCH_M = 5.0
"""... trails the wall at most this far [m], feeling for the opening on the instructed
side beside it, and turns there (without finding it, it gives the turn up and walks on)."""
MAX_TURN_RETRIES = 2
"""At most this many such retries of one turn instruction."""
REF_HEADING_M = 2.0
"""The heading a walker "walked before" is its direction of travel over about this distance
[m] (an exponential average), reset to the new heading when a turn ends."""
TRAVEL_HEADING_M = 10.0
"""Its general direction of travel, over about this distance [m] (turns included), breaks
ties between free ways equally close to the heading it walked before."""
REVERSE_RAD = math.radians(120.0)
"""Choosing a way by itself, a walker turns back (more than this from the heading it walked
before) only when every way less far round is blocked."""
RAY_TOLERANCE_M = 0.1
"""... even to a ray that may come this much closer to a wall than where it stands [m]."""
SELF_TURN_MEMORY_S = 8.0
"""A turn instruction this soon after a self-initiated turn the same way is ignored [s]."""
CONTACT_REFRACTORY_S = 1.2
"""After recovering from a wall the cane ignores contacts for this long [s]."""
SIDESTEP_SPEED_MPS = 0.4
"""Speed of the side step away from a wall after a contact [m/s]."""
PIVOT_CADENCE_SHARE = 0.6
"""Rotating on the spot or at a crawl, the walker steps at least at this share of its
cadence (pivot steps)."""
RASTER_RESOLUTION_M = 0.1
"""Cell size of the rasters a walker builds for itself [m]."""

_DEFAULT_TURN_DEG = {
    InstructionType.TURN: 90.0,
    InstructionType.DIAGONAL_TURN: 45.0,
    InstructionType.SLIGHT_TURN: 30.0,
}
_TURN_TYPES = frozenset(_DEFAULT_TURN_DEG)
_LISTEN_TYPES = frozenset(
    {InstructionType.INFORMATION, InstructionType.LANDMARK, InstructionType.POI_DISTANCE}
)
_SLOW_TYPES = frozenset({InstructionType.APPROACHING, InstructionType.OBSTACLE})
_TWO_PI = 2.0 * math.pi

# modes
_WALK, _PAUSE, _CONTACT, _RECOVER, _WAIT, _TO_LIFT, _RIDE = range(7)


class EventKind(StrEnum):
    """What a :class:`WalkerEvent` records."""

    HEARD = "heard"
    """An instruction began (info: type, direction, amount, floor, text, duration_s)."""
    TURN_ONSET = "turn_onset"
    """Rotation began (info: direction, amount_deg, anticipated, reliant, self_initiated)."""
    TURN_END = "turn_end"
    """Rotation ended (info: rotated_deg signed, amount_deg, cause: own, vibration, limit,
    replaced)."""
    PAUSE = "pause"
    """The walker stopped on purpose (info: duration_s, reason: turn or listen)."""
    CANE_CONTACT = "cane_contact"
    """The cane (or dog) met a wall or obstacle (info: side: left, ahead, right, body)."""
    RECOVERED = "recovered"
    """Re-aligned after a contact or a wait (info: heading_change_deg)."""
    WAIT = "wait"
    """Stopped at a wall straight ahead, waiting for an instruction (info: duration_s)."""
    RESUME = "resume"
    """FORWARD made a stopped walker go on."""
    SLOW_DOWN = "slow_down"
    """Slowing after approaching / obstacle (info: factor, duration_s)."""
    IGNORED = "ignored"
    """An instruction had no effect (info: type, reason)."""
    TO_ELEVATOR = "to_elevator"
    """Heading for a connector's door to ride to another floor (info: via, distance_m,
    remembered: whether the message was heard earlier, out of reach)."""
    ELEVATOR_ENTER = "elevator_enter"
    """Entered a connector (info: via, from_floor, to_floor, ride_s)."""
    ELEVATOR_EXIT = "elevator_exit"
    """Left a connector on the new floor (info: via, floor)."""
    TURN_RETRY = "turn_retry"
    """A turn ended facing a wall across the path (it was taken too early): the walker turns
    back toward its heading before the turn and trails the wall to the opening, the turn
    pending (info: direction, amount_deg, retry)."""


@dataclass(frozen=True)
class WalkerEvent:
    """One thing the walker did, at time ``t_s`` [s]."""

    t_s: float
    kind: EventKind
    info: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------- shared tables


class _Grid:
    """A raster's clearance as a flat float array, for scalar look-ups."""

    __slots__ = ("__weakref__", "clear", "cols", "inv", "res", "rows", "safe_move_m", "x0", "y0")

    def __init__(self, raster: FloorRaster) -> None:
        c = np.ascontiguousarray(raster.clearance_m, dtype=np.float32)
        self.clear = array("f")
        self.clear.frombytes(c.tobytes())
        self.rows, self.cols = raster.shape
        self.res = float(raster.resolution_m)
        self.inv = 1.0 / self.res
        self.x0, self.y0 = float(raster.origin[0]), float(raster.origin[1])
        # moves up to this long between two points of clearance >= BODY_RADIUS_M cannot
        # cross an occupied cell (a point lies within res/sqrt2 of its cell centre).
        self.safe_move_m = 2.0 * (BODY_RADIUS_M - self.res * math.sqrt(2.0))

    def at(self, x: float, y: float) -> float:
        """Clearance [m] at (x, y); 0 in walls and off the grid."""
        fx = (x - self.x0) * self.inv
        fy = (y - self.y0) * self.inv
        if fx < 0.0 or fy < 0.0:
            return 0.0
        c = int(fx)
        r = int(fy)
        if c >= self.cols or r >= self.rows:
            return 0.0
        return self.clear[r * self.cols + c]

    def ray(
        self,
        x: float,
        y: float,
        ux: float,
        uy: float,
        max_m: float,
        min_clear_m: float = 0.0,
        tolerance_m: float = 0.0,
    ) -> float:
        """Distance [m] from (x, y) along the unit vector (ux, uy), up to ``max_m``, that
        stays in free cells with at least ``min_clear_m`` of clearance (or, starting closer
        to a wall than that, no closer than at the start less ``tolerance_m``)."""
        half = 0.5 * self.res
        start = self.at(x, y)
        need = max(min(min_clear_m, start - 1e-6 - tolerance_m), half)
        slack = 1.5 * self.res
        d = 0.0
        while d < max_m:
            c = self.at(x + ux * d, y + uy * d)
            if c < need:
                return d
            step = c - need - slack
            d += step if step > half else half
        return max_m

    def segment_free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Whether the segment stays in free cells (sampled every half cell)."""
        length = math.hypot(x1 - x0, y1 - y0)
        n = max(math.ceil(length / (0.5 * self.res)), 1)
        half = 0.5 * self.res
        for k in range(1, n + 1):
            t = k / n
            if self.at(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t) < half:
                return False
        return True


_GRIDS: dict[int, tuple[weakref.ref[FloorRaster], _Grid]] = {}
_PLAN_RASTERS: dict[int, tuple[weakref.ref[FloorPlan], dict[int, FloorRaster]]] = {}


def _grid_of(raster: FloorRaster) -> _Grid:
    key = id(raster)
    hit = _GRIDS.get(key)
    if hit is not None and hit[0]() is raster:
        return hit[1]
    grid = _Grid(raster)

    def drop(ref: weakref.ref[FloorRaster]) -> None:
        if _GRIDS.get(key, (None,))[0] is ref:
            del _GRIDS[key]

    _GRIDS[key] = (weakref.ref(raster, drop), grid)
    return grid


def shared_rasters(plan: FloorPlan) -> dict[int, FloorRaster]:
    """The walkers' rasters of ``plan`` (one per floor, :data:`RASTER_RESOLUTION_M`),
    built on first use and shared while the plan lives."""
    key = id(plan)
    hit = _PLAN_RASTERS.get(key)
    if hit is not None and hit[0]() is plan:
        return hit[1]
    rasters = floor_rasters(plan, RASTER_RESOLUTION_M)

    def drop(ref: weakref.ref[FloorPlan]) -> None:
        if _PLAN_RASTERS.get(key, (None,))[0] is ref:
            del _PLAN_RASTERS[key]

    _PLAN_RASTERS[key] = (weakref.ref(plan, drop), rasters)
    return rasters


@dataclass(frozen=True)
class _ConnectorNode:
    node: str
    kind: LinkKind
    x: float
    y: float
    floor: int
    group: int
    """Nodes joined by connector links of one kind share a group (one elevator shaft)."""


def _connector_nodes(plan: FloorPlan) -> tuple[_ConnectorNode, ...]:
    parent: dict[tuple[str, str], tuple[str, str]] = {}

    def find(k: tuple[str, str]) -> tuple[str, str]:
        while parent.setdefault(k, k) != k:
            k = parent[k]
        return k

    for lk in plan.connectors():
        a, b = find((lk.kind.value, lk.start)), find((lk.kind.value, lk.end))
        if a != b:
            parent[a] = b
    roots: dict[tuple[str, str], int] = {}
    out = []
    for kind_node in sorted(parent):
        root = find(kind_node)
        g = roots.setdefault(root, len(roots))
        n = plan.nodes[kind_node[1]]
        out.append(_ConnectorNode(n.id, LinkKind(kind_node[0]), n.x, n.y, n.floor, g))
    return tuple(out)


def floors_between(a: int, b: int) -> int:
    """Floors travelled from level ``a`` to ``b`` (no floor 0 between -1 and 1)."""
    n = abs(b - a)
    if (a < 0 < b) or (b < 0 < a):
        n -= 1
    return n


class _Turn:
    """A heard (pending) or running turn."""

    __slots__ = (
        "amount_deg",
        "anticipate",
        "h0",
        "heard_t",
        "pause_s",
        "pause_t",
        "rate",
        "reliant",
        "remaining",
        "retries",
        "rotated",
        "search_from_m",
        "search_m",
        "self_initiated",
        "sign",
        "start_t",
        "started",
        "stopping",
        "target_rad",
        "trail",
    )

    def __init__(self) -> None:
        self.sign = 1.0
        self.amount_deg = 90.0
        self.heard_t = 0.0
        self.start_t = 0.0
        self.pause_t = math.inf
        self.pause_s = 0.0
        self.anticipate = False
        self.reliant = False
        self.self_initiated = False
        self.started = False
        self.stopping = False
        self.search_from_m = -1.0
        self.search_m = OPENING_SEARCH_M
        self.trail = False
        """A retry after turning too early: trailing the wall back to the opening."""
        self.retries = 0
        self.h0 = 0.0
        """The heading when the rotation began [rad]."""
        self.target_rad = 0.0
        self.remaining = 0.0
        self.rate = 1.0
        self.rotated = 0.0


class Walker:
    """A simulated walker in ``plan``, starting at ``start`` (its true pose) at ``t0_s``.

    ``rng`` drives every random choice (the same seed gives the same trajectory).
    ``rasters`` (one :class:`FloorRaster` per floor) may be passed to share them between
    walkers; by default they are built once per plan (:func:`shared_rasters`).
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
    ) -> None:
        self.plan = plan
        self.profile = profile
        self.rng = rng
        rs = rasters if rasters is not None else shared_rasters(plan)
        missing = [lv for lv in plan.levels if lv not in rs]
        if missing:
            raise ValueError(f"no raster for floor(s) {missing}")
        self._grids: dict[int, _Grid] = {lv: _grid_of(rs[lv]) for lv in plan.levels}
        if start.floor not in self._grids:
            raise ValueError(f"start floor {start.floor} is not a floor of the plan")
        self._grid = self._grids[start.floor]
        if self._grid.at(start.x, start.y) < 0.5 * self._grid.res:
            raise ValueError(f"start ({start.x:.2f}, {start.y:.2f}) is not in free space")
        self._connectors = _connector_nodes(plan)
        self.events: list[WalkerEvent] = []
        """What the walker did, in time order."""

        p = profile
        self._x = float(start.x)
        self._y = float(start.y)
        self._h = float(start.heading_rad)
        self._floor = int(start.floor)
        self._t = float(t0_s)
        self._v = 0.0
        self._vpref = p.preferred_speed_mps
        self._cadence = p.cadence_steps_per_s
        self._acc = p.accel_mps2
        self._bias = math.radians(p.veer_bias_deg_per_step)
        self._noise = math.radians(p.veer_noise_deg_per_step)
        self._init_sd = math.radians(p.initial_heading_sd_deg)
        self._reach = p.cane_reach_m
        sw = math.radians(p.cane_sweep_deg)
        self._sw_c = math.cos(sw)
        self._sw_s = math.sin(sw)
        self._omega = math.radians(p.angular_speed_dps)
        self._distance = 0.0
        self._steps = 0
        self._phase = 0.0
        self._reorient = True  # the first heel strike adds the initial heading error
        self._mode = _WALK
        self._mode_until = math.inf
        self._rec_remaining = 0.0
        self._rec_rate = 1.0
        self._rec_target = self._h
        self._rec_walking = False
        self._rec_start_h = self._h
        self._side_x = 0.0
        self._side_y = 0.0
        self._side_remaining = 0.0
        self._contact_x = math.inf
        self._contact_y = math.inf
        self._stuck = 0
        self._refractory_until = -math.inf
        self._slow_from = math.inf
        self._slow_until = -math.inf
        self._slow_factor = 1.0
        self._listen_t = math.inf
        self._listen_s = 0.0
        self._turn: _Turn | None = None
        self._announce: tuple[float, float, float, float, bool] | None = None
        """(sign, amount_deg, distance_m when heard, announced distance_m or inf, whether
        the walker seeks the opening itself)."""
        self._self_turn: tuple[float, float] | None = None
        """(sign, onset time) of the last self-initiated turn."""
        self._lift: tuple[_ConnectorNode, _ConnectorNode] | None = None
        self._lift_request: tuple[int, float] | None = None
        """(floor, until when [s]) of an elevator message heard out of reach."""
        self._lift_aim = math.nan
        self._after_turn: tuple[float, float, float, float, int] | None = None
        """(sign, amount_deg, heading before it, distance_m where it ended, retries) of the
        last turn whose rotation ended, while an early turn may still show."""
        self._ref_x = math.cos(self._h)
        self._ref_y = math.sin(self._h)
        """The direction of travel averaged over about :data:`REF_HEADING_M` of walking."""
        self._travel_x = self._ref_x
        self._travel_y = self._ref_y
        """The same over about :data:`TRAVEL_HEADING_M`."""
        self._z: list[float] = []
        self._zi = 0
        self._pose = Pose(self._x, self._y, _wrap(self._h), self._floor)

    # ------------------------------------------------------------------ read-outs
    @property
    def pose(self) -> Pose:
        """The true pose now."""
        return self._pose

    @property
    def t_s(self) -> float:
        """Simulation time [s]."""
        return self._t

    @property
    def speed_mps(self) -> float:
        """Current walking speed [m/s]."""
        return self._v

    @property
    def distance_m(self) -> float:
        """Distance walked so far [m] (a perfect pedometer's)."""
        return self._distance

    @property
    def step_count(self) -> int:
        """Heel strikes so far."""
        return self._steps

    @property
    def riding(self) -> bool:
        """True while in an elevator (or on the stairs between floors)."""
        return self._mode == _RIDE

    @property
    def turning(self) -> bool:
        """True while a turn's rotation is under way."""
        return self._turn is not None and self._turn.started

    # ------------------------------------------------------------------ randomness
    def _normal(self) -> float:
        if self._zi >= len(self._z):
            self._z = self.rng.standard_normal(256).tolist()
            self._zi = 0
        z = self._z[self._zi]
        self._zi += 1
        return z

    def _lognormal(self, mean: float, sd: float) -> float:
        z = self._normal()
        if sd <= 0.0 or mean <= 0.0:
            return mean
        s2 = math.log1p((sd / mean) ** 2)
        return math.exp(math.log(mean) - 0.5 * s2 + math.sqrt(s2) * z)

    def _exponential(self, mean: float) -> float:
        u = float(self.rng.random())
        return -mean * math.log1p(-u) if mean > 0.0 else 0.0

    def _emit(self, t: float, kind: EventKind, **info: Any) -> None:
        self.events.append(WalkerEvent(t, kind, info))

    # ------------------------------------------------------------------ hearing
    def _hear(self, ins: Instruction, t: float) -> None:
        typ = ins.type
        if typ is InstructionType.NONE:
            return
        self._emit(
            t,
            EventKind.HEARD,
            type=typ.value,
            direction=ins.direction.value,
            amount=ins.amount,
            floor=ins.floor,
            text=ins.text(),
            duration_s=ins.duration_s(),
        )
        if self._mode in (_TO_LIFT, _RIDE):
            self._emit(t, EventKind.IGNORED, type=typ.value, reason="riding")
            return
        if typ in _TURN_TYPES:
            self._hear_turn(ins, t)
        elif typ is InstructionType.VIBRATE_HEADING_REACHED:
            self._hear_heading_reached(t)
        elif typ is InstructionType.VIBRATE_TURN_ONSET:
            self._hear_turn_onset(t)
        elif typ is InstructionType.FORWARD:
            self._hear_forward(ins, t)
        elif typ in _SLOW_TYPES:
            p = self.profile
            self._slow_from = t + MIN_REACTION_S
            self._slow_until = t + MIN_REACTION_S + p.approach_slow_s
            self._slow_factor = p.approach_slow_factor
            self._emit(
                t, EventKind.SLOW_DOWN, factor=p.approach_slow_factor, duration_s=p.approach_slow_s
            )
        elif typ is InstructionType.INFORMATION and ins.floor is not None:
            self._hear_floor_change(ins.floor, t)
        elif typ in _LISTEN_TYPES:
            u = float(self.rng.random())
            length = max(0.3, self._exponential(self.profile.info_pause_s))
            if u < self.profile.info_pause_prob and not self.turning:
                self._listen_t = t + 0.3
                self._listen_s = length

    def _turn_sign(self, ins: Instruction) -> float | None:
        if ins.direction is Direction.LEFT:
            return 1.0
        if ins.direction is Direction.RIGHT:
            return -1.0
        if ins.amount is not None and ins.amount > 150.0:
            return 1.0  # a u-turn without a side: turn left
        return None

    def _hear_turn(self, ins: Instruction, t: float) -> None:
        sign = self._turn_sign(ins)
        if sign is None:
            self._emit(t, EventKind.IGNORED, type=ins.type.value, reason="no direction")
            return
        st = self._self_turn
        if st is not None and st[0] == sign and t - st[1] <= SELF_TURN_MEMORY_S:
            self._self_turn = None
            self._emit(t, EventKind.IGNORED, type=ins.type.value, reason="already turned")
            return
        amount = abs(ins.amount) if ins.amount is not None else _DEFAULT_TURN_DEG[ins.type]
        self._announce = None
        p = self.profile
        reaction = self._lognormal(p.reaction_mean_s, p.reaction_sd_s)
        reaction = min(max(MIN_REACTION_S, reaction), p.reaction_mean_s + 3.0 * p.reaction_sd_s)
        self._new_turn(sign, amount, t, t + reaction, self_initiated=False)

    def _new_turn(
        self, sign: float, amount: float, t: float, start_t: float, *, self_initiated: bool
    ) -> _Turn:
        p = self.profile
        old = self._turn
        if old is not None and old.started:
            self._end_turn(t, "replaced")
        tr = _Turn()
        tr.sign = sign
        tr.amount_deg = amount
        tr.heard_t = t
        tr.start_t = start_t
        tr.self_initiated = self_initiated
        u_pause, u_anti, u_rel = (float(v) for v in self.rng.random(3))
        pause_len = min(
            self._lognormal(p.pause_mean_s, PAUSE_CV * p.pause_mean_s),
            PAUSE_MAX_FACTOR * p.pause_mean_s,
        )
        if u_pause < p.pause_prob and not self_initiated:
            tr.pause_s = pause_len
        tr.anticipate = u_anti < p.anticipation and not self_initiated
        tr.reliant = u_rel < p.vibration_reliance
        over = p.over_rotation_for(amount) + p.over_rotation_sd_deg * self._normal()
        target = max(amount + over, 0.2 * amount)
        if tr.reliant:
            target += p.vibration_wait_deg
        duration = p.rotation_s(amount) * math.exp(p.rotation_sd_frac * self._normal())
        tr.target_rad = math.radians(target)
        tr.remaining = tr.target_rad
        tr.rate = math.radians(amount) / duration
        self._turn = tr
        return tr

    def _hear_heading_reached(self, t: float) -> None:
        tr = self._turn
        if tr is None or not tr.started:
            self._emit(t, EventKind.IGNORED, type="vibrate_heading_reached", reason="not turning")
            return
        p = self.profile
        r = self._lognormal(p.vibration_reaction_mean_s, p.vibration_reaction_sd_s)
        overshoot = tr.rate * r / 2.0  # slowing linearly to a stop over r
        if overshoot < tr.remaining:
            tr.remaining = overshoot
            tr.rate = overshoot / r if r > 0 else tr.rate
            tr.stopping = True

    def _hear_turn_onset(self, t: float) -> None:
        p = self.profile
        r = max(
            MIN_REACTION_S, self._lognormal(p.vibration_reaction_mean_s, p.vibration_reaction_sd_s)
        )
        tr = self._turn
        if tr is not None and not tr.started:
            tr.start_t = min(tr.start_t, t + r)
            return
        if self._announce is not None and tr is None:
            sign, amount, _, _, _ = self._announce
            self._announce = None
            self._new_turn(sign, amount, t, t + r, self_initiated=False)
            return
        # an alert with nothing to act on: a moment of hesitation
        self._slow_from = t
        self._slow_until = t + 1.0
        self._slow_factor = 0.8

    def _hear_forward(self, ins: Instruction, t: float) -> None:
        mode = self._mode
        if mode in (_PAUSE, _CONTACT, _WAIT):
            self._listen_t = math.inf
            if mode == _WAIT:
                self._go_on(t)
            elif mode == _CONTACT:
                self._mode_until = t
            else:
                self._mode = _WALK
                self._mode_until = math.inf
            self._emit(t, EventKind.RESUME)
        then = ins.then
        if then is not None and then.is_turn:
            sign = self._turn_sign(then)
            if sign is not None:
                amount = abs(then.amount) if then.amount is not None else 90.0
                ahead = ins.amount if ins.amount is not None else math.inf
                anticipate = float(self.rng.random()) < self.profile.anticipation
                self._announce = (sign, amount, self._distance, ahead, anticipate)

    def _hear_floor_change(self, floor: int, t: float) -> None:
        if floor == self._floor or floor not in self._grids:
            self._emit(t, EventKind.IGNORED, type="information", reason="no such floor")
            return
        if not self._go_to_lift(floor, t):
            # out of reach: remember it a while, the walker may be walking toward the door
            self._lift_request = (floor, t + ELEVATOR_MEMORY_S)
            self._emit(t, EventKind.IGNORED, type="information", reason="no connector near")

    def _go_to_lift(self, floor: int, t: float, *, remembered: bool = False) -> bool:
        """Head for the nearest elevator within :data:`ELEVATOR_REACH_M` (else stairs or
        escalator within :data:`STAIRS_REACH_M`) that goes to ``floor``, if any."""
        best: tuple[int, float, _ConnectorNode, _ConnectorNode] | None = None
        rank = {LinkKind.ELEVATOR: 0, LinkKind.STAIRS: 1, LinkKind.ESCALATOR: 2}
        for c in self._connectors:
            if c.floor != self._floor:
                continue
            d = math.hypot(c.x - self._x, c.y - self._y)
            if d > (ELEVATOR_REACH_M if c.kind is LinkKind.ELEVATOR else STAIRS_REACH_M):
                continue
            dest = next(
                (o for o in self._connectors if o.group == c.group and o.floor == floor), None
            )
            if dest is None:
                continue
            key = (rank[c.kind], d)
            if best is None or key < best[:2]:
                best = (key[0], key[1], c, dest)
        if best is None:
            return False
        old = self._turn
        if old is not None and old.started:
            self._end_turn(t, "replaced")
        self._emit(
            t,
            EventKind.TO_ELEVATOR,
            via=best[2].kind.value,
            distance_m=best[1],
            remembered=remembered,
        )
        self._turn = None
        self._announce = None
        self._after_turn = None
        self._lift_request = None
        self._lift = (best[2], best[3])
        self._lift_aim = math.nan
        self._mode = _TO_LIFT
        self._side_remaining = 0.0
        # a safety net: whatever blocks it, it boards after this long
        self._mode_until = t + 10.0 + 4.0 * best[1] / self._vpref
        return True

    # ------------------------------------------------------------------ perception
    def _opening(
        self, sign: float, amount_deg: float, free_m: float = OPENING_M, ahead_m: float = 0.5
    ) -> bool:
        """Whether a probe from ``ahead_m`` ahead toward the turn finds ``free_m`` of
        passable space."""
        g = self._grid
        c, s = math.cos(self._h), math.sin(self._h)
        px, py = self._x + ahead_m * c, self._y + ahead_m * s
        a = self._h + sign * math.radians(min(max(amount_deg, 45.0), 90.0))
        ray = g.ray(px, py, math.cos(a), math.sin(a), free_m, BODY_RADIUS_M)
        return ray >= free_m

    def _wall_ahead(self) -> bool:
        """Whether walls block the way ahead and +-35 deg to both sides within the cane's
        reach (a wall across the path, not a corner or a ledge)."""
        g = self._grid
        r = self._reach + 0.3
        for da in (0.0, 0.61, -0.61):
            a = self._h + da
            if g.ray(self._x, self._y, math.cos(a), math.sin(a), r) >= r:
                return False
        return True

    def _ref_heading(self) -> float:
        """The heading the walker walked before [rad] (its recent direction of travel)."""
        if self._ref_x * self._ref_x + self._ref_y * self._ref_y < 0.04:
            return self._h
        return math.atan2(self._ref_y, self._ref_x)

    def _set_ref(self, h: float) -> None:
        self._ref_x, self._ref_y = math.cos(h), math.sin(h)

    def _way_on(
        self,
        *,
        prefer: float = 0.0,
        n_dirs: int = 16,
        ref: float | None = None,
        free_m: float = WAY_ON_M,
        exclude_ahead_rad: float = 0.0,
        fallback: bool = True,
    ) -> float:
        """Where a walker blocked by a wall goes on by itself: of ``n_dirs`` headings around
        ``ref`` (by default the heading it walked before, :meth:`_ref_heading`), the one
        closest to ``ref`` that leaves ``free_m`` of passable space ahead (ties: to the
        ``prefer`` side, +1 left, -1 right, then the one closer to its general direction of
        travel, then the smaller turn), leaving out those within
        ``exclude_ahead_rad`` of the current heading. It thus turns back (more than 120 deg
        from ``ref``) only when every other way is blocked. With no way free, the freest
        heading (NaN if not ``fallback``)."""
        g = self._grid
        r = self._ref_heading() if ref is None else ref
        step = _TWO_PI / n_dirs
        x, y = self._x, self._y
        tx, ty = self._travel_x, self._travel_y
        front = int(REVERSE_RAD / step + 1e-9)  # headings up to 120 deg from ref
        half = n_dirs // 2
        # the ways ahead first; pressed against a wall, the raster's steps may hide them
        # from a strict ray, so look again more leniently before turning back
        for j0, j1, tol in ((0, front, 0.0), (0, front, RAY_TOLERANCE_M), (front + 1, half, 0.0)):
            for j in range(j0, j1 + 1):
                best_h, best_key = math.nan, (math.inf, math.inf, math.inf)
                for dh in (0.0,) if j == 0 else (j * step, -j * step):
                    if dh < -math.pi + 1e-9:
                        continue  # the same heading as +pi
                    h = r + dh
                    turn = abs(_wrap(h - self._h))
                    if turn < exclude_ahead_rad:
                        continue
                    c, s = math.cos(h), math.sin(h)
                    key = (
                        0.0 if dh * prefer > 0.0 else 1.0,
                        round(-(c * tx + s * ty), 3),
                        round(turn, 6),
                    )
                    if key < best_key and g.ray(x, y, c, s, free_m, BODY_RADIUS_M, tol) >= free_m:
                        best_h, best_key = h, key
                if math.isfinite(best_h):
                    return best_h
        if not fallback:
            return math.nan
        return self._freest_heading(exclude_back=False, exclude_ahead_rad=exclude_ahead_rad)

    def _freest_heading(self, *, exclude_back: bool, exclude_ahead_rad: float = 0.0) -> float:
        """The heading with the longest passable ray (16 directions; ties: the smallest
        turn), leaving out the back half-quarter or the headings within
        ``exclude_ahead_rad`` of the current one if asked."""
        g = self._grid
        best_h, best_d, best_turn = self._h, -1.0, math.inf
        for k in range(16):
            dh = _wrap(k * _TWO_PI / 16.0)
            if exclude_back and abs(dh) > 0.75 * math.pi:
                continue
            if abs(dh) < exclude_ahead_rad:
                continue
            h = self._h + dh
            d = round(g.ray(self._x, self._y, math.cos(h), math.sin(h), 12.0, BODY_RADIUS_M), 1)
            if d > best_d or (d == best_d and abs(dh) < best_turn):
                best_h, best_d, best_turn = h, d, abs(dh)
        return best_h

    def _go_on(self, t: float) -> None:
        """Stopped at a wall, go on by itself the free way closest to where it walked."""
        target = self._way_on()
        self._set_ref(target)
        self._start_recovery(target, t)

    def _start_recovery(self, target_h: float, t: float, *, walking: bool = False) -> None:
        """Rotate to ``target_h`` (on the spot, or walking on when ``walking``) and make the
        pending side step."""
        self._mode = _RECOVER
        self._mode_until = math.inf
        self._rec_remaining = _wrap(target_h - self._h)
        self._rec_rate = 1.5 * self._omega
        self._rec_walking = walking
        self._rec_start_h = self._h

    def _contact(self, t: float, side: str, px: float, py: float) -> None:
        """A cane contact at probe point (px, py)."""
        self._emit(t, EventKind.CANE_CONTACT, side=side)
        g = self._grid
        if math.hypot(self._x - self._contact_x, self._y - self._contact_y) < 0.3:
            self._stuck += 1
        else:
            self._stuck = 0
        self._contact_x, self._contact_y = self._x, self._y
        if self._stuck >= 2:
            # contact after contact on the spot: turn, in place, to the free way closest to
            # the heading it walked (not the one it is stuck in)
            self._v = 0.0
            self._side_remaining = 0.0
            target = self._way_on(n_dirs=24, exclude_ahead_rad=math.pi / 3)
            self._set_ref(target)
            self._start_recovery(target, t)
            return
        p = self.profile
        if side in ("ahead", "body") and self._wall_ahead():
            tr = self._turn
            if tr is not None and not tr.started:
                # the wall at the end of the corridor is the cue for the turn it was told of
                self._start_turn(tr, t, anticipated=True)
                return
            at = self._after_turn
            if (
                tr is None
                and at is not None
                and self._distance - at[3] <= EARLY_TURN_M
                and at[4] < MAX_TURN_RETRIES
                and self._retry_turn(t, at)
            ):
                return
            # a wall across the path: stop and wait for an instruction
            self._v = 0.0
            self._mode = _WAIT
            self._mode_until = t + p.wall_wait_s
            self._emit(t, EventKind.WAIT, duration_s=p.wall_wait_s)
            return
        # the wall's normal: the clearance gradient along the cane's shaft (a distance
        # field's gradient has unit length, except at corners and ridges)
        mx = self._x + 0.6 * (px - self._x)
        my = self._y + 0.6 * (py - self._y)
        e = 2.0 * g.res
        gx = g.at(mx + e, my) - g.at(mx - e, my)
        gy = g.at(mx, my + e) - g.at(mx, my - e)
        norm = math.hypot(gx, gy)
        c, s = math.cos(self._h), math.sin(self._h)
        # the side the contact came from (its normal points back at the walker)
        hx, hy = self._x - px, self._y - py
        hn = math.hypot(hx, hy) or 1.0
        nx, ny = hx / hn, hy / hn
        target = math.nan
        if norm >= 1.4 * e:  # a straight wall
            nx, ny = gx / norm, gy / norm
            tx, ty = -ny, nx
            if tx * c + ty * s < 0.0:
                tx, ty = -tx, -ty
            if tx * c + ty * s >= SHALLOW_COS:  # met at a shallow angle: re-align with it
                away = 1.0 if (tx * ny - ty * nx) > 0.0 else -1.0  # normal on the left?
                target = math.atan2(ty, tx) + away * math.radians(p.recovery_turn_deg)
                ux, uy = math.cos(target), math.sin(target)
                if g.ray(self._x, self._y, ux, uy, WAY_ON_M, BODY_RADIUS_M) < WAY_ON_M:
                    target = math.nan
        if not math.isfinite(target):  # steeply, a corner, an obstacle: the least turn away
            prefer = 1.0 if (c * ny - s * nx) > 0.0 else -1.0
            target = self._way_on(prefer=prefer, n_dirs=24)
        body = side == "body"
        self._rec_target = target
        self._side_x, self._side_y = nx, ny
        self._side_remaining = max(p.sidestep_m, 0.1) if body else p.sidestep_m
        u = float(self.rng.random())
        pause = self._exponential(p.contact_pause_mean_s)
        if body or u < p.contact_stop_prob:
            self._mode = _CONTACT
            self._mode_until = t + pause
        else:
            self._start_recovery(self._rec_target, t, walking=True)

    # ------------------------------------------------------------------ turns
    def _retry_turn(self, t: float, at: tuple[float, float, float, float, int]) -> bool:
        """The turn just made ends at a wall across the path. If the way it was told to
        take is open within :data:`TRAIL_MAX_DEG` of the intended heading, the walker only
        over- or under-rotated at the opening: it re-aligns with that way. Else it turned
        too early: it turns back, on the spot, to the free way closest to the heading
        before the turn, and keeps the turn pending: trailing the wall, it takes it where
        the cane finds the opening on the instructed side. False (nothing done) when the
        way it came from does not go on either."""
        sign, amount, h0, _, retries = at
        self._after_turn = None
        lim = math.radians(TRAIL_MAX_DEG)
        want = h0 + sign * math.radians(amount)
        fix = self._way_on(ref=want, n_dirs=24, fallback=False)
        if abs(_wrap(fix - want)) <= lim:
            # not early: it is at the opening and only turned too far (or not far enough)
            # into its edge: it re-aligns with the way it was told to take
            self._v = 0.0
            self._side_remaining = 0.0
            self._set_ref(fix)
            self._start_recovery(fix, t)
            return True
        target = self._way_on(ref=h0, n_dirs=24, free_m=TRAIL_FREE_M, fallback=False)
        if not abs(_wrap(target - h0)) <= lim:
            return False
        self._v = 0.0
        self._side_remaining = 0.0
        tr = self._new_turn(sign, amount, t, t, self_initiated=False)
        tr.trail = True
        tr.retries = retries + 1
        tr.search_m = TRAIL_SEARCH_M
        tr.pause_s = 0.0
        tr.anticipate = False
        self._set_ref(target)
        self._emit(
            t,
            EventKind.TURN_RETRY,
            direction="left" if sign > 0 else "right",
            amount_deg=amount,
            retry=tr.retries,
        )
        self._start_recovery(target, t)
        return True

    def _end_turn(self, t: float, cause: str) -> None:
        tr = self._turn
        if tr is None:
            return
        self._emit(
            t,
            EventKind.TURN_END,
            rotated_deg=math.degrees(tr.sign * tr.rotated),
            amount_deg=tr.amount_deg,
            cause=cause,
        )
        self._turn = None

    def _start_turn(self, tr: _Turn, t: float, *, anticipated: bool) -> None:
        tr.started = True
        tr.start_t = t
        tr.h0 = self._h
        self._after_turn = None
        if self._mode != _WALK:
            self._mode = _WALK
            self._mode_until = math.inf
        self._listen_t = math.inf
        if tr.self_initiated:
            self._self_turn = (tr.sign, t)
        self._emit(
            t,
            EventKind.TURN_ONSET,
            direction="left" if tr.sign > 0 else "right",
            amount_deg=tr.amount_deg,
            anticipated=anticipated,
            reliant=tr.reliant,
            self_initiated=tr.self_initiated,
        )

    # ------------------------------------------------------------------ stepping
    def step(
        self, dt_s: float, instruction: Instruction | Sequence[Instruction] | None = None
    ) -> Pose:
        """Advance ``dt_s`` seconds; ``instruction`` (or several) begins at this step's
        start. Returns the true pose at the end of the step."""
        if not dt_s > 0.0:
            raise ValueError("dt_s must be positive")
        t0 = self._t
        t1 = t0 + dt_s
        if instruction is not None:
            if isinstance(instruction, Instruction):
                self._hear(instruction, t0)
            else:
                for ins in instruction:
                    self._hear(ins, t0)
        p = self.profile
        mode = self._mode

        # ---- mode timers
        if mode != _WALK:
            if mode == _PAUSE and t0 >= self._mode_until:
                self._mode = mode = _WALK
                self._mode_until = math.inf
            elif mode == _CONTACT and t0 >= self._mode_until:
                self._start_recovery(self._rec_target, t0)
                mode = _RECOVER
            elif mode == _WAIT and t0 >= self._mode_until:
                self._go_on(t0)
                mode = _RECOVER
            elif mode == _TO_LIFT and t0 >= self._mode_until:
                self._enter_lift(t0)
                mode = _RIDE
            elif mode == _RIDE and t0 >= self._mode_until:
                self._exit_lift(t0)
                mode = _WALK

        # ---- an elevator message heard out of reach: go once in reach
        lr = self._lift_request
        if lr is not None and mode != _TO_LIFT and mode != _RIDE:
            if t0 > lr[1] or lr[0] == self._floor:
                self._lift_request = None
            elif self._go_to_lift(lr[0], t0, remembered=True):
                mode = _TO_LIFT

        # ---- a pending turn: anticipation, pause, onset
        tr = self._turn
        rot = 0.0
        if tr is None and self._announce is not None and mode == _WALK:
            self._check_announced(t0)
            tr = self._turn
        if tr is not None:
            if not tr.started:
                if (
                    tr.anticipate
                    and t0 >= tr.heard_t + MIN_REACTION_S
                    and t0 < tr.start_t
                    and mode in (_WALK, _PAUSE)
                    and self._opening(tr.sign, tr.amount_deg)
                ):
                    self._start_turn(tr, t0, anticipated=True)
                elif tr.start_t < t1 and mode != _PAUSE and (mode == _WALK or not tr.trail):
                    at = max(tr.start_t, t0)
                    go = True
                    if mode == _WALK and tr.pause_t == math.inf:  # not yet paused
                        # trailing back after an early turn, it wants the opening beside it
                        ahead = 0.0 if tr.trail else 0.5
                        if tr.search_from_m < 0.0:
                            if not self._opening(tr.sign, tr.amount_deg, SIDE_WALL_M, ahead):
                                # a wall on that side: walk on, feeling for the opening
                                tr.search_from_m = self._distance
                                go = False
                        elif self._distance - tr.search_from_m < tr.search_m:
                            if self._opening(tr.sign, tr.amount_deg, SIDE_WALL_M, ahead):
                                at = t0
                            else:
                                go = False
                        elif tr.trail:  # no opening after all: give the turn up, walk on
                            self._turn = None
                            self._emit(t0, EventKind.IGNORED, type="turn", reason="no opening")
                            go = False
                        else:
                            at = t0
                        if go and tr.pause_s > 0.0:  # stop, hesitate, then turn
                            self._mode = _PAUSE
                            self._mode_until = at + tr.pause_s
                            self._emit(at, EventKind.PAUSE, duration_s=tr.pause_s, reason="turn")
                            tr.pause_t = at
                            go = False
                    if go:
                        self._start_turn(tr, at, anticipated=False)
                mode = self._mode
                tr = self._turn  # None if it gave the turn up
            if tr is not None and tr.started:
                a = tr.start_t if tr.start_t > t0 else t0
                ang = tr.rate * (t1 - a)
                if ang >= tr.remaining:
                    te = a + tr.remaining / tr.rate
                    rot = tr.sign * tr.remaining
                    tr.rotated += tr.remaining
                    tr.remaining = 0.0
                    self._h += rot
                    rot = 0.0
                    if tr.stopping:
                        cause = "vibration"
                    elif tr.reliant:
                        cause = "limit"
                    else:
                        cause = "own"
                    self._end_turn(te, cause)
                    # it now walks the new way; a wall across it soon shows an early turn
                    self._set_ref(self._h)
                    if tr.amount_deg <= EARLY_TURN_MAX_DEG:
                        self._after_turn = (
                            tr.sign,
                            tr.amount_deg,
                            tr.h0,
                            self._distance,
                            tr.retries,
                        )
                    tr = None
                else:
                    rot = tr.sign * ang
                    tr.rotated += ang
                    tr.remaining -= ang

        # ---- a scheduled listening pause
        if t0 >= self._listen_t:
            self._listen_t = math.inf
            if mode == _WALK and self._turn is None:
                self._mode = mode = _PAUSE
                self._mode_until = t0 + self._listen_s
                self._emit(t0, EventKind.PAUSE, duration_s=self._listen_s, reason="listen")

        turning = self._turn is not None and self._turn.started
        g = self._grid

        # ---- target speed and heading change
        vpref = self._vpref
        if mode == _WALK:
            target = vpref * p.turn_speed_factor if turning else vpref
        elif mode == _RECOVER:
            target = vpref * p.recovery_speed_factor if self._rec_walking else 0.0
            step_rot = self._rec_rate * dt_s
            if abs(self._rec_remaining) <= step_rot:
                rot += self._rec_remaining
                self._rec_remaining = 0.0
                if self._side_remaining <= 0.0:
                    self._mode = _WALK
                    self._mode_until = math.inf
                    self._refractory_until = t1 + CONTACT_REFRACTORY_S
                    self._reorient = True
                    change = self._h + rot - self._rec_start_h
                    self._emit(t1, EventKind.RECOVERED, heading_change_deg=math.degrees(change))
            else:
                r = step_rot if self._rec_remaining > 0 else -step_rot
                rot += r
                self._rec_remaining -= r
        elif mode == _TO_LIFT:
            target, lift_rot = self._lift_steer(dt_s, t0)
            rot += lift_rot
        else:
            target = 0.0
        if self._slow_from <= t0 < self._slow_until:
            target *= self._slow_factor

        v = self._v
        if target > v:
            v = min(target, v + self._acc * dt_s)
        elif target < v:
            v = max(target, v - 1.5 * self._acc * dt_s)

        # ---- move (ahead, plus a side step away from a wall while recovering)
        h_mid = self._h + 0.5 * rot
        self._h += rot
        moved = 0.0
        side = 0.0
        if mode == _RECOVER and self._side_remaining > 0.0:
            side = min(self._side_remaining, SIDESTEP_SPEED_MPS * dt_s)
            self._side_remaining -= side
        if (v > 0.0 or side > 0.0) and self._mode != _RIDE:
            d = v * dt_s
            nx = self._x + d * math.cos(h_mid) + side * self._side_x
            ny = self._y + d * math.sin(h_mid) + side * self._side_y
            d = math.hypot(nx - self._x, ny - self._y)
            c1 = g.at(nx, ny)
            if (
                c1 >= BODY_RADIUS_M
                and d <= g.safe_move_m
                and g.at(self._x, self._y) >= BODY_RADIUS_M
            ):
                ok = True
            else:
                c0 = g.at(self._x, self._y)
                ok = (c1 >= BODY_RADIUS_M or c1 >= c0) and g.segment_free(self._x, self._y, nx, ny)
            if ok:
                if self._mode == _WALK and not turning and d > 0.0:
                    # the direction of travel, averaged over about REF_HEADING_M
                    ux, uy = (nx - self._x) / d, (ny - self._y) / d
                    k = d * (1.0 / REF_HEADING_M)
                    if k > 1.0:
                        k = 1.0
                    self._ref_x += k * (ux - self._ref_x)
                    self._ref_y += k * (uy - self._ref_y)
                    k = d * (1.0 / TRAVEL_HEADING_M)
                    self._travel_x += k * (ux - self._travel_x)
                    self._travel_y += k * (uy - self._travel_y)
                self._x, self._y = nx, ny
                moved = d
            else:
                v = 0.0
                self._side_remaining = 0.0
                if self._mode == _WALK and not turning:
                    self._contact(t1, "body", nx, ny)
        self._v = v
        self._distance += moved

        # ---- heel strikes (and veering at each); turning on the spot takes pivot steps
        if v > 0.05 * vpref:
            rate = self._cadence * math.sqrt(v / vpref)
            if rot != 0.0 and rate < PIVOT_CADENCE_SHARE * self._cadence:
                rate = PIVOT_CADENCE_SHARE * self._cadence
        elif rot != 0.0 or side > 0.0:
            rate = PIVOT_CADENCE_SHARE * self._cadence
        else:
            rate = 0.0
        if rate > 0.0:
            ph = self._phase + rate * dt_s
            while ph >= 1.0:
                ph -= 1.0
                self._steps += 1
                if self._mode == _WALK and not turning and v > 0.0:
                    dh = self._bias + self._noise * self._normal()
                    if self._reorient:
                        dh += self._init_sd * self._normal()
                        self._reorient = False
                    self._h += dh
            self._phase = ph

        # ---- the cane
        if self._mode == _WALK and not turning and moved > 0.0 and t1 >= self._refractory_until:
            self._probe(t1)

        self._t = t1
        self._pose = Pose(self._x, self._y, _wrap(self._h), self._floor)
        return self._pose

    def _probe(self, t: float) -> None:
        g = self._grid
        c, s = math.cos(self._h), math.sin(self._h)
        r = self._reach
        x, y = self._x, self._y
        half = 0.5 * g.res
        fx, fy = x + r * c, y + r * s
        if g.at(fx, fy) < half:
            self._contact(t, "ahead", fx, fy)
            return
        fx, fy = x + 0.5 * r * c, y + 0.5 * r * s
        if g.at(fx, fy) < half:
            self._contact(t, "ahead", fx, fy)
            return
        cw, sw = self._sw_c, self._sw_s
        lx, ly = x + r * (c * cw - s * sw), y + r * (s * cw + c * sw)
        if g.at(lx, ly) < half:
            self._contact(t, "left", lx, ly)
            return
        rx, ry = x + r * (c * cw + s * sw), y + r * (s * cw - c * sw)
        if g.at(rx, ry) < half:
            self._contact(t, "right", rx, ry)

    def _check_announced(self, t: float) -> None:
        ann = self._announce
        if ann is None:
            return
        sign, amount, d0, ahead, anticipate = ann
        walked = self._distance - d0
        if walked > ahead + 8.0:
            self._announce = None
            return
        if not anticipate:
            return
        if walked >= max(0.0, ahead - 3.0) and self._opening(sign, amount):
            self._announce = None
            tr = self._new_turn(sign, amount, t, t, self_initiated=True)
            self._start_turn(tr, t, anticipated=True)

    # ------------------------------------------------------------------ elevator
    def _lift_steer(self, dt_s: float, t: float) -> tuple[float, float]:
        assert self._lift is not None
        door = self._lift[0]
        dx, dy = door.x - self._x, door.y - self._y
        dist = math.hypot(dx, dy)
        if dist < 0.35:
            self._enter_lift(t)
            return 0.0, 0.0
        aim = math.atan2(dy, dx)
        look = min(dist, LIFT_LOOK_M)
        g = self._grid
        if g.ray(self._x, self._y, dx / dist, dy / dist, look, BODY_RADIUS_M) < look:
            # the straight line is blocked: along the free direction closest to the bearing
            # (kept while it stays free and within 90 deg of it)
            prev = self._lift_aim
            if not (
                math.isfinite(prev)
                and abs(_wrap(prev - aim)) < 0.5 * math.pi
                and g.ray(self._x, self._y, math.cos(prev), math.sin(prev), look, BODY_RADIUS_M)
                >= look
            ):
                prev = self._way_on(ref=aim, free_m=look)
            aim = prev
        self._lift_aim = aim
        err = _wrap(aim - self._h)
        step = 1.5 * self._omega * dt_s
        rot = err if abs(err) <= step else math.copysign(step, err)
        target = 0.6 * self._vpref if abs(err) < math.radians(20.0) else 0.0
        target = min(target, dist / max(dt_s, 1e-9))
        return target, rot

    def _enter_lift(self, t: float) -> None:
        assert self._lift is not None
        door, dest = self._lift
        p = self.profile
        n = floors_between(door.floor, dest.floor)
        if door.kind is LinkKind.ELEVATOR:
            ride = p.elevator_board_s + p.elevator_per_floor_s * n
        elif door.kind is LinkKind.ESCALATOR:
            ride = 2.0 + 0.6 * p.stairs_per_floor_s * n
        else:
            ride = 2.0 + p.stairs_per_floor_s * n
        self._v = 0.0
        self._x, self._y = door.x, door.y
        self._mode = _RIDE
        self._mode_until = t + ride
        self._emit(
            t,
            EventKind.ELEVATOR_ENTER,
            via=door.kind.value,
            from_floor=door.floor,
            to_floor=dest.floor,
            ride_s=ride,
        )

    def _exit_lift(self, t: float) -> None:
        assert self._lift is not None
        door, dest = self._lift
        self._lift = None
        self._floor = dest.floor
        self._grid = self._grids[dest.floor]
        self._x, self._y = dest.x, dest.y
        self._h = self._freest_heading(exclude_back=False)
        self._set_ref(self._h)
        self._travel_x, self._travel_y = self._ref_x, self._ref_y
        self._after_turn = None
        self._mode = _WALK
        self._mode_until = math.inf
        self._v = 0.0
        self._reorient = True
        self._refractory_until = t + CONTACT_REFRACTORY_S
        self._emit(t, EventKind.ELEVATOR_EXIT, via=door.kind.value, floor=dest.floor)
