"""The guidance service under load: concurrent walkers at 2 Hz against one server.

A server (``pingnav serve``) is started on the loopback address (127.0.0.1, a free port)
with a fresh SQLite file; ``--walkers`` replayed walkers (the reference client's,
:class:`pingnav.service.client.ReplayWalk`, seeds 0..N-1, each its own user) walk
``--route`` at the wall clock's pace, one estimate every 0.5 s, their starts spread over
0.5 s. Bounded: every walk ends after at most ``--seconds`` of walking, the whole run
after ``--seconds`` + start-up + 60 s, and the server is stopped at the end.

Reported: estimates sent and answered (no message lost: equal, no error frame), the
round-trip decision latency p50/p99 [ms] seen by the client and the service's own
decision time p50/p99. Targets (issue 16): p99 at most 200 ms for ``ping`` (the
decisions of concurrent sessions batched), 20 ms for ``navcog``.

    python benchmarks/bench_service.py --policy navcog
    python benchmarks/bench_service.py --policy ping
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, write_result

TARGET_P99_MS = {"ping": 200.0, "navcog": 20.0}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out"))
    ap.add_argument("--policy", choices=["ping", "navcog"], default="navcog")
    ap.add_argument("--walkers", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0, help="walking time per walker [s]")
    ap.add_argument("--route", default="route1")
    ap.add_argument("--experts", default="quick", help="the server's --experts (ping)")
    args = ap.parse_args()
    if not 1 <= args.walkers <= 200 or not 1.0 <= args.seconds <= 600.0:
        ap.error("walkers must be 1..200 and seconds 1..600 (the benchmark is bounded)")

    import httpx

    from pingnav.service.client import ReplayStats, percentiles

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="bench-service-") as tmp:
        env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "PINGNAV_DATA": tmp}
        experts = "none" if args.policy == "navcog" else args.experts
        log = Path(tmp) / "server.log"
        with log.open("wb") as fh:
            proc = subprocess.Popen(
                [sys.executable, "-m", "pingnav.cli", "serve", "--host", "127.0.0.1",
                 "--port", str(port), "--experts", experts],
                env=env, stdout=fh, stderr=fh,
            )  # fmt: skip
        try:
            t0 = time.monotonic()
            while True:
                if proc.poll() is not None:
                    raise SystemExit(f"the server exited: {log.read_text()[-2000:]}")
                try:
                    if httpx.get(f"{url}/v1/health", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() - t0 > 900:
                    raise SystemExit("the server did not get ready in 900 s")
                time.sleep(0.5)
            startup_s = time.monotonic() - t0
            stats = ReplayStats()
            t1 = time.monotonic()
            walks = asyncio.run(
                asyncio.wait_for(
                    _load(url, args.route, args.policy, args.walkers, args.seconds, stats),
                    timeout=args.seconds + 60.0 + args.walkers,
                )
            )
            wall_s = time.monotonic() - t1
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    lat = percentiles(stats.latency_ms)
    dec = percentiles(stats.decision_ms)
    target = TARGET_P99_MS[args.policy]
    write_result(
        args.out,
        f"bench_service_{args.policy}",
        {
            "policy": args.policy,
            "walkers": args.walkers,
            "walk_seconds_max": args.seconds,
            "route": args.route,
            "server_startup_s": round(startup_s, 1),
            "wall_s": round(wall_s, 1),
            "estimates_sent": stats.sent,
            "decisions_received": stats.answered,
            "error_frames": len(stats.errors),
            "no_message_lost": stats.sent == stats.answered and not stats.errors,
            "latency_ms": lat,
            "service_decision_ms": dec,
            "arrived": sum(bool(w["arrived"]) for w in walks),
            "target_p99_ms": target,
            "meets_target": lat["p99"] is not None and lat["p99"] <= target,
        },
    )


async def _load(
    url: str, route: str, policy: str, walkers: int, seconds: float, stats: object
) -> list[dict[str, object]]:
    from pingnav.service.client import new_user, replay_walk

    async def one(k: int) -> dict[str, object]:
        await asyncio.sleep(0.5 * k / walkers)
        tok = (await asyncio.to_thread(new_user, url))["token"]
        return await replay_walk(
            url,
            tok,
            route,
            k,
            policy,
            realtime=True,
            max_time_s=seconds,
            stats=stats,  # type: ignore[arg-type]
        )

    return list(await asyncio.gather(*(one(k) for k in range(walkers))))


if __name__ == "__main__":
    main()
