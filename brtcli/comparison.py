"""Sweeps, grids and the proposed-vs-FCFS comparison (``compare-fcfs``; ranges also serve
``simulate --grid``).

Syntax (docs/fcfs.md, docs/simulate.md):

* ``--at s1=0,v1=10,s2=2``: fixed coordinates, AXIS=VALUE pairs.
* ``--sweep v2=LO:HI:N``: N >= 2 evenly spaced values from LO to HI (LO < HI) of one axis.
* ``--grid s1=0:15:4,v1=0:20:5,s2=0:15:4,v2=0:20:5``: every combination; each of the four axes
  given once, as LO:HI:N or as one fixed value.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

AXES = ("s1", "v1", "s2", "v2")
UNITS = {"s1": "m", "v1": "m/s", "s2": "m", "v2": "m/s"}


def _num(text: str, where: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"{where}: {text.strip()!r} is not a number") from None
    if not math.isfinite(x):
        raise InputError(f"{where}: {text.strip()} is not a finite number")
    return x


def _pairs(text: str, option: str) -> list[tuple[str, str]]:
    if text is None or not text.strip():
        raise InputError(f"{option}: empty; expected AXIS=... pairs with AXIS one of "
                         f"{', '.join(AXES)}")
    out = []
    seen = set()
    for part in text.split(","):
        name, sep, val = part.partition("=")
        name = name.strip()
        if not sep:
            raise InputError(f"{option} {text!r}: expected AXIS=VALUE, got {part.strip()!r}")
        if name not in AXES:
            raise InputError(f"{option} {text!r}: unknown coordinate {name!r} (one of "
                             f"{', '.join(AXES)})")
        if name in seen:
            raise InputError(f"{option} {text!r}: {name} given twice")
        seen.add(name)
        out.append((name, val.strip()))
    return out


def parse_range(name: str, spec: str, option: str, allow_single: bool) -> np.ndarray:
    """'LO:HI:N' -> N values (N >= 2, LO < HI); a single number when allow_single."""
    where = f"{option} {name}={spec}"
    parts = spec.split(":")
    if len(parts) == 1:
        if not allow_single:
            raise InputError(f"{where}: expected a range LO:HI:N")
        return np.array([_num(parts[0], where)])
    if len(parts) != 3:
        raise InputError(f"{where}: expected LO:HI:N (e.g. {name}=0:20:21)")
    lo, hi = _num(parts[0], where), _num(parts[1], where)
    try:
        n = int(parts[2])
    except ValueError:
        raise InputError(f"{where}: N = {parts[2]!r} is not an integer") from None
    if n < 2:
        raise InputError(f"{where}: N = {n}; a range needs N >= 2 points")
    if not lo < hi:
        raise InputError(f"{where}: empty range (LO = {lo:g} must be < HI = {hi:g})")
    if n > 1_000_000:
        raise InputError(f"{where}: N = {n} is more than 1,000,000 points")
    return np.linspace(lo, hi, n)


def parse_at(text: str, option: str = "--at") -> dict[str, float]:
    return {k: _num(v, f"{option} {k}") for k, v in _pairs(text, option)}


def parse_sweep(text: str, option: str = "--sweep") -> tuple[str, np.ndarray]:
    pairs = _pairs(text, option)
    if len(pairs) != 1:
        raise InputError(f"{option} {text!r}: sweep exactly one coordinate, e.g. v2=0:20:41")
    name, spec = pairs[0]
    return name, parse_range(name, spec, option, allow_single=False)


def parse_grid(text: str, option: str = "--grid", max_states: int = 20_000_000) -> np.ndarray:
    """All combinations of the four axes' values, as states (n, 4) in AXES order."""
    pairs = dict(_pairs(text, option))
    missing = [a for a in AXES if a not in pairs]
    if missing:
        raise InputError(f"{option} {text!r}: give every coordinate (LO:HI:N or one value); "
                         f"missing {', '.join(missing)}")
    vals = [parse_range(a, pairs[a], option, allow_single=True) for a in AXES]
    n = math.prod(v.size for v in vals)
    if n > max_states:
        raise InputError(f"{option} {text!r}: {n:,} starts exceed the limit of {max_states:,}")
    mesh = np.meshgrid(*vals, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def sweep_states(at: dict[str, float], axis: str, values: np.ndarray) -> np.ndarray:
    """States of a sweep: ``axis`` over values, the other three fixed by ``at``."""
    if axis in at:
        raise InputError(f"--at: {axis} is the swept coordinate; fix only the other three")
    missing = [a for a in AXES if a != axis and a not in at]
    if missing:
        raise InputError(f"--at: fix every coordinate but the swept {axis}; missing "
                         f"{', '.join(missing)}")
    cols = [values if a == axis else np.full(values.size, at[a]) for a in AXES]
    return np.stack(cols, axis=1).astype(np.float64)
