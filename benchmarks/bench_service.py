"""The guidance service under load: concurrent walkers at 2 Hz against one server.

A server (``pingnav serve``) is started on the loopback address (127.0.0.1, a free port)
with a fresh SQLite file; ``--walkers`` replayed walkers (the reference client's,
:class:`pingnav.service.client.ReplayWalk`, seeds 0..N-1, each its own user) walk
``--route`` at the wall clock's pace, one estimate every 0.5 s, their starts spread over
``--stagger`` s (0.5 by default: all at once, the worst case, every walk's PING part and
first model update starting together; a larger spread is users arriving one by one).
Every walker and session is made before the walks start (making a walker takes seconds
of CPU, which would otherwise hold up the replies of the walks already going). Bounded:
every walk ends after at most ``--seconds`` of walking or ``--seconds`` + 30 s (+
``--stagger``) of wall time (a server that cannot keep up slows the walks down; each
walk then ends with its last estimate answered), the whole run is cancelled after
``--seconds`` + ``--stagger`` + 60 s + 5 s per walker, and the server is stopped at the
end.

Reported: estimates sent and answered (no message lost: equal, no error frame); latency
p50/p90/p95/p99 [ms] of every estimate: ``round_trip_ms`` as the client sees it (send to
reply, on its event loop), ``service_ms`` as the service sees it (frame received to
answer sent: the decision, its commit and the service's event-loop waits),
``decision_ms`` (the policy's computation alone, batched with other sessions' for
``ping``), ``commit_ms`` (the database's; the commits of sessions due together share a
transaction); ``client_loop_lag_ms``, how late the client's own event loop runs (the
walkers' walker, sensors and localizer share it: its share of the round trip); the
server's batches (rounds, largest, decisions served together, ``late``: past their
budget), transactions, PING model updates (run beside the decisions: count, longest) and
PING decisions (``planned``; ``fallback``: NavCog's choice given, the decision's budget
``--decision-budget-ms`` spent); the machine's load average
before and after. Targets (issue 16): p99 at most 200 ms for ``ping`` (the decisions of
concurrent sessions batched), 20 ms for ``navcog``; ``meets_target`` judges the
service's latency (``service_ms``), the round trip is reported beside it;
``over_target`` counts the estimates whose service time was over the target, by the
walk's time (per 10 s, and per second in the first 10 s), and the share of their
service time that was the decision (``decision_share``, mean; the rest: the commit and
the event loop's waits).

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
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

from _common import ROOT, write_result

if TYPE_CHECKING:
    from pingnav.service.client import ReplayStats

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
    ap.add_argument(
        "--seconds",
        type=float,
        default=60.0,
        help="walking time per walker [s] (PING plans after the first 30 s, NavCog's warm-up)",
    )
    ap.add_argument(
        "--stagger",
        type=float,
        default=0.5,
        help="the walks start spread over this long [s] (0.5: together, the worst case)",
    )
    ap.add_argument("--route", default="route1")
    ap.add_argument("--experts", default="quick", help="the server's --experts (ping)")
    ap.add_argument(
        "--expert-updates",
        type=int,
        default=0,
        help="the server's --expert-updates (ping; 0: as --experts). The experts' training "
        "length changes what they predict, not the arithmetic of a decision",
    )
    ap.add_argument(
        "--decision-budget-ms",
        type=float,
        default=100.0,
        help="the server's --decision-budget-ms (ping; 0: none): a decision not done this "
        "long after its estimate arrived gives NavCog's choice",
    )
    args = ap.parse_args()
    if not 0.0 <= args.decision_budget_ms <= 10_000.0:
        ap.error("--decision-budget-ms must be within 0-10000")
    if not 0.0 <= args.stagger <= 600.0:
        ap.error("--stagger must be within 0-600 s")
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
                [sys.executable, "-m", "pingnav", "serve", "--host", "127.0.0.1",
                 "--port", str(port), "--experts", experts,
                 "--expert-updates", str(args.expert_updates),
                 "--decision-budget-ms", str(args.decision_budget_ms)],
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
            load_before = os.getloadavg()
            t1 = time.monotonic()
            walks, lag_ms = asyncio.run(
                asyncio.wait_for(
                    _load(
                        url,
                        args.route,
                        args.policy,
                        args.walkers,
                        args.seconds,
                        stats,
                        args.stagger,
                    ),
                    timeout=args.seconds + args.stagger + 60.0 + args.walkers * 5.0,
                )
            )
            wall_s = time.monotonic() - t1
            load_after = os.getloadavg()
            health = httpx.get(f"{url}/v1/health", timeout=10).json()
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
    rtt = percentiles(stats.latency_ms)
    svc = percentiles(stats.service_ms)
    target = TARGET_P99_MS[args.policy]
    write_result(
        args.out,
        f"bench_service_{args.policy}",
        {
            "policy": args.policy,
            "walkers": args.walkers,
            "walk_seconds_max": args.seconds,
            "stagger_s": args.stagger,
            "route": args.route,
            "experts": experts,
            "expert_updates": args.expert_updates,
            "server_startup_s": round(startup_s, 1),
            "wall_s": round(wall_s, 1),
            "load_average_before": [round(v, 2) for v in load_before],
            "load_average_after": [round(v, 2) for v in load_after],
            "estimates_sent": stats.sent,
            "decisions_received": stats.answered,
            "error_frames": len(stats.errors),
            "no_message_lost": stats.sent == stats.answered and not stats.errors,
            "round_trip_ms": rtt,
            "service_ms": svc,
            "decision_ms": percentiles(stats.decision_ms),
            "update_wait_ms": percentiles(stats.update_wait_ms),
            "client_adds_ms": percentiles(
                [a - b for a, b in zip(stats.latency_ms, stats.service_ms, strict=True)]
            ),
            "client_loop_lag_ms": percentiles(lag_ms),
            "commit_ms": percentiles(stats.commit_ms),
            "server_batches": health.get("batches", {}),
            "server_commits": health.get("commits", {}),
            "server_updates": health.get("updates", {}),
            "server_decisions": health.get("decisions", {}),
            "walked_s_mean": round(sum(float(w["duration_s"]) for w in walks) / len(walks), 1),
            "arrived": sum(bool(w["arrived"]) for w in walks),
            "target_p99_ms": target,
            "meets_target": svc["p99"] is not None and svc["p99"] <= target,
            "over_target": over_target(stats, target),
        },
    )


async def _load(
    url: str,
    route: str,
    policy: str,
    walkers: int,
    seconds: float,
    stats: ReplayStats,
    stagger: float,
) -> tuple[list[dict[str, object]], list[float]]:
    from pingnav.service.client import LoopLag, replay_many

    lag = LoopLag()
    try:
        walks = await replay_many(
            url, route, 0, policy, walkers, realtime=True, max_time_s=seconds, stats=stats,
            stagger_s=stagger, on_start=lag.start, stop_after_s=seconds + 30.0 + stagger,
        )  # fmt: skip
    finally:
        lag.stop()
    return walks, lag.lag_ms


def over_target(stats: Any, target_ms: float) -> dict[str, Any]:
    """The estimates whose service time was over ``target_ms``: how many, and how they
    spread over the walk (counts per 10 s of walk time)."""
    slow = [t for t, ms in zip(stats.walk_s, stats.service_ms, strict=True) if ms > target_ms]
    bins = Counter(int(t // 10) * 10 for t in slow)
    first = Counter(int(t) for t in slow if t < 10.0)
    share = [
        d / ms for ms, d in zip(stats.service_ms, stats.decision_ms, strict=True) if ms > target_ms
    ]
    return {
        "count": len(slow),
        "by_walk_time": {f"{k}-{k + 10}s": n for k, n in sorted(bins.items())},
        "first_10s_by_second": {f"{k}-{k + 1}s": n for k, n in sorted(first.items())},
        "decision_share": round(sum(share) / len(share), 3) if share else None,
    }


if __name__ == "__main__":
    main()
