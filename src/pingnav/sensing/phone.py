"""Simulated phone sensors: pedometer steps, heading (compass/gyro), BLE scans.

:class:`PhoneSensors` turns the true pose of a walker (and the distance it has walked)
into what NavCog's phone reports, with the errors of :class:`SensorConfig`. The BLE
defaults come from the fit on HULOP's real sample scans (:mod:`pingnav.sensing.fit`);
the pedometer and heading defaults are typical of phone pedestrian dead reckoning.

:func:`route_walk` is a scripted walker for tests and benchmarks of the localizer: the
true poses along a planned route at about 1 m/s with a little lateral wobble, standing
in the elevator while the floor changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.route import Route
from pingnav.building.route import wrap_angle as _wrap
from pingnav.mdp.state import Pose
from pingnav.sensing.ble import BleScan, PathLossModel, beacon_arrays


@dataclass(frozen=True)
class SensorConfig:
    """Errors of the simulated phone (and the sensor model the localizer assumes).

    BLE defaults are fitted on HULOP's 440 real scans (``python -m pingnav.sensing.fit``);
    the path-loss exponent there is about 1.1 over 0.5-10 m, as NavCog's own per-beacon
    fit in the same file says (0.97-1.10). Body shadowing and beacon survey error are
    effects the localizer does not model; ``body_shadowing_db`` is the one setting tuned
    so that the localizer's mean error on the embedded routes is NavCog's (1.8 m).
    """

    # ---------------------------------------------------------------- pedometer
    step_length_estimate_m: float = 0.7
    """The step length the app assumes for the walker [m]."""
    step_length_error_sd_frac: float = 0.08
    """SD of the walker's true mean step length around the estimate, as a fraction (one
    draw per walker and phone)."""
    step_length_jitter_sd_frac: float = 0.05
    """Step-to-step SD of the true step length, as a fraction of the walker's mean."""
    step_miss_prob: float = 0.05
    """Probability that the pedometer misses a step."""
    false_step_prob: float = 0.03
    """Probability that the pedometer reports an extra step with a true one."""

    # ---------------------------------------------------------------- heading
    heading_bias_sd_deg: float = 8.0
    """SD of the constant heading bias of the compass/attitude [deg] (one draw per phone)."""
    heading_drift_rate_sd_deg_per_s: float = 0.01
    """SD of the gyro's constant drift rate [deg/s] (one draw per phone)."""
    heading_random_walk_deg_per_sqrt_s: float = 0.2
    """Random-walk intensity of the heading drift [deg/sqrt(s)]: SD 0.2 * sqrt(t) deg."""
    heading_noise_sd_deg: float = 5.0
    """White noise on each heading reading [deg] (gait sway of the phone)."""

    # ---------------------------------------------------------------- BLE
    ble_scan_interval_s: float = 1.0
    """Time between BLE scans [s]."""
    tx_power_dbm: float = -80.6
    """Mean RSSI at 1 m [dBm] (fitted)."""
    path_loss_exponent: float = 1.12
    """Path-loss exponent n (fitted)."""
    shadowing_sd_db: float = 4.0
    """Total SD of one reading around the path-loss model [dB] (fitted residual SD)."""
    shadowing_spatial_sd_db: float = 1.5
    """Part of ``shadowing_sd_db`` that is fixed in space (a smooth random field per
    beacon) [dB] (fitted: the spread between places beyond the scan-to-scan one)."""
    shadowing_corr_length_m: float = 2.0
    """Correlation length of the spatial shadowing field [m] (assumed)."""
    beacon_offset_sd_db: float = 0.7
    """SD of each beacon's constant power offset [dB] (fitted spread between beacons)."""
    floor_attenuation_db: float = 15.0
    """Loss per floor slab [dB] (ITU-R P.1238 floor penetration at 2.4 GHz, offices)."""
    body_shadowing_db: float = 5.0
    """Extra loss [dB] for a beacon straight behind the walker (the body between it and
    the phone held in front), ``body_shadowing_db * (1 - cos(angle)) / 2`` by the angle
    between the walker's heading and the beacon's bearing. Not in the localizer's model
    (nor in NavCog's). 5 dB is at the low end of the 5-10 dB commonly measured for body
    loss at 2.4 GHz; it is the one setting tuned so that the localizer's mean error on
    the embedded routes comes out near NavCog's 1.8 m."""
    beacon_position_sd_m: float = 0.5
    """SD of each beacon's true position around its map position [m] (survey error; the
    localizer knows only the map positions)."""
    height_offset_m: float = 1.0
    """Height of the beacons above the phone [m]."""
    dropout_prob_at_0m: float = 0.19
    """Probability that a scan misses a beacon right beside the phone (fitted)."""
    dropout_logit_per_m: float = 0.059
    """Rise of the dropout log-odds per metre of distance [1/m] (fitted)."""
    sensitivity_dbm: float = -100.0
    """Detection floor [dBm]: weaker beacons go unreported."""
    max_beacons_reported: int = 10
    """Only the strongest this many beacons are reported (NavCog's nStrongestBeacons)."""

    def __post_init__(self) -> None:
        fast2 = self.shadowing_sd_db**2 - self.shadowing_spatial_sd_db**2
        if fast2 - self.beacon_offset_sd_db**2 < 0:
            raise ValueError(
                "shadowing_spatial_sd_db and beacon_offset_sd_db exceed shadowing_sd_db"
            )
        if not 0.0 <= self.dropout_prob_at_0m < 1.0:
            raise ValueError(f"dropout_prob_at_0m must be in [0, 1), not {self.dropout_prob_at_0m}")
        if self.ble_scan_interval_s <= 0:
            raise ValueError("ble_scan_interval_s must be positive")
        if self.max_beacons_reported < 1:
            raise ValueError("max_beacons_reported must be at least 1")

    @property
    def fast_fading_sd_db(self) -> float:
        """The scan-to-scan part of the shadowing [dB]."""
        return math.sqrt(
            self.shadowing_sd_db**2 - self.shadowing_spatial_sd_db**2 - self.beacon_offset_sd_db**2
        )

    @property
    def path_loss(self) -> PathLossModel:
        """The path-loss model of these settings (the localizer's observation model)."""
        return PathLossModel(
            tx_power_dbm=self.tx_power_dbm,
            exponent=self.path_loss_exponent,
            shadowing_sd_db=self.shadowing_sd_db,
            floor_attenuation_db=self.floor_attenuation_db,
            sensitivity_dbm=self.sensitivity_dbm,
            height_offset_m=self.height_offset_m,
        )

    def dropout_prob(self, d_m: np.ndarray) -> np.ndarray:
        """Probability that a scan misses a beacon at planar distance ``d_m`` [m]."""
        p0 = self.dropout_prob_at_0m
        logit0 = math.log(p0 / (1.0 - p0)) if p0 > 0 else -np.inf
        return np.asarray(1.0 / (1.0 + np.exp(-(logit0 + self.dropout_logit_per_m * d_m))))


