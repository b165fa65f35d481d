"""Sweeps: one run of an experiment per point of a grid of settings (the paper appendix's
grid search of the LSTM, made real).

A grid maps setting names to values; its points are all their combinations, in the order
given. A point's settings are applied to the experiment's frozen config with
:func:`dataclasses.replace` (nested fields by dotted path: ``mpc.horizon_steps``). Names
are a kind's aliases or any field path of its config:

- ``prediction`` (:class:`~pingnav.experiments.prediction.PredictionConfig`): ``hidden``
  (``lstm_hidden``), ``layers`` (``lstm_layers``), ``lr`` (``lstm_lr``); the figure is the
  first model's end-point error at the longest horizon over all windows, ``epe_m``
  (lower is better);
- ``navigation`` (:class:`~pingnav.experiments.navigation.NavigationConfig`):
  ``horizon_steps`` (``mpc.horizon_steps``), ``n_candidates`` (``mpc.n_candidates``); the
  figure is the mean reward of ``ping`` (else of the last policy), higher is better. Each
  point trains its models again (:func:`~pingnav.experiments.navigation.run_navigation`).

One job per point, through any :class:`~pingnav.experiments.runner.FoldRunner` (the Ray
runner spreads the points over a cluster; inside a job the experiment runs its folds in
order). Resumable: a point writes ``points/<key>/metrics.json`` atomically as its last
step (the experiment's own outputs are in ``points/<key>/run/``), and a point whose
``metrics.json`` exists with the same config is not run again; one with another config is
an error (another sweep's folder).

Outputs in the sweep's folder:

- ``metrics.json``: ``kind``; ``figure`` (its key) and ``better`` (``lower``/``higher``);
  ``grid`` (name -> values, as resolved); ``points``: one per grid point, in grid order,
  each ``key``, ``settings`` (name -> value), ``figures`` (key -> number or null: the
  figure and its companions, e.g. ``lstm_reparam.20s.ade_m``, ``ping.arrival_rate``),
  ``reused`` (true when it was read back, not run); ``best`` (the key of the best point);
  ``ran``, ``reused`` (counts), ``seconds``;
- ``config.json``: ``kind``, ``grid``, ``base`` (the base config) and ``data`` (the
  dataset's description, for prediction);
- ``report.md``: the table of the points; ``sweep.png``: the figure against each setting.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pingnav.errors import PingnavError
from pingnav.experiments.contract import Progress
from pingnav.experiments.datasets import DataSource
from pingnav.experiments.runner import FoldRunner, LocalRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic, write_with
from pingnav.report.text import markdown_table


class SweepError(PingnavError):
    """A sweep cannot run as asked (a bad --grid item, a folder of another sweep)."""


@dataclass(frozen=True)
class SweepKind:
    """What a sweep of one experiment needs to know."""

    name: str
    """The experiment (``prediction``, ``navigation``)."""
    aliases: Mapping[str, str]
    """Short setting names -> field paths of the experiment's config."""
    better: str
    """Whether a ``lower`` or ``higher`` figure is better."""


KINDS: dict[str, SweepKind] = {
    "prediction": SweepKind(
        "prediction", {"hidden": "lstm_hidden", "layers": "lstm_layers", "lr": "lstm_lr"}, "lower"
    ),
    "navigation": SweepKind(
        "navigation",
        {"horizon_steps": "mpc.horizon_steps", "n_candidates": "mpc.n_candidates"},
        "higher",
    ),
}


# ---------------------------------------------------------------------------- the grid
def parse_grid(items: Sequence[str]) -> dict[str, list[str]]:
    """``["hidden=10,25", "lr=0.1"]`` -> ``{"hidden": ["10", "25"], "lr": ["0.1"]}``."""
    grid: dict[str, list[str]] = {}
    for item in items:
        name, sep, values = item.partition("=")
        name = name.strip()
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not name or not vals:
            raise SweepError("expected NAME=V1,V2,...", item=f"--grid {item}")
        if name in grid:
            raise SweepError(f"{name} is given twice", item=f"--grid {item}")
        if len(set(vals)) != len(vals):
            raise SweepError("a value is given twice", item=f"--grid {item}")
        grid[name] = vals
    if not grid:
        raise SweepError("give at least one setting", item="--grid")
    return grid


def _field_hint(cfg: Any, path: str) -> Any:
    """The type of the config field at the dotted ``path``; KeyError if there is none."""
    obj: Any = cfg
    parts = path.split(".")
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(obj) or part not in {
            f.name for f in dataclasses.fields(obj)
        }:
            raise KeyError(path)
        if i == len(parts) - 1:
            return typing.get_type_hints(type(obj))[part]
        obj = getattr(obj, part)
    raise KeyError(path)


