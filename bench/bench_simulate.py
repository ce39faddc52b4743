"""Simulation benchmark: closed-loop two-vehicle trips per second (target >= 5,000).

    .venv/bin/python bench/bench_simulate.py [--store PATH] [--trips N] [--json PATH]
    .venv/bin/python bench/bench_simulate.py --safety [--starts N] [--thresholds LIST]
                                             [--dts LIST] [--humans LIST] [--json PATH]

``--safety`` runs the threshold scan of docs/simulate.md section 4 instead: for every
threshold, dt, human (worst, random) and rule (look-ahead, literal), the violations where a
decision guarantees safety over N random starts (s1, s2 in [0, 18] m, v1, v2 in [0, 20] m/s,
seed 7; random humans seeded 0..N-1), how many of them start inside the exact tube of their
decision (``exact.time_window``), the overlap, and the decision-2 worst trip delay. Prints a
Markdown table and writes JSON (default artifacts/bench/safety_scan.json).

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

from brtcli.model.scenario import load_scenario, with_overrides  # noqa: E402
from brtcli.online.control import load_tables  # noqa: E402
from brtcli.simulation.core import simulate_states  # noqa: E402
from brtcli.simulation.params import SimSettings  # noqa: E402
from brtcli.solver.compute import compute  # noqa: E402
from brtcli.store.zarr_store import open_store  # noqa: E402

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


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def safety_scan(st, tables, args) -> int:
    """The threshold / dt / rule scan (docs/simulate.md section 4)."""
    from brtcli.model import exact
    from brtcli.simulation.metrics import summarize

    sc = tables.scenario
    n = args.starts
    rng = np.random.default_rng(7)
    x = np.column_stack([rng.uniform(0, 18, n), rng.uniform(0, 20, n), rng.uniform(0, 18, n),
                         rng.uniform(0, 20, n)])
    seeds = np.arange(n, dtype=np.int64)
    tw_exact = {g: exact.time_window(sc, g, *x.T) for g in (1, 2)}
    rows = []
    print(f"store {st.path} (grid {'x'.join(map(str, st.grid.shape))}), {n:,} random starts")
    print("| rule | dt (s) | human | th (m) | violations where guaranteed | decision 1 / 2 / red "
          "| inside the exact tube | overlap median / max (s) | decision-2 worst delay "
          "median (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for lookahead in (True, False):
        for dt in _floats(args.dts):
            for human in args.humans.split(","):
                for th in _floats(args.thresholds):
                    settings = SimSettings(human=human, dt=dt, threshold=th, lookahead=lookahead)
                    t0 = time.perf_counter()
                    res = simulate_states(tables, x, settings, seeds=seeds)
                    wall = time.perf_counter() - t0
                    s = summarize(res, sc, st.grid, dt)
                    plan, vio, dil = res["plan"], res["violation"], res["dilemma"]
                    guaranteed = (plan == 1) | (plan == 2) | ((plan == 3) & ~dil)
                    bad = vio & guaranteed
                    goal = np.where(plan == 2, 2, 1)
                    in_exact = np.where(goal == 1, np.isfinite(tw_exact[1]),
                                        np.isfinite(tw_exact[2]))
                    overlap = (np.minimum(res["t1_out"], res["t2_out"])
                               - np.maximum(res["t1_in"], res["t2_in"]))[bad]
                    d2 = (plan == 2) & res["finished"]
                    row = {"lookahead": lookahead, "dt": dt, "human": human, "threshold": th,
                           "starts": n, "violations_where_guaranteed": int(bad.sum()),
                           "decision1": int((bad & (plan == 1)).sum()),
                           "decision2": int((bad & (plan == 2)).sum()),
                           "red": int((bad & (plan == 3)).sum()),
                           "inside_exact_tube": int((bad & in_exact).sum()),
                           "overlap_median_s": float(np.median(overlap)) if overlap.size else None,
                           "overlap_max_s": float(overlap.max()) if overlap.size else None,
                           "decision2_worst_delay_median_s":
                               float(np.median(res["worst_delay"][d2])) if d2.any() else None,
                           "goal_late_or_missed": s["goal_late_or_missed"], "wall_s": wall}
                    rows.append(row)
                    ov = ("-" if not overlap.size else
                          f"{row['overlap_median_s']:.3f} / {row['overlap_max_s']:.3f}")
                    print(f"| {'look-ahead' if lookahead else 'literal'} | {dt:g} | {human} "
                          f"| {th:g} | {row['violations_where_guaranteed']} | {row['decision1']} "
                          f"/ {row['decision2']} / {row['red']} | {row['inside_exact_tube']} "
                          f"| {ov} | {row['decision2_worst_delay_median_s']:.3f} |", flush=True)
    out = {"benchmark": "safety_scan", "store": str(st.path), "grid": list(st.grid.shape),
           "starts": n, "start_seed": 7, "rows": rows}
    p = Path(args.json or ROOT / "artifacts" / "bench" / "safety_scan.json")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=2) + "\n")
    print(f"written {p}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=None)
    ap.add_argument("--trips", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None, help="output JSON (default "
                    "artifacts/bench/simulate.json, with --safety safety_scan.json)")
    ap.add_argument("--safety", action="store_true", help="run the threshold scan instead")
    ap.add_argument("--starts", type=int, default=200_000, help="--safety: random starts")
    ap.add_argument("--thresholds", default="0,-0.1,-0.2,-0.3,-0.4", help="--safety: th list")
    ap.add_argument("--dts", default="0.01", help="--safety: controller steps (s)")
    ap.add_argument("--humans", default="worst,random", help="--safety: human models")
    args = ap.parse_args()
    st = _store(args.store)
    if args.safety:
        return safety_scan(st, load_tables(st), args)
    t0 = time.perf_counter()
    tables = load_tables(st)
    load_s = time.perf_counter() - t0
    rng = np.random.default_rng(2024)
    n = args.trips
    x = np.column_stack([rng.uniform(0, 18, n), rng.uniform(0, 20, n), rng.uniform(0, 18, n),
                         rng.uniform(0, 20, n)])
    seeds = np.arange(n, dtype=np.int64)
    # the shipped default (the look-ahead rule) for every human, the paper's literal rule for
    # reference, and the FCFS benchmark (no value function)
    cases = [("paper", "worst", True), ("paper", "random", True),
             ("paper", "idm", True), ("paper", "constant", True),
             ("paper", "worst", False), ("paper", "random", False),
             ("fcfs", "worst", True), ("fcfs", "random", True)]
    rows = []
    print(f"store {st.path} (grid {'x'.join(map(str, st.grid.shape))}), {n:,} trips per case, "
          f"{numba.get_num_threads()} threads; tables loaded in {load_s:.2f} s")
    for policy, human, lookahead in cases:
        settings = SimSettings(human=human, lookahead=lookahead)
        rule = "look-ahead" if lookahead else "literal"
        if policy == "fcfs":
            rule = "-"
        simulate_states(tables, x[:100], settings, policy=policy, seeds=seeds[:100])
        best = np.inf
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = simulate_states(tables, x, settings, policy=policy, seeds=seeds)
            best = min(best, time.perf_counter() - t)
        rate = n / best
        steps = float(res["steps"].mean())
        rows.append({"policy": policy, "human": human, "rule": rule, "trips": n,
                     "wall_s": best,
                     "trips_per_s": rate, "mean_steps_per_trip": steps,
                     "violations": int(res["violation"].sum()), "meets_target": rate >= TARGET})
        print(f"  {policy:8s} {human:8s} {rule:10s} {rate:10,.0f} trips/s  ({best:.3f} s, "
              f"{steps:.0f} steps/trip)  {'OK' if rate >= TARGET else 'BELOW TARGET'}")
    out = {"benchmark": "simulate", "target_trips_per_s": TARGET, "store": str(st.path),
           "grid": list(st.grid.shape), "dt_s": SimSettings().dt, "threads": numba.get_num_threads(),
           "cpu_count": os.cpu_count(), "machine": platform.machine(),
           "python": platform.python_version(), "numba": numba.__version__,
           "tables_load_s": load_s, "cases": rows}
    p = Path(args.json or ROOT / "artifacts" / "bench" / "simulate.json")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=2) + "\n")
    print(f"written {p}")
    return 0 if all(r["meets_target"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
