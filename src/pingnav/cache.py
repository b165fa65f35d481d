"""A cache of expensive artifacts (the simulated cohort, pretrained models), keyed by the
config that made them and the version of the code.

An artifact is a folder ``<root>/<kind>/<key>/`` where ``key`` is a hash of the kind, the
config (as JSON-ready plain data) and :func:`code_version` (pingnav's version and a hash of
its source files, so an edit of the code makes new keys). A folder is built in a temporary
sibling and renamed into place only when the builder has finished, so an interrupted build
leaves nothing that looks complete; ``key.json`` inside records what made it.

The root is ``$PINGNAV_CACHE`` if set, else ``$XDG_CACHE_HOME/pingnav``, else
``~/.cache/pingnav``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pingnav.fsio import atomic_dir, plain, write_json_atomic


def cache_root() -> Path:
    """Where artifacts are cached (see the module docstring)."""
    env = os.environ.get("PINGNAV_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pingnav"


@functools.cache
def code_version() -> str:
    """pingnav's version and a hash of every source file of the package."""
    import pingnav

    pkg = Path(pingnav.__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(pkg.rglob("*.py")):
        h.update(str(f.relative_to(pkg)).encode())
        h.update(f.read_bytes())
    return f"{pingnav.__version__}+{h.hexdigest()[:12]}"


def cache_key(kind: str, config: Any) -> str:
    """The key of ``kind`` made with ``config`` by this code."""
    blob = json.dumps(
        {"kind": kind, "config": plain(config, nan_as_none=True), "code": code_version()},
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cached_dir(
    kind: str,
    config: Any,
    build: Callable[[Path], None],
    *,
    fresh: bool = False,
    root: Path | None = None,
) -> tuple[Path, bool]:
    """The folder of ``kind`` for ``config``, built by ``build(folder)`` unless a complete
    one is cached (or ``fresh``). Returns ``(folder, reused)``."""
    base = (root or cache_root()) / kind
    key = cache_key(kind, config)
    final = base / key
    if not fresh and (final / "key.json").is_file():
        return final, True
    with atomic_dir(final) as tmp:
        build(tmp)
        write_json_atomic(
            tmp / "key.json",
            {"kind": kind, "code": code_version(), "config": plain(config, nan_as_none=True)},
        )
    return final, False


def cached_cohort(
    config: Any,
    *,
    fresh: bool = False,
    root: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Any:
    """The simulated cohort of ``config`` (a :class:`~pingnav.engine.cohort.CohortConfig`),
    generated once and then loaded from the cache. Returns ``(dataset, folder, reused)``."""
    from pingnav.data.schema import load_dataset, save_dataset
    from pingnav.engine.cohort import generate_cohort

    def build(folder: Path) -> None:
        ds, metrics = generate_cohort(config, progress=progress)
        save_dataset(ds, folder / "dataset")
        write_json_atomic(folder / "metrics.json", metrics)

    folder, reused = cached_dir("cohort", config, build, fresh=fresh, root=root)
    return load_dataset(folder / "dataset"), folder, reused
