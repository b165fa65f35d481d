"""Re-aligning after a cane contact or a wait at a wall: :class:`Recovery`.

The walker rotates to a new heading (on the spot, or walking on) and makes its side step
away from the wall; when both are done it walks again, its cane ignoring contacts for a
moment (``WalkerConfig.contact_refractory_s``).
"""

from __future__ import annotations

import math

from pingnav.building.route import wrap_angle as _wrap
from pingnav.walkers.body import Body, WalkerMode
from pingnav.walkers.events import EventKind
from pingnav.walkers.profile import WalkerProfile


class Recovery:
    """The walker's re-alignment: the rotation left, the side step left, and how."""

    __slots__ = (
        "body",
        "profile",
        "rate",
        "remaining",
        "side_remaining",
        "side_x",
        "side_y",
        "start_h",
        "target",
        "walking",
    )

    def __init__(self, body: Body, profile: WalkerProfile) -> None:
        self.body = body
        self.profile = profile
        self.remaining = 0.0
        """Rotation left [rad], signed."""
        self.rate = 1.0
        """Rotation speed [rad/s]."""
        self.target = body.h
        """The heading to re-align to once a contact's stop ends [rad]."""
        self.walking = False
        """Whether it walks on while re-aligning."""
        self.start_h = body.h
        """The heading when the re-alignment began [rad]."""
        self.side_x = 0.0
        self.side_y = 0.0
        """The side step's direction (a unit vector away from the wall)."""
        self.side_remaining = 0.0
        """The side step left [m]."""

    def start(self, target_h: float, t: float, *, walking: bool = False) -> None:
        """Rotate to ``target_h`` [rad] (on the spot, or walking on when ``walking``) and make
        the pending side step."""
        b = self.body
        b.mode = WalkerMode.RECOVER
        b.mode_until = math.inf
        self.remaining = _wrap(target_h - b.h)
        self.rate = b.cfg.recovery_rate_factor * b.omega
        self.walking = walking
        self.start_h = b.h

    def go_on(self, t: float) -> None:
        """Stopped at a wall, go on by itself the free way closest to where it walked."""
        b = self.body
        target = b.way_on()
        b.set_ref(target)
        self.start(target, t)

    def advance(self, rot: float, dt_s: float, t1: float) -> tuple[float, float]:
        """One step of ``dt_s`` [s] ending at ``t1`` [s] of re-aligning: the target speed
        [m/s] and ``rot`` [rad] plus this step's rotation. Done (rotated and side-stepped),
        the walker walks again."""
        b = self.body
        target = b.vpref * self.profile.recovery_speed_factor if self.walking else 0.0
        step_rot = self.rate * dt_s
        if abs(self.remaining) <= step_rot:
            rot += self.remaining
            self.remaining = 0.0
            if self.side_remaining <= 0.0:
                b.walk()
                b.refractory_until = t1 + b.cfg.contact_refractory_s
                b.reorient = True
                change = b.h + rot - self.start_h
                b.emit(t1, EventKind.RECOVERED, heading_change_deg=math.degrees(change))
        else:
            r = step_rot if self.remaining > 0 else -step_rot
            rot += r
            self.remaining -= r
        return target, rot

    def side_step(self, dt_s: float) -> float:
        """This step's side step [m] (``dt_s`` [s] at the side-step speed, at most what is
        left)."""
        side = min(self.side_remaining, self.body.cfg.sidestep_speed_mps * dt_s)
        self.side_remaining -= side
        return side
