"""The paper's formative analysis of how users differ (PING, appendix "Dataset Analysis").

Per user and instruction type: the reaction to each instruction, the turn sub-events
(:mod:`pingnav.data.subevents`) and their timing, and tests of whether users differ. The
specification (measures, sub-events, tests, every key of ``metrics.json``) is in
``docs/formative.md``; the report and figures are made by :mod:`pingnav.report.formative`.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from pingnav.data.schema import Dataset, load_dataset
from pingnav.data.subevents import (
    TIMING_MEASURES,
    SubeventConfig,
    SubeventsNotFound,
    TurnSubevents,
)
from pingnav.data.tracks import PoseTrack, subevents_on_track
from pingnav.errors import PingnavError
from pingnav.experiments.contract import Progress
from pingnav.experiments.runner import FoldRunner
from pingnav.fsio import plain, write_json_atomic, write_text_atomic
from pingnav.mdp.actions import InstructionType
from pingnav.report.formative import (
    formative_report,
    plot_per_user_bars,
    plot_speed_around_turn,
    plot_subevent_boxplots,
    write_turns_csv,
)

__all__ = [
    "INSTRUCTION_CLASSES",
    "MEASURES",
    "FormativeConfig",
    "FormativeError",
    "analyze",
    "choose_and_test",
    "classify_instruction",
    "format_p",
    "run",
    "run_formative",
]

INSTRUCTION_CLASSES: tuple[str, ...] = (
    "large_turn",
    "small_turn",
    "approaching",
    "forward",
    "obstacle",
    "landmark",
    "information",
    "poi_distance",
)
"""Instruction types of the analysis, in report order."""

TURN_CLASSES: tuple[str, ...] = ("all_turns", "large_turn", "small_turn")
"""Instruction types of the timing measures."""

WINDOW_MEASURES: tuple[str, ...] = (
    "speed_after_onset_mps",
    "speed_change_mps",
    "angular_speed_dps",
)
MEASURES: tuple[str, ...] = WINDOW_MEASURES + TIMING_MEASURES
"""Every measure tested, with its unit in its name."""

BEFORE_WINDOW_S: tuple[float, float] = (3.0, 2.0)
"""The window before onset of the speed change: from 3 s to 2 s before I_S."""

LARGE_TURN_DEG = 60.0
"""Turn instructions of at least this amount [deg] are large turns."""

AROUND_TURN_S: tuple[float, float, float] = (-4.0, 6.0, 0.1)
"""Grid of the speed around turn onsets: from, to, step [s] relative to T_S."""

_TURN_VALUES = frozenset(
    {
        InstructionType.TURN.value,
        InstructionType.SLIGHT_TURN.value,
        InstructionType.DIAGONAL_TURN.value,
    }
)
_FEEDBACK = InstructionType.VIBRATE_HEADING_REACHED.value


class FormativeError(PingnavError):
    """The dataset cannot be analysed (no instructions, no users with enough turns, ...)."""


# ---------------------------------------------------------------------------- classes
def classify_instruction(type_: str, amount_deg: float | None) -> str | None:
    """The analysis class of an instruction (:data:`INSTRUCTION_CLASSES`), None for
    vibrations and silence. ``amount_deg``: the turn's amount [deg], None or NaN if none."""
    if type_ == InstructionType.TURN.value:
        if amount_deg is None or not math.isfinite(amount_deg):
            return "large_turn"
        return "large_turn" if abs(amount_deg) >= LARGE_TURN_DEG else "small_turn"
    if type_ in (InstructionType.SLIGHT_TURN.value, InstructionType.DIAGONAL_TURN.value):
        return "small_turn"
    if type_ in INSTRUCTION_CLASSES:
        return type_
    return None


