"""The guidance service as an ASGI app (FastAPI): users, maps, sessions, profiles, live view.

:func:`create_app` builds it from a :class:`~pingnav.service.config.ServiceConfig`; the
OpenAPI page is at ``/docs`` (``/openapi.json``). Every route but ``/v1/health``,
``POST /v1/users`` and the live view's page needs ``Authorization: Bearer <token>``: 401
without a valid one, 403 for another user's sessions or profile. The stream's protocol is
in :mod:`pingnav.service.protocol`.
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse, JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy import insert, select, update

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.errors import PingnavError
from pingnav.service import db
from pingnav.service.auth import bearer, new_token, token_hash
from pingnav.service.batcher import Batcher, Gatherer
from pingnav.service.config import ServiceConfig, ServiceError, default_db_url
from pingnav.service.guide import Guide, event_record, run_alone
from pingnav.service.protocol import AppEvent, BadMessage, Estimate, parse
from pingnav.service.trainer import Trainer

POLICIES = ("ping", "navcog")

UPDATE_THREADS = 1
"""Threads that run the sessions' model updates (or hand them to the trainer process).
Two helped while decisions awaited their session's update (p99 1483 to 836 ms at 50
walks starting together); since the decisions no longer wait, one is best: a second
update at once only takes the decisions' processor time (``docs/service.md``)."""


# ---------------------------------------------------------------------------- bodies
class MapUpload(BaseModel):
    """A map as ``pingnav route`` reads it: one native GeoJSON file, or the files of a
    HULOP map (features and node map), by file name."""

    name: str = Field(min_length=1, max_length=200)
    files: dict[str, str] = Field(min_length=1)


class SessionRequest(BaseModel):
    """A walk to guide: the map (``default`` or an uploaded map's id), the route ends (as
    ``pingnav route`` takes them: ``route`` names one of the map's routes, or ``from`` and
    ``to`` are node ids, landmarks or ``x,y,floor``) and the policy."""

    map: str = "default"
    route: str | None = None
    from_: str | None = Field(default=None, alias="from")
    to: str | None = None
    policy: str = "ping"

    model_config = {"populate_by_name": True}


# ---------------------------------------------------------------------------- state
@dataclass
class Live:
    """A session in memory: its guide and what its stream has done."""

    row_id: str
    user_id: str
    map_id: str
    policy: str
    guide: Guide
    agent: Any = None
    saved_updates: int = 0
    """The agent's updates already committed to the profile."""
    counted_s: float = 0.0
    """Walking time already counted into the profile [s]."""
    connected: bool = False
    unsaved: list[dict[str, Any]] = field(default_factory=list)
    """Log records not yet committed (see :meth:`Service.commit`)."""
    bucket: float = 0.0
    bucket_t: float = field(default_factory=time.monotonic)
    update: asyncio.Future[None] | None = None
    """The agent's model update running after the answer it fell due at (see
    :meth:`Service.start_update`)."""
    update_job: Any = None
    """The update's :class:`~pingnav.agent.ModelUpdate` (None when it runs on the
    agent's own model: ``await_updates``)."""


WARM_UP_WALK_S = 36.0
"""The warm-up's walk [s]: past NavCog's 30 s warm-up, the first model update (at 30 s of
walking) and a few planned decisions."""


