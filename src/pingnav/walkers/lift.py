"""Elevators, stairs and escalators: walking to a connector's door, riding, and leaving on
the new floor (:class:`Lift`; ``docs/walker.md`` says when the walker goes)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pingnav.building.model import FloorPlan, LinkKind
from pingnav.building.route import wrap_angle as _wrap
from pingnav.walkers.body import Body, WalkerMode
from pingnav.walkers.events import EventKind
from pingnav.walkers.profile import WalkerProfile
from pingnav.walkers.recovery import Recovery
from pingnav.walkers.turns import Turns

_RANK = {LinkKind.ELEVATOR: 0, LinkKind.STAIRS: 1, LinkKind.ESCALATOR: 2}


@dataclass(frozen=True)
class ConnectorNode:
    """A connector link's end: ``node`` of ``kind`` at (x, y) on ``floor``."""

    node: str
    kind: LinkKind
    x: float
    y: float
    floor: int
    group: int
    """Nodes joined by connector links of one kind share a group (one elevator shaft)."""

    def __deepcopy__(self, memo: dict[int, Any]) -> ConnectorNode:
        """The node itself: it is frozen, so copies of a walker share it."""
        return self


def connector_nodes(plan: FloorPlan) -> tuple[ConnectorNode, ...]:
    """The ends of ``plan``'s connector links (elevators, stairs, escalators), grouped by
    shaft."""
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
        out.append(ConnectorNode(n.id, LinkKind(kind_node[0]), n.x, n.y, n.floor, g))
    return tuple(out)


def floors_between(a: int, b: int) -> int:
    """Floors travelled from level ``a`` to ``b`` (no floor 0 between -1 and 1)."""
    n = abs(b - a)
    if (a < 0 < b) or (b < 0 < a):
        n -= 1
    return n


