"""Atomic file output: write beside the target, then rename over it.

A failure part-way leaves the target as it was (absent or old), never half-written.
Output folders follow one policy (:func:`output_dir`): a folder pingnav made carries a
marker file and is replaced whole; a non-empty folder without the marker is refused
unless forced; a run writes into a temporary sibling renamed over the target at the end.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pingnav.errors import OutputError

MARKER = ".pingnav-output"
"""The file that marks a folder as written by pingnav (safe to replace)."""


def _make_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; return the ones created, deepest first."""
    made: list[Path] = []
    p = folder
    while not p.exists():
        made.append(p)
        if p.parent == p:
            break
        p = p.parent
    if p.exists() and not p.is_dir():
        raise OutputError("is a file, not a folder", file=p)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except BaseException:
        _remove_made(made)
        raise
    return made


def _remove_made(made: list[Path]) -> None:
    for p in made:
        with contextlib.suppress(OSError):
            p.rmdir()


def _absolute(target: str | Path) -> Path:
    p = Path(os.path.abspath(Path(target).expanduser()))
    if p.parent == p:
        raise OutputError("cannot be the root of the file system", file=target)
    return p


def check_output_file(target: str | Path) -> Path:
    """Refuse an output file path that cannot be one (a folder, or under a file)."""
    p = _absolute(target)
    if p.is_dir():
        raise OutputError("is a folder; give a file name", file=target)
    _check_ancestor(p)
    return p


def _check_ancestor(p: Path) -> None:
    """Refuse ``p`` when its nearest existing ancestor is a file."""
    anc = p.parent
    while not anc.exists() and anc.parent != anc:
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError("is a file, not a folder", file=anc)


def check_output_dir(target: str | Path, *, force: bool = False) -> Path:
    """The absolute path of output folder ``target``, refused (:class:`OutputError`) when
    it is a file, lies under a file, is the working folder, or is a non-empty folder that
    pingnav did not make (unless ``force``)."""
    p = _absolute(target)
    if p.exists() and not p.is_dir():
        raise OutputError("is a file, not a folder", file=target)
    _check_ancestor(p)
    if p.is_dir():
        if p == Path.cwd() or p in Path.cwd().parents:
            raise OutputError("is the working folder (or holds it); give a new folder", file=target)
        if not force and not (p / MARKER).is_file() and any(p.iterdir()):
            raise OutputError(
                "is a folder pingnav did not make and is not empty; "
                "give a new folder or --force to replace it",
                file=target,
            )
    return p


def replace_dir(src: Path, target: Path) -> None:
    """Move the finished folder ``src`` over ``target`` (replacing an old one whole)."""
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
        os.replace(target, old / target.name)
        os.replace(src, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, target)


@contextmanager
def output_dir(
    target: str | Path, *, force: bool = False, in_place: bool = False
) -> Iterator[Path]:
    """The output folder of one run: yield an empty temporary sibling of ``target``; on
    success mark it and rename it over ``target``; on any failure (or Ctrl-C) remove it,
    with any parent folders made for it, so ``target`` stays as it was.

    ``in_place`` is for resumable runs (their finished parts are reused): the same checks
    and marker, but the run writes into ``target`` itself.
    """
    final = check_output_dir(target, force=force)
    made = _make_parents(final.parent)
    if in_place:
        made = _make_parents(final) + made
        try:
            (final / MARKER).write_text("written by pingnav\n", encoding="utf-8")
            yield final
        except BaseException:
            if not any(p for p in final.iterdir() if p.name != MARKER):
                (final / MARKER).unlink(missing_ok=True)
                _remove_made(made)
            raise
        return
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
    except BaseException:
        _remove_made(made)
        raise
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        yield tmp
        (tmp / MARKER).write_text("written by pingnav\n", encoding="utf-8")
        replace_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_made(made)
        raise


@contextmanager
def atomic_dir(target: str | Path, *, durable: bool = False) -> Iterator[Path]:
    """Yield a new temporary sibling folder of ``target``; on success move it over
    ``target`` (an old folder there is replaced whole, :func:`replace_dir`); on any failure
    remove it, so ``target`` stays as it was. With ``durable``, the files directly in the
    folder are flushed to disk (fsync) before the rename."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        yield tmp
        if durable:
            for f in tmp.iterdir():
                if f.is_file():
                    _fsync_file(f)
        replace_dir(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _fsync_file(path: Path) -> None:
    with path.open("rb") as fh:
        os.fsync(fh.fileno())


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (where the OS allows opening folders)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(target: str | Path, *, durable: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it to ``target`` on success.

    The temporary path keeps the target's suffix, so writers that choose a format by
    suffix (matplotlib's ``savefig``) work unchanged. With ``durable``, the file is
    flushed to disk (fsync) before the rename and the rename after it.
    """
    target = Path(target)
    made = _make_parents(target.parent)
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{target.name}.", suffix=target.suffix, dir=target.parent
        )
    except BaseException:
        _remove_made(made)
        raise
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():  # mkstemp makes it private: give it the usual permissions
            os.chmod(tmp_path, 0o666 & ~_umask())
            if durable:
                _fsync_file(tmp_path)
        os.replace(tmp_path, target)
        if durable:
            _fsync_dir(target.parent)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        _remove_made(made)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(target: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(target: str | Path, obj: Any, *, indent: int | None = 2) -> None:
    """Write ``obj`` as JSON to ``target`` atomically (``allow_nan`` is off)."""
    write_text_atomic(target, json.dumps(obj, indent=indent, allow_nan=False, ensure_ascii=False))


def write_with(target: str | Path, writer: Callable[[Path], None]) -> None:
    """Call ``writer(tmp_path)`` and move the result to ``target`` atomically."""
    with atomic_path(target) as tmp:
        writer(tmp)


def plain(obj: Any, *, nan_as_none: bool = False) -> Any:
    """JSON-ready plain data of dataclasses (configs), enums, tuples, paths (as strings)
    and numpy scalars; with ``nan_as_none``, non-finite floats become None (JSON null)."""

    def go(o: Any) -> Any:
        if dataclasses.is_dataclass(o) and not isinstance(o, type):
            return {fl.name: go(getattr(o, fl.name)) for fl in dataclasses.fields(o)}
        if isinstance(o, (list, tuple)):
            return [go(v) for v in o]
        if isinstance(o, dict):
            return {str(k): go(v) for k, v in o.items()}
        if isinstance(o, Path):
            return str(o)
        if hasattr(o, "item") and callable(o.item) and not isinstance(o, (str, bytes)):
            o = o.item()
        elif hasattr(o, "value") and isinstance(o.value, (str, int)):
            return o.value
        if nan_as_none and isinstance(o, float) and not math.isfinite(o):
            return None
        return o

    return go(obj)
