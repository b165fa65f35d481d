"""Ego-centric feature throughput on the embedded building, on one core.

Target (issue 2): at least 500,000 poses per second. Poses are drawn uniformly in the
walkable space of every floor (a fixed seed), headings uniform. Table building (once per
floor, on first use) is timed apart from the queries. numpy runs these kernels on one
thread; OMP/MKL/OpenBLAS threads are pinned to 1 before numpy loads.
"""

from __future__ import annotations

import time

from _common import one_thread, parser, write_result

one_thread()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--poses", type=int, default=500_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import numpy as np
    import shapely

    from pingnav.building.default import default_building
    from pingnav.mdp.features import EgoFeatures

    plan = default_building()
    ef = EgoFeatures(plan)
    t0 = time.perf_counter()
    for level in plan.levels:
        ef.table(level)
    build_s = time.perf_counter() - t0

    rng = np.random.default_rng(args.seed)
    xs, ys, fs = [], [], []
    per = args.poses // len(plan.levels) + 1
    for level in plan.levels:
        walk = plan.walkable(level)
        minx, miny, maxx, maxy = walk.bounds
        got = 0
        while got < per:
            px = rng.uniform(minx, maxx, per * 4)
            py = rng.uniform(miny, maxy, per * 4)
            ok = shapely.contains_xy(walk, px, py)
            xs.append(px[ok][: per - got])
            ys.append(py[ok][: per - got])
            fs.append(np.full(min(ok.sum(), per - got), level))
            got += min(int(ok.sum()), per - got)
    x = np.concatenate(xs)[: args.poses]
    y = np.concatenate(ys)[: args.poses]
    f = np.concatenate(fs)[: args.poses]
    h = rng.uniform(-np.pi, np.pi, len(x))

    def rate(fn: object) -> float:
        best = float("inf")
        for _ in range(args.repeats):
            t = time.perf_counter()
            fn(x, y, h, f)  # type: ignore[operator]
            best = min(best, time.perf_counter() - t)
        return len(x) / best

    obstacles = rate(ef.obstacle_bins)
    landmarks = rate(ef.landmark_bins)
    encode = rate(ef.encode)
    write_result(
        args.out,
        "features",
        {
            "poses": len(x),
            "threads": 1,
            "table_build_s": round(build_s, 3),
            "obstacle_bins_poses_per_s": round(obstacles),
            "landmark_bins_poses_per_s": round(landmarks),
            "encode_poses_per_s": round(encode),
            "encode_feature_size": ef.size,
            "target_poses_per_s": 500_000,
            "meets_target": bool(encode >= 500_000),
        },
    )


if __name__ == "__main__":
    main()
