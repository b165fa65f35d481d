"""The formative analysis's outputs: ``report.md``, ``turns.csv`` and its figures.

Each function takes the metrics of :func:`pingnav.experiments.formative.analyze` (the
``metrics.json`` dict) and writes or returns one output; the experiment decides what is
written where.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pingnav.fsio import write_with
from pingnav.report.text import fmt, markdown_table

__all__ = [
    "PAPER_TIMING_S",
    "TURN_COLUMNS",
    "formative_report",
    "plot_per_user_bars",
    "plot_speed_around_turn",
    "plot_subevent_boxplots",
    "write_turns_csv",
]

PAPER_TIMING_S: dict[str, tuple[float, float]] = {
    "reaction_s": (1.37, 1.08),
    "whole_turn_s": (3.54, 1.17),
    "feedback_reaction_s": (0.91, 0.71),
}
"""The paper's figures over all its users' turns: (mean, SD) [s], for the report."""

TURN_COLUMNS: tuple[str, ...] = (
    "user",
    "walk",
    "type",
    "class",
    "amount_deg",
    "I_S",
    "I_E",
    "T_S",
    "I_H",
    "T_E",
    "turned_deg",
    "skip_reason",
)
"""The columns of ``turns.csv``: one row per turn instruction (times [s])."""


def write_turns_csv(turns: list[dict[str, Any]], path: Path) -> None:
    """``turns.csv`` (:data:`TURN_COLUMNS`, floats with 3 decimals), written atomically."""
    write_with(
        path,
        lambda p: pd.DataFrame(turns, columns=list(TURN_COLUMNS)).to_csv(
            p, index=False, float_format="%.3f"
        ),
    )


def formative_report(m: dict[str, Any], window_s: float, alpha: float) -> str:
    """``report.md``: the turn timing against the paper's, the tests of differences
    between users in the paper's style (``F(8, 120) = 3.20, p = .003``) and the per-user
    timing, after the caveats (``notes``)."""
    nt = m["n_turns"]
    timing = list(m["overall"])  # the timing measures, in order
    lines = [
        f"# Formative analysis: {m['dataset']}",
        "",
        f"{m['n_users']} users; pose used: **{m['pose_used']}**; window {window_s:g} s after "
        f"onset; alpha {alpha:g}. Turn instructions: {nt['total']}, sub-events found in "
        f"{nt['found']}, skipped {nt['skipped']}"
        + (
            " (" + ", ".join(f"{k}: {v}" for k, v in nt["skip_reasons"].items()) + ")"
            if nt["skip_reasons"]
            else ""
        )
        + ".",
        "",
    ]
    if m["notes"]:
        lines += [*(f"- {n}" for n in m["notes"]), ""]
    ov = m["overall"]
    rows = []
    for k in timing:
        s = ov[k]
        ref = PAPER_TIMING_S.get(k)
        paper = f"{ref[0]:.2f} ({ref[1]:.2f})" if ref else "-"
        rows.append([k, fmt(s["mean"]), fmt(s["sd"]), s["n"], paper])
    lines += ["## Turn timing, all users", ""]
    lines += markdown_table(["measure", "mean [s]", "SD [s]", "n", "paper: mean (SD) [s]"], rows)
    lines += [
        "",
        "## Differences between users (participant as factor)",
        "",
        "Shapiro-Wilk per user, then ANOVA (F) if all look normal, else Kruskal-Wallis (H).",
        "",
    ]
    rows = []
    for key, t in m["tests"].items():
        meas, cls = key.split("/")
        n = sum(t["n_per_user"].values())
        users = len(t["n_per_user"])
        if t["test"] is None:
            rows.append([meas, cls, "-", t["reason"], "-", users, n])
            continue
        sig = "yes" if t["significant"] else "no"
        excl = f" ({len(t['excluded_users'])} excluded)" if t["excluded_users"] else ""
        rows.append([meas, cls, t["test"], t["summary"], sig, f"{users}{excl}", n])
    header = ["measure", "instruction type", "test", "result", "significant", "users", "n"]
    lines += markdown_table(header, rows)
    lines += ["", "## Per-user turn timing (all turns)", ""]
    rows = [
        [u]
        + [
            f"{fmt(d[k]['mean'])} ± {fmt(d[k]['sd'])} ({d[k]['n']})" if d[k]["n"] else "-"
            for k in timing
        ]
        for u, d in m["subevents"].items()
    ]
    lines += markdown_table(["user", *timing], rows)
    lines.append("")
    return "\n".join(lines)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colors(n: int) -> list[Any]:
    plt = _plt()
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n)]


def plot_per_user_bars(m: dict[str, Any], path: Path) -> None:
    """``per_user_bars.png``: per user and instruction type, the mean (SD) of the window
    measures."""
    plt = _plt()
    users, types = m["users"], m["instruction_types"]
    measures = [
        ("speed_after_onset_mps", "speed after onset [m/s]"),
        ("speed_change_mps", "speed change [m/s]"),
        ("angular_speed_dps", "angular speed [deg/s]"),
    ]
    colors = _colors(len(users))
    fig, axes = plt.subplots(len(measures), 1, figsize=(max(8, 1.2 * len(types) + 3), 9))
    width = 0.8 / max(len(users), 1)
    for ax, (meas, label) in zip(axes, measures, strict=True):
        for j, u in enumerate(users):
            d = m["per_user"][u][meas]
            means = [d[c]["mean"] if d[c]["mean"] is not None else np.nan for c in types]
            sds = [d[c]["sd"] if d[c]["sd"] is not None else 0.0 for c in types]
            xs = np.arange(len(types)) + (j - (len(users) - 1) / 2) * width
            ax.bar(
                xs,
                means,
                width,
                yerr=sds,
                color=colors[j],
                label=u,
                capsize=1.5,
                error_kw={"elinewidth": 0.7, "ecolor": "black"},
            )
        ax.set_xticks(np.arange(len(types)), [c.replace("_", " ") for c in types], fontsize=8)
        ax.set_ylabel(label, fontsize=9)
        ax.axhline(0.0, color="grey", lw=0.5)
    axes[0].legend(fontsize=7, ncol=min(len(users), 9), loc="upper right")
    fig.suptitle(f"{m['dataset']}: per-user mean (SD) in the window after instruction onset")
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def plot_subevent_boxplots(m: dict[str, Any], turns: list[dict[str, Any]], path: Path) -> None:
    """``subevent_boxplots.png``: box plots per user of the timing of the found turns
    (``turns``: the rows of ``turns.csv``)."""
    plt = _plt()
    users = m["users"]
    found = [r for r in turns if r["skip_reason"] is None]
    panels = [
        ("reaction_s", "reaction T_S - I_S [s]", lambda r: r["T_S"] - r["I_S"]),
        ("whole_turn_s", "whole turn T_E - I_S [s]", lambda r: r["T_E"] - r["I_S"]),
        ("turn_duration_s", "turn duration T_E - T_S [s]", lambda r: r["T_E"] - r["T_S"]),
        (
            "feedback_reaction_s",
            "reaction to feedback T_E - I_H [s]",
            lambda r: None if r["I_H"] is None else r["T_E"] - r["I_H"],
        ),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(max(8, 0.7 * len(users) + 4), 7))
    for ax, (_, label, f) in zip(axes.flat, panels, strict=True):
        data = [[v for r in found if r["user"] == u and (v := f(r)) is not None] for u in users]
        if not any(data):
            ax.text(
                0.5,
                0.5,
                "undefined: no heading feedback (I_H)\nin this dataset",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
            ax.set_xticks([])
            ax.set_yticks([])
        else:
            ax.boxplot([d if d else [np.nan] for d in data], tick_labels=users, widths=0.6)
            ax.tick_params(axis="x", labelsize=7, rotation=45)
            ax.axhline(0.0, color="grey", lw=0.5)
        ax.set_title(label, fontsize=9)
    fig.suptitle(f"{m['dataset']}: turn sub-event timing per user")
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def plot_speed_around_turn(m: dict[str, Any], path: Path) -> None:
    """``speed_around_turn.png``: per user, the mean speed around the turn onsets."""
    plt = _plt()
    users = m["users"]
    colors = _colors(len(users))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for j, u in enumerate(users):
        d = m["speed_around_turn"].get(u)
        if d is None:
            continue
        v = [np.nan if s is None else s for s in d["speed_mps"]]
        ax.plot(d["t_s"], v, color=colors[j], label=f"{u} ({max(d['n'])} turns)", lw=1.2)
    ax.axvline(0.0, color="black", lw=0.8, ls="--")
    ax.set_xlabel("time from turn onset T_S [s]")
    ax.set_ylabel("mean speed [m/s]")
    ax.set_title(f"{m['dataset']}: speed around turn onsets, per user")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    write_with(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)
