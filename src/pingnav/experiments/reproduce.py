"""The paper's reproduction in one call: every experiment, then one report against the paper.

:func:`run_reproduce` runs the stages below, each into its own folder ``OUT/<stage>/`` by
calling the existing experiment function (nothing is reimplemented here), then builds the
report from the stages' ``metrics.json`` files only (:func:`build_report`).

Stages (:data:`STAGES`, in order):

``cohort``
    The simulated cohort (:func:`pingnav.cache.cached_cohort`, generated once and cached
    under ``$PINGNAV_CACHE``; every cohort stage shares it). Writes ``metrics.json`` (the
    cohort's summary: users, samples, hours, localization error) and ``config.json``.
``formative``, ``formative_weallwalk``
    :func:`pingnav.experiments.formative.run_formative` on the cohort and on WeAllWalk's
    long-cane (WC) users (as ``pingnav analyze`` on an imported WeAllWalk folder).
``prediction_cohort``, ``prediction_weallwalk``, ``prediction_ethucy``
    :func:`pingnav.experiments.prediction.run_prediction` (as ``pingnav benchmark
    prediction``): leave one user out on the cohort and on WeAllWalk (WC and NA), the
    standard leave-one-scene-out protocol on ETH/UCY.
``adaptation_cohort``, ``adaptation_weallwalk``
    :func:`pingnav.experiments.adaptation.run_adaptation` (as ``pingnav experiment
    adaptation``; WeAllWalk: its WC users).
``navigation``
    :func:`pingnav.experiments.navigation.run_navigation` (its models learn from the same
    cohort, which it takes from the cache).

Settings (:func:`stage_configs`; ``docs/reproduce.md`` gives the budget): the full run uses
each experiment's own defaults except that the adaptation stages test
:data:`FULL_ADAPTATION_TEST_USERS` users (every user still serves as an earlier user and
expert) and the navigation stage runs :data:`FULL_NAVIGATION_TRIALS` walkers instead of
100, which keeps the full run within 45 minutes on two cores. The quick run (CI, about
5 minutes) uses a cohort of :data:`QUICK_COHORT_USERS` users, each experiment's
``.quick()`` settings (the adaptation keeps the 20 s horizon of the paper's figure) and a
small navigation run.

Resuming: a stage is done when ``OUT/<stage>/metrics.json`` exists and
``OUT/<stage>/stage.json`` records the stage's config hash
(:func:`pingnav.cache.cache_key` of the stage name and its resolved config, which includes
the code version: an edit of pingnav's source reruns every stage). A done stage is skipped
(reported through ``progress(f"{stage} (reused)", 1, 1)`` and ``log``); any other stage
folder is removed and the stage rerun from scratch. ``stage.json`` is written last and
atomically, so an interrupted stage never looks done. A stage whose shared data is absent
(WeAllWalk, ETH/UCY) is skipped: its ``stage.json`` records ``"skipped": reason`` and the
report says so; it is tried again on the next run.

Outputs in ``OUT``:

``OUT/<stage>/``
    The experiment's own outputs (``metrics.json``, figures, ``report.md``,
    ``config.json``) and ``stage.json``: ``{"stage", "key", "config", "code_version",
    "seconds", "finished_utc"}`` and ``"skipped"`` (the reason) for a skipped stage.
``metrics.json``
    ``{"stages": {name: {"status", "seconds", "reused", "metrics_path", "skipped"}},
    "figures": {fig_id: [{"quantity", "unit", "paper", "measured", "gap", "stage",
    "note"}]}, "quick": bool, "seconds": total}``.

    - ``status``: ``ran`` (in this call), ``reused`` (done before), ``skipped`` (data
      absent; ``skipped`` holds the reason, else null) or ``not_run`` (not selected and
      not done before); ``seconds``: the stage's own run time [s] (for a reused stage the
      time it took when it ran); ``reused``: ``status == "reused"``; ``metrics_path``:
      the stage's ``metrics.json`` relative to ``OUT`` (null unless done).
    - ``figures``: one list per figure of the paper (:data:`FIGURES`: ``dynamicseval``,
      ``allaexy``, ``allaexysupp``, ``mpcres``, ``turnssupp``, ``varturnssmallsupp``,
      ``TLTRallstats``, ``distturns``); each row: ``quantity`` (what, on which data),
      ``unit`` (``m``, ``deg``, ``s``, ``min``, ``h``, ``m/s``, ``change`` for a relative
      change or a difference of shares, ``fraction`` for a share or ratio (both as
      fractions, shown as percentages, their gap in percentage points), ``p``, ``F``,
      ``count``, ``reward``), ``paper`` (:data:`PAPER`, or a published
      reference that the stage's metrics.json carries; null where the paper gives no
      number), ``measured`` (null where the stage did not run or could not measure it),
      ``gap`` (``measured - paper`` in the unit, null unless both are numbers), ``stage``
      (where ``measured`` comes from) and ``note``.
    - ``quick``: the run's mode; ``seconds``: wall time of this call [s].
``report.html``, ``report.md``
    One section per figure of the paper: the table of paper / measured / gap and the
    stages' PNG figures; a first section lists the stages.
``run.json``
    :func:`pingnav.runinfo.write_run_info` (versions, git commit, machine, seeds, config).
``config.json``
    ``{"reproduce": ReproduceConfig, "stages": {name: resolved stage config}}``.
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pingnav.errors import PingnavError
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic

__all__ = [
    "FIGURES",
    "FULL_ADAPTATION_TEST_USERS",
    "FULL_NAVIGATION_TRIALS",
    "PAPER",
    "QUICK_ADAPTATION_TEST_USERS",
    "QUICK_COHORT_USERS",
    "QUICK_NAVIGATION",
    "STAGES",
    "ReproduceConfig",
    "ReproduceError",
    "build_report",
    "run_reproduce",
    "stage_configs",
]

STAGES: tuple[str, ...] = (
    "cohort",
    "formative",
    "formative_weallwalk",
    "prediction_cohort",
    "prediction_weallwalk",
    "prediction_ethucy",
    "adaptation_cohort",
    "adaptation_weallwalk",
    "navigation",
)
"""Every stage, in the order they run."""

QUICK_COHORT_USERS = 4
"""Users of the quick run's cohort (the last one a guide-dog user, as in the study)."""
QUICK_ADAPTATION_TEST_USERS = 2
"""Test users of each adaptation stage in the quick run."""
FULL_ADAPTATION_TEST_USERS = 4
"""Test users (leave-one-out folds) of each adaptation stage in the full run, of 9: the
experiment's default (every user) would take about 31 of the 45 minutes."""
FULL_NAVIGATION_TRIALS = 24
"""Walkers of the navigation stage in the full run. The evaluation's default, 100, took
48 minutes on this machine (2 cores, about 27 s per walker and MPC policy), so the full
reproduction runs 24; ``pingnav experiment navigation`` runs all 100."""
QUICK_NAVIGATION = {
    "trials": 2,
    "model_updates": 50,
    "n_candidates": 32,
    "horizon_steps": 20,
    "max_time_s": 240.0,
}
"""The quick run's navigation settings (the other fields are NavigationConfig's)."""

