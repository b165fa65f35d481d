"""Sensing: the path-loss model, simulated phone sensors, the particle-filter localizer on
the embedded building, and the path-loss fit on HULOP's real scans."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pingnav.building.default import ROUTES, default_building
from pingnav.building.model import FloorPlan
from pingnav.building.raster import floor_rasters
from pingnav.building.route import Route, plan_route
from pingnav.errors import PingnavError
from pingnav.mdp.state import Pose
from pingnav.sensing import (
    Localizer,
    PathLossModel,
    PhoneSensors,
    SensorConfig,
    SensorFrame,
    WalkTrace,
    floors_apart,
    route_walk,
    track_walk,
)
from pingnav.sensing.fit import fit_path_loss, load_hulop_scans

MAPDATA = Path("maps/hulop-sample/FilesForMapService/location/mapdata.json")


@pytest.fixture(scope="module")
def plan() -> FloorPlan:
    return default_building()


def _walk(plan: FloorPlan, a: str, b: str, seed: int) -> tuple[Route, WalkTrace]:
    route = plan_route(plan, a, b)
    return route, route_walk(route, np.random.default_rng(seed))


# ------------------------------------------------------------------ path loss
def test_floors_apart_skips_floor_zero() -> None:
    a = np.array([-1, 1, -1, 3, 1])
    b = np.array([1, 3, 3, 3, 1])
    assert floors_apart(a, b).tolist() == [1, 2, 3, 0, 0]


def test_expected_rssi_is_vectorized_and_falls_with_distance_and_floors() -> None:
    m = PathLossModel(tx_power_dbm=-60.0, exponent=2.0, height_offset_m=0.0)
    d = np.array([[1.0, 10.0], [100.0, 1.0]])
    mu = m.expected_rssi(d, np.array([[0, 0], [0, 1]]))
    assert mu.shape == (2, 2)
    np.testing.assert_allclose(mu, [[-60.0, -80.0], [-100.0, -60.0 - m.floor_attenuation_db]])


def test_likelihood_prefers_the_true_distance() -> None:
    m = PathLossModel()
    rng = np.random.default_rng(0)
    for true_d in (2.0, 5.0, 12.0):
        r = m.expected_rssi(np.full(50, true_d)) + m.shadowing_sd_db * rng.standard_normal(50)
        grid = np.linspace(0.5, 30.0, 300)
        total = m.log_likelihood(r[None, :], grid[:, None]).sum(axis=1)
        best = grid[int(np.argmax(total))]
        assert abs(math.log(best / true_d)) < 0.35, (true_d, best)
        # and the true distance beats one twice as far or half as near
        at = m.log_likelihood(r, true_d).sum()
        assert at > m.log_likelihood(r, 2 * true_d).sum()
        assert at > m.log_likelihood(r, true_d / 2).sum()


def test_unseen_reading_is_evidence_of_distance() -> None:
    m = PathLossModel()
    near, far = m.log_likelihood(np.array([-100.0, -100.0]), np.array([1.0, 200.0]))
    assert far > near  # an unseen beacon is more likely far away
    # dropout makes "unseen" likely even near the beacon
    near_drop = m.log_likelihood(-100.0, 1.0, dropout_prob=0.2)
    assert float(near_drop) == pytest.approx(math.log(0.2), abs=0.01)


# ------------------------------------------------------------------ phone
def _frames(plan: FloorPlan, walk: WalkTrace, seed: int, cfg: SensorConfig) -> list[SensorFrame]:
    phone = PhoneSensors(plan, cfg, np.random.default_rng(seed))
    return [
        phone.read(float(walk.t_s[i]), walk.pose(i), float(walk.distance_m[i]))
        for i in range(len(walk))
    ]


def test_phone_is_deterministic_for_a_seed(plan: FloorPlan) -> None:
    _, walk = _walk(plan, "F1-a", "F1-atrium-c", 0)
    a = _frames(plan, walk, 5, SensorConfig())
    b = _frames(plan, walk, 5, SensorConfig())
    c = _frames(plan, walk, 6, SensorConfig())
    for fa, fb in zip(a, b, strict=True):
        assert (fa.t_s, fa.steps, fa.heading_rad) == (fb.t_s, fb.steps, fb.heading_rad)
        assert (fa.ble is None) == (fb.ble is None)
        if fa.ble is not None and fb.ble is not None:
            np.testing.assert_array_equal(fa.ble.beacon_index, fb.ble.beacon_index)
            np.testing.assert_array_equal(fa.ble.rssi_dbm, fb.ble.rssi_dbm)
    assert [f.heading_rad for f in a] != [f.heading_rad for f in c]


def test_phone_steps_scans_and_headings(plan: FloorPlan) -> None:
    cfg = SensorConfig()
    _, walk = _walk(plan, "F1-a", "F1-atrium-c", 1)
    phone = PhoneSensors(plan, cfg, np.random.default_rng(2))
    frames = [
        phone.read(float(walk.t_s[i]), walk.pose(i), float(walk.distance_m[i]))
        for i in range(len(walk))
    ]
    steps = sum(f.steps for f in frames)
    expected = walk.distance_m[-1] / phone.step_length_m
    assert abs(steps - expected) < 0.1 * expected
    scans = [f.ble for f in frames if f.ble is not None]
    assert len(scans) == pytest.approx(walk.t_s[-1] / cfg.ble_scan_interval_s, abs=1.5)
    for s in scans:
        assert 0 < len(s) <= cfg.max_beacons_reported
        assert np.all(s.rssi_dbm > cfg.sensitivity_dbm)
        assert np.all(np.diff(s.rssi_dbm) <= 0)  # strongest first
    assert all(f.floor_hint is None for f in frames)
    # the strongest beacon is mostly within 8 m
    near = [
        math.hypot(
            plan.beacons[int(s.beacon_index[0])].x - walk.x_m[int(s.t_s * 2)],
            plan.beacons[int(s.beacon_index[0])].y - walk.y_m[int(s.t_s * 2)],
        )
        < 8.0
        for s in scans
    ]
    assert np.mean(near) > 0.8


def test_heading_drift_grows_with_time(plan: FloorPlan) -> None:
    cfg = SensorConfig()
    pose = Pose(0.0, 0.0, 0.0, 1)
    err: dict[float, list[float]] = {10.0: [], 600.0: []}
    for seed in range(200):
        phone = PhoneSensors(plan, cfg, np.random.default_rng(seed))
        phone.read(0.0, pose, 0.0)
        e0 = phone.heading_error_rad()
        for t in (10.0, 600.0):
            phone.read(t, pose, 0.0)
            err[t].append(phone.heading_error_rad() - e0)
    sd10, sd600 = np.std(err[10.0]), np.std(err[600.0])
    assert sd600 > 3 * sd10
    expected600 = math.radians(
        math.hypot(
            cfg.heading_drift_rate_sd_deg_per_s * 600,
            cfg.heading_random_walk_deg_per_sqrt_s * math.sqrt(600),
        )
    )
    assert sd600 == pytest.approx(expected600, rel=0.25)


def test_phone_rejects_time_going_backwards(plan: FloorPlan) -> None:
    phone = PhoneSensors(plan, SensorConfig(), np.random.default_rng(0))
    phone.read(5.0, Pose(0.0, 0.0, 0.0, 1), 0.0)
    with pytest.raises(ValueError, match="backwards"):
        phone.read(4.0, Pose(0.0, 0.0, 0.0, 1), 0.0)


# ------------------------------------------------------------------ localizer
def test_converges_in_a_corridor_from_a_wrong_start(plan: FloorPlan) -> None:
    """Start 8 m ahead along the third-floor corridor, walk 30 m: the end error (mean over
    the last 5 m) is under 3 m on average and the start is forgotten."""
    cfg = SensorConfig()
    end_err: dict[float, list[float]] = {0.0: [], 8.0: []}
    for seed in range(6):
        _, walk = _walk(plan, "F3-w", "F3-e", seed)
        frames = _frames(plan, walk, 100 + seed, cfg)
        p0 = walk.pose(0)
        for off in end_err:
            start = Pose(
                p0.x + off * math.cos(p0.heading_rad),
                p0.y + off * math.sin(p0.heading_rad),
                p0.heading_rad,
                p0.floor,
            )
            loc = Localizer(plan, cfg, np.random.default_rng(200 + seed), start=start)
            errs = []
            for i, f in enumerate(frames):
                if walk.distance_m[i] > 30.0:
                    break
                e = loc.update(f)
                errs.append(math.hypot(e.x - walk.x_m[i], e.y - walk.y_m[i]))
            assert errs[0] > 6.0 or off == 0.0
            end_err[off].append(float(np.mean(errs[-10:])))
    wrong = np.array(end_err[8.0])
    assert wrong.mean() < 3.0, wrong
    assert wrong.max() < 6.0, wrong
    assert abs(wrong.mean() - np.mean(end_err[0.0])) < 0.75


def test_particles_never_end_in_walls(plan: FloorPlan) -> None:
    rasters = floor_rasters(plan, 0.1)
    cfg = SensorConfig(heading_bias_sd_deg=25.0)  # a bad compass pushes particles at walls
    route, walk = _walk(plan, *ROUTES["route3"], 3)
    frames = _frames(plan, walk, 4, cfg)
    loc = Localizer(plan, cfg, np.random.default_rng(5), start=walk.pose(0))
    for k, f in enumerate(frames):
        loc.update(f)
        if k % 3 == 0:
            p = loc.particles
            for level, raster in rasters.items():
                on = p.floor == level
                assert raster.is_free(p.x_m[on], p.y_m[on]).all(), (k, level)
            assert p.weight.sum() == pytest.approx(1.0)
    assert route.floor_changes


def test_floor_switches_at_the_elevator_after_the_ride(plan: FloorPlan) -> None:
    cfg = SensorConfig()
    for seed in range(3):
        route, walk = _walk(plan, "B1-e", "F3-e", seed)
        assert route.floor_changes[0].to_floor == 3
        res = track_walk(plan, walk, cfg, seed)
        ride = np.flatnonzero(walk.riding)
        before = slice(0, ride[0])
        after = walk.t_s >= walk.t_s[ride[-1]] + 3.0  # 3 s after the doors open
        assert (res.est_floor[before] == -1).all()
        assert (res.est_floor[after] == 3).all()


def test_same_seed_same_estimates(plan: FloorPlan) -> None:
    _, walk = _walk(plan, "F1-cafe", "F1-info", 7)
    a = track_walk(plan, walk, SensorConfig(), 11)
    b = track_walk(plan, walk, SensorConfig(), 11)
    c = track_walk(plan, walk, SensorConfig(), 12)
    np.testing.assert_array_equal(a.est_x_m, b.est_x_m)
    np.testing.assert_array_equal(a.est_y_m, b.est_y_m)
    np.testing.assert_array_equal(a.est_floor, b.est_floor)
    assert not np.array_equal(a.est_x_m, c.est_x_m)


def test_global_start_and_kidnapped_start_recover(plan: FloorPlan) -> None:
    cfg = SensorConfig()
    _, walk = _walk(plan, "F1-a", "F1-atrium-c", 2)
    frames = _frames(plan, walk, 3, cfg)
    for start in (None, Pose(-25.0, 20.0, 0.0, 3)):  # unknown; wrong floor, far away
        loc = Localizer(plan, cfg, np.random.default_rng(4), start=start)
        errs = []
        for i, f in enumerate(frames):
            e = loc.update(f)
            ok = e.floor == walk.floor[i]
            errs.append(math.hypot(e.x - walk.x_m[i], e.y - walk.y_m[i]) if ok else math.inf)
        assert np.mean(errs[20:]) < 4.0, start


def test_estimate_and_reset(plan: FloorPlan) -> None:
    start = Pose(10.0, 0.0, 0.5, -1)
    loc = Localizer(plan, SensorConfig(), np.random.default_rng(0), start=start, start_sd_m=0.3)
    e = loc.estimate
    assert e.floor == -1
    assert math.hypot(e.x - 10.0, e.y) < 0.3
    assert abs(e.heading_rad - 0.5) < math.radians(5)
    assert len(loc.particles.x_m) == 500
    loc.reset(Pose(0.0, 0.0, 0.0, 3))
    assert loc.estimate.floor == 3


def test_mean_error_on_the_embedded_routes_is_navcog_like(plan: FloorPlan) -> None:
    """NavCog's real localizer averaged 1.8 m (the paper); the simulation is tuned to it."""
    errs = []
    for name, (a, b) in ROUTES.items():
        route = plan_route(plan, a, b)
        for seed in (0, 1):
            walk = route_walk(route, np.random.default_rng(1000 + seed))
            res = track_walk(plan, walk, SensorConfig(), seed)
            assert res.floor_accuracy > 0.97, name
            errs.append(res.mean_error_m)
    assert 1.5 <= float(np.mean(errs)) <= 2.1, errs