@dataclass(frozen=True)
class SensorFrame:
    """What the phone reports at one time."""

    t_s: float
    """Time of the reading [s]."""
    steps: int
    """Steps the pedometer detected since the previous reading."""
    heading_rad: float
    """Reported heading [rad, counter-clockwise from +x], biased and noisy."""
    ble: BleScan | None = None
    """A BLE scan when one completed since the previous reading, else None."""
    floor_hint: int | None = None
    """Reserved (altimeter or elevator detection); always None for now."""


_N_FEATURES = 24
"""Random Fourier features per beacon for the spatial shadowing field."""


class PhoneSensors:
    """A simulated phone carried by a walker through ``plan``.

    ``read(t_s, true_pose, distance_m)`` must be called with non-decreasing times;
    ``distance_m`` is the walker's cumulative walked distance [m] (steps come from it).
    All randomness comes from ``rng``; the phone's constant errors (heading bias, drift
    rate, the walker's true step length, the shadowing field) are drawn here.
    """

    def __init__(self, plan: FloorPlan, config: SensorConfig, rng: np.random.Generator) -> None:
        self.plan = plan
        self.config = config
        self.rng = rng
        self._beacons = beacon_arrays(plan)
        self._model = config.path_loss
        c = config
        self.step_length_m = c.step_length_estimate_m * max(
            1.0 + c.step_length_error_sd_frac * rng.standard_normal(), 0.3
        )
        """The walker's true mean step length [m]."""
        self.heading_bias_rad = math.radians(c.heading_bias_sd_deg) * rng.standard_normal()
        self.drift_rate_rad_per_s = (
            math.radians(c.heading_drift_rate_sd_deg_per_s) * rng.standard_normal()
        )
        nb = len(self._beacons)
        self._true_bx = self._beacons.x_m + c.beacon_position_sd_m * rng.standard_normal(nb)
        self._true_by = self._beacons.y_m + c.beacon_position_sd_m * rng.standard_normal(nb)
        self._beacon_offset_db = c.beacon_offset_sd_db * rng.standard_normal(nb)
        ell = max(c.shadowing_corr_length_m, 1e-6)
        self._rff_w = rng.standard_normal((nb, _N_FEATURES, 2)) / ell
        self._rff_phase = rng.uniform(0.0, 2.0 * math.pi, (nb, _N_FEATURES))
        self._rff_amp = c.shadowing_spatial_sd_db * math.sqrt(2.0 / _N_FEATURES)
        self._next_step_m = self.step_length_m * rng.uniform(0.5, 1.0)
        self._t_last: float | None = None
        self._walk_rw_rad = 0.0
        self._next_scan_s: float | None = None

    def heading_error_rad(self) -> float:
        """The current heading error without the white noise: bias + drift [rad]."""
        t = 0.0 if self._t_last is None else self._t_last
        return self.heading_bias_rad + self.drift_rate_rad_per_s * t + self._walk_rw_rad

    def shadowing_db(self, x_m: float, y_m: float) -> np.ndarray:
        """The spatial shadowing [dB] of every beacon at (x, y) (B,)."""
        arg = self._rff_w[..., 0] * x_m + self._rff_w[..., 1] * y_m + self._rff_phase
        return np.asarray(self._rff_amp * np.cos(arg).sum(axis=1))

    def read(self, t_s: float, true_pose: Pose, distance_m: float) -> SensorFrame:
        """The sensor frame at time ``t_s`` [s] for the walker at ``true_pose``."""
        c = self.config
        rng = self.rng
        if self._t_last is not None and t_s < self._t_last:
            raise ValueError(f"time went backwards: {t_s} s after {self._t_last} s")
        dt = 0.0 if self._t_last is None else t_s - self._t_last
        self._t_last = t_s
        # pedometer
        steps = 0
        while distance_m >= self._next_step_m:
            if rng.random() >= c.step_miss_prob:
                steps += 1
            if rng.random() < c.false_step_prob:
                steps += 1
            jitter = 1.0 + c.step_length_jitter_sd_frac * rng.standard_normal()
            self._next_step_m += self.step_length_m * max(jitter, 0.3)
        # heading
        if dt > 0:
            q = math.radians(c.heading_random_walk_deg_per_sqrt_s)
            self._walk_rw_rad += q * math.sqrt(dt) * rng.standard_normal()
        noise = math.radians(c.heading_noise_sd_deg) * rng.standard_normal()
        heading = _wrap(true_pose.heading_rad + self.heading_error_rad() + noise)
        # BLE
        scan = None
        if self._next_scan_s is None:
            self._next_scan_s = t_s
        if t_s >= self._next_scan_s:
            scan = self._scan(t_s, true_pose)
            k = math.floor((t_s - self._next_scan_s) / c.ble_scan_interval_s) + 1
            self._next_scan_s += k * c.ble_scan_interval_s
        return SensorFrame(t_s=t_s, steps=steps, heading_rad=heading, ble=scan)

    def _scan(self, t_s: float, pose: Pose) -> BleScan:
        c = self.config
        b = self._beacons
        if pose.floor not in b.levels:
            raise ValueError(f"floor {pose.floor} is not a floor of the plan")
        fi = b.levels.index(pose.floor)
        ux = self._true_bx - pose.x
        uy = self._true_by - pose.y
        d = np.hypot(ux, uy)
        mu = self._model.expected_rssi(d, b.slabs[fi, b.floor_index])
        cos_a = (ux * math.cos(pose.heading_rad) + uy * math.sin(pose.heading_rad)) / np.maximum(
            d, 1e-9
        )
        rssi = (
            mu
            - c.body_shadowing_db * 0.5 * (1.0 - cos_a)
            + self._beacon_offset_db
            + self.shadowing_db(pose.x, pose.y)
            + c.fast_fading_sd_db * self.rng.standard_normal(len(b))
        )
        rssi = np.round(rssi)
        heard = (self.rng.random(len(b)) >= c.dropout_prob(d)) & (rssi > c.sensitivity_dbm)
        idx = np.flatnonzero(heard)
        order = np.argsort(-rssi[idx], kind="stable")[: c.max_beacons_reported]
        idx = idx[order]
        return BleScan(t_s=t_s, beacon_index=idx, rssi_dbm=rssi[idx].astype(float))


