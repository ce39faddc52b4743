"""Console, JSON and CSV output shared by the commands, and the one place errors become exit codes.

The machine-output contract (docs/output.md; encodings in ``brtcli.encoding``):

* ``--json`` writes JSON Lines on stdout: one object per line, each with ``format_version`` and
  ``kind``. A record kind (one decision, one chart, one comparison row) is one line per record;
  a summary kind (one compute run, one trip, one sweep's summary) is one line.
* CSV cells: ``inf`` for infinity, empty for missing, ``true``/``false``, orders as
  ``cav_first``/``chv_first``/``none``.
* Human output off a terminal (a pipe, a file, ``make | tee``) is never wrapped or cut at 80
  columns, so paths and tables stay whole; progress goes to stderr, as a bar on a terminal and
  as a plain line every 10 % otherwise.

Exit codes (``fail``, ``run_app``): 0 success; 1 internal error; 2 bad input (scenario, state,
option values, output paths); 3 store or checkpoint missing, partial, damaged, foreign, busy or
of another scenario; 4 an output could not be written (full disk, closed standard output); 5 safety violations
where a decision guarantees safety (``--fail-on-violation``);
130 interrupted (a checkpoint is saved where the command supports ``--resume``). Standard output
closed by its reader (``| head``) ends the command quietly with a non-zero code.
"""

from __future__ import annotations

import errno
import os
import sys
import time
from collections.abc import Iterable
from enum import Enum, StrEnum
from typing import Any

import typer
from rich.console import Console

from brtcli.encoding import (  # noqa: F401  (re-exported for the commands)
    FORMAT_VERSION,
    csv_cell,
    document,
    dumps,
    jsonable,
    order_code,
    write_json,
)
from brtcli.encoding import write_csv as _write_csv
from brtcli.errors import BrtError, OutputError

# A first run's Numba compiling, reported apart from the work it precedes (compute, verify,
# simulate): the shortest time (s) that gets a line of its own, and how the lines name it.
NOTE_SECONDS = 1.0
FIRST_USE = "compiled on first use, then cached"

UNWRAPPED_WIDTH = 10_000  # characters: a pipe or file is not a narrow screen


def _console(stderr: bool) -> Console:
    c = Console(stderr=stderr)
    if c.is_terminal:
        return c
    return Console(stderr=stderr, width=UNWRAPPED_WIDTH, soft_wrap=True, highlight=False)


err_console = _console(stderr=True)
out_console = _console(stderr=False)

EXIT_PIPE_CLOSED = 141


def fail(exc: BrtError) -> None:
    """Print a user-facing error and exit with its code."""
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True, markup=True)
    raise typer.Exit(exc.exit_code)


def _silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null, so the interpreter's final flush cannot fail."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    except OSError:
        pass


def _io_failure(exc: OSError) -> int:
    if isinstance(exc, BrokenPipeError) or exc.errno == errno.EPIPE:
        _silence_stdout()
        return EXIT_PIPE_CLOSED
    where = f"{exc.filename}: " if getattr(exc, "filename", None) else "standard output: "
    _silence_stdout()
    try:
        err_console.print(f"[bold red]error:[/] cannot write {where}{exc.strerror or exc}",
                          highlight=False, soft_wrap=True)
    except OSError:
        pass
    return OutputError.exit_code


class _ClosedStdout:
    """Stands in for a closed standard output (``>&-``): every write fails as it would."""

    def write(self, text):
        raise OSError(errno.EBADF, "standard output is closed")

    def flush(self):
        pass

    def isatty(self):
        return False

    def fileno(self):
        raise OSError(errno.EBADF, "standard output is closed")


def _closed_pipe_seen_by_click() -> bool:
    """Click (and Typer) answer a closed pipe (EPIPE) by wrapping stdout in a flush-pacifying
    wrapper and exiting 1; the wrapper tells that exit apart from an internal error."""
    return "PacifyFlushWrapper" in type(sys.stdout).__name__


def run_app(app) -> None:
    """Run the Typer app; an OSError from writing an output or standard output (also at the
    final flush) becomes one line and exit code 4; a closed pipe ends quietly."""
    if sys.stdout is None:
        sys.stdout = _ClosedStdout()
    try:
        app()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if code == 1 and _closed_pipe_seen_by_click():
            _silence_stdout()
            code = EXIT_PIPE_CLOSED
    except OSError as exc:
        code = _io_failure(exc)
    try:
        sys.stdout.flush()
    except OSError as exc:
        code = _io_failure(exc)
    sys.exit(code)


def emit_json(obj: dict, kind: str | None = None) -> None:
    """One machine-output object as one JSON line on stdout (infinities as null).

    ``kind`` names the output kind (docs/output.md); without it ``obj`` must already carry one.
    """
    if kind is None:
        # call sites not yet naming their kind (docs/output.md lists every kind)
        kind = str(obj.get("kind", "result"))
        obj = {k: v for k, v in obj.items() if k not in ("kind", "format_version")}
    sys.stdout.write(dumps(kind, obj) + "\n")


def emit_jsonl(kind: str, records: Iterable[dict]) -> None:
    """Records as JSON lines on stdout, each tagged with ``format_version`` and ``kind``."""
    write = sys.stdout.write
    for r in records:
        write(dumps(kind, r) + "\n")


