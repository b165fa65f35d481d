"""The adaptation experiment: the split, the 30 s stream, and --quick end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pingnav.cli import main
from pingnav.data.schema import save_dataset
from pingnav.dynamics.spec import FeatureSpec
from pingnav.dynamics.transitions import build_transitions
from pingnav.engine.cohort import CohortConfig, generate_cohort
from pingnav.experiments.adaptation import AdaptationError, split_user, stream_batches
from pingnav.personalization.schemes import SCHEME_NAMES


@pytest.fixture(scope="module")
def small_cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three simulated users, each walking route1 then route3."""
    ds, _ = generate_cohort(
        CohortConfig(seed=5, n_users=3, guide_dog_users=0, routes=("route1", "route3"))
    )
    folder = tmp_path_factory.mktemp("adapt") / "cohort"
    save_dataset(ds, folder)
    return folder


def _ts(folder: Path):  # type: ignore[no-untyped-def]
    from pingnav.data.schema import load_dataset

    return build_transitions(load_dataset(folder), FeatureSpec(surroundings="none"))


def test_split_routes_1_2_adapt_route_3_tests(small_cohort: Path) -> None:
    ts = _ts(small_cohort)
    a, t, rule = split_user(ts, "P1")
    assert {s.route_id for s in a} == {"route1"}
    assert {s.route_id for s in t} == {"route3"}
    assert "route3 tests" in rule
    # temporally disjoint: no walk is in both sets
    assert not ({s.walk_id for s in a} & {s.walk_id for s in t})


def test_split_needs_two_routes(small_cohort: Path) -> None:
    ts = _ts(small_cohort).where(lambda s: s.route_id == "route1")
    with pytest.raises(AdaptationError, match="two routes are needed"):
        split_user(ts, "P1")


def test_stream_batches_cover_every_step_once(small_cohort: Path) -> None:
    ts = _ts(small_cohort)
    a, _, _ = split_user(ts, "P2")
    batches = stream_batches(a, 60)
    sizes = [sum(p.n_steps - 1 for p in b) for b in batches]  # a piece's first step is context
    assert all(s == 60 for s in sizes[:-1]) and 0 < sizes[-1] <= 60
    # every step after a segment's first is a target exactly once, in walking order
    targets = sum(sizes)
    assert targets == sum(s.n_steps - 1 for s in a)
    t_seen = np.concatenate([p.t_s[1:-1] for b in batches for p in b])
    assert len(np.unique(t_seen)) == len(t_seen)


def test_quick_adaptation_end_to_end(small_cohort: Path, tmp_path: Path) -> None:
    out = tmp_path / "adapt"
    rc = main(
        [
            "experiment",
            "adaptation",
            str(small_cohort),
            "--out",
            str(out),
            "--quick",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["curves"]) == set(SCHEME_NAMES)
    for s in SCHEME_NAMES:
        for h in ("5", "10"):
            for subset in ("all", "turns"):
                pts = m["curves"][s][h][subset]
                assert pts[0]["minutes"] == 0.0 and len(pts) >= 2
                assert set(pts[0]) == {"minutes", "ade_m", "epe_m", "sd_epe_m", "n_users"}
        assert s in m["time_to_converge_min"]
    assert m["dataset"]["test_users"] == ["P1", "P2", "P3"]
    assert m["curves"]["experts"]["10"]["all"][-1]["minutes"] <= 3.0 + 1e-9
    # a full 30 s batch is half a minute of data (the context step of a piece not counted)
    assert m["per_user"]["P1"]["experts"]["10"]["all"][1]["minutes"] == pytest.approx(0.5)
    # the curve at 0.5 min is the one after the first update, not the time-0 one
    assert (
        m["curves"]["scratch"]["10"]["all"][1]["epe_m"]
        != (m["curves"]["scratch"]["10"]["all"][0]["epe_m"])
    )
    # Experts against each baseline, per time point
    assert set(m["tests"]) == set(SCHEME_NAMES) - {"experts"}
    row = m["tests"]["scratch"]["turns"][1]
    assert {"minutes", "mean_diff_m", "p", "n"} <= set(row)
    # paired by user, with a 95% interval, and every user's own curve in report.md
    row_u = m["tests_users"]["finetune"]["all"][1]
    lo, hi = row_u["ci95_m"]
    assert lo <= row_u["mean_diff_m"] <= hi and row_u["n"] == 3
    report = (out / "report.md").read_text()
    assert "Per user: EPE at 10 s" in report
    assert all(f"| {u} | experts |" in report for u in ("P1", "P2", "P3"))
    for f in ("report.md", "config.json", "adaptation_10s.png", "per_user_10s.png"):
        assert (out / f).stat().st_size > 0
    assert m["split"]["P1"]["test_routes"] == ["route3"]


def test_unknown_scheme_is_one_clear_error(
    small_cohort: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(
        [
            "experiment",
            "adaptation",
            str(small_cohort),
            "--out",
            str(tmp_path / "o"),
            "--schemes",
            "nope",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown scheme(s) nope" in err and "Traceback" not in err
