"""The main job (``pingnav demo``, ``make demo``): PING against NavCog's rules on a new
simulated user, on the embedded building.

1. The cohort (9 simulated users of the study population walking the three study routes
   under NavCog's rules, with the localizer in the loop) is generated, or reused from the
   cache (:mod:`pingnav.cache`, keyed by its config and the code version).
2. The weighted-experts model is pretrained on it: one person-specific 1 x 50 LSTM per
   cohort user, learned from the estimated poses the app logs, and, as in the navigation
   evaluation, the person-agnostic 2 x 100 free-run LSTM of ``mpc_agnostic`` as the
   person-agnostic member (``ping_agnostic``), with the combiner's gate
   (``ping_gate``: no other member gets weight before it has beaten that one's free runs
   at 0.99 confidence); all cached the same way.
3. A new user, drawn from the wide population (reaction time, turn slow-down, veering and
   over-rotation spread twice as wide as the study's), walks ``route`` twice with the same
   walker, sensor and localizer seeds: guided by PING (NavCog's rules for the first 30 s,
   then MPC over the experts model, which is updated every 30 s of walking) and guided by
   NavCog's rules alone.
4. The adaptation curve of this user: the experts model after each of PING's online
   updates (replayed in order) predicts the user's NavCog walk, which it never learned
   from, 5, 10 and 20 s ahead from 10 s observed (end-point error on the estimated poses,
   windows every 1 s).

Outputs in ``out_dir``: ``report.html`` (self-contained: the floor plan with both
trajectories and their instruction points, the adaptation curve, the side-by-side
metrics), ``metrics.json``, ``config.json``, ``run.json`` (versions, machine, seeds),
``trajectories.png`` and ``adaptation.png``.

``metrics.json`` keys: ``user`` (the new user's profile), ``route``, ``policies[name]``
(``navcog``, ``ping``) with the navigation evaluation's per-trial metrics (``reward``,
``on_path_fraction``, ``large_deviations``, ``arrived``, ``arrival_time_s``,
``n_instructions``), ``ping_agent`` (``n_updates``, ``rejected_updates``,
``decision_ms_median``, ``n_decisions``), ``adaptation`` (``minutes`` and
``epe_m[horizon_s]``, ``ade_m[horizon_s]`` lists, one entry per update, the first before
any; ``n_windows``), ``cache`` (``cohort``, ``experts`` and, with the planner member, ``planner``:
``reused`` or ``built``) and
``seconds`` (per step and ``total``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.engine.cohort import CohortConfig
from pingnav.errors import PingnavError
from pingnav.experiments.contract import Progress
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic, write_with
from pingnav.planning.mpc import MPCConfig

UNITS = ("in_mean", "in_std", "out_mean", "out_std")
"""The experts scheme's standardization arrays, in the order of ``models["units"]``."""


class DemoError(PingnavError):
    """The demo cannot run as asked."""


