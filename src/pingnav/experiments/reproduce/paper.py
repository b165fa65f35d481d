"""The paper's side of the reproduction: its numbers, its figures and what each stage
contributes to a figure (:class:`FigureSpec`).

The numbers are :data:`PAPER` (each with its line of ``../shared/paper/ping-corl2018.tex``
in :data:`TEX_LINES`); the figures the report has a section for are :data:`FIGURES`
(title) and :data:`FIGURE_TEXT` (what the section's table shows). A stage feeds figures
through :class:`FigureSpec` objects (:mod:`.figures`): how its rows are read from its
``metrics.json`` and which of its PNGs to show.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "FIGURES",
    "FIGURE_TEXT",
    "PAPER",
    "TEX_LINES",
    "FigureSpec",
    "Row",
    "get",
    "row",
]

Row = dict[str, Any]
"""One row of a figure's table: ``quantity``, ``unit``, ``paper``, ``measured``, ``gap``,
``stage``, ``note`` (``docs/reproduce.md``)."""

PAPER: dict[str, float] = {
    # Sec. 4 "Dataset" (tex line 279): 9 blind participants, localization error 1.8 m.
    "n_users": 9,
    "localization_error_m": 1.8,
    # Sec. 4 "Data Processing" (tex line 281): ~15K samples at 0.5 s, over two hours.
    "n_samples": 15000,
    "hours": 2.0,
    # Fig. dynamicseval, appendix "Additional Model Evaluation" (tex line 417): the 20 s
    # end-point error drops from 10.5 m (LSTM on s_dot^H) to 9.1 m (LSTM on s_hat^H),
    # the 13% improvement.
    "epe20_lstm_velocity_m": 10.5,
    "epe20_lstm_reparam_m": 9.1,
    "epe20_reparam_change": (9.1 - 10.5) / 10.5,
    # Fig. allaexy, Sec. 5.2 (tex line 313): reduction of the 20 s EPE over the whole
    # adaptation set: FineTune-MH 2.23 m (19.7%), FineTune 1.92 m (17.1%), Experts
    # 1.81 m (16.8%).
    "adapt20_reduction_m_finetune_mh": -2.23,
    "adapt20_reduction_finetune_mh": -0.197,
    "adapt20_reduction_m_finetune": -1.92,
    "adapt20_reduction_finetune": -0.171,
    "adapt20_reduction_m_experts": -1.81,
    "adapt20_reduction_experts": -0.168,
    # tex line 328: the experts reach FineTune-MH's performance "in half the time or less".
    "experts_vs_finetune_mh_time_ratio": 0.5,
    # tex line 330: the experts model converges "in under 2 minutes".
    "experts_converge_min": 2.0,
    # tex line 361: Experts beat the baselines on turn events (p < .001) and over all
    # events up to minute 3 (p < .01).
    "experts_turns_p": 0.001,
    "experts_all_to_3min_p": 0.01,
    # Fig. mpcres, Sec. 5.3 (tex line 378): 100 trials; 49% fewer large deviations
    # (over 1.5 m) with PING than with the non-adaptive baseline.
    "nav_trials": 100,
    "nav_large_deviation_change": -0.49,
    # Fig. varturnssmallsupp, appendix (tex line 532): speed after onset, large turns
    # F(8,130) = 5.7, p < .001; small turns F(8,106) = 2.63, p = .011; speed change
    # p < .001 for both.
    "speed_large_F": 5.7,
    "speed_large_p": 0.001,
    "speed_small_F": 2.63,
    "speed_small_p": 0.011,
    "speed_change_large_p": 0.001,
    "speed_change_small_p": 0.001,
    # tex line 534: angular speed, large turns p = .576 (not significant), small p = .003.
    "angular_large_p": 0.576,
    "angular_small_p": 0.003,
    # Fig. TLTRallstats (tex line 536): reaction to the heading feedback 0.91 s, SD 0.71.
    "feedback_reaction_s": 0.91,
    "feedback_reaction_sd_s": 0.71,
    # tex line 575: reaction time F(8,236) = 2.15, p = .032, mean 1.37 s, SD 1.08; whole
    # turn 3.54 s, SD 1.17, p = .006.
    "reaction_F": 2.15,
    "reaction_p": 0.032,
    "reaction_s": 1.37,
    "reaction_sd_s": 1.08,
    "whole_turn_s": 3.54,
    "whole_turn_sd_s": 1.17,
    "whole_turn_p": 0.006,
}
"""The paper's numbers the report compares with; each key's comment gives its tex line.
Bounds (``p < .001``, ``under 2 minutes``) are stored as the bound."""


TEX_LINES: dict[str, int] = {
    **dict.fromkeys(("n_users", "localization_error_m"), 279),
    **dict.fromkeys(("n_samples", "hours"), 281),
    **dict.fromkeys(("epe20_lstm_velocity_m", "epe20_lstm_reparam_m", "epe20_reparam_change"), 417),
    **dict.fromkeys(
        (
            "adapt20_reduction_m_finetune_mh",
            "adapt20_reduction_finetune_mh",
            "adapt20_reduction_m_finetune",
            "adapt20_reduction_finetune",
            "adapt20_reduction_m_experts",
            "adapt20_reduction_experts",
        ),
        313,
    ),
    "experts_vs_finetune_mh_time_ratio": 328,
    "experts_converge_min": 330,
    **dict.fromkeys(("experts_turns_p", "experts_all_to_3min_p"), 361),
    **dict.fromkeys(("nav_trials", "nav_large_deviation_change"), 378),
    **dict.fromkeys(
        (
            "speed_large_F",
            "speed_large_p",
            "speed_small_F",
            "speed_small_p",
            "speed_change_large_p",
            "speed_change_small_p",
        ),
        532,
    ),
    **dict.fromkeys(("angular_large_p", "angular_small_p"), 534),
    **dict.fromkeys(("feedback_reaction_s", "feedback_reaction_sd_s"), 536),
    **dict.fromkeys(
        (
            "reaction_F",
            "reaction_p",
            "reaction_s",
            "reaction_sd_s",
            "whole_turn_s",
            "whole_turn_sd_s",
            "whole_turn_p",
        ),
        575,
    ),
}
"""The line of the paper's tex each number of :data:`PAPER` is on."""

