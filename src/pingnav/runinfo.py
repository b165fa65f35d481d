"""Run metadata: what code, on what machine, with which seeds and config produced a result.

:func:`run_info` returns a JSON-ready dict; :func:`write_run_info` saves it as
``run.json`` beside a run's other outputs. The keys:

``pingnav_version``
    ``pingnav.__version__``.
``git_commit``
    ``git rev-parse HEAD`` of the checkout the imported package lives in, or None when it
    is not a git checkout (an installed copy, no ``git`` program, a 5 s timeout).
``git_dirty``
    True when tracked files of that checkout have uncommitted changes (``git status
    --porcelain --untracked-files=no``); None when ``git_commit`` is None.
``python_version``
    ``platform.python_version()``, e.g. ``"3.11.9"``.
``python_implementation``
    ``platform.python_implementation()``, e.g. ``"CPython"``.
``dependencies``
    ``{distribution: version or None}`` for the main dependencies (:data:`DEPENDENCIES`),
    None for one that is not installed.
``machine``
    ``{"platform", "machine", "processor", "cpu_count", "memory_total_bytes",
    "torch_num_threads"}``: ``platform.platform()``, ``platform.machine()``,
    ``platform.processor()`` (often ``""`` on Linux), ``os.cpu_count()``, MemTotal of
    ``/proc/meminfo`` in bytes (None where unreadable) and ``torch.get_num_threads()``
    (None when torch has not been imported by the run; it is never imported here).
``seeds``
    The ``seeds`` argument, ``{name: int}``, or None.
``config``
    ``pingnav.fsio.plain(config, nan_as_none=True)`` of the ``config`` argument, or None.
``started_utc``
    When :func:`run_info` was called, ISO 8601 in UTC to the second,
    e.g. ``"2026-05-01T12:34:56+00:00"``.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
import sys
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pingnav
from pingnav.fsio import plain, write_json_atomic

__all__ = ["DEPENDENCIES", "RUN_INFO_KEYS", "run_info", "write_run_info"]

DEPENDENCIES: tuple[str, ...] = (
    "numpy",
    "scipy",
    "pandas",
    "pyarrow",
    "shapely",
    "networkx",
    "torch",
    "gymnasium",
    "matplotlib",
    "click",
    "tqdm",
)
"""Distributions whose versions :func:`run_info` records."""

RUN_INFO_KEYS: tuple[str, ...] = (
    "pingnav_version",
    "git_commit",
    "git_dirty",
    "python_version",
    "python_implementation",
    "dependencies",
    "machine",
    "seeds",
    "config",
    "started_utc",
)
"""The top-level keys of :func:`run_info`, in order."""

_GIT_TIMEOUT_S = 5.0


def _git(args: list[str], cwd: Path) -> str | None:
    """Stripped stdout of ``git <args>`` run in ``cwd``, or None if it fails in any way."""
    try:
        res = subprocess.run(
            ["git", *args], cwd=cwd, capture_output=True, timeout=_GIT_TIMEOUT_S, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if res.returncode != 0:
        return None
    return res.stdout.decode("utf-8", "replace").strip()


def _git_state(pkg_dir: Path) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout holding ``pkg_dir``, or (None, None)."""
    # The package's own files must be tracked: an installed copy that happens to sit
    # inside some other repository (a venv in a checkout) is not that checkout's code.
    if _git(["ls-files", "--error-unmatch", "--", "__init__.py"], pkg_dir) is None:
        return None, None
    commit = _git(["rev-parse", "HEAD"], pkg_dir)
    if not commit:
        return None, None
    status = _git(["status", "--porcelain", "--untracked-files=no"], pkg_dir)
    return commit, (None if status is None else bool(status))


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _memory_total_bytes(meminfo: Path = Path("/proc/meminfo")) -> int | None:
    """MemTotal of ``/proc/meminfo`` in bytes, or None where it cannot be read."""
    try:
        text = meminfo.read_text(encoding="ascii", errors="replace")
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("MemTotal:"):
            fields = line.split()
            try:
                value = int(fields[1])
            except (IndexError, ValueError):
                return None
            unit = fields[2].lower() if len(fields) > 2 else ""
            return value * 1024 if unit == "kb" else value
    return None


def _machine() -> dict[str, Any]:
    torch = sys.modules.get("torch")
    threads = None
    if torch is not None and hasattr(torch, "get_num_threads"):
        threads = int(torch.get_num_threads())
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "memory_total_bytes": _memory_total_bytes(),
        "torch_num_threads": threads,
    }


def run_info(seeds: Mapping[str, int] | None = None, config: Any = None) -> dict[str, Any]:
    """JSON-ready metadata of this run; the keys are described in the module docstring.

    ``seeds`` names each seed used (``{"root": 0}``); ``config`` is the run's resolved
    config (a dataclass, dict, ...). Neither is changed.
    """
    commit, dirty = _git_state(Path(pingnav.__file__).resolve().parent)
    return {
        "pingnav_version": pingnav.__version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python_version": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "dependencies": {d: _version(d) for d in DEPENDENCIES},
        "machine": _machine(),
        "seeds": None if seeds is None else {str(k): int(v) for k, v in seeds.items()},
        "config": None if config is None else plain(config, nan_as_none=True),
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def write_run_info(
    out_dir: str | Path, *, seeds: Mapping[str, int] | None = None, config: Any = None
) -> Path:
    """Write :func:`run_info` as ``out_dir/run.json`` atomically; return that path."""
    path = Path(out_dir) / "run.json"
    write_json_atomic(path, run_info(seeds=seeds, config=config))
    return path
