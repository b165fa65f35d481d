"""The experiments' commands: ``pingnav experiment NAME`` for every registered experiment
(:data:`pingnav.experiments.registry.EXPERIMENTS`), and their older names as aliases."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from pingnav.cli import sweeps  # noqa: F401  (pingnav sweep, aliased below)
from pingnav.cli.common import (
    SEED,
    WORKERS,
    Finite,
    _count_bar,
    _default_data,
    _route_ends,
    _StageBars,
    cli,
    cohort_options,
    comma_list,
    count,
    route_options,
    runner_options,
    shown,
    writes_folder,
)
from pingnav.errors import PingnavError

cohort_explore_option = click.option(
    "--cohort-explore/--no-cohort-explore",
    default=False,
    show_default=True,
    help="Train the models on a cohort recorded under the exploring guide (NavCog's rules "
    "with words re-timed, dropped and added at random) instead of NavCog's rules.",
)
"""The models' cohort: NavCog's rules (the study's) or the exploring guide around them."""

instruction_memory_option = click.option(
    "--instruction-memory/--no-instruction-memory",
    default=False,
    show_default=True,
    help="Give the person-agnostic model (mpc_agnostic's) the last word heard and its age "
    "as inputs, besides the word at its onset step (the paper's inputs).",
)
"""The person-agnostic LSTM's inputs: the paper's, or with the instruction memory."""

ROLLOUT_WEIGHT = 1.0
"""The default of ``--rollout-weight`` (``NavigationConfig.rollout_weight``'s)."""


def rollout_weight_options(f: Any) -> Any:
    """``--rollout-weight`` and ``--member-rollout-weight``: the free-run loss of the
    person-agnostic model and of PING's members."""
    f = click.option(
        "--member-rollout-weight",
        type=Finite(0.0, 1000.0, min_closed=True),
        default=0.0,
        show_default=True,
        help="The same for PING's weighted-experts members (0: the one-step loss).",
    )(f)
    return click.option(
        "--rollout-weight",
        type=Finite(0.0, 1000.0, min_closed=True),
        default=ROLLOUT_WEIGHT,
        show_default=True,
        help="Weight of the free-run (multi-step) loss beside the one-step loss in the "
        "training of the person-agnostic model (mpc_agnostic's): each chunk is also run on "
        "the model's own predictions and the squared distance of its poses from the true "
        "ones [m^2] is added (0: the paper's one-step loss).",
    )(f)


PING_AGNOSTIC = "planner"
"""The default of ``--ping-agnostic`` (``NavigationConfig.ping_agnostic``'s)."""
PING_GATE = 0.99
"""The default of ``--ping-gate`` (``NavigationConfig.ping_gate``'s)."""


def ping_member_options(f: Any) -> Any:
    """``--ping-agnostic`` and ``--ping-gate``: PING's person-agnostic member and the gate
    of its combiner (``NavigationConfig.ping_agnostic``, ``ping_gate``; their defaults
    are :data:`PING_AGNOSTIC` and :data:`PING_GATE`)."""
    f = click.option(
        "--ping-gate",
        type=Finite(0.0, 1.0, min_closed=True, max_open=True),
        default=PING_GATE,
        show_default=True,
        help="Confidence at which a member of PING's experts (or its new-user model) must "
        "have beaten the person-agnostic member's free runs, by a one-sided paired t-test "
        "over 3 batches or more, before it gets any weight (0: no gate).",
    )(f)
    return click.option(
        "--ping-agnostic",
        type=click.Choice(("member", "planner")),
        default=PING_AGNOSTIC,
        show_default=True,
        help="PING's person-agnostic member: its own 1 x 50 LSTM (member) or mpc_agnostic's "
        "2 x 100 model (planner).",
    )(f)


# ---------------------------------------------------------------------------- demo
@cli.command()
@writes_folder()
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("out/demo"),
    show_default=True,
    help="Folder for report.html, metrics.json, config.json, run.json and the figures.",
)
@click.option(
    "--fresh", is_flag=True, help="Ignore the cache: regenerate the cohort, retrain the experts."
)
@click.option(
    "--seed", type=SEED, default=2018, show_default=True, help="Seed of the new simulated user."
)
@click.option(
    "--route",
    "route_name",
    type=click.Choice(["route1", "route2", "route3"]),
    default="route1",
    show_default=True,
    help="The study route the new user walks.",
)
@click.option(
    "--quick",
    is_flag=True,
    help="A first look in about a minute: a 3-user cohort, short training, a smaller planner.",
)
def demo(out: Path, fresh: bool, seed: int, route_name: str, quick: bool) -> None:
    """The main job: PING against NavCog's rules on a new simulated user.

    Generates the simulated cohort on the embedded building (or reuses it from the cache,
    $PINGNAV_CACHE or ~/.cache/pingnav, keyed by config and code version), pretrains the
    weighted experts on it (cached too), then guides a new user from the wide population
    along the route twice with the same seeds: by PING (adapting online every 30 s) and
    by NavCog's rules. Writes OUT/report.html (self-contained: both trajectories with
    their instruction points, this user's adaptation curve, the metrics side by side),
    OUT/metrics.json, config.json and run.json. PyTorch runs on one thread.
    """
    from pingnav.experiments.demo import DemoConfig, run_demo
    from pingnav.experiments.runner import limit_threads

    limit_threads(1)  # the planner's batches are small: more threads only contend
    cfg = DemoConfig(user_seed=seed, route=route_name)
    if quick:
        cfg = cfg.quick()
    with _StageBars(unit="step") as tick:
        m = run_demo(cfg, out, fresh=fresh, progress=tick)
    pol = m["policies"]
    for p, label in (("navcog", "NavCog's rules"), ("ping", "PING")):
        r = pol[p]
        at = r["arrival_time_s"]
        click.echo(
            f"{label:15s} arrived {r['arrived']!s:5s} "
            f"in {'-' if at is None else f'{at:.0f} s'}, "
            f"{100 * r['on_path_fraction']:.0f}% of the time within 1.5 m of the path, "
            f"{r['large_deviations']} large deviations, {r['n_instructions']} instructions"
        )
    ad = m["adaptation"]["epe_m"].get("20.0")
    if ad:
        click.echo(
            f"adaptation: 20 s end-point error on this user's other walk {ad[0]:.2f} m -> "
            f"{ad[-1]:.2f} m after {len(ad) - 1} updates"
        )
    click.echo(f"cache: {m['cache']}; took {m['seconds']['total']:.0f} s")
    click.echo(f"report: {shown(out) / 'report.html'}")


