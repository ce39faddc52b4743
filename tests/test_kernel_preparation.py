"""Kernels are prepared before the timed work: the solver's before the march
(``march.prepare_kernels``), the falsifier's before verify's trips (``falsify.prepare_kernels``),
the traffic engine's before a traffic run (``engine.prepare_kernels``).
The timed work then compiles nothing, and ``compute`` times the preparation apart from the
solve, so the times and rates they report are the solver's and the trips', not Numba's
compiler's."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from brtcli.errors import ComputeInterrupted
from brtcli.model.scenario import load_scenario, with_overrides
from brtcli.solver import march
from brtcli.solver.compute import compute
from brtcli.store.zarr_store import open_store

from .conftest import SCENARIOS

# Each child counts the compiled overloads of every Numba dispatcher in its process:
# ``prepared_then(prepare, work)`` runs both and returns the overloads ``prepare`` added, the
# names of the dispatchers ``work`` compiled anything for, and ``work``'s result.
COMPILED = textwrap.dedent("""
    import gc

    from numba.core.registry import CPUDispatcher


    def compiled():
        return {id(d): (d.py_func.__qualname__, len(d.overloads)) for d in gc.get_objects()
                if isinstance(d, CPUDispatcher)}


    def prepared_then(prepare, work):
        start = sum(n for _, n in compiled().values())
        prepare()
        before = compiled()
        result = work()
        after = compiled()
        new = sorted(name for key, (name, n) in after.items()
                     if n != before.get(key, ("", 0))[1])
        return sum(n for _, n in before.values()) - start, new, result
""")

# Run in a fresh interpreter, whose Numba dispatchers hold no compiled (or cache-loaded) code
# yet: count the overloads each dispatcher gains in prepare_kernels, then in a real march on
# another grid, with snapshot horizons (so shortened steps too).
CHILD = textwrap.dedent("""
    import json, sys
    from brtcli.model.scenario import load_scenario, with_overrides
    from brtcli.solver.march import Solver, prepare_kernels

    sc = with_overrides(load_scenario(sys.argv[1]), solver__accuracy=sys.argv[2],
                        grid__points=11, solver__t_max=0.6, solver__snapshots=[0.25, 0.3])

    {compiled}
    prepared, new, _ = prepared_then(lambda: prepare_kernels(sc), lambda: Solver(sc).run())
    print(json.dumps({"prepared": prepared, "new": new}))
""").replace("{compiled}", COMPILED)


VERIFY_CHILD = textwrap.dedent("""
    import json, sys
    from brtcli.certify import falsify as fz
    from brtcli.certify.sim_api import load_tables
    from brtcli.store.zarr_store import open_store

    tables = load_tables(open_store(sys.argv[1]))
    st = fz.VerifySettings(starts=300, tube_nodes=40, rule=sys.argv[2], focus_gap=0.5)

    {compiled}
    prepared, new, f = prepared_then(lambda: fz.prepare_kernels(tables, st),
                                     lambda: fz.falsify(tables, st))
    print(json.dumps({"prepared": prepared, "new": new,
                      "searched": int(f.runs["search"].searched.sum())}))
""").replace("{compiled}", COMPILED)


TRAFFIC_CHILD = textwrap.dedent("""
    import json, sys
    from brtcli.online.control import load_tables
    from brtcli.store.zarr_store import open_store
    from brtcli.traffic.engine import prepare_kernels, simulate
    from brtcli.traffic.spec import load_traffic

    tables = load_tables(open_store(sys.argv[1]))
    spec = load_traffic(sys.argv[2]).with_changes(duration=120.0, demand=[900.0, 900.0])

    {compiled}
    prepared, new, r = prepared_then(
        lambda: prepare_kernels(tables, spec, sys.argv[3]),
        lambda: simulate(tables, spec, sys.argv[3], trace_window=20.0))
    print(json.dumps({"prepared": prepared, "new": new, "finished": int(r["intersection"].n)}))
