"""PING decisions of many walkers at once: milliseconds per walker-decision, batched
against one walker after the other, on one core.

Set-up: the experts of a simulated cohort (``--users`` users, ``--updates`` SGD updates
each: their quality does not matter for speed, their size does: 8 experts + the new-user
model, 1 x 50 LSTMs, obstacle features, input 54) and ``--walkers`` PING agents
(``MPCConfig()`` defaults: 128 candidates x 40 steps) guiding wide-population walkers
(seed ``--seed``, the embedded building's routes in turn). The walks run in lockstep
through NavCog's first 30 s and ``--lead`` s more; then a copy of every walk is taken
and both sets walk ``--ticks`` ticks (0.1 s each): the originals in lockstep with their
model calls served together (:func:`pingnav.planning.batch.execute`), the copies in
lockstep too but every model call served on its own (what each agent deciding alone
computes). The copies decide from the very same states.

Reported per mode: the seconds spent deciding on ticks where some agent planned, the
decisions made (agents that rolled out candidates), ms per walker-decision (the target
of the engine issue: at most 10 ms batched), also in process CPU time (the figure to
trust on a shared machine: it leaves out the time other processes had the core), the
serving rounds, and the model rows stepped per decision (distinct candidate prefixes
over the horizon, against 128 x 40).
``--member-tolerance T`` leaves out the weighted-experts members of negligible weight
(``MPCConfig.member_tolerance``); decisions where no candidate speaks at the first step
are silence without rollouts (``MPCConfig.skip_silent_now``, the default; ``--no-skip``
rolls every decision out). Both sets decide with these shortcuts, and unless
``--no-skip`` with T = 0, a third copy of every walk decides exactly (every member, every
decision rolled out, batched) from the same states; reported beside its time: how many
decisions are the same as the exact ones (the same tick and instruction, in order: a walk
whose decision differed then walks elsewhere), the decisions skipped and the members
stepped.
``--profile`` prints where the batched decisions' time goes (cProfile; not in the
figures). One PyTorch / BLAS thread.
"""

from __future__ import annotations

import cProfile
import pstats
import time
from typing import Any

from _common import one_thread, parser, write_result

one_thread()