FIGURES: dict[str, str] = {
    "dynamicseval": "Fig. dynamicseval: improvement due to the reparameterization",
    "allaexy": "Fig. allaexy: adaptation to new users, 20 s prediction",
    "allaexysupp": "Fig. allaexysupp: adaptation to new users, 5 and 10 s prediction",
    "mpcres": "Fig. mpcres: navigation success with PING",
    "turnssupp": "Fig. turnssupp: individual differences in responding to turns",
    "varturnssmallsupp": "Fig. varturnssmallsupp: impact of instructions on speed",
    "TLTRallstats": "Fig. TLTRallstats: timing of turn sub-events",
    "distturns": "Fig. distturns: distance travelled during turns",
}
"""The paper's figures the report has a section for, by the figure's label."""


FIGURE_TEXT: dict[str, str] = {
    "dynamicseval": "The paper's numbers are on its 9 participants' data; the cohort is the "
    "simulated stand-in, WeAllWalk real blind walkers (dead-reckoned). ETH/UCY rows compare "
    "with the published constant-velocity figures the stage's metrics.json carries.",
    "allaexy": "Changes are of the mean EPE over the test users, from time 0 to the end of "
    "the adaptation set (the paper's 'once the entire adaptation set has been observed'); "
    "negative is a reduction. The shares count the time points after time 0 at which "
    "Experts is lower than the baseline with the paper's p (Wilcoxon, paired by window).",
    "allaexysupp": "The paper shows these curves without numbers.",
    "mpcres": "Walkers of the wide population on the embedded building, the same walkers "
    "and seeds under each policy.",
    "turnssupp": "Speed profiles are aligned at the turn onset T_S (the paper aligns at the "
    "instruction onset). The dataset rows compare the cohort with the paper's study.",
    "varturnssmallsupp": "The participant is the factor; ANOVA where every group passes "
    "Shapiro-Wilk, else Kruskal-Wallis (F only for ANOVA). p-values given as a bound in "
    "the paper (p < .001) are compared with the bound.",
    "TLTRallstats": "Timing over all found turns; the simulated cohort has heading feedback "
    "(I_H), WeAllWalk has none.",
    "distturns": "run_formative does not measure the distance walked per sub-event, so the "
    "rows are estimates from its metrics: per user, the mean speed profile around the turn "
    "onset T_S integrated over the user's mean reaction (T_S - reaction to T_S) and over "
    "the whole turn (to T_S + the mean turn duration). The paper shows the distributions "
    "without numbers ('can span several meters').",
}


@dataclass(frozen=True)
class FigureSpec:
    """What one stage contributes to one figure of the paper."""

    figure: str
    """The figure's label (a key of :data:`FIGURES`)."""
    rows: Callable[[str, str, dict[str, Any]], list[Row]]
    """``rows(stage, label, metrics)``: the figure's rows from the stage's
    ``metrics.json`` (``label``: the stage's data, e.g. ``simulated cohort``)."""
    pngs: tuple[tuple[str, str], ...] = ()
    """The stage's PNGs to show: ``(file, caption)``, ``{label}`` in the caption replaced
    by the stage's label."""
    paper: tuple[str, ...] = ()
    """The keys of :data:`PAPER` its rows compare with."""

    def paper_numbers(self) -> dict[str, tuple[float, int]]:
        """``{key: (the paper's number, its tex line)}`` of :attr:`paper`."""
        return {k: (PAPER[k], TEX_LINES[k]) for k in self.paper}


def row(
    quantity: str,
    unit: str,
    paper: float | None,
    measured: float | None,
    stage: str,
    note: str = "",
) -> Row:
    """One row of a figure's table; ``gap`` is ``measured - paper`` where both are
    finite numbers (non-finite ones become None)."""

    def num(v: Any) -> float | None:
        if v is None or isinstance(v, bool):
            return None if v is None else float(v)
        x = float(v)
        return x if math.isfinite(x) else None

    p, m = num(paper), num(measured)
    return {
        "quantity": quantity,
        "unit": unit,
        "paper": p,
        "measured": m,
        "gap": None if p is None or m is None else m - p,
        "stage": stage,
        "note": note,
    }


def get(d: Any, *keys: Any) -> Any:
    """``d[k0][k1]...``, or None where a key is absent or a level is not a dict."""
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


_DATA = {"cohort": "simulated cohort", "weallwalk": "WeAllWalk", "ethucy": "ETH/UCY"}
