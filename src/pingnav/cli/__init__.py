"""The ``pingnav`` command line. User errors print one line and exit with code 2.

The commands are in :mod:`.maps`, :mod:`.experiments`, :mod:`.sweeps` and :mod:`.data`;
what they share (the ``cli`` group, option decorators, progress bars) in :mod:`.common`.
"""

from __future__ import annotations

import sys

import click

from pingnav.cli import data, experiments, maps, sweeps  # noqa: F401  (they add the commands)
from pingnav.cli.common import (
    _count_bar,
    _one_line,
    _StageBars,
    cli,
    shown,
    writes_file,
    writes_folder,
)
from pingnav.errors import PingnavError, os_error_message
from pingnav.service import cli as _service

__all__ = ["_StageBars", "_count_bar", "cli", "main", "shown", "writes_file", "writes_folder"]

cli.add_command(_service.serve)
cli.add_command(_service.client)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI; a user error prints one line and returns 2."""
    try:
        cli.main(args=argv, prog_name="pingnav", standalone_mode=False)
    except PingnavError as e:
        click.echo(f"pingnav: error: {_one_line(str(e))}", err=True)
        return 2
    except OSError as e:  # the one place file-system errors become a message
        click.echo(f"pingnav: error: {os_error_message(e)}", err=True)
        return 2
    except click.UsageError as e:
        where = f" (see {e.ctx.command_path} --help)" if e.ctx is not None else ""
        click.echo(f"pingnav: error: {_one_line(e.format_message())}{where}", err=True)
        return e.exit_code
    except click.ClickException as e:
        click.echo(f"pingnav: error: {_one_line(e.format_message())}", err=True)
        return e.exit_code
    except click.exceptions.Abort as e:
        if isinstance(e.__cause__, KeyboardInterrupt):  # click turns Ctrl-C into Abort
            click.echo("interrupted", err=True)
            return 130
        click.echo("aborted", err=True)
        return 1
    except click.exceptions.Exit as e:
        return e.exit_code
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