# ------------------------------------------------------------------ fit on real scans
@pytest.mark.shared_data
def test_fit_on_real_hulop_scans(shared_data: Path) -> None:
    path = shared_data / MAPDATA
    beacons, samples = load_hulop_scans(path)
    assert len(beacons) == 15
    assert samples["scan"].nunique() == 440
    assert set(samples["floor"]) == {9}
    fit = fit_path_loss(beacons, samples)
    # the brief asked for 1.2-4; this room gives n ~ 1.1 (NavCog's own fit: 0.97-1.10)
    assert 0.8 <= fit.exponent <= 4.0
    assert -90.0 <= fit.tx_power_dbm <= -50.0
    assert 2.0 < fit.residual_sd_db < 8.0
    assert fit.n_pairs > 4000
    assert fit.n_unknown_beacon > 0  # major 200 minor 40 is heard but not in the table
    assert fit.residual_p05_db < 0 < fit.residual_p95_db
    assert 0.05 < fit.dropout_prob_at_0m < 0.5
    # checked against NavCog's own per-beacon ITU fit stored in the same file
    obs = json.loads(json.loads(path.read_text())["ObservationModelParameters"])["value0"]
    navcog_n = np.mean([p[0] for p in obs["mITUParameters"]])
    assert abs(fit.exponent - navcog_n) < 0.3
    # and the defaults of SensorConfig are the fitted numbers
    cfg = SensorConfig()
    assert cfg.path_loss_exponent == pytest.approx(fit.exponent, abs=0.02)
    assert cfg.tx_power_dbm == pytest.approx(fit.tx_power_dbm, abs=0.2)
    assert cfg.shadowing_sd_db == pytest.approx(fit.residual_sd_db, abs=0.1)


@pytest.mark.parametrize(
    ("content", "item"),
    [
        ("{not json", "not JSON"),
        ('{"beacons": [{"data": "u,100,5,1,2,0,9"}]}', "samples"),
        ('{"beacons": [{"data": "u,100,5,1,x,0,9"}], "samples": []}', "beacons[0] line 1"),
        (
            '{"beacons": [{"data": "u,100,5,1,2,0,9"}], '
            '"samples": [{"data": "1,Beacon,0,0,0,9,1,100,5,-80\\n2,Beacon,0,0,0,9,2,100,5"}]}',
            "samples[0] line 2",
        ),
        ('{"beacons": {"data": 3}, "samples": []}', "beacons"),
    ],
)
def test_bad_mapdata_gives_a_one_line_error_naming_the_file(
    tmp_path: Path, content: str, item: str
) -> None:
    bad = tmp_path / "mapdata.json"
    bad.write_text(content)
    with pytest.raises(PingnavError) as info:
        load_hulop_scans(bad)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(bad))
    assert item in msg


def test_missing_mapdata_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(PingnavError, match=r"mapdata\.json"):
        load_hulop_scans(tmp_path / "mapdata.json")
