"""MPC decision speed on one core: the weighted experts (8 experts + the new-user model),
128 candidate instruction sequences, horizon L = 40 (20 s), obstacle features recomputed.

Target (the MPC issue), on one core (``torch.set_num_threads(1)``; OMP/MKL/OpenBLAS threads
pinned to 1 before numpy and torch load): one decision (:meth:`MPCPlanner.decide`) with
``MPCConfig()`` defaults: median at most 100 ms, and at most 1.3 x the bare batched model
rollout (:func:`rollout_from`) of the same candidates measured in the same run.

Set-up: a simulated cohort (``--users`` users, routes 1 and 3) on the embedded building;
an ``experts`` scheme pretrained on it with ``--expert-updates`` SGD updates per expert
(8 experts, one per user or cluster: their quality does not matter for speed, their size
does: 1 x 50 LSTMs, obstacle features, input 54). The decisions are made along a real
guided walk (NavCog's, route 2, the particle-filter localizer): every 0.5 s from 30 s on,
off floor changes, the model is warmed up on the last 20 estimates and the instructions
given at them (``warm_start``, timed apart: the agent pays it too), the reward is the
route's :class:`RouteReward` from the walker's next waypoint, NavCog's instruction of the
moment is the default and the speaker's remaining utterance the busy steps, the
planner's time-shifted plan carried from decision to decision (as in the agent). Right
after each decision, the same 128 candidates are rolled out bare from the same cursor
(the "rollout" figure). ``--warmup`` decisions are made untimed first.

Reported: decision median and p90 (wall clock and thread CPU time), the bare rollout's
median, their ratio (judged; also the median of the per-decision ratios, less noisy), the
decision's split into candidates (with the cursor's repetition), rollout (features,
network, the rest) and reward; the same for one 1 x 50 LSTM (an expert alone) for
reference. ``--profile`` then repeats the experts' decisions under
cProfile and prints where their time goes (not in the figures).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

from _common import one_thread, parser, write_result

one_thread()

DECISION_TARGET_MS = 100.0
RATIO_TARGET = 1.3
DT = 0.5
HISTORY_STEPS = 20


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--seed", type=int, default=0, help="cohort, walk and planner seed")
    ap.add_argument("--users", type=int, default=8, help="simulated users (one expert each)")
    ap.add_argument("--expert-updates", type=int, default=50, help="SGD updates per expert")
    ap.add_argument("--decisions", type=int, default=30, help="timed decisions")
    ap.add_argument("--warmup", type=int, default=5, help="untimed decisions first")
    ap.add_argument(
        "--profile", action="store_true", help="then cProfile the experts' decisions (printed)"
    )
    args = ap.parse_args()

    import numpy as np
    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)

    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route
    from pingnav.dynamics.base import DynamicsModel, repeat_state
    from pingnav.dynamics.rollout import Cursor, History, rollout_from, warm_start
    from pingnav.dynamics.spec import FeatureSpec, SurroundingsEncoder
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.engine.cohort import CohortConfig, generate_cohort
    from pingnav.experiments.simulate import SimulateConfig, simulate_walk
    from pingnav.mdp.reward import RouteReward
    from pingnav.mdp.vocabulary import (
        FLOOR_CHANGE_INDEX,
        PLANNER_VOCABULARY,
        encode_vocabulary,
        nearest_index,
    )
    from pingnav.personalization.schemes import Experts, SchemeConfig, make_scheme
    from pingnav.planning.mpc import MPCConfig, MPCPlanner
    from pingnav.simulation import WalkConfig

    plan = default_building()
    spec = FeatureSpec()

    # ------------------------------------------------------------------ the experts
    t = time.perf_counter()
    ds, _ = generate_cohort(
        CohortConfig(seed=args.seed, n_users=args.users, routes=("route1", "route3"))
    )
    ts = build_transitions(ds, spec, plan)
    cohort_s = time.perf_counter() - t
    t = time.perf_counter()
    scheme = make_scheme(
        "experts",
        spec,
        SchemeConfig(expert_updates=args.expert_updates, max_experts=8, seed=args.seed),
    )
    scheme.pretrain(ts)
    pretrain_s = time.perf_counter() - t
    assert isinstance(scheme, Experts)
    n_experts = len(scheme.expert_models)
    single = scheme.expert_models[0]  # a 1 x 50 LSTM alone, for reference

    # ------------------------------------------------------------------ a real walk
    route = plan_route(plan, *ROUTES["route2"])
    walk_cfg = SimulateConfig(route="route2", seed=args.seed + 1, walk=WalkConfig())
    log, _ = simulate_walk(plan, route, walk_cfg)
    every = round(DT / float(log.t_s[1] - log.t_s[0]))
    est = log.est[::every]  # the estimates every 0.5 s (the agent's ticks)
    t_tick = log.t_s[::every]
    n_ticks = len(est)
    acts = np.zeros(n_ticks, dtype=np.int64)  # the instruction given at each tick
    busy = np.zeros(n_ticks, dtype=np.int64)  # steps of speech still to play at it
    for e in log.events:
        if e.instruction.is_vibration:
            continue
        k = min(math.floor(e.onset_s / DT + 1e-9), n_ticks - 1)
        if acts[k] == 0:
            acts[k] = nearest_index(e.instruction)
        for j in range(k + 1, n_ticks):
            if t_tick[j] >= e.end_s:
                break
            busy[j] = max(busy[j], math.ceil((e.end_s - t_tick[j]) / DT - 1e-9))
    rr = RouteReward(route, plan)
    next_wp = np.zeros(n_ticks, dtype=np.int64)
    k_wp = 0
    for j in range(n_ticks):
        _, k_wp = rr.step(est[j, 0], est[j, 1], est[j, 2], int(est[j, 3]), k_wp)
        next_wp[j] = k_wp
    ticks = [
        j
        for j in range(HISTORY_STEPS, n_ticks)
        if t_tick[j] >= 30.0
        and (est[j - HISTORY_STEPS : j + 1, 3] == est[j, 3]).all()
        and next_wp[j] < rr.n_waypoints
        and route.waypoints[int(next_wp[j])].floor == est[j, 3]
    ]
    need = args.warmup + args.decisions
    if len(ticks) < need:
        raise SystemExit(f"the walk has {len(ticks)} usable ticks, {need} needed")
    ticks = ticks[:need]

    vocab = encode_vocabulary()
    dur = np.array([math.ceil(i.duration_s() / DT) for i in PLANNER_VOCABULARY])
    random_actions = np.array(
        [i for i in range(1, len(PLANNER_VOCABULARY)) if i != FLOOR_CHANGE_INDEX]
    )
    enc = SurroundingsEncoder(plan, spec)
    config = MPCConfig()

    def history(j: int) -> History:
        p = est[j - HISTORY_STEPS : j + 1, :3][None]
        a = vocab[acts[j - HISTORY_STEPS : j]][None]
        return History(p, a, np.array([p[0, 0, 2]]), np.array([int(est[j, 3])]), None)

    def run(model: DynamicsModel, *, profile: bool = False) -> dict[str, Any]:
        wp = {"k": 0}

        def reward_fn(x: Any, y: Any, h: Any, f: Any) -> Any:
            return rr.rollout_rewards(x, y, h, f, np.full(len(x), wp["k"], dtype=np.int64))[0]

        planner = MPCPlanner(
            model,
            vocab,
            dur,
            reward_fn,
            enc,
            config,
            np.random.default_rng(args.seed),
            random_actions=random_actions,
        )
        seen: list[Any] = []
        make_candidates = planner.candidates

        def recording(busy_steps: int, default: Any) -> Any:
            seqs = make_candidates(busy_steps, default)
            seen.append(seqs)
            return seqs

        planner.candidates = recording  # type: ignore[method-assign]
        rows: list[dict[str, float]] = []
        actions: list[int] = []
        prof = None
        if profile:
            import cProfile

            prof = cProfile.Profile()
        for i, j in enumerate(ticks):
            wp["k"] = int(next_wp[j])
            t0 = time.perf_counter()
            cur = warm_start(model, history(j), enc)
            warm = time.perf_counter() - t0
            default = np.array([acts[j]])
            if prof is not None and i >= args.warmup:
                prof.enable()
            c0 = time.thread_time()
            t0 = time.perf_counter()
            d = planner.decide(cur, busy_steps=int(busy[j]), default=default)
            wall = time.perf_counter() - t0
            cpu = time.thread_time() - c0
            if prof is not None:
                prof.disable()
            seqs = seen.pop()
            c = len(seqs)
            rep = Cursor(
                repeat_state(cur.state, c),
                np.repeat(cur.last_step, c, axis=0),
                np.repeat(cur.pose, c, axis=0),
                np.repeat(cur.beta, c, axis=0),
                np.repeat(cur.floor, c, axis=0),
                np.repeat(cur.features, c, axis=0),
            )
            planned = vocab[seqs]
            timer: dict[str, float] = {}
            c0 = time.thread_time()
            t0 = time.perf_counter()
            rollout_from(model, rep, planned, enc, timer=timer)
            bare = time.perf_counter() - t0
            bare_cpu = time.thread_time() - c0
            if i < args.warmup:
                continue
            actions.append(d.action)
            s = d.seconds
            rows.append(
                {
                    "wall": wall,
                    "cpu": cpu,
                    "total": s["total"],
                    "candidates": s["candidates"],
                    "rollout": s["rollout"],
                    "features": s["rollout_features"],
                    "network": s["rollout_model"],
                    "reward": s["reward"],
                    "warm_start": warm,
                    "bare": bare,
                    "bare_cpu": bare_cpu,
                    "bare_features": timer["features"],
                    "bare_network": timer["model"],
                }
            )
        if prof is not None:
            import io
            import pstats

            out = io.StringIO()
            st = pstats.Stats(prof, stream=out).strip_dirs()
            st.sort_stats("tottime").print_stats(25)
            st.sort_stats("cumulative").print_stats(30)
            print(out.getvalue())

        def col(name: str) -> np.ndarray:
            return np.array([r[name] for r in rows]) * 1e3

        wall_ms, bare_ms = col("wall"), col("bare")
        total = col("total").sum()
        med = float(np.median(wall_ms))
        bare_med = float(np.median(bare_ms))
        ratio = med / bare_med
        return {
            "decisions": len(rows),
            "decision_median_ms": round(med, 2),
            "decision_p90_ms": round(float(np.percentile(wall_ms, 90)), 2),
            "decision_min_ms": round(float(wall_ms.min()), 2),
            "decision_cpu_median_ms": round(float(np.median(col("cpu"))), 2),
            "rollout_bare_median_ms": round(bare_med, 2),
            "rollout_bare_p90_ms": round(float(np.percentile(bare_ms, 90)), 2),
            "rollout_bare_cpu_median_ms": round(float(np.median(col("bare_cpu"))), 2),
            "rollout_bare_features_ms": round(float(np.median(col("bare_features"))), 2),
            "rollout_bare_network_ms": round(float(np.median(col("bare_network"))), 2),
            "ratio_decision_to_rollout": round(ratio, 3),
            "ratio_paired_median": round(float(np.median(wall_ms / bare_ms)), 3),
            "split_median_ms": {
                k: round(float(np.median(col(k))), 3)
                for k in ("candidates", "rollout", "features", "network", "reward")
            },
            "share": {
                "candidates": round(float(col("candidates").sum() / total), 3),
                "rollout": round(float(col("rollout").sum() / total), 3),
                "rollout_features": round(float(col("features").sum() / total), 3),
                "rollout_network": round(float(col("network").sum() / total), 3),
                "rollout_rest": round(
                    float((col("rollout") - col("features") - col("network")).sum() / total), 3
                ),
                "reward": round(float(col("reward").sum() / total), 3),
            },
            "warm_start_median_ms": round(float(np.median(col("warm_start"))), 2),
            "network_step_median_ms": round(
                float(np.median(col("network"))) / config.horizon_steps, 3
            ),
            "actions_spoken": int(sum(a > 0 for a in actions)),
        }

    experts = run(scheme)
    lstm = run(single)
    if args.profile:  # a separate pass: the profiler's overhead stays out of the figures
        run(scheme, profile=True)

    load_1min = os.getloadavg()[0]
    time_ok = experts["decision_median_ms"] <= DECISION_TARGET_MS
    ratio_ok = experts["ratio_decision_to_rollout"] <= RATIO_TARGET

    def line(name: str, r: dict[str, Any]) -> str:
        sh = r["share"]
        return (
            f"{name}: decision median {r['decision_median_ms']:.1f} ms, p90 "
            f"{r['decision_p90_ms']:.1f} ms (thread CPU {r['decision_cpu_median_ms']:.1f} ms); "
            f"bare rollout of the same candidates median {r['rollout_bare_median_ms']:.1f} ms "
            f"(features {r['rollout_bare_features_ms']:.1f}, network "
            f"{r['rollout_bare_network_ms']:.1f}); ratio {r['ratio_decision_to_rollout']:.2f} "
            f"(paired per decision: median {r['ratio_paired_median']:.2f})\n"
            f"    decision time: candidates {sh['candidates']:.1%}, rollout {sh['rollout']:.1%} "
            f"(features {sh['rollout_features']:.1%}, network {sh['rollout_network']:.1%}, "
            f"rest {sh['rollout_rest']:.1%}), reward {sh['reward']:.1%}; warm-up on 20 "
            f"estimates {r['warm_start_median_ms']:.1f} ms (not in the decision)"
        )

    print(
        f"one core: torch threads {torch.get_num_threads()}, OMP/MKL/OpenBLAS threads 1; "
        f"{config.n_candidates} candidates x {config.horizon_steps} steps, "
        f"{spec.n_features} features recomputed, {args.decisions} decisions along "
        f"route 2 after {args.warmup} untimed\n"
        + line(f"experts ({n_experts} + new-user model)", experts)
        + "\n"
        + f"    target: median <= {DECISION_TARGET_MS:g} ms: {'PASS' if time_ok else 'FAIL'}; "
        f"<= {RATIO_TARGET:g} x the bare rollout: {'PASS' if ratio_ok else 'FAIL'}\n"
        + line("one LSTM 1 x 50 (reference)", lstm)
    )
    if load_1min > 1.5:
        print(
            f"note: 1-minute load average {load_1min:.1f} on {os.cpu_count()} CPUs: other work "
            "shares the machine, the wall-clock figures are inflated"
        )
    write_result(
        args.out,
        "mpc",
        {
            "threads": 1,
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "load_avg_1min": round(load_1min, 2),
            "cohort_s": round(cohort_s, 2),
            "pretrain_s": round(pretrain_s, 2),
            "users": args.users,
            "expert_updates": args.expert_updates,
            "n_experts": n_experts,
            "n_candidates": config.n_candidates,
            "horizon_steps": config.horizon_steps,
            "features": spec.n_features,
            "history_steps": HISTORY_STEPS,
            "warmup": args.warmup,
            "experts": {
                **experts,
                "target_ms": DECISION_TARGET_MS,
                "target_ratio": RATIO_TARGET,
                "meets_time_target": bool(time_ok),
                "meets_ratio_target": bool(ratio_ok),
            },
            "single_lstm": lstm,
            "meets_target": bool(time_ok and ratio_ok),
        },
    )


if __name__ == "__main__":
    main()
