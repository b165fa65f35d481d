"""Named errors. Every user-facing error names the file, the item and what is wrong."""

from __future__ import annotations

from pathlib import Path


class PingnavError(Exception):
    """An error caused by the user's input (a file, an argument), not by a bug.

    ``str(err)`` is one line: ``<file>: <item>: <problem>``, leaving out the parts
    that are unknown. The CLI prints it and exits with code 2.
    """

    def __init__(self, problem: str, *, file: str | Path | None = None, item: str | None = None):
        self.problem = problem
        self.file = None if file is None else str(file)
        self.item = item
        super().__init__(self.message)

    @property
    def message(self) -> str:
        parts = [p for p in (self.file, self.item) if p]
        text = ": ".join([*parts, self.problem])
        return " ".join(line.strip() for line in text.splitlines() if line.strip())

    def with_file(self, file: str | Path) -> PingnavError:
        """The same error, naming ``file`` when it did not name one yet."""
        if self.file is None:
            self.file = str(file)
            self.args = (self.message,)
        return self


class MapError(PingnavError):
    """A map file or map object is invalid."""


class RouteError(PingnavError):
    """No route can be planned (unknown place, place in a wall, no connection)."""


class NodeNotFound(RouteError):
    """A route end names no node, landmark or valid point of the map."""


class NoRoute(RouteError):
    """The two ends are not connected in the corridor graph."""


class ConfigError(PingnavError):
    """A configuration field is out of its range (the CLI option checks the same)."""


def check_field(ok: bool, field: str, value: object, expected: str) -> None:
    """Raise :class:`ConfigError` naming ``field`` (and its CLI option) unless ``ok``."""
    if not ok:
        raise ConfigError(f"{value!r} is not {expected}", item=field)


class OutputError(PingnavError):
    """An output file or folder cannot be written where the user asked."""


def os_error_message(e: OSError) -> str:
    """One line for a file-system error: the path(s) and the reason."""
    reason = e.strerror or str(e) or type(e).__name__
    paths = [str(p) for p in (e.filename, e.filename2) if p is not None]
    return ": ".join([" -> ".join(paths), reason] if paths else [reason])
