"""Optional: the same problem solved by hj_reachability (JAX on CPU) and by brtcli, same run.

Not part of the tests or CI. Needs the extra environment made by `make bench-hj`
(a separate .venv-hj with jax and hj-reachability beside brtcli's dependencies).

brtcli runs in a child process of this script that never imports JAX: with jax imported, Numba's
OpenMP worker threads ran the same solve 4x slower in CPU time here (31^4, 8 s, `high`: 26.6 s
of CPU against 6.4 s, wall 26.9 s against 3.3 s; with Numba's workqueue layer the slowdown
disappears), which is an interaction of the two runtimes, not a property of either solver.

    .venv-hj/bin/python bench/bench_hj.py [--grid 31] [--t-max 8] [--levels high very_high]

Same grid, horizon, scheme order (first order + Euler vs hj "low"; ENO2 + TVD-RK2 vs hj
"medium"; WENO5 + TVD-RK3 vs hj "very_high") and the same reach-avoid problem (tube
post-processor, obstacle max(V, k), speed saturation in the dynamics). Reported: wall time
(brtcli: runs after its kernels were compiled on a small grid, ``--repeats`` of them, default 3,
once before hj's call and once after it, and the median wall and CPU times of all of them,
since its runs take seconds while the shared host's speed drifts by 5-15 % over minutes; hj:
one call, which takes minutes, after JIT compilation by a call over one short horizon, whose
time is printed too), BRT-membership agreement with the closed form at
t_max, the time ratio, and the load average before and after each pair. Both run
from this one script, one after the other, on the same (shared) machine. Beside the wall times,
the process CPU time of each (all threads: Numba's and XLA's), which is the fairer figure when
other work loads the machine unevenly while the two run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from brtcli.model import exact  # noqa: E402
from brtcli.model.scenario import load_scenario, with_overrides  # noqa: E402
from brtcli.solver.march import Solver  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
from bench_solver import machine  # noqa: E402

LEVELS = {"low": "low", "high": "medium", "very_high": "very_high"}  # brtcli -> hj, equal order


def two_vehicles(lim):
    """hj_reachability dynamics: s1' = v1, v1' = u, s2' = v2, v2' = d, accelerations saturated
    at 0 and v_max (defined here so that only the hj side imports JAX)."""
    import hj_reachability as hj
    import jax.numpy as jnp

    class TwoVehicles(hj.ControlAndDisturbanceAffineDynamics):
        def __init__(self):
            self.v_max = lim.v_max
            super().__init__("min", "max",
                             hj.sets.Box(jnp.array([lim.u_min]), jnp.array([lim.u_max])),
                             hj.sets.Box(jnp.array([lim.d_min]), jnp.array([lim.d_max])))

        def open_loop_dynamics(self, state, time):
            return jnp.array([state[1], 0.0, state[3], 0.0])

        def control_jacobian(self, state, time):
            return jnp.array([[0.0], [1.0], [0.0], [0.0]])

        def disturbance_jacobian(self, state, time):
            return jnp.array([[0.0], [0.0], [0.0], [1.0]])

        def __call__(self, state, control, disturbance, time):
            def sat(v, a):
                return jnp.where((v <= 0) & (a < 0), 0.0,
                                 jnp.where((v >= self.v_max) & (a > 0), 0.0, a))

            return jnp.array([state[1], sat(state[1], control[0]), state[3],
                              sat(state[3], disturbance[0])])

    return TwoVehicles()


def agreement(sc, grid, goal, inside):
    S = grid.mesh()
    te = exact.time_window(sc, goal, *S)
    return float((np.isfinite(te) == inside).mean())


def run_brtcli(sc, repeats: int) -> dict:
    """brtcli's side (in the child process): compile on a small grid, then time ``repeats``
    solves; the run of median wall time is reported (all walls beside it)."""
    Solver(with_overrides(sc, grid__points=13, solver__t_max=0.5,
                          solver__snapshots=[0.25])).run()  # kernel compilation / cache
    runs = []
    for _ in range(repeats):
        solver = Solver(sc)
        t, c = time.perf_counter(), time.process_time()
        st = solver.run().state
        runs.append((time.perf_counter() - t, time.process_time() - c))
    wall, cpu = sorted(runs)[len(runs) // 2]
    return {"wall_s": wall, "cpu_s": cpu, "walls_s": [round(w, 3) for w, _ in runs], "runs": runs,
            "agreement": [agreement(sc, solver.grid, g, st.value[g] <= 0) for g in (1, 2)]}


def brtcli_child(args, level: str) -> dict:
    """``run_brtcli`` in a child process that never imports JAX (the module docstring says
    why)."""
    child = subprocess.run([sys.executable, __file__, "--brtcli-only", "--grid", str(args.grid),
                            "--t-max", str(args.t_max), "--levels", level,
                            "--repeats", str(args.repeats)],
                           capture_output=True, text=True, check=True)
    return json.loads(child.stdout.strip().splitlines()[-1])


def bracket(before: dict, after: dict) -> dict:
    """brtcli's figure from the runs before and after hj_reachability's (an A-B-A design: the
    host's speed drifts by 5-15 % over minutes, and hj's call spans minutes while brtcli's runs
    span seconds): the median wall and CPU times of all of them (of an even count, the mean of
    the middle two), each side kept too. Both sides solve the same problem, so their agreements
    with the closed form are equal (checked)."""
    if before["agreement"] != after["agreement"]:
        raise RuntimeError(f"brtcli's runs disagree: {before['agreement']} {after['agreement']}")
    runs = before["runs"] + after["runs"]
    return {"wall_s": statistics.median(w for w, _ in runs),
            "cpu_s": statistics.median(c for _, c in runs),
            "walls_s": before["walls_s"] + after["walls_s"], "before": before, "after": after,
            "agreement": before["agreement"]}


def run_hj(sc, hj_level: str) -> dict:
    """hj_reachability's side: the same grid, problem and order; one short call compiles."""
    import hj_reachability as hj
    import jax.numpy as jnp

    solver = Solver(sc)  # only for the grid and the level functions
    ls, k = solver.level_functions()
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.array(solver.grid.lo), np.array(solver.grid.hi)), solver.grid.shape,
        boundary_conditions=(hj.boundary_conditions.extrapolate,) * 4)
    dyn = two_vehicles(sc.limits)
    settings = hj.SolverSettings.with_accuracy(
        hj_level, CFL_number=sc.solver.cfl,
        hamiltonian_postprocessor=hj.solver.backwards_reachable_tube,
        value_postprocessor=hj.solver.static_obstacle(jnp.array(k)))
    wall = jit = cpu = 0.0
    agree = []
    for g in (1, 2):
        v0 = jnp.array(np.maximum(ls[g], k))
        # the first call compiles (the times are traced arguments: one short horizon is enough)
        for i, target in enumerate((-min(0.05, sc.solver.t_max), -sc.solver.t_max)):
            t, c = time.perf_counter(), time.process_time()
            vt = hj.step(settings, dyn, grid, 0.0, v0, target, progress_bar=False)
            vt.block_until_ready()
            if i == 0:
                jit += time.perf_counter() - t
            else:
                wall += time.perf_counter() - t
                cpu += time.process_time() - c
        agree.append(agreement(sc, solver.grid, g, np.asarray(vt) <= 0))
    return {"wall_s": wall, "cpu_s": cpu, "jit_call_s": jit, "agreement": agree}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=31)
    ap.add_argument("--t-max", type=float, default=8.0)
    ap.add_argument("--levels", nargs="+", default=["high", "very_high"], choices=list(LEVELS))
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    ap.add_argument("--repeats", type=int, default=3,
                    help="brtcli solves per level before and after hj (each); the median of "
                         "all of them is reported")
    ap.add_argument("--brtcli-only", action="store_true", help=argparse.SUPPRESS)  # the child
    args = ap.parse_args()
    base = with_overrides(load_scenario(ROOT / "scenarios" / "paper.yaml"), grid__points=args.grid,
                          solver__t_max=args.t_max, solver__snapshots=[min(3.0, args.t_max)])
    if args.brtcli_only:
        print(json.dumps(run_brtcli(with_overrides(base, solver__accuracy=args.levels[0]),
                                    args.repeats)))
        return
    host = machine()
    print(f"paper physics, grid {args.grid}^4, t_max {args.t_max} s, both goals "
          f"(brtcli in a child process without JAX)")
    # the ratio depends on the CPU: on a Zen 1 EPYC (AVX2) brtcli's WENO5 solves ran 3.6-3.7x
    # slower than on an AVX-512 Xeon, hj_reachability's "very_high" 2.1-2.6x (docs/solver.md)
    print(f"machine: {host['cpu']} ({host['vector']}), {host['cores']} cores, Python "
          f"{host['python']}, numba {host['numba']}", flush=True)
    print(f"{'level':9} {'tool':16} {'wall s':>10} {'CPU s':>10} {'JIT call s':>10} "
          f"{'agree g1':>9} {'agree g2':>9}", flush=True)
    rows = []
    for level in args.levels:
        load0 = os.getloadavg()[0]
        before = brtcli_child(args, level)
        theirs = run_hj(with_overrides(base, solver__accuracy=level), LEVELS[level])
        after = brtcli_child(args, level)
        ours = bracket(before, after)
        row = {"grid": args.grid, "t_max_s": args.t_max, "level": level, "hj_level": LEVELS[level],
               "machine": host,
               "brtcli": ours, "hj_reachability": theirs,
               "ratio_wall": theirs["wall_s"] / ours["wall_s"],
               "ratio_cpu": theirs["cpu_s"] / ours["cpu_s"],
               "load_before": load0, "load_after": os.getloadavg()[0]}
        rows.append(row)
        walls = "; after: ".join(", ".join(f"{w:.2f}" for w in side["walls_s"])
                                 for side in (before, after))
        print(f"{level:9} {'brtcli':16} {ours['wall_s']:10.2f} {ours['cpu_s']:10.2f} {'':>10} "
              f"{ours['agreement'][0]:9.4f} {ours['agreement'][1]:9.4f}  (median of before: "
              f"{walls})")
        print(f"{'':9} {'hj_reachability':16} {theirs['wall_s']:10.2f} {theirs['cpu_s']:10.2f} "
              f"{theirs['jit_call_s']:10.2f} {theirs['agreement'][0]:9.4f} "
              f"{theirs['agreement'][1]:9.4f}")
        print(f"{'':9} ratio hj/brtcli (after compilation): wall {row['ratio_wall']:.1f}x, CPU "
              f"{row['ratio_cpu']:.1f}x; load average before {row['load_before']:.1f}, after "
              f"{row['load_after']:.1f}", flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
