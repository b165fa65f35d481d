"""The WeAllWalk reader, on the real files of ../shared/data/weallwalk and on broken ones."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from pingnav.data.weallwalk import (
    SENSOR_COLUMNS,
    WeAllWalkError,
    heading_track,
    list_walks,
    read_annotation,
    read_sensors,
)
from pingnav.errors import PingnavError

CANE_SUBJECTS = {1, 2, 3, 5, 6, 7, 8, 9, 10}
SIGHTED_SUBJECTS = {11, 12, 13, 14, 15}


@pytest.fixture(scope="module")
def root(shared_data: Path) -> Path:
    d = shared_data / "weallwalk"
    if not (d / "xml").is_dir():
        pytest.skip(f"{d}/xml is absent from the shared data")
    return d


def _turn_change_deg(t: np.ndarray, h: np.ndarray, a: float, b: float) -> float:
    i, j = np.searchsorted(t, [a, b])
    return float(np.degrees(h[min(j, len(h) - 1)] - h[i]))


# ---------------------------------------------------------------------- real files


@pytest.mark.shared_data
def test_list_walks_finds_every_walk(root: Path) -> None:
    walks = list_walks(root)
    assert len(walks) == 76
    assert {w.subject for w in walks if w.group == "WC"} == CANE_SUBJECTS
    assert {w.subject for w in walks if w.group == "NA"} == SIGHTED_SUBJECTS
    assert sum(w.group == "WC" for w in walks) == 46
    assert all(w.sensor_path is not None and w.sensor_path.is_file() for w in walks)
    assert walks[0].name == "T1_ID11_NA"  # sorted by group, subject, route


@pytest.mark.shared_data
def test_every_real_annotation_reads(root: Path) -> None:
    mismatched = []
    for ref in list_walks(root):
        ann = read_annotation(ref.xml_path)
        assert (ann.route, ann.subject, ann.group) == (ref.route, ref.subject, ref.group)
        assert ann.segments and ann.n_steps > 0
        assert ann.duration_s > 0
        starts = [s.start_s for s in ann.segments]
        assert starts == sorted(starts)
        steps = ann.step_times()
        assert np.all(np.diff(steps) >= 0)
        for seg in ann.segments:
            assert seg.end_s >= seg.start_s
            assert all(st.foot in ("L", "R") for st in seg.steps)
            if seg.is_turn:
                assert seg.turn_deg in (-180.0, -90.0, -45.0, 45.0, 90.0, 180.0)
                assert seg.turn_time_s is not None and seg.turn_from and seg.turn_to
                assert seg.direction == f"Turn{seg.turn_from}to{seg.turn_to}"
            else:
                assert seg.turn_deg is None and not seg.direction.startswith("Turn")
            if seg.n_steps_declared != len(seg.steps):
                mismatched.append(ref.name)
        # walkers of both groups take 1.2 to 2.2 steps per second
        gaps = np.diff(steps)
        cadence = 1.0 / np.median(gaps)
        assert 1.2 < cadence < 2.3, ref.name
    # NSteps disagrees with the listed steps in three files, as the module says
    assert sorted(mismatched) == ["T1_ID6_WC", "T1_ID8_WC", "T5_ID8_WC"]


@pytest.mark.shared_data
def test_annotation_contents_of_t1_id2(root: Path) -> None:
    ann = read_annotation(root / "xml" / "T1_ID2_WC.xml")
    first = ann.segments[0]
    assert first.kind == "straight" and first.direction == "E"
    assert first.start_s == pytest.approx(3.1648) and first.end_s == pytest.approx(11.7314)
    assert len(first.steps) == first.n_steps_declared == 12
    assert first.steps[0].foot == "R" and first.steps[0].t_s == pytest.approx(4.0652)
    turn = ann.turns[0]
    assert (turn.turn_from, turn.turn_to, turn.turn_deg) == ("E", "S", -90.0)
    assert turn.turn_time_s == pytest.approx(13.24)
    stop = ann.segments[2].features[0]
    assert "stopped" in stop.description
    assert stop.start_s == pytest.approx(32.131424)
    assert ann.subject_notes and "recently blind" in ann.subject_notes[0]
    assert any("ball tip" in n for n in ann.other_notes)


@pytest.mark.shared_data
def test_sensor_columns(root: Path) -> None:
    df = read_sensors(root / "sensor" / "iPhoneSensors_T1_ID2_1L_WC.csv.gz")
    assert list(df.columns) == list(SENSOR_COLUMNS) and len(SENSOR_COLUMNS) == 41
    assert np.median(np.diff(df["t_s"])) == pytest.approx(0.04)  # 25 Hz
    g = np.linalg.norm(df[["gravity_x_g", "gravity_y_g", "gravity_z_g"]], axis=1)
    assert np.allclose(g, 1.0, atol=0.01)  # gravity in g
    q = np.linalg.norm(df[["quat_x", "quat_y", "quat_z", "quat_w"]], axis=1)
    assert np.allclose(q, 1.0, atol=1e-3)  # a unit quaternion
    assert df.attrs["dropped_repeated_rows"] == 0
    # a log that repeats samples in place of dropped ones
    df4 = read_sensors(root / "sensor" / "iPhoneSensors_T4_ID2_1L_WC.csv.gz")
    assert df4.attrs["dropped_repeated_rows"] == 3
    assert np.all(np.diff(df4["t_s"]) > 0)


@pytest.mark.shared_data
@pytest.mark.parametrize("method", ["gyro", "yaw"])
def test_first_turn_of_t1_id2_is_minus_90_deg(root: Path, method: str) -> None:
    ann = read_annotation(root / "xml" / "T1_ID2_WC.xml")
    turn = ann.turns[0]
    assert turn.turn_deg == -90.0
    t, h = heading_track(
        read_sensors(root / "sensor" / "iPhoneSensors_T1_ID2_1L_WC.csv.gz"), method=method
    )
    assert h[0] == 0.0
    assert _turn_change_deg(t, h, turn.start_s, turn.end_s) == pytest.approx(-90.0, abs=15.0)
    # and the straight segment before it keeps its heading
    first = ann.segments[0]
    assert abs(_turn_change_deg(t, h, first.start_s, first.end_s)) < 15.0


@pytest.mark.slow
@pytest.mark.shared_data
def test_gyro_heading_follows_the_annotated_turns(root: Path) -> None:
    """The module's claim: the gyro heading lands within 30 deg of the annotated angle in
    most turns (96 %), the attitude yaw much less often."""
    within = {"gyro": [], "yaw": []}
    for ref in list_walks(root):
        assert ref.sensor_path is not None
        ann = read_annotation(ref.xml_path)
        df = read_sensors(ref.sensor_path)
        for method in within:
            t, h = heading_track(df, method=method)
            for seg in ann.turns:
                change = _turn_change_deg(t, h, seg.start_s, seg.end_s)
                within[method].append(abs(change - float(seg.turn_deg or 0.0)) < 30.0)
    assert len(within["gyro"]) == 303
    assert np.mean(within["gyro"]) > 0.93
    assert np.mean(within["gyro"]) > np.mean(within["yaw"]) + 0.2


@pytest.mark.shared_data
def test_heading_track_rejects_an_unknown_method(root: Path) -> None:
    df = read_sensors(root / "sensor" / "iPhoneSensors_T1_ID2_1L_WC.csv.gz")
    with pytest.raises(ValueError, match="gyro"):
        heading_track(df, method="compass")


# ---------------------------------------------------------------------- broken files

_GOOD_XML = """<?xml version="1.0" encoding="UTF-8"?>
<root>
<PathID>1</PathID><SubjectID>2</SubjectID><MobilityTool>WC</MobilityTool>
<Segments>
<PathSegment>
  <PathSegmentID>1</PathSegmentID><SpatialSegmentID>1</SpatialSegmentID>
  <StartTime>1.0</StartTime><EndTime>3.0</EndTime><NSteps>2</NSteps><Direction>E</Direction>
  <Steps>
    <Step><WhichFoot>R</WhichFoot><Time>1.5</Time></Step>
    <Step><WhichFoot>L</WhichFoot><Time>2.1</Time></Step>
  </Steps>