@cli.command()
@writes_folder(in_place=True)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    required=True,
    help="Folder of the run: one subfolder per stage, report.html, report.md, metrics.json.",
)
@click.option(
    "--quick", is_flag=True, help="Small settings that finish in about 5 minutes (as in CI)."
)
@click.option(
    "--stages",
    default=None,
    help="Comma-separated stages to run (default: all); finished stages are always reused.",
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed of every stage.")
@click.option(
    "--workers", type=WORKERS, default=2, show_default=True, help="Worker processes per experiment."
)
@runner_options
def reproduce(
    out: Path,
    quick: bool,
    stages: str | None,
    seed: int,
    workers: int,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """Every experiment of the paper in one run, and one report against the paper.

    Stages: the simulated cohort, the formative analysis (cohort, WeAllWalk), the
    prediction benchmark (cohort, WeAllWalk, ETH/UCY), the adaptation experiment (cohort,
    WeAllWalk) and the navigation evaluation, each into OUT/<stage>/. A rerun continues
    an interrupted run: finished stages (their metrics.json and stage.json, for the same
    config and code version) are reused. OUT/report.html has one section per figure of
    the paper with the paper's number, the measured one and the gap; OUT/metrics.json
    holds them (docs/reproduce.md). Stages whose shared data is absent are skipped, and
    the report says so. The shared data is read from ../shared/data or
    $PINGNAV_SHARED_DATA.
    """
    from pingnav.experiments.reproduce import ReproduceConfig, run_reproduce
    from pingnav.experiments.runner import make_runner

    cfg = ReproduceConfig(quick=quick, seed=seed, workers=workers, shared_data=_default_data())
    names = None if stages is None else list(comma_list(stages))
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _StageBars(unit="step") as tick,
    ):
        run_reproduce(cfg, out, progress=tick, stages=names, log=click.echo, runner=runner)


# ---------------------------------------------------------------------------- simulate
@cli.command()
@writes_folder()
@click.option(
    "--route",
    "route_name",
    default="route1",
    show_default=True,
    help="A route of the embedded building (route1, route2, route3).",
)
@click.option(
    "--seed",
    type=SEED,
    default=0,
    show_default=True,
    help="Root seed of the walker, its sensors and the localizer.",
)
@click.option(
    "--population",
    type=click.Choice(["study", "wide"]),
    default="study",
    show_default=True,
    help="Draw the walker from the study population or the wider stress-test one.",
)
@click.option(
    "--max-time",
    "max_time_s",
    type=Finite(0.0, 86_400.0),
    default=900.0,
    show_default=True,
    help="Give up after this many simulated seconds.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for the outputs.",
)
@route_options()
def simulate(
    route_name: str,
    seed: int,
    population: str,
    max_time_s: float,
    out: Path,
    map_spec: str | None,
    start: str | None,
    goal: str | None,
) -> None:
    """One guided walk: a simulated blind walker on a route under NavCog's rules, with
    the phone's sensors and the particle-filter localizer in the loop.

    Writes OUT/trajectory.parquet (true and estimated poses every 0.1 s),
    OUT/instructions.json (onset, end, type, direction, amount, text), OUT/walk.png,
    OUT/metrics.json (duration_s, path_length_m, localization_error_mean_m,
    n_instructions, arrived, max_deviation_m, ...) and OUT/config.json.
    """
    from pingnav.experiments.simulate import SimulateConfig, run_simulate
    from pingnav.simulation import WalkConfig

    ends = _route_ends(start, goal, None)
    cfg = SimulateConfig(
        route=route_name,
        seed=seed,
        population=population,
        walk=WalkConfig(max_time_s=max_time_s),
        map=map_spec,
        ends=ends[0] if ends else None,
    )
    if map_spec is not None and not ends:
        raise click.BadParameter("a --map needs --from and --to", param_hint="--map")
    m = run_simulate(cfg, out)
    where = f"{ends[0][0]} -> {ends[0][1]}" if ends else route_name
    click.echo(
        f"{where}, seed {seed}: {m['duration_s']:.1f} s, walked {m['path_length_m']:.1f} m, "
        f"arrived {m['arrived']}, localization error {m['localization_error_mean_m']:.2f} m, "
        f"{m['n_instructions']} instructions; outputs in {shown(out)}"
    )


# ---------------------------------------------------------------------------- analyze
@cli.command()
@writes_folder()
@click.argument("dataset", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for the outputs.",
)
@click.option(
    "--pose",
    type=click.Choice(["auto", "true", "est"]),
    default="auto",
    show_default=True,
    help="Poses to analyse (auto: true where known).",
)
@click.option(
    "--window",
    "window_s",
    type=Finite(0.0, 120.0),
    default=6.0,
    show_default=True,
    help="Window after instruction onset [s].",
)
@click.option(
    "--alpha",
    type=Finite(0.0, 1.0, max_open=True),
    default=0.05,
    show_default=True,
    help="Significance level.",
)
def analyze(dataset: Path, out: Path, pose: str, window_s: float, alpha: float) -> None:
    """The paper's formative analysis of how users differ, on DATASET (a dataset folder).

    Per user and instruction type: speed after onset, speed change, angular speed; turn
    sub-events (I_S, I_E, T_S, I_H, T_E) and their timing; Shapiro-Wilk, then ANOVA or
    Kruskal-Wallis with the participant as factor. Writes OUT/metrics.json, report.md,
    per_user_bars.png, subevent_boxplots.png, speed_around_turn.png, turns.csv and
    config.json.
    """
    from pingnav.data.schema import load_dataset
    from pingnav.experiments.formative import run_formative

    ds = load_dataset(dataset)
    m = run_formative(ds, out, pose=pose, window_s=window_s, alpha=alpha)
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"{m['n_users']} users, {m['n_turns']['found']} turns; outputs in {shown(out)}")