class Service:
    """Everything the app's routes share."""

    def __init__(self, config: ServiceConfig) -> None:
        self.config = config
        self.db_url = config.db_url or default_db_url()
        self.factory = db.open_db(self.db_url)
        self.plans: dict[str, FloorPlan] = {}
        self.live: dict[str, Live] = {}
        self.models: dict[str, Any] | None = None
        self.batcher = Batcher(config.batch_window_ms / 1000.0)
        self.committer: Gatherer[Commit] = Gatherer(self.write)
        """The sessions' commits due at the same time, written in one transaction: a
        disk's sync is paid once per transaction, not once per session (50 sessions at
        2 Hz are 100 commits a second)."""
        self.decision_ms: list[float] = []
        """The decision of every estimate (the policy's computation) [ms]."""
        self.service_ms: list[float] = []
        """Every estimate from its frame's receipt to its answer's send [ms]: the decision,
        its commit and the event loop's waits."""
        self.update_ms: list[float] = []
        """Every PING model update, run after its estimate's answer, from its start to its
        end (in the trainer: with its wait for the worker) [ms]."""
        self.planned = 0
        """PING planner decisions made so far."""
        self.fallbacks = 0
        """Of them, those that gave NavCog's choice, their budget spent."""
        self.updater = ThreadPoolExecutor(
            max_workers=UPDATE_THREADS, thread_name_prefix="pingnav-update"
        )
        """The thread the sessions' model updates run in, or are sent to :attr:`trainer`
        from (beside the batch of decisions, not in it; each session's update is its own,
        so their order does not matter)."""
        self.trainer: Trainer | None = None
        """The process PING's model updates are trained in (see
        :mod:`pingnav.service.trainer`); None with ``await_updates`` or without experts."""

    # -------------------------------------------------------------- start
    def load(self, say: Any = print) -> None:
        """Load the maps and the pretrained experts (trained once if not cached)."""
        from pingnav.building.default import default_building
        from pingnav.building.io import load_map

        self.plans["default"] = default_building()
        for spec in self.config.maps:
            plan = load_map(spec)
            self.plans[Path(spec).stem] = plan
        if self.config.experts != "none":
            self.models = load_experts(self.config, say)
            if not self.config.await_updates:
                self.trainer = Trainer(self.models["experts"])
            if self.config.warm_up:
                self.warm_up(say)

    def warm_up(self, say: Any = print) -> None:
        """Pay this process's first-use costs before the first sessions do: one throwaway
        PING agent guides a simulated walker (the reference client's) on the embedded
        building past NavCog's warm-up, its first model update (trained and put in place
        as a session's is) and its first planned decisions, and its updated model is
        serialized as a commit serializes it (not written). Without it, the first
        session's first estimate imported scipy.stats (0.4-1.1 s), and the first commit
        of an updated profile imported PyTorch's compiler modules on the event loop (an
        optimizer's state read: about 6 s under load); every session's answers waited
        meanwhile (docs/service.md, "First use")."""
        from pingnav.planning.batch import drive
        from pingnav.service.client import ReplayWalk

        t0 = time.perf_counter()
        agent = self.new_policy("ping", "", "0")
        rw = ReplayWalk("route1", 0, "ping", max_time_s=WARM_UP_WALK_S + 5.0)
        guide = self.new_guide(rw.walk.plan, rw.walk.route, agent)
        floors = set(rw.walk.plan.floors)
        saved = 0
        while rw.walk.t_s < WARM_UP_WALK_S and not rw.finished:
            # read as the stream reads an app's frame
            est = parse(
                json.dumps(rw.estimate()), max_bytes=self.config.max_frame_bytes, floors=floors
            )
            assert isinstance(est, Estimate)
            guide.check(est)
            rw.apply(drive(guide.steps(est)))
            if agent.update_pending:
                job = None if self.config.await_updates else agent.take_pending_update()
                self.train(agent, job)
                if job is not None:
                    agent.apply_update(job)
            if agent.updates and not saved:  # what a commit of the update would write
                saved = len(profile_npz(agent))
        say(
            f"warmed up in {time.perf_counter() - t0:.1f} s "
            f"(model updates: {len(agent.updates)}; profile of {saved} bytes)"
        )

    # -------------------------------------------------------------- users
    def user_of(self, token: str | None) -> str:
        """The user id of ``token``; 401 when there is none or it is unknown."""
        if token is None:
            raise HTTPException(401, "a bearer token is needed (Authorization: Bearer ...)")
        with self.factory() as s:
            uid = s.scalar(select(db.User.id).where(db.User.token_sha256 == token_hash(token)))
        if uid is None:
            raise HTTPException(401, "unknown bearer token")
        return uid

    # -------------------------------------------------------------- maps
    def plan_of(self, map_id: str, user_id: str) -> FloorPlan:
        """The floor plan of ``map_id``: the embedded building, a map given at start, or
        one the user uploaded."""
        if map_id in self.plans and map_id not in self._uploaded_ids():
            return self.plans[map_id]
        with self.factory() as s:
            row = s.get(db.MapRow, map_id)
        if row is None:
            raise HTTPException(404, f"no map {map_id!r}")
        if row.owner_id != user_id:
            raise HTTPException(403, "that map belongs to another user")
        if map_id not in self.plans:
            self.plans[map_id] = load_uploaded(json.loads(row.files_json))
        return self.plans[map_id]

    def _uploaded_ids(self) -> set[str]:
        return {k for k in self.plans if len(k) == 32}

    # -------------------------------------------------------------- sessions
    def new_policy(self, policy: str, user_id: str, seed_hex: str) -> Any:
        from pingnav.planning.navcog import NavCogPolicy

        if policy == "navcog":
            return NavCogPolicy()
        from pingnav.agent import AgentConfig, PINGAgent
        from pingnav.experiments.navigation import fresh_experts

        if self.models is None:
            raise HTTPException(422, "this server runs without PING's experts (--experts none)")
        scheme = fresh_experts(self.models)
        with self.factory() as s:
            prof = s.get(db.Profile, user_id)
        if prof is not None and prof.model_npz:
            with np.load(io.BytesIO(prof.model_npz)) as z:
                scheme.load_arrays({k: z[k] for k in z.files})
        rng = np.random.default_rng(np.random.SeedSequence(int(seed_hex, 16)))
        # updates deferred: the stream runs each after its answer, not in the decision batch
        cfg = AgentConfig(mode="ping", mpc=self.models["mpc"], defer_updates=True)
        return PINGAgent(scheme, cfg, rng)

    def new_guide(self, plan: FloorPlan, route: Route, policy: Any) -> Guide:
        """``policy`` guiding ``route`` at the service's ticks and estimate period."""
        return Guide(
            plan,
            route,
            policy,
            dt_s=self.config.dt_s,
            estimate_period_s=self.config.estimate_period_s,
        )

    def open_live(self, row: db.SessionRow) -> Live:
        """The session ``row`` in memory. After a restart it is rebuilt from the database:
        the policy from the user's profile, then the session's log replayed
        (:meth:`~pingnav.service.guide.Guide.replay`: the instructions given, the route
        progress, the speech channel, the walking time)."""
        if row.id in self.live:
            return self.live[row.id]
        plan = self.plan_of(row.map_id, row.user_id)
        route = plan_route_ends(plan, row.start, row.goal)
        policy = self.new_policy(row.policy, row.user_id, row.id)
        guide = self.new_guide(plan, route, policy)
        if row.status == "walking":  # resumed after a restart: replay what was logged
            with self.factory() as s:
                log = s.scalars(
                    select(db.EventRow.payload_json)
                    .where(db.EventRow.session_id == row.id, db.EventRow.kind != "instruction")
                    .order_by(db.EventRow.id)
                ).all()
            guide.replay([json.loads(p) for p in log])
        live = Live(
            row.id,
            row.user_id,
            row.map_id,
            row.policy,
            guide,
            agent=policy if row.policy == "ping" else None,
            counted_s=row.walked_s,
            bucket=float(self.config.rate_burst),
        )
        self.live[row.id] = live
        return live

    def allow(self, live: Live) -> bool:
        """Token bucket of the session: False when it sends faster than the rate limit."""
        now = time.monotonic()
        cfg = self.config
        live.bucket = min(
            float(cfg.rate_burst), live.bucket + (now - live.bucket_t) * cfg.rate_per_s
        )
        live.bucket_t = now
        if live.bucket < 1.0:
            return False
        live.bucket -= 1.0
        return True

    def count_decisions(self, decisions: list[dict[str, Any]]) -> None:
        """Count the planner's ``decisions`` of one estimate (``Guide.decided``)."""
        self.planned += len(decisions)
        self.fallbacks += sum(1 for d in decisions if d.get("fallback"))

    async def start_update(self, live: Live) -> None:
        """Run the model update that fell due at the answer just sent, beside the
        decisions. By default on a twin of the model
        (:meth:`~pingnav.agent.PINGAgent.take_pending_update`), trained in
        :attr:`trainer`'s process: the session goes on deciding with its model as it
        was, and the first decision after the update has finished uses the updated one
        (:meth:`poll_update`), so that no answer waits for a training. With
        ``await_updates`` on the agent's model itself, in :attr:`updater`'s thread, and
        the session's next decision awaits it: it decides as an agent that updates at
        once. Either way the profile is committed with the first commit after the update
        is in place, and an update still running when the next falls due is awaited
        first."""
        agent = live.agent
        if agent is None or not agent.update_pending:
            return
        await self.await_update(live)  # updates build on each other, in order
        job = None if self.config.await_updates else agent.take_pending_update()

        def run() -> None:
            t0 = time.perf_counter()
            self.train(agent, job)
            self.update_ms.append((time.perf_counter() - t0) * 1000.0)

        live.update_job = job
        live.update = asyncio.get_running_loop().run_in_executor(self.updater, run)

    def train(self, agent: Any, job: Any) -> None:
        """Run ``agent``'s pending model update: ``job`` (taken out by
        :meth:`~pingnav.agent.PINGAgent.take_pending_update`) in :attr:`trainer`'s
        process, or, with no job, on the agent's own model here."""
        if job is None:
            agent.run_pending_update()
        else:
            job.run(None if self.trainer is None else self.trainer.train)

    async def await_update(self, live: Live) -> None:
        """Wait for the session's model update started by :meth:`start_update`, and put
        it in place."""
        if live.update is not None:
            fut, live.update = live.update, None
            await fut
            self._apply(live)

    def poll_update(self, live: Live) -> None:
        """Put the session's model update in place if it has finished (else the session
        decides with its model as it is)."""
        if live.update is not None and live.update.done():
            fut, live.update = live.update, None
            fut.result()  # an update that failed fails here
            self._apply(live)

    def _apply(self, live: Live) -> None:
        job, live.update_job = live.update_job, None
        if job is not None:
            live.agent.apply_update(job)

    def walked_s(self, live: Live) -> float:
        g = live.guide
        return g.n_estimates * g.ticks_per_estimate * g.dt_s

    def commit_due(self, live: Live, frame: dict[str, Any], *, ended: bool = False) -> bool:
        """Whether :meth:`commit` has anything to write now: instructions, a model update,
        the end, or ``log_every`` records of the log."""
        return bool(
            ended
            or frame.get("instructions")
            or len(live.unsaved) >= self.config.log_every
            or (live.agent is not None and len(live.agent.updates) > live.saved_updates)
        )

    async def commit(self, live: Live, frame: dict[str, Any], *, ended: bool = False) -> None:
        """Record a decision: its instructions, the session's log since the last commit
        (estimates with what the policy said, app events: what a resume replays), its
        progress and, when the agent's model was updated, the profile; all in one
        transaction, shared with the commits of the other sessions that are due at the
        same time (``Service.committer``)."""
        if not self.commit_due(live, frame, ended=ended):
            return
        agent = live.agent
        new_updates = [] if agent is None else agent.updates[live.saved_updates :]
        model_npz = None
        if new_updates:  # read here: the agent is not deciding now, nothing changes it
            model_npz = profile_npz(agent)
        job = Commit(
            live.row_id,
            live.user_id,
            live.unsaved,
            list(frame.get("instructions", [])),
            float(frame.get("t_s", 0.0)),
            ended,
            new_updates,
            self.walked_s(live),
            live.counted_s,
            model_npz,
        )
        live.unsaved = []
        await self.committer.submit(job)
        if new_updates or ended:
            live.counted_s = job.walked_s
        live.saved_updates += len(new_updates)

    def write(self, jobs: list[Commit]) -> list[tuple[bool, Any]]:
        """Write ``jobs`` in one transaction (in a worker thread): the log and the
        instructions of all as one bulk insert, the progress of the sessions (estimate
        times, not decreasing) as one bulk update; a model update or an end also writes
        the user's profile."""
        events = [
            {"session_id": j.session_id, "t_s": t, "kind": kind, "payload_json": json.dumps(p)}
            for j in jobs
            for t, kind, p in [
                *((r["t_s"], r["kind"], r) for r in j.log),
                *((i["at_s"], "instruction", i) for i in j.instructions),
            ]
        ]
        plain = [j for j in jobs if not (j.new_updates or j.ended)]
        with self.factory.begin() as s:
            if events:
                s.execute(insert(db.EventRow), events)
            if plain:
                s.execute(
                    update(db.SessionRow),
                    [{"id": j.session_id, "last_t_s": j.t_s, "status": "walking"} for j in plain],
                )
            for job in jobs:
                if job.new_updates or job.ended:
                    _write_profile(s, job)
                    s.flush()  # the next job of the same user sees this one's profile
        return [(True, None)] * len(jobs)


