"""The bound of personalizing the planner's model from data: does a model that has seen
this very walker plan better?

    python scripts/personalization_bound.py --seed 1000 --walkers 24 --out DIR

Each walker of the navigation evaluation (seed ``--seed``, the routes in turn) first walks
each of the three routes once under NavCog's rules with other noise (replicate 2: never
the evaluated walk's noise, nor ``oracle_timing``'s replicate 1): 6-15 minutes of its own
walking, about what one cohort user gives an expert. ``mpc_agnostic``'s model (the 2 x 100
free-run LSTM, trained as the evaluation trains it) is then fine-tuned on those walks'
estimated poses as an expert is fine-tuned from the person-agnostic member
(:func:`pingnav.personalization.training.train_expert`: 300 SGD updates at 0.01), and the
walker is guided by MPC over it (``own``) and over the model as it is (``base``), the same
walk seeds. This is more of the walker's data, and cleaner, than any online adaptation
has in its first walk. Prints the paired differences with 95% t intervals and writes
``DIR/personalization_bound.json``. Never run it on the evaluation seed 0.
"""

from __future__ import annotations

import argparse
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.building.default import default_building
from pingnav.data.schema import Dataset, UserInfo, resample
from pingnav.dynamics.transitions import build_transitions
from pingnav.engine.cohort import walk_from_log
from pingnav.experiments.navigation import (
    ROUTE_NAMES,
    NavigationConfig,
    TrialTask,
    new_walk,
    run_trial,
    train_models,
    trial_profile,
)
from pingnav.experiments.stats import t_half_width95
from pingnav.fsio import write_json_atomic
from pingnav.personalization.base import SchemeConfig
from pingnav.personalization.training import train_expert

OWN_REPLICATE = 2
"""The noise replicate of the walker's own walks."""
KEYS = ("route", "reward", "large_deviations", "n_instructions", "arrival_time_s")


def own_model(index: int, cfg: NavigationConfig, models: dict[str, Any]) -> tuple[Any, float]:
    """``mpc_agnostic``'s model fine-tuned on walker ``index``'s own NavCog walks, and
    their minutes."""
    profile = trial_profile(cfg, index)
    walks, period = [], 0.1
    for route in ROUTE_NAMES:
        walk, _ = new_walk(
            index, "navcog", cfg, {}, route, profile=profile, replicate=OWN_REPLICATE
        )
        log = walk.run()
        period = float(log.t_s[1] - log.t_s[0])
        walks.append(walk_from_log(log, f"w{index}-{route}", "own", route))
    spec = models["spec"]
    raw = Dataset(
        name="own",
        walks=walks,
        users={"own": UserInfo("own")},
        map_kind="embedded",
        map_spec="default",
        sample_period_s=period,
    )
    ts = build_transitions(resample(raw, spec.dt_s), spec, default_building(), pose="est")
    minutes = sum(s.n_steps for s in ts) * spec.dt_s / 60.0
    return train_expert(ts, SchemeConfig(), cfg.seed + index, models["agnostic"]), minutes


def one_walker(args: tuple[int, NavigationConfig, dict[str, Any]]) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    index, cfg, models = args
    model, minutes = own_model(index, cfg, models)
    base = run_trial(TrialTask(index, "mpc_agnostic", cfg, models))
    own = run_trial(TrialTask(index, "mpc_agnostic", cfg, {**models, "agnostic": model}))
    return {
        "trial": index,
        "own_minutes": round(minutes, 2),
        "base": {k: base[k] for k in KEYS},
        "own": {k: own[k] for k in KEYS},
    }


def paired(rows: list[dict[str, Any]], key: str) -> dict[str, Any]:
    d = np.array(
        [
            float(r["own"][key]) - float(r["base"][key])
            for r in rows
            if r["own"][key] is not None and r["base"][key] is not None
        ]
    )
    h = t_half_width95(d)
    return {
        "mean": float(d.mean()),
        "ci95": [float(d.mean() - h), float(d.mean() + h)],
        "n": len(d),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--walkers", type=int, default=24)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    if a.seed == 0:
        raise SystemExit("seed 0 is the evaluation's: choose a validation seed (1000 and up)")
    cfg = NavigationConfig(trials=a.walkers, seed=a.seed, workers=a.workers,
                           policies=("mpc_agnostic",))  # fmt: skip
    models = train_models(cfg)
    with get_context("spawn").Pool(a.workers) as pool:
        rows = sorted(
            pool.imap_unordered(one_walker, [(i, cfg, models) for i in range(a.walkers)]),
            key=lambda r: r["trial"],
        )
    out = {
        "seed": a.seed,
        "walkers": a.walkers,
        "base_large_deviations_mean": float(np.mean([r["base"]["large_deviations"] for r in rows])),
        "own_large_deviations_mean": float(np.mean([r["own"]["large_deviations"] for r in rows])),
        "own_minus_base": {k: paired(rows, k) for k in KEYS[1:]},
        "trials": rows,
    }
    a.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out / "personalization_bound.json", out)
    for k, v in out["own_minus_base"].items():
        print(f"{k:18s} own - base {v['mean']:+.2f} [{v['ci95'][0]:+.2f}, {v['ci95'][1]:+.2f}]")


if __name__ == "__main__":
    main()
