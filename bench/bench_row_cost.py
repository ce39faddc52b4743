"""Per-row cost of one solver stage: every grid row active over the same short interval.

    .venv/bin/python bench/bench_row_cost.py [--level very_high] [--grid 31] [--lengths 1 8 16 24]

One Numba thread, paper physics, the state after 1 s of marching; for each interval length L
(active nodes per row) the best of 5 full stages over every row of both goals, printed as ns
per row and ns per active node, for an intermediate and a final (in-place) stage. The fixed
cost per row is what a row of 1 node costs beyond one block of H evaluations (docs/solver.md,
"Where the time goes now").
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from brtcli.model.scenario import load_scenario, with_overrides  # noqa: E402
from brtcli.solver import kernels as K  # noqa: E402
from brtcli.solver.march import Solver  # noqa: E402


def row_cost(level: str, grid: int, length: int, repeats: int = 5) -> dict[str, float]:
    """Best-of-``repeats`` ns per row of an intermediate and a final stage, rows of ``length``
    active nodes (from node 3)."""
    sc = with_overrides(load_scenario(ROOT / "scenarios" / "paper.yaml"), grid__points=grid,
                        solver__t_max=1.0, solver__accuracy=level, solver__snapshots=[])
    solver = Solver(sc)
    state = solver.run().state
    V = solver.padded_pair(state.value)
    W = K.goal_pair(V.shape[1])
    tw = np.full((2, solver.grid.size), np.inf, np.float32)
    work = K.Work(solver.grid.shape, 4)
    work.alo[:] = 3
    work.ahi[:] = min(3 + length, grid)
    work.schedule()
    clo, chi = K.change_intervals(solver.grid.shape, K.RADIUS[solver.scheme.space_order])
    common = (tw, work, clo, chi, K.row_index(solver.grid.shape), solver.conflict_table(),
              solver.coef, solver.inv_dx, solver.shape, solver.ghost, np.float32(solver.dt))
    out = {}
    for name, mode, arrays in (("intermediate", K.INTERMEDIATE, (V, V, W)),
                               ("final", K.FINAL_IN_PLACE, (W, V, V))):
        args = (*arrays, *common, 0.75, 0.0, mode, solver.scheme.space_order)
        K.hji_stage(*args, pad=K.RADIUS[solver.scheme.space_order])  # compile / warm up
        best = np.inf
        for _ in range(repeats):
            t = time.perf_counter()
            K.hji_stage(*args, pad=K.RADIUS[solver.scheme.space_order])
            best = min(best, time.perf_counter() - t)
        out[name] = best / work.n_entries * 1e9
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # the Runge-Kutta levels: their intermediate and in-place final stages (kernels.STAGE_MODES)
    ap.add_argument("--level", default="very_high", choices=["high", "very_high"])
    ap.add_argument("--grid", type=int, default=31)
    ap.add_argument("--lengths", type=int, nargs="+", default=[1, 8, 16, 24])
    args = ap.parse_args()
    numba.set_num_threads(1)
    print(f"{args.level}, {args.grid}^4, one thread: ns per row (ns per active node)")
    for length in args.lengths:
        ns = row_cost(args.level, args.grid, length)
        print(f"L = {length:3d}: intermediate {ns['intermediate']:7.1f} "
              f"({ns['intermediate'] / length:6.2f}), final {ns['final']:7.1f} "
              f"({ns['final'] / length:6.2f})", flush=True)


if __name__ == "__main__":
    main()
