"""Dynamics-model speed on one core: fitting a person-specific LSTM, and batched rollouts.

Targets (the dynamics issue), on one core (``torch.set_num_threads(1)``; OMP/MKL/OpenBLAS
threads pinned to 1 before numpy and torch load):

(a) fitting ``lstm_reparam`` with the default config (1 layer x 50 units, 1500 SGD
    updates) on one user of the simulated cohort (about 13 minutes of walking): at most
    30 s. The cohort is generated into a temporary folder and loaded back, its transitions
    built on the embedded building; the user is the one whose walking time is nearest
    13 minutes unless ``--user`` names one. Only ``fit`` is timed.
(b) one batched rollout of that model: 1,280 sequences, 40 steps, the surroundings
    recomputed on the embedded building at every predicted pose: at most 80 ms, judged
    on the median. The sequences are cohort windows (every user's; a fixed seed), warmed
    up on their observed history with ``warm_start`` (not timed); only ``rollout_from``
    is timed: median and p90 over ``--repeats`` repetitions after ``--warmup`` untimed
    ones, split into features, network and the rest with ``rollout_from``'s ``timer``;
    the thread CPU time is reported too (other work on the machine inflates the wall
    clock; the 1-minute load average is recorded).
    The same figure for ``FeatureSpec(surroundings='full')`` (312 features; a model of that
    spec fitted on the same user) is reported for information.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import one_thread, parser, write_result

one_thread()

FIT_TARGET_S = 30.0
ROLLOUT_TARGET_MS = 80.0
USER_MINUTES = 13.0


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--seed", type=int, default=0, help="cohort and window-sampling seed")
    ap.add_argument("--cohort", type=Path, default=None, help="an existing cohort folder")
    ap.add_argument("--user", default=None, help="the user to fit (default: ~13 min of walking)")
    ap.add_argument("--batch", type=int, default=1280, help="sequences per rollout")
    ap.add_argument("--horizon", type=int, default=40, help="predicted steps")
    ap.add_argument("--history", type=int, default=8, help="observed steps before a rollout")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--no-full", action="store_true", help="skip the 312-feature figure")
    args = ap.parse_args()

    import numpy as np
    import shapely
    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)

    from pingnav.building.default import default_building
    from pingnav.data.schema import Dataset, load_dataset, save_dataset
    from pingnav.dynamics.base import DynamicsModel, make_model
    from pingnav.dynamics.evaluate import make_windows
    from pingnav.dynamics.rollout import rollout_from, warm_start
    from pingnav.dynamics.spec import FeatureSpec, SurroundingsEncoder
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.engine.cohort import CohortConfig, generate_cohort

    plan = default_building()

    # ------------------------------------------------------------------ the cohort
    cohort_s = None
    with tempfile.TemporaryDirectory(prefix="bench_dynamics_") as tmp:
        folder = args.cohort
        if folder is None:
            t = time.perf_counter()
            generated, _ = generate_cohort(CohortConfig(seed=args.seed))
            folder = save_dataset(generated, Path(tmp) / "cohort")
            cohort_s = time.perf_counter() - t
        ds = load_dataset(folder)

    def walking_min(d: Dataset, user: str) -> float:
        total = 0.0
        for w in d.walks:
            if w.user_id == user:
                t_s = w.samples["t_s"].to_numpy(dtype=float)
                total += float(t_s[-1] - t_s[0]) if len(t_s) else 0.0
        return total / 60.0

    minutes = {u: walking_min(ds, u) for u in sorted({w.user_id for w in ds.walks})}
    user = args.user or min(minutes, key=lambda u: (abs(minutes[u] - USER_MINUTES), u))
    if user not in minutes:
        raise SystemExit(f"no user {user!r} in the cohort (users: {', '.join(minutes)})")

    # ------------------------------------------------------------------ (a) fit
    spec = FeatureSpec()
    t = time.perf_counter()
    ts = build_transitions(ds, spec, plan)
    transitions_s = time.perf_counter() - t
    mine = ts.of_users([user])
    model = make_model("lstm_reparam", spec)
    t = time.perf_counter()
    fit = model.fit(mine)
    fit_s = time.perf_counter() - t

    # ------------------------------------------------------------------ (b) rollouts
    windows = make_windows(ts, args.history, args.horizon)
    rng = np.random.default_rng(args.seed)
    pick = np.sort(rng.choice(len(windows), size=args.batch, replace=len(windows) < args.batch))

    def time_rollouts(m: DynamicsModel, s: FeatureSpec, tset: Any) -> dict[str, Any]:
        w = make_windows(tset, args.history, args.horizon).take(pick)
        enc = SurroundingsEncoder(plan, s)
        cur = warm_start(m, w.history, enc)
        for _ in range(args.warmup):
            pred = rollout_from(m, cur, w.planned, enc)
        wall, cpu, feat, net = [], [], [], []
        for _ in range(args.repeats):
            timer: dict[str, float] = {}
            c0 = time.thread_time()
            t0 = time.perf_counter()
            pred = rollout_from(m, cur, w.planned, enc, timer=timer)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            feat.append(timer["features"])
            net.append(timer["model"])
        ms = np.asarray(wall) * 1e3
        f_ms, n_ms = np.asarray(feat) * 1e3, np.asarray(net) * 1e3
        # where the predicted poses are: inside the walkable space of their floor?
        inside = np.zeros(pred.pose.shape[:2], dtype=bool)
        for level in np.unique(w.history.floor):
            sel = w.history.floor == level
            p = pred.pose[sel]
            inside[sel] = shapely.contains_xy(plan.walkable(int(level)), p[..., 0], p[..., 1])
        return {
            "features": s.n_features,
            "input_size": s.input_size,
            "median_ms": round(float(np.median(ms)), 2),
            "p90_ms": round(float(np.percentile(ms, 90)), 2),
            "min_ms": round(float(ms.min()), 2),
            "cpu_median_ms": round(float(np.median(cpu)) * 1e3, 2),
            "features_ms": round(float(np.median(f_ms)), 2),
            "network_ms": round(float(np.median(n_ms)), 2),
            "other_ms": round(float(np.median(ms - f_ms - n_ms)), 2),
            "features_share": round(float(f_ms.sum() / ms.sum()), 3),
            "network_share": round(float(n_ms.sum() / ms.sum()), 3),
            "predicted_poses_walkable_share": round(float(inside[:, 1:].mean()), 3),
        }

    obstacles = time_rollouts(model, spec, ts)
    full: dict[str, Any] | None = None
    if not args.no_full:
        spec_full = FeatureSpec(surroundings="full")
        ts_full = build_transitions(ds, spec_full, plan)
        model_full = make_model("lstm_reparam", spec_full)
        t = time.perf_counter()
        fit_full = model_full.fit(ts_full.of_users([user]))
        full = {
            "fit_s": round(time.perf_counter() - t, 2),
            "fit_loss_last": fit_full["loss_last"],
            **time_rollouts(model_full, spec_full, ts_full),
        }

    load_1min = os.getloadavg()[0]
    fit_ok = fit_s <= FIT_TARGET_S
    roll_ok = obstacles["median_ms"] <= ROLLOUT_TARGET_MS
    cfg = model.config  # type: ignore[attr-defined]
    print(
        f"one core: torch threads {torch.get_num_threads()}, OMP/MKL/OpenBLAS threads 1\n"
        f"(a) fit lstm_reparam {cfg.layers} x {cfg.hidden}, {fit['n_updates']} updates, "
        f"user {user}: {mine.n_steps} steps, {minutes[user]:.1f} min of walking, "
        f"{fit['n_chunks']} chunks: {fit_s:.2f} s (target <= {FIT_TARGET_S:g} s: "
        f"{'PASS' if fit_ok else 'FAIL'}); loss {fit['loss_first']:.4f} -> "
        f"{fit['loss_last']:.4f}\n"
        f"(b) rollout {args.batch} x {args.horizon} steps, {spec.n_features} features "
        f"recomputed: median {obstacles['median_ms']:.1f} ms, p90 {obstacles['p90_ms']:.1f} ms "
        f"(target <= {ROLLOUT_TARGET_MS:g} ms: {'PASS' if roll_ok else 'FAIL'}); "
        f"features {obstacles['features_ms']:.1f} ms ({obstacles['features_share']:.0%}), "
        f"network {obstacles['network_ms']:.1f} ms ({obstacles['network_share']:.0%}), "
        f"rest {obstacles['other_ms']:.1f} ms; thread CPU time median "
        f"{obstacles['cpu_median_ms']:.1f} ms"
    )
    if full is not None:
        print(
            f"    for information, {full['features']} features ('full'): median "
            f"{full['median_ms']:.1f} ms, p90 {full['p90_ms']:.1f} ms; features "
            f"{full['features_ms']:.1f} ms ({full['features_share']:.0%}), network "
            f"{full['network_ms']:.1f} ms ({full['network_share']:.0%})"
        )
    if load_1min > 1.5:
        print(
            f"note: 1-minute load average {load_1min:.1f} on {os.cpu_count()} CPUs: other work "
            "shares the machine, the wall-clock figures are inflated"
        )
    write_result(
        args.out,
        "dynamics",
        {
            "threads": 1,
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "load_avg_1min": round(load_1min, 2),
            "cohort_generate_s": None if cohort_s is None else round(cohort_s, 2),
            "transitions_s": round(transitions_s, 2),
            "fit": {
                "model": "lstm_reparam",
                "layers": cfg.layers,
                "hidden": cfg.hidden,
                "n_updates": fit["n_updates"],
                "user": user,
                "steps": mine.n_steps,
                "segments": len(mine.segments),
                "walking_min": round(minutes[user], 2),
                "chunks": fit["n_chunks"],
                "seconds": round(fit_s, 2),
                "loss_first": fit["loss_first"],
                "loss_last": fit["loss_last"],
                "target_s": FIT_TARGET_S,
                "meets_target": bool(fit_ok),
            },
            "rollout": {
                "batch": args.batch,
                "horizon_steps": args.horizon,
                "history_steps": args.history,
                "repeats": args.repeats,
                "warmup": args.warmup,
                **obstacles,
                "target_ms": ROLLOUT_TARGET_MS,
                "meets_target": bool(roll_ok),
            },
            "rollout_full_features": full,
            "meets_target": bool(fit_ok and roll_ok),
        },
    )


if __name__ == "__main__":
    main()