# ---------------------------------------------------------------------------- benchmark
@cli.group()
def benchmark() -> None:
    """Benchmarks of the paper's models on data."""


@benchmark.command("prediction")
@writes_folder()
@click.argument("dataset")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for metrics.json, table.md, report.md, prediction_error.png, config.json.",
)
@click.option(
    "--models",
    default=None,
    help="Comma-separated models to benchmark (default: all five).",
)
@click.option(
    "--protocol",
    type=click.Choice(["loo", "standard"]),
    default="loo",
    show_default=True,
    help="loo: leave one user out, horizons 5/10/20 s; standard: ETH/UCY leave one scene "
    "out, 8 observed, 12 predicted at 0.4 s.",
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed.")
@click.option(
    "--workers",
    type=WORKERS,
    default=2,
    show_default=True,
    help="Folds run in this many processes.",
)
@click.option(
    "--updates",
    type=count(1_000_000),
    default=None,
    help="SGD updates per LSTM fit (default 1500; --quick: 100).",
)
@click.option("--quick", is_flag=True, help="Two folds and 100 LSTM updates (tests, CI).")
@runner_options
def benchmark_prediction(
    dataset: str,
    out: Path,
    models: str | None,
    protocol: str,
    seed: int,
    workers: int,
    updates: int | None,
    quick: bool,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """Long-term prediction of every dynamics model on DATASET: average displacement
    error, end-point error and end-point heading error, over all windows and turn
    events.

    DATASET is a pingnav dataset folder, or 'ethucy' / 'weallwalk' (imported from the
    shared data folder, ../shared/data or $PINGNAV_SHARED_DATA), or 'cohort' (the default
    simulated cohort, generated with --seed). Models: lstm_reparam, lstm_velocity,
    constant_velocity, kalman, linear. metrics.json holds
    results[model][horizon_s][all|turns] with ade_m, epe_m, heading_err_deg, n_windows.
    """
    import dataclasses

    from pingnav.experiments import prediction
    from pingnav.experiments.datasets import DataSource
    from pingnav.experiments.prediction import PredictionConfig, PredictionExperiment
    from pingnav.experiments.runner import make_runner

    base = PredictionConfig.standard() if protocol == "standard" else PredictionConfig()
    cfg = dataclasses.replace(base, seed=seed, workers=workers)
    if models is not None:
        names = comma_list(models)
        cfg = dataclasses.replace(cfg, models=names)
    if quick:
        cfg = cfg.quick()
    if updates is not None:
        cfg = dataclasses.replace(cfg, lstm_updates=updates)
    if protocol == "standard" and dataset != "ethucy":
        raise click.BadParameter("the standard protocol is for 'ethucy'", param_hint="--protocol")
    exp = PredictionExperiment(DataSource(dataset, _default_data(), seed=seed), cfg)
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _count_bar("fold") as tick,
    ):
        prediction.run(exp, out, runner=runner, progress=lambda _part, d, n: tick(d, n))
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"outputs in {shown(out)}")


