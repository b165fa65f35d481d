"""The counterfactual prediction check (issue 14): edits of a recorded walk's words, the
true change of return on copies with the same noise, and the models' predicted change."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pingnav.experiments.counterfactual import (
    CounterfactualConfig,
    CounterfactualError,
    Edit,
    _Edited,
    rank_correlation,
    run,
)
from pingnav.experiments.navigation import NavigationConfig
from pingnav.experiments.runner import LocalRunner
from pingnav.mdp.actions import Direction, Instruction, InstructionType
from pingnav.mdp.vocabulary import PLANNER_VOCABULARY, nearest_index

TURN = Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
K = nearest_index(TURN)


def test_an_early_word_is_said_at_the_start_and_the_rules_later_one_dropped() -> None:
    ed = _Edited(Edit("shift", K, 10.0, shift_s=-2.0), TURN)
    assert ed.filter(8.0, []) == [TURN]
    assert ed.filter(9.0, []) == []
    assert ed.filter(10.0, [TURN]) == []  # the rules' own utterance of it
    assert ed.filter(20.0, [TURN]) == [TURN]  # a later one is the rules' again


def test_a_late_word_is_held_and_said_after_the_shift() -> None:
    ed = _Edited(Edit("shift", K, 10.0, shift_s=3.0), TURN)
    assert ed.filter(10.0, [TURN]) == []
    assert ed.filter(12.0, []) == []
    assert ed.filter(13.0, []) == [TURN]
    assert ed.filter(14.0, []) == []


def test_drop_and_replace() -> None:
    drop = _Edited(Edit("drop", K, 10.0), TURN)
    assert drop.filter(10.0, [TURN]) == []
    assert drop.filter(30.0, [TURN]) == [TURN]
    rep = _Edited(Edit("replace", K, 10.0, replacement=3), TURN)
    assert rep.filter(10.0, [TURN]) == [PLANNER_VOCABULARY[3]]
    none = _Edited(None, None)
    assert none.filter(10.0, [TURN]) == [TURN]


def test_an_inserted_word_is_said_at_its_time_beside_the_rules_words() -> None:
    from pingnav.mdp.vocabulary import index_of

    j = index_of("slight_left")
    ins = _Edited(Edit("insert", j, 14.0), PLANNER_VOCABULARY[j])
    assert ins.filter(13.9, [TURN]) == [TURN]
    assert ins.filter(14.0, [TURN]) == [TURN, PLANNER_VOCABULARY[j]]
    assert ins.filter(14.1, []) == []
    assert Edit("insert", j, 14.0).label() == "insert slight_turn"


def test_inserts_follow_each_edited_word_on_the_tick_grid() -> None:
    from pingnav.experiments.counterfactual import _choose_edits
    from pingnav.mdp.vocabulary import index_of

    cfg = CounterfactualConfig(
        events_per_walk=2, insert_words=("slight_left", "slight_right"), insert_after_s=4.04
    )
    words = [(40.0, TURN), (70.3, TURN)]
    edits = _choose_edits(cfg, words, np.random.default_rng(0))
    ins = [e for e, _ in edits if e.kind == "insert"]
    assert [(e.word, e.t0_s) for e in ins] == [
        (index_of("slight_left"), 44.0),
        (index_of("slight_right"), 44.0),
        (index_of("slight_left"), 74.3),
        (index_of("slight_right"), 74.3),
    ]
    assert len(edits) == 2 * (6 + 1 + 1 + 2)
    with pytest.raises(CounterfactualError, match="insert_words: unknown or not allowed"):
        CounterfactualConfig(insert_words=("forward",))
    with pytest.raises(CounterfactualError, match="insert_after_s"):
        CounterfactualConfig(insert_after_s=0.0)


def test_rank_correlation_known_answers() -> None:
    t = np.arange(10.0)
    assert rank_correlation(t, t)["spearman"] == pytest.approx(1.0)
    assert rank_correlation(-t, t)["spearman"] == pytest.approx(-1.0)
    flat = rank_correlation(np.zeros(10), t)  # a model blind to the words ranks nothing
    assert flat["spearman"] == 0.0 and flat["ci95"] is None
    r = rank_correlation(t + np.random.default_rng(0).normal(0, 2, 10), t)
    lo, hi = r["ci95"]
    assert lo < r["spearman"] < hi


def test_seed_0_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CounterfactualError, match="seed 0"):
        run(CounterfactualConfig(seed=0, models=("constant_velocity",)), tmp_path)
    with pytest.raises(CounterfactualError, match="unknown models"):
        CounterfactualConfig(models=("nope",))


@pytest.mark.slow
def test_blind_model_near_0_true_simulator_high(tmp_path: Path) -> None:
    """On one held-out walker: the model that ignores instructions (constant velocity)
    predicts no change for any edit (correlation 0); the walker's true simulator under
    fresh noise (the bound of any model) ranks the true changes well."""
    cfg = CounterfactualConfig(
        walkers=1,
        events_per_walk=2,
        insert_words=("slight_left",),
        models=("constant_velocity", "oracle"),
        navigation=NavigationConfig(cohort_users=2),
        workers=1,
    )
    m = run(cfg, tmp_path, runner=LocalRunner(1))
    assert m["n_pairs"] == 18 and m["true_change_nonzero"] > 0
    assert set(m["by_kind"]) == {"shift", "drop", "replace", "insert"}
    assert m["by_kind"]["insert"]["constant_velocity"]["n"] == 2
    assert all(p["predicted_change"]["constant_velocity"] == 0.0 for p in m["pairs"])
    assert m["models"]["constant_velocity"]["spearman"] == 0.0
    assert m["models"]["oracle"]["spearman"] > 0.4
    for name in ("metrics.json", "config.json", "report.md", "counterfactual.png"):
        assert (tmp_path / name).is_file()


def test_cli_refuses_the_evaluation_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pingnav.cli import main

    out = tmp_path / "cf"
    assert main(["benchmark", "counterfactual", "--out", str(out), "--seed", "0"]) == 2
    err = capsys.readouterr().err
    assert "seed 0 is the navigation evaluation's" in err and "Traceback" not in err
    assert not out.exists()
