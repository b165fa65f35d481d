"""The navigation evaluation's speed, batched against unbatched, side by side in one run.

Stages, each timed on its own (wall clock, ``--workers`` processes, one PyTorch / BLAS
thread each: ``limit_threads(1)`` in every worker):

1. the models (the cached cohort, then the person-agnostic LSTM and the experts trained
   as parallel folds);
2. NavCog's trials of the first ``--compare`` walkers, batched (each process's walks in
   lockstep) and unbatched (one after the other);
3. the MPC trials (``mpc_agnostic`` and ``ping``) of the same walkers, both ways, with
   decisions per second;
4. unless ``--no-full``: the full default evaluation
   (:func:`pingnav.experiments.navigation.run_navigation`, ``--trials`` walkers x 3
   policies, models trained, batched), as ``pingnav experiment navigation`` runs it.

Checks: NavCog's metrics are identical batched and unbatched; for the MPC policies the
paired differences (batched - unbatched) of every metric over the compared walkers, with
95% t intervals (they may differ only by the rounding of batched products).

Targets (the engine issue): the full evaluation in at most 5 minutes on 2 cores; at most
10 ms per walker-decision (printed here as ``ms_per_decision`` of the batched MPC stage:
its wall time x workers / decisions, which also counts the walking).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

from _common import one_thread, parser, write_result

one_thread()

METRICS = ("reward", "on_path_fraction", "large_deviations", "n_instructions", "arrived")


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--seed", type=int, default=1000, help="root seed of the walkers")
    ap.add_argument("--compare", type=int, default=24, help="walkers run both ways")
    ap.add_argument("--trials", type=int, default=100, help="walkers of the full evaluation")
    ap.add_argument("--workers", type=int, default=2, help="processes")
    ap.add_argument("--updates", type=int, default=1500, help="SGD updates per model")
    ap.add_argument("--no-full", action="store_true", help="skip the full evaluation")
    args = ap.parse_args()

    import numpy as np
    from scipy import stats

    from pingnav.experiments.navigation import (
        BatchTask,
        NavigationConfig,
        TrialTask,
        run_batch,
        run_navigation,
        run_trial,
        train_models,
    )
    from pingnav.experiments.runner import LocalRunner, limit_threads

    limit_threads(1)
    runner = LocalRunner(args.workers)
    cfg = NavigationConfig(
        trials=args.compare, seed=args.seed, workers=args.workers, model_updates=args.updates
    )
    result: dict[str, Any] = {"config": {k: v for k, v in vars(args).items() if k != "out"}}
    result["torch_threads_per_worker"] = 1

    t0 = time.perf_counter()
    models = train_models(cfg, runner=runner)
    result["models_s"] = round(time.perf_counter() - t0, 1)
    print(f"models: {result['models_s']} s", flush=True)

    rows: dict[str, list[dict[str, Any]]] = {}
    for policies, stage in ((("navcog",), "navcog"), (("mpc_agnostic", "ping"), "mpc")):
        pairs = [(i, p) for i in range(args.compare) for p in policies]
        for mode in ("batched", "unbatched"):
            t0 = time.perf_counter()
            if mode == "batched":
                n = max(1, min(args.workers, len(pairs)))
                chunks = [BatchTask(pairs[k::n], cfg, models) for k in range(n)]
                out = [r for rs in runner.map(run_batch, chunks) for r in rs]
            else:
                out = runner.map(run_trial, [TrialTask(i, p, cfg, models) for i, p in pairs])
            wall = time.perf_counter() - t0
            out.sort(key=lambda r: (r["trial"], r["policy"]))
            rows[f"{stage}_{mode}"] = out
            dec = sum(r["n_decisions"] for r in out)
            entry = {"wall_s": round(wall, 1), "trials": len(out), "decisions": dec}
            if dec:
                entry["decisions_per_s"] = round(dec / wall, 1)
                entry["ms_per_decision"] = round(1000 * wall * args.workers / dec, 1)
            result[f"{stage}_{mode}"] = entry
            print(f"{stage} {mode}: {entry}", flush=True)
        b, u = result[f"{stage}_batched"], result[f"{stage}_unbatched"]
        result[f"{stage}_speedup"] = round(u["wall_s"] / max(b["wall_s"], 1e-9), 2)

    nb, nu = rows["navcog_batched"], rows["navcog_unbatched"]
    result["navcog_identical"] = all(
        a["_log"] == c["_log"] and all(a[k] == c[k] for k in METRICS)
        for a, c in zip(nb, nu, strict=True)
    )
    diffs: dict[str, Any] = {}
    for policy in ("mpc_agnostic", "ping"):
        mb = [r for r in rows["mpc_batched"] if r["policy"] == policy]
        mu = [r for r in rows["mpc_unbatched"] if r["policy"] == policy]
        diffs[policy] = {}
        for metric in METRICS:
            d = np.array([float(a[metric]) - float(c[metric]) for a, c in zip(mb, mu, strict=True)])
            half = 0.0
            if len(d) > 1 and d.std(ddof=1) > 0:
                half = float(stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))
            lo, hi = float(d.mean()) - half, float(d.mean()) + half
            diffs[policy][metric] = {
                "mean": float(d.mean()),
                "ci95": [lo, hi],
                "contains_0": lo <= 0.0 <= hi,
                "identical_trials": int((d == 0).sum()),
            }
    result["mpc_batched_minus_unbatched"] = diffs
    result["mpc_ci_contain_0"] = all(
        v["contains_0"] for per in diffs.values() for v in per.values()
    )

    if not args.no_full:
        full = replace(NavigationConfig(), seed=args.seed, workers=args.workers)
        full = replace(full, trials=args.trials, model_updates=args.updates)
        t0 = time.perf_counter()
        m = run_navigation(full, args.out / "navigation-full", runner=runner)
        result["full"] = {
            "wall_s": round(time.perf_counter() - t0, 1),
            "models_s": m["seconds_models"],
            "trials_s": m["seconds_trials"],
            "target_s": 300,
            "policies": m["policies"],
        }
    write_result(args.out, "bench_navigation", result)


if __name__ == "__main__":
    main()
