"""Speed of one weighted-experts update: M = 8 experts, a 30 s batch, one core.

Target (the personalization issue): at most 100 ms per update. The experts are trained
briefly on a generated cohort (their quality does not change the cost of an update); the
batch is 30 s (60 steps) of the ninth user's walking. Threads: OMP/MKL/OpenBLAS and torch
set to 1 before anything is imported.

    .venv/bin/python benchmarks/bench_personalization.py [--out DIR] [--cohort DIR]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from _common import ROOT, write_result  # noqa: E402

torch.set_num_threads(1)


def main() -> None:
    from pingnav.building.default import default_building
    from pingnav.data.schema import Dataset, load_dataset
    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.engine.cohort import CohortConfig, generate_cohort
    from pingnav.experiments.adaptation import stream_batches
    from pingnav.personalization.schemes import (
        SchemeConfig,
        make_scheme,
        segment_batch,
        train_expert,
    )

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out")
    ap.add_argument("--cohort", type=Path, default=None, help="reuse a cohort folder")
    args = ap.parse_args()
    ds: Dataset
    if args.cohort is not None:
        ds = load_dataset(args.cohort)
    else:
        ds, _ = generate_cohort(CohortConfig(seed=0))
    plan = default_building()
    spec = FeatureSpec()
    ts = build_transitions(ds, spec, plan)
    users = ts.users
    prior = ts.of_users(users[:8])
    new = ts.of_users(users[8:9])
    cfg = replace(SchemeConfig(), expert_updates=100)
    experts = [train_expert(prior.of_users([u]), cfg, i) for i, u in enumerate(users[:8])]
    batches = stream_batches(new, 60)[:25]
    result: dict[str, object] = {
        "threads": "torch 1, OMP/MKL/OpenBLAS 1",
        "n_experts": len(experts),
        "batch_steps": 60,
        "n_batches": len(batches),
    }
    for iters in (SchemeConfig().adapt_iters, 20):
        sc = make_scheme("experts", spec, replace(cfg, adapt_iters=iters))
        sc.set_units(prior)
        sc.set_experts(experts, users[:8])  # type: ignore[attr-defined]
        sc.update(segment_batch(batches[0]))  # warm-up
        ms = []
        for b in batches[1:]:
            t0 = time.perf_counter()
            sc.update(segment_batch(b))
            ms.append((time.perf_counter() - t0) * 1000.0)
        key = "default" if iters == SchemeConfig().adapt_iters else "iters20"
        result[f"update_ms_median_{key}"] = round(float(np.median(ms)), 2)
        result[f"update_ms_p90_{key}"] = round(float(np.percentile(ms, 90)), 2)
        result[f"adapt_iters_{key}"] = iters
    result["target_ms"] = 100.0
    result["pass"] = bool(result["update_ms_median_default"] <= 100.0)  # type: ignore[operator]
    write_result(args.out, "personalization", result)


if __name__ == "__main__":
    with tempfile.TemporaryDirectory():
        main()
