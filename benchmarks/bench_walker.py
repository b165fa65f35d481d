"""Simulated walker speed on the embedded building, on one core.

Target: at most 30 microseconds per ``Walker.step`` on average at dt = 0.1 s. A
population of walkers (a fixed seed; the wide population, so that wall contacts,
recoveries and waits are frequent) walks from random corridor nodes for ``--seconds``
each while hearing a random instruction every 1-8 s (turns, forward, approaching,
information, elevator messages, vibrations). Walker construction (the shared rasters are
built once, before timing) and the instruction drawing are timed apart from the steps.
"""

from __future__ import annotations

import math
import time

from _common import one_thread, parser, write_result

one_thread()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--walkers", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated per walker")
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import numpy as np

    from pingnav.building.default import default_building
    from pingnav.mdp.actions import Direction, Instruction, InstructionType
    from pingnav.mdp.state import Pose
    from pingnav.walkers import Walker, sample_population, shared_rasters

    plan = default_building()
    t = time.perf_counter()
    rasters = shared_rasters(plan)
    for r in rasters.values():
        _ = r.clearance_m
    raster_s = time.perf_counter() - t

    rng = np.random.default_rng(args.seed)
    profiles = sample_population(rng, args.walkers, wide=True)
    nodes = list(plan.nodes.values())
    types = list(InstructionType)
    turn_types = (InstructionType.TURN, InstructionType.DIAGONAL_TURN, InstructionType.SLIGHT_TURN)
    n_steps = round(args.seconds / args.dt)

    step_s = 0.0
    build_s = 0.0
    steps = 0
    n_events = 0
    for p in profiles:
        node = nodes[int(rng.integers(len(nodes)))]
        start = Pose(node.x, node.y, float(rng.uniform(-math.pi, math.pi)), node.floor)
        # the instructions are drawn before the timed loop
        schedule: dict[int, Instruction] = {}
        k = int(rng.integers(5, 40))
        while k < n_steps:
            kind = types[int(rng.integers(len(types)))]
            side = (Direction.LEFT, Direction.RIGHT)[int(rng.integers(2))]
            if kind in turn_types:
                ins = Instruction(kind, side, float(rng.choice([30.0, 45.0, 90.0, 180.0])))
            elif kind is InstructionType.INFORMATION and rng.random() < 0.3:
                ins = Instruction(kind, floor=int(rng.choice(plan.levels)))
            else:
                ins = Instruction(kind, Direction.AHEAD, float(rng.uniform(2.0, 20.0)))
            schedule[k] = ins
            k += int(rng.integers(10, 80))
        t = time.perf_counter()
        w = Walker(plan, p, start, np.random.default_rng(rng.integers(2**32)), rasters=rasters)
        build_s += time.perf_counter() - t
        step = w.step
        dt = args.dt
        get = schedule.get
        t = time.perf_counter()
        for i in range(n_steps):
            step(dt, get(i))
        step_s += time.perf_counter() - t
        steps += n_steps
        n_events += len(w.events)

    us_per_step = step_s / steps * 1e6
    write_result(
        args.out,
        "walker",
        {
            "walkers": args.walkers,
            "dt_s": args.dt,
            "simulated_s_per_walker": args.seconds,
            "steps": steps,
            "events": n_events,
            "threads": 1,
            "raster_build_s": round(raster_s, 3),
            "walker_construction_us": round(build_s / args.walkers * 1e6, 1),
            "us_per_step": round(us_per_step, 2),
            "simulated_s_per_wall_s": round(steps * args.dt / step_s, 1),
            "target_us_per_step": 30.0,
            "meets_target": bool(us_per_step <= 30.0),
        },
    )


if __name__ == "__main__":
    main()