@benchmark.command("counterfactual")
@writes_folder()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for metrics.json, report.md, counterfactual.png, config.json.",
)
@click.option(
    "--walkers", type=count(10_000), default=24, show_default=True, help="Held-out walkers."
)
@click.option(
    "--seed",
    type=SEED,
    default=1000,
    show_default=True,
    help="Root seed of the walkers and edits (a validation seed; 0, the evaluation's, is refused).",
)
@click.option(
    "--events", type=count(100), default=3, show_default=True, help="Words edited per walk."
)
@click.option(
    "--models",
    default="constant_velocity,agnostic,experts,oracle",
    show_default=True,
    help="Comma-separated models to score.",
)
@click.option(
    "--updates",
    type=count(1_000_000),
    default=1500,
    show_default=True,
    help="SGD updates of each learned model.",
)
@click.option(
    "--users",
    type=count(1000),
    default=9,
    show_default=True,
    help="Cohort users the models learn from.",
)
@click.option(
    "--insert-words",
    default="",
    show_default=True,
    help="Comma-separated words the rules would not say (slight_left, slight_right, ...), "
    "each also inserted 4 s after every edited word.",
)
@cohort_explore_option
@instruction_memory_option
@rollout_weight_options
@click.option(
    "--workers", type=WORKERS, default=2, show_default=True, help="Walkers checked in parallel."
)
@click.option("--quick", is_flag=True, help="2 walkers, 1 word each, 3 users, 100 updates (tests).")
@runner_options
def benchmark_counterfactual(
    out: Path,
    walkers: int,
    seed: int,
    events: int,
    models: str,
    updates: int,
    users: int,
    insert_words: str,
    cohort_explore: bool,
    instruction_memory: bool,
    rollout_weight: float,
    member_rollout_weight: float,
    workers: int,
    quick: bool,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """The counterfactual prediction check: does a model know what another instruction
    does? Words of held-out NavCog walks are said up to 3 s earlier or later, dropped or
    replaced (with --insert-words, other words also inserted); the true change of return
    (copies of the walk with the same noise) against each model's predicted change, as
    Spearman's rank correlation with a 95% interval.
    The walker's own simulator under fresh noise (oracle) is the bound. metrics.json
    holds models[name] (spearman, ci95, n), by_kind[kind][name] (the same per kind of
    edit) and pairs (every edit). See docs/planning.md.
    """
    from pingnav.experiments import counterfactual
    from pingnav.experiments.counterfactual import CounterfactualConfig
    from pingnav.experiments.navigation import NavigationConfig
    from pingnav.experiments.runner import make_runner

    if quick:
        walkers, events, users, updates = 2, 1, 3, 100
    names = comma_list(models)
    nav = NavigationConfig(
        policies=("mpc_agnostic", "ping"),
        cohort_users=users,
        model_updates=updates,
        cohort_explore=cohort_explore,
        instruction_memory=instruction_memory,
        rollout_weight=rollout_weight,
        member_rollout_weight=member_rollout_weight,
    )
    cfg = CounterfactualConfig(
        walkers=walkers, seed=seed, events_per_walk=events, models=names,
        insert_words=comma_list(insert_words),
        navigation=nav, workers=workers,
    )  # fmt: skip
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _count_bar("walker") as tick,
    ):
        counterfactual.run(cfg, out, runner=runner, progress=lambda _part, d, n: tick(d, n))
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"outputs in {shown(out)}")


