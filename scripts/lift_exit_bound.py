"""The bound of the lift exit: can any instruction stop the deviations after a ride?

    python scripts/lift_exit_bound.py --seed 1000 --walkers 45 --out DIR

Each walker of the navigation evaluation (seed ``--seed``, the routes in turn) walks twice
under NavCog's rules with the same seeds: as they are (``navcog``), and with an oracle
(``exit_oracle``) that, at the very tick the true walker leaves the lift, gives the
heading request NavCog's rules would give (:meth:`NavCogPolicy.heading_instruction`, over
``change_heading_deg``), from the walker's *true* heading against the route's first
leg on the new floor. No policy can speak sooner: the walker ignores speech while it
rides, and the rules speak at their first estimate on the new floor (0.5 s later at
most). Prints the large deviations per walk, those at floor changes, and the paired
difference with a 95% t interval; writes ``DIR/lift_exit_bound.json``. Never run it on
the evaluation seed 0.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.building.route import Route, wrap_angle
from pingnav.experiments.attribution import attribute, count_contexts
from pingnav.experiments.navigation import (
    NavigationConfig,
    new_walk,
    trial_metrics,
    trial_route,
    walk_routes,
)
from pingnav.experiments.stats import t_half_width95


def exit_heading(route: Route, floor: int) -> float | None:
    """The heading [rad] of the route's first leg on ``floor`` after a floor change."""
    fl, pts = route.point_floors, route.points
    for k in np.nonzero(fl[1:] != fl[:-1])[0].tolist():
        if int(fl[k + 1]) == floor and k + 2 < len(pts):
            (ax, ay), (bx, by) = pts[k + 1][:2], pts[k + 2][:2]
            return math.atan2(by - ay, bx - ax)
    return None


def walk(index: int, cfg: NavigationConfig, oracle: bool) -> dict[str, Any]:
    w, rules = new_walk(index, "navcog", cfg, {}, trial_route(cfg, index))
    floor = w.pose.floor
    while (obs := w.begin()) is not None:
        said = list(rules.act(obs))
        if oracle and w.pose.floor != floor:
            h = exit_heading(w.route, w.pose.floor)
            err = math.nan if h is None else wrap_angle(w.pose.heading_rad - h)
            if abs(math.degrees(err)) > rules.config.change_heading_deg:  # as the rules ask
                said.insert(0, rules.heading_instruction(err))
        floor = w.pose.floor
        w.advance(said)
    log = w.log()
    m = trial_metrics(log, walk_routes(cfg)[0])
    ctx = count_contexts(attribute(log))
    return {"large_deviations": m["large_deviations"], "floor_change": ctx["floor_change"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--walkers", type=int, default=45)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if args.seed == 0:
        raise SystemExit("seed 0 is the evaluation's: choose a validation seed (1000 and up)")
    cfg = NavigationConfig(seed=args.seed)
    rows = {
        name: [walk(i, cfg, name == "exit_oracle") for i in range(args.walkers)]
        for name in ("navcog", "exit_oracle")
    }
    out: dict[str, Any] = {"seed": args.seed, "walkers": args.walkers}
    for name, rs in rows.items():
        out[name] = {
            "large_deviations_mean": float(np.mean([r["large_deviations"] for r in rs])),
            "floor_change_deviations": int(sum(r["floor_change"] for r in rs)),
        }
    d = np.array(
        [
            b["large_deviations"] - a["large_deviations"]
            for a, b in zip(rows["navcog"], rows["exit_oracle"], strict=True)
        ],
        dtype=float,
    )
    half = t_half_width95(d)
    out["exit_oracle_minus_navcog"] = {
        "mean": float(d.mean()),
        "ci95": [float(d.mean()) - half, float(d.mean()) + half],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "lift_exit_bound.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