@dataclass(frozen=True)
class WalkTrace:
    """A scripted walk: one row per frame. Arrays (T,): ``t_s`` [s], ``x_m``, ``y_m`` [m],
    ``heading_rad``, ``floor``, ``distance_m`` (cumulative walked distance [m]) and
    ``riding`` (True while standing in an elevator)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    floor: np.ndarray
    distance_m: np.ndarray
    riding: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def pose(self, i: int) -> Pose:
        """The true pose of frame ``i``."""
        return Pose(
            float(self.x_m[i]), float(self.y_m[i]), float(self.heading_rad[i]), int(self.floor[i])
        )


def route_walk(
    route: Route,
    rng: np.random.Generator,
    *,
    speed_mps: float = 1.0,
    dt_s: float = 0.5,
    wobble_m: float = 0.3,
    wobble_wavelength_m: float = 8.0,
    elevator_dwell_s: float = 12.0,
) -> WalkTrace:
    """True poses of a walker following ``route``: frames every ``dt_s`` [s], walking at
    about ``speed_mps`` [m/s] (5 % per-frame variation) with a lateral sinusoidal wobble
    of amplitude ``wobble_m`` [m] (faded out within 1.5 m of the route's vertices, so
    corners stay inside the corridor); at each floor change it stands
    ``elevator_dwell_s`` [s] at the connector and the true floor switches halfway."""
    total = float(route.cum_m[-1])
    changes = sorted(route.floor_changes, key=lambda fc: fc.at_m)
    vert_s = np.asarray(route.cum_m, dtype=float)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    ts: list[float] = []
    xs: list[float] = []
    ys: list[float] = []
    fs: list[int] = []
    ss: list[float] = []
    ride: list[bool] = []
    t = 0.0
    s = 0.0
    k = 0  # next floor change
    dwell_left = -1.0
    dwell_floor = (0, 0)
    while True:
        if dwell_left >= 0:
            x, y, _, _ = route.pose_at(s)
            half = dwell_left > elevator_dwell_s / 2.0
            fl = dwell_floor[0] if half else dwell_floor[1]
            riding = True
        else:
            x, y, fl, h = route.pose_at(s)
            near_vertex = float(np.min(np.abs(vert_s - s)))
            fade = min(1.0, near_vertex / 1.5)
            lat = wobble_m * fade * math.sin(2.0 * math.pi * s / wobble_wavelength_m + phase)
            x -= lat * math.sin(h)
            y += lat * math.cos(h)
            if k < len(changes) and s < changes[k].at_m:
                fl = _floor_before(route, s)
            riding = False
        ts.append(t)
        xs.append(x)
        ys.append(y)
        fs.append(fl)
        ss.append(s)
        ride.append(riding)
        if s >= total and dwell_left < 0:
            break
        t += dt_s
        if dwell_left >= 0:
            dwell_left -= dt_s
            if dwell_left < 0:
                k += 1
            continue
        step = speed_mps * dt_s * max(1.0 + 0.05 * rng.standard_normal(), 0.2)
        nxt = min(s + step, total)
        if k < len(changes) and nxt >= changes[k].at_m > s - 1e-12:
            nxt = changes[k].at_m
            dwell_left = elevator_dwell_s
            dwell_floor = (changes[k].from_floor, changes[k].to_floor)
        s = nxt
    x_a = np.asarray(xs)
    y_a = np.asarray(ys)
    dx = np.diff(x_a, append=x_a[-1])
    dy = np.diff(y_a, append=y_a[-1])
    head = np.arctan2(dy, dx)
    still = np.hypot(dx, dy) < 1e-6
    for i in range(len(head)):  # standing: keep the previous heading
        if still[i]:
            head[i] = head[i - 1] if i > 0 else route.heading_at(0.0)
    return WalkTrace(
        t_s=np.asarray(ts),
        x_m=x_a,
        y_m=y_a,
        heading_rad=head,
        floor=np.asarray(fs, dtype=np.int64),
        distance_m=_walked(x_a, y_a, np.asarray(ss)),
        riding=np.asarray(ride, dtype=bool),
    )


def _floor_before(route: Route, s: float) -> int:
    """The floor just before distance ``s`` along the route."""
    return int(route.pose_at(max(s - 1e-9, 0.0))[2]) if s > 0 else int(route.start.floor)


def _walked(x: np.ndarray, y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Cumulative walked distance [m]: the path length of the (wobbling) positions."""
    step = np.hypot(np.diff(x), np.diff(y))
    step[np.diff(s) <= 0] = 0.0  # standing (elevator) frames
    return np.concatenate([[0.0], np.cumsum(step)])
