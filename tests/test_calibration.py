"""The calibration experiment on its contract (run with a config, progress, report.md) and
its scripted guide's progress along the route (the route tracker's projection)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pingnav.building.default import default_building
from pingnav.building.route import Route, plan_route
from pingnav.experiments.calibration import SIM_ROUTES, CalibrationConfig, ScriptedGuide, run
from pingnav.mdp.state import Pose


def _projection(route: Route, x: float, y: float, s_m: float) -> tuple[float, float]:
    """The guide's projection before it used the route tracker: the nearest point of the
    route's segments from 3 m behind ``s_m`` to 6 m ahead, never behind ``s_m``:
    (distance along the route, distance to it) [m]."""
    pts = np.asarray(route.points, dtype=float)
    cum = np.asarray(route.cum_m, dtype=float)
    best_d, best_s = math.inf, s_m
    for k in range(len(pts) - 1):
        s0, s1 = cum[k], cum[k + 1]
        if s1 < s_m - 3.0 or s0 > s_m + 6.0 or s1 <= s0:
            continue
        a, d = pts[k], pts[k + 1] - pts[k]
        u = float(np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / float(d @ d), 0, 1))
        dist = math.hypot(x - (a[0] + u * d[0]), y - (a[1] + u * d[1]))
        if dist < best_d:
            best_d, best_s = dist, s0 + u * (s1 - s0)
    return max(s_m, best_s), best_d


@pytest.mark.parametrize("ends", SIM_ROUTES)
def test_guide_progress_is_the_projection_onto_the_route_and_never_goes_back(
    ends: tuple[str, str],
) -> None:
    plan = default_building()
    route = plan_route(plan, *ends)
    guide = ScriptedGuide(route, CalibrationConfig(weallwalk_root=""))
    rng = np.random.default_rng(0)
    last = 0.0
    for s in np.arange(0.0, route.length_m, 0.5):
        x, y, floor, h = route.pose_at(float(s))
        # off the route sideways by up to 1 m
        ox, oy = x - math.sin(h) * rng.uniform(-1, 1), y + math.cos(h) * rng.uniform(-1, 1)
        want_s, want_d = _projection(route, ox, oy, guide.s_m)
        guide.s_m = guide._progress(Pose(ox, oy, h, floor))
        assert guide.s_m == pytest.approx(want_s, abs=1e-9)
        assert guide.off_route_m == pytest.approx(want_d, abs=1e-9)
        last = guide.s_m
    # a walker going back along the route does not lose the progress made
    x, y, floor, h = route.pose_at(last - 2.0)
    assert guide._progress(Pose(x, y, h, floor)) == last


@pytest.mark.slow
@pytest.mark.shared_data
def test_run_on_its_config_writes_the_report_and_tells_progress(
    shared_data: Path, tmp_path: Path
) -> None:
    root = shared_data / "weallwalk"
    if not (root / "xml").is_dir():
        pytest.skip(f"{root}/xml is absent from the shared data")
    out = tmp_path / "cal"
    seen: list[tuple[str, int, int]] = []
    m = run(
        CalibrationConfig(weallwalk_root=str(root), seed=3, n_sim_walkers=2),
        out,
        progress=lambda *a: seen.append(a),
    )
    assert seen == [("calibration", 0, 2), ("calibration", 1, 2), ("calibration", 2, 2)]
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(m))
    report = (out / "report.md").read_text(encoding="utf-8")
    assert report == (out / "calibration.md").read_text(encoding="utf-8")
    assert "| statistic | unit | real mean |" in report and "|---|---|---:|" in report
    config = json.loads((out / "config.json").read_text())
    assert config["out_dir"] == str(out) and config["sim_routes"] == [list(r) for r in SIM_ROUTES]
    assert m["counts"]["sim_walkers"] == 2 and m["seed"] == 3
    assert (out / "calibration.png").stat().st_size > 10_000
