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

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.mdp.actions import Instruction
from pingnav.mdp.guidance import SpeechChannel
from pingnav.mdp.state import Pose
from pingnav.planning.batch import Steps
from pingnav.service.protocol import BadMessage, Estimate, instruction_wire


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
        computation."""
        self.check(est)
        self.last_t_s = est.t_s
        self.n_estimates += 1
        self.trail.append((est.t_s, est.x, est.y, est.heading_rad, est.floor))
        pose = Pose(est.x, est.y, est.heading_rad, est.floor)
        k0 = round(est.t_s / self.dt_s)
        if not est.speaking and self.speech.speaking(k0 * self.dt_s):
            self.speech_done(k0 * self.dt_s)
        out: list[dict[str, Any]] = []
        acts_steps = getattr(self.policy, "act_steps", None)
        for k in range(max(k0, self.next_tick), k0 + self.ticks_per_estimate):
            t = k * self.dt_s
            if self.done_at_s is None and getattr(self.policy, "done", False):
                self.done_at_s = t
            if self.paused:
                continue
            obs = self.speech.observe(t, pose)
            said: list[Instruction]
            if acts_steps is not None:
                said = yield from acts_steps(obs)
            else:
                said = self.policy.act(obs)
            started, _ = self.speech.offer(t, said)
            for e in started:
                out.append({"at_s": e.onset_s, **instruction_wire(e.instruction)})
        self.next_tick = max(self.next_tick, k0 + self.ticks_per_estimate)
        self.given.extend(out)
        return {
            "type": "decision",
            "seq": self.n_estimates,
            "t_s": est.t_s,
            "instructions": out,
            "done_at_s": self.done_at_s,
        }


def run_alone(gen: Steps[dict[str, Any]]) -> dict[str, Any]:
    """A :meth:`Guide.steps` computation served on its own."""
    from pingnav.planning.batch import drive

    return drive(gen)
