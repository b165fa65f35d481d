"""``pingnav simulate``: one guided walk on the embedded building, written to a folder.

Outputs in ``--out``: ``trajectory.parquet`` (t_s, true_x/y/heading/floor,
est_x/y/heading/floor), ``instructions.json`` (onset_s, end_s, type, direction, amount,
text), ``walk.png`` (the route, the true and estimated paths and the instruction points on
the floor plan), ``metrics.json`` (see :func:`pingnav.simulation.walk_metrics`) and
``config.json`` (the resolved configuration, seeds included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pingnav.building.default import ROUTES, default_building
from pingnav.building.model import FloorPlan
from pingnav.building.route import Route, plan_route
from pingnav.errors import PingnavError, check_field
from pingnav.experiments.contract import Progress
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic, write_with
from pingnav.simulation import WalkConfig, WalkLog, run_guided_walk


@dataclass(frozen=True)
class SimulateConfig:
    """One guided walk."""

    route: str = "route1"
    """A named route of the embedded building."""
    seed: int = 0
    """Root seed: the walker's profile, its motion, the sensors and the localizer each get
    their own stream spawned from it."""
    policy: str = "navcog"
    """The instruction policy (only NavCog's rules for now)."""
    population: str = "study"
    """Where the walker's profile is drawn from: ``study`` or ``wide``."""
    walk: WalkConfig = field(default_factory=WalkConfig)
    """How the walk is simulated."""
    map: str | None = None
    """The building, as ``pingnav route`` reads maps (None: the embedded building); a map
    without beacons gets them by :func:`pingnav.building.default.corridor_beacons`."""
    ends: tuple[str, str] | None = None
    """Route ends (start, goal) on that map, instead of the named ``route``."""

    def __post_init__(self) -> None:
        t = self.walk.max_time_s
        check_field(self.seed >= 0, "seed (--seed)", self.seed, "a non-negative integer")
        check_field(
            math.isfinite(t) and 0 < t <= 86_400, "walk.max_time_s (--max-time)", t, "in (0, 86400]"
        )
        check_field(
            self.population in ("study", "wide"), "population (--population)", self.population,
            "study or wide",
        )  # fmt: skip


def simulate_parts(plan: FloorPlan, route: Route, cfg: SimulateConfig) -> dict[str, Any]:
    """The walker, sensors and localizer of ``cfg``'s walk from one root seed (spawned in
    the order profile, walker, sensors, localizer): ``walker``, ``sensors``,
    ``localizer``, ``profile`` and ``seeds`` (what :func:`simulate_walk` records)."""
    from pingnav.mdp.state import Pose
    from pingnav.sensing.particle_filter import Localizer
    from pingnav.sensing.phone import PhoneSensors, SensorConfig
    from pingnav.walkers.profile import sample_profile
    from pingnav.walkers.walker import Walker

    root = np.random.SeedSequence(cfg.seed)
    s_profile, s_walker, s_sensors, s_loc = root.spawn(4)
    rng_profile = np.random.default_rng(s_profile)
    if cfg.population not in ("study", "wide"):
        raise PingnavError(f"unknown population {cfg.population!r} (study or wide)")
    profile = sample_profile(rng_profile, wide=cfg.population == "wide")
    x, y, floor, heading = route.pose_at(0.0)
    start = Pose(x, y, heading, floor)
    walker = Walker(plan, profile, start, np.random.default_rng(s_walker))
    sensor_cfg = SensorConfig()
    sensors = PhoneSensors(plan, sensor_cfg, np.random.default_rng(s_sensors))
    localizer = Localizer(plan, sensor_cfg, np.random.default_rng(s_loc), start=start)
    seeds = {
        "root": cfg.seed,
        "spawn": ["profile", "walker", "sensors", "localizer"],
        "entropy": root.entropy,
    }
    return {
        "walker": walker,
        "sensors": sensors,
        "localizer": localizer,
        "profile": profile,
        "seeds": seeds,
    }


def simulate_walk(
    plan: FloorPlan, route: Route, cfg: SimulateConfig
) -> tuple[WalkLog, dict[str, Any]]:
    """Build walker, sensors, localizer and policy from one root seed; run the walk."""
    from pingnav.planning.navcog import NavCogPolicy

    parts = simulate_parts(plan, route, cfg)
    if cfg.policy != "navcog":
        raise PingnavError(f"unknown policy {cfg.policy!r} (available: navcog)")
    policy = NavCogPolicy()
    log = run_guided_walk(
        plan, route, parts["walker"], policy, parts["sensors"], parts["localizer"], cfg.walk
    )
    extra = {"profile": plain(parts["profile"]), "seeds": parts["seeds"]}
    return log, extra


def run_simulate(cfg: SimulateConfig, out: Path) -> dict[str, Any]:
    """Run the guided walk of ``cfg`` and write every output into ``out``."""
    if cfg.ends is not None or cfg.map is not None:
        from pingnav.building.default import with_beacons
        from pingnav.building.io import load_map

        if cfg.ends is None:
            raise PingnavError("a map of one's own needs route ends (--from, --to)")
        plan = with_beacons(load_map(cfg.map))
        route = plan_route(plan, *cfg.ends)
    else:
        if cfg.route not in ROUTES:
            known = ", ".join(sorted(ROUTES))
            raise PingnavError(f"unknown route {cfg.route!r} (known: {known})")
        plan = default_building()
        route = plan_route(plan, *ROUTES[cfg.route])
    log, extra = simulate_walk(plan, route, cfg)
    out.mkdir(parents=True, exist_ok=True)
    traj = pd.DataFrame(
        {
            "t_s": log.t_s,
            **{f"true_{c}": log.true[:, k] for k, c in enumerate(("x", "y", "heading", "floor"))},
            **{f"est_{c}": log.est[:, k] for k, c in enumerate(("x", "y", "heading", "floor"))},
        }
    )
    for c in ("true_floor", "est_floor"):
        traj[c] = traj[c].astype(int)
    write_with(out / "trajectory.parquet", lambda p: traj.to_parquet(p, index=False))
    write_json_atomic(
        out / "instructions.json",
        [
            {
                "onset_s": round(e.onset_s, 3),
                "end_s": round(e.end_s, 3),
                "type": e.instruction.type.value,
                "direction": e.instruction.direction.value,
                "amount": e.instruction.amount,
                "floor": e.instruction.floor,
                "text": e.instruction.text(),
            }
            for e in log.events
        ],
    )
    name = f"{cfg.ends[0]} -> {cfg.ends[1]}" if cfg.ends else cfg.route
    _plot(plan, log, out / "walk.png", title=f"{name}, seed {cfg.seed}, {log.policy}")
    metrics = dict(log.metrics)
    write_json_atomic(out / "metrics.json", metrics)
    write_json_atomic(out / "config.json", {**plain(cfg), **extra})
    return metrics


def run(
    config: SimulateConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The experiment contract's ``run``: :func:`run_simulate` (one walk: ``runner`` and
    ``progress`` are not used)."""
    return run_simulate(config, Path(out_dir))


def _plot(plan: FloorPlan, log: WalkLog, path: Path, *, title: str) -> None:
    from pingnav.building.draw import draw_plan, save_figure

    levels = [
        lv
        for lv in plan.levels
        if lv in set(log.true[:, 3].astype(int).tolist()) | set(log.route.floors)
    ]
    fig = draw_plan(plan, log.route, floors=levels, show_beacons=False, title=title)
    for ax, level in zip(fig.axes, levels, strict=False):
        t_on = log.true[:, 3] == level
        e_on = log.est[:, 3] == level
        ax.plot(log.true[t_on, 0], log.true[t_on, 1], ".", ms=1.5, color="tab:blue", zorder=9)
        ax.plot(log.est[e_on, 0], log.est[e_on, 1], ".", ms=1.0, color="tab:orange", zorder=9)
        for e in log.events:
            if e.instruction.is_vibration:
                continue
            k = min(round(e.onset_s / (log.t_s[1] - log.t_s[0])), len(log.t_s) - 1)
            if int(log.true[k, 3]) == level:
                ax.plot(log.true[k, 0], log.true[k, 1], "x", color="black", ms=4, zorder=10)
    import matplotlib.pyplot as plt

    handles = [
        plt.Line2D([], [], color="tab:blue", marker=".", ls="", label="true path"),
        plt.Line2D([], [], color="tab:orange", marker=".", ls="", label="estimated path"),
        plt.Line2D([], [], color="black", marker="x", ls="", label="instruction onset"),
    ]
    fig.legend(handles=handles, loc="upper right", fontsize=8, frameon=False)
    save_figure(fig, path)
