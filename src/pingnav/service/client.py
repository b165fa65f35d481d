"""The reference client (``pingnav client replay``): simulated walkers guided by a service.

Each walker is the project's own (the walker, the phone's sensors and the localizer of
``pingnav simulate``, from the same root seed), walking in a
:class:`~pingnav.engine.walk.GuidedWalk` whose instructions come from the service: at
every estimate (every 0.5 s of the walk) the client sends it, with whether speech is
playing, and delivers the answered instructions at the ticks they are for. With the
``navcog`` policy such a walk equals the walk run in-process (``pingnav simulate``).

``realtime``: pace the walk at the wall clock (an estimate every 0.5 s, as a phone sends
them); otherwise as fast as the service answers.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pingnav.errors import PingnavError
from pingnav.service.protocol import instruction_from_wire


class ClientError(PingnavError):
    """The service refused or broke a replayed walk."""


@dataclass
class RemotePolicy:
    """The service's policy as the engine sees it: only its name and when it is done."""

    name: str
    done: bool = False

    def reset(self, route: Any, plan: Any) -> None:
        self.done = False

    def act(self, obs: Any) -> list[Any]:
        raise ClientError("a replayed walk gets its instructions from the service")


@dataclass
class ReplayStats:
    """What the client measured across walks."""

    latency_ms: list[float] = field(default_factory=list)
    """Round trip of every estimate to its decision [ms]."""
    decision_ms: list[float] = field(default_factory=list)
    """The service's own decision time of every estimate [ms]."""
    update_wait_ms: list[float] = field(default_factory=list)
    """The part of :attr:`decision_ms` that waited for the session's model update [ms]."""
    service_ms: list[float] = field(default_factory=list)
    """The service's time of every estimate, from receiving its frame to sending the
    answer (the decision, its commit, the waits of the service's event loop) [ms]."""
    commit_ms: list[float] = field(default_factory=list)
    """The database commit of every estimate that had one [ms]."""
    walk_s: list[float] = field(default_factory=list)
    """The walk's time of every estimate [s] (when in the walk each latency above was)."""
    sent: int = 0
    answered: int = 0
    errors: list[dict[str, Any]] = field(default_factory=list)


def new_user(url: str) -> dict[str, str]:
    """A new user of the service at ``url``: ``id`` and ``token``."""
    import httpx

    r = httpx.post(f"{url}/v1/users", timeout=30.0)
    r.raise_for_status()
    out: dict[str, str] = r.json()
    return out


