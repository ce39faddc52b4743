"""What a computation will cost, worked out before it starts: steps, memory (bytes), time (s).

A pure plan from the scenario (no arrays are allocated), so an impossible request (a horizon of
1e9 s, a grid with more snapshots than the machine's memory) is refused at once with the figure,
and a long one is announced before the first step.

Memory model of ``compute`` (float32 arrays; N grid nodes, P padded nodes, H snapshots; checked
against measured peaks in tests/test_faults.py): the marching loop holds, per goal, the padded
value and RK scratch (2P) and the time windows (N), plus the shared padded conflict function (P);
the initial state and the live interior copies add about 3N per goal; each snapshot N per goal,
and writing the store one more stacked copy of the snapshots. The work skipping keeps, per grid
row (one (s1, v1, s2) index) and goal, an active interval, list entries and one change interval
per RK stage (BYTES_PER_ROW_STAGE; padded rows, rounded up). The step schedule is a Python list
(about 32 bytes a step). The interpreter with Numba and Zarr loaded, with Numba compiling
the kernels of the accuracy level on a first run, is BASE_BYTES[level]: with an empty Numba
cache, ``brtcli compute`` of the 17^4 smoke scenario peaked at 308, 326 and 1,078 MiB for
``low``, ``high`` and ``very_high`` (VmHWM, the program's own high-water mark; 2026-12-24, AMD
EPYC, Numba 0.68; the WENO5 kernels are the largest functions LLVM compiles here), and at
about 185 MiB with the kernels cached. The padding and the number of Runge-Kutta stages are the
accuracy level's (brtcli.solver.march.SCHEMES).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass

from brtcli.model.dynamics import Dynamics
from brtcli.model.grid import Grid
from brtcli.model.scenario import Scenario
from brtcli.solver.march import SCHEMES

# interpreter, Numba, Zarr, and LLVM compiling the level's kernels on a first run (measured above)
BASE_BYTES = {"low": 700 * 2**20, "high": 700 * 2**20, "very_high": 1250 * 2**20}
BYTES_PER_STEP = 32
BYTES_PER_ROW = 2 * 24  # both goals: active interval (2 int32), entry and edge lists (2 int64)
BYTES_PER_ROW_STAGE = 2 * 8 * 2  # both goals: a change interval (2 int32), padded rows (< 2x)
# Conservative per-thread throughput (grid-point updates per second and stage) of the kernels
# when a stage computes every node (bench/bench_solver.py's stage rows at 51^4, 2026-12-13: about
# 290e6, 190e6 and 115e6 per thread, rounded down); the work skipping only makes a run faster
# (the paper scenario computes 28 % of the nodes and ran 3.5x faster than this estimate).
RATE_PER_THREAD = {"very_high": 90e6, "high": 160e6, "low": 250e6}
WARN_SECONDS = 3600.0


@dataclass(frozen=True)
class Estimate:
    """Pre-start figures of one computation."""

    steps: int
    grid_points: int
    dt_s: float
    memory_bytes: int
    seconds: float
    threads: int

    def to_dict(self) -> dict:
        d = asdict(self)
        d["memory_mib"] = round(self.memory_bytes / 2**20, 1)
        return d


def count_steps(t_max: float, snapshots: tuple[float, ...], dt: float) -> int:
    """Number of steps of ``march.schedule`` without building it (uniform dt, shortened to land
    on every horizon)."""
    n, tau = 0, 0.0
    for ev in sorted({*snapshots, t_max}):
        if ev > tau + 1e-9:
            n += max(1, math.ceil((ev - tau) / dt - 1e-6))
            tau = ev
    return n


def estimate(sc: Scenario, threads: int) -> Estimate:
    """Steps, peak memory and wall time of computing ``sc`` on ``threads`` Numba threads."""
    grid = Grid.from_scenario(sc)
    dt = Dynamics.from_scenario(sc).stable_step(grid, sc.solver.cfl)
    steps = count_steps(sc.solver.t_max, sc.solver.snapshots, dt)
    n = math.prod(grid.shape)
    scheme = SCHEMES[sc.solver.accuracy]
    p = math.prod(s + 2 * scheme.ghost for s in grid.shape)
    h = len(sc.solver.snapshots)
    arrays = 5 * p + 8 * n + 3 * h * n
    rk = scheme.rk_order
    rows = n // grid.shape[3]
    memory = (BASE_BYTES[sc.solver.accuracy] + 4 * arrays + BYTES_PER_STEP * steps
              + rows * (BYTES_PER_ROW + rk * BYTES_PER_ROW_STAGE))
    rate = RATE_PER_THREAD[sc.solver.accuracy] * max(1, threads)
    seconds = steps * n * rk * 2 / rate
    return Estimate(steps=steps, grid_points=n, dt_s=dt, memory_bytes=int(memory),
                    seconds=seconds, threads=threads)


def available_memory() -> int | None:
    """Bytes this process may still allocate: the smaller of the kernel's MemAvailable and the
    room left under a cgroup memory limit; None where neither is known."""
    found = []
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError, IndexError):
        pass
    for limit_f, usage_f in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                             ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                              "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_f) as fh:
                text = fh.read().strip()
            if text == "max":
                continue
            with open(usage_f) as fh:
                usage = int(fh.read().strip())
            limit = int(text)
            if limit < 2**60:
                found.append(max(0, limit - usage))
        except (OSError, ValueError):
            continue
    if not found and hasattr(os, "sysconf"):
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError):
            pass
    return min(found) if found else None


def format_bytes(b: float) -> str:
    return f"{b / 2**30:.1f} GiB" if b >= 2**30 else f"{b / 2**20:.0f} MiB"


def format_seconds(s: float) -> str:
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    if s >= 60:
        return f"{s / 60:.0f} min"
    return f"{s:.0f} s" if s >= 1 else "under 1 s"