@dataclass(frozen=True)
class DemoConfig:
    """Everything that decides the demo's result."""

    user_seed: int = 2018
    """Seed of the new user (the walker, its sensors and localizer, the agent)."""
    route: str = "route1"
    """The study route the new user walks (``route1``, ``route2``, ``route3``)."""
    cohort: CohortConfig = field(default_factory=CohortConfig)
    """The cohort the experts learn from."""
    expert_updates: int = 1500
    """SGD updates of each expert."""
    max_experts: int = 8
    """Experts beyond this are clusters of cohort users."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    """PING's planner."""
    max_time_s: float = 600.0
    """A walk ends unarrived after this long [s]."""
    horizons_s: tuple[float, ...] = (5.0, 10.0, 20.0)
    """Horizons of the adaptation curve [s]."""
    ping_agnostic: str = "planner"
    """PING's person-agnostic member, as
    :attr:`pingnav.experiments.navigation.NavigationConfig.ping_agnostic` (the
    evaluation's default): ``planner`` (the 2 x 100 free-run LSTM, trained on the cohort
    with ``expert_updates`` updates) or ``member`` (the experts' own 1 x 50 one)."""
    ping_gate: float = 0.99
    """The combiner's gate, as :attr:`pingnav.experiments.navigation.NavigationConfig.
    ping_gate` (0: none)."""

    def quick(self) -> DemoConfig:
        """A first look in about a minute: 3 cohort users walking routes 1 and 2, 200
        updates per expert, 64 candidates over a 10 s horizon, walks of at most 5 min."""
        return replace(
            self,
            cohort=replace(self.cohort, n_users=3, routes=("route1", "route2")),
            expert_updates=200,
            mpc=replace(self.mpc, n_candidates=64, horizon_steps=20),
            max_time_s=300.0,
        )

    def __post_init__(self) -> None:
        from pingnav.building.default import ROUTES

        if self.route not in ROUTES:
            raise DemoError(f"unknown route {self.route!r}; known: {', '.join(ROUTES)}")
        from pingnav.experiments.navigation import PING_AGNOSTIC

        if self.ping_agnostic not in PING_AGNOSTIC:
            raise DemoError(
                f"ping_agnostic must be one of {', '.join(PING_AGNOSTIC)}, not "
                f"{self.ping_agnostic!r}"
            )
        if not 0.0 <= self.ping_gate < 1.0:
            raise DemoError(f"ping_gate must be in [0, 1), not {self.ping_gate}")


def pretrained_experts(
    cfg: DemoConfig, *, fresh: bool = False, progress: Progress | None = None
) -> tuple[dict[str, Any], dict[str, bool]]:
    """The cohort (cached) and the experts pretrained on it (cached; with ``planner``, the
    2 x 100 free-run model too, in the person-agnostic member's place): the ``models``
    mapping of :func:`pingnav.experiments.navigation.guided_walk` (with the adaptation's
    ``scheme`` configuration: the gate), and which parts came from the cache."""
    from pingnav.building.default import default_building
    from pingnav.cache import cached_cohort, cached_dir
    from pingnav.dynamics.base import load_model, save_model
    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.experiments.navigation import NavigationConfig, expert_models
    from pingnav.personalization.schemes import SchemeConfig

    def tick(stage: str) -> Callable[[int, int], None] | None:
        return None if progress is None else (lambda d, n: progress(stage, d, n))

    ds, _, cohort_reused = cached_cohort(cfg.cohort, fresh=fresh, progress=tick("cohort"))
    spec = FeatureSpec()
    sc_cfg = replace(SchemeConfig(), expert_updates=cfg.expert_updates, max_experts=cfg.max_experts)

    def build(folder: Path) -> None:
        ts = build_transitions(ds, spec, default_building(), pose="est")
        models = expert_models(ts, sc_cfg, progress=tick("experts"))
        for i, m in enumerate(models["experts"]):
            save_model(m, folder / f"expert_{i}.npz")
        np.savez(folder / "units.npz", **dict(zip(UNITS, models["units"], strict=True)))
        write_json_atomic(folder / "experts.json", {"names": models["expert_names"]})

    folder, experts_reused = cached_dir(
        "experts", {"cohort": cfg.cohort, "scheme": sc_cfg}, build, fresh=fresh
    )
    try:
        names = json.loads((folder / "experts.json").read_text(encoding="utf-8"))["names"]
        experts = [load_model(folder / f"expert_{i}.npz", spec) for i in range(len(names))]
        with np.load(folder / "units.npz") as u:
            units_t = tuple(u[k] for k in UNITS)
    except (OSError, ValueError, KeyError, PingnavError) as e:
        raise DemoError(
            f"the cached experts in {folder} cannot be loaded ({e}); run again with --fresh"
        ) from None
    reused = {"cohort": cohort_reused, "experts": experts_reused}
    if cfg.ping_agnostic == "planner":
        from pingnav.experiments.navigation import TrainJob, train_job
        from pingnav.personalization.base import AGNOSTIC

        weight = NavigationConfig().rollout_weight

        def build_planner(folder: Path) -> None:
            ts = build_transitions(ds, spec, default_building(), pose="est")
            job = TrainJob("agnostic", ts, sc_cfg, 0, cfg.expert_updates, rollout_weight=weight)
            if progress is not None:
                progress("planner model", 0, 1)
            save_model(train_job(job), folder / "planner.npz")
            if progress is not None:
                progress("planner model", 1, 1)

        key = {"cohort": cfg.cohort, "updates": cfg.expert_updates, "rollout_weight": weight}
        pfolder, reused["planner"] = cached_dir("planner", key, build_planner, fresh=fresh)
        try:
            planner = load_model(pfolder / "planner.npz", spec)
        except (OSError, ValueError, KeyError, PingnavError) as e:
            raise DemoError(
                f"the cached planner model in {pfolder} cannot be loaded ({e}); run again "
                "with --fresh"
            ) from None
        experts = [planner if n == AGNOSTIC else e for n, e in zip(names, experts, strict=True)]
    models = {
        "spec": spec,
        "experts": experts,
        "expert_names": names,
        "units": units_t,
        "scheme": NavigationConfig(ping_gate=cfg.ping_gate).adapt_config(),
    }
    return models, reused


