"""The simulated cohort: a dataset like the paper's study (9 users, three routes each).

Users are drawn from the study population (one guide-dog user among nine), each walks
the embedded building's routes (three, then routes 1 and 2 again) guided by NavCog's rules with the
phone's sensors and the particle-filter localizer in the loop. Walks are recorded at the
loop's 0.1 s and stored resampled to the paper's 0.5 s.

Seeding: one root ``SeedSequence(seed)``; user ``u`` gets child ``u`` (its profile from
the first grandchild, each walk from the later ones), so adding users or repeats never
changes the walks already there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pingnav.building.default import ROUTES, default_building
from pingnav.building.route import plan_route
from pingnav.data.schema import Dataset, UserInfo, Walk, instructions_frame, resample, samples_frame
from pingnav.engine.walk import GuidedWalk, WalkConfig, WalkLog
from pingnav.mdp.state import Pose
from pingnav.planning.exploring import ExploreConfig, ExploringPolicy
from pingnav.planning.navcog import NavCogPolicy
from pingnav.sensing.particle_filter import Localizer
from pingnav.sensing.phone import PhoneSensors, SensorConfig
from pingnav.walkers.profile import sample_profile
from pingnav.walkers.walker import Walker, shared_rasters


@dataclass(frozen=True)
class CohortConfig:
    """What cohort to simulate."""

    seed: int = 0
    """Root seed of the whole cohort."""
    n_users: int = 9
    """Number of simulated users (the paper: 9)."""
    guide_dog_users: int = 1
    """How many of them walk with a guide dog (the paper: 1)."""
    routes: tuple[str, ...] = ("route1", "route2", "route3", "route1", "route2")
    """Routes each user walks, in order: the three study routes, then routes 1 and 2
    again: about 2.5 h and 18,600 samples at 0.5 s for 9 users (the paper had about 2 h
    and 15,000); the paper's protocol adapts on routes 1-2 and tests on route 3."""
    repeats: int = 1
    """Each user walks the sequence of ``routes`` this many times."""
    sample_period_s: float = 0.5
    """Stored sample period [s] (the paper's 0.5 s)."""
    walk: WalkConfig = field(default_factory=lambda: WalkConfig(max_time_s=600.0))
    """How each guided walk is simulated."""
    explore: ExploreConfig | None = None
    """None: the walks are guided by NavCog's rules (the paper's cohort); else by the
    exploring guide (:class:`~pingnav.planning.exploring.ExploringPolicy`) with these
    bounds, for counterfactual data (each walk's guide draws from its own stream)."""


def generate_cohort(
    cfg: CohortConfig, progress: Callable[[int, int], None] | None = None
) -> tuple[Dataset, dict[str, Any]]:
    """Simulate the cohort; returns the dataset and summary metrics."""
    plan = default_building()
    rasters = shared_rasters(plan)
    routes = {name: plan_route(plan, *ROUTES[name]) for name in dict.fromkeys(cfg.routes)}
    root = np.random.SeedSequence(cfg.seed)
    user_seqs = root.spawn(cfg.n_users)
    dog_users = set(range(cfg.n_users - cfg.guide_dog_users, cfg.n_users))
    sensor_cfg = SensorConfig()
    walks: list[Walk] = []
    users: dict[str, UserInfo] = {}
    errors: list[float] = []
    arrived = 0
    total = cfg.n_users * cfg.repeats * len(cfg.routes)
    done = 0
    for u, useq in enumerate(user_seqs):
        uid = f"P{u + 1}"
        s_profile, *s_walks = useq.spawn(1 + cfg.repeats * len(cfg.routes))
        aid = "guide_dog" if u in dog_users else "cane"
        profile = sample_profile(np.random.default_rng(s_profile), aid=aid)
        users[uid] = UserInfo(uid, profile.to_dict(), {"mobility_aid": aid})
        k = 0
        for _rep in range(cfg.repeats):
            for name in cfg.routes:
                route = routes[name]
                sw, ss, sl, sg = s_walks[k].spawn(4)  # the first three as spawn(3) gives
                k += 1
                x, y, floor, heading = route.pose_at(0.0)
                start = Pose(x, y, heading, floor)
                walker = Walker(plan, profile, start, np.random.default_rng(sw), rasters=rasters)
                sensors = PhoneSensors(plan, sensor_cfg, np.random.default_rng(ss))
                loc = Localizer(plan, sensor_cfg, np.random.default_rng(sl), start=start)
                guide: Any = NavCogPolicy()
                if cfg.explore is not None:
                    guide = ExploringPolicy(cfg.explore, np.random.default_rng(sg))
                log = GuidedWalk(plan, route, walker, sensors, loc, guide, cfg.walk).run()
                wid = f"{uid}-w{k}-{name}"
                walks.append(walk_from_log(log, wid, uid, name))
                errors.append(float(log.metrics["localization_error_mean_m"]))
                arrived += bool(log.arrived)
                done += 1
                if progress is not None:
                    progress(done, total)
    raw = Dataset(
        name="cohort",
        walks=walks,
        users=users,
        map_kind="embedded",
        map_spec="default",
        sample_period_s=cfg.walk.dt_s,
        provenance={
            "format": "simulated-cohort",
            "seed": cfg.seed,
            "policy": "navcog" if cfg.explore is None else "exploring",
            "routes": {n: list(ROUTES[n]) for n in dict.fromkeys(cfg.routes)},
            "walk_order": list(cfg.routes),
        },
        assumptions=[
            "simulated users (pingnav.walkers) guided by NavCog's rules, localizer in the loop"
            if cfg.explore is None
            else "simulated users guided by NavCog's rules with words re-timed, dropped and "
            "added at random (pingnav.planning.exploring), localizer in the loop",
            "true poses are the simulator's; estimated poses the particle filter's",
        ],
    )
    ds = resample(raw, cfg.sample_period_s)
    metrics = {
        "n_users": len(users),
        "n_walks": len(ds.walks),
        "duration_s": round(ds.duration_s, 1),
        "n_samples": ds.n_samples,
        "localization_error_mean_m": round(float(np.mean(errors)), 4),
        "arrival_rate": round(arrived / max(total, 1), 4),
        "sample_period_s": cfg.sample_period_s,
    }
    return ds, metrics


def walk_from_log(log: WalkLog, wid: str, uid: str, route_id: str) -> Walk:
    """A dataset :class:`~pingnav.data.schema.Walk` of a guided walk's log."""
    samples = samples_frame(log.t_s, log.true, log.est, wid)
    events = [(e.onset_s, e.end_s, e.instruction) for e in log.events]
    return Walk(wid, uid, route_id, samples, instructions_frame(events, wid))