# The paper's numbers (../shared/paper/ping-corl2018.tex, line numbers of that file).
PAPER: dict[str, float] = {
    # Sec. 4 "Dataset" (tex line 279): 9 blind participants, localization error 1.8 m.
    "n_users": 9,
    "localization_error_m": 1.8,
    # Sec. 4 "Data Processing" (tex line 281): ~15K samples at 0.5 s, over two hours.
    "n_samples": 15000,
    "hours": 2.0,
    # Fig. dynamicseval, appendix "Additional Model Evaluation" (tex line 417): the 20 s
    # end-point error drops from 10.5 m (LSTM on s_dot^H) to 9.1 m (LSTM on s_hat^H),
    # the 13% improvement.
    "epe20_lstm_velocity_m": 10.5,
    "epe20_lstm_reparam_m": 9.1,
    "epe20_reparam_change": (9.1 - 10.5) / 10.5,
    # Fig. allaexy, Sec. 5.2 (tex line 313): reduction of the 20 s EPE over the whole
    # adaptation set: FineTune-MH 2.23 m (19.7%), FineTune 1.92 m (17.1%), Experts
    # 1.81 m (16.8%).
    "adapt20_reduction_m_finetune_mh": -2.23,
    "adapt20_reduction_finetune_mh": -0.197,
    "adapt20_reduction_m_finetune": -1.92,
    "adapt20_reduction_finetune": -0.171,
    "adapt20_reduction_m_experts": -1.81,
    "adapt20_reduction_experts": -0.168,
    # tex line 328: the experts reach FineTune-MH's performance "in half the time or less".
    "experts_vs_finetune_mh_time_ratio": 0.5,
    # tex line 330: the experts model converges "in under 2 minutes".
    "experts_converge_min": 2.0,
    # tex line 361: Experts beat the baselines on turn events (p < .001) and over all
    # events up to minute 3 (p < .01).
    "experts_turns_p": 0.001,
    "experts_all_to_3min_p": 0.01,
    # Fig. mpcres, Sec. 5.3 (tex line 378): 100 trials; 49% fewer large deviations
    # (over 1.5 m) with PING than with the non-adaptive baseline.
    "nav_trials": 100,
    "nav_large_deviation_change": -0.49,
    # Fig. varturnssmallsupp, appendix (tex line 532): speed after onset, large turns
    # F(8,130) = 5.7, p < .001; small turns F(8,106) = 2.63, p = .011; speed change
    # p < .001 for both.
    "speed_large_F": 5.7,
    "speed_large_p": 0.001,
    "speed_small_F": 2.63,
    "speed_small_p": 0.011,
    "speed_change_large_p": 0.001,
    "speed_change_small_p": 0.001,
    # tex line 534: angular speed, large turns p = .576 (not significant), small p = .003.
    "angular_large_p": 0.576,
    "angular_small_p": 0.003,
    # Fig. TLTRallstats (tex line 536): reaction to the heading feedback 0.91 s, SD 0.71.
    "feedback_reaction_s": 0.91,
    "feedback_reaction_sd_s": 0.71,
    # tex line 575: reaction time F(8,236) = 2.15, p = .032, mean 1.37 s, SD 1.08; whole
    # turn 3.54 s, SD 1.17, p = .006.
    "reaction_F": 2.15,
    "reaction_p": 0.032,
    "reaction_s": 1.37,
    "reaction_sd_s": 1.08,
    "whole_turn_s": 3.54,
    "whole_turn_sd_s": 1.17,
    "whole_turn_p": 0.006,
}
"""The paper's numbers the report compares with; each key's comment gives its tex line.
Bounds (``p < .001``, ``under 2 minutes``) are stored as the bound."""

FIGURES: dict[str, str] = {
    "dynamicseval": "Fig. dynamicseval: improvement due to the reparameterization",
    "allaexy": "Fig. allaexy: adaptation to new users, 20 s prediction",
    "allaexysupp": "Fig. allaexysupp: adaptation to new users, 5 and 10 s prediction",
    "mpcres": "Fig. mpcres: navigation success with PING",
    "turnssupp": "Fig. turnssupp: individual differences in responding to turns",
    "varturnssmallsupp": "Fig. varturnssmallsupp: impact of instructions on speed",
    "TLTRallstats": "Fig. TLTRallstats: timing of turn sub-events",
    "distturns": "Fig. distturns: distance travelled during turns",
}
"""The paper's figures the report has a section for, by the figure's label."""

_TITLE = "PING (CoRL 2018) reproduced"


class ReproduceError(PingnavError):
    """The reproduction cannot run as asked."""


class StageSkipped(Exception):
    """A stage's data is absent; the message says what is missing and where."""


@dataclass(frozen=True)
class ReproduceConfig:
    """What to reproduce and how (every stage's settings follow from these)."""

    quick: bool
    """Small settings that finish in about 5 minutes (CI); else the full reproduction."""
    seed: int = 0
    """Root seed of the cohort and of every experiment."""
    workers: int = 2
    """Worker processes of every experiment (part of each stage's hash: results can
    differ in the last digits between one process and several)."""
    shared_data: Path = Path("..", "shared", "data")
    """The shared data folder (``ethucy/``, ``weallwalk/``)."""
    threads: int = 1
    """PyTorch threads of the calling process while the stages run (restored after); the
    experiments' worker processes use one each. With more than one, training in this
    process (the navigation models) slows many-fold whenever another process competes for
    the cores (measured: a PING trial 250 s with 2 threads against 3.4 s with 1)."""

    def __post_init__(self) -> None:
        if self.workers < 1 or self.threads < 1:
            raise ReproduceError("workers and threads must be at least 1")
        object.__setattr__(self, "shared_data", Path(self.shared_data))


# ---------------------------------------------------------------------------- stages
@dataclass(frozen=True)
class _Stage:
    name: str
    config: dict[str, Any]
    run: Callable[[_Context, Path, str], None]
    """``run(context, folder, stage_name)``: the experiment into ``folder``."""


def _cohort_config(cfg: ReproduceConfig) -> Any:
    from pingnav.engine.cohort import CohortConfig

    if cfg.quick:
        return CohortConfig(seed=cfg.seed, n_users=QUICK_COHORT_USERS, guide_dog_users=1)
    return CohortConfig(seed=cfg.seed)


