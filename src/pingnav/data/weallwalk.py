"""Reader of WeAllWalk (Flores and Manduchi, ACM TACCESS 2018; CC BY 4.0): annotated
inertial recordings of blind walkers (long cane, "WC") and sighted walkers ("NA").

Layout of the folder (``<root>``):

- ``xml/T{route}_ID{subject}_{WC|NA}.xml``: one walk's annotation. ``PathSegment``
  elements with ``StartTime`` / ``EndTime`` [s from the start of the sensor log], the
  heel strikes (``Steps/Step`` with ``WhichFoot`` L/R and ``Time`` [s]), a compass-like
  ``Direction`` (``E``, ``NE``, ...) for a straight segment or ``TurnXtoY`` for a turn,
  which also has ``TurnTime`` [s] and ``TurnInDegrees`` (negative: a right turn);
  optional ``Features/Feature`` (``StartTime``, ``EndTime``, ``Description``: veering,
  stops, cane contacts); free-text ``SubjectAnnotations`` and ``OtherAnnotations``.
  ``NSteps`` is kept as declared: in three files it differs from the steps listed.
- ``sensor/iPhoneSensors_T{route}_ID{subject}_1L_{WC|NA}.csv.gz``: iOS device motion of
  the phone in the left pocket, 25 Hz, 41 comma-separated columns, no header (names in
  :data:`SENSOR_COLUMNS`).

Heading (:func:`heading_track`): by default the rotation rate projected on the upward
vertical (minus the unit gravity vector, both in the device frame) and integrated over
time: the rotation about the vertical whatever the phone's attitude in the pocket. It is
the robust choice: over the 303 annotated turns it lands within 15 deg of the annotated
angle in 67 % of turns (96 % within 30 deg), against 43 % (68 %) for the attitude's yaw,
whose Euler angle jumps with the phone upright in a pocket. ``method="yaw"`` gives the
unwrapped attitude yaw instead.
"""

from __future__ import annotations

import itertools
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pingnav.errors import PingnavError

SENSOR_COLUMNS: tuple[str, ...] = (
    "t_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    *(f"rot_m{i}{j}" for i in range(1, 4) for j in range(1, 4)),
    "quat_x",
    "quat_y",
    "quat_z",
    "quat_w",
    "rot_rate_x_rps",
    "rot_rate_y_rps",
    "rot_rate_z_rps",
    "user_acc_x_g",
    "user_acc_y_g",
    "user_acc_z_g",
    "gravity_x_g",
    "gravity_y_g",
    "gravity_z_g",
    "mag_x_ut",
    "mag_y_ut",
    "mag_z_ut",
    "mag_accuracy",
    "acc_raw_x_g",
    "acc_raw_y_g",
    "acc_raw_z_g",
    "gyro_raw_x_rps",
    "gyro_raw_y_rps",
    "gyro_raw_z_rps",
    "mag_raw_x_ut",
    "mag_raw_y_ut",
    "mag_raw_z_ut",
    "unused_39",
    "unused_40",
)
"""Names of the 41 sensor columns (device frame; rates in rad/s, accelerations in g,
magnetic field in microtesla), as inferred from the files."""

SAMPLE_RATE_HZ = 25.0
"""Nominal rate of the sensor logs."""

BLIND_GROUP = "WC"
"""Group code of the long-cane users (subjects 1, 2, 3, 5, 6, 7, 8, 9, 10)."""
SIGHTED_GROUP = "NA"
"""Group code of the sighted walkers (subjects 11-15)."""
GUIDE_DOG_GROUP = "GD"
"""Group code of the guide-dog users (same file format)."""
GROUPS = {BLIND_GROUP: "long cane", SIGHTED_GROUP: "none (sighted)", GUIDE_DOG_GROUP: "guide dog"}
"""Every group of WeAllWalk and the walker's aid."""

_XML_NAME = re.compile(r"^T(\d+)_ID(\d+)_(WC|NA|GD)\.xml$")
_TURN_DIR = re.compile(r"^Turn([A-Z]+)to([A-Z]+)$")


class WeAllWalkError(PingnavError):
    """A WeAllWalk file is missing or malformed."""


