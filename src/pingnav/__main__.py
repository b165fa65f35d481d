"""The ``pingnav`` command (and ``python -m pingnav``).

Ctrl-C while the command's modules are still loading (a second or more on a busy
machine) ends it as Ctrl-C later does: one line, "interrupted", exit code 130, nothing
written; from then on :func:`pingnav.cli.main` handles it.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType


def _interrupted_while_loading(signum: int, frame: FrameType | None) -> None:
    sys.stderr.write("interrupted\n")
    sys.stderr.flush()
    os._exit(130)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; the exit code."""
    previous = signal.signal(signal.SIGINT, _interrupted_while_loading)
    try:
        from pingnav.cli import main as run
    finally:
        signal.signal(signal.SIGINT, previous)
    return run(argv)


if __name__ == "__main__":
    sys.exit(main())
