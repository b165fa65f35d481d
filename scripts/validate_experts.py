"""Choose the personalization settings on validation walks only (issue 18).

Validation protocol: every user's last route (in route order) is dropped
(:func:`pingnav.experiments.adaptation.validation_view`); on what is left, each user with
two routes or more is a new user in turn: the schemes adapt on that user's first routes
in 30 s batches and are scored after every update on the *next-to-last* route (20 s EPE,
all and turn windows). The earlier users' experts, the fold's person-agnostic member and
the fine-tuning model are trained on the other users' remaining routes. No model and no
score ever reads a last route.

The trained members are cached in ``--cache`` (keyed by user), so that a sweep over
update rules pays for the training once.

    PYTHONPATH=src .venv/bin/python scripts/validate_experts.py weallwalk \\
        --cache /tmp/val_cache --out validation.json --variants ft_2x0.003 ex_paper ...
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pingnav.dynamics.base import load_model, save_model
from pingnav.dynamics.evaluate import Windows, make_windows
from pingnav.dynamics.lstm import LSTMModel
from pingnav.dynamics.spec import FeatureSpec, SurroundingsEncoder
from pingnav.dynamics.transitions import TransitionSet, build_transitions
from pingnav.experiments.adaptation import (
    adapt_and_score,
    split_user,
    stream_batches,
    validation_users,
    validation_view,
)
from pingnav.experiments.datasets import open_dataset
from pingnav.fsio import write_json_atomic
from pingnav.personalization.schemes import (
    AGNOSTIC,
    PAPER_RULE,
    Experts,
    Scheme,
    SchemeConfig,
    make_scheme,
    train_agnostic,
    train_expert,
)

BASE = PAPER_RULE
"""The paper's rule (the defaults before issue 18): every variant changes it."""
SCORE_AFTER = (1, 2, 3, 4, 6, 8, 12, 16, 20)
"""Numbers of updates after which a variant is scored (and after the last)."""
_B: dict[str, Any] = {
    "agnostic_member": True,
    "combiner_start": "agnostic",
    "combiner_rule": "bayes",
}
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    # fine-tuning: iterations x learning rate, and the held-back check
    "ft_2x0.003": ("finetune", {}),
    "ft_1x0.001": ("finetune", {"finetune_iters": 1, "finetune_lr": 0.001}),
    "ft_2x0.001": ("finetune", {"finetune_iters": 2, "finetune_lr": 0.001}),
    "ft_1x0.0003": ("finetune", {"finetune_iters": 1, "finetune_lr": 0.0003}),
    "ft_2x0.0003": ("finetune", {"finetune_iters": 2, "finetune_lr": 0.0003}),
    "ft_5x0.0003": ("finetune", {"finetune_iters": 5, "finetune_lr": 0.0003}),
    "ft_1x0.0001": ("finetune", {"finetune_iters": 1, "finetune_lr": 0.0001}),
    "ft_5x0.001_hold": (
        "finetune",
        {"finetune_iters": 5, "finetune_lr": 0.001, "holdout_frac": 0.2},
    ),
    "ft_2x0.003_hold": ("finetune", {"holdout_frac": 0.2}),
    "ft_0": ("finetune", {"finetune_iters": 0}),
    # weighted experts
    "ex_paper": ("experts", {}),
    "ex_agn_mean": ("experts", {"agnostic_member": True}),
    "ex_agn_sgd": ("experts", {"agnostic_member": True, "combiner_start": "agnostic"}),
    "ex_agn_0": (
        "experts",
        {"agnostic_member": True, "combiner_start": "agnostic", "adapt_iters": 0},
    ),
}
_W: dict[str, Any] = {**_B, "expert_init": "agnostic"}
VARIANTS["wx_bayes3000"] = ("experts", _W)
VARIANTS["wx_agn_0"] = ("experts", {**_W, "adapt_iters": 0, "combiner_rule": "bayes"})
for _s in (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0):
    for _p in (0.5, 0.65, 0.8, 0.9, 0.95):
        VARIANTS[f"wx_roll{_s:g}_{_p:g}"] = (
            "experts",
            {**_W, "combiner_rule": "rollout", "rollout_sigma_m": _s, "rollout_prior": _p},
        )
        VARIANTS[f"ex_roll{_s:g}_{_p:g}"] = (
            "experts",
            {**_B, "combiner_rule": "rollout", "rollout_sigma_m": _s, "rollout_prior": _p},
        )
_FORMS = {"bayes": "full", "diag": "diagonal", "speed": "speed"}
for _form, _p in ((f, p) for f in _FORMS for p in (10, 30, 100, 300, 1000, 3000)):
    _cfg = {**_B, "combiner_form": _FORMS[_form], "prior_steps": float(_p)}
    VARIANTS[f"ex_{_form}{_p}"] = ("experts", _cfg)
    VARIANTS[f"ex_{_form}{_p}_hold"] = ("experts", {**_cfg, "holdout_frac": 0.2})
    VARIANTS[f"exns_{_form}{_p}"] = ("experts_ns", _cfg)
    VARIANTS[f"ex_{_form}{_p}_mean"] = ("experts", {**_cfg, "combiner_start": "mean"})


def load_data(name: str) -> tuple[TransitionSet, Any]:
    ds, plan, _ = open_dataset(name, Path("/work/shared/data"), weallwalk_groups=("WC",))
    spec = FeatureSpec(surroundings="obstacles" if plan is not None else "none")
    return build_transitions(ds, spec, plan), plan


def _expert_seed(i: int) -> int:
    """The seed of user ``i``'s expert (as the adaptation experiment's pool seeds it)."""
    return int(np.random.SeedSequence([0, 10_000 + i, 3]).generate_state(1)[0] & 0x7FFFFFFF)


