"""The ``treemocap`` command line: parses arguments and calls the library."""

from __future__ import annotations

import functools
import logging
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Real-time markerless motion capture from one camera.")
err = Console(stderr=True)


def user_errors(fn):
    """Turn a user mistake (ValueError, OSError) into one line on stderr and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as e:
            print(f"treemocap: error: {e}", file=sys.stderr)
            raise typer.Exit(2) from None

    return wrapper


@app.callback()
def main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress details.")) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


# --- commands below; each parses, calls the library, prints ----------------------------