class Lift:
    """The walker's use of connectors: the one it is heading for or riding (door and
    destination), an elevator message remembered, and its aim on the way to the door."""

    __slots__ = ("aim", "body", "connectors", "lift", "profile", "recovery", "request", "turns")

    def __init__(
        self,
        body: Body,
        profile: WalkerProfile,
        recovery: Recovery,
        turns: Turns,
        connectors: tuple[ConnectorNode, ...],
    ) -> None:
        self.body = body
        self.profile = profile
        self.recovery = recovery
        self.turns = turns
        self.connectors = connectors
        self.lift: tuple[ConnectorNode, ConnectorNode] | None = None
        """(door, destination) of the connector it heads for or rides."""
        self.request: tuple[int, float] | None = None
        """(floor, until when [s]) of an elevator message heard out of reach."""
        self.aim = math.nan
        """The heading [rad] it walks to the door along."""

    def hear_floor_change(self, floor: int, t: float) -> None:
        """An elevator message (to ``floor``) heard at ``t`` [s]: go to a connector in reach,
        else remember it a while."""
        b = self.body
        if floor == b.floor or floor not in b.grids:
            b.emit(t, EventKind.IGNORED, type="information", reason="no such floor")
            return
        if not self.go_to(floor, t):
            # out of reach: remember it a while, the walker may be walking toward the door
            self.request = (floor, t + b.cfg.elevator_memory_s)
            b.emit(t, EventKind.IGNORED, type="information", reason="no connector near")

    def follow_request(self, t: float) -> None:
        """A remembered elevator message at ``t`` [s]: forgotten when expired (or on its
        floor), followed once a connector is in reach."""
        lr = self.request
        mode = self.body.mode
        if lr is not None and mode is not WalkerMode.TO_LIFT and mode is not WalkerMode.RIDE:
            if t > lr[1] or lr[0] == self.body.floor:
                self.request = None
            else:
                self.go_to(lr[0], t, remembered=True)

    def go_to(self, floor: int, t: float, *, remembered: bool = False) -> bool:
        """Head for the nearest elevator within ``elevator_reach_m`` (else stairs or
        escalator within ``stairs_reach_m``) that goes to ``floor``, if any (True)."""
        b = self.body
        cfg = b.cfg
        best: tuple[int, float, ConnectorNode, ConnectorNode] | None = None
        for c in self.connectors:
            if c.floor != b.floor:
                continue
            d = math.hypot(c.x - b.x, c.y - b.y)
            if d > (cfg.elevator_reach_m if c.kind is LinkKind.ELEVATOR else cfg.stairs_reach_m):
                continue
            dest = next(
                (o for o in self.connectors if o.group == c.group and o.floor == floor), None
            )
            if dest is None:
                continue
            key = (_RANK[c.kind], d)
            if best is None or key < best[:2]:
                best = (key[0], key[1], c, dest)
        if best is None:
            return False
        self.turns.end_running(t)
        b.emit(
            t,
            EventKind.TO_ELEVATOR,
            via=best[2].kind.value,
            distance_m=best[1],
            remembered=remembered,
        )
        self.turns.clear()
        self.request = None
        self.lift = (best[2], best[3])
        self.aim = math.nan
        b.mode = WalkerMode.TO_LIFT
        self.recovery.side_remaining = 0.0
        # a safety net: whatever blocks it, it boards after this long
        b.mode_until = t + cfg.lift_timeout_s + cfg.lift_timeout_per_m_s * best[1] / b.vpref
        return True

    def steer(self, dt_s: float, t: float) -> tuple[float, float]:
        """One step of ``dt_s`` [s] at ``t`` [s] toward the door: the target speed [m/s] and
        the rotation [rad]; at the door, it boards."""
        assert self.lift is not None
        b = self.body
        cfg = b.cfg
        door = self.lift[0]
        dx, dy = door.x - b.x, door.y - b.y
        dist = math.hypot(dx, dy)
        if dist < cfg.lift_door_m:
            self.enter(t)
            return 0.0, 0.0
        aim = math.atan2(dy, dx)
        look = min(dist, cfg.lift_look_m)
        g = b.grid
        body_r = cfg.body_radius_m
        if g.ray(b.x, b.y, dx / dist, dy / dist, look, body_r) < look:
            # the straight line is blocked: along the free direction closest to the bearing
            # (kept while it stays free and within 90 deg of it)
            prev = self.aim
            if not (
                math.isfinite(prev)
                and abs(_wrap(prev - aim)) < 0.5 * math.pi
                and g.ray(b.x, b.y, math.cos(prev), math.sin(prev), look, body_r) >= look
            ):
                prev = b.way_on(ref=aim, free_m=look)
            aim = prev
        self.aim = aim
        err = _wrap(aim - b.h)
        step = cfg.recovery_rate_factor * b.omega * dt_s
        rot = err if abs(err) <= step else math.copysign(step, err)
        facing = abs(err) < math.radians(cfg.lift_aim_deg)
        target = cfg.lift_speed_share * b.vpref if facing else 0.0
        target = min(target, dist / max(dt_s, 1e-9))
        return target, rot

    def ride_s(self, door: ConnectorNode, dest: ConnectorNode) -> float:
        """How long the ride from ``door`` to ``dest`` takes [s] (elevator, escalator or
        stairs)."""
        p = self.profile
        cfg = self.body.cfg
        n = floors_between(door.floor, dest.floor)
        if door.kind is LinkKind.ELEVATOR:
            return p.elevator_board_s + p.elevator_per_floor_s * n
        if door.kind is LinkKind.ESCALATOR:
            return cfg.stairs_board_s + cfg.escalator_floor_share * p.stairs_per_floor_s * n
        return cfg.stairs_board_s + p.stairs_per_floor_s * n

    def enter(self, t: float) -> None:
        """Board at ``t`` [s]: stand at the door, riding."""
        assert self.lift is not None
        b = self.body
        door, dest = self.lift
        ride = self.ride_s(door, dest)
        b.v = 0.0
        b.x, b.y = door.x, door.y
        b.mode = WalkerMode.RIDE
        b.mode_until = t + ride
        b.emit(
            t,
            EventKind.ELEVATOR_ENTER,
            via=door.kind.value,
            from_floor=door.floor,
            to_floor=dest.floor,
            ride_s=ride,
        )

    def exit(self, t: float) -> None:
        """Leave at ``t`` [s] at the destination node, facing its freest direction."""
        assert self.lift is not None
        b = self.body
        door, dest = self.lift
        self.lift = None
        b.set_floor(dest.floor)
        b.x, b.y = dest.x, dest.y
        b.h = b.freest_heading(exclude_back=False)
        b.set_ref(b.h)
        b.travel_x, b.travel_y = b.ref_x, b.ref_y
        self.turns.after_turn = None
        b.walk()
        b.v = 0.0
        b.reorient = True
        b.refractory_until = t + b.cfg.contact_refractory_s
        b.emit(t, EventKind.ELEVATOR_EXIT, via=door.kind.value, floor=dest.floor)
