"""What every command of the ``pingnav`` command line shares: the ``cli`` group, option
types and decorators, the output-folder policy, progress bars and small parsers."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from pingnav import __version__
from pingnav.errors import PingnavError

SEED = click.IntRange(0, 2**63 - 1)
"""Seeds: numpy's SeedSequence takes non-negative integers."""
WORKERS = click.IntRange(1, 512)


def comma_list(value: str) -> tuple[str, ...]:
    """The items of a comma-separated option value, stripped, empty ones left out."""
    return tuple(x.strip() for x in value.split(",") if x.strip())


def count(most: int) -> click.IntRange:
    """A count option: at least 1 and at most ``most`` (a guard against typos)."""
    return click.IntRange(1, most)


class Finite(click.ParamType):
    """A finite float in (lo, hi] (or (lo, hi) with ``max_open``, [lo, hi] with
    ``min_closed``): NaN and inf refused."""

    name = "float"

    def __init__(
        self, lo: float, hi: float, *, max_open: bool = False, min_closed: bool = False
    ) -> None:
        self.lo, self.hi, self.max_open, self.min_closed = lo, hi, max_open, min_closed

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        import math

        try:
            v = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        close = ")" if self.max_open else "]"
        opening = "[" if self.min_closed else "("
        above = v >= self.lo if self.min_closed else v > self.lo
        ok = math.isfinite(v) and above and (v < self.hi if self.max_open else v <= self.hi)
        if not ok:
            self.fail(
                f"{value} is not in the range {opening}{self.lo:g}, {self.hi:g}{close}", param, ctx
            )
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


def cohort_options(f: Any) -> Any:
    """``--seed`` and ``--users`` of a simulated cohort (one guide-dog user among them)."""
    f = click.option(
        "--users",
        "n_users",
        type=count(10_000),
        default=9,
        show_default=True,
        help="Number of users (one guide-dog user among them).",
    )(f)
    return click.option(
        "--seed", type=SEED, default=0, show_default=True, help="Root seed of the cohort."
    )(f)


def route_options(*, routes: bool = False) -> Any:
    """``--map``, ``--from`` and ``--to`` (and ``--routes`` with ``routes``): the building
    and the route ends of every command that walks somewhere; the command gets them as
    ``map_spec``, ``start``, ``goal`` (and ``routes``), checked by :func:`_route_ends`."""

    def deco(f: Any) -> Any:
        if routes:
            f = click.option(
                "--routes",
                default=None,
                metavar="A:B[,C:D...]",
                help="Routes walked in turn by the walkers (node ids or landmark names; "
                "use --from/--to for an x,y,floor point).",
            )(f)
        f = click.option("--to", "goal", default=None, help="Route goal, in the same forms.")(f)
        f = click.option(
            "--from",
            "start",
            default=None,
            help="Route start: a node id, landmark id or name, or x,y,floor (with --to).",
        )(f)
        return click.option(
            "--map",
            "map_spec",
            default=None,
            metavar="MAP",
            help="The building (as `pingnav route` reads maps; default: the embedded one), "
            "walked from --from to --to. A map without beacons gets them on its corridor "
            "walls every 10 m.",
        )(f)

    return deco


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
