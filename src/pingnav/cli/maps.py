"""``pingnav building`` and ``pingnav route``: maps and routes."""

from __future__ import annotations

import json
from pathlib import Path

import click

from pingnav.cli.common import (
    _floors,
    _route_for,
    cli,
    writes_file,
)
from pingnav.errors import PingnavError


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
