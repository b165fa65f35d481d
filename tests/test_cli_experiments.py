"""``pingnav experiment NAME``: one command per registered experiment, the older names
as aliases of the same commands."""

from __future__ import annotations

import json
from pathlib import Path

import click
import pytest

from pingnav.cli import cli, main
from pingnav.cli.experiments import ALIASES
from pingnav.experiments.registry import EXPERIMENTS


def _command(*path: str) -> click.Command:
    cmd: click.Command = cli
    for name in path:
        assert isinstance(cmd, click.Group), path
        cmd = cmd.commands[name]
    return cmd


def test_every_registered_experiment_has_an_experiment_command() -> None:
    group = _command("experiment")
    assert isinstance(group, click.Group)
    assert set(group.commands) == set(EXPERIMENTS)


@pytest.mark.parametrize(("name", "path"), sorted(ALIASES.items()))
def test_each_alias_reaches_the_same_command(name: str, path: tuple[str, ...]) -> None:
    assert _command(*path) is _command("experiment", name)


@pytest.mark.parametrize(("name", "path"), sorted(ALIASES.items()))
def test_alias_and_experiment_command_show_the_same_help(
    name: str, path: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*path, "--help"]) == 0
    old = capsys.readouterr().out
    assert main(["experiment", name, "--help"]) == 0
    new = capsys.readouterr().out
    assert old.split("\n", 1)[1] == new.split("\n", 1)[1]  # all but the usage line
    assert f"Usage: pingnav experiment {name}" in new


def test_experiment_cohort_writes_the_summary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("PINGNAV_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "cohort"
    assert main(["experiment", "cohort", "--out", str(out), "--users", "2", "--seed", "3"]) == 0
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["cohort"]["n_users"] == 2 and m["config"]["seed"] == 3 and m["cohort"]["hours"] > 0
    assert json.loads((out / "config.json").read_text(encoding="utf-8"))["n_users"] == 2
    assert str(tmp_path / "cache") in m["cache_folder"]
    assert json.loads(capsys.readouterr().out.splitlines()[0])["n_users"] == 2
