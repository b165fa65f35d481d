"""The formative analysis: sub-event detection on known trajectories, the choice of test,
known answers on synthetic users, runs on a small simulated cohort and on real WeAllWalk
users, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from pingnav.data.schema import (
    Dataset,
    UserInfo,
    Walk,
    instructions_frame,
    samples_frame,
    save_dataset,
)
from pingnav.data.subevents import SubeventConfig, SubeventsNotFound, detect_turn_subevents
from pingnav.errors import PingnavError
from pingnav.experiments.formative import (
    MEASURES,
    FormativeConfig,
    FormativeError,
    analyze,
    choose_and_test,
    classify_instruction,
    format_p,
    run,
    run_formative,
)
from pingnav.mdp.actions import Direction, Instruction, InstructionType

TURN_LEFT = Instruction(InstructionType.TURN, Direction.LEFT, 90.0)
TURN_RIGHT = Instruction(InstructionType.TURN, Direction.RIGHT, 90.0)
FORWARD = Instruction(InstructionType.FORWARD, Direction.AHEAD, 15.0)
VIB_REACHED = Instruction(InstructionType.VIBRATE_HEADING_REACHED)

OUTPUT_FILES = (
    "metrics.json",
    "report.md",
    "config.json",
    "turns.csv",
    "per_user_bars.png",
    "subevent_boxplots.png",
    "speed_around_turn.png",
)
METRICS_KEYS = {
    "dataset",
    "pose_used",
    "pose_requested",
    "n_users",
    "users",
    "n_turns",
    "n_observations",
    "feedback_available",
    "n_feedback",
    "instruction_types",
    "per_user",
    "subevents",
    "overall",
    "tests",
    "speed_around_turn",
    "sample_period_s",
    "notes",
}
TEST_KEYS = {"test", "statistic_name", "statistic", "df", "p", "significant", "n_per_user"}


# ---------------------------------------------------------------------------- helpers
def heading_ramp(
    t: np.ndarray, pieces: list[tuple[float, float, float]], h0_deg: float = 0.0
) -> np.ndarray:
    """Heading [deg] that is constant except for rotations ``(start_s, rate_dps,
    amount_deg)`` (signed amount: positive left), each at a constant rate."""
    h = np.full_like(t, h0_deg)
    for start, rate, amount in pieces:
        dur = abs(amount) / rate
        h += math.copysign(1.0, amount) * rate * np.clip(t - start, 0.0, dur)
    return h


def walk_of(
    wid: str,
    user: str,
    t: np.ndarray,
    heading_deg: np.ndarray,
    events: list[tuple[float, float, Instruction]],
    *,
    speed_mps: float = 1.0,
) -> Walk:
    """A walk along ``heading_deg`` at a constant speed, the pose known exactly."""
    h = np.radians(heading_deg)
    dt = np.diff(t, prepend=t[0])
    x = np.cumsum(speed_mps * dt * np.cos(h))
    y = np.cumsum(speed_mps * dt * np.sin(h))
    wrapped = (h + math.pi) % (2 * math.pi) - math.pi
    true = np.stack([x, y, wrapped, np.zeros_like(t)], axis=1)
    return Walk(wid, user, "r", samples_frame(t, true, None, wid), instructions_frame(events, wid))


def synthetic_users(
    reactions_s: dict[str, float],
    speeds_mps: dict[str, float],
    *,
    n_turns: int = 6,
    dt: float = 0.1,
    seed: int = 0,
) -> Dataset:
    """One walk per user with ``n_turns`` right-angle turns (alternately left and right):
    "Turn ..." every 15 s from 10 s, the rotation starting ``reaction`` (+- 0.15 s) later
    at 45 deg/s, the heading-reached vibration 1.5 s into the rotation, and "Proceed"
    8 s before every turn."""
    rng = np.random.default_rng(seed)
    walks, users = [], {}
    t = np.arange(0.0, 10.0 + 15.0 * n_turns + 1e-9, dt)
    for user, react in reactions_s.items():
        pieces, events = [], []
        for k in range(n_turns):
            i_s = 10.0 + 15.0 * k
            start = i_s + react + float(rng.uniform(-0.15, 0.15))
            left = k % 2 == 0
            pieces.append((start, 45.0, 90.0 if left else -90.0))
            events.append((i_s - 8.0, i_s - 6.8, FORWARD))
            events.append((i_s, i_s + 0.8, TURN_LEFT if left else TURN_RIGHT))
            events.append((start + 1.5, start + 1.9, VIB_REACHED))
        walks.append(
            walk_of(
                f"{user}-w", user, t, heading_ramp(t, pieces), events, speed_mps=speeds_mps[user]
            )
        )
        users[user] = UserInfo(user)
    return Dataset("synthetic", walks, users, sample_period_s=dt)


# ---------------------------------------------------------------------------- sub-events
@pytest.mark.parametrize("dt", [0.1, 0.25, 0.5])
@pytest.mark.parametrize("direction", ["left", "right"])
def test_subevents_of_a_known_turn(dt: float, direction: str) -> None:
    # "Turn left" at 10 s; the walker starts turning at 11.5 s at 45 deg/s until 90 deg
    t = np.arange(0.0, 25.0 + 1e-9, dt)
    sign = 1.0 if direction == "left" else -1.0
    h = heading_ramp(t, [(11.5, 45.0, sign * 90.0)], h0_deg=170.0)  # crosses +-180
    se = detect_turn_subevents(t, np.radians(h), 10.0, 10.8, direction, amount_deg=90.0)
    assert (se.i_s, se.i_e, se.i_h) == (10.0, 10.8, None)
    assert se.reaction_s == pytest.approx(1.5, abs=dt)
    assert se.turn_duration_s == pytest.approx(2.0, abs=dt)
    assert se.whole_turn_s == pytest.approx(3.5, abs=dt)
    assert se.turned_deg == pytest.approx(90.0, abs=2.0)
    assert se.feedback_reaction_s is None


@pytest.mark.parametrize(("rate_dps", "amount_deg"), [(20.0, 90.0), (90.0, 90.0), (45.0, 30.0)])
def test_onset_does_not_depend_on_turn_speed(rate_dps: float, amount_deg: float) -> None:
    """A threshold alone detects slow turns late; the knee fit removes that bias."""
    t = np.arange(0.0, 30.0 + 1e-9, 0.1)
    h = heading_ramp(t, [(11.5, rate_dps, amount_deg)])
    se = detect_turn_subevents(t, np.radians(h), 10.0, 10.8, "left")
    assert se.reaction_s == pytest.approx(1.5, abs=0.1)
    assert se.turn_duration_s == pytest.approx(amount_deg / rate_dps, abs=0.1)


@pytest.mark.parametrize("phase", [0.0, 1.6, 3.1, 4.7])
def test_subevents_through_gait_sway(phase: float) -> None:
    """A hand-held phone's heading sways +-15 deg with every stride (0.85 Hz, WeAllWalk):
    the raw heading rate is over 15 deg/s most of the time, the sub-events still come out
    within one sample."""
    t = np.arange(0.0, 25.0 + 1e-9, 0.1)
    h = heading_ramp(t, [(11.5, 45.0, 90.0)]) + 15.0 * np.sin(2 * np.pi * 0.85 * t + phase)
    assert np.mean(np.abs(np.gradient(h, t)) > 15.0) > 0.5
    se = detect_turn_subevents(t, np.radians(h), 10.0, 10.8, "left")
    assert se.reaction_s == pytest.approx(1.5, abs=0.1)
    assert se.turn_duration_s == pytest.approx(2.0, abs=0.1)


def test_feedback_and_a_pause_part_way() -> None:
    # 45 deg, a 0.6 s pause (shorter than settle_s), 45 deg more; vibration at 13.2 s
    t = np.arange(0.0, 25.0 + 1e-9, 0.1)
    h = heading_ramp(t, [(11.5, 45.0, 45.0), (13.1, 45.0, 45.0)])
    se = detect_turn_subevents(t, np.radians(h), 10.0, 10.8, "left", feedback_s=13.2)
    assert se.reaction_s == pytest.approx(1.5, abs=0.1)
    assert se.t_e == pytest.approx(14.1, abs=0.1)  # the pause did not end the turn
    assert se.i_h == 13.2
    assert se.feedback_reaction_s == pytest.approx(14.1 - 13.2, abs=0.1)


def test_turned_back_then_turned_again() -> None:
    """Turn, turn back (off a wall), turn again: T_S is the first rotation, T_E the end
    of the whole re-orientation."""
    t = np.arange(0.0, 30.0 + 1e-9, 0.1)
    h = heading_ramp(t, [(11.5, 45.0, 90.0), (14.5, 45.0, -90.0), (18.0, 45.0, 90.0)])
    se = detect_turn_subevents(t, np.radians(h), 10.0, 10.8, "left")
    assert se.t_s == pytest.approx(11.5, abs=0.1)
    assert se.t_e == pytest.approx(20.0, abs=0.1)


@pytest.mark.parametrize(
    ("pieces", "direction", "reason"),
    [
        ([(11.5, 45.0, 90.0)], "right", "no_turn_onset"),  # turned the other way
        ([(11.5, 45.0, 8.0)], "left", "no_turn_onset"),  # a wobble, not a turn
        ([], "left", "no_turn_onset"),  # never turned
        ([(7.5, 45.0, 90.0)], "left", "turned_before_onset"),  # the instruction came late
        ([(9.6, 20.0, 90.0)], "left", "turning_at_onset"),  # began before I_S
        ([(11.5, 45.0, 90.0), (13.8, 45.0, -90.0)], "left", "no_end"),  # turned back
    ],
)
def test_sub_events_not_found_are_not_guessed(
    pieces: list[tuple[float, float, float]], direction: str, reason: str
) -> None:
    t = np.arange(0.0, 25.0 + 1e-9, 0.1)
    h = heading_ramp(t, pieces)
    with pytest.raises(SubeventsNotFound) as e:
        detect_turn_subevents(t, np.radians(h), 10.0, 10.8, direction, amount_deg=90.0)
    assert e.value.reason == reason


def test_turn_classes() -> None:
    assert classify_instruction("turn", 90.0) == "large_turn"
    assert classify_instruction("turn", 180.0) == "large_turn"
    assert classify_instruction("turn", None) == "large_turn"
    assert classify_instruction("turn", 45.0) == "small_turn"
    assert classify_instruction("slight_turn", 30.0) == "small_turn"
    assert classify_instruction("diagonal_turn", 45.0) == "small_turn"
    assert classify_instruction("forward", 15.0) == "forward"
    assert classify_instruction("vibrate_heading_reached", None) is None
    assert classify_instruction("none", None) is None


# ---------------------------------------------------------------------------- tests
def test_anova_for_normal_groups() -> None:
    rng = np.random.default_rng(1)
    groups = {f"P{i}": rng.normal(1.0 + 0.5 * i, 0.5, 40).tolist() for i in range(3)}
    assert all(stats.shapiro(v).pvalue > 0.05 for v in groups.values())
    res = choose_and_test(groups, alpha=0.05)
    assert res["test"] == "anova" and res["statistic_name"] == "F" and res["normal"]
    assert res["df"] == [2, 117]
    ref = stats.f_oneway(*groups.values())
    assert res["statistic"] == pytest.approx(ref.statistic, rel=1e-5)
    assert res["p"] == pytest.approx(ref.pvalue, abs=1e-8)
    assert res["significant"] is True and res["n_per_user"] == {"P0": 40, "P1": 40, "P2": 40}
    assert res["summary"] == f"F(2, 117) = {ref.statistic:.2f}, p < .001"


def test_kruskal_for_clearly_non_normal_groups() -> None:
    rng = np.random.default_rng(2)
    groups = {f"P{i}": (rng.exponential(1.0, 30) ** 3 * (1 + i)).tolist() for i in range(3)}
    groups["P9"] = [1.0]  # one observation: left out
    res = choose_and_test(groups)
    assert res["test"] == "kruskal" and res["statistic_name"] == "H" and not res["normal"]
    assert min(p for p in res["shapiro_p"].values() if p is not None) < 0.05
    assert res["df"] == [2]
    ref = stats.kruskal(*(groups[f"P{i}"] for i in range(3)))
    assert res["statistic"] == pytest.approx(ref.statistic, rel=1e-5)
    assert res["p"] == pytest.approx(ref.pvalue, abs=1e-8)
    assert res["excluded_users"] == {"P9": 1} and "P9" not in res["n_per_user"]
    assert res["summary"].startswith("H(2) = ")


def test_same_distribution_is_not_significant_and_too_few_users_is_no_test() -> None:
    rng = np.random.default_rng(3)
    same = {f"P{i}": rng.normal(0.0, 1.0, 50).tolist() for i in range(4)}
    res = choose_and_test(same)
    assert res["test"] == "anova" and res["p"] > 0.05 and res["significant"] is False
    one = choose_and_test({"P1": [1.0, 2.0, 3.0], "P2": [4.0]})
    assert one["test"] is None and "fewer than 2 users" in one["reason"]
    assert one["excluded_users"] == {"P2": 1}


def test_p_values_in_apa_style() -> None:
    assert format_p(0.0031) == "p = .003"
    assert format_p(0.0004) == "p < .001"
    assert format_p(0.5) == "p = .500"


# ---------------------------------------------------------------------------- whole runs
def test_known_answers_on_synthetic_users(tmp_path: Path) -> None:
    reactions = {"A": 0.8, "B": 1.6, "C": 2.8}
    speeds = {"A": 0.8, "B": 1.0, "C": 1.2}
    ds = synthetic_users(reactions, speeds)
    m = run_formative(ds, tmp_path / "out")
    assert m["pose_used"] == "true" and m["n_users"] == 3
    assert m["n_turns"]["found"] == 18 and m["n_turns"]["skipped"] == 0
    assert m["feedback_available"] and m["n_feedback"] == 18
    for u, r in reactions.items():
        sub = m["subevents"][u]
        assert sub["reaction_s"]["mean"] == pytest.approx(r, abs=0.1)
        assert sub["reaction_s"]["n"] == 6
        assert sub["turn_duration_s"]["mean"] == pytest.approx(2.0, abs=0.1)
        assert sub["whole_turn_s"]["mean"] == pytest.approx(r + 2.0, abs=0.15)
        assert sub["feedback_reaction_s"]["mean"] == pytest.approx(0.5, abs=0.1)
        pu = m["per_user"][u]
        assert pu["speed_after_onset_mps"]["large_turn"]["mean"] == pytest.approx(
            speeds[u], rel=0.02
        )
        assert pu["speed_change_mps"]["forward"]["mean"] == pytest.approx(0.0, abs=0.02)
        # 90 deg within the 6 s window
        assert pu["angular_speed_dps"]["large_turn"]["mean"] == pytest.approx(15.0, abs=1.0)
        assert pu["angular_speed_dps"]["forward"]["mean"] < 1.0
    react = m["tests"]["reaction_s/all_turns"]
    assert react["significant"] is True and react["df"][0] == 2
    assert m["tests"]["speed_after_onset_mps/large_turn"]["significant"] is True
    again = analyze(ds)
    again.pop("_turns")
    assert json.loads(json.dumps(again)) == json.loads((tmp_path / "out/metrics.json").read_text())


def test_small_cohort_writes_every_output(tmp_path: Path) -> None:
    from pingnav.engine.cohort import CohortConfig, generate_cohort

    ds, _ = generate_cohort(CohortConfig(n_users=3, routes=("route1",), repeats=1))
    out = tmp_path / "formative"
    m = run_formative(ds, out)
    for name in OUTPUT_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in OUTPUT_FILES[4:]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob(".*")), "temporary files left behind"
    saved = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert set(saved) == METRICS_KEYS and saved == json.loads(json.dumps(m))
    assert saved["pose_used"] == "true" and saved["n_users"] == 3
    assert saved["users"] == ["P1", "P2", "P3"] and saved["feedback_available"] is True
    nt = saved["n_turns"]
    assert nt["found"] + nt["skipped"] == nt["total"] and nt["found"] >= 6
    assert sum(nt["skip_reasons"].values()) == nt["skipped"]
    assert {"large_turn", "small_turn", "forward", "approaching"} <= set(saved["instruction_types"])
    for u in saved["users"]:
        assert set(saved["per_user"][u]) == set(MEASURES)
        for c, s in saved["per_user"][u]["speed_after_onset_mps"].items():
            assert set(s) == {"mean", "sd", "n"}, c
            if s["n"]:
                assert 0.0 < s["mean"] < 2.0
        assert set(saved["subevents"][u]) == {
            "reaction_s",
            "whole_turn_s",
            "turn_duration_s",
            "feedback_reaction_s",
        }
        assert len(saved["speed_around_turn"][u]["t_s"]) == 101
    for key, t in saved["tests"].items():
        measure, itype = key.split("/")
        assert measure in MEASURES and (itype in saved["instruction_types"] or "turn" in itype)
        if t["test"] is not None:
            assert TEST_KEYS <= set(t) and t["test"] in ("anova", "kruskal")
            assert len(t["df"]) == (2 if t["test"] == "anova" else 1)
            assert 0.0 <= t["p"] <= 1.0 and t["significant"] == (t["p"] < 0.05)
    assert "reaction_s/all_turns" in saved["tests"]
    assert "angular_speed_dps/small_turn" in saved["tests"]
    turns = pd.read_csv(out / "turns.csv")
    assert len(turns) == nt["total"] and turns["T_S"].notna().sum() == nt["found"]
    found = turns.dropna(subset=["T_S"])
    assert (found["T_S"] >= found["I_S"] - 1e-6).all() and (found["T_E"] >= found["T_S"]).all()
    n_reaction = sum(saved["subevents"][u]["reaction_s"]["n"] for u in saved["users"])
    assert n_reaction == nt["found"]
    report = (out / "report.md").read_text(encoding="utf-8")
    first = next(t for t in saved["tests"].values() if t["test"] is not None)
    assert first["summary"] in report and "pose used: **true**" in report
    cfg = json.loads((out / "config.json").read_text(encoding="utf-8"))
    assert cfg["window_s"] == 6.0 and cfg["alpha"] == 0.05 and cfg["pose_used"] == "true"
    assert cfg["subevents"]["rate_threshold_dps"] == 15.0


def test_real_weallwalk_cane_users(shared_data: Path, tmp_path: Path) -> None:
    from pingnav.data.importers import import_weallwalk

    ds = import_weallwalk(shared_data / "weallwalk", subjects=[1, 2], groups=["WC"])
    m = run_formative(ds, tmp_path / "ww")
    assert m["pose_used"] == "est" and m["n_users"] == 2
    assert m["feedback_available"] is False and m["n_feedback"] == 0
    assert not any(k.startswith("feedback_reaction_s/") for k in m["tests"])
    assert any("no heading feedback" in n for n in m["notes"])
    report = (tmp_path / "ww/report.md").read_text(encoding="utf-8")
    assert "no heading feedback" in report
    assert m["n_turns"]["found"] >= 0.8 * m["n_turns"]["total"]
    for u in m["users"]:
        sub = m["subevents"][u]
        assert sub["reaction_s"]["n"] >= 10 and sub["feedback_reaction_s"]["n"] == 0
        # WeAllWalk's right-angle turns take about 2 s; a turn is not an instant
        assert 1.0 < sub["turn_duration_s"]["mean"] < 5.0
        assert 0.0 <= sub["reaction_s"]["mean"] < 4.0
    assert m["tests"]["reaction_s/all_turns"]["test"] in ("anova", "kruskal")


def test_run_on_a_saved_dataset_matches_run_formative(tmp_path: Path) -> None:
    """The contract's ``run`` reads the dataset folder of its config and writes what
    ``run_formative`` writes on the loaded dataset, config.json naming the folder."""
    ds = synthetic_users({"A": 1.0, "B": 2.0}, {"A": 1.0, "B": 1.0}, n_turns=3)
    folder = save_dataset(ds, tmp_path / "ds")
    seen: list[tuple[str, int, int]] = []
    out = tmp_path / "out"
    m = run(
        FormativeConfig(dataset_dir=folder, window_s=5.0),
        out,
        progress=lambda *a: seen.append(a),
    )
    assert seen == [("formative", 0, 1), ("formative", 1, 1)]
    for name in OUTPUT_FILES:
        assert (out / name).is_file(), name
    assert "Differences between users" in (out / "report.md").read_text(encoding="utf-8")
    config = json.loads((out / "config.json").read_text())
    assert config["window_s"] == 5.0 and config["dataset_dir"] == str(folder)
    assert config["subevents"] == json.loads(json.dumps(SubeventConfig().__dict__))
    direct = run_formative(ds, tmp_path / "direct", window_s=5.0)
    assert (out / "metrics.json").read_bytes() == (
        tmp_path / "direct" / "metrics.json"
    ).read_bytes()
    assert m == direct
    with pytest.raises(PingnavError):
        run(FormativeConfig(dataset_dir=tmp_path / "missing"), tmp_path / "o2")


# ---------------------------------------------------------------------------- bad input
def _single(events: list[tuple[float, float, Instruction]], turns: bool = True) -> Dataset:
    t = np.arange(0.0, 60.0 + 1e-9, 0.1)
    pieces = [(on + 1.0, 45.0, 90.0) for on, _, ins in events if ins.is_turn] if turns else []
    w = walk_of("w", "U", t, heading_ramp(t, pieces), events)
    return Dataset("bad", [w], {"U": UserInfo("U")})


def test_bad_input_names_the_problem(tmp_path: Path) -> None:
    out = tmp_path / "out"
    cases = [
        (_single([]), "has no instructions"),
        (_single([(5.0, 5.4, VIB_REACHED)]), "has no instructions"),
        (_single([(5.0, 6.0, FORWARD), (20.0, 21.0, FORWARD)]), "has no turn instructions"),
        (
            _single([(5.0, 6.0, TURN_LEFT), (25.0, 26.0, TURN_LEFT)], turns=False),
            "no user has at least 2 turns",
        ),
        (Dataset("empty", [], {}), "has no walks"),
    ]
    for ds, words in cases:
        with pytest.raises(FormativeError, match=words) as e:
            run_formative(ds, out)
        assert isinstance(e.value, PingnavError)
    with pytest.raises(FormativeError, match="no_turn_onset 2"):
        run_formative(cases[3][0], out)
    good = _single([(5.0, 6.0, TURN_LEFT), (25.0, 26.0, TURN_LEFT)])
    with pytest.raises(FormativeError, match="window_s"):
        run_formative(good, out, window_s=0.0)
    with pytest.raises(FormativeError, match="alpha"):
        run_formative(good, out, alpha=1.5)
    with pytest.raises(FormativeError, match="pose must be"):
        run_formative(good, out, pose="gps")
    with pytest.raises(FormativeError, match="no est poses"):
        run_formative(good, out, pose="est")
    assert not out.exists(), "nothing is written for bad input"
    m = run_formative(good, out)
    assert m["n_turns"]["found"] == 2 and m["tests"]["reaction_s/all_turns"]["test"] is None


# ---------------------------------------------------------------------------- validation
def test_turn_onsets_match_the_simulated_walkers_own() -> None:
    """On guided walks at 0.1 s, T_S is within one sample of the simulated walker's own
    rotation onset (its TURN_ONSET event) for most turns."""
    from pingnav.building.default import ROUTES, default_building
    from pingnav.building.route import plan_route
    from pingnav.experiments.formative import _collect
    from pingnav.mdp.state import Pose
    from pingnav.planning.navcog import NavCogPolicy
    from pingnav.sensing.particle_filter import Localizer
    from pingnav.sensing.phone import PhoneSensors, SensorConfig
    from pingnav.simulation import WalkConfig, run_guided_walk
    from pingnav.walkers.profile import sample_profile
    from pingnav.walkers.walker import EventKind, Walker

    plan = default_building()
    errors = []
    for seed, name in [(0, "route1"), (1, "route2"), (2, "route3")]:
        route = plan_route(plan, *ROUTES[name])
        s = np.random.SeedSequence(seed).spawn(4)
        x, y, fl, hd = route.pose_at(0.0)
        start = Pose(x, y, hd, fl)
        walker = Walker(
            plan, sample_profile(np.random.default_rng(s[0])), start, np.random.default_rng(s[1])
        )
        sc = SensorConfig()
        log = run_guided_walk(
            plan,
            route,
            walker,
            NavCogPolicy(),
            PhoneSensors(plan, sc, np.random.default_rng(s[2])),
            Localizer(plan, sc, np.random.default_rng(s[3]), start=start),
            WalkConfig(max_time_s=400.0),
        )
        wid = f"{name}-{seed}"
        events = [(e.onset_s, e.end_s, e.instruction) for e in log.events]
        w = Walk(
            wid,
            "U",
            name,
            samples_frame(log.t_s, log.true, log.est, wid),
            instructions_frame(events, wid),
        )
        onsets = np.array([e.t_s for e in walker.events if e.kind == EventKind.TURN_ONSET])
        col = _collect(Dataset("v", [w], {"U": UserInfo("U")}), "true", 6.0, SubeventConfig(), True)
        for r in col.turns:
            if r["skip_reason"] is None:
                near = onsets[(onsets >= r["I_S"] - 0.05) & (onsets <= r["I_S"] + 12.0)]
                if len(near):
                    errors.append(float(np.min(np.abs(near - r["T_S"]))))
    assert len(errors) >= 10
    assert np.mean(np.asarray(errors) <= 0.1 + 1e-6) >= 0.8