def run_demo(
    cfg: DemoConfig,
    out_dir: Path,
    *,
    fresh: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the demo (see the module docstring) and write its outputs into ``out_dir``."""
    from pingnav.building.default import default_building
    from pingnav.experiments.navigation import (
        NavigationConfig,
        guided_walk,
        trial_metrics,
        trial_profile,
    )
    from pingnav.runinfo import write_run_info

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise DemoError("the output folder is a file", file=out_dir)
    t0 = time.perf_counter()
    seconds: dict[str, float] = {}
    models, reused = pretrained_experts(cfg, fresh=fresh, progress=progress)
    seconds["models"] = round(time.perf_counter() - t0, 2)

    plan = default_building()
    nav = NavigationConfig(trials=1, seed=cfg.user_seed, mpc=cfg.mpc, max_time_s=cfg.max_time_s)
    logs: dict[str, Any] = {}
    agents: dict[str, Any] = {}
    for i, policy in enumerate(("ping", "navcog")):
        if progress is not None:
            progress("guided walks", i, 2)
        t1 = time.perf_counter()
        logs[policy], agents[policy] = guided_walk(0, policy, nav, models, cfg.route)
        seconds[f"walk_{policy}"] = round(time.perf_counter() - t1, 2)
    if progress is not None:
        progress("guided walks", 2, 2)
    t1 = time.perf_counter()
    curve = adaptation_curve(models, agents["ping"].update_batches, logs["navcog"], cfg, progress)
    seconds["adaptation_curve"] = round(time.perf_counter() - t1, 2)

    ping = agents["ping"]
    dec = [d["total"] for d in ping.decisions]
    profile = trial_profile(nav, 0)
    m: dict[str, Any] = {
        "user": profile.to_dict(),
        "route": cfg.route,
        "policies": {p: trial_metrics(logs[p], plan) for p in ("navcog", "ping")},
        "ping_agent": {
            "n_updates": len(ping.updates),
            "rejected_updates": sum(not u["accepted"] for u in ping.updates),
            "n_decisions": len(dec),
            "decision_ms_median": float(np.median(dec) * 1000.0) if dec else None,
        },
        "adaptation": curve,
        "cache": {k: "reused" if v else "built" for k, v in reused.items()},
    }
    seconds["total"] = round(time.perf_counter() - t0, 2)
    m["seconds"] = seconds
    write_outputs(m, logs, cfg, out_dir)
    write_run_info(out_dir, seeds={"user": cfg.user_seed, "cohort": cfg.cohort.seed}, config=cfg)
    return m


def run(
    config: DemoConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
    fresh: bool = False,
) -> dict[str, Any]:
    """The experiment contract's ``run``: :func:`run_demo` (``runner`` is not used: the
    two walks run in this process; ``fresh``: ignore the cache)."""
    return run_demo(config, out_dir, fresh=fresh, progress=progress)


def adaptation_curve(
    models: dict[str, Any],
    batches: list[Any],
    test_log: Any,
    cfg: DemoConfig,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The experts model's prediction error on ``test_log`` (a walk of the same user it
    never learned from) before and after each of ``batches`` (the online updates)."""
    from pingnav.building.default import default_building
    from pingnav.data.schema import Dataset, UserInfo, resample
    from pingnav.dynamics.evaluate import make_windows, window_errors
    from pingnav.dynamics.spec import SurroundingsEncoder
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.engine.cohort import walk_from_log
    from pingnav.experiments.navigation import fresh_experts

    plan = default_building()
    spec = models["spec"]
    raw = Dataset(
        name="demo-user",
        walks=[walk_from_log(test_log, "new-navcog", "new", cfg.route)],
        users={"new": UserInfo("new")},
        map_kind="embedded",
        map_spec="default",
        sample_period_s=float(test_log.t_s[1] - test_log.t_s[0]),
    )
    ts = build_transitions(resample(raw, spec.dt_s), spec, plan, pose="est")
    enc = SurroundingsEncoder(plan, spec) if spec.n_features else None
    hist = round(10.0 / spec.dt_s)
    windows = {
        h: make_windows(ts, hist, round(h / spec.dt_s), round(1.0 / spec.dt_s))
        for h in cfg.horizons_s
    }
    scheme = fresh_experts(models)
    out: dict[str, Any] = {
        "minutes": [],
        "epe_m": {str(h): [] for h in cfg.horizons_s},
        "ade_m": {str(h): [] for h in cfg.horizons_s},
        "n_windows": {str(h): len(w.truth) for h, w in windows.items()},
        "test": "the new user's NavCog walk (estimated poses), 10 s observed",
    }
    minutes = 0.0
    for k in range(len(batches) + 1):
        if k > 0:
            b = batches[k - 1]
            scheme.update(b)
            minutes += _batch_minutes(b, spec.dt_s)
        out["minutes"].append(round(minutes, 3))
        for h, w in windows.items():
            e = window_errors(scheme, w, enc)
            out["epe_m"][str(h)].append(float(np.mean(e.epe_m)))
            out["ade_m"][str(h)].append(float(np.mean(e.ade_m)))
        if progress is not None:
            progress("adaptation curve", k + 1, len(batches) + 1)
    return out


