"""Seconds Numba spends compiling inside a block of code, so that a timed run can report its
own time without the compiler's (Numba's event API: the outermost "numba:compile" events; a
kernel loaded from Numba's cache fires none, and takes milliseconds)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from numba.core import event


@contextmanager
def compile_seconds() -> Iterator[list[float]]:
    """Yield a one-element list that holds, once the block has run, the seconds (s) Numba spent
    compiling in it (0.0 when it compiled nothing)."""
    spent = [0.0]
    listener = event.TimingListener()
    with event.install_listener("numba:compile", listener):
        yield spent
    spent[0] = listener.duration if listener.done else 0.0
