"""The `station` command group and its entry point: every StationError becomes one line, never a traceback.

Exit codes: 0 success; 1 a fit that ran but did not converge; 2 bad input or a failed fit (one line
on stderr); 3 the device vanished or fell silent (record); 4 the residuals contradict the fit (fit);
5 a storage fault: the disk filled or the file-size limit was reached while writing a recording (the
file keeps what could be written, and the line says what it holds); 130 interrupted.
"""
from __future__ import annotations

import sys
from pathlib import Path

import click

from .. import __version__
from ..errors import StationError, StorageError

RECORDINGS = Path("recordings")
"""Where recordings go, relative to the working directory."""


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="station")
def cli() -> None:
    """Aircraft c.g. and inertia from one swing in a bifilar pendulum rig."""


def cache_directory() -> str:
    """Where the compiled kernels are kept (NUMBA_CACHE_DIR as station._runtime set it)."""
    import numba

    return str(numba.config.CACHE_DIR or "numba's default (beside the package)")


def cache_is_empty() -> bool:
    """True if no compiled kernel is in the cache yet (the first fit will compile them)."""
    import numba

    if not numba.config.CACHE_DIR:   # numba's own place beside the package: not looked into
        return False
    d = Path(numba.config.CACHE_DIR)
    return not (d.is_dir() and any(d.rglob("*.nbc")))


COMPILING = {"calibrate", "demo", "diagnose", "fit", "inertia", "plan", "record", "replay", "report", "simulate"}
"""The commands whose first run compiles the kernels (station compile does it ahead)."""


def _note_first_compile(argv) -> None:
    """Say so, once, when a command is about to compile the kernels into an empty cache."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in COMPILING or {"-h", "--help"} & set(args):
        return
    if cache_is_empty():
        click.echo("compiling the station's kernels (once: about a minute; `station compile` does it ahead)",
                   err=True)


def main(argv=None) -> int:
    """Console entry point: run the CLI, turn StationError into one line and exit code 2."""
    try:
        _note_first_compile(argv)
        rv = cli.main(args=argv, prog_name="station", standalone_mode=False)
        if isinstance(rv, int):  # click returns an Exit's code when not standalone
            return rv
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except StorageError as exc:
        click.echo(f"error: {exc}", err=True)
        return exc.exit_code
    except StationError as exc:
        click.echo(f"error: {exc}", err=True)
        return 2
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
