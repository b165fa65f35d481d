"""A particle-filter localizer on the floor plan, in the manner of NavCog's blelocpp:
particles of position, heading offset, step-length scale and floor, moved by the
pedometer (or a random walk), kept out of walls, moved between floors near connectors,
weighed by BLE scans, resampled and recovered as in augmented MCL; every update is
vectorized over the particles. The steps are in ``docs/sensing.md``. :func:`track_walk`
runs the simulated phone and the filter along a scripted walk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pingnav.building.model import FloorPlan
from pingnav.building.raster import FloorRaster
from pingnav.mdp.state import Pose
from pingnav.sensing.ble import BleScan, beacon_arrays
from pingnav.sensing.phone import PhoneSensors, SensorConfig, SensorFrame, WalkTrace

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class LocalizerConfig:
    """Settings of the particle filter itself (the sensor model is a SensorConfig)."""

    random_walk_stopped_m: float = 0.2
    """Random-walk SD when stopped [m/sqrt(s)] (NavCog: 0.2 m)."""
    random_walk_moving_m: float = 1.0
    """Random-walk SD right after the last step [m/sqrt(s)] (NavCog: 1.0 m)."""
    walking_timeout_s: float = 1.0
    """Time constant [s] over which the no-step random walk fades from moving to stopped."""
    step_noise_frac: float = 0.1
    """SD of one step's length in the motion model, as a fraction."""
    heading_noise_deg: float = 6.0
    """SD of the heading of one move [deg]."""
    move_jitter_m: float = 0.05
    """Isotropic position noise per move with steps [m]."""
    heading_offset_rw_deg_per_sqrt_s: float = 0.3
    """Random walk of the heading offset [deg/sqrt(s)] (tracks gyro drift)."""
    step_scale_rw_per_sqrt_s: float = 0.003
    """Random walk of the step-length scale [1/sqrt(s)]."""
    wall_crossing_alive_rate: float = 0.1
    """Probability that a particle whose move hits a wall survives (it stays put)."""
    max_trials: int = 2
    """Draws of a move before it counts as hitting a wall."""
    wall_check_step_m: float = 0.4
    """Spacing of the wall checks along a move [m]."""
    tempering: float = 0.5
    """Exponent of the BLE likelihood (NavCog's alphaWeaken)."""
    outlier_prob: float = 0.05
    """Weight of the uniform outlier part of one reading's likelihood."""
    resample_ess_frac: float = 0.5
    """Resample when the effective sample size falls below this fraction of N."""
    connector_radius_m: float = 3.0
    """Particles this close to a connector node may be proposed on another floor [m]."""
    floor_switch_fraction: float = 0.2
    """Fraction of those particles proposed per scan that favours another floor."""
    inject_alpha_slow: float = 0.02
    """Smoothing of the long-term scan likelihood average (augmented MCL)."""
    inject_alpha_fast: float = 0.3
    """Smoothing of the short-term scan likelihood average (augmented MCL)."""
    inject_threshold: float = 0.5
    """Particles are drawn afresh only when the short-term likelihood average falls below
    this fraction of the long-term one; the fraction drawn is
    ``1 - fast / (inject_threshold * slow)``, capped by ``inject_max_frac``."""
    lost_margin_nats: float = 1.5
    """The filter counts as lost when the weighted mean log-likelihood per reading falls
    this far below its expectation under the model (-1/2 - log(sd sqrt(2 pi))) [nats];
    then particles are drawn afresh, a fraction rising from 0 at the margin to
    ``inject_max_frac`` at twice it. This catches a wrong start, which augmented MCL's
    relative test cannot see."""
    inject_max_frac: float = 0.1
    """At most this fraction of particles is drawn afresh per scan."""
    reseed_sd_m: float = 2.5
    """SD of fresh particles around a strong beacon [m]."""
    reseed_beacons: int = 3
    """Fresh particles are drawn around this many strongest beacons of the scan."""
    raster_resolution_m: float = 0.1
    """Cell size of the floor rasters for wall checks [m]."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.wall_crossing_alive_rate <= 1.0:
            raise ValueError("wall_crossing_alive_rate must be in [0, 1]")
        if self.max_trials < 1:
            raise ValueError("max_trials must be at least 1")
        if not 0.0 < self.resample_ess_frac <= 1.0:
            raise ValueError("resample_ess_frac must be in (0, 1]")


@dataclass(frozen=True)
class ParticleSet:
    """A copy of the particles: arrays (N,) ``x_m``, ``y_m`` [m], ``heading_offset_rad``,
    ``step_scale``, ``floor`` (floor numbers) and normalized ``weight``."""

    x_m: np.ndarray
    y_m: np.ndarray
    heading_offset_rad: np.ndarray
    step_scale: np.ndarray
    floor: np.ndarray
    weight: np.ndarray


class _Grid:
    """All floors' rasters stacked on one grid: free[floor_index, row, col]."""

    def __init__(self, plan: FloorPlan, levels: tuple[int, ...], res: float) -> None:
        rasters = [FloorRaster.from_plan(plan, lv, res) for lv in levels]
        x0 = min(r.origin[0] for r in rasters)
        y0 = min(r.origin[1] for r in rasters)
        offs = [(round((r.origin[1] - y0) / res), round((r.origin[0] - x0) / res)) for r in rasters]
        rows = max(o[0] + r.shape[0] for o, r in zip(offs, rasters, strict=True))
        cols = max(o[1] + r.shape[1] for o, r in zip(offs, rasters, strict=True))
        free = np.zeros((len(levels), rows, cols), dtype=bool)
        for i, (o, r) in enumerate(zip(offs, rasters, strict=True)):
            free[i, o[0] : o[0] + r.shape[0], o[1] : o[1] + r.shape[1]] = r.free
        free.setflags(write=False)
        self.free = free
        self.flat = free.reshape(-1)
        self.x0 = x0
        self.y0 = y0
        self.res = res
        self.inv_res = 1.0 / res
        self.rows = rows
        self.cols = cols
        self.free_cells = [np.flatnonzero(free[i]) for i in range(len(levels))]

    def is_free(self, fi: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point (x, y) on floor index ``fi`` is walkable (arrays broadcast)."""
        col = np.floor((x - self.x0) * self.inv_res).astype(np.int64)
        row = np.floor((y - self.y0) * self.inv_res).astype(np.int64)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        flat = (fi * self.rows + row) * self.cols + col
        flat[~inside] = 0
        return np.asarray(inside & self.flat[flat])

    def random_free(
        self, fi: int, n: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points uniform over the free cells of floor index ``fi``."""
        cells = self.free_cells[fi]
        pick = cells[rng.integers(0, len(cells), n)]
        row, col = np.divmod(pick, self.cols)
        x = self.x0 + (col + rng.random(n)) * self.res
        y = self.y0 + (row + rng.random(n)) * self.res
        return x, y


class _Connectors:
    """Connector nodes: (M,) x, y, floor index, shaft id; and per shaft and floor index the
    node position (NaN where the shaft does not reach the floor)."""

    def __init__(self, plan: FloorPlan, levels: tuple[int, ...]) -> None:
        parent: dict[str, str] = {}

        def find(a: str) -> str:
            while parent.setdefault(a, a) != a:
                a = parent[a]
            return a

        for lk in plan.connectors():
            ra, rb = find(lk.start), find(lk.end)
            if ra != rb:
                parent[ra] = rb
        nodes = sorted(parent)
        roots = sorted({find(n) for n in nodes})
        shaft_of = {r: i for i, r in enumerate(roots)}
        pos = {lv: i for i, lv in enumerate(levels)}
        self.x = np.array([plan.nodes[n].x for n in nodes], dtype=float)
        self.y = np.array([plan.nodes[n].y for n in nodes], dtype=float)
        self.fi = np.array([pos[plan.nodes[n].floor] for n in nodes], dtype=np.int64)
        self.shaft = np.array([shaft_of[find(n)] for n in nodes], dtype=np.int64)
        self.node_xy = np.full((len(roots), len(levels), 2), np.nan)
        for n, s, f in zip(nodes, self.shaft.tolist(), self.fi.tolist(), strict=True):
            self.node_xy[s, f] = (plan.nodes[n].x, plan.nodes[n].y)

    def __len__(self) -> int:
        return int(self.x.shape[0])


def _grid_for(plan: FloorPlan, levels: tuple[int, ...], res: float) -> _Grid:
    cache: dict[str, object] = plan.__dict__.setdefault("_sensing_cache", {})
    key = f"grid-{res}"
    if key not in cache:
        cache[key] = _Grid(plan, levels, res)
    grid = cache[key]
    assert isinstance(grid, _Grid)
    return grid


class Localizer:
    """Particle filter over pedometer steps, heading and BLE scans on ``plan``.

    ``config`` is the sensor model (what the filter assumes of the phone); ``settings``
    the filter's own parameters. With ``start`` the particles start around it (SD
    ``start_sd_m`` [m], on its floor); without, uniformly over every floor's free space.
    """

    def __init__(
        self,
        plan: FloorPlan,
        config: SensorConfig,
        rng: np.random.Generator,
        *,
        n_particles: int = 500,
        start: Pose | None = None,
        start_sd_m: float = 1.0,
        settings: LocalizerConfig | None = None,
    ) -> None:
        if n_particles < 1:
            raise ValueError("n_particles must be at least 1")
        if not plan.beacons:
            raise ValueError(f"plan {plan.name!r} has no beacons to localize with")
        self.plan = plan
        self.config = config
        self.settings = settings or LocalizerConfig()
        self.rng = rng
        self.n = n_particles
        self.start_sd_m = start_sd_m
        self._model = config.path_loss
        self._beacons = beacon_arrays(plan)
        self.levels = self._beacons.levels
        self._grid = _grid_for(plan, self.levels, self.settings.raster_resolution_m)
        self._conn = _Connectors(plan, self.levels)
        self._slabs = self._beacons.slabs.astype(float)
        sd = self._model.shadowing_sd_db
        self._expected_ll = -0.5 - math.log(sd) - _LOG_SQRT_2PI
        self.reset(start)

    # ------------------------------------------------------------------ state
    def reset(self, start: Pose | None = None) -> None:
        """Start afresh: around ``start`` (SD ``start_sd_m``) or uniformly everywhere."""
        n = self.n
        rng = self.rng
        c = self.config
        if start is not None:
            if start.floor not in self.levels:
                raise ValueError(f"start floor {start.floor} is not a floor of the plan")
            fi = self.levels.index(start.floor)
            x, y = self._sample_near(fi, np.full(n, start.x), np.full(n, start.y), self.start_sd_m)
            self._fi = np.full(n, fi, dtype=np.int64)
            self._heading = float(start.heading_rad)
        else:
            fis = rng.integers(0, len(self.levels), n)
            x = np.empty(n)
            y = np.empty(n)
            for f in range(len(self.levels)):  # a loop over floors, not particles
                m = fis == f
                x[m], y[m] = self._grid.random_free(f, int(m.sum()), rng)
            self._fi = fis.astype(np.int64)
            self._heading = 0.0
        self._x = x
        self._y = y
        self._off = math.radians(c.heading_bias_sd_deg) * rng.standard_normal(n)
        self._scale = 1.0 + c.step_length_error_sd_frac * rng.standard_normal(n)
        self._w = np.full(n, 1.0 / n)
        self._t: float | None = None
        self._t_step = -math.inf
        self._drift_dt = 0.0
        self._w_slow: float | None = None
        self._w_fast = 0.0
        self.recoveries = 0
        """How often every weight vanished and the particles were re-seeded."""
        self._estimate = self._compute_estimate()

    @property
    def estimate(self) -> Pose:
        """The current estimate: weighted mean position and circular-mean heading of the
        particles on the floor holding most weight, and that floor."""
        return self._estimate

    @property
    def particles(self) -> ParticleSet:
        """A copy of the particles."""
        lv = np.asarray(self.levels, dtype=np.int64)
        return ParticleSet(
            x_m=self._x.copy(),
            y_m=self._y.copy(),
            heading_offset_rad=self._off.copy(),
            step_scale=self._scale.copy(),
            floor=lv[self._fi],
            weight=self._w.copy(),
        )

    # ------------------------------------------------------------------ update
    def update(self, frame: SensorFrame) -> Pose:
        """Advance the filter by one sensor frame; return the new estimate."""
        dt = 0.0 if self._t is None else max(frame.t_s - self._t, 0.0)
        self._t = frame.t_s
        self._heading = float(frame.heading_rad)
        if frame.steps > 0:
            self._t_step = frame.t_s
        self._move(frame.steps, frame.heading_rad, dt, frame.t_s)
        if frame.ble is not None and len(frame.ble) > 0:
            self._observe(frame.ble)
        self._estimate = self._compute_estimate()
        return self._estimate

    def _move(self, steps: int, heading: float, dt: float, t_s: float) -> None:
        s = self.settings
        c = self.config
        n = self.n
        rng = self.rng
        x0, y0 = self._x, self._y
        self._drift_dt += dt
        # rows for the move (4 with steps, 2 without); with steps 2 more for the offset and
        # scale drift, applied for all the time since the last step (the sum of the
        # per-frame random walks, as the offset and scale matter only when stepping)
        z = rng.standard_normal((6 if steps > 0 else 2, n))
        if steps > 0:
            length = steps * c.step_length_estimate_m
            frac = s.step_noise_frac / math.sqrt(steps)
            base = heading + self._off
            hn = math.radians(s.heading_noise_deg)
            jit = s.move_jitter_m

            def draw(z: np.ndarray, sel: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
                sc = self._scale if sel is None else self._scale[sel]
                th = (base if sel is None else base[sel]) + hn * z[0]
                d = length * sc * (1.0 + frac * z[1])
                return d * np.cos(th) + jit * z[2], d * np.sin(th) + jit * z[3]
        else:
            since = t_s - self._t_step
            sd_rate = s.random_walk_stopped_m + (
                s.random_walk_moving_m - s.random_walk_stopped_m
            ) * math.exp(-max(since, 0.0) / max(s.walking_timeout_s, 1e-9))
            sd = sd_rate * math.sqrt(dt)

            def draw(z: np.ndarray, sel: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
                return sd * z[0], sd * z[1]

        if steps > 0 or dt > 0:
            dx, dy = draw(z, None)
            ok = self._path_free(self._fi, x0, y0, dx, dy)
            for _ in range(s.max_trials - 1):
                bad = np.flatnonzero(~ok)
                if bad.size == 0:
                    break
                ddx, ddy = draw(rng.standard_normal((4 if steps > 0 else 2, bad.size)), bad)
                ok2 = self._path_free(self._fi[bad], x0[bad], y0[bad], ddx, ddy)
                dx[bad] = np.where(ok2, ddx, dx[bad])
                dy[bad] = np.where(ok2, ddy, dy[bad])
                ok[bad] = ok2
            if ok.all():
                self._x = x0 + dx
                self._y = y0 + dy
            else:
                self._x = np.where(ok, x0 + dx, x0)
                self._y = np.where(ok, y0 + dy, y0)
                if s.wall_crossing_alive_rate < 1.0:
                    die = ~ok & (rng.random(n) >= s.wall_crossing_alive_rate)
                    w = np.where(die, 0.0, self._w)
                    total = float(w.sum())
                    if total > 0:  # else every particle hit a wall: keep them all
                        self._w = w / total
        if steps > 0 and self._drift_dt > 0:
            root = math.sqrt(self._drift_dt)
            self._drift_dt = 0.0
            self._off = self._off + math.radians(s.heading_offset_rw_deg_per_sqrt_s) * root * z[4]
            self._scale = np.clip(self._scale + s.step_scale_rw_per_sqrt_s * root * z[5], 0.5, 1.5)

    def _path_free(
        self, fi: np.ndarray, x: np.ndarray, y: np.ndarray, dx: np.ndarray, dy: np.ndarray
    ) -> np.ndarray:
        """Whether moves (dx, dy) from (x, y) stay in free cells (end point and points every
        ``wall_check_step_m`` along, at most 12)."""
        if x.size == 0:
            return np.zeros(0, dtype=bool)
        longest = math.sqrt(float(np.max(dx * dx + dy * dy)))
        m = max(1, min(math.ceil(longest / self.settings.wall_check_step_m), 12))
        if m == 1:
            return self._grid.is_free(fi, x + dx, y + dy)
        t = np.arange(1, m + 1) / m
        px = x[:, None] + dx[:, None] * t
        py = y[:, None] + dy[:, None] * t
        return np.asarray(self._grid.is_free(fi[:, None], px, py).all(axis=1))

    def _observe(self, scan: BleScan) -> None:
        s = self.settings
        self._propose_floors(scan)
        ll = self._scan_loglik(self._fi, self._x, self._y, scan.beacon_index, scan.rssi_dbm)
        k = len(scan)
        prior = self._w
        top = float(np.max(ll))
        # augmented MCL: per-reading geometric-mean likelihood under the predicted particles
        q = math.exp(top / k) * float(np.dot(prior, np.exp((ll - top) / k)))
        if self._w_slow is None:
            self._w_slow = q
            self._w_fast = q
        else:
            self._w_slow += s.inject_alpha_slow * (q - self._w_slow)
            self._w_fast += s.inject_alpha_fast * (q - self._w_fast)
        w = prior * np.exp(s.tempering * (ll - top))
        total = float(w.sum())
        if not (total > 0 and math.isfinite(total)):
            self.recoveries += 1
            self._reseed(np.arange(self.n), scan)
            self._w = np.full(self.n, 1.0 / self.n)
            self._w_slow = None
            return
        w /= total
        self._w = w
        inject = 0.0
        if self._w_slow > 0:
            ratio = self._w_fast / (s.inject_threshold * self._w_slow)
            inject = min(max(1.0 - ratio, 0.0), s.inject_max_frac)
        if s.lost_margin_nats > 0:
            deficit = self._expected_ll - float(np.dot(prior, ll)) / k
            lost = (deficit - s.lost_margin_nats) / s.lost_margin_nats
            inject = max(inject, min(max(lost, 0.0), 1.0) * s.inject_max_frac)
        n_new = int(self.rng.binomial(self.n, inject)) if inject > 0 else 0
        ess = 1.0 / float(np.dot(w, w))
        if n_new > 0 or ess < s.resample_ess_frac * self.n:
            self._resample(w)
            if n_new > 0:
                self._reseed(self.rng.choice(self.n, n_new, replace=False), scan)

    def _scan_loglik(
        self, fi: np.ndarray, x: np.ndarray, y: np.ndarray, idx: np.ndarray, rssi: np.ndarray
    ) -> np.ndarray:
        """Sum over the scan's readings of log p(rssi | particle) (N,), untempered."""
        b = self._beacons
        m = self._model
        s = self.settings
        sd = m.shadowing_sd_db
        dx = x[:, None] - b.x_m[idx]
        dy = y[:, None] - b.y_m[idx]
        d2 = dx * dx + dy * dy
        d2 += m.height_offset_m**2 + 1e-4
        # (rssi - mu) / sd, with the floor loss looked up per floor (F, K) then per particle
        base = (rssi - m.tx_power_dbm) / sd
        floor_z = (m.floor_attenuation_db / sd) * self._slabs[:, b.floor_index[idx]]
        z = np.log(d2)
        z *= 5.0 * m.exponent / (math.log(10.0) * sd)
        z += base + floor_z[fi]
        z *= z
        if s.outlier_prob > 0:
            span = max(m.tx_power_dbm + 20.0 - m.sensitivity_dbm, 1.0)
            a = (1.0 - s.outlier_prob) / (sd * math.sqrt(2.0 * math.pi))
            lp = np.log(a * np.exp(-0.5 * z) + s.outlier_prob / span)
            return np.asarray(lp.sum(axis=1))
        return np.asarray(-0.5 * z.sum(axis=1) - len(idx) * (math.log(sd) + _LOG_SQRT_2PI))

    def _propose_floors(self, scan: BleScan) -> None:
        """Move some particles near connectors to the floor of the scan's strongest beacon."""
        s = self.settings
        conn = self._conn
        if len(conn) == 0 or s.floor_switch_fraction <= 0:
            return
        g = int(self._beacons.floor_index[scan.beacon_index[int(np.argmax(scan.rssi_dbm))]])
        cand = np.flatnonzero(self._fi != g)
        if cand.size == 0:
            return
        reach = ~np.isnan(conn.node_xy[conn.shaft, g, 0])  # (M,) shaft reaches floor g
        dx = self._x[cand, None] - conn.x
        dy = self._y[cand, None] - conn.y
        d2 = np.where(
            (self._fi[cand, None] == conn.fi) & reach, dx * dx + dy * dy, np.inf
        )  # (C, M)
        j = np.argmin(d2, axis=1)
        near = d2[np.arange(cand.size), j] <= s.connector_radius_m**2
        pick = near & (self.rng.random(cand.size) < s.floor_switch_fraction)
        if not pick.any():
            return
        sel = cand[pick]
        jj = j[pick]
        dest = conn.node_xy[conn.shaft[jj], g]
        nx = self._x[sel] - conn.x[jj] + dest[:, 0]
        ny = self._y[sel] - conn.y[jj] + dest[:, 1]
        ok = self._grid.is_free(np.full(sel.size, g), nx, ny)
        sel = sel[ok]
        self._x[sel] = nx[ok]
        self._y[sel] = ny[ok]
        self._fi[sel] = g

    def _resample(self, w: np.ndarray) -> None:
        n = self.n
        cum = np.cumsum(w)
        cum[-1] = 1.0
        u = (self.rng.random() + np.arange(n)) / n
        idx = np.searchsorted(cum, u, side="left")
        self._x = self._x[idx]
        self._y = self._y[idx]
        self._off = self._off[idx]
        self._scale = self._scale[idx]
        self._fi = self._fi[idx]
        self._w = np.full(n, 1.0 / n)

    def _reseed(self, which: np.ndarray, scan: BleScan) -> None:
        """Draw particles ``which`` afresh around the scan's strongest beacons (chosen in
        proportion to their received power), on those beacons' floors."""
        s = self.settings
        c = self.config
        b = self._beacons
        rng = self.rng
        k = which.size
        top = np.argsort(-scan.rssi_dbm)[: s.reseed_beacons]
        p = 10.0 ** ((scan.rssi_dbm[top] - scan.rssi_dbm[top].max()) / 10.0)
        pick = scan.beacon_index[top[rng.choice(top.size, k, p=p / p.sum())]]
        fi = b.floor_index[pick]
        x, y = self._sample_near(fi, b.x_m[pick], b.y_m[pick], s.reseed_sd_m)
        self._x[which] = x
        self._y[which] = y
        self._fi[which] = fi
        self._off[which] = math.radians(c.heading_bias_sd_deg) * rng.standard_normal(k)
        self._scale[which] = 1.0 + c.step_length_error_sd_frac * rng.standard_normal(k)

    def _sample_near(
        self, fi: np.ndarray | int, cx: np.ndarray, cy: np.ndarray, sd: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points N((cx, cy), sd^2) in free space of floor index ``fi`` (rejection
        sampling, a few rounds; what is still unplaced then goes to the free cell nearest
        its centre among random free cells of the floor)."""
        rng = self.rng
        k = cx.size
        fis = np.broadcast_to(np.asarray(fi, dtype=np.int64), (k,))
        x = np.empty(k)
        y = np.empty(k)
        todo = np.arange(k)
        for _ in range(8):
            if todo.size == 0:
                break
            tx = cx[todo] + sd * rng.standard_normal(todo.size)
            ty = cy[todo] + sd * rng.standard_normal(todo.size)
            ok = self._grid.is_free(fis[todo], tx, ty)
            x[todo[ok]] = tx[ok]
            y[todo[ok]] = ty[ok]
            todo = todo[~ok]
        for i in todo.tolist():  # rare: centre far from free space
            fx, fy = self._grid.random_free(int(fis[i]), 256, rng)
            j = int(np.argmin((fx - cx[i]) ** 2 + (fy - cy[i]) ** 2))
            x[i], y[i] = fx[j], fy[j]
        return x, y

    def _compute_estimate(self) -> Pose:
        w = self._w
        per_floor = np.bincount(self._fi, weights=w, minlength=len(self.levels))
        f = int(np.argmax(per_floor))
        on = self._fi == f
        wf = w[on]
        tot = float(wf.sum())
        if tot <= 0:
            wf = np.full(int(on.sum()), 1.0)
            tot = float(wf.sum())
        x = float(np.dot(wf, self._x[on]) / tot)
        y = float(np.dot(wf, self._y[on]) / tot)
        h = self._heading + self._off[on]
        heading = math.atan2(float(np.dot(wf, np.sin(h))), float(np.dot(wf, np.cos(h))))
        return Pose(x, y, heading, self.levels[f])


# ---------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class TrackResult:
    """The localizer run along a scripted walk: per frame (T,) the planar error [m]
    between the estimate and the truth, whether the floor was right, and the estimates
    ``est_x_m``, ``est_y_m``, ``est_floor``."""

    error_m: np.ndarray
    floor_ok: np.ndarray
    est_x_m: np.ndarray
    est_y_m: np.ndarray
    est_floor: np.ndarray
    recoveries: int

    @property
    def mean_error_m(self) -> float:
        return float(np.mean(self.error_m))

    @property
    def floor_accuracy(self) -> float:
        return float(np.mean(self.floor_ok))


def track_walk(
    plan: FloorPlan,
    walk: WalkTrace,
    config: SensorConfig,
    seed: int | np.random.SeedSequence,
    *,
    n_particles: int = 500,
    start_sd_m: float = 1.0,
    settings: LocalizerConfig | None = None,
) -> TrackResult:
    """Simulate the phone along ``walk`` and run a localizer started at the walk's first
    pose (SD ``start_sd_m``); the phone and the filter get independent streams of
    ``seed``."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    s_phone, s_filter = ss.spawn(2)
    phone = PhoneSensors(plan, config, np.random.default_rng(s_phone))
    loc = Localizer(
        plan,
        config,
        np.random.default_rng(s_filter),
        n_particles=n_particles,
        start=walk.pose(0),
        start_sd_m=start_sd_m,
        settings=settings,
    )
    t = len(walk)
    ex = np.empty(t)
    ey = np.empty(t)
    ef = np.empty(t, dtype=np.int64)
    for i in range(t):
        est = loc.update(phone.read(float(walk.t_s[i]), walk.pose(i), float(walk.distance_m[i])))
        ex[i], ey[i], ef[i] = est.x, est.y, est.floor
    err = np.hypot(ex - walk.x_m, ey - walk.y_m)
    return TrackResult(err, ef == walk.floor, ex, ey, ef, loc.recoveries)
