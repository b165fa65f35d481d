"""Shared bits of the benchmarks: output folder, JSON writing, the shared-data folder."""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def shared_data_dir() -> Path:
    env = os.environ.get("PINGNAV_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def write_result(out_dir: Path, name: str, result: dict[str, Any]) -> Path:
    """Print the figures and write ``<out_dir>/<name>.json`` atomically."""
    from pingnav.fsio import write_json_atomic

    result = {
        "benchmark": name,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        **result,
    }
    path = out_dir / f"{name}.json"
    write_json_atomic(path, result)
    print(json.dumps(result, indent=2))
    print(f"wrote {path}")
    return path