def profile_npz(agent: Any) -> bytes:
    """The agent's model as a profile stores it (``np.savez`` of its arrays: the
    combiner, the new-user model, the optimizer state, the counters)."""
    buf = io.BytesIO()
    np.savez(buf, **agent.model.arrays())
    return buf.getvalue()


@dataclass
class Commit:
    """What one session's commit writes (read on the event loop, written in a thread)."""

    session_id: str
    user_id: str
    log: list[dict[str, Any]]
    instructions: list[dict[str, Any]]
    t_s: float
    ended: bool
    new_updates: list[dict[str, Any]]
    walked_s: float
    counted_s: float
    model_npz: bytes | None


def _write_profile(s: Any, job: Commit) -> None:
    """The session's progress and the user's profile after a model update or the end."""
    row = s.get(db.SessionRow, job.session_id)
    assert row is not None
    row.last_t_s = max(row.last_t_s, job.t_s)
    row.status = "ended" if job.ended else "walking"
    prof = s.get(db.Profile, job.user_id)
    if prof is None:
        prof = db.Profile(user_id=job.user_id, walks=0, walk_s=0.0, updates=0, rejected=0)
        prof.history_json = "[]"
        s.add(prof)
    prof.walk_s = (prof.walk_s or 0.0) + max(0.0, job.walked_s - job.counted_s)
    row.walked_s = job.walked_s
    if job.new_updates:
        prof.model_npz = job.model_npz
        prof.updates = (prof.updates or 0) + sum(u["accepted"] for u in job.new_updates)
        prof.rejected = (prof.rejected or 0) + sum(not u["accepted"] for u in job.new_updates)
        hist = json.loads(prof.history_json or "[]")
        hist.extend(_update_record(u) for u in job.new_updates)
        prof.history_json = json.dumps(hist)
    if job.ended:
        prof.walks = (prof.walks or 0) + 1
    prof.updated_s = time.time()


