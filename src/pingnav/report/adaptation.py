"""The adaptation experiment's report and figures (:mod:`pingnav.experiments.adaptation`
computes the metrics they are built from)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pingnav.report.text import fmt, markdown_table

__all__ = ["adaptation_figure", "adaptation_report", "per_user_figure"]


def adaptation_report(m: dict[str, Any]) -> str:
    """The ``report.md`` of an adaptation experiment, from its metrics."""
    d = m["dataset"]
    keys = list(m["curves"][next(iter(m["curves"]))])
    lines = [
        f"# Adaptation experiment: {d['name']}",
        "",
        f"Test users: {', '.join(d['test_users'])} (leave one user out, {d['n_users']} users). "
        f"Split: {next(iter(m['split'].values()))['rule']}.",
        "",
    ]
    for k in keys:
        for subset in ("all", "turns"):
            cols = list(next(iter(m["table"].values()))[k][subset])
            rows = []
            for s, per in m["table"].items():
                red = m["reduction"][s][k][subset]
                change = "-" if red is None else f"{100 * red:+.1f}%"
                rows.append([s, *(fmt(per[k][subset][c]) for c in cols), change])
            lines += [
                f"**EPE at {k} s, {subset} events [m], by minutes of adaptation data**",
                "",
                *markdown_table(["scheme", *cols, "change"], rows),
                "",
            ]
    lines += ["**Time to come within 5% of the final 20 s EPE [min]**", ""]
    for s, v in m["time_to_converge_min"].items():
        lines.append(f"- {s}: {fmt(v)}")
    if "tests" in m:
        lines += [
            "",
            f"**Experts vs each baseline, {m['tests_horizon_s']} s EPE, turn events "
            "(paired by window; Wilcoxon)**",
            "",
        ]
        for b, per in m["tests"].items():
            pts = [r for r in per["turns"] if r["minutes"] <= 3.0 + 1e-9]
            lines.append(
                f"- vs {b}: "
                + "; ".join(
                    f"{r['minutes']:g} min {fmt(r['mean_diff_m'])} m p={fmt(r['p'], 4)}"
                    for r in pts
                )
            )
    lines += _per_user_lines(m)
    lines += [
        "",
        "Median update time [ms]: "
        + ", ".join(f"{s} {fmt(v, 0)}" for s, v in m["update_ms"].items()),
    ]
    n_ev = sum(len(v) for v in m["events"].values())
    lines += [f"Rejected updates: {n_ev}.", "", f"Took {m.get('seconds', 0)} s.", ""]
    return "\n".join(lines)


def _per_user_lines(m: dict[str, Any]) -> list[str]:
    """Each user's EPE at the longest horizon per scheme and time point, and Experts
    against each baseline paired by user (mean difference, 95% interval, Wilcoxon p)."""
    k = m.get("tests_horizon_s") or list(m["curves"][next(iter(m["curves"]))])[-1]
    cols = [c for c in next(iter(m["table"].values()))[k]["all"] if c != "3"]
    lines = ["", f"**Per user: EPE at {k} s, all events [m]**", ""]
    rows = []
    for u, per in m["per_user"].items():
        for s, hs in per.items():
            pts = hs[k]["all"]
            vals = []
            for c in cols:
                if c == "end":
                    vals.append(pts[-1]["epe_m"])
                    continue
                i = [j for j, p in enumerate(pts) if p["minutes"] <= float(c) + 1e-9]
                vals.append(pts[i[-1]]["epe_m"] if i else None)
            rows.append([u, s, *(fmt(v) for v in vals)])
    lines += markdown_table(["user", "scheme", *cols], rows)
    if "tests_users" in m:
        lines += [
            "",
            f"**Experts minus each baseline, {k} s EPE, paired by user: mean [95% interval] "
            "(Wilcoxon p)**",
            "",
        ]
        for subset in ("all", "turns"):
            for b, per in m["tests_users"].items():
                pts = [r for r in per[subset] if r["minutes"] <= 3.0 + 1e-9]
                pts = [*pts, per[subset][-1]] if per[subset][-1] not in pts else pts
                lines.append(
                    f"- {subset}, vs {b}: "
                    + "; ".join(
                        f"{r['minutes']:g} min {fmt(r['mean_diff_m'])} "
                        + (
                            f"[{fmt(r['ci95_m'][0])}, {fmt(r['ci95_m'][1])}]"
                            if r.get("ci95_m")
                            else "[-]"
                        )
                        + f" (p={fmt(r['p'], 3)})"
                        for r in pts
                    )
                )
    return lines


def adaptation_figure(m: dict[str, Any], k: str, path: Path) -> None:
    """ADE and EPE at horizon ``k`` s against minutes of data, every scheme (mean +- SD)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    panels = [("ade_m", "all"), ("epe_m", "all"), ("ade_m", "turns"), ("epe_m", "turns")]
    for ax, (metric, subset) in zip(axes, panels, strict=True):
        for s, per in m["curves"].items():
            pts = per[k][subset]
            x = np.array([p["minutes"] for p in pts])
            y = np.array([np.nan if p[metric] is None else p[metric] for p in pts])
            (line,) = ax.plot(x, y, label=s)
            if metric == "epe_m":
                sd = np.array([np.nan if p["sd_epe_m"] is None else p["sd_epe_m"] for p in pts])
                ax.plot(x, y + sd, ls="--", lw=0.7, color=line.get_color())
                ax.plot(x, y - sd, ls="--", lw=0.7, color=line.get_color())
        ax.set_xlabel("minutes of the new user's data")
        ax.set_title(f"{'ADE' if metric == 'ade_m' else 'EPE'} {k} s, {subset} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def per_user_figure(m: dict[str, Any], k: str, path: Path) -> None:
    """Each test user's EPE at horizon ``k`` s against minutes of data, every scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    users = list(m["per_user"])
    n = len(users)
    cols = min(n, 5)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
    for ax, u in zip(axes.flat, users, strict=False):
        for s, per in m["per_user"][u].items():
            pts = per[k]["all"]
            ax.plot(
                [p["minutes"] for p in pts],
                [np.nan if p["epe_m"] is None else p["epe_m"] for p in pts],
                label=s,
            )
        ax.set_title(f"{u}: EPE {k} s", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
