"""The guidance service (``pingnav serve``) and its reference client, over real sockets.

Every server here is a subprocess listening on 127.0.0.1 on a free port, started and
stopped by a fixture, waited for with a deadline. The navcog server runs without PING's
experts; the PING server trains tiny experts once into the session's private cache.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

SRC = Path(__file__).resolve().parents[1] / "src"
START_TIMEOUT_S = 300.0
"""A server must answer /v1/health within this long (the PING server trains its tiny
experts first)."""
TINY_PING = ["--cohort-users", "2", "--expert-updates", "20", "--mpc-candidates", "16"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    url: str
    db: Path
    proc: subprocess.Popen[bytes]
    args: list[str]
    env: dict[str, str]
    log: Path

    def start(self) -> None:
        self.proc = _spawn(self.args, self.env, self.log)
        _wait_ready(self)

    def kill(self) -> None:
        """SIGKILL, as a crash would."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


def _spawn(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("ab")
    return subprocess.Popen(
        [sys.executable, "-m", "pingnav", "serve", *args], env=env, stdout=fh, stderr=fh
    )


def _wait_ready(server: Server) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if server.proc.poll() is not None:
            raise AssertionError(f"the server exited: {server.log.read_text()[-2000:]}")
        try:
            if httpx.get(f"{server.url}/v1/health", timeout=2.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    server.stop()
    raise AssertionError(f"the server did not get ready in {START_TIMEOUT_S} s")


def start_server(root: Path, extra: list[str]) -> Server:
    port = free_port()
    db = root / "state.sqlite3"
    env = {
        **os.environ,
        "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
        "PINGNAV_DATA": str(root / "data"),
    }
    args = ["--host", "127.0.0.1", "--port", str(port), "--db", f"sqlite:///{db}", *extra]
    server = Server(f"http://127.0.0.1:{port}", db, None, args, env, root / "server.log")  # type: ignore[arg-type]
    server.start()
    return server


@pytest.fixture(scope="module")
def navcog_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    server = start_server(tmp_path_factory.mktemp("navcog-server"), ["--experts", "none"])
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def ping_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    server = start_server(tmp_path_factory.mktemp("ping-server"), TINY_PING)
    try:
        yield server
    finally:
        server.stop()


def user(url: str) -> dict[str, str]:
    r = httpx.post(f"{url}/v1/users", timeout=10)
    assert r.status_code == 201, r.text
    out: dict[str, str] = r.json()
    return out


def auth(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


# ---------------------------------------------------------------------------- replay
def test_navcog_replay_equals_the_in_process_walk(navcog_server: Server) -> None:
    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route
    from pingnav.experiments.simulate import SimulateConfig, simulate_walk
    from pingnav.service.client import replay_walk

    tok = user(navcog_server.url)["token"]
    for route_name, seed in (("route1", 3), ("route2", 11)):
        remote = asyncio.run(replay_walk(navcog_server.url, tok, route_name, seed, "navcog"))
        plan = default_building()
        route = plan_route(plan, *ROUTES[route_name])
        log, _ = simulate_walk(plan, route, SimulateConfig(route=route_name, seed=seed))
        local = [{"onset_s": round(e.onset_s, 3), "text": e.instruction.text()} for e in log.events]
        assert remote["instructions"] == local, route_name
        assert remote["duration_s"] == log.metrics["duration_s"]
        assert {k: remote[k] for k in log.metrics} == log.metrics


def test_client_replay_cli_prints_simulate_metrics(navcog_server: Server) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pingnav",
            "client",
            "replay",
            "--url",
            navcog_server.url,
            "--route",
            "route3",
            "--seed",
            "5",
            "--policy",
            "navcog",
            "--walkers",
            "2",
            "--json",
        ],
        env=navcog_server.env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    walks = json.loads(out.stdout)
    assert len(walks) == 2
    assert {"duration_s", "arrived", "n_instructions", "on_path_fraction"} <= set(walks[0])
    assert walks[0]["session"] != walks[1]["session"]


# ---------------------------------------------------------------------------- auth
def test_auth_401_403_and_tokens_stored_hashed(navcog_server: Server) -> None:
    url = navcog_server.url
    a, b = user(url), user(url)
    assert httpx.get(f"{url}/v1/users/{a['id']}/profile").status_code == 401
    bad = httpx.get(f"{url}/v1/users/{a['id']}/profile", headers=auth("png_nope"))
    assert bad.status_code == 401
    assert (
        httpx.get(f"{url}/v1/users/{a['id']}/profile", headers=auth(a["token"])).status_code == 200
    )
    assert (
        httpx.get(f"{url}/v1/users/{a['id']}/profile", headers=auth(b["token"])).status_code == 403
    )
    r = httpx.post(
        f"{url}/v1/sessions", json={"route": "route1", "policy": "navcog"}, headers=auth(a["token"])
    )
    assert r.status_code == 201
    sid = r.json()["id"]
    assert r.json()["route"]["length_m"] > 0 and r.json()["route"]["turns"]
    assert httpx.get(f"{url}/v1/sessions/{sid}", headers=auth(b["token"])).status_code == 403
    assert httpx.post(f"{url}/v1/sessions", json={"route": "route1"}).status_code == 401
    with pytest.raises(Exception, match="403"):
        connect(
            f"{url.replace('http', 'ws')}/v1/sessions/{sid}/stream",
            additional_headers=auth(b["token"]),
            open_timeout=10,
        )
    con = sqlite3.connect(navcog_server.db)
    try:
        rows = con.execute("SELECT token_sha256 FROM users").fetchall()
        dump = "\n".join(con.iterdump())
    finally:
        con.close()
    hashes = {r[0] for r in rows}
    assert hashlib.sha256(a["token"].encode()).hexdigest() in hashes
    assert a["token"] not in dump and b["token"] not in dump


# ---------------------------------------------------------------------------- maps
def test_map_upload_is_validated(navcog_server: Server, tmp_path: Path) -> None:
    from pingnav.building.default import default_building
    from pingnav.building.native import save_native

    path = tmp_path / "map.geojson"
    save_native(default_building(), path)
    text = path.read_text(encoding="utf-8")
    tok = user(navcog_server.url)["token"]
    ok = httpx.post(
        f"{navcog_server.url}/v1/maps",
        headers=auth(tok),
        timeout=60,
        json={"name": "copy", "files": {"copy.geojson": text}},
    )
    assert ok.status_code == 201, ok.text
    assert ok.json()["floors"] == [-1, 1, 3]
    s = httpx.post(
        f"{navcog_server.url}/v1/sessions",
        headers=auth(tok),
        timeout=60,
        json={"map": ok.json()["id"], "route": "route2", "policy": "navcog"},
    )
    assert s.status_code == 201, s.text
    d = json.loads(text)
    for f in d["features"]:
        if f["properties"].get("kind") == "link":
            f["properties"]["end"] = "nowhere"
            bad_link = f["properties"]["id"]
            break
    bad = httpx.post(
        f"{navcog_server.url}/v1/maps",
        headers=auth(tok),
        timeout=60,
        json={"name": "broken", "files": {"broken.geojson": json.dumps(d)}},
    )
    assert bad.status_code == 422
    detail = bad.json()["detail"]
    assert detail["file"] == "broken.geojson"
    assert detail["item"] == f"link {bad_link}"
    assert "nowhere" in detail["problem"]


# ---------------------------------------------------------------------------- stream
def _stream(server: Server, tok: str, policy: str = "navcog") -> tuple[str, Any]:
    r = httpx.post(
        f"{server.url}/v1/sessions",
        json={"route": "route1", "policy": policy},
        headers=auth(tok),
        timeout=60,
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    ws = connect(
        f"{server.url.replace('http', 'ws')}/v1/sessions/{sid}/stream",
        additional_headers=auth(tok),
        open_timeout=60,
    )
    return sid, ws


def _hello(ws: Any) -> dict[str, Any]:
    hello: dict[str, Any] = json.loads(ws.recv(timeout=60))
    assert hello["type"] == "hello"
    return hello


def test_bad_messages_get_an_error_frame_and_the_stream_stays_open(navcog_server: Server) -> None:
    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route

    route = plan_route(default_building(), *ROUTES["route1"])
    x, y, floor, heading = route.pose_at(0.0)
    good = {
        "type": "estimate",
        "t_s": 1.0,
        "x": x,
        "y": y,
        "floor": floor,
        "heading_rad": heading,
        "speaking": False,
    }
    cases = [
        ({**good, "x": "3"}, "x"),
        ({k: v for k, v in good.items() if k != "heading_rad"}, "heading_rad"),
        (json.dumps({**good, "y": float("nan")}), "y"),
        ({**good, "floor": 7}, "floor"),
        ({**good, "speaking": 1}, "speaking"),
        ({**good, "t_s": 0.5}, "t_s"),  # after the good one at 1.0: time goes backwards
        ({"type": "teleport"}, "type"),
        ({"type": "event", "event": "dance", "t_s": 2.0}, "event"),
        ("not json", "frame"),
        ("x" * 20000, "frame"),
    ]
    tok = user(navcog_server.url)["token"]
    _, ws = _stream(navcog_server, tok)
    with ws:
        _hello(ws)
        ws.send(json.dumps(good))
        assert json.loads(ws.recv(timeout=30))["type"] == "decision"
        for msg, field in cases:
            ws.send(msg if isinstance(msg, str) else json.dumps(msg))
            frame = json.loads(ws.recv(timeout=30))
            assert frame["type"] == "error" and frame["field"] == field, (field, frame)
            assert frame["problem"]
        ws.send(json.dumps({**good, "t_s": 1.5}))
        after = json.loads(ws.recv(timeout=30))
        assert after["type"] == "decision" and after["seq"] == 2


def test_a_flood_is_rate_limited_and_does_not_slow_another_session(navcog_server: Server) -> None:
    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route

    route = plan_route(default_building(), *ROUTES["route1"])
    x, y, floor, heading = route.pose_at(0.0)
    est = {
        "type": "estimate",
        "x": x,
        "y": y,
        "floor": floor,
        "heading_rad": heading,
        "speaking": False,
    }
    tok = user(navcog_server.url)["token"]
    _, flood = _stream(navcog_server, tok)
    _, calm = _stream(navcog_server, tok)
    with flood, calm:
        _hello(flood)
        _hello(calm)
        for k in range(400):
            flood.send(json.dumps({**est, "t_s": 0.5 * k}))
        lat = []
        for k in range(5):
            t0 = time.perf_counter()
            calm.send(json.dumps({**est, "t_s": 0.5 * k}))
            assert json.loads(calm.recv(timeout=30))["type"] == "decision"
            lat.append(time.perf_counter() - t0)
        frames = [json.loads(flood.recv(timeout=30)) for _ in range(400)]
    limited = [f for f in frames if f["type"] == "error"]
    assert limited and all("rate limit" in f["problem"] for f in limited)
    assert sorted(lat)[2] < 0.5


# ---------------------------------------------------------------------------- profiles
def _profile(server: Server, u: dict[str, str]) -> dict[str, Any]:
    r = httpx.get(f"{server.url}/v1/users/{u['id']}/profile", headers=auth(u["token"]), timeout=30)
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


def _model_counter(server: Server, uid: str) -> int:
    """The update counter inside the stored model bytes (the scheme's own count)."""
    import io

    import numpy as np

    con = sqlite3.connect(server.db)
    try:
        (blob,) = con.execute("SELECT model_npz FROM profiles WHERE user_id = ?", (uid,)).fetchone()
    finally:
        con.close()
    with np.load(io.BytesIO(blob)) as z:
        return int(z["counters"][0])


def test_ping_profile_persists_and_the_next_session_starts_from_it(ping_server: Server) -> None:
    from pingnav.service.client import replay_walk

    u = user(ping_server.url)
    first = asyncio.run(replay_walk(ping_server.url, u["token"], "route1", 3, "ping"))
    assert first["arrived"]
    p1 = _profile(ping_server, u)
    assert p1["walks"] == 1 and p1["updates"] >= 3 and p1["has_model"]
    assert p1["minutes"] == pytest.approx(first["duration_s"] / 60.0, abs=0.05)
    assert len(p1["adaptation"]) == p1["updates"] + p1["rejected"]
    assert _model_counter(ping_server, u["id"]) == p1["updates"]
    asyncio.run(replay_walk(ping_server.url, u["token"], "route2", 4, "ping"))
    p2 = _profile(ping_server, u)
    assert p2["walks"] == 2 and p2["updates"] > p1["updates"]
    # the second session's model went on counting from the first one's: it was loaded
    assert _model_counter(ping_server, u["id"]) == p2["updates"]


def test_the_ping_server_warms_up_before_it_is_ready_and_leaves_no_trace(
    ping_server: Server,
) -> None:
    log = ping_server.log.read_text()
    warmed = re.search(r"warmed up in [0-9.]+ s \(model updates: (\d+); profile of (\d+)", log)
    assert warmed is not None and int(warmed.group(1)) >= 1  # its model update ran
    assert int(warmed.group(2)) > 0  # and its profile was serialized as a commit does
    assert log.index("warmed up in") < log.index("pingnav service ready")
    with sqlite3.connect(ping_server.db) as con:  # the throwaway walk wrote nothing
        users = {r[0] for r in con.execute("select id from users")}
        owners = {r[0] for t in ("sessions", "profiles") for r in con.execute(
            f"select user_id from {t}"
        )}  # fmt: skip
    assert "" not in users and owners <= users


def _descendants(pid: int) -> list[int]:
    """The processes under ``pid`` (Linux's /proc)."""
    out: list[int] = []
    kids: list[str] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):  # children are listed by thread
        try:
            kids += (task / "children").read_text().split()
        except OSError:
            pass
    for k in map(int, kids):
        out += [k, *_descendants(k)]
    return out


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, ended but not yet reaped, does not)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status


def test_sigkill_mid_walk_then_reconnect_resumes_and_keeps_committed_updates(
    ping_server: Server,
) -> None:
    from pingnav.service.client import ReplayWalk

    u = user(ping_server.url)
    sid, ws = _stream(ping_server, u["token"], "ping")
    rw = ReplayWalk("route1", 8, "ping")

    def in_db(sql: str, *args: object) -> Any:
        con = sqlite3.connect(ping_server.db)
        try:
            return con.execute(sql, args).fetchone()[0]
        finally:
            con.close()

    def committed_updates() -> int:
        n = in_db("SELECT updates FROM profiles WHERE user_id = ?", u["id"])
        return 0 if n is None else int(n)

    with ws:
        _hello(ws)
        # two model updates (every 30 s of walking), trained beside the decisions: the
        # walk goes on until the second is in place and committed (at most 20 s more)
        while rw.walk.t_s < 70.0 or (committed_updates() < 2 and rw.walk.t_s < 90.0):
            ws.send(json.dumps(rw.estimate()))
            rw.apply(json.loads(ws.recv(timeout=60)))
            time.sleep(0.025)  # within the rate limit (50 messages a second)
        ws.send(json.dumps(rw.estimate()))  # in flight when the server dies
        kids = _descendants(ping_server.proc.pid)
        ping_server.kill()
    assert kids  # the model updates' trainer process (and multiprocessing's tracker) ...
    deadline = time.monotonic() + 15.0
    while any(_alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [k for k in kids if _alive(k)]  # ... end by themselves with the server
    committed = committed_updates()
    n_ins = in_db(
        "SELECT COUNT(*) FROM session_events WHERE session_id = ? AND kind = 'instruction'", sid
    )
    assert committed == 2
    assert n_ins == len(rw.walk.events)  # every instruction given was recorded
    ping_server.start()
    assert _profile(ping_server, u)["updates"] == committed
    url = f"{ping_server.url.replace('http', 'ws')}/v1/sessions/{sid}/stream"
    with connect(url, additional_headers=auth(u["token"]), open_timeout=60) as ws2:
        hello = _hello(ws2)
        assert hello["resumed"] and hello["last_t_s"] >= 69.5  # every estimate is logged
        # the walk's state came back from the log: the instructions given, the estimates
        seen = httpx.get(
            f"{ping_server.url}/v1/live/sessions/{sid}", headers=auth(u["token"]), timeout=30
        ).json()
        assert len(seen["instructions"]) == n_ins
        assert seen["estimates"] >= round(rw.walk.t_s / 0.5)
        while not rw.finished:
            ws2.send(json.dumps(rw.estimate()))
            rw.apply(json.loads(ws2.recv(timeout=60)))
            time.sleep(0.025)
        ws2.send(json.dumps({"type": "event", "event": "ended", "t_s": rw.walk.t_s}))
        assert json.loads(ws2.recv(timeout=30))["type"] == "ended"
    assert rw.walk.arrived
    after = _profile(ping_server, u)
    assert after["updates"] > committed and after["walks"] == 1
    assert _model_counter(ping_server, u["id"]) == after["updates"]
    # the agent went on counting its walking time and its update data: the third update
    # is 30 s after the second (at 89 s of walking), not 30 s after the restart
    t_updates = [a["t_walk_s"] for a in after["adaptation"]]
    assert t_updates[:3] == pytest.approx([30.0, 59.5, 89.0])


def test_sigkill_mid_walk_then_reconnect_walks_on_as_if_nothing_happened(
    navcog_server: Server,
) -> None:
    """NavCog's rules resumed from the session's log: the walk, killed in the middle and
    resumed, equals the walk run in-process (same instructions at the same times)."""
    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route
    from pingnav.experiments.simulate import SimulateConfig, simulate_walk
    from pingnav.service.client import ReplayWalk

    u = user(navcog_server.url)
    sid, ws = _stream(navcog_server, u["token"])
    rw = ReplayWalk("route1", 3, "navcog")
    with ws:
        _hello(ws)
        while rw.walk.t_s < 60.0:
            ws.send(json.dumps(rw.estimate()))
            rw.apply(json.loads(ws.recv(timeout=60)))
            time.sleep(0.025)  # within the rate limit (50 messages a second)
        ws.send(json.dumps(rw.estimate()))  # in flight when the server dies
        navcog_server.kill()
    navcog_server.start()
    url = f"{navcog_server.url.replace('http', 'ws')}/v1/sessions/{sid}/stream"
    with connect(url, additional_headers=auth(u["token"]), open_timeout=60) as ws2:
        assert _hello(ws2)["resumed"]
        while not rw.finished:  # the estimate in flight is sent again first
            ws2.send(json.dumps(rw.estimate()))
            rw.apply(json.loads(ws2.recv(timeout=60)))
            time.sleep(0.025)
        ws2.send(json.dumps({"type": "event", "event": "ended", "t_s": rw.walk.t_s}))
        assert json.loads(ws2.recv(timeout=30))["type"] == "ended"
    remote = rw.result(sid)
    plan = default_building()
    log, _ = simulate_walk(plan, plan_route(plan, *ROUTES["route1"]), SimulateConfig(seed=3))
    local = [{"onset_s": round(e.onset_s, 3), "text": e.instruction.text()} for e in log.events]
    assert remote["instructions"] == local
    assert {k: remote[k] for k in log.metrics} == log.metrics


# ---------------------------------------------------------------------------- live view
def test_live_view_draws_a_streaming_walk_in_chromium(navcog_server: Server) -> None:
    _live_view(navcog_server, "navcog", lambda seen, wait_for: None)


def test_live_view_draws_pings_predicted_path_in_chromium(ping_server: Server) -> None:
    def predicted(seen: Any, wait_for: Any) -> None:
        # PING plans after NavCog's 30 s warm-up: each planned decision's predicted path
        wait_for(lambda: seen("predictions") > 1, "the model's predicted path", 240.0)
        wait_for(lambda: seen("predictedDrawn") > 30.0, "the predicted path drawn")

    _live_view(ping_server, "ping", predicted)


def _live_view(server: Server, policy: str, more: Any) -> None:
    import threading

    from browser import chromium

    from pingnav.service.client import ReplayWalk

    u = user(server.url)
    sid, ws = _stream(server, u["token"], policy)
    rw = ReplayWalk("route1", 2, policy)
    stop = threading.Event()

    def walk() -> None:
        with ws:
            _hello(ws)
            while not rw.finished and not stop.is_set():
                ws.send(json.dumps(rw.estimate()))
                rw.apply(json.loads(ws.recv(timeout=60)))
                time.sleep(0.05)

    walker = threading.Thread(target=walk, daemon=True)
    walker.start()
    try:
        with chromium() as driver:
            driver.get(f"{server.url}/live#token={u['token']}")

            def seen(key: str) -> float:
                return float(driver.execute_script(f"return +(document.body.dataset.{key} || 0)"))

            def wait_for(cond: Any, what: str, timeout_s: float = 60.0) -> None:
                deadline = time.monotonic() + timeout_s
                while time.monotonic() < deadline:
                    if cond():
                        return
                    time.sleep(0.2)
                raise AssertionError(f"the live view never showed {what}")

            wait_for(lambda: seen("estimates") > 5, "estimates")
            first = seen("estimates")
            wait_for(lambda: seen("estimates") > first + 10, "the walk moving on")
            wait_for(lambda: seen("instructions") > 0, "an instruction")
            more(seen, wait_for)
            listed = driver.execute_script(
                "return Array.from(document.querySelectorAll('.s')).map(d => d.dataset.sid)"
            )
            assert sid in listed
            painted = driver.execute_script(
                "const c = document.getElementById('map'); const d = c.getContext('2d')"
                ".getImageData(0, 0, c.width, c.height).data; let n = 0;"
                "for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 0) n++; return n;"
            )
            assert painted > 1000  # the floor plan, the route and the trail were drawn
            severe = [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
            assert not severe, severe
            fetched = driver.execute_script(
                "return performance.getEntriesByType('resource').map(e => e.name)"
            )
            assert all(f.startswith(server.url) for f in fetched), fetched
    finally:
        stop.set()
        walker.join(timeout=60)
