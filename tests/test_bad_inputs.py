"""A catalog of bad inputs driven through the CLI: each exits 2 with one line naming the
file, item or option and the problem; no traceback; nothing written; nothing that was
there before changed (a checksum of the output folder's parent, before and after).

Every case fails fast on tiny inputs; the good-path checks of the output-folder policy
(a folder pingnav made is replaced whole, ``--force``) are at the end.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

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
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Tiny good inputs the bad cases point at (a dataset, a CSV, a scan file)."""
    d = tmp_path_factory.mktemp("inputs")
    (d / "good.csv").write_text("t,person,x,y\n0,a,0,0\n1,a,1,0\n2,a,2,0\n")
    assert main(["data", "import", "csv", str(d / "good.csv"), "--out", str(d / "ds")]) == 0
    (d / "ww" / "xml").mkdir(parents=True)
    (d / "mapdata.json").write_text("[]")
    return d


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
