"""The ``pingnav`` command line. User errors print one line and exit with code 2."""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from pingnav import __version__
from pingnav.errors import PingnavError, os_error_message

SEED = click.IntRange(0, 2**63 - 1)
"""Seeds: numpy's SeedSequence takes non-negative integers."""
WORKERS = click.IntRange(1, 512)


def count(most: int) -> click.IntRange:
    """A count option: at least 1 and at most ``most`` (a guard against typos)."""
    return click.IntRange(1, most)


class Finite(click.ParamType):
    """A finite float in (lo, hi] (or (lo, hi) with ``max_open``): NaN and inf refused."""

    name = "float"

    def __init__(self, lo: float, hi: float, *, max_open: bool = False) -> None:
        self.lo, self.hi, self.max_open = lo, hi, max_open

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        import math

        try:
            v = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        close = ")" if self.max_open else "]"
        ok = math.isfinite(v) and v > self.lo and (v < self.hi if self.max_open else v <= self.hi)
        if not ok:
            self.fail(f"{value} is not in the range ({self.lo:g}, {self.hi:g}{close}", param, ctx)
        return v


MAP_HELP = (
    "MAP is a native pingnav .geojson, a HULOP MapService features file or folder "
    "(features.json with node_map.json), or a ROS map_server .yaml occupancy grid; "
    "'default' or nothing is the embedded default building."
)


def runner_options(f: Any) -> Any:
    """``--runner`` and ``--ray-address``: for every command that runs folds or trials."""
    f = click.option(
        "--ray-address",
        metavar="ADDR",
        default=None,
        help="With --runner ray: 'auto' (the cluster this machine joined with `ray start`) "
        "or ray://host:port (Ray Client); default: a new local Ray instance on this "
        "machine's CPUs.",
    )(f)
    return click.option(
        "--runner",
        "runner_kind",
        type=click.Choice(["local", "ray"]),
        default="local",
        show_default=True,
        help="Where folds and trials run: local worker processes (--workers) or Ray tasks.",
    )(f)


# ---------------------------------------------------------------------------- outputs
_FINAL: dict[Path, Path] = {}


def shown(out: Path) -> Path:
    """The folder the user named, for messages, while a run writes into its temporary
    sibling (see :func:`writes_folder`)."""
    return _FINAL.get(out, out)


def writes_folder(*, in_place: bool = False) -> Any:
    """The output-folder policy of a command with ``--out FOLDER`` (:func:`pingnav.fsio.
    output_dir`): adds ``--force``; the command runs with ``out`` set to an empty temporary
    sibling renamed over FOLDER when it succeeds (``in_place``: resumable runs write into
    FOLDER itself). With no ``--out`` given, nothing is wrapped."""

    def deco(f: Any) -> Any:
        import functools

        @functools.wraps(f)
        def wrapper(*args: Any, force: bool, **kw: Any) -> Any:
            from pingnav.fsio import output_dir

            if kw.get("out") is None:
                return f(*args, **kw)
            final = kw["out"]
            with output_dir(final, force=force, in_place=in_place) as tmp:
                kw["out"] = tmp
                _FINAL[tmp] = final
                try:
                    return f(*args, **kw)
                finally:
                    _FINAL.pop(tmp, None)

        return click.option(
            "--force",
            is_flag=True,
            help="Replace --out even when it is a non-empty folder pingnav did not make.",
        )(wrapper)

    return deco


def writes_file(f: Any) -> Any:
    """A command with ``--out FILE``: refuse a FILE that cannot be one before any work
    (a folder, or a path under a file); the file itself is written atomically."""
    import functools

    @functools.wraps(f)
    def wrapper(*args: Any, **kw: Any) -> Any:
        from pingnav.fsio import check_output_file

        check_output_file(kw["out"])
        return f(*args, **kw)

    return wrapper


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="pingnav")
def cli() -> None:
    """pingnav: personalized instructions for blind walkers in buildings (PING, CoRL 2018)."""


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
    names = None if stages is None else [x.strip() for x in stages.split(",") if x.strip()]
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _StageBars(unit="step") as tick,
    ):
        run_reproduce(cfg, out, progress=tick, stages=names, log=click.echo, runner=runner)