def _update_record(u: dict[str, Any]) -> dict[str, Any]:
    def num(v: Any) -> float | None:
        return round(float(v), 6) if v is not None and math.isfinite(float(v)) else None

    return {
        "t_walk_s": num(u["t_walk_s"]),
        "accepted": bool(u["accepted"]),
        "loss_before": num(u["loss_before"]),
        "loss_after": num(u["loss_after"]),
        "reason": u.get("reason", ""),
    }


def load_experts(config: ServiceConfig, say: Any = print) -> dict[str, Any]:
    """PING's pretrained experts, as the demo makes them (cached; trained on first use),
    with the planner settings: ``spec``, ``experts``, ``expert_names``, ``units``, ``mpc``."""
    from pingnav.cache import cache_root
    from pingnav.experiments.demo import DemoConfig, pretrained_experts

    # PING as the service was measured with (docs/service.md): the experts' own 1 x 50
    # person-agnostic member, which stacks with them, and no gate; not yet the
    # evaluation's planner member and gate (docs/planning.md, "A gate on the combiner")
    demo = DemoConfig(ping_agnostic="member", ping_gate=0.0)
    if config.experts == "quick":
        demo = demo.quick()
    if config.cohort_users:
        demo = replace(demo, cohort=replace(demo.cohort, n_users=config.cohort_users))
    if config.expert_updates:
        demo = replace(demo, expert_updates=config.expert_updates)
    if config.mpc_candidates:
        demo = replace(demo, mpc=replace(demo.mpc, n_candidates=config.mpc_candidates))
    say(f"loading PING's experts ({config.experts}) from the cache in {cache_root()}")
    t0 = time.perf_counter()
    models, reused = pretrained_experts(demo)
    if not all(reused.values()):
        say(f"trained them once, in {time.perf_counter() - t0:.0f} s (cached for next time)")
    return {**models, "mpc": demo.mpc}


