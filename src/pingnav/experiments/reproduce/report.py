"""The reproduction's report: ``report.html``, ``report.md`` and ``metrics.json`` of the
output folder, built from the stages' files only (``docs/reproduce.md``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pingnav.experiments.datasets import DataSource
from pingnav.experiments.reproduce.paper import FIGURE_TEXT, FIGURES, Row
from pingnav.experiments.reproduce.stages import STAGE_REGISTRY, ReproduceConfig
from pingnav.fsio import plain, write_json_atomic, write_text_atomic
from pingnav.report.text import markdown_table

__all__ = ["build_report", "read_json", "stage_state"]

_TITLE = "PING (CoRL 2018) reproduced"


def read_json(path: Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None (absent, unreadable, not an object)."""
    try:
        v = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return v if isinstance(v, dict) else None


def stage_state(out: Path, name: str, key: str) -> tuple[str, dict[str, Any] | None]:
    """``done``, ``skipped`` (with the same key) or ``absent``, and the stage.json."""
    folder = out / name
    info = read_json(folder / "stage.json")
    if info is None or info.get("key") != key:
        return "absent", None
    if info.get("skipped"):
        return "skipped", info
    if (folder / "metrics.json").is_file():
        return "done", info
    return "absent", None


def _settings(config: Any) -> str:
    """The few settings of a stage that decide how close to the paper it can come."""
    parts: list[str] = []
    data = getattr(config, "data", None)
    if isinstance(data, DataSource):
        parts.append(data.name)
        if data.cohort is not None:
            parts.append(f"{data.cohort.n_users} users")
        if data.name == "weallwalk" and data.groups:
            parts.append("+".join(data.groups))
    elif hasattr(config, "cohort"):  # the cohort itself
        parts += ["cohort", f"{config.cohort.n_users} users"]
    e = getattr(config, "prediction", None) or getattr(config, "adaptation", None) or config
    if hasattr(e, "lstm_updates"):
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


def _in_unit(v: Any, unit: str, gap: bool = False) -> Any:
    """A table cell of a number in ``unit``: shares and changes as percentages (gaps in
    percentage points), other numbers as they are."""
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


def _figure_rows(ms: dict[str, Any]) -> dict[str, list[Row]]:
    """Every figure's rows, read from the stages that have metrics, in stage order."""
    figures: dict[str, list[Row]] = {fid: [] for fid in FIGURES}
    for name, stage in STAGE_REGISTRY.items():
        if name not in ms:
            continue
        for spec in stage.feeds:
            if spec.figure in figures:
                figures[spec.figure] += spec.rows(name, stage.label, ms[name])
    return figures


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
    records = {n: s.record(cfg) for n, s in STAGE_REGISTRY.items()}
    status = dict(status or {})
    ms: dict[str, Any] = {}
    stages: dict[str, Any] = {}
    for name in STAGE_REGISTRY:
        key = cache_key(name, records[name])
        state, info = stage_state(out, name, key)
        st = status.get(name)
        if state == "done":
            st = st if st in ("ran", "reused") else "reused"
            m = read_json(out / name / "metrics.json")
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
    figures = _figure_rows(ms)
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
            _settings(records[n]["config"]),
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
        *markdown_table(
            ["stage", "status", "seconds", "settings", "skipped because"], stage_rows, _md_cell
        ),
    ]
    for fid, title in FIGURES.items():
        items: list[Any] = [Text(FIGURE_TEXT[fid])]
        md += ["", f"## {title}", "", FIGURE_TEXT[fid], ""]
        feeding = [
            (n, st, spec)
            for n, st in STAGE_REGISTRY.items()
            for spec in st.feeds
            if spec.figure == fid
        ]
        missing = []
        for st in dict.fromkeys(n for n, _, _ in feeding):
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
                _in_unit(r["paper"], r["unit"]),
                _in_unit(r["measured"], r["unit"]),
                _in_unit(r["gap"], r["unit"], gap=True),
                r["unit"],
                r["stage"],
                r["note"],
            ]
            for r in rows
        ]
        if not cells:
            cells = [["(no stage of this figure has finished)", None, None, None, "", "", ""]]
        items.append(Table(header, cells, caption=f"{title}: paper, measured and gap"))
        md += markdown_table(header, cells, _md_cell)
        for st, stage, spec in feeding:
            for png, text in spec.pngs:
                caption = text.replace("{label}", stage.label)
                path = out / st / png
                if st in ms and path.is_file():
                    items.append(Figure(path, caption=f"{caption} ({st})", alt=caption))
                    md += ["", f"![{caption} ({st})]({st}/{png})"]
        sections.append(Section(title, items, id=fid))

    run = read_json(out / "run.json") or {}
    meta = {k: v for k, v in run.items() if k != "config"}
    meta["config"] = "config.json"
    sub = f"{mode} run, seed {cfg.seed}; every stage's outputs in its own folder"
    write_html(out / "report.html", _TITLE, sections, subtitle=sub, meta=meta)
    write_text_atomic(out / "report.md", "\n".join(md) + "\n")
    write_json_atomic(out / "metrics.json", plain(metrics, nan_as_none=True))
    return metrics
