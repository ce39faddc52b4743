"""The ``brtcli`` command: a thin Typer layer over the library.

Exit codes (one place, ``fail``): 0 success; 1 internal error; 2 bad input (scenario, state,
option values); 3 store missing, partial, foreign or of another scenario; 130 interrupted
(a checkpoint is saved where the command supports ``--resume``).
"""

from __future__ import annotations

import json
import sys
from typing import Annotated, Any

import typer
from rich.console import Console

from . import __version__
from .errors import BrtError

app = typer.Typer(
    name="brtcli",
    help="Safe adaptive signal control at a connected intersection from Hamilton-Jacobi "
         "backward reachable tubes: compute stores, decide signals, simulate, compare with FCFS.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err_console = Console(stderr=True)
out_console = Console()


def _version(value: bool) -> None:
    if value:
        print(f"brtcli {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """brtcli: offline HJI reachability, online signal decisions."""


def fail(exc: BrtError) -> None:
    """Print a user-facing error and exit with its code."""
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
    raise typer.Exit(exc.exit_code)


def emit_json(obj: Any) -> None:
    """One JSON document on stdout (infinities as null)."""
    sys.stdout.write(json.dumps(_jsonable(obj), allow_nan=False) + "\n")


def write_csv(path, columns, rows, none_as: str = "") -> None:
    """A CSV table with a header row; None cells are written as ``none_as``."""
    import csv
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([none_as if v is None else v for v in r])


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return _jsonable(obj.item())
    return obj


from . import commands  # noqa: E402,F401  (registers the subcommands on ``app``)


def main() -> None:
    app()

