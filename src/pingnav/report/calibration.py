"""The calibration experiment's outputs: its markdown report and its figure.

Both take what :func:`pingnav.experiments.calibration.run` computed: the ``metrics.json``
dict, the resolved configuration as plain data, and for the figure the per-person
statistics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.report.text import fmt, markdown_table

__all__ = ["calibration_report", "plot_calibration"]


def calibration_report(metrics: dict[str, Any], config: Mapping[str, Any]) -> str:
    """The report (``report.md``, also written as ``calibration.md``): real against
    simulated per statistic, the real stops without external causes, the literature
    figures, the definitions, the assumptions and the remaining differences. ``config``:
    the resolved ``CalibrationConfig`` as plain data (``config.json``)."""
    cfg = config
    lines = [
        "# Calibration: simulated cane walkers against WeAllWalk's cane users",
        "",
        f"Real: {metrics['counts']['real_subjects']} WeAllWalk cane users "
        f"({metrics['counts']['real_walks']} walks). Simulated: {cfg['n_sim_walkers']} cane "
        f"walkers x {len(cfg['sim_routes'])} routes of the embedded building (seed "
        f"{cfg['seed']}). Mean and SD are over persons.",
        "",
    ]
    rows = []
    for stat, d in metrics["statistics"].items():
        r, s = metrics["real"][stat], metrics["simulated"][stat]
        rows.append(
            [
                stat,
                d["unit"],
                fmt(r["mean"], 3),
                fmt(r["sd"], 3),
                r["n"],
                fmt(s["mean"], 3),
                fmt(s["sd"], 3),
                s["n"],
            ]
        )
    header = ["statistic", "unit", "real mean", "real SD", "n", "sim mean", "sim SD", "n"]
    lines += _numbers_right(markdown_table(header, rows), 2)
    own = metrics["real_own_stops"]
    lines += [
        "",
        f"Real stops without the {own['external_stops']:.0f} of {own['stops']:.0f} that overlap "
        "an annotated external cause (experimenters' words, people passing, adjusting the "
        f"cane): {fmt(own['stops_per_min']['mean'], 3)} per minute (SD "
        f"{fmt(own['stops_per_min']['sd'], 3)}), stopped share "
        f"{fmt(own['stopped_share']['mean'], 3)} (SD {fmt(own['stopped_share']['sd'], 3)}).",
    ]
    lines += ["", "Literature figures, simulated walks only (events pooled):", ""]
    rows = [
        [
            k,
            f"{v['paper_mean']:.2f}",
            f"{v['paper_sd']:.2f}",
            fmt(v["sim_mean"]),
            fmt(v["sim_sd"]),
            v["n"],
        ]
        for k, v in metrics["paper"].items()
    ]
    header = ["figure", "paper mean", "paper SD", "sim mean", "sim SD", "n"]
    lines += _numbers_right(markdown_table(header, rows), 1)
    lines += ["", "## Definitions", ""]
    for stat, d in metrics["statistics"].items():
        lines.append(f"- **{stat}** [{d['unit'] or '-'}]: {d['definition']}.")
    lines += [
        "",
        "## Assumptions",
        "",
        f"- Step length of real cane users: {cfg['step_length_m']} m (assumed).",
        f"- Stop: a gap between heel strikes of at least {cfg['stop_gap_s']} s.",
        f"- Heading smoothed over {cfg['smooth_s']} s; straight segments trimmed by "
        f"{cfg['straight_trim_s']} s, at least {cfg['min_straight_s']} s long.",
        "",
        "## Remaining differences",
        "",
    ]
    if not metrics["discrepancies"]:
        lines.append("None larger than half the real SD.")
    for d in metrics["discrepancies"]:
        lines.append(
            f"- **{d['statistic']}**: real {d['real_mean']:.3f}, simulated "
            f"{d['sim_mean']:.3f}. {d['why']}"
        )
    return "\n".join(lines) + "\n"


def _numbers_right(table: list[str], first: int) -> list[str]:
    """``table`` (of :func:`markdown_table`) with its columns from ``first`` on
    right-aligned (``---:``), as the numbers of this report are."""
    n = table[1].count("---")
    return [table[0], "|" + "---|" * first + "---:|" * (n - first), *table[2:]]


def plot_calibration(
    metrics: dict[str, Any],
    real: dict[str, dict[str, float]],
    sim: dict[str, dict[str, float]],
    path: Path,
) -> None:
    """``calibration.png``: per statistic of ``metrics["statistics"]``, box plots of the
    real and the simulated persons' values (``real`` / ``sim``: person -> statistic ->
    value, NaN where there is nothing to measure), one dot per person. Writes ``path``
    itself (wrap it in :func:`pingnav.fsio.write_with` to write atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = list(metrics["statistics"])
    cols = 4
    rows = math.ceil(len(stats) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    rng = np.random.default_rng(0)  # jitter of the dots only
    for k, stat in enumerate(stats):
        ax = axes[k // cols][k % cols]
        data = [
            [v[stat] for v in real.values() if math.isfinite(v[stat])],
            [v[stat] for v in sim.values() if math.isfinite(v[stat])],
        ]
        ax.boxplot(data, tick_labels=["real", "sim"], widths=0.5)
        for j, d in enumerate(data):
            ax.scatter(
                np.full(len(d), j + 1.0) + rng.uniform(-0.12, 0.12, len(d)), d, s=10, alpha=0.7
            )
        unit = metrics["statistics"][stat]["unit"]
        ax.set_title(stat.replace("_", " ") + (f" [{unit}]" if unit else ""), fontsize=9)
    for k in range(len(stats), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle("WeAllWalk cane users (real) vs simulated cane walkers, one dot per person")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