</PathSegment>
<PathSegment>
  <PathSegmentID>2</PathSegmentID><SpatialSegmentID>1-2</SpatialSegmentID>
  <StartTime>3.0</StartTime><EndTime>6.0</EndTime><NSteps>1</NSteps>
  <Direction>TurnEtoN</Direction><TurnTime>4.0</TurnTime><TurnInDegrees>90</TurnInDegrees>
  <Steps><Step><WhichFoot>R</WhichFoot><Time>3.5</Time></Step></Steps>
</PathSegment>
</Segments>
</root>
"""


def _write(tmp_path: Path, text: str, name: str = "T1_ID2_WC.xml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_a_small_good_file_reads(tmp_path: Path) -> None:
    ann = read_annotation(_write(tmp_path, _GOOD_XML))
    assert [s.kind for s in ann.segments] == ["straight", "turn"]
    assert ann.turns[0].turn_deg == 90.0 and ann.turns[0].turn_to == "N"
    assert ann.step_times().tolist() == [1.5, 2.1, 3.5]
    assert ann.duration_s == pytest.approx(5.0)


@pytest.mark.parametrize(
    ("old", "new", "item", "problem"),
    [
        ("<StartTime>1.0</StartTime>", "", "PathSegment 1", "has no StartTime"),
        ("<StartTime>1.0</StartTime>", "<StartTime>soon</StartTime>", "PathSegment 1", "number"),
        ("<Time>2.1</Time>", "<Time>nan</Time>", "PathSegment 1, step 2", "finite"),
        ("<WhichFoot>L</WhichFoot>", "<WhichFoot>X</WhichFoot>", "step 2", "WhichFoot"),
        ("<EndTime>3.0</EndTime>", "<EndTime>0.5</EndTime>", "PathSegment 1", "before"),
        ("<TurnInDegrees>90</TurnInDegrees>", "", "PathSegment 2", "TurnInDegrees"),
        ("<Direction>TurnEtoN</Direction>", "<Direction>N</Direction>", "PathSegment 2", "Turn"),
        ("<MobilityTool>WC</MobilityTool>", "<MobilityTool>dog</MobilityTool>", "root", "WC"),
        ("<PathID>1</PathID>", "", "root", "PathID"),
    ],
)
def test_malformed_annotations_name_file_and_item(
    tmp_path: Path, old: str, new: str, item: str, problem: str
) -> None:
    assert old in _GOOD_XML
    path = _write(tmp_path, _GOOD_XML.replace(old, new))
    with pytest.raises(WeAllWalkError) as err:
        read_annotation(path)
    msg = str(err.value)
    assert str(path) in msg and item in msg and problem in msg
    assert isinstance(err.value, PingnavError)


def test_not_xml_at_all(tmp_path: Path) -> None:
    path = _write(tmp_path, "<root><PathID>1</root>")
    with pytest.raises(WeAllWalkError, match=r"line 1.*|not well-formed") as err:
        read_annotation(path)
    assert str(path) in str(err.value) and "line 1" in str(err.value)
    with pytest.raises(WeAllWalkError, match="not found"):
        read_annotation(tmp_path / "absent.xml")


def _write_csv(tmp_path: Path, rows: list[list[float | str]], name: str = "s.csv.gz") -> Path:
    p = tmp_path / name
    with gzip.open(p, "wt") as f:
        for r in rows:
            f.write(",".join(str(v) for v in r) + "\n")
    return p


def _row(t: float) -> list[float | str]:
    return [t, *([0.0] * 22), 0.0, 0.0, -1.0, *([0.0] * 15)]


def test_malformed_sensor_logs(tmp_path: Path) -> None:
    good = _write_csv(tmp_path, [_row(0.0), _row(0.04), _row(0.08)])
    df = read_sensors(good)
    assert df.shape == (3, 41)
    t, h = heading_track(df)
    assert t.tolist() == [0.0, 0.04, 0.08] and np.all(h == 0.0)
    cases = {
        "columns": ([_row(0.0)[:40], _row(0.04)[:40]], "40 columns"),
        "text": ([_row(0.0), [*_row(0.04)[:5], "x", *_row(0.04)[6:]]], "non-numeric"),
        "backwards": ([_row(0.0), _row(0.04), _row(0.02)], "row 3"),
        "short": ([_row(0.0)], "fewer than two"),
    }
    for name, (rows, problem) in cases.items():
        path = _write_csv(tmp_path, rows, f"{name}.csv.gz")
        with pytest.raises(WeAllWalkError, match=problem) as err:
            read_sensors(path)
        assert str(path) in str(err.value)
    bad_gz = tmp_path / "bad.csv.gz"
    bad_gz.write_bytes(b"not gzip at all")
    with pytest.raises(WeAllWalkError, match=r"bad\.csv\.gz"):
        read_sensors(bad_gz)
    with pytest.raises(WeAllWalkError, match="not found"):
        read_sensors(tmp_path / "absent.csv.gz")


def test_list_walks_of_a_folder_without_xml(tmp_path: Path) -> None:
    with pytest.raises(WeAllWalkError, match="no xml folder"):
        list_walks(tmp_path)
    (tmp_path / "xml").mkdir()
    _write(tmp_path / "xml", _GOOD_XML)
    _write(tmp_path / "xml", _GOOD_XML, "notes.xml")  # not a walk: skipped
    [ref] = list_walks(tmp_path)
    assert (ref.route, ref.subject, ref.group, ref.sensor_path) == (1, 2, "WC", None)


# ---------------------------------------------------------------------- calibration smoke


@pytest.mark.slow
@pytest.mark.shared_data
def test_calibration_writes_its_outputs(root: Path, tmp_path: Path) -> None:
    from pingnav.experiments.calibration import STATISTICS, run_calibration

    out = tmp_path / "cal"
    m = run_calibration(root, out, seed=3, n_sim_walkers=2)
    for name in ("metrics.json", "calibration.md", "calibration.png", "config.json"):
        assert (out / name).is_file(), name
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["seed"] == 3 and on_disk == json.loads(json.dumps(m))
    for stat in STATISTICS:
        assert on_disk["real"][stat]["n"] == 9
        assert on_disk["simulated"][stat]["n"] == 2
    real = on_disk["real"]
    assert real["cadence_steps_per_s"]["mean"] == pytest.approx(1.70, abs=0.05)
    assert real["speed_mps"]["mean"] == pytest.approx(
        0.6 * real["cadence_steps_per_s"]["mean"], rel=1e-9
    )
    assert on_disk["assumptions"]["step_length_m"] == 0.6
    assert json.loads((out / "config.json").read_text())["n_sim_walkers"] == 2
    assert "| cadence_steps_per_s |" in (out / "calibration.md").read_text()