def load_uploaded(files: dict[str, str]) -> FloorPlan:
    """The map of uploaded ``files`` (file name -> text), read as ``pingnav route`` reads
    a file or folder; a :class:`~pingnav.errors.MapError` names the uploaded file."""
    from pingnav.building.io import load_map

    for name in files:
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise ServiceError("is not a plain file name", file=name, item="files")
    with tempfile.TemporaryDirectory(prefix="pingnav-map-") as tmp:
        folder = Path(tmp)
        for name, text in files.items():
            (folder / name).write_text(text, encoding="utf-8")
        target = folder / next(iter(files)) if len(files) == 1 else folder
        try:
            return load_map(target, strict=True)
        except PingnavError as e:
            if e.file is not None:
                e.file = Path(e.file).name if Path(e.file) != folder else "(the upload)"
                e.args = (e.message,)
            raise


def plan_route_ends(plan: FloorPlan, start: str, goal: str) -> Route:
    from pingnav.building.route import plan_route

    return plan_route(plan, start, goal)


def route_summary(route: Route) -> dict[str, Any]:
    j = route.to_json()
    return {
        "start": j["start"],
        "goal": j["goal"],
        "length_m": j["length_m"],
        "floors": j["floors"],
        "turns": j["turns"],
        "floor_changes": j["floor_changes"],
    }


def _error_detail(e: PingnavError) -> dict[str, Any]:
    return {"file": e.file, "item": e.item, "problem": e.problem, "message": e.message}