_KINDS_OF_VALUE = {bool: "true or false", int: "an integer", float: "a number", str: "text"}


def _coerce(text: str, hint: Any) -> Any:
    """``text`` as a value of type ``hint`` (int, float, str, bool, or one of them | None)."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if text.lower() == "none" and type(None) in options:
        return None
    if not any(t in _KINDS_OF_VALUE for t in options):
        raise ValueError("this setting cannot be swept (only numbers, text and true/false)")
    for t in options:
        if t is bool:
            if text.lower() in ("true", "false"):
                return text.lower() == "true"
        elif t is int:
            try:
                return int(text)
            except ValueError:
                pass
        elif t is float:
            try:
                v = float(text)
            except ValueError:
                continue
            if math.isfinite(v):
                return v
        elif t is str:
            return text
    kinds = " or ".join(_KINDS_OF_VALUE[t] for t in options if t in _KINDS_OF_VALUE)
    raise ValueError(f"{text!r} is not {kinds}")


def replace_path(cfg: Any, path: str, value: Any) -> Any:
    """``cfg`` with the field at dotted ``path`` set to ``value`` (nested replace)."""
    head, _, rest = path.partition(".")
    if rest:
        return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})
    return dataclasses.replace(cfg, **{head: value})


def _checked(cfg: Any, settings: Mapping[str, Any], paths: Mapping[str, str], item: str) -> Any:
    try:
        for name, v in settings.items():
            cfg = replace_path(cfg, paths[name], v)
    except (PingnavError, ValueError, TypeError) as e:
        problem = e.problem if isinstance(e, PingnavError) else str(e)
        raise SweepError(problem, item=item) from None
    return cfg


def resolve_grid(kind: str, base: Any, raw: Mapping[str, Sequence[str]]) -> dict[str, list[Any]]:
    """The grid with typed values, every name and value checked against ``base`` (each
    value alone must give a valid config); errors name the ``--grid`` item."""
    k = _kind(kind)
    grid: dict[str, list[Any]] = {}
    for name, texts in raw.items():
        item = f"--grid {name}={','.join(texts)}"
        path = k.aliases.get(name, name)
        try:
            hint = _field_hint(base, path)
        except KeyError:
            known = ", ".join([*k.aliases, "or a field of the config"])
            raise SweepError(f"unknown setting {name!r} (known: {known})", item=item) from None
        try:
            values = [_coerce(t, hint) for t in texts]
        except ValueError as e:
            raise SweepError(str(e), item=item) from None
        if len({point_key({name: v}) for v in values}) != len(values):
            raise SweepError("two values are the same", item=item)
        for t, v in zip(texts, values, strict=True):
            _checked(base, {name: v}, {name: path}, f"--grid {name}={t}")
        grid[name] = values
    return grid


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, the last setting varying fastest."""
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def point_key(settings: Mapping[str, Any]) -> str:
    """A point's folder name: ``hidden=10,layers=1,lr=0.01``."""

    def text(v: Any) -> str:
        s = f"{v:g}" if isinstance(v, float) else str(v)
        return s.replace("/", "_").replace("\\", "_")

    return ",".join(f"{n}={text(v)}" for n, v in settings.items())


def _kind(kind: str) -> SweepKind:
    if kind not in KINDS:
        raise SweepError(f"unknown sweep {kind!r}; known: {', '.join(KINDS)}")
    return KINDS[kind]


# ---------------------------------------------------------------------------- one point
@dataclass
class PointTask:
    """One grid point to run (picklable for worker processes and Ray)."""

    kind: str
    key: str
    settings: dict[str, Any]
    config: Any
    """The experiment's config at this point."""
    record: dict[str, Any]
    """What identifies the point's result (config and data), as saved in its metrics.json."""
    folder: str
    """``points/<key>``."""
    data: Any = None
    """prediction: ``(TransitionSet, FloorPlan | None, dataset description)``."""


