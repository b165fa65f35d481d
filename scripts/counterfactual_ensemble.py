"""Does an ensemble of planner models know what a heading correction does, where one model
does not? And does a model respond to a correction at all?

    python scripts/counterfactual_ensemble.py --members 5 --out DIR

``--members`` copies of ``mpc_agnostic``'s model (the 2 x 100 free-run LSTM, trained as
the evaluation trains it) are trained on the exploring cohort with random heading
corrections (``cohort_explore``, ``--corrections-per-min`` 2 by default), with training
seeds 1000, 1001, ... (the cohort is the same; only the initialization and the batches'
order differ). A member already in ``DIR`` (``member_<seed>.pkl``) is loaded instead, and a check
already run (``DIR/check_<seed>/metrics.json``) is read.
Each member goes through the counterfactual check with inserted corrections
(:mod:`pingnav.experiments.counterfactual`: validation seed 1000, ``--walkers`` walkers,
3 words each, "slight left" and "slight right" inserted 4 s after each). The script
then scores, per kind of edit, the Spearman correlation of the true change of return
with each member's predicted change, with the members' mean (the ensemble) and with two
pessimistic scores (the members' minimum; their mean minus one standard deviation).

It also probes the first member's response to a word: at every 15 s of each checked
walk (from 20 s), the model warmed up on the last 10 s of estimates as the check warms
it, 20 s rolled out under silence and under the same with "slight left", "slight right",
"turn left" or "turn right" at the first step; the predicted heading difference at 2, 4
and 10 s and the lateral offset at 10 s, both towards the word's side (positive: the
walker turned as told).

The walker's own simulator gets the same probe (``simulator_response``): at the same
moments of the same walks, two copies with the same noise walk 10 s on with nothing
said, one of them told the word at the first tick (what the model should predict).

``--rollout-weight`` and ``--instruction-memory`` train the members otherwise than the
evaluation does (its model: free-run loss 1, no memory); give each variant its own
``--out``.

Writes ``DIR/metrics.json``: ``spearman[kind]`` with ``members`` (list), ``mean``,
``min`` and ``mean_minus_sd``; ``inserts`` (mean true and predicted change, the share
of inserts every member predicts a gain for, the members' spread); ``response[word]`` and
``simulator_response[word]`` (``heading_deg_mean`` and ``_sd`` at 2/4/10 s,
``lateral_m_mean`` and ``_sd``, ``n``).
Never run it on the evaluation seed 0.
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

import pingnav.experiments.counterfactual as cf
import pingnav.experiments.navigation as nav
from pingnav.dynamics.rollout import History, rollout_from, warm_start
from pingnav.fsio import atomic_path, write_json_atomic
from pingnav.mdp.vocabulary import index_of

WORDS = ("slight_left", "slight_right")
PROBED = ("slight_left", "slight_right", "turn_left", "turn_right")
"""The words whose predicted response is probed."""


def member(seed: int, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """The models of one training seed (cached in ``out``)."""
    path = out / f"member_{seed}.pkl"
    if path.exists():
        with path.open("rb") as fh:
            return dict(pickle.load(fh))
    models = nav.train_models(navigation(seed, args))
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        pickle.dump(models, fh)
    return models


def navigation(seed: int, args: argparse.Namespace) -> nav.NavigationConfig:
    return nav.NavigationConfig(
        policies=("mpc_agnostic",),
        cohort_explore=True,
        cohort_corrections_per_min=args.corrections_per_min,
        seed=seed,
        rollout_weight=args.rollout_weight,
        instruction_memory=args.instruction_memory,
    )


def check(cfg: cf.CounterfactualConfig, models: dict[str, Any], out: Path) -> list[Any]:
    """The counterfactual check's pairs for one member (its report in ``out``; read from
    there when it has run already)."""
    if (out / "metrics.json").exists():
        return list(json.loads((out / "metrics.json").read_text())["pairs"])
    real = nav.train_models

    def trained(c: Any, progress: Any = None, *, runner: Any = None) -> dict[str, Any]:
        return models

    nav.train_models = trained  # type: ignore[assignment]
    try:
        return list(cf.run(cfg, out)["pairs"])
    finally:
        nav.train_models = real


def response(
    cfg: cf.CounterfactualConfig, models: dict[str, Any], walks: list[Any]
) -> dict[str, Any]:
    """The model's predicted response to a word against silence (module docstring), at
    the probe's moments of the checked ``walks`` (as recorded by the check)."""
    vocab = cf._vocab_matrix()
    horizon = 40
    rows: dict[str, list[list[float]]] = {w: [] for w in PROBED}
    for recorded in walks:
        model, enc = cf._predictors(cfg, models, recorded.plan)["agnostic"]
        log = recorded.log()
        heard = [(ev.onset_s, ev.instruction) for ev in recorded.events]
        for t0 in _moments(recorded):
            hist = cf._history(log.est, log.t_s, heard, t0, 0.5, vocab)
            if hist is None:
                continue
            p, a, floor = hist
            cur = warm_start(model, History(p, a, p[:, 0, 2], np.array([floor]), None), enc)
            seqs = np.zeros((1 + len(PROBED), horizon), dtype=np.int64)
            for r, w in enumerate(PROBED, start=1):
                seqs[r, 0] = index_of(w)
            q = np.concatenate([rollout_from(model, cur, vocab[r][None], enc).pose for r in seqs])
            at = [4, 8, 20]  # 2, 4 and 10 s of 0.5 s steps
            for r, w in enumerate(PROBED, start=1):
                rows[w].append(_towards(w, q[r, at], q[0, at], float(q[0, 0, 2])))
    return _summary(rows)