# ---------------------------------------------------------------------------- the app
def create_app(config: ServiceConfig, *, say: Any = print) -> FastAPI:
    """The guidance service (see the module docstring)."""
    svc = Service(config)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> Any:
        await asyncio.to_thread(svc.load, say)
        svc.batcher.start()
        svc.committer.start()
        say("pingnav service ready")
        yield
        await svc.batcher.stop()
        await svc.committer.stop()
        svc.updater.shutdown(wait=True)
        if svc.trainer is not None:
            svc.trainer.close()

    app = FastAPI(
        title="pingnav guidance service",
        version="1",
        summary="PING and NavCog's rules for a navigation app: sessions, profiles, live view",
        lifespan=lifespan,
    )
    app.state.service = svc

    @app.exception_handler(PingnavError)
    async def _pingnav_error(_r: Request, e: PingnavError) -> JSONResponse:
        return JSONResponse({"detail": _error_detail(e)}, status_code=422)

    def auth(request: Request) -> str:
        return svc.user_of(bearer(request.headers.get("authorization")))

    @app.get("/v1/health")
    async def health() -> dict[str, Any]:
        """200 once the service is ready (maps and experts loaded); ``batches``: the PING
        decisions served together so far (rounds, the largest batch, decisions served,
        those past their budget: ``late``);
        ``commits``: the sessions' commits and the transactions they were written in;
        ``updates``: the PING model updates run (after their answers) and the longest [ms];
        ``decisions``: PING's planner decisions, and those of them that gave NavCog's
        choice because their budget was spent (``fallback``, ``decision_budget_ms``)."""
        return {
            "status": "ok",
            "ping": svc.models is not None,
            "sessions": len(svc.live),
            "maps": sorted(svc.plans),
            "commits": {"transactions": svc.committer.rounds, "commits": svc.committer.served},
            "batches": {
                "rounds": svc.batcher.rounds,
                "largest": svc.batcher.largest,
                "served": svc.batcher.served,
                "late": svc.batcher.late,
            },
            "decisions": {"planned": svc.planned, "fallback": svc.fallbacks},
            "updates": {
                "count": len(svc.update_ms),
                "max_ms": round(max(svc.update_ms), 3) if svc.update_ms else None,
            },
        }

    @app.post("/v1/users", status_code=201)
    async def new_user() -> dict[str, str]:
        """A new user: its id and bearer token (shown once, stored hashed)."""
        token = new_token()
        uid = db.new_id()
        with svc.factory.begin() as s:
            s.add(db.User(id=uid, token_sha256=token_hash(token), created_s=time.time()))
        return {"id": uid, "token": token}

    @app.get("/v1/users/{user_id}/profile")
    async def profile(user_id: str, me: str = Depends(auth)) -> dict[str, Any]:
        """The user's walks, minutes, model updates and the adaptation so far."""
        if user_id != me:
            raise HTTPException(403, "a token sees its own user's profile only")
        with svc.factory() as s:
            prof = s.get(db.Profile, user_id)
        if prof is None:
            return {
                "user": user_id,
                "walks": 0,
                "minutes": 0.0,
                "updates": 0,
                "rejected": 0,
                "adaptation": [],
                "has_model": False,
            }
        return {
            "user": user_id,
            "walks": prof.walks,
            "minutes": round(prof.walk_s / 60.0, 3),
            "updates": prof.updates,
            "rejected": prof.rejected,
            "adaptation": json.loads(prof.history_json or "[]"),
            "has_model": prof.model_npz is not None,
        }

    @app.post("/v1/maps", status_code=201)
    async def upload_map(body: MapUpload, me: str = Depends(auth)) -> dict[str, Any]:
        """Upload a map; 422 naming the file, the item and the problem when it is bad."""
        plan = await asyncio.to_thread(load_uploaded, body.files)
        mid = db.new_id()
        with svc.factory.begin() as s:
            s.add(
                db.MapRow(
                    id=mid,
                    owner_id=me,
                    name=body.name,
                    files_json=json.dumps(body.files),
                    created_s=time.time(),
                )
            )
        svc.plans[mid] = plan
        return {
            "id": mid,
            "name": body.name,
            "floors": sorted(plan.floors),
            "routes": sorted(plan.provenance.get("routes", {})),
        }

    @app.post("/v1/sessions", status_code=201)
    async def new_session(body: SessionRequest, me: str = Depends(auth)) -> dict[str, Any]:
        """Start a walk; answers with the route (length, turns, floors) and the stream."""
        if body.policy not in POLICIES:
            raise HTTPException(422, f"policy must be one of {', '.join(POLICIES)}")
        if body.policy == "ping" and svc.models is None:
            raise HTTPException(422, "this server runs without PING's experts (--experts none)")
        plan = svc.plan_of(body.map, me)
        start, goal = body.from_, body.to
        if body.route is not None:
            named = plan.provenance.get("routes", {})
            if body.route not in named:
                known = ", ".join(sorted(named)) or "none"
                raise HTTPException(422, f"map has no route {body.route!r} (known: {known})")
            start, goal = named[body.route]
        if not start or not goal:
            raise HTTPException(422, "give route, or from and to")
        route = await asyncio.to_thread(plan_route_ends, plan, str(start), str(goal))
        sid = db.new_id()
        summary = route_summary(route)
        with svc.factory.begin() as s:
            s.add(
                db.SessionRow(
                    id=sid,
                    user_id=me,
                    map_id=body.map,
                    start=str(start),
                    goal=str(goal),
                    policy=body.policy,
                    status="created",
                    route_json=json.dumps(summary),
                    last_t_s=0.0,
                    walked_s=0.0,
                    created_s=time.time(),
                )
            )
        return {
            "id": sid,
            "policy": body.policy,
            "map": body.map,
            "route": summary,
            "stream": f"/v1/sessions/{sid}/stream",
        }

    def session_row(sid: str, me: str) -> db.SessionRow:
        with svc.factory() as s:
            row = s.get(db.SessionRow, sid)
        if row is None:
            raise HTTPException(404, f"no session {sid!r}")
        if row.user_id != me:
            raise HTTPException(403, "that session belongs to another user")
        return row

    @app.get("/v1/sessions/{sid}")
    async def get_session(sid: str, me: str = Depends(auth)) -> dict[str, Any]:
        """A session: status, route, the instructions given so far."""
        row = session_row(sid, me)
        with svc.factory() as s:
            evs = s.scalars(
                select(db.EventRow)
                .where(db.EventRow.session_id == sid, db.EventRow.kind == "instruction")
                .order_by(db.EventRow.id)
            ).all()
        return {
            "id": sid,
            "status": row.status,
            "policy": row.policy,
            "map": row.map_id,
            "route": json.loads(row.route_json),
            "last_t_s": row.last_t_s,
            "instructions": [json.loads(e.payload_json) for e in evs],
        }

    @app.websocket("/v1/sessions/{sid}/stream")
    async def stream(ws: WebSocket, sid: str) -> None:
        token = bearer(ws.headers.get("authorization")) or ws.query_params.get("token")
        try:
            me = svc.user_of(token)
            row = session_row(sid, me)
            if row.status == "ended":
                raise HTTPException(409, "that session has ended")
            resumed = sid in svc.live or row.status == "walking"
            live = await asyncio.to_thread(svc.open_live, row)
        except HTTPException as e:
            await ws.send_denial_response(JSONResponse({"detail": e.detail}, e.status_code))
            return
        await ws.accept()
        live.connected = True
        await ws.send_json(
            {
                "type": "hello",
                "session": sid,
                "resumed": resumed,
                "last_t_s": row.last_t_s,
                "policy": row.policy,
                "rate_per_s": config.rate_per_s,
                "rate_burst": config.rate_burst,
                "route": json.loads(row.route_json),
            }
        )
        floors = set(live.guide.plan.floors)
        first = True
        try:
            while True:
                msg = await ws.receive()
                t_recv = time.perf_counter()
                if msg["type"] == "websocket.disconnect":
                    break
                text = msg.get("text")
                if text is None:
                    text = msg.get("bytes") or b""
                if not svc.allow(live):
                    await ws.send_json(
                        {
                            "type": "error",
                            "field": "frame",
                            "problem": "rate limit: too many messages, dropped",
                        }
                    )
                    continue
                try:
                    m = parse(text, max_bytes=config.max_frame_bytes, floors=floors)
                    if isinstance(m, AppEvent):
                        ended = await handle_event(live, m)
                        if ended:
                            await ws.send_json({"type": "ended", "reason": "the app ended it"})
                            await ws.close()
                            return
                        continue
                    again = live.guide.repeat_of(m) if first else None
                    first = False
                    if again is not None:  # re-sent after a reconnect: the same answer
                        await ws.send_text(json.dumps(again))
                        continue
                    live.guide.check(m)
                except BadMessage as e:
                    await ws.send_json(e.frame())
                    continue
                t0 = time.perf_counter()
                if config.await_updates:
                    await svc.await_update(live)  # decide with the model updated by now
                else:
                    svc.poll_update(live)  # the updated model if it is ready
                waited_ms = (time.perf_counter() - t0) * 1000.0
                gen = live.guide.steps(m)
                if live.agent is None:
                    frame = run_alone(gen)
                else:
                    budget = config.decision_budget_ms / 1000.0
                    frame = await svc.batcher.run(gen, t_recv + budget if budget > 0 else None)
                    svc.count_decisions(live.guide.decided)
                ms = (time.perf_counter() - t0) * 1000.0
                svc.decision_ms.append(ms)
                frame["decision_ms"] = round(ms, 3)
                frame["update_wait_ms"] = round(waited_ms, 3)
                live.unsaved.append(live.guide.record)
                # committed before the answer is sent (the database's wait off the event
                # loop): a resume after a crash then knows everything the app was told
                if svc.commit_due(live, frame):
                    t1 = time.perf_counter()
                    await svc.commit(live, frame)
                    frame["commit_ms"] = round((time.perf_counter() - t1) * 1000.0, 3)
                service_ms = (time.perf_counter() - t_recv) * 1000.0
                svc.service_ms.append(service_ms)
                frame["service_ms"] = round(service_ms, 3)
                await ws.send_text(json.dumps(frame))
                await svc.start_update(live)  # a model update due runs after the answer
        except WebSocketDisconnect:
            pass
        finally:
            live.connected = False

    async def handle_event(live: Live, ev: AppEvent) -> bool:
        if ev.event != "ended":
            live.guide.event(ev.event, ev.t_s)
            live.unsaved.append(event_record(ev.event, ev.t_s))
            return False
        await svc.await_update(live)  # the profile holds the last update too
        await svc.commit(live, {"t_s": ev.t_s}, ended=True)
        svc.live.pop(live.row_id, None)
        return True

    # -------------------------------------------------------------- live view
    @app.get("/live", response_class=HTMLResponse, include_in_schema=False)
    async def live_page() -> str:
        """The live view (self-contained: no external assets); give the token as
        ``/live#token=...``."""
        return resources.files("pingnav.service").joinpath("live.html").read_text("utf-8")

    @app.get("/v1/live/sessions")
    async def live_sessions(me: str = Depends(auth)) -> list[dict[str, Any]]:
        """The user's sessions running now."""
        return [
            {
                "id": lv.row_id,
                "policy": lv.policy,
                "map": lv.map_id,
                "connected": lv.connected,
                "estimates": lv.guide.n_estimates,
                "instructions": len(lv.guide.given),
            }
            for lv in svc.live.values()
            if lv.user_id == me
        ]

    @app.get("/v1/live/sessions/{sid}")
    async def live_session(sid: str, since: int = 0, me: str = Depends(auth)) -> dict[str, Any]:
        """One running session for the live view: its floor plan and route (with
        ``since=0``), the estimates and instructions after the ``since``-th estimate,
        and the model's predicted path (PING only)."""
        row = session_row(sid, me)
        lv = svc.live.get(sid)
        if lv is None:
            raise HTTPException(404, f"session {sid!r} is not running")
        g = lv.guide
        out: dict[str, Any] = {
            "id": sid,
            "policy": row.policy,
            "estimates": g.n_estimates,
            "trail": [list(p) for p in g.trail[since:]],
            "instructions": [
                {"at_s": i["at_s"], "text": i["text"], "type": i["type"]} for i in g.given
            ],
            "done_at_s": g.done_at_s,
            "predicted": g.predicted,
        }
        if since == 0:
            out["plan"] = plan_outline(g.plan)
            out["route"] = {
                "points": np.round(g.route.points, 2).tolist(),
                "floors": g.route.point_floors.astype(int).tolist(),
            }
        return out

    return app


def plan_outline(plan: FloorPlan) -> dict[str, Any]:
    """The floors' free space as rings of points [m] (simplified to 0.2 m), by floor."""
    out: dict[str, Any] = {}
    for level, fl in plan.floors.items():
        rings: list[list[list[float]]] = []
        for poly in (
            fl.free_space.simplify(0.2).geoms
            if hasattr(fl.free_space.simplify(0.2), "geoms")
            else [fl.free_space.simplify(0.2)]
        ):
            rings.append(np.round(np.asarray(poly.exterior.coords), 2).tolist())
            rings.extend(np.round(np.asarray(r.coords), 2).tolist() for r in poly.interiors)
        out[str(level)] = rings
    return out