def _figures(kind: str, cfg: Any, m: Mapping[str, Any]) -> dict[str, float | None]:
    def num(v: Any) -> float | None:
        return None if v is None or not math.isfinite(float(v)) else float(v)

    out: dict[str, float | None] = {}
    if kind == "prediction":
        from pingnav.experiments.prediction import hkey

        keys = [hkey(h) for h in sorted(cfg.horizons_s, reverse=True)]
        for model in cfg.models:
            for k in keys:
                for q in ("epe_m", "ade_m"):
                    out[f"{model}.{k}s.{q}"] = num(m["results"][model][k]["all"][q])
    else:
        policies = sorted(cfg.policies, key=lambda p: p != figure_policy(cfg))
        for p in policies:
            for q in ("reward_mean", "large_deviations_mean", "arrival_rate", "on_path_fraction"):
                out[f"{p}.{q}"] = num(m["policies"][p][q])
    return out


def figure_policy(cfg: Any) -> str:
    """The navigation policy whose reward is a sweep's figure: ``ping``, else the last."""
    return "ping" if "ping" in cfg.policies else cfg.policies[-1]


def run_point(task: PointTask) -> dict[str, Any]:
    """Run the experiment at one point into ``folder/run`` and write ``folder/metrics.json``
    (its settings and figures) last; returns that record."""
    folder = Path(task.folder)
    inner = LocalRunner(1)  # the point is the job: its folds run in order, in this process
    if task.kind == "prediction":
        from pingnav.experiments.prediction import run_prediction

        ts, plan, info = task.data
        m = run_prediction(ts, plan, task.config, folder / "run", runner=inner, dataset_info=info)
    else:
        from pingnav.experiments.navigation import run_navigation

        m = run_navigation(task.config, folder / "run", runner=inner)
    point = {
        "key": task.key,
        "settings": plain(task.settings),
        "figures": _figures(task.kind, task.config, m),
        **task.record,
        "seconds": m.get("seconds"),
    }
    write_json_atomic(folder / "metrics.json", point)
    return point


# ---------------------------------------------------------------------------- the sweep
def run_sweep(
    kind: str,
    base: Any,
    grid: Mapping[str, Sequence[Any]],
    out_dir: str | Path,
    *,
    data: Any = None,
    runner: FoldRunner | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run every point of ``grid`` (typed, from :func:`resolve_grid`) not yet done in
    ``out_dir``, then write the sweep's outputs; returns its metrics (module docstring).

    ``data``: for ``prediction``, ``(TransitionSet, FloorPlan | None, description)``.
    ``runner``: runs one job per point (default: in this process, in order).
    """
    k = _kind(kind)
    t0 = time.perf_counter()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out} is a file, not a folder", item="--out")
    paths = {n: k.aliases.get(n, n) for n in grid}
    info = data[2] if kind == "prediction" and data is not None else None
    if kind == "prediction" and data is None:
        raise SweepError("a prediction sweep needs its data")
    points = grid_points(grid)
    tasks: list[PointTask] = []
    done: dict[str, dict[str, Any]] = {}
    for settings in points:
        key = point_key(settings)
        cfg = _checked(base, settings, paths, f"--grid point {key}")
        record = {"config": plain(cfg, nan_as_none=True), "data": plain(info, nan_as_none=True)}
        folder = out / "points" / key
        old = _read_point(folder / "metrics.json")
        if old is not None:
            if {"config": old.get("config"), "data": old.get("data")} != record:
                raise SweepError(
                    "holds this point of a sweep with other settings; give another --out "
                    "or remove the folder",
                    file=folder / "metrics.json",
                )
            done[key] = old
            continue
        tasks.append(PointTask(kind, key, dict(settings), cfg, record, str(folder), data))
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        out / "config.json",
        {
            "kind": kind,
            "grid": plain(dict(grid)),
            "base": plain(base, nan_as_none=True),
            "data": plain(info, nan_as_none=True),
        },
    )
    if kind == "navigation" and tasks:
        _warm_cohort(base)
    runner = runner or LocalRunner(1)
    ran = runner.map(run_point, tasks, progress=progress) if tasks else []
    fresh = {p["key"]: p for p in ran}
    rows = []
    for settings in points:
        key = point_key(settings)
        p = fresh.get(key) or done[key]
        rows.append(
            {"key": key, "settings": p["settings"], "figures": p["figures"], "reused": key in done}
        )
    figure = next(iter(rows[0]["figures"])) if rows else None
    m: dict[str, Any] = {
        "kind": kind,
        "figure": figure,
        "better": k.better,
        "grid": plain(dict(grid)),
        "points": rows,
        "best": _best(rows, figure, k.better),
        "ran": len(ran),
        "reused": len(done),
        "seconds": round(time.perf_counter() - t0, 2),
    }
    write_json_atomic(out / "metrics.json", m)
    write_text_atomic(out / "report.md", _report(m))
    write_with(out / "sweep.png", lambda p: _plot(m, p))
    return m


@dataclass(frozen=True)
class SweepConfig:
    """A sweep as one experiment: the kind, its base config, the grid and the data."""

    kind: str
    """The experiment swept (:data:`KINDS`: ``prediction``, ``navigation``)."""
    base: Any
    """The experiment's config every point starts from (``PredictionConfig``,
    ``NavigationConfig``)."""
    grid: tuple[str, ...]
    """The grid as given: ``NAME=V1,V2,...`` items (:func:`parse_grid`)."""
    data: DataSource | None = None
    """The dataset of a ``prediction`` sweep (None for ``navigation``)."""


def run(
    config: SweepConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Resolve the grid, load the data (prediction) and :func:`run_sweep` into
    ``out_dir``; returns its metrics. ``runner`` runs one job per point;
    ``progress("", done, total)``: the points."""
    typed = resolve_grid(config.kind, config.base, parse_grid(config.grid))
    data = None
    if config.kind == "prediction":
        if config.data is None:
            raise SweepError("a prediction sweep needs its data")
        from pingnav.dynamics.transitions import build_transitions
        from pingnav.experiments.prediction import spec_for

        ds, plan, info = config.data.load()
        data = (build_transitions(ds, spec_for(config.base, plan is not None), plan), plan, info)
    tick = None if progress is None else (lambda d, n: progress("", d, n))
    return run_sweep(
        config.kind, config.base, typed, out_dir, data=data, runner=runner, progress=tick
    )