class ReplayWalk:
    """One simulated walker (``pingnav simulate``'s, from ``seed``) whose instructions come
    from a service: :meth:`estimate` is the next message to send, :meth:`apply` walks the
    ticks a decision frame covers. ``finished`` once the walk has ended."""

    def __init__(
        self,
        route_name: str,
        seed: int,
        policy: str,
        *,
        population: str = "study",
        max_time_s: float = 900.0,
    ) -> None:
        from pingnav.building.default import ROUTES, default_building
        from pingnav.building.route import plan_route
        from pingnav.engine.walk import GuidedWalk, WalkConfig
        from pingnav.experiments.simulate import SimulateConfig, simulate_parts

        if route_name not in ROUTES:
            known = ", ".join(sorted(ROUTES))
            raise ClientError(f"unknown route {route_name!r} (known: {known})")
        plan = default_building()
        route = plan_route(plan, *ROUTES[route_name])
        cfg = SimulateConfig(route=route_name, seed=seed, population=population)
        parts = simulate_parts(plan, route, cfg)
        self.remote = RemotePolicy(policy)
        self.dt_s = (wcfg := WalkConfig(max_time_s=max_time_s)).dt_s
        self.walk = GuidedWalk(
            plan, route, parts["walker"], parts["sensors"], parts["localizer"], self.remote, wcfg
        )
        self.per = max(1, round(0.5 / self.dt_s))

    @property
    def finished(self) -> bool:
        return bool(self.walk.finished)

    def estimate(self) -> dict[str, Any]:
        """The estimate message of now (the localizer's, with the speaker's state)."""
        w = self.walk
        e, t = w.estimate, w.t_s
        return {
            "type": "estimate",
            "t_s": t,
            "x": e.x,
            "y": e.y,
            "floor": int(e.floor),
            "heading_rad": e.heading_rad,
            "speaking": w.speech.speaking(t),
        }

    def apply(self, reply: dict[str, Any]) -> None:
        """Walk the ticks of decision frame ``reply``, delivering its instructions."""
        if reply.get("type") != "decision":
            raise ClientError(f"the service refused an estimate: {reply}")
        done_at = reply.get("done_at_s")
        by_tick: dict[int, list[Any]] = {}
        for w in reply["instructions"]:
            by_tick.setdefault(round(w["at_s"] / self.dt_s), []).append(instruction_from_wire(w))
        walk = self.walk
        for _ in range(self.per):
            self.remote.done = done_at is not None and walk.t_s >= done_at - 1e-9
            if walk.begin() is None:
                break
            walk.advance(by_tick.get(walk.i, []))

    def result(self, sid: str) -> dict[str, Any]:
        """The walk's metrics (``pingnav simulate``'s keys), ``session``, ``instructions``."""
        log = self.walk.log()
        return {
            **log.metrics,
            "session": sid,
            "instructions": [
                {"onset_s": round(ev.onset_s, 3), "text": ev.instruction.text()}
                for ev in log.events
            ],
        }


async def new_session(url: str, token: str, route_name: str, policy: str) -> str:
    """A new session on the service: its id."""
    import httpx

    headers = {"Authorization": f"Bearer {token}"}
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60.0) as http:
        r = await http.post("/v1/sessions", json={"route": route_name, "policy": policy})
    if r.status_code != 201:
        raise ClientError(f"the service refused the session: {r.status_code} {r.text}")
    sid: str = r.json()["id"]
    return sid


async def replay_walk(
    url: str,
    token: str,
    route_name: str,
    seed: int,
    policy: str,
    *,
    population: str = "study",
    max_time_s: float = 900.0,
    realtime: bool = False,
    stats: ReplayStats | None = None,
    timeout_s: float = 60.0,
    walk: ReplayWalk | None = None,
    session: str | None = None,
    stop_at: float | None = None,
) -> dict[str, Any]:
    """One walk through the service (:class:`ReplayWalk`); its :meth:`ReplayWalk.result`.

    ``walk`` and ``session``: the walker and the service's session, made beforehand (many
    walks at once: building a walker takes seconds of CPU, which would hold up the other
    walks' replies on the same event loop); by default they are made here. ``stop_at``: a
    :func:`time.monotonic` time after which no new estimate is sent (the walk is ended
    there, its last estimate answered)."""
    from websockets.asyncio.client import connect

    stats = stats if stats is not None else ReplayStats()
    rw = walk or ReplayWalk(route_name, seed, policy, population=population, max_time_s=max_time_s)
    sid = session or await new_session(url, token, route_name, policy)
    headers = {"Authorization": f"Bearer {token}"}
    ws_url = url.replace("http://", "ws://").replace("https://", "wss://")
    t_wall0 = time.monotonic()
    async with connect(f"{ws_url}/v1/sessions/{sid}/stream", additional_headers=headers) as ws:
        hello = json.loads(await asyncio.wait_for(ws.recv(), timeout_s))
        if hello.get("type") != "hello":
            raise ClientError(f"the service did not greet: {hello}")
        gap_s = 1.02 / float(hello.get("rate_per_s") or 1e9)  # stay within the rate limit
        t_sent = -1e9
        while not rw.finished and (stop_at is None or time.monotonic() < stop_at):
            msg = rw.estimate()
            wait = t_sent + gap_s - time.monotonic()
            if wait > 0 and not realtime:
                await asyncio.sleep(wait)
            t_sent = time.monotonic()
            t0 = time.perf_counter()
            await ws.send(json.dumps(msg))
            stats.sent += 1
            reply = json.loads(await asyncio.wait_for(ws.recv(), timeout_s))
            if reply.get("type") == "error":
                stats.errors.append(reply)
            stats.latency_ms.append((time.perf_counter() - t0) * 1000.0)
            stats.answered += 1
            stats.decision_ms.append(float(reply.get("decision_ms", 0.0)))
            stats.update_wait_ms.append(float(reply.get("update_wait_ms", 0.0)))
            stats.service_ms.append(float(reply.get("service_ms", 0.0)))
            stats.walk_s.append(float(msg.get("t_s", math.nan)))
            if "commit_ms" in reply:
                stats.commit_ms.append(float(reply["commit_ms"]))
            rw.apply(reply)
            if realtime:
                lag = t_wall0 + rw.walk.t_s - time.monotonic()
                if lag > 0:
                    await asyncio.sleep(lag)
        await ws.send(json.dumps({"type": "event", "event": "ended", "t_s": rw.walk.t_s}))
        try:
            await asyncio.wait_for(ws.recv(), timeout_s)
        except Exception:  # the service closes the stream after "ended"
            pass
    return rw.result(sid)