# ---------------------------------------------------------------------------- statistics
def _summary(values: Sequence[float]) -> dict[str, float | int | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    n = len(v)
    return {
        "mean": None if n == 0 else round(float(np.mean(v)), 6),
        "sd": None if n < 2 else round(float(np.std(v, ddof=1)), 6),
        "n": n,
    }


def format_p(p: float) -> str:
    """APA style: ``p = .003``, ``p < .001``."""
    if p < 0.001:
        return "p < .001"
    s = f"{p:.3f}"
    return "p = " + (s[1:] if s.startswith("0") else s)


def choose_and_test(
    groups: dict[str, Sequence[float]], *, alpha: float = 0.05, min_n: int = 2
) -> dict[str, Any]:
    """The paper's test of differences between users: Shapiro-Wilk per group (n >= 3),
    then one-way ANOVA if all checked groups look normal (p > .05), else Kruskal-Wallis.

    ``groups``: user -> observations; users with fewer than ``min_n`` are excluded.
    Returns the ``tests`` entry documented in ``docs/formative.md``.
    """
    clean = {
        u: np.asarray([x for x in v if x is not None and math.isfinite(x)], dtype=float)
        for u, v in groups.items()
    }
    used = {u: v for u, v in clean.items() if len(v) >= min_n}
    out: dict[str, Any] = {
        "test": None,
        "n_per_user": {u: len(v) for u, v in used.items()},
        "excluded_users": {u: len(v) for u, v in clean.items() if len(v) < min_n},
    }
    if len(used) < 2:
        out["reason"] = f"fewer than 2 users with at least {min_n} observations"
        return out
    shapiro_p: dict[str, float | None] = {}
    normal = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for u, v in used.items():
            if len(v) < 3:
                shapiro_p[u] = None
            elif float(np.ptp(v)) == 0.0:
                shapiro_p[u] = None
                normal = False
            else:
                p = float(stats.shapiro(v).pvalue)
                shapiro_p[u] = round(p, 6)
                normal = normal and p > 0.05
        arrays = list(used.values())
        k, n_total = len(arrays), sum(len(a) for a in arrays)
        try:
            if normal:
                res = stats.f_oneway(*arrays)
                name, test, df = "F", "anova", [k - 1, n_total - k]
            else:
                res = stats.kruskal(*arrays)
                name, test, df = "H", "kruskal", [k - 1]
        except ValueError as e:  # Kruskal-Wallis on all-equal values
            out.update(shapiro_p=shapiro_p, normal=normal, reason=f"test failed: {e}")
            return out
    stat, p = float(res.statistic), float(res.pvalue)
    if not (math.isfinite(stat) and math.isfinite(p)):
        out.update(shapiro_p=shapiro_p, normal=normal, reason="no variance within the groups")
        return out
    dfs = ", ".join(str(d) for d in df)
    out.update(
        test=test,
        statistic_name=name,
        statistic=round(stat, 6),
        df=df,
        p=round(p, 8),
        significant=bool(p < alpha),
        shapiro_p=shapiro_p,
        normal=normal,
        summary=f"{name}({dfs}) = {stat:.2f}, {format_p(p)}",
    )
    return out


# ---------------------------------------------------------------------------- measures
def _resolve_pose(ds: Dataset, pose: str) -> str:
    if pose not in ("auto", "true", "est"):
        raise FormativeError(f"pose must be 'auto', 'true' or 'est', not {pose!r}")
    has = {
        which: all(w.samples[f"{which}_x"].notna().all() for w in ds.walks)
        for which in ("true", "est")
    }
    anyp = {which: any(w.samples[f"{which}_x"].notna().any() for w in ds.walks) for which in has}
    if pose == "auto":
        return "true" if has["true"] else "est"
    if not anyp[pose]:
        raise FormativeError(f"dataset {ds.name!r} has no {pose} poses (pose={pose!r})")
    return pose


# ---------------------------------------------------------------------------- analysis
@dataclass
class _Collected:
    window: dict[str, dict[str, dict[str, list[float]]]] = field(default_factory=dict)
    timing: dict[str, dict[str, dict[str, list[float]]]] = field(default_factory=dict)
    turns: list[dict[str, Any]] = field(default_factory=list)
    found: list[tuple[str, PoseTrack, TurnSubevents]] = field(default_factory=list)
    dropped: Counter[str] = field(default_factory=Counter)
    used: int = 0


def _collect(
    ds: Dataset, pose: str, window_s: float, cfg: SubeventConfig, has_feedback: bool
) -> _Collected:
    col = _Collected()
    b0, b1 = BEFORE_WINDOW_S
    for walk in ds.walks:
        ins = walk.instructions.sort_values("onset_s", kind="stable").reset_index(drop=True)
        if ins.empty:
            continue
        track = PoseTrack.of(walk, pose, cfg.smooth_sigma_s)
        user = walk.user_id
        w_user = col.window.setdefault(user, {m: {} for m in WINDOW_MEASURES})
        t_user = col.timing.setdefault(user, {m: {} for m in TIMING_MEASURES})
        types = ins["type"].astype(str).to_numpy()
        onsets = ins["onset_s"].to_numpy(dtype=float)
        turn_onsets = onsets[np.isin(types, list(_TURN_VALUES))]
        fb_onsets = onsets[types == _FEEDBACK]
        for row in ins.itertuples(index=False):
            amount = None if pd.isna(row.amount) else float(row.amount)
            cls = classify_instruction(str(row.type), amount)
            if cls is None:
                continue
            on = float(row.onset_s)
            # window measures
            prob = track.window_problem(on, on + window_s)
            if prob is None:
                sp = track.mean_speed(on, on + window_s)
                w_user["speed_after_onset_mps"].setdefault(cls, []).append(sp)
                w_user["angular_speed_dps"].setdefault(cls, []).append(
                    track.mean_abs_turn_rate(on, on + window_s)
                )
                col.used += 1
                prob_b = track.window_problem(on - b0, on + window_s)
                if prob_b is None:
                    before = track.mean_speed(on - b0, on - b1)
                    w_user["speed_change_mps"].setdefault(cls, []).append(sp - before)
                else:
                    col.dropped[f"speed_change:{prob_b}"] += 1
            else:
                col.dropped[prob] += 1
            if str(row.type) not in _TURN_VALUES:
                continue
            later = turn_onsets[turn_onsets > on + 1e-9]
            nxt = float(later[0]) if len(later) else None
            fb = None
            if has_feedback:
                cand = fb_onsets[(fb_onsets >= on - 1e-9) & (fb_onsets < (nxt or math.inf))]
                fb = float(cand[0]) if len(cand) else None
            rec: dict[str, Any] = {
                "user": user,
                "walk": walk.walk_id,
                "type": str(row.type),
                "class": cls,
                "amount_deg": amount,
                "I_S": on,
                "I_E": float(row.end_s),
                "T_S": None,
                "I_H": fb,
                "T_E": None,
                "turned_deg": None,
                "skip_reason": None,
            }
            try:
                se = subevents_on_track(
                    track, on, float(row.end_s), str(row.direction), amount, fb, nxt, cfg
                )
            except SubeventsNotFound as e:
                rec["skip_reason"] = e.reason
                col.turns.append(rec)
                continue
            rec.update(T_S=se.t_s, T_E=se.t_e, turned_deg=se.turned_deg)
            col.turns.append(rec)
            col.found.append((user, track, se))
            for m, v in se.timing().items():
                if v is None:
                    continue
                for c in ("all_turns", cls):
                    t_user[m].setdefault(c, []).append(v)
    return col


def analyze(
    ds: Dataset,
    *,
    pose: str = "auto",
    window_s: float = 6.0,
    alpha: float = 0.05,
    subevent_config: SubeventConfig | None = None,
) -> dict[str, Any]:
    """The formative analysis of ``ds`` as the ``metrics.json`` dict (no files written).
    Raises :class:`FormativeError` on data it cannot analyse."""
    cfg = subevent_config or SubeventConfig()
    if not (math.isfinite(window_s) and window_s > 0):
        raise FormativeError(
            f"window_s (--window) must be a positive number of seconds, not {window_s!r}"
        )
    if not (0.0 < alpha < 1.0):
        raise FormativeError(f"alpha (--alpha) must be between 0 and 1, not {alpha!r}")
    if not ds.walks:
        raise FormativeError(f"dataset {ds.name!r} has no walks")
    all_types = (
        pd.concat([w.instructions["type"] for w in ds.walks]).astype(str)
        if any(len(w.instructions) for w in ds.walks)
        else pd.Series([], dtype=str)
    )
    analysed = [c for c in all_types.unique() if classify_instruction(c, None) is not None]
    if not analysed:
        raise FormativeError(
            f"dataset {ds.name!r} has no instructions (only vibrations or none at all): the "
            "formative analysis measures users' reactions to instructions"
        )
    pose_used = _resolve_pose(ds, pose)
    has_feedback = bool((all_types == _FEEDBACK).any())
    col = _collect(ds, pose_used, window_s, cfg, has_feedback)

    skip = Counter(r["skip_reason"] for r in col.turns if r["skip_reason"] is not None)
    n_found = len(col.found)
    per_user_turns = Counter(u for u, _, _ in col.found)
    if not col.turns:
        raise FormativeError(
            f"dataset {ds.name!r} has no turn instructions: the sub-event and timing analysis "
            "needs turns"
        )
    if not per_user_turns or max(per_user_turns.values()) < 2:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(skip.items())) or "none"
        raise FormativeError(
            f"dataset {ds.name!r}: no user has at least 2 turns whose sub-events were found "
            f"({len(col.turns)} turn instructions, {n_found} found; skipped: {reasons})"
        )

    users = [u for u in ds.users if u in col.window] + [u for u in col.window if u not in ds.users]
    present = [
        c
        for c in INSTRUCTION_CLASSES
        if any(c in col.window[u][m] for u in users for m in WINDOW_MEASURES)
    ]
    present_turn = [c for c in TURN_CLASSES if any(c in col.timing[u]["reaction_s"] for u in users)]

    per_user: dict[str, Any] = {}
    subevents: dict[str, Any] = {}
    for u in users:
        per_user[u] = {
            m: {c: _summary(col.window[u][m].get(c, [])) for c in present} for m in WINDOW_MEASURES
        }
        per_user[u].update(
            {
                m: {c: _summary(col.timing[u][m].get(c, [])) for c in present_turn}
                for m in TIMING_MEASURES
            }
        )
        subevents[u] = {m: _summary(col.timing[u][m].get("all_turns", [])) for m in TIMING_MEASURES}

    tests: dict[str, Any] = {}
    for m in WINDOW_MEASURES:
        for c in present:
            tests[f"{m}/{c}"] = choose_and_test(
                {u: col.window[u][m].get(c, []) for u in users}, alpha=alpha
            )
    for m in TIMING_MEASURES:
        if m == "feedback_reaction_s" and not has_feedback:
            continue
        for c in present_turn:
            tests[f"{m}/{c}"] = choose_and_test(
                {u: col.timing[u][m].get(c, []) for u in users}, alpha=alpha
            )

    overall = {
        m: _summary([v for u in users for v in col.timing[u][m].get("all_turns", [])])
        for m in TIMING_MEASURES
    }
    by_class = {
        c: {
            "found": sum(1 for r in col.turns if r["class"] == c and r["skip_reason"] is None),
            "skipped": sum(
                1 for r in col.turns if r["class"] == c and r["skip_reason"] is not None
            ),
        }
        for c in ("large_turn", "small_turn")
    }
    dts = [
        float(np.median(np.diff(w.samples["t_s"].to_numpy(dtype=float))))
        for w in ds.walks
        if len(w.samples) > 1
    ]
    notes = _notes(ds, pose_used, has_feedback)
    return {
        "dataset": ds.name,
        "pose_used": pose_used,
        "pose_requested": pose,
        "n_users": len(users),
        "users": users,
        "n_turns": {
            "total": len(col.turns),
            "found": n_found,
            "skipped": len(col.turns) - n_found,
            "skip_reasons": dict(sorted(skip.items())),
            "by_class": by_class,
        },
        "n_observations": {
            "used": col.used,
            "dropped": sum(v for k, v in col.dropped.items() if ":" not in k),
            "drop_reasons": dict(sorted(col.dropped.items())),
        },
        "feedback_available": has_feedback,
        "n_feedback": sum(1 for _, _, se in col.found if se.i_h is not None),
        "instruction_types": present,
        "per_user": per_user,
        "subevents": subevents,
        "overall": overall,
        "tests": tests,
        "speed_around_turn": _speed_around_turn(col.found, users),
        "sample_period_s": round(float(np.median(dts)), 6) if dts else None,
        "notes": notes,
        "_turns": col.turns,  # removed before writing; becomes turns.csv
    }