# ---------------------------------------------------------------------------- building
@cli.group()
def building() -> None:
    """Inspect, draw and convert building maps."""


@building.command("show")
@writes_file
@click.argument("map_spec", metavar="[MAP]", required=False, default="default")
@click.option(
    "--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="PNG or SVG file."
)
@click.option("--from", "start", help="Draw the route from this node, landmark or x,y,floor ...")
@click.option("--to", "goal", help="... to this one.")
@click.option(
    "--route", "route_name", help="A named route of the default building (route1, route2, route3)."
)
@click.option(
    "--floor",
    "floors",
    type=click.IntRange(-1000, 1000),
    multiple=True,
    help="Draw only this floor (repeatable).",
)
@click.option("--no-beacons", is_flag=True, help="Leave the BLE beacons out.")
@click.option("--strict", is_flag=True, help="HULOP maps: fail on the first inconsistency.")
def building_show(
    map_spec: str,
    out: Path,
    start: str | None,
    goal: str | None,
    route_name: str | None,
    floors: tuple[int, ...],
    no_beacons: bool,
    strict: bool,
) -> None:
    """Draw every floor of MAP (walls, graph, landmarks, beacons, optional route).

    \b
    MAP is a native pingnav .geojson, a HULOP features file or folder, or a
    map_server .yaml; 'default' or nothing is the embedded default building.
    """
    from pingnav.building.draw import draw_plan, save_figure
    from pingnav.building.io import load_map

    plan = load_map(map_spec, strict=strict)
    route = _route_for(plan, start, goal, route_name)
    for f in floors:
        if f not in plan.floors:
            raise PingnavError(
                f"floor {f} is not in the map (floors: {', '.join(map(str, plan.floors))})"
            )
    fig = draw_plan(plan, route, floors=list(floors) or None, show_beacons=not no_beacons)
    save_figure(fig, out)
    click.echo(f"wrote {out}")


@building.command("info")
@click.argument("map_spec", metavar="[MAP]", required=False, default="default")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON object.")
@click.option("--strict", is_flag=True, help="HULOP maps: fail on the first inconsistency.")
def building_info(map_spec: str, as_json: bool, strict: bool) -> None:
    """Summarize MAP: floors, graph, landmarks, beacons and what the import assumed.

    \b
    MAP is a native pingnav .geojson, a HULOP features file or folder, or a
    map_server .yaml; 'default' or nothing is the embedded default building.
    """
    from collections import Counter

    from pingnav.building.graph import disconnected_parts
    from pingnav.building.io import load_map

    plan = load_map(map_spec, strict=strict)
    parts = disconnected_parts(plan)
    walk_m = sum(lk.length_m for lk in plan.links.values() if not lk.is_connector)
    info = {
        "name": plan.name,
        "floors": list(plan.floors),
        "nodes": len(plan.nodes),
        "links": len(plan.links),
        "corridor_length_m": round(walk_m, 1),
        "connectors": dict(Counter(lk.kind.value for lk in plan.connectors())),
        "landmarks": dict(Counter(lm.type.value for lm in plan.landmarks)),
        "obstacles": len(plan.obstacles),
        "beacons": len(plan.beacons),
        "free_space_m2": {str(k): round(f.free_space.area, 1) for k, f in plan.floors.items()},
        "disconnected_parts": parts,
        "provenance": dict(plan.provenance),
    }
    if as_json:
        click.echo(json.dumps(info, indent=2, ensure_ascii=False))
        return
    for key, value in info.items():
        if key in ("provenance", "disconnected_parts"):
            continue
        click.echo(f"{key}: {value}")
    for w in parts:
        click.echo(f"disconnected: {w}")
    for w in plan.provenance.get("assumptions", []):
        if "dropped" in w:
            click.echo(f"import: {w}")
    for w in plan.provenance.get("import_warnings", []):
        click.echo(f"import warning: {w}")


