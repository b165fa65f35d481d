"""The cane (or the dog): probing ahead, and what a contact with a wall makes the walker do
(:class:`Cane`; ``docs/walker.md`` says how)."""

from __future__ import annotations

import math

from pingnav.walkers.body import Body, Draws, WalkerMode
from pingnav.walkers.events import EventKind
from pingnav.walkers.profile import WalkerProfile
from pingnav.walkers.recovery import Recovery
from pingnav.walkers.turns import Turns


class Cane:
    """The walker's cane: its probes, and its reactions to contacts (where the last one was
    and how many came on the spot)."""

    __slots__ = ("body", "contact_x", "contact_y", "draws", "profile", "recovery", "stuck", "turns")

    def __init__(
        self,
        body: Body,
        profile: WalkerProfile,
        draws: Draws,
        recovery: Recovery,
        turns: Turns,
    ) -> None:
        self.body = body
        self.profile = profile
        self.draws = draws
        self.recovery = recovery
        self.turns = turns
        self.contact_x = math.inf
        self.contact_y = math.inf
        self.stuck = 0
        """Contacts in a row on the spot."""

    def probe(self, t: float) -> None:
        """Probe the floor at time ``t`` [s]: ahead at the reach and half of it, then at the
        sweep to the left and the right; the first probe in a wall is a contact."""
        b = self.body
        g = b.grid
        c, s = math.cos(b.h), math.sin(b.h)
        r = b.reach
        x, y = b.x, b.y
        half = 0.5 * g.res
        fx, fy = x + r * c, y + r * s
        if g.at(fx, fy) < half:
            self.contact(t, "ahead", fx, fy)
            return
        fx, fy = x + 0.5 * r * c, y + 0.5 * r * s
        if g.at(fx, fy) < half:
            self.contact(t, "ahead", fx, fy)
            return
        cw, sw = b.sw_c, b.sw_s
        lx, ly = x + r * (c * cw - s * sw), y + r * (s * cw + c * sw)
        if g.at(lx, ly) < half:
            self.contact(t, "left", lx, ly)
            return
        rx, ry = x + r * (c * cw + s * sw), y + r * (s * cw - c * sw)
        if g.at(rx, ry) < half:
            self.contact(t, "right", rx, ry)

    def contact(self, t: float, side: str, px: float, py: float) -> None:
        """A cane contact at probe point (px, py) at ``t`` [s] (``side``: left, ahead,
        right, or body when a move was blocked)."""
        b = self.body
        cfg = b.cfg
        rec = self.recovery
        b.emit(t, EventKind.CANE_CONTACT, side=side)
        if math.hypot(b.x - self.contact_x, b.y - self.contact_y) < cfg.stuck_radius_m:
            self.stuck += 1
        else:
            self.stuck = 0
        self.contact_x, self.contact_y = b.x, b.y
        if self.stuck >= cfg.stuck_contacts:
            # contact after contact on the spot: turn, in place, to the free way closest to
            # the heading it walked (not the one it is stuck in)
            b.v = 0.0
            rec.side_remaining = 0.0
            target = b.way_on(
                n_dirs=cfg.contact_way_dirs, exclude_ahead_rad=cfg.stuck_exclude_ahead_rad
            )
            b.set_ref(target)
            rec.start(target, t)
            return
        if side in ("ahead", "body") and b.wall_ahead():
            self._wall_across(t)
            return
        self._off_wall(t, side, px, py)

    def _wall_across(self, t: float) -> None:
        """A wall across the path at ``t`` [s]: the cue for a pending turn, the sign of a
        turn taken too early, or a stop to wait for an instruction."""
        b = self.body
        cfg = b.cfg
        turns = self.turns
        tr = turns.turn
        if tr is not None and not tr.started:
            # the wall at the end of the corridor is the cue for the turn it was told of
            turns.start_turn(tr, t, anticipated=True)
            return
        at = turns.after_turn
        if (
            tr is None
            and at is not None
            and b.distance - at[3] <= cfg.early_turn_m
            and at[4] < cfg.max_turn_retries
            and turns.retry_turn(t, at)
        ):
            return
        # a wall across the path: stop and wait for an instruction
        wait_s = self.profile.wall_wait_s
        b.v = 0.0
        b.mode = WalkerMode.WAIT
        b.mode_until = t + wait_s
        b.emit(t, EventKind.WAIT, duration_s=wait_s)

    def _off_wall(self, t: float, side: str, px: float, py: float) -> None:
        """A wall met beside the path at probe point (px, py): follow it if met at a shallow
        angle, else turn the least away; side-step, and stop first or walk on."""
        b = self.body
        cfg = b.cfg
        p = self.profile
        rec = self.recovery
        g = b.grid
        # the wall's normal: the clearance gradient along the cane's shaft (a distance
        # field's gradient has unit length, except at corners and ridges)
        mx = b.x + cfg.wall_normal_at * (px - b.x)
        my = b.y + cfg.wall_normal_at * (py - b.y)
        e = cfg.wall_normal_step_cells * g.res
        gx = g.at(mx + e, my) - g.at(mx - e, my)
        gy = g.at(mx, my + e) - g.at(mx, my - e)
        norm = math.hypot(gx, gy)
        c, s = math.cos(b.h), math.sin(b.h)
        # the side the contact came from (its normal points back at the walker)
        hx, hy = b.x - px, b.y - py
        hn = math.hypot(hx, hy) or 1.0
        nx, ny = hx / hn, hy / hn
        target = math.nan
        if norm >= cfg.straight_wall_gradient * e:  # a straight wall
            nx, ny = gx / norm, gy / norm
            tx, ty = -ny, nx
            if tx * c + ty * s < 0.0:
                tx, ty = -tx, -ty
            if tx * c + ty * s >= cfg.shallow_cos:  # met at a shallow angle: re-align with it
                away = 1.0 if (tx * ny - ty * nx) > 0.0 else -1.0  # normal on the left?
                target = math.atan2(ty, tx) + away * math.radians(p.recovery_turn_deg)
                ux, uy = math.cos(target), math.sin(target)
                if g.ray(b.x, b.y, ux, uy, cfg.way_on_m, cfg.body_radius_m) < cfg.way_on_m:
                    target = math.nan
        if not math.isfinite(target):  # steeply, a corner, an obstacle: the least turn away
            prefer = 1.0 if (c * ny - s * nx) > 0.0 else -1.0
            target = b.way_on(prefer=prefer, n_dirs=cfg.contact_way_dirs)
        body = side == "body"
        rec.target = target
        rec.side_x, rec.side_y = nx, ny
        rec.side_remaining = max(p.sidestep_m, cfg.min_body_sidestep_m) if body else p.sidestep_m
        u = self.draws.uniform()
        pause = self.draws.exponential(p.contact_pause_mean_s)
        if body or u < p.contact_stop_prob:
            b.mode = WalkerMode.CONTACT
            b.mode_until = t + pause
        else:
            rec.start(rec.target, t, walking=True)