def _stages(cfg: ReproduceConfig) -> dict[str, _Stage]:
    from pingnav.experiments.adaptation import AdaptationConfig
    from pingnav.experiments.navigation import NavigationConfig
    from pingnav.experiments.prediction import PredictionConfig
    from pingnav.planning.mpc import MPCConfig

    cohort = _cohort_config(cfg)
    cohort_data = {"source": "cohort", "cohort": cohort}

    def shared(name: str, groups: Sequence[str] = ()) -> dict[str, Any]:
        d: dict[str, Any] = {"source": name, "shared_data": str(cfg.shared_data.resolve())}
        if groups:
            d["groups"] = list(groups)
        return d

    formative = {"pose": "auto", "window_s": 6.0, "alpha": 0.05}

    def prediction(base: PredictionConfig) -> PredictionConfig:
        p = replace(base, seed=cfg.seed, workers=cfg.workers)
        return p.quick() if cfg.quick else p

    adapt = AdaptationConfig(seed=cfg.seed, workers=cfg.workers)
    if cfg.quick:
        # quick() drops the 20 s horizon (the paper's figure is at 20 s); two test users
        # make one round of two workers
        adapt = replace(
            adapt.quick(), horizons_s=(5.0, 10.0, 20.0), max_users=QUICK_ADAPTATION_TEST_USERS
        )
    else:
        adapt = replace(adapt, max_users=FULL_ADAPTATION_TEST_USERS)

    nav = NavigationConfig(
        seed=cfg.seed, workers=cfg.workers, cohort_seed=cfg.seed, cohort_users=cohort.n_users
    )
    if not cfg.quick:
        nav = replace(nav, trials=FULL_NAVIGATION_TRIALS)
    if cfg.quick:
        q = QUICK_NAVIGATION
        nav = replace(
            nav,
            trials=int(q["trials"]),
            model_updates=int(q["model_updates"]),
            mpc=MPCConfig(
                n_candidates=int(q["n_candidates"]), horizon_steps=int(q["horizon_steps"])
            ),
            max_time_s=float(q["max_time_s"]),
        )

    # torch threads of this process: part of the hash of the stages that train here
    threads = {"threads": cfg.threads}
    ww_wc = shared("weallwalk", ("WC",))
    ww_all = shared("weallwalk", ("WC", "NA"))
    specs = [
        _Stage("cohort", {"data": cohort_data}, _run_cohort),
        _Stage("formative", {"data": cohort_data, **formative}, _run_formative),
        _Stage("formative_weallwalk", {"data": ww_wc, **formative}, _run_formative),
        _Stage(
            "prediction_cohort",
            {"data": cohort_data, "experiment": prediction(PredictionConfig()), **threads},
            _run_prediction,
        ),
        _Stage(
            "prediction_weallwalk",
            {"data": ww_all, "experiment": prediction(PredictionConfig()), **threads},
            _run_prediction,
        ),
        _Stage(
            "prediction_ethucy",
            {
                "data": shared("ethucy"),
                "experiment": prediction(PredictionConfig.standard()),
                **threads,
            },
            _run_prediction,
        ),
        _Stage(
            "adaptation_cohort",
            {"data": cohort_data, "experiment": adapt, **threads},
            _run_adaptation,
        ),
        _Stage(
            "adaptation_weallwalk", {"data": ww_wc, "experiment": adapt, **threads}, _run_adaptation
        ),
        _Stage(
            "navigation",
            {
                "data": {"source": "cohort (generated by the experiment)"},
                "experiment": nav,
                **threads,
            },
            _run_navigation,
        ),
    ]
    assert tuple(s.name for s in specs) == STAGES
    return {s.name: s for s in specs}


def stage_configs(cfg: ReproduceConfig) -> dict[str, dict[str, Any]]:
    """Every stage's resolved config (JSON-ready), as hashed and saved in stage.json."""
    return {n: plain(s.config, nan_as_none=True) for n, s in _stages(cfg).items()}


