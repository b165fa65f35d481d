"""A catalog of bad inputs driven through the CLI: each exits 2 with one line naming the
file, item or option and the problem; no traceback; nothing written; nothing that was
there before changed (a checksum of the output folder's parent, before and after).

Every case fails fast on tiny inputs; the good-path checks of the output-folder policy
(a folder pingnav made is replaced whole, ``--force``) are at the end.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from pingnav.cli import main
from pingnav.fsio import MARKER

LONG = "n" * 300  # longer than any file name the file system takes

# (command, the arguments before --out) of every command that writes a folder
FOLDER_COMMANDS: dict[str, list[str]] = {
    "demo": ["demo"],
    "reproduce": ["reproduce", "--quick"],
    "simulate": ["simulate"],
    "cohort": ["cohort", "generate"],
    "analyze": ["analyze", "{in}/ds"],
    "benchmark": ["benchmark", "prediction", "{in}/ds"],
    "adaptation": ["experiment", "adaptation", "{in}/ds"],
    "navigation": ["experiment", "navigation"],
    "sweep-pred": ["sweep", "prediction", "{in}/ds", "--grid", "hidden=10"],
    "sweep-nav": ["sweep", "navigation", "--grid", "horizon_steps=10"],
    "calibrate": ["walkers", "calibrate", "--weallwalk", "{in}/ww"],
    "fit-ble": ["sensing", "fit-ble", "{in}/mapdata.json"],
    "import": ["data", "import", "csv", "{in}/good.csv"],
}
FILE_COMMANDS: dict[str, list[str]] = {
    "show": ["building", "show"],
    "convert": ["building", "convert", "default"],
    "export": ["data", "export", "pingmat", "{in}/ds"],
}
# bad --out FOLDER values and what the message says
BAD_FOLDERS = [
    ("mine", "pingnav did not make and is not empty"),
    ("afile.txt", "is a file"),
    ("afile.txt/sub", "afile.txt: is a file, not a folder"),
    (".", "is the working folder"),
    (LONG, "File name too long"),
    (f"new/{LONG}/x", "File name too long"),
]
BAD_FILES = [
    ("mine", "is a directory"),
    ("afile.txt/x.{ext}", "afile.txt: is a file, not a folder"),
    (f"{LONG}.{{ext}}", "File name too long"),
]
FILE_EXT = {"show": "png", "convert": "geojson", "export": "mat"}

# numeric options: (command key, option, value, needle)
BAD_NUMBERS = [
    *[
        (cmd, "--seed", v, "'--seed'")
        for cmd in ("demo", "reproduce", "simulate", "cohort", "benchmark", "adaptation")
        for v in ("-1", "abc", "1e3")
    ],
    *[(cmd, "--seed", "-1", "'--seed'") for cmd in ("navigation", "sweep-pred", "sweep-nav")],
    ("calibrate", "--seed", "-5", "'--seed'"),
    *[
        (cmd, "--workers", v, "'--workers'")
        for cmd in ("reproduce", "benchmark", "adaptation", "navigation", "sweep-pred")
        for v in ("0", "-2", "1.5")
    ],
    ("sweep-nav", "--workers", "0", "'--workers'"),
    *[
        ("simulate", "--max-time", v, "'--max-time'")
        for v in ("nan", "inf", "-inf", "1e12", "0", "-3", "ten")
    ],
    *[("cohort", "--users", v, "'--users'") for v in ("0", "-1", "100000000000000000000")],
    *[("cohort", "--repeats", v, "'--repeats'") for v in ("0", "-1", "1000")],
    *[("analyze", "--window", v, "'--window'") for v in ("nan", "0", "-1", "inf")],
    *[("analyze", "--alpha", v, "'--alpha'") for v in ("0", "1", "nan", "2")],
    *[("benchmark", "--updates", v, "'--updates'") for v in ("0", "-1")],
    *[
        ("navigation", opt, v, f"'{opt}'")
        for opt in ("--trials", "--updates", "--candidates", "--horizon")
        for v in ("0", "-1")
    ],
    *[
        ("navigation", "--member-tolerance", v, "'--member-tolerance'")
        for v in ("-1", "nan", "inf", "1e9", "x")
    ],
    *[("navigation", "--population", v, "'--population'") for v in ("", "Study", "all")],
    ("sweep-pred", "--updates", "0", "'--updates'"),
    ("sweep-pred", "--folds", "-1", "'--folds'"),
    ("sweep-nav", "--trials", "-1", "'--trials'"),
    ("sweep-nav", "--model-updates", "0", "'--model-updates'"),
    ("sweep-nav", "--cohort-users", "0", "'--cohort-users'"),
    *[("calibrate", "--n", v, "'--n'") for v in ("1", "0", "-1")],
]


def _cases() -> list[tuple[str, list[str], str]]:
    cases = []
    for key, head in FOLDER_COMMANDS.items():
        for out, needle in BAD_FOLDERS:
            cases.append((f"{key}--out={out[:12]}", [*head, "--out", out], needle))
    for key, head in FILE_COMMANDS.items():
        for out, needle in BAD_FILES:
            out = out.format(ext=FILE_EXT[key])
            cases.append((f"{key}--out={out[:12]}", [*head, "--out", out], needle))
    for key, opt, value, needle in BAD_NUMBERS:
        args = [*FOLDER_COMMANDS[key], opt, value, "--out", "new"]
        cases.append((f"{key}{opt}={value}", args, needle))
    cases += OTHER_CASES
    return cases


def IMPORT(kind: str, src: str, *rest: str) -> list[str]:
    return ["data", "import", kind, src, *rest, "--out", "new"]


# other bad inputs: (id, arguments, needle)
OTHER_CASES: list[tuple[str, list[str], str]] = [
    ("floor-abc", ["building", "show", "--floor", "x", "--out", "a.png"], "'--floor'"),
    ("show-gif", ["building", "show", "--out", "x.gif"], "x.gif: output must end in .png or .svg"),
    (
        "delimiter-empty",
        ["data", "import", "csv", "{in}/good.csv", "--delimiter", "", "--out", "new"],
        "'--delimiter'",
    ),
    (
        "delimiter-long",
        ["data", "import", "csv", "{in}/good.csv", "--delimiter", ";;", "--out", "new"],
        "'--delimiter'",
    ),
    # importers: check what they read against what it claims; an empty import is refused
    ("csv-header-only", IMPORT("csv", "{in}/header.csv"), "header.csv: has a header but no data"),
    ("csv-folder", IMPORT("csv", "{in}/ww"), "ww: is a folder, not a CSV file"),
    ("csv-missing", IMPORT("csv", "{in}/nope.csv"), "nope.csv: no such file"),
    (
        "csv-nan",
        IMPORT("csv", "{in}/nan.csv"),
        "nan.csv: line 3: column 'x' value nan is not a finite",
    ),
    ("csv-columns", IMPORT("csv", "{in}/good.csv", "--columns", "t,x"), "--columns must name"),
    ("mat-missing", IMPORT("pingmat", "{in}/none.mat"), "none.mat: no such file"),
    ("mat-folder", IMPORT("pingmat", "{in}/ww"), "ww: is a folder, not a data.mat"),
    ("mat-garbage", IMPORT("pingmat", "{in}/good.csv"), "cannot read as a MATLAB file"),
    ("mat-backwards", IMPORT("pingmat", "{in}/back.mat"), "logtime does not increase at sample"),
    ("mat-gt-backwards", IMPORT("pingmat", "{in}/gtback.mat"), "gttime does not increase"),
    ("mat-nan-pos", IMPORT("pingmat", "{in}/nanpos.mat"), "logposition is not finite at sample"),
    ("mat-nan-gt", IMPORT("pingmat", "{in}/nangt.mat"), "gtpos is not finite at sample 2"),
    ("mat-no-traj", IMPORT("pingmat", "{in}/notraj.mat"), "has no 'trajdata'"),
    ("mat-lengths", IMPORT("pingmat", "{in}/lengths.mat"), "fields differ in length"),
    ("ethucy-file", IMPORT("ethucy", "{in}/good.csv"), "good.csv: is a file; ethucy takes"),
    ("ethucy-empty", IMPORT("ethucy", "{in}/ww"), "holds no ETH/UCY .txt files"),
    ("ww-no-xml", IMPORT("weallwalk", "{in}"), "has no xml folder"),
    ("ww-no-sensor", IMPORT("weallwalk", "{in}/ww"), "holds no sensor logs"),
    ("ww-group", IMPORT("weallwalk", "{in}/ww", "--groups", "XX"), "unknown group 'XX'"),
    (
        "ww-subjects",
        IMPORT("weallwalk", "{in}/ww", "--subjects", "a"),
        "--subjects: comma-separated integers",
    ),
    ("ww-subject-none", IMPORT("weallwalk", "{in}/ww", "--subjects", "99"), "holds no walks"),
    ("kind", IMPORT("xls", "{in}/good.csv"), "'xls' is not one of"),
    # datasets whose manifest claims what the files do not hold
    *[
        (f"{cmd[0]}-{bad}", [*cmd, f"{{in}}/{bad}", *tail], needle)
        for cmd, tail in (
            (["analyze"], ["--out", "new"]),
            (["data", "export", "pingmat"], ["--out", "x.mat"]),
            (["benchmark", "prediction"], ["--out", "new"]),
            (["experiment", "adaptation"], ["--out", "new"]),
        )
        for bad, needle in (
            ("ds_claims", "claims 99999 samples; samples.parquet holds 3"),
            ("ds_period", "sample_period_s -0.5 is not a positive number"),
            ("ds_json", "manifest.json: invalid JSON at line 1"),
            ("ds_nosamples", "samples.parquet: missing"),
            ("ds_users", "users must be a list"),
            ("nope", "no such dataset folder"),
        )
    ],
    # routes on maps whose parts do not connect
    (
        "route-rooms",
        ["route", "{in}/rooms.yaml", "--from", "5,5", "--to", "30,5"],
        "'30,5' lies in part 1 of floor 1's free space (x 21.0-39.0 m",
    ),
    (
        "route-rooms-from",
        ["route", "{in}/rooms.yaml", "--from", "30,5", "--to", "5,5"],
        "which does not connect to the corridor graph's part 2 (x 1.0-19.0 m",
    ),
    (
        "show-rooms",
        ["building", "show", "{in}/rooms.yaml", "--from", "5,5", "--to", "30,5", "--out", "r.png"],
        "does not connect",
    ),
    ("route-nan", ["route", "--from", "nan,1,1", "--to", "F1-info"], "is not finite"),
    ("route-floor", ["route", "--from", "1,1,7", "--to", "F1-info"], "floor 7, which the map"),
    ("route-one-end", ["route", "--from", "F1-info"], "give both --from and --to"),
    ("route-both", ["route", "--route", "route1", "--from", "a"], "either --route or --from"),
    ("show-floor", ["building", "show", "--floor", "9", "--out", "a.png"], "floor 9 is not in"),
    ("info-missing", ["building", "info", "{in}/nope.geojson"], "nope.geojson"),
    ("info-bad-json", ["building", "info", "{in}/bad.geojson"], "bad.geojson: invalid JSON"),
    ("convert-missing", ["building", "convert", "{in}/nope.yaml", "--out", "a.geojson"], "nope"),
    ("fit-ble-bad", ["sensing", "fit-ble", "{in}/mapdata.json", "--out", "new"], "mapdata.json"),
    ("calibrate-no-xml", ["walkers", "calibrate", "--weallwalk", "{in}", "--out", "new"], "xml"),
    ("stages", ["reproduce", "--quick", "--stages", "nope", "--out", "new"], "unknown stage"),
    (
        "protocol",
        ["benchmark", "prediction", "{in}/ds", "--protocol", "standard", "--out", "new"],
        "the standard protocol is for 'ethucy'",
    ),
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tiny good inputs the bad cases point at (a dataset, a CSV, a scan file)."""
    d = tmp_path_factory.mktemp("inputs")
    (d / "good.csv").write_text("t,person,x,y\n0,a,0,0\n1,a,1,0\n2,a,2,0\n")
    assert main(["data", "import", "csv", str(d / "good.csv"), "--out", str(d / "ds")]) == 0
    (d / "header.csv").write_text("t,person,x,y\n")
    (d / "nan.csv").write_text("t,person,x,y\n0,a,0,0\n1,a,nan,0\n")
    (d / "bad.geojson").write_text("{nope")
    (d / "ww" / "xml").mkdir(parents=True)
    (d / "ww" / "xml" / "T1_ID2_WC.xml").write_text("<x/>")
    (d / "mapdata.json").write_text("[]")
    _mat(d / "good.mat")
    _mat(d / "back.mat", logtime=np.array([0.0, 0.5, 0.4, 1.5, 2.0]))
    _mat(d / "gtback.mat", gttime=np.array([0.0, 2.0, 1.0]))
    _mat(d / "nanpos.mat", logposition=np.array([[0, 0], [1, 0], [np.nan, 0], [3, 0], [4, 0.0]]))
    _mat(d / "nangt.mat", gtpos=np.array([[0, 0], [np.nan, 0], [2, 0.0]]))
    _mat(d / "lengths.mat", logorientation=np.zeros(3))
    scipy.io.savemat(d / "notraj.mat", {"other": np.zeros(2)})
    for name, edit in (
        ("ds_claims", lambda m: m["walks"][0].update(n_samples=99999)),
        ("ds_period", lambda m: m.update(sample_period_s=-0.5)),
        ("ds_users", lambda m: m.update(users={"a": 1})),
    ):
        shutil.copytree(d / "ds", d / name)
        m = json.loads((d / name / "manifest.json").read_text())
        edit(m)
        (d / name / "manifest.json").write_text(json.dumps(m))
    shutil.copytree(d / "ds", d / "ds_json")
    (d / "ds_json" / "manifest.json").write_text("{")
    shutil.copytree(d / "ds", d / "ds_nosamples")
    (d / "ds_nosamples" / "samples.parquet").unlink()
    _two_rooms(d)
    return d