def simulator_response(cfg: cf.CounterfactualConfig, walks: list[Any]) -> dict[str, Any]:
    """The same probe on the walker's own simulator: at the same moments of the same
    walks (under NavCog's rules up to then), two copies with the same noise walk 10 s on
    with nothing said, one of them told the word at the first tick."""
    from pingnav.experiments.navigation import new_walk, trial_route

    rows: dict[str, list[list[float]]] = {w: [] for w in PROBED}
    nav_cfg = cfg.walk_config()
    for i, recorded in enumerate(walks):
        walk, _ = new_walk(i, "navcog", nav_cfg, {}, trial_route(nav_cfg, i))
        for t0 in _moments(recorded):
            if not cf._walk_until(walk, t0):
                break
            start = walk.pose.heading_rad
            poses = {w: _walk_on(walk.copy(), w) for w in (None, *PROBED)}
            silent = poses[None]
            if silent is None:
                continue
            for w in PROBED:
                told = poses[w]
                if told is not None:
                    rows[w].append(_towards(w, told, silent, start))
    return _summary(rows)


def _moments(recorded: Any) -> list[float]:
    """The probe's moments of a recorded walk: every 15 s from 20 s, 25 s before its end."""
    return [float(t) for t in np.arange(20.0, float(recorded.log().t_s[-1]) - 25.0, 15.0)]


def _towards(word: str, told: np.ndarray, silent: np.ndarray, heading0: float) -> list[float]:
    """Heading differences [deg] of ``told`` against ``silent`` (poses x, y, heading at
    2, 4 and 10 s) and the lateral offset [m] at 10 s across ``heading0``, both towards
    ``word``'s side."""
    side = 1.0 if word.endswith("left") else -1.0
    told, silent = np.asarray(told, dtype=float), np.asarray(silent, dtype=float)
    dh = np.degrees(np.angle(np.exp(1j * (told[:, 2] - silent[:, 2]))))
    d = told[-1, :2] - silent[-1, :2]
    lateral = -np.sin(heading0) * d[0] + np.cos(heading0) * d[1]
    return [*(side * dh).tolist(), float(side * lateral)]


def _walk_on(walk: Any, word: str | None) -> np.ndarray | None:
    """Poses (x, y, heading) of ``walk`` 2, 4 and 10 s on, with ``word`` said at the
    first tick and nothing else (None: it ended first)."""
    out: list[tuple[float, float, float]] = []
    said = [cf.PLANNER_VOCABULARY[index_of(word)]] if word else []
    for tick in range(1, 101):
        obs = walk.begin()
        if obs is None:
            return None
        walk.policy.act(obs)  # the rules' state moves on; what they say is not said
        walk.advance(said if tick == 1 else [])
        if tick in (20, 40, 100):
            p = walk.pose
            out.append((p.x, p.y, p.heading_rad))
    return np.array(out)


