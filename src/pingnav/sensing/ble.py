"""BLE beacons as a phone hears them: the log-distance path-loss model, its likelihood,
scans, and the building's beacons as arrays.

The model (one for all beacons of a site)::

    rssi [dBm] = tx_power_dbm - 10 n log10(d / 1 m) - floor_attenuation_db * floors_apart
                 + shadowing,        shadowing ~ N(0, shadowing_sd_db^2)

with ``d = sqrt(d_xy^2 + height_offset_m^2)``: beacons hang above the phone, so a phone
standing right under a beacon is still ``height_offset_m`` away (this also keeps the
logarithm finite). A beacon whose signal falls below ``sensitivity_dbm`` is not reported;
scans mark such beacons with ``sensitivity_dbm`` (HULOP writes -100 for "unseen").

Unseen beacons: :meth:`PathLossModel.log_likelihood` scores an entry at or below the
sensitivity as censored (the probability that the signal is below the floor, or dropped
by the scanner: see ``dropout_prob``). The particle filter passes only the reported
beacons (it ignores unseen ones): real scans miss about a fifth of the beacons even
within a metre (HULOP's sample scans: 20 % at 0-1 m, 27 % at 7-8 m), and a phone reports
only its strongest few, so "not heard" says little about distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.special import log_ndtr

from pingnav.building.model import FloorPlan

LN10 = math.log(10.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def floors_apart(a: np.ndarray | int, b: np.ndarray | int) -> np.ndarray:
    """How many floor slabs lie between floors ``a`` and ``b`` (vectorized, broadcast).

    Floors are numbered as HULOP numbers them, with no floor 0: from -1 (first basement)
    to 1 (ground floor) is one slab, from 1 to 3 two.
    """
    aa = np.asarray(a, dtype=np.int64)
    bb = np.asarray(b, dtype=np.int64)
    n = np.abs(aa - bb)
    return np.asarray(n - ((aa * bb) < 0), dtype=np.int64)


@dataclass(frozen=True)
class PathLossModel:
    """Log-distance path loss with Gaussian shadowing (see the module docstring)."""

    tx_power_dbm: float = -80.6
    """Mean received power at 1 m [dBm] (fitted on HULOP's sample scans)."""
    exponent: float = 1.12
    """Path-loss exponent n (10 n dB per decade of distance)."""
    shadowing_sd_db: float = 4.0
    """SD of one reading around the model [dB] (fast fading and shadowing together)."""
    floor_attenuation_db: float = 15.0
    """Loss per floor slab between the beacon and the phone [dB] (ITU-R P.1238, offices)."""
    sensitivity_dbm: float = -100.0
    """Detection floor [dBm]: weaker signals are not reported."""
    height_offset_m: float = 1.0
    """Height of the beacons above the phone [m], added in quadrature to the distance."""

    def __post_init__(self) -> None:
        if not (self.shadowing_sd_db > 0 and math.isfinite(self.shadowing_sd_db)):
            raise ValueError(f"shadowing_sd_db must be positive, not {self.shadowing_sd_db}")
        if not self.height_offset_m >= 0:
            raise ValueError(f"height_offset_m must be >= 0, not {self.height_offset_m}")

    def distance_3d_m(self, d_m: np.ndarray | float) -> np.ndarray:
        """Beacon-phone distance [m] from the planar one, never below 0.1 m."""
        d = np.asarray(d_m, dtype=float)
        return np.maximum(np.sqrt(d * d + self.height_offset_m**2), 0.1)

    def expected_rssi(
        self, d_m: np.ndarray | float, floors_apart: np.ndarray | int = 0
    ) -> np.ndarray:
        """Mean RSSI [dBm] at planar distance ``d_m`` [m] through ``floors_apart`` slabs
        (arrays broadcast together)."""
        d3 = self.distance_3d_m(d_m)
        return np.asarray(
            self.tx_power_dbm
            - (10.0 * self.exponent / LN10) * np.log(d3)
            - self.floor_attenuation_db * np.asarray(floors_apart, dtype=float)
        )

    def log_likelihood(
        self,
        rssi_dbm: np.ndarray | float,
        d_m: np.ndarray | float,
        floors_apart: np.ndarray | int = 0,
        *,
        outlier_prob: float = 0.0,
        dropout_prob: np.ndarray | float = 0.0,
    ) -> np.ndarray:
        """Log-likelihood of each reading (arrays broadcast together; no sum taken).

        A reading above ``sensitivity_dbm`` scores the Gaussian density, mixed with a
        uniform outlier density over [sensitivity, tx_power + 20 dB] with probability
        ``outlier_prob`` (robustness against multipath spikes), times (1 - dropout). A
        reading at or below the sensitivity (or NaN) is "unseen": it scores
        ``log(dropout + (1 - dropout) P(rssi < sensitivity))``.
        """
        r = np.asarray(rssi_dbm, dtype=float)
        mu = self.expected_rssi(d_m, floors_apart)
        sd = self.shadowing_sd_db
        z = (r - mu) / sd
        seen = r > self.sensitivity_dbm
        log_pdf = -0.5 * z * z - math.log(sd) - _LOG_SQRT_2PI
        if outlier_prob > 0.0:
            span = max(self.tx_power_dbm + 20.0 - self.sensitivity_dbm, 1.0)
            log_pdf = np.logaddexp(
                log_pdf + math.log1p(-outlier_prob), math.log(outlier_prob / span)
            )
        drop = np.asarray(dropout_prob, dtype=float)
        if np.all(seen):
            if np.any(drop > 0):
                return np.asarray(log_pdf + np.log1p(-drop))
            return np.asarray(log_pdf)
        below = log_ndtr((self.sensitivity_dbm - mu) / sd)
        unseen_ll = np.log(drop + (1.0 - drop) * np.exp(below))
        seen_ll = log_pdf + np.log1p(-np.minimum(drop, 1.0 - 1e-12))
        return np.asarray(np.where(seen, seen_ll, unseen_ll))


@dataclass(frozen=True)
class BleScan:
    """One BLE scan: the reported beacons (indices into ``plan.beacons``) and their RSSI.

    ``beacon_index`` (K,) int and ``rssi_dbm`` (K,) float, strongest first; K may be 0.
    """

    t_s: float
    beacon_index: np.ndarray
    rssi_dbm: np.ndarray

    def __len__(self) -> int:
        return int(self.beacon_index.shape[0])


@dataclass(frozen=True, eq=False)
class BeaconArrays:
    """A plan's beacons as arrays, for vectorized distance and floor computations.

    ``x_m``, ``y_m`` (B,) positions [m], ``floor`` (B,) floor numbers, ``floor_index`` (B,)
    the position of each beacon's floor in ``levels`` (the plan's floors, sorted).
    """

    x_m: np.ndarray
    y_m: np.ndarray
    floor: np.ndarray
    floor_index: np.ndarray
    levels: tuple[int, ...]

    @classmethod
    def from_plan(cls, plan: FloorPlan) -> BeaconArrays:
        levels = tuple(sorted(plan.levels))
        pos = {lv: i for i, lv in enumerate(levels)}
        x = np.array([b.x for b in plan.beacons], dtype=float)
        y = np.array([b.y for b in plan.beacons], dtype=float)
        f = np.array([b.floor for b in plan.beacons], dtype=np.int64)
        fi = np.array([pos[b.floor] for b in plan.beacons], dtype=np.int64)
        for a in (x, y, f, fi):
            a.setflags(write=False)
        return cls(x, y, f, fi, levels)

    def __len__(self) -> int:
        return int(self.x_m.shape[0])

    @cached_property
    def slabs(self) -> np.ndarray:
        """(F, F) floors apart between the plan's floors, by floor index."""
        lv = np.asarray(self.levels, dtype=np.int64)
        out = floors_apart(lv[:, None], lv[None, :])
        out.setflags(write=False)
        return out


def beacon_arrays(plan: FloorPlan) -> BeaconArrays:
    """The (cached) beacon arrays of ``plan``."""
    cache: dict[str, BeaconArrays] = plan.__dict__.setdefault("_sensing_cache", {})
    if "beacons" not in cache:
        cache["beacons"] = BeaconArrays.from_plan(plan)
    return cache["beacons"]
