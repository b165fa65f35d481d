"""Turning: a heard turn's reaction time, pause, anticipation, rotation and end, and the
retry of a turn taken too early (:class:`Turns`; ``docs/walker.md`` says how)."""

from __future__ import annotations

import math

from pingnav.building.route import wrap_angle as _wrap
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.walkers.body import Body, Draws, WalkerMode
from pingnav.walkers.events import EventKind
from pingnav.walkers.profile import WalkerProfile
from pingnav.walkers.recovery import Recovery


class Turn:
    """A heard (pending) or running turn: ``sign`` +1 left, -1 right, ``amount_deg``."""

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

    def __init__(self, search_m: float) -> None:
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
        self.search_m = search_m
        """How far [m] it walks on feeling for the opening."""
        self.trail = False
        """A retry after turning too early: trailing the wall back to the opening."""
        self.retries = 0
        self.h0 = 0.0
        """The heading when the rotation began [rad]."""
        self.target_rad = 0.0
        self.remaining = 0.0
        self.rate = 1.0
        self.rotated = 0.0


AfterTurn = tuple[float, float, float, float, int]
"""(sign, amount_deg, heading before it [rad], distance_m where it ended, retries) of the
last turn whose rotation ended."""


class Turns:
    """The walker's turns: the pending or running one, a turn announced with FORWARD, the
    last self-initiated one and the last one ended (while an early turn may still show)."""

    __slots__ = (
        "after_turn",
        "announce",
        "body",
        "draws",
        "profile",
        "recovery",
        "self_turn",
        "turn",
    )

    def __init__(
        self, body: Body, profile: WalkerProfile, draws: Draws, recovery: Recovery
    ) -> None:
        self.body = body
        self.profile = profile
        self.draws = draws
        self.recovery = recovery
        self.turn: Turn | None = None
        self.announce: tuple[float, float, float, float, bool] | None = None
        """(sign, amount_deg, distance_m when heard, announced distance_m or inf, whether
        the walker seeks the opening itself)."""
        self.self_turn: tuple[float, float] | None = None
        """(sign, onset time) of the last self-initiated turn."""
        self.after_turn: AfterTurn | None = None
        """The last turn whose rotation ended, while an early turn may still show."""

    @property
    def turning(self) -> bool:
        """True while a turn's rotation is under way."""
        return self.turn is not None and self.turn.started

    # ------------------------------------------------------------------ hearing
    def sign_of(self, ins: Instruction) -> float | None:
        """The side of turn instruction ``ins``: +1 left, -1 right (a u-turn without a side:
        left), None without one."""
        if ins.direction is Direction.LEFT:
            return 1.0
        if ins.direction is Direction.RIGHT:
            return -1.0
        if ins.amount is not None and ins.amount > self.body.cfg.u_turn_deg:
            return 1.0  # a u-turn without a side: turn left
        return None

    def default_amount_deg(self, typ: InstructionType) -> float:
        """The amount [deg] of a turn of type ``typ`` spoken without one."""
        cfg = self.body.cfg
        if typ is InstructionType.DIAGONAL_TURN:
            return cfg.default_diagonal_turn_deg
        if typ is InstructionType.SLIGHT_TURN:
            return cfg.default_slight_turn_deg
        return cfg.default_turn_deg

    def hear_turn(self, ins: Instruction, t: float) -> None:
        """A turn instruction heard at ``t`` [s]: the turn begins after a reaction time."""
        b = self.body
        sign = self.sign_of(ins)
        if sign is None:
            b.emit(t, EventKind.IGNORED, type=ins.type.value, reason="no direction")
            return
        st = self.self_turn
        if st is not None and st[0] == sign and t - st[1] <= b.cfg.self_turn_memory_s:
            self.self_turn = None
            b.emit(t, EventKind.IGNORED, type=ins.type.value, reason="already turned")
            return
        amount = abs(ins.amount) if ins.amount is not None else self.default_amount_deg(ins.type)
        self.announce = None
        p = self.profile
        reaction = self.draws.lognormal(p.reaction_mean_s, p.reaction_sd_s)
        latest = p.reaction_mean_s + b.cfg.max_reaction_sd * p.reaction_sd_s
        reaction = min(max(b.cfg.min_reaction_s, reaction), latest)
        self.new_turn(sign, amount, t, t + reaction, self_initiated=False)

    def new_turn(
        self, sign: float, amount: float, t: float, start_t: float, *, self_initiated: bool
    ) -> Turn:
        """A turn of ``amount`` [deg] to side ``sign``, heard at ``t`` [s], to start at
        ``start_t`` [s] (it replaces a running one); its pause, anticipation, reliance on the
        vibration, over-rotation and duration are drawn here."""
        p = self.profile
        cfg = self.body.cfg
        d = self.draws
        old = self.turn
        if old is not None and old.started:
            self.end_turn(t, "replaced")
        tr = Turn(cfg.opening_search_m)
        tr.sign = sign
        tr.amount_deg = amount
        tr.heard_t = t
        tr.start_t = start_t
        tr.self_initiated = self_initiated
        u_pause, u_anti, u_rel = (float(v) for v in d.rng.random(3))
        pause_len = min(
            d.lognormal(p.pause_mean_s, cfg.pause_cv * p.pause_mean_s),
            cfg.pause_max_factor * p.pause_mean_s,
        )
        if u_pause < p.pause_prob and not self_initiated:
            tr.pause_s = pause_len
        tr.anticipate = u_anti < p.anticipation and not self_initiated
        tr.reliant = u_rel < p.vibration_reliance
        over = p.over_rotation_for(amount) + p.over_rotation_sd_deg * d.normal()
        target = max(amount + over, cfg.min_rotation_share * amount)
        if tr.reliant:
            target += p.vibration_wait_deg
        duration = p.rotation_s(amount) * math.exp(p.rotation_sd_frac * d.normal())
        tr.target_rad = math.radians(target)
        tr.remaining = tr.target_rad
        tr.rate = math.radians(amount) / duration
        self.turn = tr
        return tr

    def hear_heading_reached(self, t: float) -> None:
        """VIBRATE_HEADING_REACHED at ``t`` [s]: a rotating walker slows to a stop."""
        tr = self.turn
        if tr is None or not tr.started:
            self.body.emit(
                t, EventKind.IGNORED, type="vibrate_heading_reached", reason="not turning"
            )
            return
        p = self.profile
        r = self.draws.lognormal(p.vibration_reaction_mean_s, p.vibration_reaction_sd_s)
        overshoot = tr.rate * r / 2.0  # slowing linearly to a stop over r
        if overshoot < tr.remaining:
            tr.remaining = overshoot
            tr.rate = overshoot / r if r > 0 else tr.rate
            tr.stopping = True

    def hear_turn_onset(self, t: float) -> None:
        """VIBRATE_TURN_ONSET at ``t`` [s]: a pending or announced turn starts after the
        vibration reaction time (with neither, a moment of hesitation)."""
        b = self.body
        cfg = b.cfg
        p = self.profile
        r = max(
            cfg.min_reaction_s,
            self.draws.lognormal(p.vibration_reaction_mean_s, p.vibration_reaction_sd_s),
        )
        tr = self.turn
        if tr is not None and not tr.started:
            tr.start_t = min(tr.start_t, t + r)
            return
        if self.announce is not None and tr is None:
            sign, amount, _, _, _ = self.announce
            self.announce = None
            self.new_turn(sign, amount, t, t + r, self_initiated=False)
            return
        # an alert with nothing to act on: a moment of hesitation
        b.slow_from = t
        b.slow_until = t + cfg.alert_slow_s
        b.slow_factor = cfg.alert_slow_factor

    def hear_appended(self, then: Instruction, ahead_m: float) -> None:
        """A turn ``then`` appended to FORWARD ("Proceed ``ahead_m`` m, and turn left"):
        remembered, and an anticipating user takes it by itself at the opening."""
        sign = self.sign_of(then)
        if sign is not None:
            amount = abs(then.amount) if then.amount is not None else self.body.cfg.default_turn_deg
            anticipate = self.draws.uniform() < self.profile.anticipation
            self.announce = (sign, amount, self.body.distance, ahead_m, anticipate)

    def clear(self) -> None:
        """Forget the pending turn, the announced one and the last one ended."""
        self.turn = None
        self.announce = None
        self.after_turn = None

    # ------------------------------------------------------------------ onset and end
    def start_turn(self, tr: Turn, t: float, *, anticipated: bool) -> None:
        """Begin rotating ``tr`` at ``t`` [s]."""
        b = self.body
        tr.started = True
        tr.start_t = t
        tr.h0 = b.h
        self.after_turn = None
        if b.mode is not WalkerMode.WALK:
            b.walk()
        b.listen_t = math.inf
        if tr.self_initiated:
            self.self_turn = (tr.sign, t)
        b.emit(
            t,
            EventKind.TURN_ONSET,
            direction="left" if tr.sign > 0 else "right",
            amount_deg=tr.amount_deg,
            anticipated=anticipated,
            reliant=tr.reliant,
            self_initiated=tr.self_initiated,
        )

    def end_turn(self, t: float, cause: str) -> None:
        """The running turn ends at ``t`` [s] for ``cause``."""
        tr = self.turn
        if tr is None:
            return
        self.body.emit(
            t,
            EventKind.TURN_END,
            rotated_deg=math.degrees(tr.sign * tr.rotated),
            amount_deg=tr.amount_deg,
            cause=cause,
        )
        self.turn = None

    def end_running(self, t: float) -> None:
        """End a running turn at ``t`` [s] as replaced (by something else to do)."""
        old = self.turn
        if old is not None and old.started:
            self.end_turn(t, "replaced")

    def check_announced(self, t: float) -> None:
        """An announced turn: forgotten well past its distance; an anticipating walker near
        it takes it where it finds the opening."""
        ann = self.announce
        if ann is None:
            return
        cfg = self.body.cfg
        sign, amount, d0, ahead, anticipate = ann
        walked = self.body.distance - d0
        if walked > ahead + cfg.announce_expiry_m:
            self.announce = None
            return
        if not anticipate:
            return
        if walked >= max(0.0, ahead - cfg.announce_early_m) and self.body.opening(sign, amount):
            self.announce = None
            tr = self.new_turn(sign, amount, t, t, self_initiated=True)
            self.start_turn(tr, t, anticipated=True)

    def retry_turn(self, t: float, at: AfterTurn) -> bool:
        """The turn just made ends at a wall across the path. If the way it was told to
        take is open within ``trail_max_deg`` of the intended heading, the walker only
        over- or under-rotated at the opening: it re-aligns with that way. Else it turned
        too early: it turns back, on the spot, to the free way closest to the heading
        before the turn, and keeps the turn pending: trailing the wall, it takes it where
        the cane finds the opening on the instructed side. False (nothing done) when the
        way it came from does not go on either."""
        b = self.body
        cfg = b.cfg
        rec = self.recovery
        sign, amount, h0, _, retries = at
        self.after_turn = None
        lim = math.radians(cfg.trail_max_deg)
        want = h0 + sign * math.radians(amount)
        fix = b.way_on(ref=want, n_dirs=cfg.contact_way_dirs, fallback=False)
        if abs(_wrap(fix - want)) <= lim:
            # not early: it is at the opening and only turned too far (or not far enough)
            # into its edge: it re-aligns with the way it was told to take
            b.v = 0.0
            rec.side_remaining = 0.0
            b.set_ref(fix)
            rec.start(fix, t)
            return True
        target = b.way_on(
            ref=h0, n_dirs=cfg.contact_way_dirs, free_m=cfg.trail_free_m, fallback=False
        )
        if not abs(_wrap(target - h0)) <= lim:
            return False
        b.v = 0.0
        rec.side_remaining = 0.0
        tr = self.new_turn(sign, amount, t, t, self_initiated=False)
        tr.trail = True
        tr.retries = retries + 1
        tr.search_m = cfg.trail_search_m
        tr.pause_s = 0.0
        tr.anticipate = False
        b.set_ref(target)
        b.emit(
            t,
            EventKind.TURN_RETRY,
            direction="left" if sign > 0 else "right",
            amount_deg=amount,
            retry=tr.retries,
        )
        rec.start(target, t)
        return True

    # ------------------------------------------------------------------ stepping
    def advance(self, t0: float, t1: float, mode: WalkerMode) -> float:
        """The step from ``t0`` to ``t1`` [s] of the pending or running turn (the walker in
        ``mode``): anticipation, the walk to the opening, the pause, the onset, then the
        rotation. Returns the rotation [rad] left to apply this step (signed; a turn that
        ends this step has turned the heading itself)."""
        rot = 0.0
        tr = self.turn
        if tr is None and self.announce is not None and mode is WalkerMode.WALK:
            self.check_announced(t0)
            tr = self.turn
        if tr is None:
            return rot
        if not tr.started:
            self._onset(tr, t0, t1, mode)
            tr = self.turn  # None if it gave the turn up
        if tr is not None and tr.started:
            rot = self._rotate(tr, t0, t1)
        return rot

    def _onset(self, tr: Turn, t0: float, t1: float, mode: WalkerMode) -> None:
        """Whether the pending ``tr`` starts (or the walker pauses first, or walks on to
        the opening, or gives the turn up) this step."""
        b = self.body
        cfg = b.cfg
        if (
            tr.anticipate
            and t0 >= tr.heard_t + cfg.min_reaction_s
            and t0 < tr.start_t
            and mode in (WalkerMode.WALK, WalkerMode.PAUSE)
            and b.opening(tr.sign, tr.amount_deg)
        ):
            self.start_turn(tr, t0, anticipated=True)
            return
        if not (
            tr.start_t < t1
            and mode is not WalkerMode.PAUSE
            and (mode is WalkerMode.WALK or not tr.trail)
        ):
            return
        at = max(tr.start_t, t0)
        go = True
        if mode is WalkerMode.WALK and tr.pause_t == math.inf:  # not yet paused
            # trailing back after an early turn, it wants the opening beside it
            ahead = 0.0 if tr.trail else cfg.opening_ahead_m
            if tr.search_from_m < 0.0:
                if not b.opening(tr.sign, tr.amount_deg, cfg.side_wall_m, ahead):
                    # a wall on that side: walk on, feeling for the opening
                    tr.search_from_m = b.distance
                    go = False
            elif b.distance - tr.search_from_m < tr.search_m:
                if b.opening(tr.sign, tr.amount_deg, cfg.side_wall_m, ahead):
                    at = t0
                else:
                    go = False
            elif tr.trail:  # no opening after all: give the turn up, walk on
                self.turn = None
                b.emit(t0, EventKind.IGNORED, type="turn", reason="no opening")
                go = False
            else:
                at = t0
            if go and tr.pause_s > 0.0:  # stop, hesitate, then turn
                b.mode = WalkerMode.PAUSE
                b.mode_until = at + tr.pause_s
                b.emit(at, EventKind.PAUSE, duration_s=tr.pause_s, reason="turn")
                tr.pause_t = at
                go = False
        if go:
            self.start_turn(tr, at, anticipated=False)

    def _rotate(self, tr: Turn, t0: float, t1: float) -> float:
        """This step's rotation of the running ``tr`` [rad], or 0 when it ends this step
        (then the heading is turned here and the turn ended)."""
        b = self.body
        a = tr.start_t if tr.start_t > t0 else t0
        ang = tr.rate * (t1 - a)
        if not ang >= tr.remaining:
            tr.rotated += ang
            tr.remaining -= ang
            return tr.sign * ang
        te = a + tr.remaining / tr.rate
        rot = tr.sign * tr.remaining
        tr.rotated += tr.remaining
        tr.remaining = 0.0
        b.h += rot
        if tr.stopping:
            cause = "vibration"
        elif tr.reliant:
            cause = "limit"
        else:
            cause = "own"
        self.end_turn(te, cause)
        # it now walks the new way; a wall across it soon shows an early turn
        b.set_ref(b.h)
        if tr.amount_deg <= b.cfg.early_turn_max_deg:
            self.after_turn = (tr.sign, tr.amount_deg, tr.h0, b.distance, tr.retries)
        return 0.0