def _batch_minutes(batch: Any, dt_s: float) -> float:
    """Walking time of a batch of the online updates [min] (its target steps)."""
    return sum(len(targets) for _, targets in batch) * dt_s / 60.0


# ---------------------------------------------------------------------------- outputs
def write_outputs(m: dict[str, Any], logs: dict[str, Any], cfg: DemoConfig, out: Path) -> None:
    from pingnav.report import Figure, Section, Table, Text, write_html

    out.mkdir(parents=True, exist_ok=True)
    write_with(out / "trajectories.png", lambda p: _trajectories(logs, cfg, p))
    write_with(out / "adaptation.png", lambda p: _curve(m["adaptation"], p))
    write_json_atomic(out / "config.json", plain(cfg, nan_as_none=True))
    write_json_atomic(out / "metrics.json", plain(m, nan_as_none=True))
    pol = m["policies"]
    rows = []
    for key, label in (
        ("reward", "cumulative reward"),
        ("on_path_fraction", "time within 1.5 m of the path"),
        ("large_deviations", "large deviations (leaving the 1.5 m band for 1 s or more)"),
        ("arrived", "arrived"),
        ("arrival_time_s", "arrival time [s]"),
        ("n_instructions", "instructions (spoken and vibration)"),
    ):
        a, b = pol["navcog"][key], pol["ping"][key]
        diff = (
            None if a is None or b is None or isinstance(a, bool) else round(float(b) - float(a), 3)
        )
        rows.append([label, a, b, diff])
    ad = m["adaptation"]
    curve_rows = []
    for h in ad["epe_m"]:
        e = ad["epe_m"][h]
        change = None if not e or e[0] == 0 else f"{100.0 * (e[-1] - e[0]) / e[0]:+.1f}%"
        curve_rows.append([f"{float(h):g} s", e[0], e[-1], change, ad["n_windows"][h]])
    u = m["user"]
    pa = m["ping_agent"]
    sections = [
        Section(
            "The walk",
            [
                Text(
                    f"A new simulated user walks **{m['route']}** of the embedded building "
                    "twice, with the same walker, sensor and localizer seeds: guided by "
                    "**PING** (NavCog's rules for the first 30 s, then model-predictive "
                    "control over the weighted-experts model pretrained on the cohort, "
                    "updated every 30 s) and by **NavCog's rules** alone.\n\n"
                    f"PING made {pa['n_updates']} online updates "
                    f"({pa['rejected_updates']} rejected) and {pa['n_decisions']} planner "
                    "decisions (median "
                    + (
                        "-"
                        if pa["decision_ms_median"] is None
                        else f"{pa['decision_ms_median']:.0f} ms"
                    )
                    + ")."
                ),
                Figure(
                    out / "trajectories.png",
                    "True trajectories of the same walker under NavCog's rules and under "
                    "PING, with the points where instructions started, on the floors the "
                    "route visits.",
                    "floor plan with two trajectories and instruction points",
                ),
                Table(["metric", "NavCog", "PING", "PING - NavCog"], rows, "Side by side"),
            ],
        ),
        Section(
            "Adaptation to this user",
            [
                Figure(
                    out / "adaptation.png",
                    "Prediction error of the experts model on this user's NavCog walk "
                    "(never learned from) after each online update during the PING walk.",
                    "adaptation curve",
                ),
                Table(
                    ["horizon", "EPE before [m]", "EPE after [m]", "change", "windows"],
                    curve_rows,
                    "End-point error before any update and after the last",
                ),
            ],
        ),
        Section(
            "The user",
            [
                Table(
                    ["parameter", "value"],
                    [[k, v] for k, v in u.items() if not isinstance(v, (dict, list))],
                    "Profile of the new user (drawn from the wide population)",
                )
            ],
        ),
    ]
    from pingnav.runinfo import run_info

    info = run_info(seeds={"user": cfg.user_seed, "cohort": cfg.cohort.seed})
    meta = {
        "pingnav": info["pingnav_version"],
        "commit": info["git_commit"],
        "cache": ", ".join(f"{k} {v}" for k, v in m["cache"].items()),
        "took": f"{m['seconds']['total']:.0f} s",
    }
    write_html(
        out / "report.html",
        "pingnav demo: PING and NavCog's rules on a new user",
        sections,
        subtitle=f"embedded building, {m['route']}, user seed {cfg.user_seed}",
        meta=meta,
    )


