"""The adaptation experiment on the simulated cohort (seed 0) for the first test users,
with the default schemes or with the paper's update rule (the defaults before issue 18).

    PYTHONPATH=src .venv/bin/python scripts/adaptation_cohort.py OUT [--users 4] [--paper]
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import torch

from pingnav.dynamics.spec import FeatureSpec
from pingnav.dynamics.transitions import build_transitions
from pingnav.experiments.adaptation import AdaptationConfig, run_adaptation
from pingnav.experiments.datasets import open_dataset
from pingnav.personalization.schemes import PAPER_RULE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("out", type=Path)
    ap.add_argument("--users", type=int, default=4)
    ap.add_argument("--paper", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    ds, plan, info = open_dataset("cohort", Path("/work/shared/data"), seed=0)
    ts = build_transitions(ds, FeatureSpec(surroundings="obstacles"), plan)
    cfg = AdaptationConfig(max_users=args.users, workers=1)
    if args.paper:
        cfg = replace(cfg, scheme=PAPER_RULE)
    run_adaptation(ts, plan, cfg, args.out, dataset_info=info)
    print((args.out / "report.md").read_text())


if __name__ == "__main__":
    main()
