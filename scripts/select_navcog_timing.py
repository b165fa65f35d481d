"""Choose ``navcog_tuned``: every configuration of the timing grid
(:data:`pingnav.planning.oracle.TIMING_GRID`) on validation walkers, one for everyone.

    python scripts/select_navcog_timing.py --seed 1000 --walkers 30 --out DIR

Each walker (the navigation evaluation's, seed ``--seed``, the routes in turn) is walked
once per configuration with the same seeds; the chosen configuration has the fewest large
deviations per walk (ties: the higher reward). Writes ``DIR/selection.json`` and prints the
table (markdown). Never run it on the evaluation seed 0.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pingnav.experiments.navigation import (
    NavigationConfig,
    new_walk,
    trial_metrics,
    trial_route,
    walk_routes,
)
from pingnav.planning.oracle import TIMING_GRID, timing_configs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--walkers", type=int, default=30)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    if a.seed < 1000:
        raise SystemExit("validation seeds are 1000 and up")
    cfg = NavigationConfig(trials=a.walkers, policies=("navcog",), seed=a.seed, workers=1)
    plan = walk_routes(cfg)[0]
    rows = []
    for nc in timing_configs():
        ms = [
            trial_metrics(
                new_walk(i, "navcog", cfg, {}, trial_route(cfg, i), navcog=nc)[0].run(), plan
            )
            for i in range(a.walkers)
        ]
        rows.append(
            {
                **{k: getattr(nc, k) for k in TIMING_GRID},
                "large_deviations": [m["large_deviations"] for m in ms],
                "large_deviations_mean": float(np.mean([m["large_deviations"] for m in ms])),
                "reward_mean": float(np.mean([m["reward"] for m in ms])),
                "arrival_rate": float(np.mean([m["arrived"] for m in ms])),
                "n_instructions_mean": float(np.mean([m["n_instructions"] for m in ms])),
            }
        )
        print(
            rows[-1]["turn_lead_s"],
            rows[-1]["approaching_distance_m"],
            rows[-1]["large_deviations_mean"],
            flush=True,
        )
    best = min(rows, key=lambda r: (r["large_deviations_mean"], -r["reward_mean"]))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "selection.json").write_text(
        json.dumps({"seed": a.seed, "walkers": a.walkers, "rows": rows, "chosen": best}, indent=1)
    )
    keys = list(TIMING_GRID)
    print("| " + " | ".join(keys) + " | large deviations | reward | arrival rate | instructions |")
    print("|" + "---|" * (len(keys) + 4))
    for r in rows:
        mark = " (chosen)" if r is best else ""
        print(
            "| "
            + " | ".join(f"{r[k]:g}" for k in keys)
            + f" | {r['large_deviations_mean']:.2f}{mark} | {r['reward_mean']:.0f} | "
            f"{r['arrival_rate']:.2f} | {r['n_instructions_mean']:.1f} |"
        )


if __name__ == "__main__":
    main()