# ---------------------------------------------------------------------------- experiment
@cli.group()
def experiment() -> None:
    """The experiments, one command each (pingnav experiment NAME).

    Every experiment of the registry (pingnav.experiments.registry) has its command
    here; the older names are aliases of the same commands: pingnav demo, simulate,
    analyze (formative), benchmark prediction, walkers calibrate (calibration) and sweep.
    """


@experiment.command("adaptation")
@writes_folder()
@click.argument("dataset")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for metrics.json, report.md, adaptation_<h>s.png, per_user_<h>s.png.",
)
@click.option(
    "--schemes",
    default=None,
    help="Comma-separated schemes (default: scratch,finetune,finetune_mh,experts,experts_ns).",
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed.")
@click.option(
    "--workers",
    type=WORKERS,
    default=2,
    show_default=True,
    help="Folds run in this many processes.",
)
@click.option(
    "--quick",
    is_flag=True,
    help="Three test users, horizons 5 and 10 s, 3 minutes of data, short training.",
)
@runner_options
def experiment_adaptation(
    dataset: str,
    out: Path,
    schemes: str | None,
    seed: int,
    workers: int,
    quick: bool,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """Online adaptation to a new user, leave one user out: each scheme observes the new
    user's adaptation set in 30 s batches and, after each update, predicts the fixed test
    set 5, 10 and 20 s ahead (ADE, EPE; all and turn events).

    DATASET is a pingnav dataset folder, 'cohort' (the default simulated cohort, generated
    with --seed; routes 1-2 adapt, route 3 tests) or 'weallwalk' (its long-cane users from
    the shared data folder; the last route of each person tests). metrics.json holds
    curves[scheme][horizon_s][all|turns], time_to_converge_min[scheme] and tests (Experts
    against each baseline).
    """
    import dataclasses

    from pingnav.experiments import adaptation
    from pingnav.experiments.adaptation import AdaptationConfig, AdaptationExperiment
    from pingnav.experiments.datasets import DataSource
    from pingnav.experiments.runner import make_runner

    cfg = AdaptationConfig(seed=seed, workers=workers)
    if schemes is not None:
        cfg = dataclasses.replace(cfg, schemes=comma_list(schemes))
    if quick:
        cfg = cfg.quick()
    data = DataSource(dataset, _default_data(), seed=seed, groups=("WC",))
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _StageBars(unit="fold") as tick,
    ):
        adaptation.run(AdaptationExperiment(data, cfg), out, runner=runner, progress=tick)
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"outputs in {shown(out)}")