@building.command("convert")
@writes_file
@click.argument("map_spec", metavar="MAP")
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Native .geojson to write.",
)
@click.option("--strict", is_flag=True, help="HULOP maps: fail on the first inconsistency.")
def building_convert(map_spec: str, out: Path, strict: bool) -> None:
    """Convert MAP to pingnav's native GeoJSON (local metres, typed properties).

    \b
    MAP is a native pingnav .geojson, a HULOP features file or folder, or a
    map_server .yaml; 'default' is the embedded default building.
    """
    from pingnav.building.io import load_map
    from pingnav.building.native import save_native

    plan = load_map(map_spec, strict=strict)
    save_native(plan, out)
    click.echo(f"wrote {out}")


# ---------------------------------------------------------------------------- route
@cli.command()
@click.argument("map_spec", metavar="[MAP]", required=False, default="default")
@click.option(
    "--from",
    "start",
    help="Start: a node id, landmark id or name, or x,y,floor (x,y on one floor).",
)
@click.option("--to", "goal", help="Goal, in the same forms.")
@click.option(
    "--route", "route_name", help="A named route of the default building (route1, route2, route3)."
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print a JSON object (length_m, floors, nodes, turns, ...).",
)
@click.option("--strict", is_flag=True, help="HULOP maps: fail on the first inconsistency.")
def route(
    map_spec: str,
    start: str | None,
    goal: str | None,
    route_name: str | None,
    as_json: bool,
    strict: bool,
) -> None:
    """Plan a route on MAP and print it turn by turn.

    \b
    MAP is a native pingnav .geojson, a HULOP features file or folder, or a
    map_server .yaml; 'default' or nothing is the embedded default building.
    """
    from pingnav.building.io import load_map
    from pingnav.building.route import describe

    plan = load_map(map_spec, strict=strict)
    r = _route_for(plan, start, goal, route_name)
    if r is None:
        raise click.UsageError("give --from and --to, or --route")
    if as_json:
        click.echo(json.dumps(r.to_json(), indent=2, ensure_ascii=False))
        return
    click.echo(f"{r.start.spec} -> {r.goal.spec}: {r.length_m:.1f} m, floors {_floors(r.floors)}")
    for t in r.turns:
        click.echo(
            f"  at {t.at_m:6.1f} m: {t.kind.value} {t.direction} "
            f"({t.angle_deg:+.0f} deg) at {t.node or 'a bend'}"
        )
    for fc in r.floor_changes:
        click.echo(
            f"  at {fc.at_m:6.1f} m: {fc.via.value} from floor {fc.from_floor} to {fc.to_floor}"
        )
    click.echo("instructions:")
    for line in describe(r):
        click.echo(f"  {line}")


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
@click.option(
    "--map",
    "map_spec",
    default=None,
    metavar="MAP",
    help="Walk on this map (as `pingnav route` reads maps) from --from to --to; a map "
    "without beacons gets them on its corridor walls every 10 m.",
)
@click.option(
    "--from", "start", default=None, help="Route start (with --map, or instead of --route)."
)
@click.option("--to", "goal", default=None, help="Route goal.")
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


# ---------------------------------------------------------------------------- cohort
@cli.group()
def cohort() -> None:
    """The simulated cohort, a dataset like the paper's study."""


