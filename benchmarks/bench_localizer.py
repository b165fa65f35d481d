"""Particle-filter localizer: time per update and mean localization error, on one core.

Target (the localizer issue): at most 1 ms per update for 500 particles with a BLE scan
included; mean localization error on the embedded building's routes within 1.5-2.1 m
(NavCog's real system: 1.8 m, the paper). The scripted walker follows each route at
about 1 m/s with a lateral wobble, riding the elevator; frames every 0.5 s, BLE scans
every 1 s. Updates are timed one by one (perf_counter) over all frames of all routes,
split into updates with a scan and steps-only updates (no scan). numpy runs on one
thread: OMP/MKL/OpenBLAS threads are pinned to 1 before numpy loads.
"""

from __future__ import annotations

import time

from _common import one_thread, parser, write_result

one_thread()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=3, help="timing passes over all frames")
    ap.add_argument("--seeds", type=int, default=5, help="seeds per route for the error")
    args = ap.parse_args()

    import numpy as np

    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route
    from pingnav.sensing import Localizer, PhoneSensors, SensorConfig, route_walk, track_walk

    plan = default_building()
    cfg = SensorConfig()
    routes = {name: plan_route(plan, a, b) for name, (a, b) in ROUTES.items()}

    # ---- timing: the same frames, replayed
    with_scan: list[float] = []
    steps_only: list[float] = []
    for k, route in enumerate(routes.values()):
        walk = route_walk(route, np.random.default_rng(k))
        phone = PhoneSensors(plan, cfg, np.random.default_rng(100 + k))
        frames = [
            phone.read(float(walk.t_s[i]), walk.pose(i), float(walk.distance_m[i]))
            for i in range(len(walk))
        ]
        loc = Localizer(
            plan,
            cfg,
            np.random.default_rng(200 + k),
            n_particles=args.particles,
            start=walk.pose(0),
        )
        for _ in range(args.repeats):
            loc.reset(walk.pose(0))
            for f in frames:
                t = time.perf_counter()
                loc.update(f)
                dt = time.perf_counter() - t
                (with_scan if f.ble is not None else steps_only).append(dt * 1e3)

    def stats(ms: list[float]) -> dict[str, float]:
        a = np.asarray(ms)
        return {
            "updates": len(a),
            "median_ms": round(float(np.median(a)), 4),
            "mean_ms": round(float(np.mean(a)), 4),
            "p95_ms": round(float(np.percentile(a, 95)), 4),
        }

    scan_stats = stats(with_scan)
    step_stats = stats(steps_only)

    # ---- accuracy: per route and seed
    per_route: dict[str, dict[str, object]] = {}
    all_err: list[float] = []
    for name, route in routes.items():
        rows = []
        for seed in range(args.seeds):
            walk = route_walk(route, np.random.default_rng(1000 + seed))
            res = track_walk(plan, walk, cfg, seed, n_particles=args.particles)
            rows.append(
                {
                    "seed": seed,
                    "mean_error_m": round(res.mean_error_m, 3),
                    "median_error_m": round(float(np.median(res.error_m)), 3),
                    "p95_error_m": round(float(np.percentile(res.error_m, 95)), 3),
                    "floor_accuracy": round(res.floor_accuracy, 4),
                }
            )
            all_err.append(res.mean_error_m)
        per_route[name] = {
            "length_m": round(route.length_m, 1),
            "mean_error_m": round(float(np.mean([r["mean_error_m"] for r in rows])), 3),
            "runs": rows,
        }
    mean_err = float(np.mean(all_err))
    write_result(
        args.out,
        "localizer",
        {
            "particles": args.particles,
            "threads": 1,
            "frame_period_s": 0.5,
            "ble_scan_interval_s": cfg.ble_scan_interval_s,
            "ms_per_update_with_scan": scan_stats["mean_ms"],
            "ms_per_update_steps_only": step_stats["mean_ms"],
            "update_with_scan": scan_stats,
            "update_steps_only": step_stats,
            "target_ms_per_update": 1.0,
            "meets_speed_target": bool(scan_stats["mean_ms"] <= 1.0),
            "mean_localization_error_m": round(mean_err, 3),
            "target_error_range_m": [1.5, 2.1],
            "meets_error_target": bool(1.5 <= mean_err <= 2.1),
            "routes": per_route,
        },
    )


if __name__ == "__main__":
    main()
