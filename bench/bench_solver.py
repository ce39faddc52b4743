"""Solver benchmark: per-stage throughput of each accuracy level against this machine's memory
bandwidth, and the wall time and peak memory of ``brtcli compute`` on the paper scenario.

    .venv/bin/python bench/bench_solver.py [--quick] [--grid N] [--json PATH]

--quick skips the full paper computation (the stage and bandwidth measurements take seconds).
Numbers are printed and written as JSON (default artifacts/bench/solver.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from brtcli.model.scenario import load_scenario, with_overrides  # noqa: E402
from brtcli.solver import kernels as K  # noqa: E402
from brtcli.solver.march import Solver  # noqa: E402


@njit(parallel=True, cache=True)
def _triad(a, b, c, s):
    for i in prange(a.size):
        a[i] = b[i] + s * c[i]


@njit(parallel=True, cache=True)
def _copy(a, b):
    for i in prange(a.size):
        a[i] = b[i]


def _best(fn, repeat):
    fn()
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def memory_bandwidth(n_bytes=768 * 2**20) -> dict:
    """STREAM-like copy and triad over float32 arrays far larger than the caches (GB/s)."""
    n = n_bytes // 4 // 3
    a = np.zeros(n, np.float32)
    b = np.ones(n, np.float32)
    c = np.ones(n, np.float32)
    t_triad = _best(lambda: _triad(a, b, c, np.float32(2.0)), 5)
    t_copy = _best(lambda: _copy(a, b), 5)
    return {"array_MiB": round(n * 4 / 2**20), "triad_GBps": round(3 * 4 * n / t_triad / 1e9, 2),
            "copy_GBps": round(2 * 4 * n / t_copy / 1e9, 2)}


# Minimal DRAM traffic of one point-update (B): read src (4), write out (4); the final RK stage
# also reads a distinct base (4) and reads and writes the time window (8). The conflict function is
# a small (s1, s2) table.
BYTES_PER_UPDATE = {"intermediate stage": 8, "final stage": 20}


def _level_rows(solver: Solver, n: int) -> list[dict]:
    """Best-of-5 CPU time of one stage computing every node of both goals (ghosts included)."""
    ls, k = solver.level_functions()
    V = solver.padded_pair({g: np.maximum(ls[g], k) for g in (1, 2)})
    W = K.goal_pair(V.shape[1])
    tw = np.full((2, solver.grid.size), np.inf, np.float32)
    work = K.Work(solver.grid.shape, 4 * numba.get_num_threads())
    work.set_full()
    clo, chi = K.change_intervals(solver.grid.shape, K.RADIUS[solver.scheme.space_order])
    common = (work, clo, chi, K.row_index(solver.grid.shape), solver.conflict_table(),
              solver.coef, solver.inv_dx, solver.shape, solver.ghost, solver.dt)
    order = solver.scheme.space_order
    level = solver.scheme.name
    t_fill = _best(lambda: K.fill_ghosts(V[0], solver.shape, solver.ghost), 5)
    pad = K.RADIUS[order]
    # the stages its scheme runs (kernels.STAGE_MODES): label, (src, base, out), RK weight;
    # forward Euler's one stage writes another array, a Runge-Kutta level's last V in place
    stages = {K.INTERMEDIATE: ("intermediate stage", (V, V, W), 0.0),
              K.FINAL_IN_PLACE: ("final stage", (W, V, V), 0.5),
              K.FINAL: ("final stage", (V, V, W), 0.0)}
    rows = []
    for mode in K.STAGE_MODES[order]:
        label, arrays, w = stages[mode]
        t = _best(partial(K.hji_stage, *arrays, tw, *common, w, 0.0, mode, order, False, pad), 5)
        rows.append({"accuracy": level, "kernel": label, "grid": n,
                     "Mupdates_per_s": round(2 * solver.grid.size / t / 1e6, 1),
                     "bytes_per_update": BYTES_PER_UPDATE[label],
                     "ghost_fill_ms": round(1e3 * t_fill, 2)})
    return rows


def stage_throughput(n: int) -> list[dict]:
    sc = with_overrides(load_scenario(ROOT / "scenarios" / "paper.yaml"), grid__points=n)
    rows = []
    for level in ("low", "high", "very_high"):
        rows += _level_rows(Solver(with_overrides(sc, solver__accuracy=level)), n)
    return rows


def paper_compute(n: int | None, accuracy: str | None = None, keep: Path | None = None,
                  solver: dict | None = None) -> dict:
    """``brtcli compute`` of the paper scenario (optionally another grid or level) in a fresh
    process: wall time, solve time, the share of point-updates skipping left to compute, and
    the peak resident memory. ``keep``: write the store there (kept) instead of a temporary
    folder; ``solver``: other keys of the scenario's solver section."""
    sc_path = ROOT / "scenarios" / "paper.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "paper.yaml"
        sc = load_scenario(sc_path)
        if n is not None:
            sc = with_overrides(sc, grid__points=n)
        if accuracy is not None:
            sc = with_overrides(sc, solver__accuracy=accuracy)
        if solver:
            sc = with_overrides(sc, **{f"solver__{key}": value for key, value in solver.items()})
        import yaml

        path.write_text(yaml.safe_dump(sc.to_dict()))
        out = keep if keep is not None else Path(tmp) / "brt.zarr"
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "brtcli", "compute", str(path), "--out", str(out),
                            "--json", "--quiet", "--force"], capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t
        if r.returncode != 0:
            raise SystemExit(r.stderr)
        summary = json.loads(r.stdout)
    everything = summary["grid_points"] * summary["steps"] * 2 * RK_STAGES[summary["accuracy"]]
    return {"grid": summary["grid"], "points": summary["grid_points"], "steps": summary["steps"],
            "accuracy": summary["accuracy"],
            "computed_share": round(summary["point_updates"] / everything, 3),
            "wall_s": round(wall, 1), "solve_wall_s": summary["solve_wall_s"],
            "store_write_s": summary.get("store_write_s"),
            "Mupdates_per_s": summary["mupdates_per_s"], "peak_rss_MiB": summary["peak_rss_mib"]}


