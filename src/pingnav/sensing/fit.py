"""Fit the BLE path-loss model to real scans: HULOP's localization sample.

``FilesForMapService/location/mapdata.json`` (hulop/MapService) holds the site's beacons
(``beacons``: one CSV string, ``uuid,major,minor,x,y,z,floor`` per line) and 440 scans
taken at surveyed points (``samples``: one CSV string, per line ``unix_ms,Beacon,x,y,z,
floor,count`` then ``count`` triples ``major,minor,rssi``; -100 means unseen).

:func:`fit_path_loss` fits ``rssi = tx_power_dbm - 10 n log10(d)`` (with
``d = sqrt(d_xy^2 + height_offset_m^2)``) to the heard readings by robust least squares,
splits the residual spread into its scan-to-scan, spatial and per-beacon parts, and fits
the chance that a beacon goes unseen as a logistic function of distance. The z columns
are ignored (all 0 in the sample): ``height_offset_m`` stands in for the height of the
beacons above the phone. Run
``python -m pingnav.sensing.fit path/to/mapdata.json`` to print the figures as JSON.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import least_squares, minimize

from pingnav.errors import PingnavError
from pingnav.sensing.ble import PathLossModel

BEACON_COLUMNS = ("uuid", "major", "minor", "x_m", "y_m", "z_m", "floor")
"""Columns of the beacons table (one row per beacon)."""
SAMPLE_COLUMNS = (
    "scan",
    "t_ms",
    "x_m",
    "y_m",
    "z_m",
    "floor",
    "major",
    "minor",
    "rssi_dbm",
)
"""Columns of the samples table (one row per reading of one scan; ``scan`` numbers the
scans from 0)."""

DISTANCE_BINS_M = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 15.0, 30.0)
"""Bins of planar distance [m] for the unseen fractions."""


def load_hulop_scans(mapdata_json: Path | str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Read the beacons and the BLE scans of a HULOP ``mapdata.json``.

    Returns ``(beacons, samples)`` with :data:`BEACON_COLUMNS` and :data:`SAMPLE_COLUMNS`.
    Raises :class:`PingnavError` naming the file and the item on malformed input.
    """
    path = Path(mapdata_json)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise PingnavError(f"cannot read: {err.strerror or err}", file=path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise PingnavError(
            f"not JSON: {err.msg} at line {err.lineno} column {err.colno}", file=path
        ) from None
    if not isinstance(doc, dict):
        raise PingnavError("the top level is not a JSON object", file=path)
    beacon_rows = [_beacon_row(f, item, path) for f, item in _csv_lines(doc, "beacons", path)]
    if not beacon_rows:
        raise PingnavError("no beacons", file=path, item="beacons")
    sample_rows: list[tuple[Any, ...]] = []
    scan = 0
    for fields, item in _csv_lines(doc, "samples", path):
        sample_rows.extend(_sample_rows(fields, item, scan, path))
        scan += 1
    if scan == 0:
        raise PingnavError("no scans", file=path, item="samples")
    beacons = pd.DataFrame(beacon_rows, columns=list(BEACON_COLUMNS))
    dup = beacons.duplicated(["major", "minor"])
    if dup.any():
        row = beacons[dup].iloc[0]
        raise PingnavError(
            f"beacon major {row.major} minor {row.minor} is listed twice",
            file=path,
            item="beacons",
        )
    samples = pd.DataFrame(sample_rows, columns=list(SAMPLE_COLUMNS))
    return beacons, samples


def _csv_lines(doc: dict[str, Any], key: str, path: Path) -> list[tuple[list[str], str]]:
    """The CSV lines of ``doc[key]`` (a list of ``{"data": str}``), split into fields, with
    the item name of each line for error messages."""
    if key not in doc:
        raise PingnavError("is missing", file=path, item=key)
    entries = doc[key]
    if not isinstance(entries, list):
        raise PingnavError("is not a list", file=path, item=key)
    out: list[tuple[list[str], str]] = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or not isinstance(entry.get("data"), str):
            raise PingnavError(
                'is not an object with a "data" string', file=path, item=f"{key}[{i}]"
            )
        for j, line in enumerate(entry["data"].splitlines(), start=1):
            line = line.strip()
            if line:
                out.append(([f.strip() for f in line.split(",")], f"{key}[{i}] line {j}"))
    return out


def _num(text: str, what: str, item: str, kind: type = float) -> Any:
    try:
        v = kind(float(text)) if kind is int else float(text)
    except ValueError:
        raise PingnavError(f"{what} {text!r} is not a number", item=item) from None
    if kind is float and not math.isfinite(v):
        raise PingnavError(f"{what} {text!r} is not finite", item=item)
    if kind is int and float(text) != v:
        raise PingnavError(f"{what} {text!r} is not an integer", item=item)
    return v


def _beacon_row(f: list[str], item: str, path: Path) -> tuple[Any, ...]:
    try:
        if len(f) != 7:
            raise PingnavError(
                f"has {len(f)} fields, not 7 (uuid, major, minor, x, y, z, floor)", item=item
            )
        return (
            f[0],
            _num(f[1], "major", item, int),
            _num(f[2], "minor", item, int),
            _num(f[3], "x", item),
            _num(f[4], "y", item),
            _num(f[5], "z", item),
            _num(f[6], "floor", item, int),
        )
    except PingnavError as err:
        raise err.with_file(path) from None


def _sample_rows(f: list[str], item: str, scan: int, path: Path) -> list[tuple[Any, ...]]:
    try:
        if len(f) < 7 or f[1] != "Beacon":
            raise PingnavError("is not 'unix_ms,Beacon,x,y,z,floor,count,...'", item=item)
        t_ms = _num(f[0], "time", item, int)
        x, y, z = (_num(f[k], "xyz"[k - 2], item) for k in (2, 3, 4))
        floor = _num(f[5], "floor", item, int)
        count = _num(f[6], "count", item, int)
        if count < 0 or len(f) != 7 + 3 * count:
            raise PingnavError(
                f"count {count} needs {7 + 3 * count} fields, the line has {len(f)}", item=item
            )
        rows = []
        for k in range(count):
            a = 7 + 3 * k
            rows.append(
                (
                    scan,
                    t_ms,
                    x,
                    y,
                    z,
                    floor,
                    _num(f[a], "major", item, int),
                    _num(f[a + 1], "minor", item, int),
                    _num(f[a + 2], "rssi", item),
                )
            )
        return rows
    except PingnavError as err:
        raise err.with_file(path) from None


@dataclass(frozen=True)
class PathLossFit:
    """The fitted path-loss model and the spread of the readings around it."""

    tx_power_dbm: float
    """Mean RSSI at 1 m [dBm]."""
    exponent: float
    """Path-loss exponent n."""
    residual_sd_db: float
    """SD of the heard readings around the fit [dB] (the shadowing)."""
    residual_mad_db: float
    """Median absolute deviation of the residuals [dB] (unscaled; x1.4826 ~ SD)."""
    residual_p05_db: float
    """5th percentile of the residuals [dB]."""
    residual_p95_db: float
    """95th percentile of the residuals [dB]."""
    scan_to_scan_sd_db: float
    """Residual SD within one (place, beacon) across repeated scans [dB]."""
    spatial_sd_db: float
    """SD of the (place, beacon) mean residuals beyond what scan-to-scan noise explains [dB]."""
    beacon_offset_sd_db: float
    """SD of the per-beacon mean residuals [dB]."""
    height_offset_m: float
    """Height offset assumed in the distance [m]."""
    n_pairs: int
    """Heard (scan, beacon) readings used in the fit."""
    n_unseen: int
    """Readings of known beacons marked unseen (at or below ``sensitivity_dbm``)."""
    n_unknown_beacon: int
    """Readings of beacons absent from the beacons table (left out)."""
    n_scans: int
    """Scans read."""
    floors: tuple[int, ...]
    """Floors of the scans; only pairs with the beacon on the scan's floor are used."""
    distance_range_m: tuple[float, float]
    """Smallest and largest planar distance among the used pairs [m]."""
    unseen_by_distance: tuple[tuple[float, float, int, float], ...]
    """Per distance bin: (from [m], to [m], readings, fraction unseen)."""
    dropout_prob_at_0m: float
    """Logistic fit of unseen vs distance: probability at 0 m."""
    dropout_logit_per_m: float
    """Logistic fit of unseen vs distance: slope of the log-odds [1/m]."""
    sensitivity_dbm: float
    """The value marking unseen beacons [dBm]."""

    def model(self, floor_attenuation_db: float = 15.0) -> PathLossModel:
        """The fitted model as a :class:`PathLossModel` (floors are not in the data)."""
        return PathLossModel(
            tx_power_dbm=self.tx_power_dbm,
            exponent=self.exponent,
            shadowing_sd_db=self.residual_sd_db,
            floor_attenuation_db=floor_attenuation_db,
            sensitivity_dbm=self.sensitivity_dbm,
            height_offset_m=self.height_offset_m,
        )

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (numbers rounded to 4 decimals)."""

        def rnd(v: Any) -> Any:
            if isinstance(v, float):
                return round(v, 4)
            if isinstance(v, (list, tuple)):
                return [rnd(x) for x in v]
            return v

        return {k: rnd(v) for k, v in asdict(self).items()}


def fit_path_loss(
    beacons: pd.DataFrame,
    samples: pd.DataFrame,
    *,
    height_offset_m: float = 1.0,
    sensitivity_dbm: float = -100.0,
    robust_scale_db: float = 4.0,
) -> PathLossFit:
    """Fit the log-distance model to the heard readings (RSSI above ``sensitivity_dbm``).

    Least squares with scipy's ``soft_l1`` loss (scale ``robust_scale_db`` [dB]) over
    (tx power, exponent); distances are planar plus ``height_offset_m`` [m] in
    quadrature. Readings of beacons missing from ``beacons`` are left out and counted;
    only beacons on the scan's floor are used (HULOP's sample is all one floor).
    """
    if len(beacons) == 0 or len(samples) == 0:
        raise PingnavError("no beacons or no samples to fit", item="path-loss fit")
    table = beacons.set_index(["major", "minor"])[["x_m", "y_m", "floor"]]
    table.columns = ["x_m_beacon", "y_m_beacon", "floor_beacon"]
    keyed = samples.join(table, on=["major", "minor"])
    known = keyed["x_m_beacon"].notna()
    n_unknown = int((~known).sum())
    same_floor = known & (keyed["floor"] == keyed["floor_beacon"])
    use = keyed[same_floor]
    d = np.hypot(
        use["x_m"].to_numpy(float) - use["x_m_beacon"].to_numpy(float),
        use["y_m"].to_numpy(float) - use["y_m_beacon"].to_numpy(float),
    )
    rssi = use["rssi_dbm"].to_numpy(float)
    heard = rssi > sensitivity_dbm
    if heard.sum() < 3:
        raise PingnavError(
            f"only {int(heard.sum())} heard readings of known beacons", item="path-loss fit"
        )
    dh, rh = d[heard], rssi[heard]
    log_d = np.log10(np.sqrt(dh * dh + height_offset_m**2))

    def resid(p: np.ndarray) -> np.ndarray:
        return np.asarray(rh - (p[0] - 10.0 * p[1] * log_d))

    sol = least_squares(resid, x0=[-70.0, 2.0], loss="soft_l1", f_scale=robust_scale_db)
    tx, n = float(sol.x[0]), float(sol.x[1])
    res = resid(sol.x)
    # decomposition of the spread: within (place, beacon) groups, between them, per beacon
    frame = pd.DataFrame(
        {
            "place": use["x_m"].round(3).astype(str).to_numpy()[heard]
            + ","
            + use["y_m"].round(3).astype(str).to_numpy()[heard],
            "beacon": (use["major"].astype(str) + ":" + use["minor"].astype(str)).to_numpy()[heard],
            "res": res,
        }
    )
    groups = frame.groupby(["place", "beacon"])["res"]
    dev = frame["res"] - groups.transform("mean")
    dof = max(len(frame) - groups.ngroups, 1)
    within_var = float((dev**2).sum()) / dof
    sizes = groups.size().to_numpy(float)
    between_var = float(groups.mean().var(ddof=1)) if groups.ngroups > 1 else 0.0
    spatial_var = max(between_var - within_var * float(np.mean(1.0 / sizes)), 0.0)
    beacon_sd = float(frame.groupby("beacon")["res"].mean().std(ddof=1))
    # unseen beacons by distance, and a logistic fit of it
    unseen = ~heard
    bins: list[tuple[float, float, int, float]] = []
    for lo, hi in itertools.pairwise(DISTANCE_BINS_M):
        m = (d >= lo) & (d < hi)
        if m.any():
            bins.append((lo, hi, int(m.sum()), float(unseen[m].mean())))
    p0, slope = _logistic_fit(d, unseen.astype(float))
    floors = tuple(sorted({int(f) for f in samples["floor"].unique()}))
    return PathLossFit(
        tx_power_dbm=tx,
        exponent=n,
        residual_sd_db=float(np.std(res, ddof=2)),
        residual_mad_db=float(np.median(np.abs(res - np.median(res)))),
        residual_p05_db=float(np.percentile(res, 5)),
        residual_p95_db=float(np.percentile(res, 95)),
        scan_to_scan_sd_db=math.sqrt(within_var),
        spatial_sd_db=math.sqrt(spatial_var),
        beacon_offset_sd_db=beacon_sd if math.isfinite(beacon_sd) else 0.0,
        height_offset_m=height_offset_m,
        n_pairs=int(heard.sum()),
        n_unseen=int(unseen.sum()),
        n_unknown_beacon=n_unknown,
        n_scans=int(samples["scan"].nunique()),
        floors=floors,
        distance_range_m=(float(d.min()), float(d.max())),
        unseen_by_distance=tuple(bins),
        dropout_prob_at_0m=p0,
        dropout_logit_per_m=slope,
        sensitivity_dbm=sensitivity_dbm,
    )


def _logistic_fit(d_m: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood logistic regression of ``y`` (0/1) on distance: (p at 0 m,
    slope of the log-odds per metre)."""

    def nll(p: np.ndarray) -> float:
        z = p[0] + p[1] * d_m
        return float(np.sum(np.logaddexp(0.0, z) - y * z))

    mean = float(np.clip(np.mean(y), 1e-6, 1 - 1e-6))
    sol = minimize(nll, x0=[math.log(mean / (1 - mean)), 0.0], method="BFGS")
    a, b = float(sol.x[0]), float(sol.x[1])
    return 1.0 / (1.0 + math.exp(-a)), b


def main(argv: Sequence[str] | None = None) -> int:
    """Print the fit of a ``mapdata.json`` as JSON (for the record and the report)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print("usage: python -m pingnav.sensing.fit path/to/mapdata.json", file=sys.stderr)
        return 2
    try:
        beacons, samples = load_hulop_scans(Path(args[0]))
        fit = fit_path_loss(beacons, samples)
        flat = fit_path_loss(beacons, samples, height_offset_m=0.0)
    except PingnavError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = fit.to_json()
    out["exponent_with_height_offset_0m"] = round(flat.exponent, 4)
    out["tx_power_dbm_with_height_offset_0m"] = round(flat.tx_power_dbm, 4)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