def write_csv(path, columns, rows, none_as: str | None = None) -> None:
    """A CSV table by the contract (``brtcli.encoding.write_csv``): a missing value (None) is an
    empty cell, an infinite one ``inf``.

    ``none_as`` is for callers whose rows still use None for infinity (``none_as="inf"``); new
    code passes float('inf') for infinity and leaves it out.
    """
    if none_as is not None:
        marker = float("inf") if none_as == "inf" else none_as
        rows = ([marker if v is None else v for v in r] for r in rows)
    _write_csv(path, columns, rows)


def echo_path(label: str, path, extra: str = "") -> None:
    """'wrote PATH ...' on stdout, never wrapped (so make logs keep whole paths)."""
    out_console.print(f"{label} {path}{extra}", highlight=False, soft_wrap=True, markup=False)


class Progress:
    """Progress of a long run on stderr: a rich bar on a terminal (or with BRTCLI_PROGRESS=1),
    a plain line every 10 % otherwise, nothing with ``quiet``.

    ``update(done, total, **fields)``; use as a context manager.
    """

    def __init__(self, description: str, quiet: bool = False, unit: str = "steps"):
        from rich.progress import (
            BarColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.progress import Progress as _RichProgress

        self.description = description
        self.unit = unit
        self.bar = not quiet and (err_console.is_terminal or os.environ.get("BRTCLI_PROGRESS") == "1")
        self.lines = not quiet and not self.bar
        self._rich = _RichProgress(TextColumn("[bold]{task.description}"), BarColumn(),
                                   TextColumn("{task.completed:,}/{task.total:,} " + unit),
                                   TimeElapsedColumn(), TimeRemainingColumn(),
                                   console=err_console, disable=not self.bar)
        self._task = None
        self._decile = 0
        self._started = time.monotonic()

    def __enter__(self) -> Progress:
        self._rich.__enter__()
        self._task = self._rich.add_task(self.description, total=None)
        self._started = time.monotonic()
        return self

    def __exit__(self, *exc) -> None:
        self._rich.__exit__(*exc)

    def update(self, done: int, total: int, note: str = "") -> None:
        self._rich.update(self._task, completed=done, total=total)
        if not self.lines or total <= 0:
            return
        decile = 10 * done // total
        if decile > self._decile:
            self._decile = decile
            el = time.monotonic() - self._started
            eta = el / max(done, 1) * (total - done)
            err_console.print(f"{self.description}: {10 * decile:3d}% {done:,}/{total:,} "
                              f"{self.unit}{note}, elapsed {el:.0f} s, eta {eta:.0f} s",
                              highlight=False, markup=False)


def records(columns: list[str], rows: Iterable[list[Any]]) -> Iterable[dict]:
    """Table rows as dicts (for JSON lines): one record per row."""
    for r in rows:
        yield dict(zip(columns, r, strict=True))


# ------------------------------------------------------------------ option conventions
# Choices are Enums (listed in --help and offered by shell completion); a default that is not a
# plain value is shown with show_default="text" (Rich markup would eat "[default: X]" written
# inside a help string); a flag shows no "<bool>" type (FLAG).

class Axis(StrEnum):
    """A state coordinate: s1 (m), v1 (m/s), s2 (m), v2 (m/s)."""

    s1 = "s1"
    v1 = "v1"
    s2 = "s2"
    v2 = "v2"


class FigureFormat(StrEnum):
    """File format of a figure (its file name's suffix)."""

    png = "png"
    pdf = "pdf"
    svg = "svg"


class HumanModel(StrEnum):
    """The CHV model of a simulation (brtcli.simulation.params.HUMAN_MODELS)."""

    worst = "worst"
    constant = "constant"
    random = "random"
    idm = "idm"


class PolicyName(StrEnum):
    """A decision policy (brtcli.online.policies, docs/policies.md)."""

    paper = "paper"
    min_delay = "min-delay"
    fcfs = "fcfs"


class ProposedPolicy(StrEnum):
    """A policy that compare-fcfs measures against FCFS."""

    paper = "paper"
    min_delay = "min-delay"


class CavMode(StrEnum):
    """What drives the CAV: the least-restrictive plan, or u_d always (an unsafe baseline)."""

    plan = "plan"
    desired = "desired"


class SweepSelection(StrEnum):
    """Which sweep points a comparison keeps, by passing order."""

    all = "all"
    agree = "agree"
    differ = "differ"


class StatesFormat(StrEnum):
    """Format of a file of states."""

    auto = "auto"
    csv = "csv"
    jsonl = "jsonl"


FLAG = {"metavar": ""}
"""Keyword arguments of typer.Option for an on/off flag: no '<bool>' type column in --help."""


def choice_value(value) -> str:
    """The plain text of an Enum choice (or of a str passed by a library caller)."""
    return value.value if isinstance(value, Enum) else str(value)


class _HelpNames:
    help_option_names = ["--help"]


def hide_flag_types(command) -> None:
    """Give every on/off flag of a built command tree (the root's completion options included)
    an empty metavar, so --help shows no '<bool>' type column for it."""
    params = list(getattr(command, "params", []))
    try:  # the --help option, where the Click in use caches it (Typer's own Click does)
        params.append(command.get_help_option(_HelpNames()))
    except Exception:  # noqa: BLE001  (cosmetic only: never stop the command for it)
        pass
    for p in params:
        if getattr(p, "is_flag", False) and getattr(p, "metavar", "") is None:
            p.metavar = ""
        text = getattr(p, "help", None)
        if text and "[default" in text:  # Rich markup would eat "[default: X]": escape it
            p.help = text.replace("[default", "\\[default")
    for sub in (getattr(command, "commands", None) or {}).values():
        hide_flag_types(sub)