def _read_point(path: Path) -> dict[str, Any] | None:
    try:
        v = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return v if isinstance(v, dict) and "figures" in v else None


def _warm_cohort(cfg: Any) -> None:
    """Generate (or find) the cohort the points' models learn from once, here, so that
    parallel points do not all generate it at once."""
    if set(cfg.policies) <= {"navcog"}:
        return
    from pingnav.cache import cached_cohort
    from pingnav.engine.cohort import CohortConfig

    n = cfg.cohort_users
    cached_cohort(CohortConfig(seed=cfg.cohort_seed, n_users=n, guide_dog_users=min(1, n - 1)))


def _best(rows: Sequence[Mapping[str, Any]], figure: str | None, better: str) -> str | None:
    scored = [
        (r["figures"][figure], r["key"])
        for r in rows
        if figure and r["figures"][figure] is not None
    ]
    if not scored:
        return None
    pick = min if better == "lower" else max
    return pick(scored, key=lambda s: s[0])[1]


def _report(m: Mapping[str, Any]) -> str:
    from pingnav.report import format_cell

    rows = m["points"]
    names = list(m["grid"])
    figs = list(rows[0]["figures"]) if rows else []
    lines = [
        f"# Sweep: {m['kind']}, {len(rows)} points",
        "",
        f"Figure: `{m['figure']}` ({m['better']} is better); best point: `{m['best']}`. "
        f"{m['ran']} points ran, {m['reused']} were read back from an earlier run.",
        "",
    ]
    cells = [[*(r["settings"][n] for n in names), *(r["figures"][f] for f in figs)] for r in rows]
    table = markdown_table([*names, *figs], cells, format_cell)
    for i, r in enumerate(rows):  # the best point's line: marked after the table's last bar
        if r["key"] == m["best"]:
            table[2 + i] += " **best**"
    lines += table
    return "\n".join(lines) + "\n"


def _plot(m: Mapping[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(m["grid"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.0 * len(names), 3.4), squeeze=False)
    figure = m["figure"]
    for ax, name in zip(axes[0], names, strict=True):
        values = m["grid"][name]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        pos = {str(v): i for i, v in enumerate(values)}
        best: dict[int, float] = {}
        for r in m["points"]:
            y = r["figures"].get(figure)
            if y is None:
                continue
            x = pos[str(r["settings"][name])]
            ax.plot(x, y, "o", color="tab:blue", alpha=0.5)
            pick = min if m["better"] == "lower" else max
            best[x] = pick(best.get(x, y), y)
        if best:
            xs = sorted(best)
            ax.plot(xs, [best[x] for x in xs], "-", color="tab:orange", label="best over the rest")
            ax.legend(fontsize=8)
        ax.set_xticks(range(len(values)))
        ax.set_xticklabels([f"{v:g}" if numeric else str(v) for v in values])
        ax.set_xlabel(name)
        ax.set_ylabel(figure)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{m['kind']} sweep: {figure} ({m['better']} is better) against each setting")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
