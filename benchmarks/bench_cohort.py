"""Generating the simulated cohort (9 users, 45 guided walks) on one core.

Target (issue 4): at most 2 minutes on this machine. numpy on one thread.
"""

from __future__ import annotations

import time

from _common import one_thread, parser, write_result

one_thread()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from pingnav.engine.cohort import CohortConfig, generate_cohort

    t = time.perf_counter()
    _, metrics = generate_cohort(CohortConfig(seed=args.seed))
    wall = time.perf_counter() - t
    write_result(
        args.out,
        "cohort",
        {
            "threads": 1,
            "wall_s": round(wall, 2),
            "target_wall_s": 120.0,
            "meets_target": bool(wall <= 120.0),
            **metrics,
        },
    )


if __name__ == "__main__":
    main()