@experiment.command("navigation")
@writes_folder()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for metrics.json, report.md, navigation.png, example_trials.png.",
)
@click.option("--trials", type=count(100_000), default=100, show_default=True, help="Walkers.")
@click.option(
    "--policies",
    default=None,
    help="Comma-separated policies (default: navcog,mpc_agnostic,ping; also "
    "navcog_tuned, oracle_timing, mpc_oracle).",
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed of the trials.")
@click.option(
    "--workers",
    type=WORKERS,
    default=2,
    show_default=True,
    help="Trials run in this many processes.",
)
@click.option(
    "--updates",
    type=count(1_000_000),
    default=1500,
    show_default=True,
    help="SGD updates of the person-agnostic model and of each expert.",
)
@click.option(
    "--candidates",
    type=count(100_000),
    default=128,
    show_default=True,
    help="MPC candidates per decision.",
)
@click.option(
    "--horizon",
    type=count(10_000),
    default=40,
    show_default=True,
    help="MPC horizon [0.5 s steps].",
)
@click.option(
    "--member-tolerance",
    type=Finite(0.0, 1000.0, min_closed=True),
    default=0.05,
    show_default=True,
    help="Leave out of the MPC's rollouts the weighted-experts members whose outputs, all "
    "together, move a normalized prediction by at most this much per step (0: all, exact).",
)
@click.option(
    "--population",
    type=click.Choice(["wide", "study"]),
    default="wide",
    show_default=True,
    help="Walkers drawn from the wide population (every between-user spread doubled: very "
    "slow, late or veering users) or from the study's (cane users as calibrated).",
)
@click.option(
    "--skip/--no-skip",
    "skip_silent",
    default=True,
    show_default=True,
    help="Decide silence without rollouts where no candidate speaks at the first step "
    "(--no-skip: roll every decision out, the reference).",
)
@click.option(
    "--oracle-start",
    type=click.Choice(["true", "belief"]),
    default="true",
    show_default=True,
    help="Where mpc_oracle's copies of the walk start: the walker's true position, or a "
    "position drawn from the localizer's particles (the copies keep the walker's true "
    "heading and state: the bound with the localizer's knowledge of position).",
)
@click.option(
    "--oracle-person",
    type=click.Choice(["own", "typical"]),
    default="own",
    show_default=True,
    help="Who walks in mpc_oracle's copies: the walker itself, or the study population's "
    "typical cane user in its place (the bound of a model that is the simulator, not the "
    "person).",
)
@click.option(
    "--oracle-replicates",
    type=count(100),
    default=2,
    show_default=True,
    help="Noise replicates per candidate of mpc_oracle (with --oracle-start belief, also "
    "its draws from the localizer's particles).",
)
@click.option(
    "--oracle-words",
    default="",
    help="Comma-separated words the rules would not say (slight_left, slight_right, ...) "
    "that mpc_oracle also tries at every decision.",
)
@cohort_explore_option
@instruction_memory_option
@rollout_weight_options
@ping_member_options
@route_options(routes=True)
@click.option(
    "--batch/--no-batch",
    default=True,
    show_default=True,
    help="Walk each process's trials in lockstep, their planners deciding together "
    "(--no-batch: one walk after the other, the reference).",
)
@runner_options
def experiment_navigation(
    out: Path,
    trials: int,
    policies: str | None,
    seed: int,
    workers: int,
    updates: int,
    candidates: int,
    horizon: int,
    member_tolerance: float,
    population: str,
    skip_silent: bool,
    oracle_start: str,
    oracle_person: str,
    oracle_replicates: int,
    oracle_words: str,
    cohort_explore: bool,
    instruction_memory: bool,
    rollout_weight: float,
    member_rollout_weight: float,
    ping_agnostic: str,
    ping_gate: float,
    map_spec: str | None,
    start: str | None,
    goal: str | None,
    routes: str | None,
    batch: bool,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """Navigation on the embedded building: walkers of the wide population guided by
    NavCog's rules, by MPC over a person-agnostic model, and by PING (weighted experts
    pretrained on the cohort, adapted online), the same walkers and seeds for each.

    metrics.json holds policies[name] (reward_mean, on_path_fraction,
    large_deviations_mean, arrival_rate, arrival_time_s_mean, n_instructions_mean) and
    comparisons (paired differences with 95% intervals).
    """
    import dataclasses

    from pingnav.experiments.navigation import NavigationConfig, run_navigation
    from pingnav.experiments.runner import make_runner
    from pingnav.planning.mpc import MPCConfig
    from pingnav.planning.oracle import OracleConfig

    try:
        mpc = MPCConfig(
            horizon_steps=horizon,
            n_candidates=candidates,
            member_tolerance=member_tolerance,
            skip_silent_now=skip_silent,
        )
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--horizon/--candidates") from None
    try:
        oracle = OracleConfig(
            start=oracle_start,
            person=oracle_person,
            replicates=oracle_replicates,
            extra_words=comma_list(oracle_words),
        )
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--oracle-words") from None
    cfg = NavigationConfig(
        trials=trials,
        seed=seed,
        workers=workers,
        model_updates=updates,
        cohort_explore=cohort_explore,
        instruction_memory=instruction_memory,
        rollout_weight=rollout_weight,
        member_rollout_weight=member_rollout_weight,
        ping_agnostic=ping_agnostic,
        ping_gate=ping_gate,
        mpc=mpc,
        oracle=oracle,
        wide=population == "wide",
        batch=batch,
        map=map_spec,
        routes=_route_ends(start, goal, routes),
    )
    if policies is not None:
        cfg = dataclasses.replace(cfg, policies=comma_list(policies))
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _StageBars(unit="it") as tick,
    ):
        run_navigation(cfg, out, runner=runner, progress=tick)
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"outputs in {shown(out)}")