@cohort.command("generate")
@writes_folder()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Dataset folder to write.",
)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Root seed of the cohort.")
@click.option(
    "--users",
    "n_users",
    type=count(10_000),
    default=9,
    show_default=True,
    help="Number of users (one guide-dog user among them).",
)
@click.option(
    "--repeats",
    type=count(100),
    default=None,
    help="Times each user walks the route sequence (1, 2, 3, 1, 2); default 1.",
)
def cohort_generate(out: Path, seed: int, n_users: int, repeats: int | None) -> None:
    """Simulate the cohort: users from the study population walk the embedded building's
    routes (route1, route2, route3, then route1 and route2 again) under NavCog's rules
    with the localizer in the loop; stored at 0.5 s (9 users: about 2.5 h, 18,600 samples).

    Writes the dataset (OUT/manifest.json, samples.parquet, instructions.parquet) and
    OUT/metrics.json (n_users, n_walks, duration_s, n_samples,
    localization_error_mean_m, arrival_rate) and OUT/config.json.
    """
    import dataclasses

    from tqdm import tqdm

    from pingnav.data.schema import save_dataset
    from pingnav.engine.cohort import CohortConfig, generate_cohort
    from pingnav.fsio import plain, write_json_atomic

    cfg = CohortConfig(seed=seed, n_users=n_users, guide_dog_users=1 if n_users >= 2 else 0)
    if repeats is not None:
        cfg = dataclasses.replace(cfg, repeats=repeats)
    with tqdm(total=cfg.n_users * cfg.repeats * len(cfg.routes), unit="walk", disable=None) as bar:

        def tick(done: int, total: int) -> None:
            bar.update(done - bar.n)

        ds, metrics = generate_cohort(cfg, progress=tick)
    save_dataset(ds, out)
    write_json_atomic(out / "metrics.json", metrics)
    write_json_atomic(out / "config.json", plain(cfg))
    click.echo(json.dumps(metrics))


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

    from pingnav.dynamics.transitions import build_transitions
    from pingnav.experiments.datasets import open_dataset
    from pingnav.experiments.prediction import PredictionConfig, run_prediction, spec_for
    from pingnav.experiments.runner import make_runner

    base = PredictionConfig.standard() if protocol == "standard" else PredictionConfig()
    cfg = dataclasses.replace(base, seed=seed, workers=workers)
    if models is not None:
        names = tuple(m.strip() for m in models.split(",") if m.strip())
        cfg = dataclasses.replace(cfg, models=names)
    if quick:
        cfg = cfg.quick()
    if updates is not None:
        cfg = dataclasses.replace(cfg, lstm_updates=updates)
    if protocol == "standard" and dataset != "ethucy":
        raise click.BadParameter("the standard protocol is for 'ethucy'", param_hint="--protocol")
    ds, plan, info = open_dataset(dataset, _default_data(), seed=seed)
    spec = spec_for(cfg, plan is not None)
    ts = build_transitions(ds, spec, plan)
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _count_bar("fold") as tick,
    ):
        run_prediction(ts, plan, cfg, out, runner=runner, progress=tick, dataset_info=info)
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"outputs in {shown(out)}")


# ---------------------------------------------------------------------------- experiment
@cli.group()
def experiment() -> None:
    """The paper's experiments."""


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

    from pingnav.dynamics.spec import FeatureSpec
    from pingnav.dynamics.transitions import build_transitions
    from pingnav.experiments.adaptation import AdaptationConfig, run_adaptation
    from pingnav.experiments.datasets import open_dataset
    from pingnav.experiments.runner import make_runner

    cfg = AdaptationConfig(seed=seed, workers=workers)
    if schemes is not None:
        cfg = dataclasses.replace(
            cfg, schemes=tuple(x.strip() for x in schemes.split(",") if x.strip())
        )
    if quick:
        cfg = cfg.quick()
    ds, plan, info = open_dataset(dataset, _default_data(), seed=seed, weallwalk_groups=("WC",))
    spec = FeatureSpec(surroundings="obstacles" if plan is not None else "none")
    ts = build_transitions(ds, spec, plan)
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _StageBars(unit="fold") as tick,
    ):
        run_adaptation(ts, plan, cfg, out, runner=runner, progress=tick, dataset_info=info)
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
    "--map",
    "map_spec",
    default=None,
    metavar="MAP",
    help="The building (as `pingnav route` reads maps; default: the embedded one). "
    "A map without beacons gets them on its corridor walls every 10 m.",
)
@click.option("--from", "start", default=None, help="Start of the one route to walk.")
@click.option("--to", "goal", default=None, help="Goal of the one route to walk.")
@click.option(
    "--routes",
    default=None,
    metavar="A:B[,C:D...]",
    help="Routes walked in turn by the walkers (node ids or landmark names; "
    "use --from/--to for an x,y,floor point).",
)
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

    try:
        mpc = MPCConfig(horizon_steps=horizon, n_candidates=candidates)
    except ValueError as e:
        raise click.BadParameter(str(e), param_hint="--horizon/--candidates") from None
    cfg = NavigationConfig(
        trials=trials,
        seed=seed,
        workers=workers,
        model_updates=updates,
        mpc=mpc,
        batch=batch,
        map=map_spec,
        routes=_route_ends(start, goal, routes),
    )
    if policies is not None:
        cfg = dataclasses.replace(
            cfg, policies=tuple(x.strip() for x in policies.split(",") if x.strip())
        )
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _StageBars(unit="it") as tick,
    ):
        run_navigation(cfg, out, runner=runner, progress=tick)
    click.echo((out / "report.md").read_text(encoding="utf-8"))
    click.echo(f"outputs in {shown(out)}")


