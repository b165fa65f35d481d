"""``pingnav sweep``: grid searches over an experiment's settings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from pingnav.cli.common import (
    SEED,
    WORKERS,
    _count_bar,
    _default_data,
    cli,
    comma_list,
    count,
    runner_options,
    shown,
    writes_folder,
)


# ---------------------------------------------------------------------------- sweep
@cli.group()
def sweep() -> None:
    """Grid searches: one run of an experiment per point of a grid of settings."""


GRID_HELP = (
    "A setting and its values, NAME=V1,V2,... (repeat for more settings; every combination "
    "is a point). NAME is a short name ({aliases}) or a field of the experiment's config "
    "(dotted for nested fields)."
)


def _sweep_options(aliases: str) -> Any:
    """--grid (with the kind's short names), --out and --workers of a sweep command."""

    def deco(f: Any) -> Any:
        return click.option(
            "--grid", "grid", multiple=True, required=True, help=GRID_HELP.format(aliases=aliases)
        )(_sweep_out(f))

    return deco


def _sweep_out(f: Any) -> Any:
    f = click.option(
        "--out",
        type=click.Path(file_okay=False, path_type=Path),
        required=True,
        help="Folder for points/<key>/, metrics.json, config.json, report.md, sweep.png; "
        "points already there are not run again.",
    )(f)
    return click.option(
        "--workers", type=WORKERS, default=2, show_default=True, help="Points run at once (local)."
    )(f)


def _run_sweep(
    kind: str,
    base: Any,
    grid: tuple[str, ...],
    out: Path,
    runner_kind: str,
    ray_address: str | None,
    workers: int,
    data: Any = None,
) -> None:
    from pingnav.experiments import sweep as experiment
    from pingnav.experiments.runner import make_runner

    cfg = experiment.SweepConfig(kind, base, grid, data)
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _count_bar("point") as tick,
    ):
        m = experiment.run(cfg, out, runner=runner, progress=lambda _part, d, n: tick(d, n))
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"{m['ran']} points ran, {m['reused']} reused; outputs in {shown(out)}")


@sweep.command("prediction")
@writes_folder(in_place=True)
@click.argument("dataset")
@_sweep_options("hidden, layers, lr")
@click.option(
    "--models",
    default="lstm_reparam",
    show_default=True,
    help="Comma-separated models run at every point; the figure is the first one's.",
)
@click.option(
    "--updates",
    type=count(1_000_000),
    default=None,
    help="SGD updates per LSTM fit (default 1500).",
)
@click.option(
    "--folds", type=count(100_000), default=None, help="Run only the first folds (tests)."
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed.")
@runner_options
def sweep_prediction(
    dataset: str,
    grid: tuple[str, ...],
    out: Path,
    workers: int,
    models: str,
    updates: int | None,
    folds: int | None,
    seed: int,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """The prediction benchmark (leave one user out) at every point of the grid, as the
    paper's appendix searched the LSTM: --grid hidden=10,25,50,100,200 --grid
    layers=1,2,3,4 --grid lr=1,0.1,0.01,0.001,0.0001,0.00001. The figure is the end-point
    error at the longest horizon (20 s). DATASET as for `pingnav benchmark prediction`.
    """
    import dataclasses

    from pingnav.experiments.datasets import DataSource
    from pingnav.experiments.prediction import PredictionConfig

    names = comma_list(models)
    base = PredictionConfig(models=names, seed=seed, workers=1, max_folds=folds)
    if updates is not None:
        base = dataclasses.replace(base, lstm_updates=updates)
    data = DataSource(dataset, _default_data(), seed=seed)
    _run_sweep("prediction", base, grid, out, runner_kind, ray_address, workers, data)


@sweep.command("navigation")
@writes_folder(in_place=True)
@_sweep_options("horizon_steps, n_candidates")
@click.option(
    "--trials", type=count(100_000), default=100, show_default=True, help="Walkers per point."
)
@click.option(
    "--policies",
    default=None,
    help="Comma-separated policies (default: navcog,mpc_agnostic,ping; also "
    "navcog_tuned, oracle_timing, mpc_oracle).",
)
@click.option(
    "--model-updates",
    type=count(1_000_000),
    default=1500,
    show_default=True,
    help="SGD updates of the person-agnostic model and of each expert.",
)
@click.option(
    "--cohort-users", type=count(10_000), default=9, show_default=True, help="Users of the cohort."
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed of the trials.")
@runner_options
def sweep_navigation(
    grid: tuple[str, ...],
    out: Path,
    workers: int,
    trials: int,
    policies: str | None,
    model_updates: int,
    cohort_users: int,
    seed: int,
    runner_kind: str,
    ray_address: str | None,
) -> None:
    """The navigation evaluation at every point of the grid, e.g. --grid
    horizon_steps=10,20,40 --grid n_candidates=64,128,256. The figure is PING's mean
    reward. Each point trains its models again.
    """
    import dataclasses

    from pingnav.experiments.navigation import NavigationConfig

    base = NavigationConfig(
        trials=trials, seed=seed, workers=1, model_updates=model_updates, cohort_users=cohort_users
    )
    if policies is not None:
        names = comma_list(policies)
        base = dataclasses.replace(base, policies=names)
    _run_sweep("navigation", base, grid, out, runner_kind, ray_address, workers)