def _mat(path: Path, **fields: np.ndarray) -> None:
    """A one-participant data.mat in the paper's layout: 3 s of ground truth, 5 log
    samples at 0.5 s; ``fields`` replace some."""
    rec = {
        "participant": "P1",
        "gtpos": np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
        "estpos": np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
        "gttime": np.array([0.0, 1.0, 2.0]),
        "gtroute": np.ones(3),
        "gtfloor": np.ones(3),
        "logtime": np.arange(5) * 0.5,
        "logposition": np.stack([np.arange(5) * 0.5, np.zeros(5)], axis=1),
        "logorientation": np.zeros(5),
        **fields,
    }
    scipy.io.savemat(path, {"trajdata": rec})


def _two_rooms(d: Path) -> None:
    """A 40 x 10 m occupancy grid with two free rooms that do not connect."""
    img = np.zeros((100, 400), np.uint8)
    img[10:90, 10:190] = 254
    img[10:90, 210:390] = 254
    (d / "rooms.pgm").write_bytes(b"P5\n400 100\n255\n" + img.tobytes())
    (d / "rooms.yaml").write_text(
        "image: rooms.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )


def _checksum(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        h.update(str(p.relative_to(folder)).encode())
        if p.is_file():
            h.update(p.read_bytes())
        st = p.lstat()
        h.update(f"{st.st_mode}".encode())
    return h.hexdigest()


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The working folder: a user's own folder, a folder pingnav made, a file."""
    w = tmp_path / "work"
    (w / "mine" / "keep").mkdir(parents=True)
    (w / "mine" / "notes.txt").write_text("mine")
    (w / "made").mkdir()
    (w / "made" / MARKER).write_text("")
    (w / "made" / "old.txt").write_text("old")
    (w / "afile.txt").write_text("a file")
    monkeypatch.chdir(w)
    return w


@pytest.mark.parametrize(
    ("args", "needle"), [c[1:] for c in _cases()], ids=[c[0] for c in _cases()]
)
def test_bad_input_is_one_line_exit_2_and_changes_nothing(
    args: list[str],
    needle: str,
    inputs: Path,
    work: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = [a.replace("{in}", str(inputs)) for a in args]
    before = _checksum(work)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert needle in err, err
    assert _checksum(work) == before


def test_catalog_size() -> None:
    assert len(_cases()) >= 150


# ---------------------------------------------------------------------------- good paths
def test_output_folder_policy(inputs: Path, work: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = str(inputs / "good.csv")
    # a folder pingnav made is replaced whole: its stale files go
    assert main(["data", "import", "csv", csv, "--out", "made"]) == 0
    assert not (work / "made" / "old.txt").exists() and (work / "made" / MARKER).is_file()
    assert (work / "made" / "manifest.json").is_file()
    # a new folder under new parents; an empty folder of the user's is fine too
    assert main(["data", "import", "csv", csv, "--out", "a/b/c"]) == 0
    (work / "empty").mkdir()
    assert main(["data", "import", "csv", csv, "--out", "empty"]) == 0
    # --force replaces a user's non-empty folder
    assert main(["data", "import", "csv", csv, "--out", "mine", "--force"]) == 0
    assert not (work / "mine" / "notes.txt").exists()
    out = capsys.readouterr().out
    assert "wrote mine:" in out and ".tmp" not in out
    # no temporary siblings are left behind
    assert not [p for p in work.rglob(".*") if p.name != MARKER]


def test_failed_run_leaves_nothing(
    inputs: Path, work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run that fails after its folder checks (here: a bad scan file) leaves no folder,
    and the parent folders made for it are gone too."""
    before = _checksum(work)
    assert main(["sensing", "fit-ble", str(inputs / "mapdata.json"), "--out", "p/q/r"]) == 2
    assert _checksum(work) == before
    assert not (work / "p").exists()
    assert "mapdata.json" in capsys.readouterr().err


def test_os_error_is_one_line() -> None:
    from pingnav.errors import os_error_message

    err = OSError(13, "Permission denied", "/x/y")
    assert os_error_message(err) == "/x/y: Permission denied"
    assert os_error_message(OSError(18, "Invalid cross-device link", "a", None, "b")) == (
        "a -> b: Invalid cross-device link"
    )


# ---------------------------------------------------------------------------- Ctrl-C
@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.parametrize(
    ("args", "offsets_s"),
    [
        (["simulate", "--route", "route2"], (1.0, 2.5, 4.0)),
        (["cohort", "generate", "--users", "20"], (3.0, 5.0)),
    ],
    ids=["simulate", "cohort"],
)
def test_ctrl_c_exits_130_and_leaves_nothing(
    args: list[str], offsets_s: tuple[float, ...], tmp_path: Path
) -> None:
    """SIGINT at a few offsets: exit 130, "interrupted", no traceback, no output folder
    and no temporary sibling left; a rerun completes.

    Also allowed, since they are what Ctrl-C may legitimately do at a boundary: a run that
    had finished (or finishes, the signal landing after its output was renamed into place)
    leaves its whole output; a signal landing as the interpreter starts or exits ends it
    by SIGINT (returncode -2, which a shell reports as 130). Never a temporary sibling, a
    partial folder or a traceback."""
    import shutil
    import signal
    import subprocess
    import sys
    import time

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    cmd = [sys.executable, "-m", "pingnav", *args, "--out", "out"]
    interrupted = 0
    for offset in offsets_s:
        proc = subprocess.Popen(
            cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            # Ctrl-C as in a terminal, even where this run was started with SIGINT ignored
            # (a background job of a non-interactive shell): the child inherits that
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )  # fmt: skip
        time.sleep(offset)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert "Traceback" not in err, err
        left = sorted(p.name for p in tmp_path.iterdir())
        assert left in ([], ["out"]), (offset, left)  # no temporary sibling
        if left:  # whole, then removed for the next offset
            assert (tmp_path / "out" / MARKER).is_file(), offset
            shutil.rmtree(tmp_path / "out")
        if proc.returncode == 0:
            assert left == ["out"], offset
            continue
        assert proc.returncode in (130, -signal.SIGINT), err
        # (silent only when the signal ended the interpreter before pingnav started)
        assert "interrupted" in err or (proc.returncode == -signal.SIGINT and not err), err
        interrupted += not left
    assert interrupted >= 1  # at least one offset stopped the run with nothing written
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True)
    assert done.returncode == 0 and (tmp_path / "out" / MARKER).is_file()