def _route_ends(
    start: str | None, goal: str | None, routes: str | None
) -> tuple[tuple[str, str], ...]:
    """The route ends of ``--from/--to`` or ``--routes A:B[,C:D...]`` (empty: none)."""
    if (start is None) != (goal is None):
        raise click.BadParameter("give both --from and --to", param_hint="--from/--to")
    if start is not None and routes is not None:
        raise click.BadParameter("give --from/--to or --routes, not both", param_hint="--routes")
    if start is not None and goal is not None:
        return ((start, goal),)
    if routes is None:
        return ()
    out = []
    for item in routes.split(","):
        a, sep, b = item.strip().partition(":")
        if not sep or not a or not b:
            raise click.BadParameter(f"{item!r} is not START:GOAL", param_hint="--routes")
        out.append((a, b))
    return tuple(out)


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


def _run_sweep(kind: str, base: Any, grid: tuple[str, ...], out: Path, runner_kind: str,
               ray_address: str | None, workers: int, data: Any = None) -> None:  # fmt: skip

    from pingnav.experiments.runner import make_runner
    from pingnav.experiments.sweep import parse_grid, resolve_grid, run_sweep

    typed = resolve_grid(kind, base, parse_grid(grid))
    with (
        make_runner(runner_kind, workers=workers, address=ray_address) as runner,
        _count_bar("point") as tick,
    ):
        m = run_sweep(kind, base, typed, out, data=data, runner=runner, progress=tick)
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

    from pingnav.dynamics.transitions import build_transitions
    from pingnav.experiments.datasets import open_dataset
    from pingnav.experiments.prediction import PredictionConfig, spec_for

    names = tuple(m.strip() for m in models.split(",") if m.strip())
    base = PredictionConfig(models=names, seed=seed, workers=1, max_folds=folds)
    if updates is not None:
        base = dataclasses.replace(base, lstm_updates=updates)
    ds, plan, info = open_dataset(dataset, _default_data(), seed=seed)
    ts = build_transitions(ds, spec_for(base, plan is not None), plan)
    _run_sweep("prediction", base, grid, out, runner_kind, ray_address, workers, (ts, plan, info))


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
        names = tuple(x.strip() for x in policies.split(",") if x.strip())
        base = dataclasses.replace(base, policies=names)
    _run_sweep("navigation", base, grid, out, runner_kind, ray_address, workers)


