"""A* on the real CMU HULOP map: load time and time per query after loading.

Targets (issue 2): load at most 2 s; at most 5 ms per A* query. Queries are random pairs
of nodes (a fixed seed) of the loaded, connected graph, many across floors; the time is
for :meth:`CorridorGraph.shortest_path` (A* only) and for :func:`plan_route` (A* plus
turns, landmarks and waypoints). Single-threaded Python.
"""

from __future__ import annotations

import statistics
import sys
import time

from _common import parser, shared_data_dir, write_result


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--queries", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cmu = shared_data_dir() / "maps" / "cmu-hulop"
    if not (cmu / "features.json").is_file():
        print(f"skipped: {cmu}/features.json is absent (set PINGNAV_SHARED_DATA)")
        sys.exit(0)

    import numpy as np

    from pingnav.building.graph import CorridorGraph
    from pingnav.building.hulop import load_hulop
    from pingnav.building.route import plan_route

    loads = []
    for _ in range(3):
        t = time.perf_counter()
        plan = load_hulop(cmu)
        loads.append(time.perf_counter() - t)
    t = time.perf_counter()
    graph = CorridorGraph(plan)
    graph_s = time.perf_counter() - t

    rng = np.random.default_rng(args.seed)
    ids = sorted(plan.nodes)
    pairs = [tuple(rng.choice(ids, size=2, replace=False)) for _ in range(args.queries)]
    astar, full = [], []
    cross = 0
    for a, b in pairs:
        t = time.perf_counter()
        graph.shortest_path(str(a), str(b))
        astar.append(time.perf_counter() - t)
        t = time.perf_counter()
        r = plan_route(graph, str(a), str(b))
        full.append(time.perf_counter() - t)
        cross += len(r.floors) > 1
    ms = [v * 1e3 for v in astar]
    write_result(
        args.out,
        "routing",
        {
            "map": str(cmu),
            "nodes": len(plan.nodes),
            "links": len(plan.links),
            "load_s_best": round(min(loads), 3),
            "load_s_median": round(statistics.median(loads), 3),
            "graph_build_s": round(graph_s, 3),
            "queries": len(pairs),
            "queries_across_floors": cross,
            "astar_ms_mean": round(statistics.fmean(ms), 3),
            "astar_ms_median": round(statistics.median(ms), 3),
            "astar_ms_p95": round(float(np.percentile(ms, 95)), 3),
            "astar_ms_max": round(max(ms), 3),
            "plan_route_ms_mean": round(statistics.fmean(v * 1e3 for v in full), 3),
            "target_load_s": 2.0,
            "target_astar_ms": 5.0,
            "meets_targets": bool(min(loads) <= 2.0 and statistics.fmean(ms) <= 5.0),
        },
    )


if __name__ == "__main__":
    main()