TARGET_MS = 10.0


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--seed", type=int, default=1000, help="root seed of the walkers")
    ap.add_argument("--walkers", type=int, default=100, help="PING walkers deciding together")
    ap.add_argument("--users", type=int, default=9, help="cohort users (experts)")
    ap.add_argument("--updates", type=int, default=50, help="SGD updates per expert")
    ap.add_argument("--lead", type=float, default=4.0, help="seconds walked past the 30 s")
    ap.add_argument("--ticks", type=int, default=60, help="ticks timed (0.1 s each)")
    ap.add_argument("--profile", action="store_true", help="cProfile the batched ticks")
    ap.add_argument(
        "--member-tolerance",
        type=float,
        default=0.0,
        help="leave out members of negligible weight (MPCConfig.member_tolerance)",
    )
    ap.add_argument(
        "--no-skip",
        action="store_true",
        help="roll out every decision (MPCConfig.skip_silent_now=False)",
    )
    args = ap.parse_args()

    import dataclasses

    import numpy as np

    from pingnav.engine.batch import run_lockstep
    from pingnav.experiments.navigation import (
        NavigationConfig,
        new_walk,
        train_models,
        trial_route,
    )
    from pingnav.experiments.runner import LocalRunner, limit_threads
    from pingnav.planning.batch import execute, prepare
    from pingnav.planning.mpc import MPCConfig

    limit_threads(1)
    cfg = NavigationConfig(
        trials=args.walkers,
        seed=args.seed,
        policies=("ping",),
        cohort_users=args.users,
        model_updates=args.updates,
        workers=1,
        mpc=MPCConfig(member_tolerance=args.member_tolerance, skip_silent_now=not args.no_skip),
    )
    t0 = time.perf_counter()
    models = train_models(cfg, runner=LocalRunner(1))
    t_models = time.perf_counter() - t0
    built = [new_walk(i, "ping", cfg, models, trial_route(cfg, i)) for i in range(args.walkers)]
    walks = [w for w, _ in built]
    lead_ticks = round((30.0 + args.lead) / 0.1)
    run_lockstep(walks, execute, max_ticks=lead_ticks)
    copies = [w.copy() for w in walks]

    def agents(ws: list[Any]) -> list[Any]:
        return [w.policy for w in ws]

    lead_decisions = [len(a.decisions) for a in agents(walks)]
    modes: list[tuple[str, list[Any], Any]] = [("batched", walks, execute), ("alone", copies, None)]
    shortcut = args.member_tolerance > 0 or not args.no_skip
    if shortcut:
        exact = [w.copy() for w in walks]
        for w in exact:  # the same walk, every member stepped, every decision rolled out
            a = w.policy
            a.config = dataclasses.replace(
                a.config,
                mpc=dataclasses.replace(a.config.mpc, member_tolerance=0.0, skip_silent_now=False),
            )
            a._planner.config = a.config.mpc
        # each copy deep-copied its own frozen experts; share one set, as the originals
        # share theirs, so that the exact walkers' steps are served together too
        shared = exact[0].policy.model.expert_models
        for w in exact[1:]:
            w.policy.model.expert_models = shared
        modes.append(("exact", exact, execute))
    if args.member_tolerance > 0:  # the members each walker keeps, from where the timing starts
        kept = [prepare(a.model, member_tolerance=args.member_tolerance) for a in agents(walks)]
        n_members = [
            int(h.stack.active.sum()) if h.stack.active is not None else h.stack.m + h.stack.own
            for h in kept
            if h.stack is not None
        ]

    result: dict[str, Any] = {
        "config": {k: v for k, v in vars(args).items() if k != "out"},
        "torch_threads": 1,
        "models_s": round(t_models, 1),
        "target_ms_per_walker_decision": TARGET_MS,
    }

    def alone(reqs: list[Any]) -> list[Any]:  # every request served on its own
        return [execute([r])[0] for r in reqs]

    for mode, ws, ex0 in modes:
        ex = alone if ex0 is None else ex0
        before = [len(a.decisions) for a in agents(ws)]
        timer: dict[str, float] = {}
        prof = cProfile.Profile() if args.profile and mode == "batched" else None
        if prof is not None:
            prof.enable()
        run_lockstep(ws, ex, timer=timer, max_ticks=args.ticks)
        if prof is not None:
            prof.disable()
        made = [a.decisions[b:] for a, b in zip(agents(ws), before, strict=True)]
        n_dec = sum(len(d) for d in made)
        rows = [d["rows"] for ds in made for d in ds if not d.get("skipped")]
        entry = {
            "planning_s": round(timer["planning_s"], 3),
            "decisions": n_dec,
            "skipped": sum(bool(d.get("skipped")) for ds in made for d in ds),
            "ms_per_walker_decision": round(1000 * timer["planning_s"] / max(n_dec, 1), 2),
            "cpu_ms_per_walker_decision": round(1000 * timer["planning_cpu_s"] / max(n_dec, 1), 2),
            "rounds": int(timer["rounds"]),
            "rows_per_decision": round(float(np.mean(rows)), 1) if rows else None,
            "rows_full": 128 * 40,
            "walk_s": round(timer["walk_s"], 3),
        }
        result[mode] = entry
        print(mode, entry, flush=True)
        if prof is not None:
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
    same = all(
        [d["action"] for d in a.decisions] == [d["action"] for d in b.decisions]
        for a, b in zip(agents(walks), agents(copies), strict=True)
    )
    result["same_actions_batched_and_alone"] = same
    if shortcut:
        ex_agents = agents(modes[2][1])
        pairs = 0
        equal = 0
        for a, b, n0 in zip(agents(walks), ex_agents, lead_decisions, strict=True):
            for da, db in zip(a.decisions[n0:], b.decisions[n0:], strict=False):
                pairs += 1
                if (da["t_s"], da["action"]) != (db["t_s"], db["action"]):
                    break
                equal += 1
        result["member_tolerance"] = args.member_tolerance
        result["skip_silent_now"] = not args.no_skip
        result["decisions_same_as_exact"] = f"{equal}/{pairs}"
        result["speedup_vs_exact"] = round(
            result["exact"]["ms_per_walker_decision"]
            / max(result["batched"]["ms_per_walker_decision"], 1e-9),
            2,
        )
    if args.member_tolerance > 0:
        result["members_stepped_mean"] = round(float(np.mean(n_members)), 2)
        result["members_total"] = kept[0].stack.m + kept[0].stack.own if kept[0].stack else None
    b, a = result["batched"], result["alone"]
    result["speedup"] = round(
        a["ms_per_walker_decision"] / max(b["ms_per_walker_decision"], 1e-9), 2
    )
    write_result(args.out, "bench_decision", result)


if __name__ == "__main__":
    main()