@contextlib.contextmanager
def _count_bar(unit: str) -> Iterator[Any]:
    """A tqdm bar; yields the ``progress(done, total)`` callback of a runner's map."""
    from tqdm import tqdm

    with tqdm(total=None, unit=unit, disable=None) as bar:

        def tick(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        yield tick


class _StageBars:
    """One tqdm bar per named stage of a long run; ``with _StageBars() as tick:`` gives
    the ``progress(stage, done, total)`` callback, and every bar is closed on exit."""

    def __init__(self, unit: str = "it") -> None:
        self.unit = unit
        self.bars: dict[str, Any] = {}

    def __enter__(self) -> Any:
        return self.tick

    def __exit__(self, *exc: object) -> None:
        for bar in self.bars.values():
            bar.close()

    def tick(self, stage: str, done: int, total: int) -> None:
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(total=total, desc=stage, unit=self.unit, disable=None)
        bar.update(done - bar.n)


# ---------------------------------------------------------------------------- walkers
def _default_data(*parts: str) -> Path:
    import os

    root = os.environ.get("PINGNAV_SHARED_DATA")
    return Path(root).joinpath(*parts) if root else Path("..", "shared", "data", *parts)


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


# ---------------------------------------------------------------------------- sensing
@cli.group()
def sensing() -> None:
    """The localizer's sensor models."""


@sensing.command("fit-ble")
@writes_folder()
@click.argument("mapdata", type=click.Path(dir_okay=False, path_type=Path), required=False)
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path), help="Folder for metrics.json."
)
def sensing_fit_ble(mapdata: Path | None, out: Path | None) -> None:
    """Fit the log-distance BLE path-loss model to real scans (HULOP mapdata.json: beacon
    positions and RSSI samples at known points). Default MAPDATA: the HULOP sample site in
    the shared data."""
    from pingnav.fsio import write_json_atomic
    from pingnav.sensing.fit import fit_path_loss, load_hulop_scans

    path = mapdata or _default_data(
        "maps", "hulop-sample", "FilesForMapService", "location", "mapdata.json"
    )
    beacons, samples = load_hulop_scans(path)
    fit = fit_path_loss(beacons, samples).to_json()
    fit["source"] = str(path)
    click.echo(json.dumps(fit, indent=2))
    if out is not None:
        write_json_atomic(out / "metrics.json", fit)


# ---------------------------------------------------------------------------- data
@cli.group()
def data() -> None:
    """Trajectory datasets: import real data into pingnav's dataset format."""


