"""The policy interface, and a route tracker that policies share.

A policy sees only what the phone sees: the localizer's estimate of the walker's pose and
whether an utterance is still playing (:class:`Observation`). It answers each update with
the instructions to start now (:class:`Policy`). Both are defined in
:mod:`pingnav.mdp.guidance` (below the packages that use them) and re-exported here.

:class:`RouteTracker` projects an estimate onto a :class:`~pingnav.building.route.Route`:
distance along the route, signed lateral offset, route heading and heading error, the
current *leg* (a stretch between consecutive turns and floor changes), the distance left
to the leg's end and to the next turn. Progress is measured along the route as a whole
(``Route.cum_m``) and kept monotone in the sense that noise cannot drag it back onto an
earlier leg: the projection searches the current leg and a few legs ahead, and goes back
to the previous leg (of the same floor) only when the estimate is clearly there: farther
than ``back_leg_m`` from the current and later legs, and nearer to the previous one by more
than ``back_margin_m``. It goes back one leg per update, so a walker returning along
several legs is followed leg by leg. Within the current leg the projection follows the
estimate both ways, so walking the wrong way shows as falling progress and a heading error
near 180 deg (measured against the route at the walker's position, the previous leg's
direction once the tracker is back on it). A candidate far ahead
along the route is penalized by ``jump_weight`` times the part of its jump beyond
``max_jump_m`` (added to its distance), so that a corridor passing close to an earlier one
(a U-shaped route) does not capture the estimate, while a localizer that jumps ahead is
followed within an update or two.

Progress is made only on the estimate's floor: when the estimate appears on another floor
the tracker jumps to the route part on that floor (the first part after the current one;
else the part visited last on that floor).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from pingnav.building.model import DEFAULT_WIDTH_M, FloorPlan, LinkKind
from pingnav.building.route import FloorChange, Route, RouteOptions, Turn, wrap_angle
from pingnav.mdp.guidance import Observation, Policy
from pingnav.mdp.state import Pose

__all__ = ["Leg", "Observation", "Policy", "RouteTracker", "Step", "TrackPoint"]


# ---------------------------------------------------------------------------- route legs
_CONNECTOR_WALK = frozenset({LinkKind.ESCALATOR, LinkKind.STAIRS})


@dataclass(frozen=True)
class Leg:
    """A stretch of the route on one floor between consecutive turns / floor changes.

    Distances are along the route [m] (``Route.cum_m`` coordinates). ``turn`` is the turn
    at the leg's end, ``floor_change`` the ride that follows the leg; both ``None`` on the
    last leg (``is_last``), which ends at the goal.
    """

    index: int
    start_m: float
    end_m: float
    floor: int
    seg_lo: int
    """First route segment (``points[i] -> points[i+1]``) of the leg."""
    seg_hi: int
    """One past the last route segment of the leg."""
    part: int
    """Index of the run of legs on one floor (between floor changes) the leg belongs to."""
    heading_start_rad: float
    """Route heading at the leg's start [rad]."""
    heading_end_rad: float
    """Route heading on the leg's last segment [rad]."""
    next_heading_rad: float | None
    """Heading to take at the leg's end turn [rad] (that of the next leg a few metres in)."""
    kind: LinkKind
    """Escalator or stairs when the leg runs on such a link, else the first link's kind."""
    min_width_m: float
    """Narrowest corridor width along the leg [m]."""
    turn: Turn | None
    floor_change: FloorChange | None
    next_turn: Turn | None
    """The first turn at or after the leg's end (the next turn to make)."""
    is_last: bool

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m

    @property
    def on_connector(self) -> bool:
        """The leg runs on an escalator or stairs (NavCog's shorter thresholds apply)."""
        return self.kind in _CONNECTOR_WALK


Step = Leg | FloorChange
"""A step of the navigation: walk a leg, or ride a connector to another floor."""


@dataclass(frozen=True, slots=True)
class TrackPoint:
    """An estimate projected onto the route.

    ``s_m`` is the distance along the route [m]; ``offset_m`` the signed lateral offset
    (left of the route positive) and ``distance_m`` its size [m] (infinite when the
    estimate's floor has no route part). Headings are radians counter-clockwise from +x;
    ``heading_error_rad`` is the estimate's heading less the route's, wrapped to [-pi, pi).
    ``leg`` is the tracker's leg (-1 when the route has none), ``to_leg_end_m`` what is
    left of it, ``next_turn`` the next turn at or after the leg's end and
    ``to_next_turn_m`` the distance to it (infinite without one). ``width_m`` is the
    corridor width of the link at the projection.
    """

    s_m: float
    offset_m: float
    distance_m: float
    route_heading_rad: float
    heading_error_rad: float
    leg: int
    to_leg_end_m: float
    next_turn: Turn | None
    to_next_turn_m: float
    width_m: float
    on_route_floor: bool
    segment: int


