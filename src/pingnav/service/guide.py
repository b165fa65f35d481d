"""One session's guidance: the policy driven tick by tick with the phone's estimates.

The engine's :class:`~pingnav.engine.walk.GuidedWalk` asks its policy every ``dt_s``
(0.1 s) while the localizer updates every 0.5 s, and delivers what the policy says through
one :class:`~pingnav.mdp.guidance.SpeechChannel`. A :class:`Guide` does the same with the
app in place of the simulated walker and localizer: an estimate at tick ``k`` is shown to
the policy at ticks ``k .. k + n - 1`` (until the next estimate is due), the speech channel
is mirrored here (the phone's "speaking" flag and "speech_done" events correct it), and
the instructions that start at those ticks are the answer, each with its start time.
The arrival announcement's time is seen at the start of a tick, as the engine sees it.

:meth:`Guide.steps` is a :mod:`pingnav.planning.batch` computation: a PING agent's model
requests are yielded so that the decisions of concurrent sessions are served together.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pingnav.agent import PINGAgent
from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.mdp.actions import Instruction
from pingnav.mdp.guidance import SpeechChannel
from pingnav.mdp.state import Pose
from pingnav.planning.batch import Steps, drive
from pingnav.service.protocol import (
    BadMessage,
    Estimate,
    instruction_from_wire,
    instruction_wire,
)


class Guide:
    """``policy`` (NavCog's rules or a PING agent) guiding along ``route`` in ``plan``.

    ``first_tick``: the tick to start from (a resumed session goes on where it was).
    """

    def __init__(
        self,
        plan: FloorPlan,
        route: Route,
        policy: Any,
        *,
        dt_s: float,
        estimate_period_s: float,
        first_tick: int = 0,
    ) -> None:
        self.plan = plan
        self.route = route
        self.policy = policy
        self.dt_s = dt_s
        self.ticks_per_estimate = max(1, round(estimate_period_s / dt_s))
        policy.reset(route, plan)
        self.speech = SpeechChannel(queue=True)
        self.next_tick = first_tick
        self.last_t_s = -math.inf
        self.done_at_s: float | None = None
        self.paused = False
        self.n_estimates = 0
        self.trail: list[tuple[float, float, float, float, int]] = []
        """Estimates received: t_s, x, y, heading_rad, floor (for the live view)."""
        self.given: list[dict[str, Any]] = []
        """Instructions given, as sent (with ``at_s``)."""
        self.last_frame: dict[str, Any] | None = None
        """The latest decision frame (see :meth:`repeat_of`)."""
        self.record: dict[str, Any] = {}
        """The log record of the latest estimate (see :meth:`replay`)."""
        self.decided: list[dict[str, Any]] = []
        """The planner's decisions of the latest estimate (:meth:`steps`; a PING agent's
        ``decisions`` records); a frame says ``"fallback": true`` when one of them gave
        NavCog's choice, its time budget spent."""
        self.predicted: dict[str, Any] | None = None
        """The PING model's predicted path of its latest planned decision (for the live
        view): ``t_s``, ``floor``, ``points`` (x, y [m]), ``action``; None before one."""

    def check(self, est: Estimate) -> None:
        """Refuse an estimate whose time goes backwards."""
        if est.t_s < self.last_t_s:
            raise BadMessage(
                "t_s", f"goes backwards ({est.t_s} after {self.last_t_s}); times must not decrease"
            )

    def speech_done(self, t_s: float) -> None:
        """The phone finished speaking at ``t_s``."""
        self.speech.ends_s = min(self.speech.ends_s, t_s)

    def steps(self, est: Estimate) -> Steps[dict[str, Any]]:
        """The decision frame for ``est`` (see the module docstring), as a batchable
        computation. What the policy said at each tick is kept in :attr:`record` (the
        session's log, from which :meth:`replay` resumes it)."""
        decisions = getattr(self.policy, "decisions", None)
        n_decided = len(decisions) if decisions is not None else 0
        frame = yield from self._frame(est, None)
        self.decided = [] if decisions is None else decisions[n_decided:]
        if self.decided:
            self._keep_predicted(self.decided[-1], est.floor)
        if any(d.get("fallback") for d in self.decided):
            frame["fallback"] = True
        return frame

    def replay(self, records: list[dict[str, Any]]) -> None:
        """Bring this guide, fresh, to where a session was after ``records`` (its log in
        order: :attr:`record` of every estimate, :func:`event_record` of every app event):
        the policy is shown the same observations again and says what it said then (a
        PING agent does not plan again, nor update its model: those updates are in the
        profile already); the speech channel, the ticks, the trail and the instructions
        given are rebuilt. No model request is made."""
        for rec in records:
            if rec["kind"] == "event":
                self.event(str(rec["event"]), float(rec["t_s"]))
                continue
            est = Estimate(
                rec["t_s"], rec["x"], rec["y"], rec["floor"], rec["heading_rad"], rec["speaking"]
            )
            said = {int(k): [instruction_from_wire(w) for w in v] for k, v in rec["said"].items()}
            drive(self._frame(est, said))

    def repeat_of(self, est: Estimate) -> dict[str, Any] | None:
        """The frame that answered ``est`` when it is the latest estimate again (an app
        re-sending, after a reconnect, the estimate whose answer it never got), else
        None."""
        rec = self.record
        if not rec or self.last_frame is None:
            return None
        same = all(
            rec[k] == getattr(est, k) for k in ("t_s", "x", "y", "floor", "heading_rad", "speaking")
        )
        return {**self.last_frame, "repeated": True} if same else None

    def event(self, event: str, t_s: float) -> None:
        """An app event (``speech_done``, ``paused``, ``resumed``) at ``t_s``."""
        if event == "speech_done":
            self.speech_done(t_s)
        elif event == "paused":
            self.paused = True
        elif event == "resumed":
            self.paused = False

    def _frame(
        self, est: Estimate, recorded: dict[int, list[Instruction]] | None
    ) -> Steps[dict[str, Any]]:
        self.check(est)
        self.last_t_s = est.t_s
        self.n_estimates += 1
        self.trail.append((est.t_s, est.x, est.y, est.heading_rad, est.floor))
        pose = Pose(est.x, est.y, est.heading_rad, est.floor)
        k0 = round(est.t_s / self.dt_s)
        if not est.speaking and self.speech.speaking(k0 * self.dt_s):
            self.speech_done(k0 * self.dt_s)
        out: list[dict[str, Any]] = []
        said_at: dict[str, list[dict[str, Any]]] = {}
        acts_steps = getattr(self.policy, "act_steps", None)
        for k in range(max(k0, self.next_tick), k0 + self.ticks_per_estimate):
            t = k * self.dt_s
            if self.done_at_s is None and getattr(self.policy, "done", False):
                self.done_at_s = t
            if self.paused:
                continue
            obs = self.speech.observe(t, pose)
            said: list[Instruction]
            if recorded is not None:
                said = recorded.get(k, [])
                replay_tick(self.policy, obs, said)
            elif acts_steps is not None:
                said = yield from acts_steps(obs)
            else:
                said = self.policy.act(obs)
            if said:
                said_at[str(k)] = [instruction_wire(i) for i in said]
            started, _ = self.speech.offer(t, said)
            for e in started:
                out.append({"at_s": e.onset_s, **instruction_wire(e.instruction)})
        self.next_tick = max(self.next_tick, k0 + self.ticks_per_estimate)
        self.given.extend(out)
        self.record = {
            "kind": "estimate",
            "t_s": est.t_s,
            "x": est.x,
            "y": est.y,
            "floor": est.floor,
            "heading_rad": est.heading_rad,
            "speaking": est.speaking,
            "said": said_at,
        }
        self.last_frame = {
            "type": "decision",
            "seq": self.n_estimates,
            "t_s": est.t_s,
            "instructions": out,
            "done_at_s": self.done_at_s,
        }
        return dict(self.last_frame)

    def _keep_predicted(self, d: dict[str, Any], floor: int) -> None:
        path = d.get("predicted")
        if path is None:
            return
        pts = np.asarray(path, dtype=float)[:, :2]
        self.predicted = {
            "t_s": round(float(d["t_s"]), 3),
            "floor": int(floor),
            "action": int(d["action"]),
            "points": np.round(pts, 2).tolist(),
        }


def event_record(event: str, t_s: float) -> dict[str, Any]:
    """The log record of an app event (see :meth:`Guide.replay`)."""
    return {"kind": "event", "event": event, "t_s": t_s}


def replay_tick(policy: Any, obs: Any, said: list[Instruction]) -> None:
    """Show ``policy`` the observation ``obs`` of a tick at which it said ``said``, so that
    its state moves on as it did then, without asking it to decide anew.

    NavCog's rules are deterministic: they are simply asked again. A PING agent replays
    the tick (:meth:`~pingnav.agent.PINGAgent.act_steps` with ``said``): its planner is
    not asked and a model update that fell due then is not made again (it is in the
    profile already).
    """
    if isinstance(policy, PINGAgent):
        drive(policy.act_steps(obs, said=said))
    else:
        policy.act(obs)


def run_alone(gen: Steps[dict[str, Any]]) -> dict[str, Any]:
    """A :meth:`Guide.steps` computation served on its own."""
    return drive(gen)