class Members:
    """The trained members of every fold, cached on disk."""

    def __init__(self, v: TransitionSet, cache: Path) -> None:
        self.v, self.cache = v, cache
        cache.mkdir(parents=True, exist_ok=True)

    def _cached(self, key: str, make: Any) -> Any:
        p = self.cache / f"{key}.npz"
        if p.exists():
            return load_model(p, expect_spec=self.v.spec)
        t0 = time.perf_counter()
        m = make()
        save_model(m, p)
        print(f"  trained {key} in {time.perf_counter() - t0:.0f} s", flush=True)
        return m

    def expert(self, i: int, u: str) -> LSTMModel:
        seed = _expert_seed(i)
        return self._cached(f"expert_{u}", lambda: train_expert(self.v.of_users([u]), BASE, seed))

    def warm_expert(self, i: int, o: str, u: str, cfg: SchemeConfig) -> LSTMModel:
        """Earlier user ``o``'s expert in new user ``u``'s fold: the fold's agnostic
        member fine-tuned on ``o``'s data (``expert_init="agnostic"``)."""
        seed = _expert_seed(i)
        key = f"warm{cfg.expert_warm_updates}x{cfg.expert_warm_lr:g}_{u}_{o}"
        base = self.agnostic(u)
        return self._cached(key, lambda: train_expert(self.v.of_users([o]), cfg, seed, base))

    def prior(self, u: str) -> TransitionSet:
        return self.v.of_users([w for w in self.v.users if w != u])

    def agnostic(self, u: str) -> LSTMModel:
        return self._cached(f"agnostic_{u}", lambda: train_agnostic(self.prior(u), BASE))

    def finetune(self, u: str) -> Scheme:
        def make() -> Scheme:
            sc = make_scheme("finetune", self.v.spec, BASE)
            sc.pretrain(self.prior(u))
            return sc

        m = self._cached(f"finetune_{u}", make)
        assert isinstance(m, Scheme)
        return m


def build(name: str, cfg: SchemeConfig, u: str, mem: Members) -> Scheme:
    sc = make_scheme(name, mem.v.spec, cfg)
    prior = mem.prior(u)
    sc.set_units(prior)
    if isinstance(sc, Experts):
        others = [w for w in mem.v.users if w != u]
        idx = {w: i for i, w in enumerate(mem.v.users)}
        if cfg.expert_init == "agnostic":
            ex = [mem.warm_expert(idx[w], w, u, cfg) for w in others]
        else:
            ex = [mem.expert(idx[w], w) for w in others]
        names = list(others)
        if cfg.agnostic_member:
            ex.append(mem.agnostic(u))
            names.append(AGNOSTIC)
        sc.set_experts(ex, names)
    elif name == "finetune":
        sc.load_arrays(mem.finetune(u).arrays())
        sc._opt = None
    return sc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dataset")
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variants", nargs="+", required=True)
    args = ap.parse_args()
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ts, plan = load_data(args.dataset)
    v = validation_view(ts)
    users = validation_users(v)
    mem = Members(v, args.cache)
    enc = SurroundingsEncoder(plan, v.spec) if v.spec.n_features else None
    dt = v.spec.dt_s
    folds: dict[str, tuple[list[Any], dict[str, Windows]]] = {}
    for u in users:
        a, t, _ = split_user(v, u)
        assert not ({s.walk_id for s in a} & {s.walk_id for s in t})
        folds[u] = (
            stream_batches(a, round(30.0 / dt)),
            {"20": make_windows(t, round(10.0 / dt), round(20.0 / dt), round(1.0 / dt))},
        )
    res: dict[str, Any] = json.loads(args.out.read_text()) if args.out.exists() else {}
    for var in args.variants:
        name, over = VARIANTS[var]
        cfg = replace(BASE, **over)
        t0 = time.perf_counter()
        per_user: dict[str, dict[str, list[float]]] = {}
        for u in users:
            batches, windows = folds[u]
            sc = build(name, cfg, u, mem)
            pts = [i for i in SCORE_AFTER if i < len(batches)] + [len(batches)]
            errs, _ = adapt_and_score(sc, batches, windows, enc, score_after=set(pts))
            turn = windows["20"].turn
            per_user[u] = {
                "after_updates": [0, *pts],
                "all": [float(e.mean()) for _, e in errs["20"]],
                "turns": [
                    float(e[turn].mean()) if turn.any() else float("nan") for _, e in errs["20"]
                ],
                "held_back": len([e for e in sc.events if e["event"] == "held back"]),
            }  # type: ignore[dict-item]
        res[var] = {
            "scheme": name,
            "config": over,
            "per_user": per_user,
            "seconds": round(time.perf_counter() - t0, 1),
        }
        write_json_atomic(args.out, res)
        print(var, summary(per_user), f"({res[var]['seconds']} s)", flush=True)


def at(p: dict[str, Any], subset: str, updates: int | None) -> float:
    """A user's error after ``updates`` updates (None: the last), carried forward."""
    if updates is None:
        return float(p[subset][-1])
    idx = [i for i, k in enumerate(p["after_updates"]) if k <= updates]
    return float(p[subset][idx[-1]])


def summary(per_user: dict[str, Any]) -> str:
    out = []
    for subset in ("all", "turns"):
        m = {
            lab: np.nanmean([at(p, subset, k) for p in per_user.values()])
            for lab, k in (("0", 0), (".5", 1), ("1", 2), ("2", 4), ("3", 6), ("end", None))
        }
        out.append(f"{subset}: " + " | ".join(f"{k} {v:.2f}" for k, v in m.items()))
    return " ; ".join(out)


if __name__ == "__main__":
    main()