@data.command("import")
@writes_folder()
@click.argument("kind", type=click.Choice(["pingmat", "ethucy", "weallwalk", "csv"]))
@click.argument("src", type=click.Path(path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Dataset folder to write.",
)
@click.option("--files", help="ethucy: comma-separated file stems (default: every .txt in SRC).")
@click.option("--subjects", help="weallwalk: comma-separated subject numbers (default: all).")
@click.option(
    "--groups",
    default="WC,NA",
    show_default=True,
    help="weallwalk: WC (long cane), NA (sighted) and/or GD (guide dog).",
)
@click.option(
    "--columns",
    default="t,person,x,y",
    show_default=True,
    help="csv: the columns in order (t, person, x, y, heading, floor, - to skip).",
)
@click.option(
    "--delimiter",
    default=",",
    show_default=True,
    callback=lambda _c, _p, v: _one_char(v, "--delimiter"),
    help="csv: field delimiter (one character).",
)
@click.option(
    "--units",
    default="m",
    show_default=True,
    type=click.Choice(["m", "cm", "mm", "ft"]),
    help="csv: position unit.",
)
@click.option(
    "--time-units",
    default="s",
    show_default=True,
    type=click.Choice(["s", "ms"]),
    help="csv: time unit.",
)
@click.option(
    "--heading-units",
    default="rad",
    show_default=True,
    type=click.Choice(["rad", "deg"]),
    help="csv: heading unit.",
)
def data_import(
    kind: str,
    src: Path,
    out: Path,
    files: str | None,
    subjects: str | None,
    groups: str,
    columns: str,
    delimiter: str,
    units: str,
    time_units: str,
    heading_units: str,
) -> None:
    """Import SRC, a dataset of KIND, into the dataset folder OUT.

    \b
    pingmat:   a data.mat in the layout of the paper's data release (contextdata,
               trajdata with gt*/log* fields and instructions).
    ethucy:    a folder of ETH/UCY 4-column files (frame, pedestrian, x, y), one
               user per track, the standard leave-one-scene-out splits kept.
    weallwalk: the WeAllWalk folder (xml/ + sensor/): dead-reckoned walks of blind
               cane users and sighted walkers, turn segments as turn instructions.
    csv:       a table of timestamped positions, one walk per person.
    """
    from pingnav.data.importers import import_csv, import_ethucy, import_weallwalk
    from pingnav.data.pingmat import import_pingmat
    from pingnav.data.schema import save_dataset

    if kind == "pingmat":
        ds = import_pingmat(src)
    elif kind == "ethucy":
        ds = import_ethucy(src, [f.strip() for f in files.split(",")] if files else None)
    elif kind == "weallwalk":
        try:
            subs = [int(v) for v in subjects.split(",")] if subjects else None
        except ValueError:
            raise click.BadParameter("comma-separated integers", param_hint="--subjects") from None
        ds = import_weallwalk(src, subjects=subs, groups=[g.strip() for g in groups.split(",")])
    else:
        ds = import_csv(
            src,
            columns=[c.strip() for c in columns.split(",")],
            delimiter=delimiter,
            units=units,
            time_units=time_units,
            heading_units=heading_units,
        )
    if not ds.walks:
        raise PingnavError(f"the {kind} import yields no walks: nothing to write", file=src)
    save_dataset(ds, out)
    click.echo(
        f"wrote {shown(out)}: {len(ds.users)} users, {len(ds.walks)} walks, {ds.n_samples} samples"
    )


@data.command("export")
@writes_file
@click.argument("kind", type=click.Choice(["pingmat"]))
@click.argument("dataset", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="File to write (.mat).",
)
def data_export(kind: str, dataset: Path, out: Path) -> None:
    """Export DATASET (a pingnav dataset folder) as KIND.

    \b
    pingmat: a data.mat in the layout of the paper's data release, so that a generated
             cohort round-trips and tools written for the original data run on it.
    """
    from pingnav.data.pingmat import export_pingmat
    from pingnav.data.schema import load_dataset

    ds = load_dataset(dataset)
    export_pingmat(ds, out)
    click.echo(f"wrote {out}: {len(ds.users)} participants, {len(ds.walks)} walks")


def _one_char(value: str, option: str) -> str:
    if len(value) != 1:
        raise click.BadParameter(f"{value!r} is not one character", param_hint=f"'{option}'")
    return value


def _floors(floors: tuple[int, ...]) -> str:
    return " -> ".join(map(str, floors))


def _route_for(plan: Any, start: str | None, goal: str | None, route_name: str | None) -> Any:
    from pingnav.building.route import plan_route

    if route_name is not None:
        if start or goal:
            raise click.UsageError("give either --route or --from/--to, not both")
        named = plan.provenance.get("routes", {})
        if route_name not in named:
            known = ", ".join(sorted(named)) or "none"
            raise PingnavError(
                f"map {plan.name!r} has no route named {route_name!r} (known: {known})"
            )
        start, goal = named[route_name]
    if (start is None) != (goal is None):
        raise click.UsageError("give both --from and --to")
    if start is None or goal is None:
        return None
    return plan_route(plan, start, goal)


def _one_line(text: str) -> str:
    return " ".join(line.strip() for line in text.splitlines() if line.strip())


# ---------------------------------------------------------------------------- service
from pingnav.service import cli as _service  # noqa: E402

cli.add_command(_service.serve)
cli.add_command(_service.client)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI; a user error prints one line and returns 2."""
    try:
        cli.main(args=argv, prog_name="pingnav", standalone_mode=False)
    except PingnavError as e:
        click.echo(f"pingnav: error: {_one_line(str(e))}", err=True)
        return 2
    except OSError as e:  # the one place file-system errors become a message
        click.echo(f"pingnav: error: {os_error_message(e)}", err=True)
        return 2
    except click.UsageError as e:
        where = f" (see {e.ctx.command_path} --help)" if e.ctx is not None else ""
        click.echo(f"pingnav: error: {_one_line(e.format_message())}{where}", err=True)
        return e.exit_code
    except click.ClickException as e:
        click.echo(f"pingnav: error: {_one_line(e.format_message())}", err=True)
        return e.exit_code
    except click.exceptions.Abort as e:
        if isinstance(e.__cause__, KeyboardInterrupt):  # click turns Ctrl-C into Abort
            click.echo("interrupted", err=True)
            return 130
        click.echo("aborted", err=True)
        return 1
    except click.exceptions.Exit as e:
        return e.exit_code
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