@cli.group()
def walkers() -> None:
    """Simulated blind walkers."""


@walkers.command("calibrate")
@writes_folder()
@click.option(
    "--weallwalk",
    "root",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="WeAllWalk folder (xml/ and sensor/); default: the shared data's weallwalk/.",
)
@click.option(
    "--n",
    "n_sim",
    type=click.IntRange(2, 1000),
    default=9,
    show_default=True,
    help="Simulated cane walkers to compare.",
)
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
def walkers_calibrate(root: Path | None, n_sim: int, seed: int, out: Path) -> None:
    """Compare simulated cane walkers with WeAllWalk's real cane users: cadence, speed,
    turn duration, stops and heading drift. Writes OUT/metrics.json, calibration.md (the
    table), calibration.png and config.json."""
    from pingnav.experiments.calibration import run_calibration

    root = root or _default_data("weallwalk")
    if not (root / "xml").is_dir():
        raise PingnavError(f"{root}: not a WeAllWalk folder (no xml/ inside)")
    run_calibration(root, out, seed=seed, n_sim_walkers=n_sim)
    click.echo((out / "calibration.md").read_text(encoding="utf-8"))


@experiment.command("cohort")
@writes_folder()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for metrics.json (the cohort's summary) and config.json.",
)
@cohort_options
def experiment_cohort(out: Path, seed: int, n_users: int) -> None:
    """The simulated cohort as the other experiments read it: generated once and cached
    ($PINGNAV_CACHE or ~/.cache/pingnav, keyed by config and code version), then
    summarized. Writes OUT/metrics.json (cohort: n_users, n_samples, hours,
    localization_error_mean_m, ...; the cache folder) and OUT/config.json. `pingnav
    cohort generate` writes the dataset itself into a folder.
    """
    from pingnav.engine.cohort import CohortConfig
    from pingnav.experiments import cohort

    cfg = CohortConfig(seed=seed, n_users=n_users, guide_dog_users=1 if n_users >= 2 else 0)
    with _count_bar("walk") as tick:
        m = cohort.run(cohort.CohortExperiment(cfg), out, progress=lambda _part, d, n: tick(d, n))
    click.echo(json.dumps(m["cohort"]))
    click.echo(f"cache: {m['cache_folder']}; outputs in {shown(out)}")


ALIASES: dict[str, tuple[str, ...]] = {
    "demo": ("demo",),
    "simulate": ("simulate",),
    "formative": ("analyze",),
    "prediction": ("benchmark", "prediction"),
    "counterfactual": ("benchmark", "counterfactual"),
    "calibration": ("walkers", "calibrate"),
    "sweep": ("sweep",),
}
"""The older command of each experiment (``pingnav demo`` is ``pingnav experiment
demo``): the same command under two names."""


def _alias(path: tuple[str, ...]) -> click.Command:
    cmd: Any = cli
    for name in path:
        cmd = cmd.commands[name]
    return cmd


for _name, _path in ALIASES.items():
    experiment.add_command(_alias(_path), _name)
