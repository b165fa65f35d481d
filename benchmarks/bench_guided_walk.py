"""A guided walk's speed: one simulated walker with the phone sensors, the particle-filter
localizer (500 particles) and NavCog's policy, on the embedded building, on one core.

Target (issue 3): at least 500x faster than real time. Each of the three study routes is
walked with several seeds; the figure is simulated seconds per wall-clock second over all
walks (the first walk, which builds the floor rasters, is timed apart as warm-up).
numpy runs on one thread (OMP/OpenBLAS/MKL threads pinned to 1 before numpy loads).
"""

from __future__ import annotations

import time

from _common import one_thread, parser, write_result

one_thread()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args()

    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route
    from pingnav.experiments.simulate import SimulateConfig, simulate_walk

    plan = default_building()
    t = time.perf_counter()
    simulate_walk(plan, plan_route(plan, *ROUTES["route1"]), SimulateConfig(seed=10_000))
    warmup_s = time.perf_counter() - t
    sim_s = wall_s = 0.0
    per_route: dict[str, dict[str, float]] = {}
    arrived = 0
    errs = []
    for name, ends in ROUTES.items():
        route = plan_route(plan, *ends)
        r_sim = r_wall = 0.0
        for seed in range(args.seeds):
            t = time.perf_counter()
            log, _ = simulate_walk(plan, route, SimulateConfig(route=name, seed=seed))
            r_wall += time.perf_counter() - t
            r_sim += float(log.t_s[-1])
            arrived += bool(log.arrived)
            errs.append(log.metrics["localization_error_mean_m"])
        per_route[name] = {
            "sim_s": round(r_sim, 1),
            "wall_s": round(r_wall, 3),
            "speedup": round(r_sim / r_wall, 1),
        }
        sim_s += r_sim
        wall_s += r_wall
    n = args.seeds * len(ROUTES)
    write_result(
        args.out,
        "guided_walk",
        {
            "walks": n,
            "threads": 1,
            "warmup_s": round(warmup_s, 3),
            "simulated_s": round(sim_s, 1),
            "wall_s": round(wall_s, 3),
            "speedup_vs_real_time": round(sim_s / wall_s, 1),
            "per_route": per_route,
            "arrived": arrived,
            "localization_error_mean_m": round(sum(errs) / len(errs), 3),
            "target_speedup": 500,
            "meets_target": bool(sim_s / wall_s >= 500),
        },
    )


if __name__ == "__main__":
    main()