RK_STAGES = {"low": 1, "high": 2, "very_high": 3}


def machine() -> dict:
    """The CPU (model name and its widest vector extension: the kernels' speed depends on it
    more than on anything else here), cores and versions."""
    model, flags = None, set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model is None:
                model = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        pass
    cpu = model or platform.processor()
    vector = next((name for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"),
                                            ("avx", "AVX")) if flag in flags), "unknown")
    return {"cpu": cpu, "vector": vector, "cores": os.cpu_count(),
            "numba_threads": numba.get_num_threads(), "python": platform.python_version(),
            "numba": numba.__version__, "numpy": np.__version__}


def _print_compute(pc: dict) -> None:
    print(f"  grid {pc['grid']} ({pc['accuracy']}): {pc['steps']} steps, wall {pc['wall_s']} s "
          f"(solve {pc['solve_wall_s']} s, store write {pc['store_write_s']} s), computed "
          f"{100 * pc['computed_share']:.1f} % of all point-updates, {pc['Mupdates_per_s']} M "
          f"point-updates/s, peak RSS {pc['peak_rss_MiB']} MiB", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="skip the full paper computation")
    ap.add_argument("--big", type=int, default=None, metavar="N",
                    help="also compute the paper store on N^4 (e.g. 101; about 20 minutes)")
    ap.add_argument("--big-out", type=Path, default=None, metavar="PATH",
                    help="keep the --big store at PATH (for bench_store_accuracy.py)")
    ap.add_argument("--grid", type=int, default=51, help="points per axis of the stage benchmark")
    ap.add_argument("--json", type=Path, default=ROOT / "artifacts" / "bench" / "solver.json")
    args = ap.parse_args()
    report = {"machine": machine()}
    print(f"machine: {report['machine']}")
    print(f"load average at start: {os.getloadavg()}")
    # The full computations run first, while this process is still small: Linux carries the
    # parent's resident high-water mark into a vfork/exec child's ru_maxrss.
    if not args.quick or args.big:
        # The timed computations find their kernels in Numba's cache: the first run in an empty
        # cache compiles them (20-70 s, by machine), which says nothing about the solver's speed.
        t = time.perf_counter()
        paper_compute(9, solver={"t_max": 0.1, "snapshots": [0.05]})
        report["first_run_compile_s"] = round(time.perf_counter() - t, 1)
        print(f"\nkernels compiled or loaded from the cache (a 9^4 compute over 0.1 s): "
              f"{report['first_run_compile_s']} s", flush=True)
    if not args.quick:
        print("\nbrtcli compute scenarios/paper.yaml (default grid, both goals, fresh process) ...")
        pc = paper_compute(None)
        report["paper_compute"] = pc
        _print_compute(pc)
    if args.big:
        print(f"\nbrtcli compute scenarios/paper.yaml on {args.big}^4 (fresh process) ...")
        pc = paper_compute(args.big, keep=args.big_out)
        report["big_compute"] = pc
        _print_compute(pc)
    bw = memory_bandwidth()
    report["memory_bandwidth"] = bw
    print(f"memory bandwidth ({bw['array_MiB']} MiB per array, {numba.get_num_threads()} threads): "
          f"triad {bw['triad_GBps']} GB/s, copy {bw['copy_GBps']} GB/s")
    rows = stage_throughput(args.grid)
    print(f"\nper-stage throughput, every node of both goals, paper scenario at {args.grid}^4 "
          f"(bound = triad bandwidth / minimal bytes per update):")
    print(f"{'accuracy':10} {'kernel':20} {'Mupd/s':>8} {'B/upd':>6} {'bound':>8} {'ratio':>6}")
    for r in rows:
        bound = bw["triad_GBps"] * 1e9 / r["bytes_per_update"] / 1e6
        r["bandwidth_bound_Mupdates_per_s"] = round(bound, 1)
        r["fraction_of_bound"] = round(r["Mupdates_per_s"] / bound, 3)
        print(f"{r['accuracy']:10} {r['kernel']:20} {r['Mupdates_per_s']:8.1f} "
              f"{r['bytes_per_update']:6d} {bound:8.0f} {100 * r['fraction_of_bound']:5.1f}%")
    print(f"standalone ghost fill (only at start-up; stages fuse it): {rows[0]['ghost_fill_ms']} ms")
    report["stages"] = rows
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2))
    print(f"\nwritten {args.json}")


if __name__ == "__main__":
    main()