@dataclass(frozen=True)
class Step:
    """One heel strike."""

    t_s: float
    foot: str
    """"L" or "R"."""


@dataclass(frozen=True)
class Feature:
    """An annotated event (veering, a stop, a cane contact, ...) and its time span [s]."""

    start_s: float
    end_s: float
    description: str


@dataclass(frozen=True)
class PathSegment:
    """One annotated segment of a walk: a straight stretch or a turn."""

    id: int
    spatial_id: str
    kind: str
    """"straight" or "turn"."""
    start_s: float
    end_s: float
    direction: str
    """As annotated: a compass direction ("E", "NE") or "TurnEtoS"."""
    n_steps_declared: int
    steps: tuple[Step, ...]
    features: tuple[Feature, ...] = ()
    turn_time_s: float | None = None
    """The annotated moment of the turn (turns only)."""
    turn_deg: float | None = None
    """Signed turn angle [deg], positive left (turns only)."""
    turn_from: str | None = None
    """Compass direction before the turn ("E" of "TurnEtoS")."""
    turn_to: str | None = None

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def is_turn(self) -> bool:
        return self.kind == "turn"

    def step_times(self) -> np.ndarray:
        """Heel-strike times [s], as listed."""
        return np.array([s.t_s for s in self.steps], dtype=float)


@dataclass(frozen=True)
class WalkAnnotation:
    """The annotation of one walk."""

    path: Path
    route: int
    subject: int
    group: str
    """"WC" (long cane), "NA" (sighted) or "GD" (guide dog)."""
    segments: tuple[PathSegment, ...]
    subject_notes: tuple[str, ...] = ()
    other_notes: tuple[str, ...] = ()

    @property
    def start_s(self) -> float:
        return self.segments[0].start_s

    @property
    def end_s(self) -> float:
        return self.segments[-1].end_s

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def turns(self) -> tuple[PathSegment, ...]:
        return tuple(s for s in self.segments if s.is_turn)

    @property
    def straights(self) -> tuple[PathSegment, ...]:
        return tuple(s for s in self.segments if not s.is_turn)

    @property
    def features(self) -> tuple[Feature, ...]:
        return tuple(f for s in self.segments for f in s.features)

    @property
    def n_steps(self) -> int:
        return sum(len(s.steps) for s in self.segments)

    def step_times(self) -> np.ndarray:
        """Every heel-strike time of the walk [s], sorted."""
        if not self.segments:
            return np.zeros(0)
        return np.sort(np.concatenate([s.step_times() for s in self.segments]))


@dataclass(frozen=True)
class WalkRef:
    """Where one walk's files are."""

    route: int
    subject: int
    group: str
    xml_path: Path
    sensor_path: Path | None
    """None when the sensor log is absent."""

    @property
    def name(self) -> str:
        return f"T{self.route}_ID{self.subject}_{self.group}"


# ---------------------------------------------------------------------- annotations


def _text(el: ET.Element, tag: str, file: Path, item: str, *, required: bool = True) -> str | None:
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        if required:
            raise WeAllWalkError(f"has no {tag}", file=file, item=item)
        return None
    return child.text.strip()


def _float(el: ET.Element, tag: str, file: Path, item: str) -> float:
    raw = _text(el, tag, file, item)
    assert raw is not None
    try:
        v = float(raw)
    except ValueError:
        raise WeAllWalkError(f"{tag} {raw!r} is not a number", file=file, item=item) from None
    if not math.isfinite(v):
        raise WeAllWalkError(f"{tag} {raw!r} is not finite", file=file, item=item)
    return v


def _int(el: ET.Element, tag: str, file: Path, item: str) -> int:
    raw = _text(el, tag, file, item)
    assert raw is not None
    try:
        return int(raw)
    except ValueError:
        raise WeAllWalkError(f"{tag} {raw!r} is not an integer", file=file, item=item) from None


