"""Compare the metrics.json files of two result folders (for example two
``pingnav reproduce --quick`` runs, before and after a refactor): byte for byte, and
with the keys that change from run to run left out (wall-clock times and the cache
folder, whose name holds the code version).

    python scripts/compare_metrics.py BEFORE AFTER

Prints one line per file and every differing value; exits 1 when any file differs
beyond those keys.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

RUN_KEYS = frozenset(
    {
        "cache_folder",
        "seconds",
        "seconds_models",
        "seconds_trials",
        "wall_s",
        "decision_ms_median",
        "update_ms",
        "pretrain_seconds",
        "ms",
        "total",
    }
)
"""Keys whose values differ between identical runs (times, the cache folder)."""


def strip(obj: Any) -> Any:
    """``obj`` without :data:`RUN_KEYS`, at any depth."""
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if k not in RUN_KEYS}
    if isinstance(obj, list):
        return [strip(v) for v in obj]
    return obj


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ, one line each."""
    if type(a) is not type(b):
        return [f"{path or '/'}: {a!r} != {b!r}"]
    if isinstance(a, dict):
        out = [f"{path}/{k}: only on one side" for k in sorted(set(a) ^ set(b))]
        for k in a.keys() & b.keys():
            out += differences(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} items != {len(b)}"]
        return [
            d
            for i, (u, v) in enumerate(zip(a, b, strict=True))
            for d in differences(u, v, f"{path}[{i}]")
        ]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def main(argv: list[str]) -> int:
    before, after = Path(argv[0]), Path(argv[1])
    bad = 0
    for f in sorted(p.relative_to(before) for p in before.rglob("metrics.json")):
        other = after / f
        if not other.is_file():
            print(f"{f}: missing in {after}")
            bad += 1
            continue
        same_bytes = (before / f).read_bytes() == other.read_bytes()
        diff = differences(
            strip(json.loads((before / f).read_text())), strip(json.loads(other.read_text()))
        )
        print(f"{f}: bytes {'identical' if same_bytes else 'differ'}; "
              f"without run keys {'identical' if not diff else 'DIFFER'}")  # fmt: skip
        for d in diff[:20]:
            print("   ", d)
        bad += bool(diff)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