def _trajectories(logs: dict[str, Any], cfg: DemoConfig, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.draw import draw_plan
    from pingnav.building.route import plan_route

    plan = default_building()
    route = plan_route(plan, *ROUTES[cfg.route])
    floors = sorted({int(f) for f in route.floors})
    fig = draw_plan(
        plan, route, floors=floors, show_beacons=False, show_nodes=False, title=cfg.route
    )
    axes = fig.axes[: len(floors)]
    colors = {"navcog": "#333333", "ping": "#1f77b4"}
    labels = {"navcog": "NavCog's rules", "ping": "PING"}
    for ax, level in zip(axes, floors, strict=False):
        for p, log in logs.items():
            tr = log.true
            on = tr[:, 3] == level
            xs = np.where(on, tr[:, 0], np.nan)
            ys = np.where(on, tr[:, 1], np.nan)
            ax.plot(xs, ys, color=colors[p], lw=1.3, label=labels[p], zorder=6)
            for e in log.events:
                if e.instruction.is_vibration:
                    continue
                i = min(int(np.searchsorted(log.t_s, e.onset_s)), len(tr) - 1)
                if on[i]:
                    ax.plot(tr[i, 0], tr[i, 1], "o", ms=3.5, mfc="none", color=colors[p], zorder=7)
        ax.legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _curve(ad: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for h, e in ad["epe_m"].items():
        ax.plot(ad["minutes"], e, marker="o", ms=3, label=f"{float(h):g} s ahead")
    ax.set_xlabel("minutes of this user's data (PING walk)")
    ax.set_ylabel("end-point error [m]")
    ax.set_title("Experts model adapting to the new user")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if ad["minutes"] and not math.isclose(ad["minutes"][-1], 0.0):
        ax.set_xlim(left=0)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
