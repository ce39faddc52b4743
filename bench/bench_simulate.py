"""Simulation benchmark: closed-loop two-vehicle trips per second (target >= 5,000).

    .venv/bin/python bench/bench_simulate.py [--store PATH] [--trips N] [--json PATH]

Uses artifacts/paper/brt.zarr when it exists (else computes the paper scenario on a 25-point
grid in a temporary directory). Trips start at seeded random states with both vehicles before
the conflict zone; each trip is simulated from the trigger until both vehicles have cleared
(dt = 0.01 s), with the decision looked up, the plan, the human model, the events and the
metrics: the whole ``simulate_states`` call, end to end, is timed (after one warm-up call that
compiles the kernels). Prints one line per case and writes JSON (default
artifacts/bench/simulate.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from brtcli.compute import compute  # noqa: E402
from brtcli.control import load_tables  # noqa: E402
from brtcli.scenario import load_scenario, with_overrides  # noqa: E402
from brtcli.simulation import SimSettings, simulate_states  # noqa: E402
from brtcli.store import open_store  # noqa: E402

TARGET = 5000.0


def _store(path: str | None):
    if path:
        return open_store(path)
    default = ROOT / "artifacts" / "paper" / "brt.zarr"
    if default.exists():
        return open_store(default)
    tmp = Path(tempfile.mkdtemp(prefix="brtcli-bench-")) / "brt.zarr"
    sc = with_overrides(load_scenario(ROOT / "scenarios" / "paper.yaml"), grid__points=25)
    compute(sc, tmp)
    return open_store(tmp)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=None)
    ap.add_argument("--trips", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=str(ROOT / "artifacts" / "bench" / "simulate.json"))
    args = ap.parse_args()
    st = _store(args.store)
    t0 = time.perf_counter()
    tables = load_tables(st)
    load_s = time.perf_counter() - t0
    rng = np.random.default_rng(2024)
    n = args.trips
    x = np.column_stack([rng.uniform(0, 18, n), rng.uniform(0, 20, n), rng.uniform(0, 18, n),
                         rng.uniform(0, 20, n)])
    seeds = np.arange(n, dtype=np.int64)
    cases = [("proposed", "worst"), ("proposed", "random"), ("proposed", "idm"),
             ("proposed", "constant")]
    try:
        from brtcli import fcfs  # noqa: F401

        cases += [("fcfs", "worst"), ("fcfs", "random")]
    except ImportError:
        pass
    rows = []
    print(f"store {st.path} (grid {'x'.join(map(str, st.grid.shape))}), {n:,} trips per case, "
          f"{numba.get_num_threads()} threads; tables loaded in {load_s:.2f} s")
    for algorithm, human in cases:
        settings = SimSettings(human=human)
        simulate_states(tables, x[:100], settings, algorithm=algorithm, seeds=seeds[:100])
        best = np.inf
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = simulate_states(tables, x, settings, algorithm=algorithm, seeds=seeds)
            best = min(best, time.perf_counter() - t)
        rate = n / best
        steps = float(res["steps"].mean())
        rows.append({"algorithm": algorithm, "human": human, "trips": n, "wall_s": best,
                     "trips_per_s": rate, "mean_steps_per_trip": steps,
                     "violations": int(res["violation"].sum()), "meets_target": rate >= TARGET})
        print(f"  {algorithm:8s} {human:8s} {rate:10,.0f} trips/s  ({best:.3f} s, "
              f"{steps:.0f} steps/trip)  {'OK' if rate >= TARGET else 'BELOW TARGET'}")
    out = {"benchmark": "simulate", "target_trips_per_s": TARGET, "store": str(st.path),
           "grid": list(st.grid.shape), "dt_s": SimSettings().dt, "threads": numba.get_num_threads(),
           "cpu_count": os.cpu_count(), "machine": platform.machine(),
           "python": platform.python_version(), "numba": numba.__version__,
           "tables_load_s": load_s, "cases": rows}
    p = Path(args.json)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=2) + "\n")
    print(f"written {p}")
    return 0 if all(r["meets_target"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
