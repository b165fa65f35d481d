"""``pingnav cohort``, ``pingnav data`` and ``pingnav sensing``: datasets and sensor models."""

from __future__ import annotations

import json
from pathlib import Path

import click

from pingnav.cli.common import (
    _default_data,
    _one_char,
    cli,
    cohort_options,
    count,
    shown,
    writes_file,
    writes_folder,
)
from pingnav.errors import PingnavError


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
@cohort_options
@click.option(
    "--repeats",
    type=count(100),
    default=None,
    help="Times each user walks the route sequence (1, 2, 3, 1, 2); default 1.",
)
@click.option(
    "--explore/--no-explore",
    default=False,
    show_default=True,
    help="Guide the walks by NavCog's rules explored around (words said early or late, "
    "dropped, added at random: pingnav.planning.exploring's defaults), so that a model "
    "can learn what an instruction does; default: NavCog's rules as they are.",
)
def cohort_generate(out: Path, seed: int, n_users: int, repeats: int | None, explore: bool) -> None:
    """Simulate the cohort: users from the study population walk the embedded building's
    routes (route1, route2, route3, then route1 and route2 again) under NavCog's rules
    (or, with --explore, the exploring guide around them) with the localizer in the loop;
    stored at 0.5 s (9 users: about 2.5 h, 18,600 samples).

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
    if explore:
        from pingnav.planning.exploring import ExploreConfig

        cfg = dataclasses.replace(cfg, explore=ExploreConfig())
    with tqdm(total=cfg.n_users * cfg.repeats * len(cfg.routes), unit="walk", disable=None) as bar:

        def tick(done: int, total: int) -> None:
            bar.update(done - bar.n)

        ds, metrics = generate_cohort(cfg, progress=tick)
    save_dataset(ds, out)
    write_json_atomic(out / "metrics.json", metrics)
    write_json_atomic(out / "config.json", plain(cfg))
    click.echo(json.dumps(metrics))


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