def read_annotation(xml_path: str | Path) -> WalkAnnotation:
    """Read one walk's XML annotation; raise :class:`WeAllWalkError` naming the file and
    the element when it is malformed."""
    path = Path(xml_path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise WeAllWalkError("file not found", file=path) from None
    except ET.ParseError as err:
        line, col = err.position
        raise WeAllWalkError(
            f"not well-formed XML ({err})",
            file=path,
            item=f"line {line}, column {col}",
        ) from None
    route = _int(root, "PathID", path, "root")
    subject = _int(root, "SubjectID", path, "root")
    group = _text(root, "MobilityTool", path, "root")
    assert group is not None
    if group not in GROUPS:
        raise WeAllWalkError(
            f"MobilityTool {group!r} is not {', '.join(GROUPS)}", file=path, item="root"
        )
    segs_el = root.find("Segments")
    if segs_el is None:
        raise WeAllWalkError("has no Segments", file=path, item="root")
    segments: list[PathSegment] = []
    for k, ps in enumerate(segs_el.findall("PathSegment"), start=1):
        segments.append(_segment(ps, path, k))
    if not segments:
        raise WeAllWalkError("has no PathSegment", file=path, item="Segments")
    for a, b in itertools.pairwise(segments):
        if b.start_s < a.start_s:
            raise WeAllWalkError(
                f"starts at {b.start_s} s, before segment {a.id} ({a.start_s} s)",
                file=path,
                item=f"PathSegment {b.id}",
            )
    notes = tuple(
        e.text.strip() for e in root.findall("SubjectAnnotations") if e.text and e.text.strip()
    )
    other = tuple(
        e.text.strip() for e in root.findall("OtherAnnotations") if e.text and e.text.strip()
    )
    return WalkAnnotation(path, route, subject, group, tuple(segments), notes, other)


def _segment(ps: ET.Element, path: Path, k: int) -> PathSegment:
    raw_id = _text(ps, "PathSegmentID", path, f"PathSegment #{k}", required=False)
    item = f"PathSegment {raw_id or '#' + str(k)}"
    seg_id = _int(ps, "PathSegmentID", path, item) if raw_id is not None else k
    start = _float(ps, "StartTime", path, item)
    end = _float(ps, "EndTime", path, item)
    if end < start:
        raise WeAllWalkError(f"EndTime {end} is before StartTime {start}", file=path, item=item)
    direction = _text(ps, "Direction", path, item)
    assert direction is not None
    n_declared = _int(ps, "NSteps", path, item) if ps.find("NSteps") is not None else -1
    steps: list[Step] = []
    steps_el = ps.find("Steps")
    for j, st in enumerate(steps_el.findall("Step") if steps_el is not None else [], start=1):
        sitem = f"{item}, step {j}"
        t = _float(st, "Time", path, sitem)
        foot = _text(st, "WhichFoot", path, sitem)
        if foot not in ("L", "R"):
            raise WeAllWalkError(f"WhichFoot {foot!r} is not L or R", file=path, item=sitem)
        steps.append(Step(t, foot))
    features: list[Feature] = []
    feats_el = ps.find("Features")
    for j, fe in enumerate(feats_el.findall("Feature") if feats_el is not None else [], start=1):
        fitem = f"{item}, feature {j}"
        features.append(
            Feature(
                _float(fe, "StartTime", path, fitem),
                _float(fe, "EndTime", path, fitem),
                _text(fe, "Description", path, fitem, required=False) or "",
            )
        )
    spatial = _text(ps, "SpatialSegmentID", path, item, required=False) or ""
    m = _TURN_DIR.match(direction)
    if m is None:
        if ps.find("TurnInDegrees") is not None:
            raise WeAllWalkError(
                f"has TurnInDegrees but Direction {direction!r} is not TurnXtoY",
                file=path,
                item=item,
            )
        return PathSegment(
            seg_id,
            spatial,
            "straight",
            start,
            end,
            direction,
            n_declared,
            tuple(steps),
            tuple(features),
        )
    return PathSegment(
        seg_id,
        spatial,
        "turn",
        start,
        end,
        direction,
        n_declared,
        tuple(steps),
        tuple(features),
        turn_time_s=_float(ps, "TurnTime", path, item),
        turn_deg=_float(ps, "TurnInDegrees", path, item),
        turn_from=m.group(1),
        turn_to=m.group(2),
    )


# ---------------------------------------------------------------------- sensors


def read_sensors(csv_gz_path: str | Path) -> pd.DataFrame:
    """Read one sensor log into a DataFrame with the columns :data:`SENSOR_COLUMNS`.

    Rows repeating the previous row's time (a few logs repeat a sample in place of a
    dropped one) are dropped; ``df.attrs["dropped_repeated_rows"]`` counts them. Raises
    :class:`WeAllWalkError` for a missing file, a wrong column count, non-numeric values
    or times that go backwards.
    """
    path = Path(csv_gz_path)
    if not path.is_file():
        raise WeAllWalkError("file not found", file=path)
    try:
        df = pd.read_csv(path, header=None, compression="infer", dtype=float)
    except ValueError as err:
        raise WeAllWalkError(f"non-numeric value ({err})", file=path) from None
    except (OSError, EOFError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise WeAllWalkError(f"cannot be read as CSV ({err})", file=path) from None
    if df.shape[1] != len(SENSOR_COLUMNS):
        raise WeAllWalkError(
            f"has {df.shape[1]} columns, not {len(SENSOR_COLUMNS)}", file=path, item="row 1"
        )
    if len(df) < 2:
        raise WeAllWalkError("has fewer than two samples", file=path)
    df.columns = list(SENSOR_COLUMNS)
    t = df["t_s"].to_numpy()
    bad = np.nonzero(~np.isfinite(t) | np.r_[False, np.diff(t) < 0])[0]
    if len(bad):
        raise WeAllWalkError(
            "time is not finite and non-decreasing", file=path, item=f"row {int(bad[0]) + 1}"
        )
    repeated = np.r_[False, np.diff(t) == 0]
    if repeated.any():  # a few logs repeat a sample in place of a dropped one
        df = df.loc[~repeated].reset_index(drop=True)
    df.attrs["dropped_repeated_rows"] = int(repeated.sum())
    df.attrs["source"] = str(path)
    return df


def heading_track(
    sensor_df: pd.DataFrame, *, method: str = "gyro"
) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, heading_rad)``: the walker's heading, unwrapped, 0 at the first sample,
    counter-clockwise (left) positive.

    ``method="gyro"`` (default) integrates (trapezoid) the rotation rate projected on the
    upward vertical ``-gravity / |gravity|``; ``method="yaw"`` unwraps the attitude yaw.
    """
    t = sensor_df["t_s"].to_numpy(dtype=float)
    if method == "yaw":
        yaw = np.unwrap(sensor_df["yaw_rad"].to_numpy(dtype=float))
        return t, yaw - yaw[0]
    if method != "gyro":
        raise ValueError(f"method must be 'gyro' or 'yaw', not {method!r}")
    w = sensor_df[["rot_rate_x_rps", "rot_rate_y_rps", "rot_rate_z_rps"]].to_numpy(dtype=float)
    g = sensor_df[["gravity_x_g", "gravity_y_g", "gravity_z_g"]].to_numpy(dtype=float)
    norm = np.linalg.norm(g, axis=1)
    norm[norm < 1e-9] = np.nan
    rate = -np.einsum("ij,ij->i", w, g) / norm
    rate = np.nan_to_num(rate, nan=0.0)
    h = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    return t, h


# ---------------------------------------------------------------------- the folder


def list_walks(root: str | Path) -> list[WalkRef]:
    """Every walk of a WeAllWalk folder (``root/xml``, ``root/sensor``), sorted by group,
    subject and route. Raises :class:`WeAllWalkError` when ``root/xml`` is absent."""
    root = Path(root)
    xml_dir = root / "xml"
    if not xml_dir.is_dir():
        raise WeAllWalkError("has no xml folder", file=root)
    out = []
    for p in xml_dir.iterdir():
        m = _XML_NAME.match(p.name)
        if m is None:
            continue
        route, subject, group = int(m.group(1)), int(m.group(2)), m.group(3)
        sensor = root / "sensor" / f"iPhoneSensors_T{route}_ID{subject}_1L_{group}.csv.gz"
        out.append(WalkRef(route, subject, group, p, sensor if sensor.is_file() else None))
    out.sort(key=lambda w: (w.group, w.subject, w.route))
    return out