class RouteTracker:
    """Projects pose estimates onto a route, keeping progress monotone (see module doc).

    ``plan`` supplies the corridor widths of the route's links (``DEFAULT_WIDTH_M`` where
    it is not given). ``legs_ahead`` legs after the current one are searched (NavCog checks
    3 links); ``back_leg_m``, ``back_margin_m``, ``max_jump_m`` [m] and ``jump_weight`` [1]
    are explained in the module docstring (the defaults, 5 m and no margin, are
    conservative; :class:`~pingnav.planning.navcog.NavCogPolicy` uses 3 m and 1 m);
    ``vector_min_segments`` is the search size from which numpy is used instead of a
    plain loop (a loop is faster over the few segments of ordinary legs).
    """

    def __init__(
        self,
        route: Route,
        plan: FloorPlan | None = None,
        *,
        legs_ahead: int = 3,
        back_leg_m: float = 5.0,
        back_margin_m: float = 0.0,
        max_jump_m: float = 3.0,
        jump_weight: float = 0.25,
        vector_min_segments: int = 40,
    ) -> None:
        self.route = route
        self.legs_ahead = int(legs_ahead)
        self.back_leg_m = float(back_leg_m)
        self.back_margin_m = float(back_margin_m)
        self.max_jump_m = float(max_jump_m)
        self.jump_weight = float(jump_weight)
        self.vector_min_segments = int(vector_min_segments)
        self._build(plan)
        self.reset()

    # ------------------------------------------------------------------ construction
    def _build(self, plan: FloorPlan | None) -> None:
        route = self.route
        pts = np.asarray(route.points, dtype=float).reshape(-1, 2)
        fl = np.asarray(route.point_floors, dtype=int).reshape(-1)
        cum = np.asarray(route.cum_m, dtype=float).reshape(-1)
        nseg = max(len(pts) - 1, 0)
        a = pts[:-1]
        d = pts[1:] - pts[:-1]
        geo = np.hypot(d[:, 0], d[:, 1])
        len2 = geo * geo
        inv2 = np.where(len2 > 1e-18, 1.0 / np.where(len2 > 1e-18, len2, 1.0), 0.0)
        s0 = cum[:-1]
        ds = cum[1:] - cum[:-1]
        heading = np.arctan2(d[:, 1], d[:, 0])
        # link of each segment, by the segment's middle along the route
        lengths = np.asarray(route.link_lengths_m, dtype=float)
        kinds: list[LinkKind] = [LinkKind.WALKWAY] * nseg
        widths: list[float] = [DEFAULT_WIDTH_M] * nseg
        if len(lengths):
            bounds = np.cumsum(lengths)
            mid = 0.5 * (s0 + cum[1:])
            li = np.minimum(np.searchsorted(bounds, mid, side="left"), len(lengths) - 1)
            for i, k in enumerate(li.tolist()):
                kinds[i] = route.link_kinds[k]
                lk = plan.links.get(route.links[k]) if plan is not None else None
                if lk is not None:
                    widths[i] = float(lk.width_m)
        # rides: the stretches of floor changes along the route
        rides: list[tuple[float, float, FloorChange]] = []
        for fc in route.floor_changes:
            ride = sum(
                ln
                for lid, ln in zip(route.links, route.link_lengths_m, strict=True)
                if lid in fc.links
            )
            rides.append((fc.at_m, fc.at_m + ride, fc))
        eps = 1e-6

        def ride_of(i: int) -> FloorChange | None:
            if fl[i] != fl[i + 1]:
                for lo, hi, fc in rides:
                    if lo - eps <= s0[i] <= hi + eps:
                        return fc
                return rides[0][2] if rides else None  # pragma: no cover - defensive
            if ds[i] > 0:
                m = s0[i] + 0.5 * ds[i]
                for lo, hi, fc in rides:
                    if lo + eps < m < hi - eps:
                        return fc
            return None

        turn_at: dict[int, Turn] = {}
        for t in route.turns:
            for i in range(1, len(pts) - 1):
                if (
                    abs(cum[i] - t.at_m) < eps
                    and fl[i] == t.floor
                    and abs(pts[i, 0] - t.x) < eps
                    and abs(pts[i, 1] - t.y) < eps
                ):
                    turn_at[i] = t
                    break
        # scan the segments into legs and rides
        raw: list[tuple[int, int, Turn | None]] = []  # (seg_lo, seg_hi, turn at the end)
        tokens: list[tuple[str, int]] = []  # ("leg", raw index) or ("ride", fc index)
        fc_index = {id(fc): k for k, fc in enumerate(route.floor_changes)}
        lo: int | None = None

        def close(hi: int, turn: Turn | None) -> None:
            assert lo is not None
            if any(geo[j] > 1e-9 for j in range(lo, hi)):
                raw.append((lo, hi, turn))
                tokens.append(("leg", len(raw) - 1))

        for i in range(nseg):
            ride_fc = ride_of(i)
            if ride_fc is not None:
                if lo is not None:
                    close(i, None)
                    lo = None
                k = fc_index[id(ride_fc)]
                if not tokens or tokens[-1] != ("ride", k):
                    tokens.append(("ride", k))
                continue
            if lo is not None and i in turn_at:
                close(i, turn_at[i])
                lo = None
            if lo is None:
                lo = i
        if lo is not None:
            close(nseg, None)

        def walk_heading(j_lo: int, j_hi: int, last: bool) -> float:
            rng = range(j_hi - 1, j_lo - 1, -1) if last else range(j_lo, j_hi)
            for j in rng:
                if geo[j] > 1e-9:
                    return float(heading[j])
            return 0.0  # pragma: no cover - legs have a walkable segment

        # a leg's part: legs not separated by a ride
        parts: list[int] = []
        part = -1
        prev_leg_token = False
        for kind, _ in tokens:
            if kind == "leg":
                if not prev_leg_token:
                    part += 1
                parts.append(part)
                prev_leg_token = True
            else:
                prev_leg_token = False
        merge = RouteOptions().turn_merge_m
        legs: list[Leg] = []
        steps: list[Step] = []
        leg_pos = [p for p, (kind, _) in enumerate(tokens) if kind == "leg"]
        turns = route.turns
        for j, (slo, shi, turn) in enumerate(raw):
            p = leg_pos[j]
            following = tokens[p + 1] if p + 1 < len(tokens) else None
            fc_next = (
                route.floor_changes[following[1]] if following and following[0] == "ride" else None
            )
            start_m, end_m = float(cum[slo]), float(cum[shi])
            next_heading: float | None = None
            if turn is not None and j + 1 < len(raw):
                nlo, nhi, _ = raw[j + 1]
                # the heading a few metres into the next leg (past bends merged into the turn)
                target = min(turn.at_m + merge, float(cum[nhi]))
                next_heading = walk_heading(nlo, nhi, True)
                for q in range(nlo, nhi):
                    if geo[q] > 1e-9 and target <= s0[q] + ds[q] + eps:
                        next_heading = float(heading[q])
                        break
            seg_kinds = [kinds[q] for q in range(slo, shi)]
            kind = next((k for k in seg_kinds if k in _CONNECTOR_WALK), seg_kinds[0])
            nxt = next((t for t in turns if t.at_m >= end_m - eps), None)
            legs.append(
                Leg(
                    index=j,
                    start_m=start_m,
                    end_m=end_m,
                    floor=int(fl[slo]),
                    seg_lo=slo,
                    seg_hi=shi,
                    part=parts[j],
                    heading_start_rad=walk_heading(slo, shi, False),
                    heading_end_rad=walk_heading(slo, shi, True),
                    next_heading_rad=next_heading,
                    kind=kind,
                    min_width_m=min(widths[q] for q in range(slo, shi)),
                    turn=turn,
                    floor_change=fc_next,
                    next_turn=nxt,
                    is_last=following is None,
                )
            )
        for kind_, k in tokens:
            steps.append(legs[k] if kind_ == "leg" else route.floor_changes[k])
        self.legs: tuple[Leg, ...] = tuple(legs)
        self.steps: tuple[Step, ...] = tuple(steps)
        """The navigation in order: legs to walk and floor changes to ride."""
        # per-segment tables as Python lists (fast scalar access in the loop)
        self._ax = a[:, 0].tolist()
        self._ay = a[:, 1].tolist()
        self._dx = d[:, 0].tolist()
        self._dy = d[:, 1].tolist()
        self._inv2 = inv2.tolist()
        self._geo = geo.tolist()
        self._s0 = s0.tolist()
        self._ds = ds.tolist()
        self._heading = heading.tolist()
        self._width = widths
        # and as arrays for the vectorized search
        self._ax_np = np.ascontiguousarray(a[:, 0])
        self._ay_np = np.ascontiguousarray(a[:, 1])
        self._dx_np = np.ascontiguousarray(d[:, 0])
        self._dy_np = np.ascontiguousarray(d[:, 1])
        self._inv2_np = inv2
        self._s0_np = s0
        self._ds_np = ds
        seg_leg = [-1] * nseg
        for lg in legs:
            for q in range(lg.seg_lo, lg.seg_hi):
                seg_leg[q] = lg.index
        self._seg_leg = seg_leg
        # search windows: legs k .. k + legs_ahead within k's part
        self._win: list[tuple[int, int]] = []
        for lg in legs:
            last = lg.index
            while (
                last + 1 < len(legs)
                and last + 1 - lg.index <= self.legs_ahead
                and legs[last + 1].part == lg.part
            ):
                last += 1
            self._win.append((lg.seg_lo, legs[last].seg_hi))
        self._leg_floor = [lg.floor for lg in legs]
        n_parts = (parts[-1] + 1) if parts else 0
        self._part_first = [next(lg.index for lg in legs if lg.part == p) for p in range(n_parts)]
        self._part_floor = [legs[self._part_first[p]].floor for p in range(n_parts)]

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the route's start."""
        self._leg = 0 if self.legs else -1
        self._s = self.legs[0].start_m if self.legs else 0.0
        self._part_leg: dict[int, int] = {}
        self._part_s: dict[int, float] = {}

    def fork(self) -> RouteTracker:
        """A copy whose progress goes on on its own (the route's tables shared)."""
        twin = copy.copy(self)
        twin._part_leg = dict(self._part_leg)
        twin._part_s = dict(self._part_s)
        return twin

    @property
    def leg(self) -> int:
        """The current leg's index (-1 when the route has no leg)."""
        return self._leg

    @property
    def s_m(self) -> float:
        """The last progress along the route [m]."""
        return self._s

    @property
    def leg_left_m(self) -> float | None:
        """How much of the current leg lies ahead of the last progress [m] (None when
        the route has no leg)."""
        if not 0 <= self._leg < len(self.legs):
            return None
        return float(self.legs[self._leg].end_m - self._s)

    # ------------------------------------------------------------------ queries
    def update(self, pose: Pose) -> TrackPoint:
        """Project ``pose`` onto the route and advance the tracker's progress."""
        k = self._leg
        if k < 0:
            return self._off_floor(pose)
        if self._leg_floor[k] != pose.floor:
            k = self._jump(pose.floor)
            if k < 0:
                return self._off_floor(pose)
        lo, hi = self._win[k]
        x, y = pose.x, pose.y
        i, t, dist, s = self._search(x, y, lo, hi, self._s)
        if dist > self.back_leg_m and k > 0 and self.legs[k - 1].part == self.legs[k].part:
            prev = self.legs[k - 1]
            pi, pt, pd, ps = self._search(x, y, prev.seg_lo, prev.seg_hi, math.inf)
            if pd + self.back_margin_m < dist:
                i, t, dist, s = pi, pt, pd, ps
        leg = self._seg_leg[i]
        self._leg = leg
        self._s = s
        lg = self.legs[leg]
        self._part_leg[lg.part] = leg
        self._part_s[lg.part] = s
        return self._point(pose, i, t, dist, s, lg)

    def project(self, x: float, y: float, floor: int) -> tuple[float, float]:
        """Nearest point of the whole route on ``floor``, by brute force over all legs:
        ``(s_m, distance_m)``; ``(nan, inf)`` when the floor has no leg. Stateless."""
        best = (math.nan, math.inf)
        for lg in self.legs:
            if lg.floor != floor:
                continue
            _, _, dist, s = self._search(x, y, lg.seg_lo, lg.seg_hi, math.inf)
            if dist < best[1]:
                best = (s, dist)
        return best

    def locate_on_leg(self, x: float, y: float, leg: int) -> tuple[float, float]:
        """Projection of ``(x, y)`` onto one leg: ``(s_m, signed offset_m, left +)``."""
        lg = self.legs[leg]
        i, _, dist, s = self._search(x, y, lg.seg_lo, lg.seg_hi, math.inf)
        return s, math.copysign(dist, self._cross(x, y, i))

    # ------------------------------------------------------------------ internals
    def _search(
        self, x: float, y: float, lo: int, hi: int, s_prev: float
    ) -> tuple[int, float, float, float]:
        """Best segment in ``[lo, hi)``: (index, t, distance, s). Candidates beyond
        ``s_prev + max_jump_m`` along the route score ``jump_weight`` per metre beyond."""
        if hi - lo >= self.vector_min_segments:
            return self._search_np(x, y, lo, hi, s_prev)
        ax, ay, dx, dy, inv2 = self._ax, self._ay, self._dx, self._dy, self._inv2
        s0, ds = self._s0, self._ds
        reach = s_prev + self.max_jump_m
        w = self.jump_weight
        best = math.inf
        bi, bt, bd, bs = lo, 0.0, math.inf, s0[lo] if lo < len(s0) else 0.0
        for i in range(lo, hi):
            rx = x - ax[i]
            ry = y - ay[i]
            ddx = dx[i]
            ddy = dy[i]
            t = (rx * ddx + ry * ddy) * inv2[i]
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            ex = rx - t * ddx
            ey = ry - t * ddy
            dist = math.sqrt(ex * ex + ey * ey)
            s = s0[i] + t * ds[i]
            score = dist + (s - reach) * w if s > reach else dist
            if score < best:
                best, bi, bt, bd, bs = score, i, t, dist, s
        return bi, bt, bd, bs

    def _search_np(
        self, x: float, y: float, lo: int, hi: int, s_prev: float
    ) -> tuple[int, float, float, float]:
        dx = self._dx_np[lo:hi]
        dy = self._dy_np[lo:hi]
        rx = x - self._ax_np[lo:hi]
        ry = y - self._ay_np[lo:hi]
        t = (rx * dx + ry * dy) * self._inv2_np[lo:hi]
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        rx -= t * dx
        ry -= t * dy
        dist = np.hypot(rx, ry)
        s = self._s0_np[lo:hi] + t * self._ds_np[lo:hi]
        excess = s - (s_prev + self.max_jump_m)
        np.maximum(excess, 0.0, out=excess)
        j = int((dist + self.jump_weight * excess).argmin())
        return lo + j, float(t[j]), float(dist[j]), float(s[j])

    def _cross(self, x: float, y: float, i: int) -> float:
        return self._dx[i] * (y - self._ay[i]) - self._dy[i] * (x - self._ax[i])

    def _point(self, pose: Pose, i: int, t: float, dist: float, s: float, lg: Leg) -> TrackPoint:
        cross = self._cross(pose.x, pose.y, i)
        offset = -dist if cross < 0.0 else dist
        h = self._heading[i]
        nt = lg.next_turn
        return TrackPoint(
            s_m=s,
            offset_m=offset,
            distance_m=dist,
            route_heading_rad=h,
            heading_error_rad=wrap_angle(pose.heading_rad - h),
            leg=lg.index,
            to_leg_end_m=lg.end_m - s,
            next_turn=nt,
            to_next_turn_m=(nt.at_m - s) if nt is not None else math.inf,
            width_m=self._width[i],
            on_route_floor=True,
            segment=i,
        )

    def _jump(self, floor: int) -> int:
        """Move to the route part on ``floor``: the first after the current one, else the
        last visited one on that floor; -1 (and no move) when the floor has none."""
        cur = self.legs[self._leg].part
        after = [p for p in range(cur + 1, len(self._part_floor)) if self._part_floor[p] == floor]
        before = [p for p in range(cur, -1, -1) if self._part_floor[p] == floor]
        if after:
            p = after[0]
        elif before:
            p = before[0]
        else:
            return -1
        k = self._part_leg.get(p, self._part_first[p])
        self._leg = k
        self._s = self._part_s.get(p, self.legs[k].start_m)
        return k

    def _off_floor(self, pose: Pose) -> TrackPoint:
        k = self._leg
        lg = self.legs[k] if k >= 0 else None
        h = lg.heading_start_rad if lg is not None else 0.0
        nt = lg.next_turn if lg is not None else None
        return TrackPoint(
            s_m=self._s,
            offset_m=math.inf,
            distance_m=math.inf,
            route_heading_rad=h,
            heading_error_rad=wrap_angle(pose.heading_rad - h),
            leg=k,
            to_leg_end_m=(lg.end_m - self._s) if lg is not None else 0.0,
            next_turn=nt,
            to_next_turn_m=(nt.at_m - self._s) if nt is not None else math.inf,
            width_m=DEFAULT_WIDTH_M,
            on_route_floor=False,
            segment=-1,
        )
