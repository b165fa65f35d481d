"""Every CLI command, with tiny inputs: outputs, exit codes and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pingnav.cli import main


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_help_on_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    from pingnav.cli import cli

    def walk(group: object, path: list[str]) -> list[list[str]]:
        out = [path]
        for name, sub in getattr(group, "commands", {}).items():
            out += walk(sub, [*path, name])
        return out

    commands = walk(cli, [])
    assert (
        ["simulate"] in commands and ["cohort", "generate"] in commands and ["analyze"] in commands
    )
    for cmd in commands:
        code, out, _ = run(capsys, *cmd, "--help")
        assert code == 0 and "Usage:" in out, cmd


def test_route_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(
        capsys, "route", "default", "--from", "B1-lockers", "--to", "F3-office", "--json"
    )
    assert code == 0
    j = json.loads(out)
    assert (
        j["floors"] == [-1, 3] and j["nodes"][0] == "B1-lockers" and j["nodes"][-1] == "F3-office"
    )
    assert all({"kind", "direction", "angle_deg", "at_m"} <= set(t) for t in j["turns"])


def test_route_text_and_named_route(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "route", "--route", "route2")
    assert code == 0 and "F3-office -> F1-info" in out and "slight" in out


def test_building_show_and_convert(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    svg = tmp_path / "b.svg"
    code, _, _ = run(capsys, "building", "show", "--out", str(svg), "--route", "route3")
    assert code == 0 and svg.read_text().lstrip().startswith("<?xml")
    native = tmp_path / "b.geojson"
    code, _, _ = run(capsys, "building", "convert", "default", "--out", str(native))
    assert code == 0
    code, out, _ = run(capsys, "building", "info", str(native), "--json")
    assert code == 0 and json.loads(out)["floors"] == [-1, 1, 3]
    code, out, _ = run(capsys, "route", str(native), "--from", "F1-cafe", "--to", "mail room")
    assert code == 0 and "floors 1 -> -1" in out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["route", "--from", "nowhere", "--to", "F1-info"], "'nowhere' is not a node id"),
        (["route", "--from", "B1-lockers", "--to", "5,5,1"], "inside a wall"),
        (["route", "--route", "route9"], "no route named 'route9'"),
        (["building", "info", "/no/such/map.geojson"], "/no/such/map.geojson: no such file"),
        (["building", "show", "--out", "x.gif"], "x.gif: output must end in .png or .svg"),
    ],
)
def test_user_errors_are_one_line_exit_2(
    args: list[str],
    needle: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _out, err = run(capsys, *args)
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_bad_json_map_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.geojson"
    bad.write_text("{nope")
    code, _, err = run(capsys, "route", str(bad), "--from", "a", "--to", "b")
    assert code == 2 and f"{bad}: invalid JSON at line 1" in err


def test_usage_error_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "route", "--from", "a")
    assert code == 2 and "give both --from and --to" in err


def test_sensing_fit_ble(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mapdata = (
        shared_data / "maps" / "hulop-sample" / "FilesForMapService" / "location" / "mapdata.json"
    )
    code, out, _ = run(capsys, "sensing", "fit-ble", str(mapdata), "--out", str(tmp_path))
    assert code == 0
    fit = json.loads((tmp_path / "metrics.json").read_text())
    assert json.loads(out) == fit
    assert -95 < fit["tx_power_dbm"] < -50 and 0.8 < fit["exponent"] < 4


def test_sensing_fit_ble_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "mapdata.json"
    bad.write_text("[]")
    code, _, err = run(capsys, "sensing", "fit-ble", str(bad))
    assert code == 2 and str(bad) in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_walkers_calibrate(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(
        capsys,
        "walkers",
        "calibrate",
        "--weallwalk",
        str(shared_data / "weallwalk"),
        "--n",
        "3",
        "--out",
        str(tmp_path),
    )
    assert code == 0 and "cadence_steps_per_s" in out
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert {"real", "simulated"} <= set(m)
    assert (tmp_path / "calibration.png").stat().st_size > 10_000


def test_analyze_on_a_small_cohort(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pingnav.data.schema import save_dataset
    from pingnav.engine.cohort import CohortConfig, generate_cohort

    ds, _ = generate_cohort(CohortConfig(n_users=3, guide_dog_users=0, routes=("route1", "route2")))
    save_dataset(ds, tmp_path / "ds")
    code, out, _ = run(capsys, "analyze", str(tmp_path / "ds"), "--out", str(tmp_path / "an"))
    assert code == 0 and "3 users" in out
    m = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert m["n_users"] == 3 and "reaction_s/all_turns" in m["tests"]
    code, _, err = run(capsys, "analyze", str(tmp_path / "nope"), "--out", str(tmp_path / "an2"))
    assert code == 2 and "no such dataset folder" in err


def test_reproduce_refuses_bad_output_and_unknown_stages(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "f.txt"
    f.write_text("x")
    code, _, err = run(capsys, "reproduce", "--quick", "--out", str(f))
    assert code == 2 and "is a file" in err and "Traceback" not in err
    code, _, err = run(
        capsys, "reproduce", "--quick", "--out", str(tmp_path / "r"), "--stages", "nope"
    )
    assert code == 2 and "unknown stage(s) nope" in err and "Traceback" not in err


def test_cohort_generate_explores_when_asked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "explored"
    code, _, err = run(capsys, "cohort", "generate", "--users", "1", "--explore", "--out", str(out))
    assert code == 0, err
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["explore"] is not None and cfg["explore"]["p_early"] > 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["provenance"]["policy"] == "exploring"
