"""How each stage's ``metrics.json`` is read into the rows of the paper's figures.

One reader per kind of stage, ``rows(stage, label, metrics) -> rows``, and the
:class:`~.paper.FigureSpec` objects that a stage of :mod:`.stages` lists as the figures it
feeds (:data:`COHORT`, :data:`FORMATIVE`, :data:`PREDICTION`, :data:`PREDICTION_STANDARD`,
:data:`ADAPTATION`, :data:`NAVIGATION`).
"""

from __future__ import annotations

import itertools
from typing import Any

from pingnav.experiments.reproduce.paper import PAPER, TEX_LINES, FigureSpec, Row, get, row

__all__ = [
    "ADAPTATION",
    "COHORT",
    "FORMATIVE",
    "NAVIGATION",
    "PREDICTION",
    "PREDICTION_STANDARD",
]


def rows_dataset(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. turnssupp, the cohort stage: the cohort against the paper's study."""
    c = get(m, "cohort")
    if c is None:
        return []
    return [
        row("participants (cohort users)", "count", PAPER["n_users"], c.get("n_users"), stage),
        row(
            "samples at 0.5 s",
            "count",
            PAPER["n_samples"],
            c.get("n_samples"),
            stage,
            "paper: ~15K",
        ),
        row("hours of walking", "h", PAPER["hours"], c.get("hours"), stage, "paper: over 2 h"),
        row(
            "localization error",
            "m",
            PAPER["localization_error_m"],
            c.get("localization_error_mean_m"),
            stage,
            "cohort: particle filter vs the simulator's true pose",
        ),
    ]


def rows_prediction(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. dynamicseval, a leave-one-user-out prediction stage: LSTM-s_hat against
    LSTM-s_dot (the paper's 13%), heading errors, turn events, the baselines."""
    rows: list[Row] = []
    st = stage
    res = m.get("results", {})
    key = get(m, "findings", "horizon_s") or "20"
    d = label

    def epe(
        model: str,
        metric: str = "epe_m",
        subset: str = "all",
        res: Any = res,
        key: str = key,
    ) -> Any:
        return get(res, model, key, subset, metric)

    rows += [
        row(
            f"{d}: EPE {key} s, LSTM-s_hat (lstm_reparam)",
            "m",
            PAPER["epe20_lstm_reparam_m"] if key == "20" else None,
            epe("lstm_reparam"),
            st,
        ),
        row(
            f"{d}: EPE {key} s, LSTM-s_dot (lstm_velocity)",
            "m",
            PAPER["epe20_lstm_velocity_m"] if key == "20" else None,
            epe("lstm_velocity"),
            st,
        ),
        row(
            f"{d}: EPE change, LSTM-s_hat vs LSTM-s_dot at {key} s",
            "change",
            PAPER["epe20_reparam_change"] if key == "20" else None,
            get(m, "findings", "reparam_vs_velocity", "change"),
            st,
            "paper: 10.5 -> 9.1 m, the 13% improvement",
        ),
        row(
            f"{d}: end-point heading error {key} s, LSTM-s_hat",
            "deg",
            None,
            epe("lstm_reparam", "heading_err_deg"),
            st,
            "paper: better orientation prediction, no number",
        ),
        row(
            f"{d}: end-point heading error {key} s, LSTM-s_dot",
            "deg",
            None,
            epe("lstm_velocity", "heading_err_deg"),
            st,
        ),
        row(
            f"{d}: EPE {key} s, turn events, LSTM-s_hat",
            "m",
            None,
            epe("lstm_reparam", subset="turns"),
            st,
        ),
        row(
            f"{d}: EPE {key} s, turn events, LSTM-s_dot",
            "m",
            None,
            epe("lstm_velocity", subset="turns"),
            st,
        ),
    ]
    for base in ("constant_velocity", "kalman", "linear"):
        rows.append(row(f"{d}: EPE {key} s, {base}", "m", None, epe(base), st))
    return rows


def rows_prediction_standard(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. dynamicseval, the ETH/UCY stage: constant velocity against the published
    figures, LSTM-s_hat against LSTM-s_dot."""
    rows: list[Row] = []
    st = stage
    pub = m.get("published", {})
    for scene, r in (get(pub, "measured_constant_velocity") or {}).items():
        ref = r.get("published") or [None, None]
        rows.append(
            row(
                f"ETH/UCY {scene}: constant velocity ADE",
                "m",
                ref[0],
                r.get("ade_m"),
                st,
                "published: Schoeller et al. 2020 (not the PING paper)",
            )
        )
        rows.append(
            row(
                f"ETH/UCY {scene}: constant velocity FDE",
                "m",
                ref[1],
                r.get("fde_m"),
                st,
                "published: Schoeller et al. 2020 (not the PING paper)",
            )
        )
    f = get(m, "findings", "reparam_vs_velocity")
    if f:
        rows.append(
            row(
                f"ETH/UCY: FDE change, LSTM-s_hat vs LSTM-s_dot at {m['findings']['horizon_s']} s",
                "change",
                None,
                f.get("change"),
                st,
                "the paper has no ETH/UCY number",
            )
        )
    return rows


_SCHEME_PAPER = {
    "finetune_mh": ("adapt20_reduction_finetune_mh", "adapt20_reduction_m_finetune_mh"),
    "finetune": ("adapt20_reduction_finetune", "adapt20_reduction_m_finetune"),
    "experts": ("adapt20_reduction_experts", "adapt20_reduction_m_experts"),
}


def _curve_ends(m: dict[str, Any], scheme: str, k: str, subset: str) -> tuple[Any, Any]:
    pts = get(m, "curves", scheme, k, subset) or []
    if not pts:
        return None, None
    return pts[0].get("epe_m"), pts[-1].get("epe_m")


def _share_significant(rows: list[dict[str, Any]], p_max: float, up_to: float | None) -> Any:
    pts = [r for r in rows if r["minutes"] > 0 and (up_to is None or r["minutes"] <= up_to + 1e-9)]
    if not pts:
        return None
    ok = [
        r.get("mean_diff_m") is not None
        and r["mean_diff_m"] < 0
        and r.get("p") is not None
        and r["p"] < p_max
        for r in pts
    ]
    return sum(ok) / len(ok)


def rows_allaexy(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. allaexy, an adaptation stage: the 20 s EPE change per scheme, the experts'
    convergence time and the shares of significant time points."""
    rows: list[Row] = []
    st, d = stage, label
    k = "20" if "20" in (get(m, "curves", "experts") or {}) else None
    if k is None:
        rows.append(row(f"{d}: 20 s EPE", "m", None, None, st, "20 s horizon not run"))
        return rows
    for s in get(m, "curves") or {}:
        e0, e1 = _curve_ends(m, s, k, "all")
        pk = _SCHEME_PAPER.get(s)
        rows.append(
            row(
                f"{d}: 20 s EPE change over the adaptation set, {s}",
                "change",
                PAPER[pk[0]] if pk else None,
                get(m, "reduction", s, k, "all"),
                st,
            )
        )
        rows.append(
            row(
                f"{d}: 20 s EPE change in metres, {s}",
                "m",
                PAPER[pk[1]] if pk else None,
                None if e0 is None or e1 is None else e1 - e0,
                st,
                f"EPE {e0:.2f} -> {e1:.2f} m" if e0 is not None and e1 is not None else "",
            )
        )
    conv = m.get("time_to_converge_min", {})
    rows.append(
        row(
            f"{d}: Experts' time to within 5% of the final 20 s EPE",
            "min",
            PAPER["experts_converge_min"],
            conv.get("experts"),
            st,
            "paper: under 2 minutes",
        )
    )
    ce, cm = conv.get("experts"), conv.get("finetune_mh")
    rows.append(
        row(
            f"{d}: convergence time, Experts / FineTune-MH",
            "fraction",
            PAPER["experts_vs_finetune_mh_time_ratio"],
            None if ce is None or not cm else ce / cm,
            st,
            "paper: the same performance in half the time or less",
        )
    )
    for b, per in (m.get("tests") or {}).items():
        rows.append(
            row(
                f"{d}: share of time points with Experts below {b} on turn events, p < .001",
                "fraction",
                1.0,
                _share_significant(per.get("turns", []), PAPER["experts_turns_p"], None),
                st,
                "paper: significant (p < .001)",
            )
        )
        rows.append(
            row(
                f"{d}: share of time points up to minute 3 with Experts below {b}, all events, "
                "p < .01",
                "fraction",
                1.0,
                _share_significant(per.get("all", []), PAPER["experts_all_to_3min_p"], 3.0),
                st,
                "paper: significant up to minute 3 (p < .01)",
            )
        )
    return rows


def rows_allaexysupp(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. allaexysupp, an adaptation stage: the 5 and 10 s EPE changes per scheme."""
    rows: list[Row] = []
    st, d = stage, label
    for k in ("5", "10"):
        for s in get(m, "curves") or {}:
            if k not in m["curves"][s]:
                continue
            e0, e1 = _curve_ends(m, s, k, "all")
            t0, t1 = _curve_ends(m, s, k, "turns")
            red_t = get(m, "reduction", s, k, "turns")
            note = []
            if e0 is not None and e1 is not None:
                note.append(f"EPE {e0:.2f} -> {e1:.2f} m")
            if t0 is not None and t1 is not None and red_t is not None:
                note.append(f"turn events {t0:.2f} -> {t1:.2f} m ({100 * red_t:+.1f}%)")
            rows.append(
                row(
                    f"{d}: {k} s EPE change over the adaptation set, {s}",
                    "change",
                    None,
                    get(m, "reduction", s, k, "all"),
                    st,
                    "; ".join(note),
                )
            )
    return rows


def rows_mpcres(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. mpcres, the navigation stage: trials, large deviations (PING against NavCog)
    and every policy's metrics."""
    st = stage
    pol = m.get("policies", {})
    n = max((p.get("n_trials", 0) for p in pol.values()), default=None)
    rows = [
        row("trials (walkers)", "count", PAPER["nav_trials"], n, st),
        row(
            "large deviations (> 1.5 m), PING vs NavCog",
            "change",
            PAPER["nav_large_deviation_change"],
            m.get("large_deviation_change_ping_vs_navcog"),
            st,
            "paper: 49% fewer",
        ),
    ]
    for p, r in pol.items():
        rows += [
            row(
                f"{p}: time within 1.5 m of the path",
                "fraction",
                None,
                r.get("on_path_fraction"),
                st,
            ),
            row(
                f"{p}: large deviations per walk", "count", None, r.get("large_deviations_mean"), st
            ),
            row(f"{p}: arrival rate", "fraction", None, r.get("arrival_rate"), st),
            row(f"{p}: arrival time", "s", None, r.get("arrival_time_s_mean"), st),
            row(f"{p}: cumulative reward", "reward", None, r.get("reward_mean"), st),
        ]
    comp = get(m, "comparisons", "ping_vs_navcog", "on_path_fraction")
    if comp:
        rows.append(
            row(
                "time on path, PING minus NavCog (paired)",
                "change",
                None,
                comp.get("mean"),
                st,
                "paper: longer on the path with PING, no number",
            )
        )
    return rows


def _test(m: dict[str, Any], key: str) -> tuple[Any, str]:
    t = get(m, "tests", key) or {}
    return t.get("p"), t.get("summary") or t.get("reason") or ""


def _profile_stats(m: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per user, from the mean speed around T_S: the speed before the turn (-4..-2 s),
    the lowest after T_S and the distances of the reaction and of the whole turn."""
    out: dict[str, dict[str, float]] = {}
    for u, prof in (m.get("speed_around_turn") or {}).items():
        t = prof.get("t_s") or []
        v = prof.get("speed_mps") or []
        pts = [(a, b) for a, b in zip(t, v, strict=False) if b is not None]
        if len(pts) < 2:
            continue
        before = [b for a, b in pts if -4.0 <= a <= -2.0]
        after = [b for a, b in pts if 0.0 <= a <= 6.0]
        rec: dict[str, float] = {}
        if before and after:
            rec["before_mps"] = sum(before) / len(before)
            rec["lowest_mps"] = min(after)
        sub = get(m, "subevents", u) or {}
        rs = get(sub, "reaction_s", "mean")
        ds = get(sub, "turn_duration_s", "mean")

        def dist(a: float, b: float, pts: list[tuple[float, float]] = pts) -> float:
            seg = [(x, y) for x, y in pts if a <= x <= b]
            return sum(
                0.5 * (y0 + y1) * (x1 - x0) for (x0, y0), (x1, y1) in itertools.pairwise(seg)
            )

        if rs is not None:
            rec["reaction_m"] = dist(-rs, 0.0)
            if ds is not None:
                rec["whole_turn_m"] = dist(-rs, ds)
        out[u] = rec
    return out


def rows_turnssupp(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. turnssupp, a formative stage: users, turns found, the spread of speeds."""
    rows: list[Row] = []
    st, d = stage, label
    rows.append(row(f"{d}: users", "count", PAPER["n_users"], m.get("n_users"), st))
    rows.append(
        row(
            f"{d}: turn instructions with sub-events found",
            "count",
            None,
            get(m, "n_turns", "found"),
            st,
        )
    )
    sp = [
        get(m, "per_user", u, "speed_after_onset_mps", "large_turn", "mean")
        for u in m.get("users", [])
    ]
    sp = [v for v in sp if v is not None]
    if sp:
        rows.append(
            row(
                f"{d}: per-user mean speed after a large-turn onset, lowest user",
                "m/s",
                None,
                min(sp),
                st,
            )
        )
        rows.append(
            row(
                f"{d}: per-user mean speed after a large-turn onset, highest user",
                "m/s",
                None,
                max(sp),
                st,
            )
        )
    prof = _profile_stats(m)
    ratios = [r["lowest_mps"] / r["before_mps"] for r in prof.values() if r.get("before_mps")]
    if ratios:
        rows.append(
            row(
                f"{d}: lowest speed in a turn / speed before it, most slowing user",
                "fraction",
                None,
                min(ratios),
                st,
                "paper: one user nearly stops, another keeps pace",
            )
        )
        rows.append(
            row(
                f"{d}: lowest speed in a turn / speed before it, least slowing user",
                "fraction",
                None,
                max(ratios),
                st,
            )
        )
    return rows


def rows_varturns(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. varturnssmallsupp, a formative stage: the tests of how users differ."""
    rows: list[Row] = []
    spec = [
        (
            "speed_after_onset_mps/large_turn",
            "speed after onset, large turns",
            "speed_large_p",
            "paper: F(8,130) = 5.7, p < .001",
        ),
        (
            "speed_after_onset_mps/small_turn",
            "speed after onset, small turns",
            "speed_small_p",
            "paper: F(8,106) = 2.63, p = .011",
        ),
        (
            "speed_change_mps/large_turn",
            "speed change, large turns",
            "speed_change_large_p",
            "paper: p < .001",
        ),
        (
            "speed_change_mps/small_turn",
            "speed change, small turns",
            "speed_change_small_p",
            "paper: p < .001",
        ),
        (
            "angular_speed_dps/large_turn",
            "angular speed, large turns",
            "angular_large_p",
            "paper: p = .576, not significant",
        ),
        (
            "angular_speed_dps/small_turn",
            "angular speed, small turns",
            "angular_small_p",
            "paper: p = .003",
        ),
    ]
    st, d = stage, label
    for key, what, pk, pnote in spec:
        p, summary = _test(m, key)
        rows.append(
            row(
                f"{d}: users differ in {what} (p)",
                "p",
                PAPER[pk],
                p,
                st,
                f"{pnote}; measured: {summary or 'no test'}",
            )
        )
    for key, pk in (
        ("speed_after_onset_mps/large_turn", "speed_large_F"),
        ("speed_after_onset_mps/small_turn", "speed_small_F"),
    ):
        t = get(m, "tests", key) or {}
        f_stat = t.get("statistic") if t.get("test") == "anova" else None
        rows.append(
            row(
                f"{d}: {key.split('/')[1].replace('_', ' ')} speed, ANOVA F",
                "F",
                PAPER[pk],
                f_stat,
                st,
                ""
                if f_stat is not None
                else f"no ANOVA ({t.get('test') or 'no test'}: {t.get('summary', '')})",
            )
        )
    return rows


def rows_timing(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. TLTRallstats, a formative stage: the timing of the turn sub-events."""
    rows: list[Row] = []
    st, d = stage, label
    ov = m.get("overall", {})
    for meas, (pm, psd) in {
        "reaction_s": ("reaction_s", "reaction_sd_s"),
        "whole_turn_s": ("whole_turn_s", "whole_turn_sd_s"),
        "feedback_reaction_s": ("feedback_reaction_s", "feedback_reaction_sd_s"),
    }.items():
        note = (
            ""
            if meas != "feedback_reaction_s" or m.get("feedback_available")
            else ("no heading feedback (I_H) in this data")
        )
        rows.append(row(f"{d}: {meas} mean", "s", PAPER[pm], get(ov, meas, "mean"), st, note))
        rows.append(row(f"{d}: {meas} SD", "s", PAPER[psd], get(ov, meas, "sd"), st, note))
    rows.append(
        row(f"{d}: turn_duration_s mean", "s", None, get(ov, "turn_duration_s", "mean"), st)
    )
    for key, pk, pnote in (
        ("reaction_s/all_turns", "reaction_p", "paper: F(8,236) = 2.15, p = .032"),
        ("whole_turn_s/all_turns", "whole_turn_p", "paper: p = .006"),
    ):
        p, summary = _test(m, key)
        rows.append(
            row(
                f"{d}: users differ in {key.split('/')[0]} (p)",
                "p",
                PAPER[pk],
                p,
                st,
                f"{pnote}; measured: {summary or 'no test'}",
            )
        )
    t = get(m, "tests", "reaction_s/all_turns") or {}
    rows.append(
        row(
            f"{d}: reaction_s, ANOVA F",
            "F",
            PAPER["reaction_F"],
            t.get("statistic") if t.get("test") == "anova" else None,
            st,
            t.get("summary", ""),
        )
    )
    return rows


def rows_distturns(stage: str, label: str, m: dict[str, Any]) -> list[Row]:
    """Fig. distturns, a formative stage: distances walked during turns (estimates)."""
    rows: list[Row] = []
    note = "estimate (see the text above)"
    st, d = stage, label
    prof = _profile_stats(m)
    for what, k in (("initial reaction", "reaction_m"), ("whole turn", "whole_turn_m")):
        v = [r[k] for r in prof.values() if k in r]
        rows.append(
            row(
                f"{d}: distance walked during the {what}, mean over users",
                "m",
                None,
                sum(v) / len(v) if v else None,
                st,
                note,
            )
        )
        rows.append(
            row(
                f"{d}: distance walked during the {what}, largest user",
                "m",
                None,
                max(v) if v else None,
                st,
            )
        )
    return rows


# ---------------------------------------------------------------------------- specs
_PREDICTION_PNG = (
    ("prediction_error.png", "{label}: end-point error and heading error by horizon, per model"),
)

COHORT = (
    FigureSpec(
        "turnssupp",
        rows_dataset,
        paper=("n_users", "n_samples", "hours", "localization_error_m"),
    ),
)
"""The cohort stage: the dataset rows of Fig. turnssupp."""

FORMATIVE = (
    FigureSpec(
        "turnssupp",
        rows_turnssupp,
        (("speed_around_turn.png", "{label}: speed around turn onsets, per user"),),
        paper=("n_users",),
    ),
    FigureSpec(
        "varturnssmallsupp",
        rows_varturns,
        (("per_user_bars.png", "{label}: per-user speed, speed change, angular speed"),),
        paper=tuple(k for k, line in TEX_LINES.items() if line in (532, 534)),
    ),
    FigureSpec(
        "TLTRallstats",
        rows_timing,
        (("subevent_boxplots.png", "{label}: timing of the turn sub-events"),),
        paper=tuple(k for k, line in TEX_LINES.items() if line in (536, 575)),
    ),
    FigureSpec("distturns", rows_distturns),
)
"""A formative stage: Figs. turnssupp, varturnssmallsupp, TLTRallstats and distturns."""

PREDICTION = (
    FigureSpec(
        "dynamicseval",
        rows_prediction,
        _PREDICTION_PNG,
        paper=("epe20_lstm_reparam_m", "epe20_lstm_velocity_m", "epe20_reparam_change"),
    ),
)
"""A leave-one-user-out prediction stage: Fig. dynamicseval."""

PREDICTION_STANDARD = (FigureSpec("dynamicseval", rows_prediction_standard, _PREDICTION_PNG),)
"""The ETH/UCY prediction stage: Fig. dynamicseval (against published figures)."""

ADAPTATION = (
    FigureSpec(
        "allaexy",
        rows_allaexy,
        (
            (
                "adaptation_20s.png",
                "{label}: ADE and EPE at 20 s vs minutes of the new user's data (all, turns)",
            ),
        ),
        paper=(
            *(k for pair in _SCHEME_PAPER.values() for k in pair),
            "experts_converge_min",
            "experts_vs_finetune_mh_time_ratio",
            "experts_turns_p",
            "experts_all_to_3min_p",
        ),
    ),
    FigureSpec(
        "allaexysupp",
        rows_allaexysupp,
        tuple(
            (f"{f}_{k}s.png", f"{{label}}: {what} at {k} s")
            for k in ("10", "5", "20")
            for f, what in (
                ("adaptation", "ADE and EPE vs minutes"),
                ("per_user", "EPE per test user vs minutes"),
            )
            if not (k == "20" and f == "adaptation")
        ),
    ),
)
"""An adaptation stage: Figs. allaexy and allaexysupp."""

NAVIGATION = (
    FigureSpec(
        "mpcres",
        rows_mpcres,
        (
            ("navigation.png", "metrics per policy with 95% intervals"),
            ("example_trials.png", "one trial's trajectories under each policy"),
        ),
        paper=("nav_trials", "nav_large_deviation_change"),
    ),
)
"""The navigation stage: Fig. mpcres."""
