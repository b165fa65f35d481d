"""The exploring guide (issue 14's counterfactual data): NavCog's rules re-timed, dropped
and added to at random, within its bounds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pingnav.experiments.navigation import NavigationConfig, NavigationError, new_walk, trial_route
from pingnav.mdp.actions import InstructionType
from pingnav.mdp.vocabulary import PLANNER_VOCABULARY
from pingnav.planning.exploring import ExploreConfig, ExploringPolicy

DROPPABLE = {
    i
    for i, w in enumerate(PLANNER_VOCABULARY)
    if w.type in (InstructionType.FORWARD, InstructionType.APPROACHING)
}


def _walk(index: int, cfg: ExploreConfig, seed: int) -> tuple[ExploringPolicy, object]:
    nav = NavigationConfig(seed=1000, trials=3)
    walk, _ = new_walk(index, "navcog", nav, {}, trial_route(nav, index))
    pol = ExploringPolicy(cfg, np.random.default_rng(seed))
    walk.policy = pol
    pol.reset(walk.route, walk.plan)
    log = walk.run()
    return pol, log


@pytest.fixture(scope="module")
def explored() -> list[tuple[ExploringPolicy, object]]:
    cfg = ExploreConfig(p_early=0.4, p_late=0.4, p_drop=0.5, add_rate_per_min=4.0)
    return [_walk(i, cfg, 7 + i) for i in range(3)]


def test_changes_stay_within_their_bounds(explored: list) -> None:
    c = ExploreConfig(p_early=0.4, p_late=0.4, p_drop=0.5, add_rate_per_min=4.0)
    kinds: set[str] = set()
    for pol, _ in explored:
        adds = []
        for ch in pol.changes:
            kinds.add(ch["kind"])
            if ch["kind"] == "late":
                assert 0.0 < ch["t_s"] - ch["rules_t_s"] <= c.max_delay_s + 1e-9
            elif ch["kind"] == "early" and ch["rules_t_s"] is not None:
                assert 0.0 <= ch["rules_t_s"] - ch["t_s"] <= c.lead_s + 2.0 + 1e-9
            elif ch["kind"] == "drop":
                assert ch["word"] in DROPPABLE  # never a turn, floor change or arrival
            elif ch["kind"] == "add":
                adds.append(ch["t_s"])
        assert all(b - a >= c.add_gap_s - 1e-9 for a, b in itertools.pairwise(adds))
    assert kinds == {"early", "late", "drop", "add"}  # every kind of change happens


def test_explored_walks_still_arrive_and_are_deterministic() -> None:
    """Under the default bounds every walker arrives (with the heavy exploration above,
    one of the three does not: the bounds matter); a stream gives one walk."""
    walks = [_walk(i, ExploreConfig(), 3 + i) for i in range(3)]
    assert all(log.arrived for _, log in walks)
    assert all(pol.changes for pol, _ in walks)
    again, log = _walk(0, ExploreConfig(), 3)
    assert again.changes == walks[0][0].changes
    assert np.array_equal(log.true, walks[0][1].true)


def test_no_exploration_is_the_rules() -> None:
    quiet = ExploreConfig(p_early=0.0, p_late=0.0, p_drop=0.0, add_rate_per_min=0.0)
    pol, log = _walk(1, quiet, 0)
    nav = NavigationConfig(seed=1000, trials=3)
    walk, _ = new_walk(1, "navcog", nav, {}, trial_route(nav, 1))
    ref = walk.run()
    assert pol.changes == []
    assert np.array_equal(log.true, ref.true)


def test_bad_config() -> None:
    with pytest.raises(ValueError, match="p_drop"):
        ExploreConfig(p_drop=1.5)
    with pytest.raises(ValueError, match="at most 1"):
        ExploreConfig(p_early=0.6, p_late=0.6)


def test_models_learn_from_an_exploring_cohort_when_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    import pingnav.cache as cache
    from pingnav.experiments.navigation import train_models

    seen: list = []
    real = cache.cached_cohort

    def spy(cfg, *a, **k):  # type: ignore[no-untyped-def]
        seen.append(cfg)
        return real(cfg, *a, **k)

    monkeypatch.setattr(cache, "cached_cohort", spy)
    cfg = NavigationConfig(
        policies=("mpc_agnostic",), cohort_users=1, model_updates=3, workers=1, cohort_explore=True
    )
    models = train_models(cfg)
    assert "agnostic" in models
    assert seen and seen[0].explore == ExploreConfig()  # recorded under the exploring guide
    ds, _, _ = real(seen[0])
    assert ds.provenance["policy"] == "exploring"


def test_heading_corrections_are_added_only_where_a_proceed_could_be() -> None:
    """``correction_rate_per_min``: "slight left/right" the rules would not give, on
    straight stretches at least ``add_gap_s`` after the last word; none by default, and
    the default guide's stream is the one it was."""
    from pingnav.mdp.vocabulary import index_of

    c = ExploreConfig(correction_rate_per_min=6.0)
    corr = {index_of("slight_left"), index_of("slight_right")}
    walks = [_walk(i, c, 11 + i) for i in range(2)]
    fixes = [ch for pol, _ in walks for ch in pol.changes if ch["kind"] == "correct"]
    assert fixes and {ch["word"] for ch in fixes} <= corr
    for pol, log in walks:
        words = sorted(e.onset_s for e in log.events if not e.instruction.is_vibration)
        for ch in (ch for ch in pol.changes if ch["kind"] == "correct"):
            before = [t for t in words if t < ch["t_s"] - 1e-9]
            assert not before or ch["t_s"] - before[-1] >= c.add_gap_s - 1e-9
    plain, log = _walk(0, ExploreConfig(), 3)
    again, log2 = _walk(0, ExploreConfig(correction_rate_per_min=0.0), 3)
    assert not any(ch["kind"] == "correct" for ch in plain.changes)
    assert again.changes == plain.changes and np.array_equal(log.true, log2.true)
    with pytest.raises(ValueError, match="correction_rate_per_min must be >= 0"):
        ExploreConfig(correction_rate_per_min=-1.0)
    with pytest.raises(NavigationError, match="0 without cohort_explore"):
        NavigationConfig(cohort_corrections_per_min=2.0)