def _summary(rows: dict[str, list[list[float]]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for w, v in rows.items():
        arr = np.array(v)
        out[w] = {
            "n": len(arr),
            "heading_deg_mean": np.round(arr[:, :3].mean(0), 2).tolist(),
            "heading_deg_sd": np.round(arr[:, :3].std(0), 2).tolist(),
            "lateral_m_mean": round(float(arr[:, 3].mean()), 3),
            "lateral_m_sd": round(float(arr[:, 3].std()), 3),
        }
    return out


def rho(pred: np.ndarray, true: np.ndarray) -> float:
    return round(float(spearmanr(pred, true).statistic), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--walkers", type=int, default=12)
    ap.add_argument("--corrections-per-min", type=float, default=2.0)
    ap.add_argument(
        "--rollout-weight", type=float, default=1.0, help="the free-run loss (1: as evaluated)"
    )
    ap.add_argument("--instruction-memory", action="store_true")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if not 1 <= args.members <= 20 or not 1 <= args.walkers <= 100:
        ap.error("--members must be 1..20 and --walkers 1..100")
    if not (0.0 <= args.rollout_weight <= 100.0 and 0.0 <= args.corrections_per_min <= 60.0):
        ap.error("--rollout-weight must be within 0-100 and --corrections-per-min within 0-60")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    cfg = cf.CounterfactualConfig(
        walkers=args.walkers,
        events_per_walk=3,
        seed=1000,
        insert_words=WORDS,
        models=("agnostic",),
        navigation=navigation(1000, args),
    )
    seeds = [1000 + k for k in range(args.members)]
    preds: dict[tuple[Any, ...], list[float]] = {}
    meta: dict[tuple[Any, ...], tuple[str, float]] = {}
    first: dict[str, Any] = {}
    for seed in seeds:
        models = member(seed, args, out)
        first = first or models
        for p in check(cfg, models, out / f"check_{seed}"):
            key = (p["walker"], p["route"], p["edit"], p["t0_s"], p["word"])
            preds.setdefault(key, []).append(p["predicted_change"]["agnostic"])
            meta[key] = (p["kind"], p["true_change"])
        print(f"member {seed}: checked", flush=True)
    keys = [k for k, v in preds.items() if len(v) == len(seeds) and None not in v]
    kinds = sorted({meta[k][0] for k in keys})
    result: dict[str, Any] = {
        "members": seeds,
        "walkers": args.walkers,
        "config": {k: v for k, v in vars(args).items() if k != "out"},
        "spearman": {},
    }
    for kind in [*kinds, "all"]:
        ks = [k for k in keys if kind == "all" or meta[k][0] == kind]
        p = np.array([preds[k] for k in ks])
        t = np.array([meta[k][1] for k in ks])
        result["spearman"][kind] = {
            "n": len(ks),
            "members": [rho(p[:, j], t) for j in range(len(seeds))],
            "mean": rho(p.mean(1), t),
            "min": rho(p.min(1), t),
            "mean_minus_sd": rho(p.mean(1) - p.std(1), t),
        }
    ins = np.array([preds[k] for k in keys if meta[k][0] == "insert"])
    t_ins = np.array([meta[k][1] for k in keys if meta[k][0] == "insert"])
    result["inserts"] = {
        "n": len(ins),
        "true_change_mean": round(float(t_ins.mean()), 3),
        "predicted_change_mean": round(float(ins.mean()), 3),
        "share_every_member_predicts_gain": round(float((ins.min(1) > 0).mean()), 3),
        "members_sd_mean": round(float(ins.std(1).mean()), 3),
    }
    walks = [cf._walk_words(cfg, i)[1] for i in range(cfg.walkers)]  # as the check walked
    result["response"] = response(cfg, first, walks)
    result["simulator_response"] = simulator_response(cfg, walks)
    write_json_atomic(out / "metrics.json", result)
    for kind, v in result["spearman"].items():
        print(f"{kind:8s} n={v['n']:3d} members {v['members']} mean {v['mean']} min {v['min']}")
    print("inserts", result["inserts"])
    for w, v in result["response"].items():
        print("model", w, v)
    for w, v in result["simulator_response"].items():
        print("simulator", w, v)


if __name__ == "__main__":
    main()
