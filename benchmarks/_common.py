"""Shared bits of the benchmarks: one thread, the parser with ``--out``, JSON writing,
the shared-data folder."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def one_thread() -> None:
    """One OpenMP / BLAS thread (call before numpy or torch is imported; the benchmarks
    that time PyTorch also call :func:`pingnav.experiments.runner.limit_threads`)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def parser(doc: str | None) -> argparse.ArgumentParser:
    """A benchmark's parser (its module docstring as the description) with ``--out``, the
    folder its JSON goes to (default ``benchmarks/out``)."""
    ap = argparse.ArgumentParser(
        description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=Path("benchmarks/out"), help="result folder")
    return ap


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