async def replay_many(
    url: str,
    route_name: str,
    seed: int,
    policy: str,
    walkers: int,
    *,
    token: str | None = None,
    realtime: bool = False,
    max_time_s: float = 900.0,
    stats: ReplayStats | None = None,
    stagger_s: float = 0.0,
    on_start: Callable[[], object] | None = None,
    stop_after_s: float | None = None,
) -> list[dict[str, Any]]:
    """``walkers`` walks at once (walker ``k`` from seed ``seed + k``), each as its own
    user unless ``token`` is given. Every walker, user and session is made first, then
    ``on_start`` is called and the walks start, walker ``k`` after
    ``stagger_s * k / walkers``; ``stop_after_s``: every walk ends this long after they
    started (see :func:`replay_walk`'s ``stop_at``)."""
    ready = []
    for k in range(walkers):
        tok = token or (await asyncio.to_thread(new_user, url))["token"]
        rw = ReplayWalk(route_name, seed + k, policy, max_time_s=max_time_s)
        ready.append((tok, rw, await new_session(url, tok, route_name, policy)))

    async def one(k: int) -> dict[str, Any]:
        tok, rw, sid = ready[k]
        await asyncio.sleep(stagger_s * k / walkers)
        return await replay_walk(
            url,
            tok,
            route_name,
            seed + k,
            policy,
            realtime=realtime,
            stats=stats,
            walk=rw,
            session=sid,
            stop_at=stop_at,
        )

    if on_start is not None:
        on_start()
    stop_at = None if stop_after_s is None else time.monotonic() + stop_after_s
    return list(await asyncio.gather(*(one(k) for k in range(walkers))))


class LoopLag:
    """How late the event loop runs a task that asked to wake every ``period_s``: the
    delay any reply waits before its walk sees it (the client's own share of a round
    trip)."""

    def __init__(self, period_s: float = 0.01) -> None:
        self.period_s = period_s
        self.lag_ms: list[float] = []
        self._task: asyncio.Task[None] | None = None

    async def _run(self) -> None:
        while True:
            t = time.perf_counter()
            await asyncio.sleep(self.period_s)
            self.lag_ms.append((time.perf_counter() - t - self.period_s) * 1000.0)

    def start(self) -> None:
        """Start measuring (on the running loop)."""
        self._task = asyncio.get_running_loop().create_task(self._run())

    def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()


def percentiles(values: list[float]) -> dict[str, float | None]:
    """p50, p90, p95 and p99 of ``values`` (None when empty)."""
    qs = (50, 90, 95, 99)
    if not values:
        return {f"p{q}": None for q in qs}
    a = np.asarray(values, dtype=float)
    return {f"p{q}": round(float(np.percentile(a, q)), 3) for q in qs}
