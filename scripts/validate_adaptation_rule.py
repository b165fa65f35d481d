"""Choose the adaptation update rule (iterations x learning rate) without any test route.

Validation protocol (docs/personalization.md): the new user is P9 of the cohort; the
earlier users are P2..P8 (P1 is left out too); the schemes adapt on P9's first route1 and
route2 walks, in 30 s batches, and are scored on P9's *second* route1 walk (20 s EPE, all
windows). Route 3, the test route of the adaptation experiment, is never read.

    .venv/bin/python scripts/validate_adaptation_rule.py COHORT_DIR --out validation.json
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from pingnav.building.default import default_building
from pingnav.data.schema import load_dataset
from pingnav.dynamics.evaluate import make_windows, window_errors
from pingnav.dynamics.spec import FeatureSpec, SurroundingsEncoder
from pingnav.dynamics.transitions import build_transitions
from pingnav.experiments.adaptation import stream_batches
from pingnav.fsio import write_json_atomic
from pingnav.personalization.schemes import (
    PAPER_RULE,
    SCHEME_NAMES,
    Experts,
    make_scheme,
    segment_batch,
    train_experts,
)

GRID = [
    (20, 0.02),
    (5, 0.01),
    (5, 0.003),
    (2, 0.003),
    (10, 0.001),
    (1, 0.003),
    (2, 0.001),
    (1, 0.01),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("cohort", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ds = load_dataset(args.cohort)
    plan = default_building()
    spec = FeatureSpec()
    ts = build_transitions(ds, spec, plan)
    enc = SurroundingsEncoder(plan, spec)
    prior = ts.of_users([f"P{i}" for i in range(2, 9)])
    v = ts.of_users(["P9"])
    walks = sorted({s.walk_id for s in v})
    r1 = [w for w in walks if w.endswith("route1")]
    r2 = [w for w in walks if w.endswith("route2")]
    first, second = (r1[0], r2[0]), r1[1]
    adapt = v.where(lambda s: s.walk_id in first)
    val = v.where(lambda s: s.walk_id == second)
    assert all(s.route_id != "route3" for s in [*adapt, *val])
    w = make_windows(val, 20, 40, 2)
    base = PAPER_RULE  # the rule this script chose the rate of
    experts, names = train_experts(prior, base)
    pre = {}
    for name in ("finetune", "finetune_mh"):
        sc = make_scheme(name, spec, base)
        sc.pretrain(prior)
        pre[name] = sc.arrays()
    batches = stream_batches(adapt, 60)
    res: dict[str, dict[str, list[float]]] = {}
    for iters, lr in GRID:
        cfg = replace(base, adapt_iters=iters, adapt_lr=lr)
        row = {}
        for name in SCHEME_NAMES:
            sc = make_scheme(name, spec, cfg)
            if isinstance(sc, Experts):
                sc.set_units(prior)
                sc.set_experts(experts, names)
            elif name == "scratch":
                sc.pretrain(prior)
            else:
                sc.set_units(prior)
                if name == "finetune_mh":
                    sc._build(len(prior.users))  # type: ignore[attr-defined]
                sc.load_arrays(pre[name])
                sc._opt = None
            curve = [window_errors(sc, w, enc).summary()["epe_m"]]
            for b in batches:
                sc.update(segment_batch(b))
                curve.append(window_errors(sc, w, enc).summary()["epe_m"])
            row[name] = [round(float(c), 3) for c in curve]
            print(
                f"{iters} x {lr}: {name} start {curve[0]:.2f} "
                f"mean {np.mean(curve[1:]):.2f} end {curve[-1]:.2f}"
            )
        res[f"{iters}x{lr}"] = row
    write_json_atomic(args.out, {"protocol": __doc__, "epe20_m_after_each_batch": res})


if __name__ == "__main__":
    main()
