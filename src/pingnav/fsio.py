"""Atomic file output: write beside the target, then rename over it.

A failure part-way leaves the target as it was (absent or old), never half-written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it to ``target`` on success.

    The temporary path keeps the target's suffix, so writers that choose a format by
    suffix (matplotlib's ``savefig``) work unchanged.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():  # mkstemp makes it private: give it the usual permissions
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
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