def _notes(ds: Dataset, pose_used: str, has_feedback: bool) -> list[str]:
    notes = []
    if pose_used == "est":
        notes.append(
            "poses are the estimated ones (est_*): the dataset has no true poses throughout"
        )
    if not has_feedback:
        notes.append(
            "no heading feedback: the dataset has no heading-reached vibrations, so I_H and "
            "the reaction to feedback (T_E - I_H) are undefined"
        )
    if ds.provenance.get("format") == "weallwalk":
        notes.append(
            "WeAllWalk walkers used no navigation app: a turn 'instruction' is the annotated "
            "start of a turn segment, so reaction_s measures the lag of the detected rotation "
            "behind the annotation, not a reaction to an instruction"
        )
    return notes


def _speed_around_turn(
    found: list[tuple[str, PoseTrack, TurnSubevents]], users: list[str]
) -> dict[str, Any]:
    a, b, step = AROUND_TURN_S
    rel = np.round(np.arange(a, b + step / 2, step), 6)
    prof: dict[str, list[np.ndarray]] = {u: [] for u in users}
    for u, track, se in found:
        prof[u].append(track.speed_profile(se.t_s + rel))
    out: dict[str, Any] = {}
    for u in users:
        if not prof[u]:
            continue
        arr = np.stack(prof[u])
        n = np.sum(~np.isnan(arr), axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(arr, axis=0)
        out[u] = {
            "t_s": rel.tolist(),
            "speed_mps": [
                None if k == 0 else round(float(v), 5) for v, k in zip(mean, n, strict=True)
            ],
            "n": n.astype(int).tolist(),
        }
    return out


# ---------------------------------------------------------------------------- outputs
@dataclass(frozen=True)
class FormativeConfig:
    """Everything one run of the formative analysis needs (saved in ``config.json``)."""

    dataset_dir: Path
    """The pingnav dataset folder to analyse (read with
    :func:`pingnav.data.schema.load_dataset`)."""
    pose: str = "auto"
    """The poses measured: ``auto`` (the true poses where the dataset has them
    throughout, else the estimated ones), ``true`` or ``est``."""
    window_s: float = 6.0
    """The window after instruction onset of the window measures [s]."""
    alpha: float = 0.05
    """The significance level of the tests."""
    subevents: SubeventConfig = field(default_factory=SubeventConfig)
    """How turn sub-events are detected."""


def run(
    config: FormativeConfig,
    out_dir: Path,
    *,
    runner: FoldRunner | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Analyse the dataset of ``config`` and write every output into ``out_dir``
    (``metrics.json``, ``config.json``, ``report.md``, ``turns.csv`` and the figures;
    ``docs/formative.md``). The analysis has no folds: ``runner`` is ignored. Returns the
    metrics written to ``metrics.json``."""
    if progress:
        progress("formative", 0, 1)
    ds = load_dataset(config.dataset_dir)
    metrics = _analyse_and_write(
        ds,
        Path(out_dir),
        pose=config.pose,
        window_s=config.window_s,
        alpha=config.alpha,
        cfg=config.subevents,
        dataset_dir=Path(config.dataset_dir),
    )
    if progress:
        progress("formative", 1, 1)
    return metrics


def run_formative(
    ds: Dataset,
    out_dir: Path,
    *,
    pose: str = "auto",
    window_s: float = 6.0,
    alpha: float = 0.05,
    subevent_config: SubeventConfig | None = None,
) -> dict[str, Any]:
    """Analyse the loaded dataset ``ds`` and write every output into ``out_dir``, as
    :func:`run` does (the arguments are those of :class:`FormativeConfig`). Returns the
    metrics written to ``metrics.json``."""
    cfg = subevent_config or SubeventConfig()
    return _analyse_and_write(
        ds, Path(out_dir), pose=pose, window_s=window_s, alpha=alpha, cfg=cfg, dataset_dir=None
    )


def _analyse_and_write(
    ds: Dataset,
    out_dir: Path,
    *,
    pose: str,
    window_s: float,
    alpha: float,
    cfg: SubeventConfig,
    dataset_dir: Path | None,
) -> dict[str, Any]:
    metrics = analyze(ds, pose=pose, window_s=window_s, alpha=alpha, subevent_config=cfg)
    turns = metrics.pop("_turns")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_turns_csv(turns, out_dir / "turns.csv")
    plot_per_user_bars(metrics, out_dir / "per_user_bars.png")
    plot_subevent_boxplots(metrics, turns, out_dir / "subevent_boxplots.png")
    plot_speed_around_turn(metrics, out_dir / "speed_around_turn.png")
    write_text_atomic(out_dir / "report.md", formative_report(metrics, window_s, alpha))
    config: dict[str, Any] = {"dataset": ds.name}
    if dataset_dir is not None:
        config["dataset_dir"] = dataset_dir
    config.update(
        pose=pose,
        pose_used=metrics["pose_used"],
        window_s=window_s,
        alpha=alpha,
        before_window_s=list(BEFORE_WINDOW_S),
        large_turn_deg=LARGE_TURN_DEG,
        around_turn_s=list(AROUND_TURN_S),
        subevents=asdict(cfg),
    )
    write_json_atomic(out_dir / "config.json", plain(config))
    write_json_atomic(out_dir / "metrics.json", metrics)
    return metrics