@dataclass
class _Context:
    """Data shared by the stages of one call, loaded on first use."""

    cfg: ReproduceConfig
    plan: dict[str, _Stage]
    progress: Callable[[str, int, int], None] | None
    log: Callable[[str], None]
    runner: FoldRunner | None = None
    """Runs the folds of every stage (None: each experiment's local runner)."""
    _cohort: tuple[Any, Path, bool] | None = None
    _shared: dict[tuple[str, tuple[str, ...]], tuple[Any, dict[str, Any]]] = field(
        default_factory=dict
    )

    def stage_config(self, stage: str) -> dict[str, Any]:
        return self.plan[stage].config

    def tick(self, stage: str) -> Callable[[int, int], None] | None:
        p = self.progress
        if p is None:
            return None

        def go(done: int, total: int) -> None:
            p(stage, done, total)

        return go

    def sub_tick(self, stage: str) -> Callable[[str, int, int], None] | None:
        p = self.progress
        if p is None:
            return None

        def go(sub: str, done: int, total: int) -> None:
            p(f"{stage}/{sub}", done, total)

        return go

    def cohort(self) -> tuple[Any, Any, dict[str, Any]]:
        """(dataset, its floor plan, a description) of the shared simulated cohort."""
        from pingnav.building.default import default_building
        from pingnav.cache import cached_cohort

        ccfg = _cohort_config(self.cfg)
        if self._cohort is None:
            ds, folder, reused = cached_cohort(ccfg, progress=self.tick("cohort"))
            self.log(f"cohort: {'loaded from' if reused else 'generated into'} {folder}")
            self._cohort = (ds, folder, reused)
        info = {
            "source": f"generated cohort, seed {ccfg.seed}, {ccfg.n_users} users",
            "cache_folder": str(self._cohort[1]),
        }
        return self._cohort[0], default_building(), info

    def shared_dataset(self, data: dict[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
        """(dataset, None, description) of ``ethucy`` / ``weallwalk`` from the shared
        data; raises :class:`StageSkipped` when it is absent."""
        from pingnav.experiments.datasets import DatasetNotFound, open_dataset

        name = data["source"]
        groups = tuple(data.get("groups", ()))
        key = (name, groups)
        if key not in self._shared:
            root = self.cfg.shared_data / name
            marker = root / "xml" if name == "weallwalk" else root
            if not marker.is_dir():
                raise StageSkipped(f"the {name} data is absent ({marker} is not a folder)")
            kw = {"weallwalk_groups": groups} if groups else {}
            try:
                ds, _plan, info = open_dataset(name, self.cfg.shared_data, seed=self.cfg.seed, **kw)
            except DatasetNotFound as e:
                raise StageSkipped(str(e)) from None
            self._shared[key] = (ds, info)
        ds, info = self._shared[key]
        return ds, None, info

    def dataset(self, data: dict[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
        return self.cohort() if data["source"] == "cohort" else self.shared_dataset(data)


def _run_cohort(ctx: _Context, out: Path, stage: str) -> None:
    _ds, _plan, info = ctx.cohort()
    folder = Path(info["cache_folder"])
    summary = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    summary["hours"] = round(float(summary.get("duration_s", 0.0)) / 3600.0, 3)
    m = {"cohort": summary, "config": plain(_cohort_config(ctx.cfg)), **info}
    write_json_atomic(out / "config.json", plain(_cohort_config(ctx.cfg)))
    write_json_atomic(out / "metrics.json", m)


def _run_formative(ctx: _Context, out: Path, stage: str) -> None:
    from pingnav.experiments.formative import run_formative

    c = ctx.stage_config(stage)
    ds, _plan, _info = ctx.dataset(c["data"])
    if ctx.progress:
        ctx.progress(stage, 0, 1)
    run_formative(ds, out, pose=c["pose"], window_s=c["window_s"], alpha=c["alpha"])
    if ctx.progress:
        ctx.progress(stage, 1, 1)


def _run_prediction(ctx: _Context, out: Path, stage: str) -> None:
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.experiments.prediction import run_prediction, spec_for

    c = ctx.stage_config(stage)
    ds, plan, info = ctx.dataset(c["data"])
    pcfg = c["experiment"]
    ts = build_transitions(ds, spec_for(pcfg, plan is not None), plan)
    run_prediction(
        ts, plan, pcfg, out, runner=ctx.runner, progress=ctx.tick(stage), dataset_info=info
    )


def _run_adaptation(ctx: _Context, out: Path, stage: str) -> None:
    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.experiments.adaptation import run_adaptation

    c = ctx.stage_config(stage)
    ds, plan, info = ctx.dataset(c["data"])
    spec = FeatureSpec(surroundings="obstacles" if plan is not None else "none")
    ts = build_transitions(ds, spec, plan)
    run_adaptation(
        ts,
        plan,
        c["experiment"],
        out,
        runner=ctx.runner,
        progress=ctx.sub_tick(stage),
        dataset_info=info,
    )


def _run_navigation(ctx: _Context, out: Path, stage: str) -> None:
    from pingnav.experiments.navigation import run_navigation

    c = ctx.stage_config(stage)
    run_navigation(c["experiment"], out, runner=ctx.runner, progress=ctx.sub_tick(stage))


# ---------------------------------------------------------------------------- running
def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        v = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return v if isinstance(v, dict) else None


def _stage_state(out: Path, name: str, key: str) -> tuple[str, dict[str, Any] | None]:
    """``done``, ``skipped`` (with the same key) or ``absent``, and the stage.json."""
    folder = out / name
    info = _read_json(folder / "stage.json")
    if info is None or info.get("key") != key:
        return "absent", None
    if info.get("skipped"):
        return "skipped", info
    if (folder / "metrics.json").is_file():
        return "done", info
    return "absent", None


@contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _run_stages(
    ctx: _Context, out: Path, wanted: list[str], resolved: dict[str, dict[str, Any]]
) -> dict[str, str]:
    """Run the wanted stages in order; returns what happened to each (ran, reused,
    skipped)."""
    from pingnav.cache import cache_key, code_version

    plan, progress, say = ctx.plan, ctx.progress, ctx.log
    status: dict[str, str] = {}
    for name in STAGES:
        if name not in wanted:
            continue
        stage = plan[name]
        key = cache_key(name, stage.config)
        state, _info = _stage_state(out, name, key)
        if state == "done":
            status[name] = "reused"
            say(f"{name}: done before (config {key}), reused")
            if progress is not None:
                progress(f"{name} (reused)", 1, 1)
            continue
        folder = out / name
        if folder.exists():
            say(f"{name}: removing the unfinished or outdated {folder}")
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        say(f"{name}: running")
        s0 = time.perf_counter()
        record: dict[str, Any] = {
            "stage": name,
            "key": key,
            "config": resolved[name],
            "code_version": code_version(),
        }
        try:
            stage.run(ctx, folder, name)
        except StageSkipped as e:
            record["skipped"] = str(e)
            status[name] = "skipped"
            say(f"{name}: skipped: {e}")
            if progress is not None:
                progress(f"{name} (skipped)", 1, 1)
        else:
            status[name] = "ran"
            if not (folder / "metrics.json").is_file():
                raise ReproduceError(f"stage {name} wrote no metrics.json", file=folder)
        record["seconds"] = round(time.perf_counter() - s0, 2)
        record["finished_utc"] = datetime.now(UTC).isoformat(timespec="seconds")
        write_json_atomic(folder / "stage.json", record)
        if status[name] == "ran":
            say(f"{name}: finished in {record['seconds']:.1f} s")
    return status


def run_reproduce(
    cfg: ReproduceConfig,
    out_dir: str | Path,
    *,
    progress: Callable[[str, int, int], None] | None = None,
    stages: Iterable[str] | None = None,
    log: Callable[[str], None] | None = None,
    runner: FoldRunner | None = None,
) -> dict[str, Any]:
    """Run the stages (all, or those named in ``stages``), skipping those already done,
    then write the report; returns the top-level metrics (see the module docstring).
    ``runner`` runs every stage's folds and trials (default: each experiment's
    :class:`~pingnav.experiments.runner.LocalRunner` of ``cfg.workers`` processes).

    ``progress(stage, done, total)``: per stage (and ``stage/part``) progress, compatible
    with the CLI's ``_StageBars``; ``log(msg)``: one line per event (a stage reused,
    skipped, finished). A KeyboardInterrupt or error inside a stage propagates; the
    stage is left without ``stage.json`` and reruns next time.
    """
    from pingnav.runinfo import write_run_info

    t0 = time.perf_counter()
    out = Path(out_dir)
    say = log or (lambda _msg: None)
    plan = _stages(cfg)
    wanted = list(STAGES) if stages is None else list(dict.fromkeys(stages))
    unknown = [s for s in wanted if s not in plan]
    if unknown:
        raise ReproduceError(f"unknown stage(s) {', '.join(unknown)}; known: {', '.join(STAGES)}")
    out.mkdir(parents=True, exist_ok=True)
    resolved = stage_configs(cfg)
    write_json_atomic(out / "config.json", {"reproduce": plain(cfg), "stages": resolved})
    seeds = {"root": cfg.seed, "cohort": cfg.seed}
    write_run_info(out, seeds=seeds, config={"reproduce": cfg, "stages": resolved})

    ctx = _Context(cfg, plan, progress, say, runner)
    with _torch_threads(cfg.threads):
        status = _run_stages(ctx, out, wanted, resolved)
    m = build_report(cfg, out, status=status, seconds=time.perf_counter() - t0)
    say(f"report: {out / 'report.html'}")
    return m


# ---------------------------------------------------------------------------- report
def _row(
    quantity: str,
    unit: str,
    paper: float | None,
    measured: float | None,
    stage: str,
    note: str = "",
) -> dict[str, Any]:
    def num(v: Any) -> float | None:
        if v is None or isinstance(v, bool):
            return None if v is None else float(v)
        x = float(v)
        return x if math.isfinite(x) else None

    p, m = num(paper), num(measured)
    return {
        "quantity": quantity,
        "unit": unit,
        "paper": p,
        "measured": m,
        "gap": None if p is None or m is None else m - p,
        "stage": stage,
        "note": note,
    }


def _get(d: Any, *keys: Any) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


_DATA = {"cohort": "simulated cohort", "weallwalk": "WeAllWalk", "ethucy": "ETH/UCY"}


def _rows_dataset(ms: dict[str, Any]) -> list[dict[str, Any]]:
    c = _get(ms.get("cohort"), "cohort")
    if c is None:
        return []
    return [
        _row("participants (cohort users)", "count", PAPER["n_users"], c.get("n_users"), "cohort"),
        _row(
            "samples at 0.5 s",
            "count",
            PAPER["n_samples"],
            c.get("n_samples"),
            "cohort",
            "paper: ~15K",
        ),
        _row("hours of walking", "h", PAPER["hours"], c.get("hours"), "cohort", "paper: over 2 h"),
        _row(
            "localization error",
            "m",
            PAPER["localization_error_m"],
            c.get("localization_error_mean_m"),
            "cohort",
            "cohort: particle filter vs the simulator's true pose",
        ),
    ]


def _rows_dynamicseval(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for data in ("cohort", "weallwalk"):
        st = f"prediction_{data}"
        m = ms.get(st)
        if m is None:
            continue
        res = m.get("results", {})
        key = _get(m, "findings", "horizon_s") or "20"
        d = _DATA[data]

        def epe(
            model: str,
            metric: str = "epe_m",
            subset: str = "all",
            res: Any = res,
            key: str = key,
        ) -> Any:
            return _get(res, model, key, subset, metric)

        rows += [
            _row(
                f"{d}: EPE {key} s, LSTM-s_hat (lstm_reparam)",
                "m",
                PAPER["epe20_lstm_reparam_m"] if key == "20" else None,
                epe("lstm_reparam"),
                st,
            ),
            _row(
                f"{d}: EPE {key} s, LSTM-s_dot (lstm_velocity)",
                "m",
                PAPER["epe20_lstm_velocity_m"] if key == "20" else None,
                epe("lstm_velocity"),
                st,
            ),
            _row(
                f"{d}: EPE change, LSTM-s_hat vs LSTM-s_dot at {key} s",
                "change",
                PAPER["epe20_reparam_change"] if key == "20" else None,
                _get(m, "findings", "reparam_vs_velocity", "change"),
                st,
                "paper: 10.5 -> 9.1 m, the 13% improvement",
            ),
            _row(
                f"{d}: end-point heading error {key} s, LSTM-s_hat",
                "deg",
                None,
                epe("lstm_reparam", "heading_err_deg"),
                st,
                "paper: better orientation prediction, no number",
            ),
            _row(
                f"{d}: end-point heading error {key} s, LSTM-s_dot",
                "deg",
                None,
                epe("lstm_velocity", "heading_err_deg"),
                st,
            ),
            _row(
                f"{d}: EPE {key} s, turn events, LSTM-s_hat",
                "m",
                None,
                epe("lstm_reparam", subset="turns"),
                st,
            ),
            _row(
                f"{d}: EPE {key} s, turn events, LSTM-s_dot",
                "m",
                None,
                epe("lstm_velocity", subset="turns"),
                st,
            ),
        ]
        for base in ("constant_velocity", "kalman", "linear"):
            rows.append(_row(f"{d}: EPE {key} s, {base}", "m", None, epe(base), st))
    m = ms.get("prediction_ethucy")
    if m is not None:
        st = "prediction_ethucy"
        pub = m.get("published", {})
        for scene, r in (_get(pub, "measured_constant_velocity") or {}).items():
            ref = r.get("published") or [None, None]
            rows.append(
                _row(
                    f"ETH/UCY {scene}: constant velocity ADE",
                    "m",
                    ref[0],
                    r.get("ade_m"),
                    st,
                    "published: Schoeller et al. 2020 (not the PING paper)",
                )
            )
            rows.append(
                _row(
                    f"ETH/UCY {scene}: constant velocity FDE",
                    "m",
                    ref[1],
                    r.get("fde_m"),
                    st,
                    "published: Schoeller et al. 2020 (not the PING paper)",
                )
            )
        f = _get(m, "findings", "reparam_vs_velocity")
        if f:
            rows.append(
                _row(
                    f"ETH/UCY: FDE change, LSTM-s_hat vs LSTM-s_dot at "
                    f"{m['findings']['horizon_s']} s",
                    "change",
                    None,
                    f.get("change"),
                    st,
                    "the paper has no ETH/UCY number",
                )
            )
    return rows


_SCHEME_PAPER = {
    "finetune_mh": ("adapt20_reduction_finetune_mh", "adapt20_reduction_m_finetune_mh"),
    "finetune": ("adapt20_reduction_finetune", "adapt20_reduction_m_finetune"),
    "experts": ("adapt20_reduction_experts", "adapt20_reduction_m_experts"),
}


def _curve_ends(m: dict[str, Any], scheme: str, k: str, subset: str) -> tuple[Any, Any]:
    pts = _get(m, "curves", scheme, k, subset) or []
    if not pts:
        return None, None
    return pts[0].get("epe_m"), pts[-1].get("epe_m")


def _share_significant(rows: list[dict[str, Any]], p_max: float, up_to: float | None) -> Any:
    pts = [r for r in rows if r["minutes"] > 0 and (up_to is None or r["minutes"] <= up_to + 1e-9)]
    if not pts:
        return None
    ok = [
        r.get("mean_diff_m") is not None
        and r["mean_diff_m"] < 0
        and r.get("p") is not None
        and r["p"] < p_max
        for r in pts
    ]
    return sum(ok) / len(ok)


def _rows_allaexy(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for data in ("cohort", "weallwalk"):
        st = f"adaptation_{data}"
        m = ms.get(st)
        if m is None:
            continue
        d = _DATA[data]
        k = "20" if "20" in (_get(m, "curves", "experts") or {}) else None
        if k is None:
            rows.append(_row(f"{d}: 20 s EPE", "m", None, None, st, "20 s horizon not run"))
            continue
        for s in _get(m, "curves") or {}:
            e0, e1 = _curve_ends(m, s, k, "all")
            pk = _SCHEME_PAPER.get(s)
            rows.append(
                _row(
                    f"{d}: 20 s EPE change over the adaptation set, {s}",
                    "change",
                    PAPER[pk[0]] if pk else None,
                    _get(m, "reduction", s, k, "all"),
                    st,
                )
            )
            rows.append(
                _row(
                    f"{d}: 20 s EPE change in metres, {s}",
                    "m",
                    PAPER[pk[1]] if pk else None,
                    None if e0 is None or e1 is None else e1 - e0,
                    st,
                    f"EPE {e0:.2f} -> {e1:.2f} m" if e0 is not None and e1 is not None else "",
                )
            )
        conv = m.get("time_to_converge_min", {})
        rows.append(
            _row(
                f"{d}: Experts' time to within 5% of the final 20 s EPE",
                "min",
                PAPER["experts_converge_min"],
                conv.get("experts"),
                st,
                "paper: under 2 minutes",
            )
        )
        ce, cm = conv.get("experts"), conv.get("finetune_mh")
        rows.append(
            _row(
                f"{d}: convergence time, Experts / FineTune-MH",
                "fraction",
                PAPER["experts_vs_finetune_mh_time_ratio"],
                None if ce is None or not cm else ce / cm,
                st,
                "paper: the same performance in half the time or less",
            )
        )
        for b, per in (m.get("tests") or {}).items():
            rows.append(
                _row(
                    f"{d}: share of time points with Experts below {b} on turn events, p < .001",
                    "fraction",
                    1.0,
                    _share_significant(per.get("turns", []), PAPER["experts_turns_p"], None),
                    st,
                    "paper: significant (p < .001)",
                )
            )
            rows.append(
                _row(
                    f"{d}: share of time points up to minute 3 with Experts below {b}, all events, "
                    "p < .01",
                    "fraction",
                    1.0,
                    _share_significant(per.get("all", []), PAPER["experts_all_to_3min_p"], 3.0),
                    st,
                    "paper: significant up to minute 3 (p < .01)",
                )
            )
    return rows


def _rows_allaexysupp(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for data in ("cohort", "weallwalk"):
        st = f"adaptation_{data}"
        m = ms.get(st)
        if m is None:
            continue
        d = _DATA[data]
        for k in ("5", "10"):
            for s in _get(m, "curves") or {}:
                if k not in m["curves"][s]:
                    continue
                e0, e1 = _curve_ends(m, s, k, "all")
                t0, t1 = _curve_ends(m, s, k, "turns")
                red_t = _get(m, "reduction", s, k, "turns")
                note = []
                if e0 is not None and e1 is not None:
                    note.append(f"EPE {e0:.2f} -> {e1:.2f} m")
                if t0 is not None and t1 is not None and red_t is not None:
                    note.append(f"turn events {t0:.2f} -> {t1:.2f} m ({100 * red_t:+.1f}%)")
                rows.append(
                    _row(
                        f"{d}: {k} s EPE change over the adaptation set, {s}",
                        "change",
                        None,
                        _get(m, "reduction", s, k, "all"),
                        st,
                        "; ".join(note),
                    )
                )
    return rows


def _rows_mpcres(ms: dict[str, Any]) -> list[dict[str, Any]]:
    m = ms.get("navigation")
    if m is None:
        return []
    st = "navigation"
    pol = m.get("policies", {})
    n = max((p.get("n_trials", 0) for p in pol.values()), default=None)
    rows = [
        _row("trials (walkers)", "count", PAPER["nav_trials"], n, st),
        _row(
            "large deviations (> 1.5 m), PING vs NavCog",
            "change",
            PAPER["nav_large_deviation_change"],
            m.get("large_deviation_change_ping_vs_navcog"),
            st,
            "paper: 49% fewer",
        ),
    ]
    for p, r in pol.items():
        rows += [
            _row(
                f"{p}: time within 1.5 m of the path",
                "fraction",
                None,
                r.get("on_path_fraction"),
                st,
            ),
            _row(
                f"{p}: large deviations per walk", "count", None, r.get("large_deviations_mean"), st
            ),
            _row(f"{p}: arrival rate", "fraction", None, r.get("arrival_rate"), st),
            _row(f"{p}: arrival time", "s", None, r.get("arrival_time_s_mean"), st),
            _row(f"{p}: cumulative reward", "reward", None, r.get("reward_mean"), st),
        ]
    comp = _get(m, "comparisons", "ping_vs_navcog", "on_path_fraction")
    if comp:
        rows.append(
            _row(
                "time on path, PING minus NavCog (paired)",
                "change",
                None,
                comp.get("mean"),
                st,
                "paper: longer on the path with PING, no number",
            )
        )
    return rows


_FORMATIVE = {"formative": "simulated cohort", "formative_weallwalk": "WeAllWalk (WC)"}


def _formative_runs(ms: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """``(stage, data description, metrics)`` of each formative stage that has metrics."""
    for st, d in _FORMATIVE.items():
        m = ms.get(st)
        if m is not None:
            yield st, d, m


def _test(m: dict[str, Any], key: str) -> tuple[Any, str]:
    t = _get(m, "tests", key) or {}
    return t.get("p"), t.get("summary") or t.get("reason") or ""


def _profile_stats(m: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per user, from the mean speed around T_S: the speed before the turn (-4..-2 s),
    the lowest after T_S and the distances of the reaction and of the whole turn."""
    out: dict[str, dict[str, float]] = {}
    for u, prof in (m.get("speed_around_turn") or {}).items():
        t = prof.get("t_s") or []
        v = prof.get("speed_mps") or []
        pts = [(a, b) for a, b in zip(t, v, strict=False) if b is not None]
        if len(pts) < 2:
            continue
        before = [b for a, b in pts if -4.0 <= a <= -2.0]
        after = [b for a, b in pts if 0.0 <= a <= 6.0]
        rec: dict[str, float] = {}
        if before and after:
            rec["before_mps"] = sum(before) / len(before)
            rec["lowest_mps"] = min(after)
        sub = _get(m, "subevents", u) or {}
        rs = _get(sub, "reaction_s", "mean")
        ds = _get(sub, "turn_duration_s", "mean")

        def dist(a: float, b: float, pts: list[tuple[float, float]] = pts) -> float:
            seg = [(x, y) for x, y in pts if a <= x <= b]
            return sum(
                0.5 * (y0 + y1) * (x1 - x0) for (x0, y0), (x1, y1) in itertools.pairwise(seg)
            )

        if rs is not None:
            rec["reaction_m"] = dist(-rs, 0.0)
            if ds is not None:
                rec["whole_turn_m"] = dist(-rs, ds)
        out[u] = rec
    return out


def _rows_turnssupp(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for st, d, m in _formative_runs(ms):
        rows.append(_row(f"{d}: users", "count", PAPER["n_users"], m.get("n_users"), st))
        rows.append(
            _row(
                f"{d}: turn instructions with sub-events found",
                "count",
                None,
                _get(m, "n_turns", "found"),
                st,
            )
        )
        sp = [
            _get(m, "per_user", u, "speed_after_onset_mps", "large_turn", "mean")
            for u in m.get("users", [])
        ]
        sp = [v for v in sp if v is not None]
        if sp:
            rows.append(
                _row(
                    f"{d}: per-user mean speed after a large-turn onset, lowest user",
                    "m/s",
                    None,
                    min(sp),
                    st,
                )
            )
            rows.append(
                _row(
                    f"{d}: per-user mean speed after a large-turn onset, highest user",
                    "m/s",
                    None,
                    max(sp),
                    st,
                )
            )
        prof = _profile_stats(m)
        ratios = [r["lowest_mps"] / r["before_mps"] for r in prof.values() if r.get("before_mps")]
        if ratios:
            rows.append(
                _row(
                    f"{d}: lowest speed in a turn / speed before it, most slowing user",
                    "fraction",
                    None,
                    min(ratios),
                    st,
                    "paper: one user nearly stops, another keeps pace",
                )
            )
            rows.append(
                _row(
                    f"{d}: lowest speed in a turn / speed before it, least slowing user",
                    "fraction",
                    None,
                    max(ratios),
                    st,
                )
            )
    return rows


def _rows_varturns(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    spec = [
        (
            "speed_after_onset_mps/large_turn",
            "speed after onset, large turns",
            "speed_large_p",
            "paper: F(8,130) = 5.7, p < .001",
        ),
        (
            "speed_after_onset_mps/small_turn",
            "speed after onset, small turns",
            "speed_small_p",
            "paper: F(8,106) = 2.63, p = .011",
        ),
        (
            "speed_change_mps/large_turn",
            "speed change, large turns",
            "speed_change_large_p",
            "paper: p < .001",
        ),
        (
            "speed_change_mps/small_turn",
            "speed change, small turns",
            "speed_change_small_p",
            "paper: p < .001",
        ),
        (
            "angular_speed_dps/large_turn",
            "angular speed, large turns",
            "angular_large_p",
            "paper: p = .576, not significant",
        ),
        (
            "angular_speed_dps/small_turn",
            "angular speed, small turns",
            "angular_small_p",
            "paper: p = .003",
        ),
    ]
    for st, d, m in _formative_runs(ms):
        for key, what, pk, pnote in spec:
            p, summary = _test(m, key)
            rows.append(
                _row(
                    f"{d}: users differ in {what} (p)",
                    "p",
                    PAPER[pk],
                    p,
                    st,
                    f"{pnote}; measured: {summary or 'no test'}",
                )
            )
        for key, pk in (
            ("speed_after_onset_mps/large_turn", "speed_large_F"),
            ("speed_after_onset_mps/small_turn", "speed_small_F"),
        ):
            t = _get(m, "tests", key) or {}
            f_stat = t.get("statistic") if t.get("test") == "anova" else None
            rows.append(
                _row(
                    f"{d}: {key.split('/')[1].replace('_', ' ')} speed, ANOVA F",
                    "F",
                    PAPER[pk],
                    f_stat,
                    st,
                    ""
                    if f_stat is not None
                    else f"no ANOVA ({t.get('test') or 'no test'}: {t.get('summary', '')})",
                )
            )
    return rows


def _rows_timing(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for st, d, m in _formative_runs(ms):
        ov = m.get("overall", {})
        for meas, (pm, psd) in {
            "reaction_s": ("reaction_s", "reaction_sd_s"),
            "whole_turn_s": ("whole_turn_s", "whole_turn_sd_s"),
            "feedback_reaction_s": ("feedback_reaction_s", "feedback_reaction_sd_s"),
        }.items():
            note = (
                ""
                if meas != "feedback_reaction_s" or m.get("feedback_available")
                else ("no heading feedback (I_H) in this data")
            )
            rows.append(_row(f"{d}: {meas} mean", "s", PAPER[pm], _get(ov, meas, "mean"), st, note))
            rows.append(_row(f"{d}: {meas} SD", "s", PAPER[psd], _get(ov, meas, "sd"), st, note))
        rows.append(
            _row(f"{d}: turn_duration_s mean", "s", None, _get(ov, "turn_duration_s", "mean"), st)
        )
        for key, pk, pnote in (
            ("reaction_s/all_turns", "reaction_p", "paper: F(8,236) = 2.15, p = .032"),
            ("whole_turn_s/all_turns", "whole_turn_p", "paper: p = .006"),
        ):
            p, summary = _test(m, key)
            rows.append(
                _row(
                    f"{d}: users differ in {key.split('/')[0]} (p)",
                    "p",
                    PAPER[pk],
                    p,
                    st,
                    f"{pnote}; measured: {summary or 'no test'}",
                )
            )
        t = _get(m, "tests", "reaction_s/all_turns") or {}
        rows.append(
            _row(
                f"{d}: reaction_s, ANOVA F",
                "F",
                PAPER["reaction_F"],
                t.get("statistic") if t.get("test") == "anova" else None,
                st,
                t.get("summary", ""),
            )
        )
    return rows


def _rows_distturns(ms: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    note = "estimate (see the text above)"
    for st, d, m in _formative_runs(ms):
        prof = _profile_stats(m)
        for what, k in (("initial reaction", "reaction_m"), ("whole turn", "whole_turn_m")):
            v = [r[k] for r in prof.values() if k in r]
            rows.append(
                _row(
                    f"{d}: distance walked during the {what}, mean over users",
                    "m",
                    None,
                    sum(v) / len(v) if v else None,
                    st,
                    note,
                )
            )
            rows.append(
                _row(
                    f"{d}: distance walked during the {what}, largest user",
                    "m",
                    None,
                    max(v) if v else None,
                    st,
                )
            )
    return rows


_FIG_ROWS: dict[str, Callable[[dict[str, Any]], list[dict[str, Any]]]] = {
    "dynamicseval": _rows_dynamicseval,
    "allaexy": _rows_allaexy,
    "allaexysupp": _rows_allaexysupp,
    "mpcres": _rows_mpcres,
    "turnssupp": lambda ms: _rows_dataset(ms) + _rows_turnssupp(ms),
    "varturnssmallsupp": _rows_varturns,
    "TLTRallstats": _rows_timing,
    "distturns": _rows_distturns,
}

# figure id -> stages and the PNGs of theirs to show, with a caption
_FIG_PNGS: dict[str, list[tuple[str, str, str]]] = {
    "dynamicseval": [
        (
            f"prediction_{d}",
            "prediction_error.png",
            f"{_DATA[d]}: end-point error and heading error by horizon, per model",
        )
        for d in ("cohort", "weallwalk", "ethucy")
    ],
    "allaexy": [
        (
            f"adaptation_{d}",
            "adaptation_20s.png",
            f"{_DATA[d]}: ADE and EPE at 20 s vs minutes of the new user's data (all, turns)",
        )
        for d in ("cohort", "weallwalk")
    ],
    "allaexysupp": [
        (f"adaptation_{d}", f"{f}_{k}s.png", f"{_DATA[d]}: {what} at {k} s")
        for d in ("cohort", "weallwalk")
        for k in ("10", "5", "20")
        for f, what in (
            ("adaptation", "ADE and EPE vs minutes"),
            ("per_user", "EPE per test user vs minutes"),
        )
        if not (k == "20" and f == "adaptation")
    ],
    "mpcres": [
        ("navigation", "navigation.png", "metrics per policy with 95% intervals"),
        ("navigation", "example_trials.png", "one trial's trajectories under each policy"),
    ],
    "turnssupp": [
        (st, "speed_around_turn.png", f"{d}: speed around turn onsets, per user")
        for st, d in _FORMATIVE.items()
    ],
    "varturnssmallsupp": [
        (st, "per_user_bars.png", f"{d}: per-user speed, speed change, angular speed")
        for st, d in _FORMATIVE.items()
    ],
    "TLTRallstats": [
        (st, "subevent_boxplots.png", f"{d}: timing of the turn sub-events")
        for st, d in _FORMATIVE.items()
    ],
    "distturns": [],
}

_FIG_STAGES: dict[str, tuple[str, ...]] = {
    "dynamicseval": ("prediction_cohort", "prediction_weallwalk", "prediction_ethucy"),
    "allaexy": ("adaptation_cohort", "adaptation_weallwalk"),
    "allaexysupp": ("adaptation_cohort", "adaptation_weallwalk"),
    "mpcres": ("navigation",),
    "turnssupp": ("cohort", "formative", "formative_weallwalk"),
    "varturnssmallsupp": ("formative", "formative_weallwalk"),
    "TLTRallstats": ("formative", "formative_weallwalk"),
    "distturns": ("formative", "formative_weallwalk"),
}

_FIG_TEXT: dict[str, str] = {
    "dynamicseval": "The paper's numbers are on its 9 participants' data; the cohort is the "
    "simulated stand-in, WeAllWalk real blind walkers (dead-reckoned). ETH/UCY rows compare "
    "with the published constant-velocity figures the stage's metrics.json carries.",
    "allaexy": "Changes are of the mean EPE over the test users, from time 0 to the end of "
    "the adaptation set (the paper's 'once the entire adaptation set has been observed'); "
    "negative is a reduction. The shares count the time points after time 0 at which "
    "Experts is lower than the baseline with the paper's p (Wilcoxon, paired by window).",
    "allaexysupp": "The paper shows these curves without numbers.",
    "mpcres": "Walkers of the wide population on the embedded building, the same walkers "
    "and seeds under each policy.",
    "turnssupp": "Speed profiles are aligned at the turn onset T_S (the paper aligns at the "
    "instruction onset). The dataset rows compare the cohort with the paper's study.",
    "varturnssmallsupp": "The participant is the factor; ANOVA where every group passes "
    "Shapiro-Wilk, else Kruskal-Wallis (F only for ANOVA). p-values given as a bound in "
    "the paper (p < .001) are compared with the bound.",
    "TLTRallstats": "Timing over all found turns; the simulated cohort has heading feedback "
    "(I_H), WeAllWalk has none.",
    "distturns": "run_formative does not measure the distance walked per sub-event, so the "
    "rows are estimates from its metrics: per user, the mean speed profile around the turn "
    "onset T_S integrated over the user's mean reaction (T_S - reaction to T_S) and over "
    "the whole turn (to T_S + the mean turn duration). The paper shows the distributions "
    "without numbers ('can span several meters').",
}


def _settings(config: dict[str, Any]) -> str:
    """The few settings of a stage that decide how close to the paper it can come."""
    data = config["data"]
    parts = [data["source"].split(" ")[0]]
    if "cohort" in data:
        parts.append(f"{data['cohort'].n_users} users")
    if data.get("groups"):
        parts.append("+".join(data["groups"]))
    e = config.get("experiment")
    if e is None:
        pass
    elif hasattr(e, "lstm_updates"):
        parts.append(f"{e.protocol}, {e.lstm_updates} LSTM updates")
        if e.max_folds is not None:
            parts.append(f"first {e.max_folds} folds")
    elif hasattr(e, "max_users"):
        users = "all" if e.max_users is None else e.max_users
        mins = "the whole adaptation set" if e.max_minutes is None else f"{e.max_minutes:g} min"
        parts.append(
            f"{users} test users, {mins}, horizons {'/'.join(f'{h:g}' for h in e.horizons_s)}"
            f" s, {e.scheme.pretrain_updates} updates"
        )
    elif hasattr(e, "trials"):
        parts = [
            f"{e.trials} trials, {e.cohort_users} cohort users, {e.model_updates} updates, "
            f"MPC {e.mpc.n_candidates} x {e.mpc.horizon_steps} steps, {e.max_time_s:g} s"
        ]
    return ", ".join(parts)


def _fmt(v: Any, unit: str, gap: bool = False) -> Any:
    if v is None:
        return None
    if unit in ("fraction", "change"):
        if gap:
            return f"{100 * v:+.1f} pp"
        return f"{100 * v:+.1f}%" if unit == "change" else f"{100 * v:.1f}%"
    return v


def _md_cell(v: Any) -> str:
    from pingnav.report import format_cell

    return format_cell(v).replace("|", "\\|")


def build_report(
    cfg: ReproduceConfig,
    out_dir: str | Path,
    *,
    status: dict[str, str] | None = None,
    seconds: float | None = None,
) -> dict[str, Any]:
    """Build ``report.html``, ``report.md`` and ``metrics.json`` of ``out_dir`` from the
    stages' files (``metrics.json``, ``stage.json``, PNGs); returns the metrics.

    ``status``: what this call did per stage (``ran``, ``reused``, ``skipped``); stages
    not in it are ``reused`` when done with the current config, else ``skipped`` (when
    their stage.json says so) or ``not_run``.
    """
    from pingnav.cache import cache_key
    from pingnav.report import Figure, Section, Table, Text, write_html

    out = Path(out_dir)
    plan = _stages(cfg)
    status = dict(status or {})
    ms: dict[str, Any] = {}
    stages: dict[str, Any] = {}
    for name in STAGES:
        key = cache_key(name, plan[name].config)
        state, info = _stage_state(out, name, key)
        st = status.get(name)
        if state == "done":
            st = st if st in ("ran", "reused") else "reused"
            m = _read_json(out / name / "metrics.json")
            if m is not None:
                ms[name] = m
        elif state == "skipped":
            st = "skipped"
        else:
            st = "not_run"
        stages[name] = {
            "status": st,
            "seconds": None if info is None else info.get("seconds"),
            "reused": st == "reused",
            "metrics_path": f"{name}/metrics.json" if state == "done" else None,
            "skipped": None if info is None else info.get("skipped"),
        }
    figures = {fid: fn(ms) for fid, fn in _FIG_ROWS.items()}
    metrics = {
        "stages": stages,
        "figures": figures,
        "quick": cfg.quick,
        "seconds": None if seconds is None else round(seconds, 2),
    }

    # sections: the stages, then one per figure
    mode = "quick" if cfg.quick else "full"
    stage_rows = [
        [
            n,
            s["status"],
            s["seconds"],
            _settings(plan[n].config),
            s["skipped"] or ("" if s["metrics_path"] else "–"),
        ]
        for n, s in stages.items()
    ]
    intro = (
        f"Mode **{mode}**, seed {cfg.seed}, {cfg.workers} workers. Every number below is read "
        "from the stages' `metrics.json`; the paper's numbers are `PAPER` in "
        "`pingnav.experiments.reproduce` (with their lines in the paper's tex). "
        "The gap is measured minus paper (percentage points for percentages)."
    )
    if cfg.quick:
        intro += (
            "\n\nQuick mode: a small cohort and short training. The numbers show that every "
            "stage runs, not the paper's results."
        )
    sections = [
        Section(
            "Stages",
            [
                Text(intro),
                Table(
                    ["stage", "status", "seconds", "settings", "skipped because"],
                    stage_rows,
                    caption="What ran, what was reused, what was skipped",
                ),
            ],
            id="stages",
        )
    ]
    md = [
        f"# {_TITLE}",
        "",
        intro,
        "",
        "## Stages",
        "",
        "| stage | status | seconds | settings | skipped because |",
        "|---|---|---|---|---|",
    ]
    md += [f"| {' | '.join(_md_cell(c) for c in r)} |" for r in stage_rows]
    for fid, title in FIGURES.items():
        items: list[Any] = [Text(_FIG_TEXT[fid])]
        md += ["", f"## {title}", "", _FIG_TEXT[fid], ""]
        missing = []
        for st in _FIG_STAGES[fid]:
            s = stages[st]
            if s["status"] == "skipped":
                missing.append(f"- `{st}` was skipped: {s['skipped']}")
            elif s["status"] == "not_run":
                missing.append(f"- `{st}` has not run (with this config)")
        if missing:
            items.append(Text("\n".join(missing)))
            md += [*missing, ""]
        rows = figures[fid]
        header = ["quantity", "paper", "measured", "gap", "unit", "stage", "note"]
        cells = [
            [
                r["quantity"],
                _fmt(r["paper"], r["unit"]),
                _fmt(r["measured"], r["unit"]),
                _fmt(r["gap"], r["unit"], gap=True),
                r["unit"],
                r["stage"],
                r["note"],
            ]
            for r in rows
        ]
        if not cells:
            cells = [["(no stage of this figure has finished)", None, None, None, "", "", ""]]
        items.append(Table(header, cells, caption=f"{title}: paper, measured and gap"))
        md += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        md += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in cells]
        for st, png, caption in _FIG_PNGS[fid]:
            path = out / st / png
            if st in ms and path.is_file():
                items.append(Figure(path, caption=f"{caption} ({st})", alt=caption))
                md += ["", f"![{caption} ({st})]({st}/{png})"]
        sections.append(Section(title, items, id=fid))

    run = _read_json(out / "run.json") or {}
    meta = {k: v for k, v in run.items() if k != "config"}
    meta["config"] = "config.json"
    sub = f"{mode} run, seed {cfg.seed}; every stage's outputs in its own folder"
    write_html(out / "report.html", _TITLE, sections, subtitle=sub, meta=meta)
    write_text_atomic(out / "report.md", "\n".join(md) + "\n")
    write_json_atomic(out / "metrics.json", plain(metrics, nan_as_none=True))
    return metrics