""").replace("{compiled}", COMPILED)


# low runs the forward Euler stage mode, high the two Runge-Kutta modes very_high shares (its
# march is the same code; its WENO5 kernels would add about a minute of cold compiling here)
@pytest.mark.parametrize("level", ["low", "high"])
def test_a_march_after_prepare_kernels_compiles_nothing(level):
    r = subprocess.run([sys.executable, "-c", CHILD, str(SCENARIOS / "smoke.yaml"), level],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    # at least the level's stage kernels, the dilation and the scheduling
    assert out["prepared"] >= 3, out
    assert out["new"] == [], f"compiled by the march, not by prepare_kernels: {out['new']}"


def test_compute_times_the_kernel_preparation_apart_from_the_solve(tmp_path, monkeypatch):
    """A preparation made 1 s longer shows in ``kernels_s`` (summary and store), not in the
    solve time, and ``on_kernels`` hears of its start (None) and end (its seconds)."""
    real = march.prepare_kernels

    def slow(sc, should_stop=None):
        t0 = time.perf_counter()
        real(sc, should_stop)
        time.sleep(1.0)
        return time.perf_counter() - t0

    monkeypatch.setattr(march, "prepare_kernels", slow)
    sc = with_overrides(load_scenario(SCENARIOS / "smoke.yaml"), grid__points=9,
                        solver__t_max=0.5, solver__snapshots=[])
    heard = []
    s = compute(sc, tmp_path / "brt.zarr", on_kernels=heard.append)
    assert heard[0] is None and len(heard) == 2 and heard[1] >= 1.0
    assert s["kernels_s"] == round(heard[1], 3)
    assert s["solve_wall_s"] < 1.0 <= s["kernels_s"]
    assert open_store(tmp_path / "brt.zarr").attrs["timings"]["kernels_s"] == s["kernels_s"]


def test_an_interrupt_while_the_kernels_are_prepared_stops_before_the_first_step(tmp_path,
                                                                                 monkeypatch):
    """Ctrl-C (SIGINT) during the preparation: compute stops at the preparation's next step,
    exits as interrupted (130) and leaves neither a store nor a checkpoint."""
    real = march.prepare_kernels
    steps = []

    def interrupted(sc, should_stop=None):
        os.kill(os.getpid(), signal.SIGINT)  # compute's handler only sets its stop flag

        def polled():
            steps.append(should_stop())
            return steps[-1]

        return real(sc, should_stop=polled)

    monkeypatch.setattr(march, "prepare_kernels", interrupted)
    sc = with_overrides(load_scenario(SCENARIOS / "smoke.yaml"), grid__points=9,
                        solver__t_max=0.5, solver__snapshots=[])
    out = tmp_path / "brt.zarr"
    with pytest.raises(ComputeInterrupted, match="preparing the solver kernels") as exc:
        compute(sc, out)
    assert exc.value.exit_code == 130
    assert steps == [True]  # the small march stopped at its first poll
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("rule", ["lookahead", "literal"])
def test_verify_trips_after_prepare_kernels_compile_nothing(smoke_store, rule):
    r = subprocess.run([sys.executable, "-c", VERIFY_CHILD, str(smoke_store.path), rule],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["prepared"] >= 2 and out["searched"] > 0, out  # the search ran too
    assert out["new"] == [], f"compiled by the trips, not by prepare_kernels: {out['new']}"


@pytest.mark.parametrize("policy", ["paper", "actuated"])  # a pair policy and a signal one
def test_a_traffic_run_after_prepare_kernels_compiles_no_engine_kernel(smoke_store, policy):
    """The engine's step kernel and the trace's kernels are prepared; what a run may still
    compile is a helper Python calls on a rare event (a pair's decision, a phase cut), which the
    callers time with ``compile_seconds`` and take out of the run's wall time."""
    r = subprocess.run([sys.executable, "-c", TRAFFIC_CHILD, str(smoke_store.path),
                        str(SCENARIOS / "traffic.yaml"), policy],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["prepared"] >= 1 and out["finished"] > 0, out
    engine = {"advance", "compute_go", "approach_signals", "fixed_time_signal",
              "actuated_signal", "control_inputs", "head_pair_due"}
    assert not engine & set(out["new"]), f"compiled by the run: {out['new']}"


def test_compile_seconds_counts_numba_compiling_and_nothing_else():
    from numba import njit

    from brtcli.jit_time import compile_seconds

    @njit(cache=False)
    def fresh(x):
        return x * 2.0 + 1.0

    with compile_seconds() as first:
        assert fresh(1.0) == 3.0
    with compile_seconds() as second:
        assert fresh(2.0) == 5.0
        time.sleep(0.05)  # time that is not compiling
    assert first[0] > 0.0 and second[0] == 0.0
