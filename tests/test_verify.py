"""brtcli verify: the trip kernel against the simulator, the falsifier against known failures,
the repair and its certificate against the closed form, the envelope lookup rule against the
closed form, and the command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from brtcli.certify import falsify as fz
from brtcli.certify.certificate import status, status_line
from brtcli.certify.repair import certify, repaired_arrays, write_certified_store
from brtcli.certify.sim_api import load_tables, reference_trips
from brtcli.cli.app import app
from brtcli.model.exact import time_window
from brtcli.model.scenario import with_overrides
from brtcli.online.decision import Decider
from brtcli.solver.compute import compute
from brtcli.store.zarr_store import open_store

runner = CliRunner()


@pytest.fixture(scope="module")
def other17(tmp_path_factory, smoke_scenario):
    """Other bounds and geometry (asymmetric zone, slower human range, lower v_max), 17^4, 8 s."""
    sc = with_overrides(smoke_scenario, name="other", limits__d_max=0.5, limits__d_min=-1.5,
                        limits__u_max=2.5, limits__u_min=-6.0, limits__v_max=16.0,
                        zone__s1_enter=15.0, zone__s1_exit=21.0, zone__s2_enter=18.0,
                        zone__s2_exit=22.0, zone__s_large=27.0, control__red_decel_max=3.0,
                        solver__t_max=8.0)
    path = tmp_path_factory.mktemp("stores") / "other17" / "brt.zarr"
    compute(sc, path)
    return open_store(path)


def _events(res):
    return np.column_stack([res[k] for k in ("t1_in", "t1_out", "t2_in", "t2_out")])


def test_trip_kernel_is_the_simulators_controller(smoke_store):
    """Same starts, same humans: the falsifier's kernel and simulate_states give the same event
    times (so a failure found by verify is a failure of the shipped plan)."""
    tables = load_tables(smoke_store)
    st = fz.VerifySettings(starts=600, tube_nodes=0, adversaries=("worst", "random", "switch"),
                           threshold=-0.2)
    f = fz.falsify(tables, st)
    x = f.starts.x0
    for human in ("worst", "random"):
        seeds = fz.random_seeds(st, len(x)) if human == "random" else None
        ref = reference_trips(tables, x, human, -0.2, True, st.dt, seeds=seeds)
        np.testing.assert_allclose(f.runs[human].events, _events(ref), atol=1e-9)
        np.testing.assert_array_equal(f.runs[human].violation, ref["violation"])
    # a switching human that never switches and holds 0 is the simulator's constant human
    runner_ = fz.TripRunner(tables, f.starts, st)
    zero = np.tile([0.0, np.inf, 0.0, np.inf, 0.0], (len(x), 1))
    ev = runner_.run(np.arange(len(x)), "switch", zero)
    ref = reference_trips(tables, x, "constant", -0.2, True, st.dt)
    np.testing.assert_allclose(ev, _events(ref), atol=1e-9)


def test_falsifier_finds_the_literal_rules_failures_and_exits_nonzero(smoke_store, tmp_path):
    """th = 0 with the literal rule fails often (docs/simulate.md): verify must say so, list
    the failing trips with their states, and exit 4."""
    csv = tmp_path / "worst.csv"
    r = runner.invoke(app, ["verify", str(smoke_store.path), "--starts", "1500", "--tube-nodes",
                            "200", "--threshold", "0", "--rule", "literal", "--adversaries",
                            "worst,switch", "--worst", str(csv), "--json"])
    assert r.exit_code == 5, r.output
    doc = json.loads(r.stdout)
    s = doc["summary"]
    assert s["failures"] > 0
    assert s["kernels_s"] >= 0  # prepared (compiled or loaded) before the timed trips
    assert s["statistics"]["worst"]["epsilon"] is None  # no statistical claim with failures
    rows = csv.read_text().splitlines()
    head = rows[0].split(",")
    first = dict(zip(head, rows[1].split(","), strict=True))
    assert first["violation"] == "true" and float(first["gap_s"]) < 0
    # the listed failure is a real one: the simulator reproduces it from the listed start
    x = [float(first[k]) for k in ("s1", "v1", "s2", "v2")]
    if first["source"] == "random" and first["adversary"] == "worst":
        ref = reference_trips(load_tables(smoke_store), [x], "worst", 0.0, False, 0.01)
        assert bool(ref["violation"][0])


def test_search_is_no_weaker_than_the_constant_extremes(smoke_store):
    """The searched bang-bang human includes 'd_min throughout' and 'd_max throughout' (a switch
    at 0 s), so its gap is never larger than theirs on the starts it searches."""
    tables = load_tables(smoke_store)
    st = fz.VerifySettings(starts=400, tube_nodes=0, adversaries=("search",), threshold=-0.2)
    f = fz.falsify(tables, st)
    sel = np.flatnonzero(f.runs["search"].searched)
    assert sel.size > 50
    lim = tables.scenario.limits
    run = fz.TripRunner(tables, f.starts, st)
    for a in (lim.d_min, lim.d_max):
        const = np.tile([a, np.inf, a, np.inf, a], (sel.size, 1))
        g = fz.gaps(run.run(sel, "switch", const))[0]
        assert (f.runs["search"].gap[sel] <= g + 1e-12).all()


def test_statistical_bound():
    for n, beta in ((1000, 1e-3), (10**6, 0.05)):
        eps = fz.epsilon_bound(n, beta)
        assert eps == pytest.approx(math.log(1 / beta) / n)
        assert (1 - eps) ** n <= beta  # no failure in n trials is that unlikely above eps


def _wrongly_in(store, tw):
    sc, grid = store.scenario, store.grid
    mesh = [m.reshape(-1) for m in grid.mesh()]
    return {g: int((np.isfinite(tw[g - 1]).reshape(-1)
                    & np.isinf(time_window(sc, g, *mesh))).sum()) for g in (1, 2)}


@pytest.fixture(scope="module")
def other17_certified(other17):
    """The second scenario's store certified as ``paper25_certified`` (conftest.py)."""
    st = fz.VerifySettings(starts=20_000, tube_nodes=300, adversaries=("worst", "switch"),
                           threshold=-0.2, seed=3)
    return certify(load_tables(other17), st, max_rounds=8)


@pytest.mark.parametrize("store_name", ["paper25_store", "other17"])
def test_repair_certifies_and_never_claims_more_than_the_exact_answer(request, store_name, tmp_path):
    """The issue's claim in small (bench/bench_verify.py --refine holds the 10^6 one): a store
    certified for the defaults at th = -0.2 m (rounds of 20,000 random starts) meets no failure
    in 30,000 fresh random starts against the worst-case, random and switching humans, and the
    repair never claims more than the exact answer (the closed form)."""
    store = request.getfixturevalue(store_name)
    tables = load_tables(store)
    res = request.getfixturevalue("paper25_certified" if store_name == "paper25_store"
                                  else "other17_certified")
    assert res.certified and res.final.failures() == []
    assert res.rounds[-1]["failures"] == 0
    m = res.margins
    assert min(m) >= 0
    v, tw = repaired_arrays(tables.value, tables.tw, m)
    # only withdrawn, never added: a kept window is the same number, values only rise
    kept = np.isfinite(tw)
    assert not (kept & ~np.isfinite(tables.tw)).any()
    np.testing.assert_array_equal(tw[kept], tables.tw[kept])
    assert (v >= tables.value).all()
    # against the closed form: never more nodes claimed that the exact tube does not hold
    before, after = _wrongly_in(store, tables.tw), _wrongly_in(store, tw)
    assert all(after[g] <= before[g] for g in (1, 2))
    # the certified store: written through the store's writer, certificate attributes, decisions
    out = tmp_path / "certified.zarr"
    write_certified_store(store, out, res)
    cs = open_store(out)
    cert = cs.attrs["certificate"]
    for key in ("samples", "adversaries", "failures", "epsilon", "beta", "margin", "rule",
                "threshold"):
        assert key in cert
    assert cert["failures"] == 0 and cert["threshold"] == -0.2 and cert["rule"] == "lookahead"
    assert cert["lookup_rule"] == "envelope"  # the default it was certified with
    assert status(cs, -0.2, "lookahead", lookup_rule="envelope")["covers"] is True
    assert status(cs, -0.2, "lookahead", lookup_rule="corner")["covers"] is False
    assert "NOT certified" in status_line(cs, -0.3, "lookahead")
    assert status(store)["certified"] is False
    rng = np.random.default_rng(5)
    x = rng.uniform(np.asarray(store.grid.lo), np.asarray(store.grid.hi), (4000, 4))
    a, b = Decider(store, rule="envelope").decide(x), Decider(cs, rule="envelope").decide(x)
    for g, ta, tb in ((1, a.tw1, b.tw1), (2, a.tw2, b.tw2)):
        assert not (np.isfinite(tb) & ~np.isfinite(ta)).any()  # no new claim at any state
        exact_in = np.isfinite(time_window(store.scenario, g, *x.T))
        assert (np.isfinite(tb) & ~exact_in).sum() <= (np.isfinite(ta) & ~exact_in).sum()
    # and the fresh sample's statement holds for a second fresh sample on the certified tables
    f2 = fz.falsify(res.tables, fz.VerifySettings(starts=30_000, tube_nodes=0, threshold=-0.2,
                                                  adversaries=("worst", "random", "switch"),
                                                  seed=99))
    assert f2.failures() == []
    assert min(int((f2.starts.decision == d).sum()) for d in (1, 2, 3)) > 2000


def _offgrid(grid, n, rng):
    idx = rng.integers(0, np.asarray(grid.shape) - 1, size=(n, 4))
    return np.asarray(grid.lo) + (idx + rng.uniform(0.02, 0.98, (n, 4))) * grid.spacing, idx


def _cell_wholly_outside(sc, goal, grid, idx, m=5):
    """The exact tube misses every point of an m^4 lattice over the cell (its best point is a
    corner: the exact windows are monotone in each coordinate, docs/decide.md)."""
    u = np.linspace(0.0, 1.0, m)
    lattice = np.stack(np.meshgrid(u, u, u, u, indexing="ij"), -1).reshape(-1, 4)
    pts = np.asarray(grid.lo) + (idx[:, None, :] + lattice[None]) * grid.spacing
    return np.isinf(time_window(sc, goal, *pts.reshape(-1, 4).T).reshape(idx.shape[0], -1)).all(1)


@pytest.mark.parametrize("store_name", ["smoke_store", "other17"])
def test_envelope_rule_is_never_optimistic_and_refuses_less(request, store_name):
    """The default lookup rule against the closed form, at random off-grid states."""
    from brtcli.store.lookup import DEFAULT_RULE

    assert DEFAULT_RULE == "envelope"
    store = request.getfixturevalue(store_name)
    sc, grid = store.scenario, store.grid
    x, idx = _offgrid(grid, 4000, np.random.default_rng(7))
    env, cor = Decider(store, rule="envelope").decide(x), Decider(store, rule="corner").decide(x)
    for g, te, tc, ve in ((1, env.tw1, cor.tw1, env.V1), (2, env.tw2, cor.tw2, env.V2)):
        exact_in = np.isfinite(time_window(sc, g, *x.T))
        outside = _cell_wholly_outside(sc, g, grid, idx)
        assert outside.sum() > 300
        assert not np.isfinite(te[outside]).any()  # never a window for a cell wholly outside
        np.testing.assert_array_equal(np.isfinite(te), ve <= 0)
        assert not (np.isfinite(tc) & ~np.isfinite(te)).any()  # accepts all the corner rule does
        refused_env = (~np.isfinite(te) & exact_in).sum() / exact_in.sum()
        refused_cor = (~np.isfinite(tc) & exact_in).sum() / exact_in.sum()
        assert refused_env < 0.5 * refused_cor
        assert (np.isfinite(te) & ~exact_in).mean() <= 0.005
        # its windows: the corner rule's where every weighted corner is inside, the horizon
        # elsewhere, so never earlier than the exact window (up to the solver's own error)
        both = np.isfinite(tc)
        assert (te[both] == tc[both]).all()
        assert (te[np.isfinite(te) & ~both] == sc.solver.t_max).all()
        ex = time_window(sc, g, *x.T)
        fin = np.isfinite(te) & np.isfinite(ex)
        assert (te[fin] >= ex[fin] - 0.05).all()


def test_envelope_rule_where_the_numerical_tube_is_too_large(paper25_store):
    """Cells next to the nodes the numerical goal-2 tube holds wrongly: those wholly outside
    the exact tube must still read +inf (the at-least-half-the-corners condition)."""
    sc, grid = paper25_store.scenario, paper25_store.grid
    tw2 = paper25_store.tw(2)[...]
    exact = time_window(sc, 2, *(m.reshape(-1) for m in grid.mesh())).reshape(grid.shape)
    false_in = np.argwhere(np.isfinite(tw2) & np.isinf(exact))
    rng = np.random.default_rng(2)
    k = 3000
    idx = np.clip(false_in[rng.integers(0, len(false_in), k)] + rng.integers(-1, 1, (k, 4)),
                  0, np.asarray(grid.shape) - 2)
    x = np.asarray(grid.lo) + (idx + rng.uniform(0.02, 0.98, (k, 4))) * grid.spacing
    outside = _cell_wholly_outside(sc, 2, grid, idx)
    assert outside.sum() > 300
    assert not np.isfinite(Decider(paper25_store, rule="envelope").decide(x).tw2[outside]).any()


@pytest.mark.parametrize("args, code, text", [
    (["--adversaries", "worst,nobody"], 2, "nobody"),
    (["--tube-nodes", "many"], 2, "--tube-nodes"),
    (["--rule", "fast"], 2, "rule"),
    (["--lookup-rule", "nearest"], 2, "lookup rule"),
    (["--threshold", "0.3"], 2, "threshold"),
    (["--out", "x.zarr"], 2, "--repair"),
    (["--worst", "w.txt"], 2, ".csv"),
])
def test_bad_options(smoke_store, args, code, text):
    r = runner.invoke(app, ["verify", str(smoke_store.path), "--starts", "10", *args])
    assert r.exit_code == code, r.output
    assert text in r.output


def test_missing_store_is_exit_3(tmp_path):
    r = runner.invoke(app, ["verify", str(tmp_path / "none.zarr")])
    assert r.exit_code == 3 and "no such store" in r.output


def test_repair_command_writes_a_certified_store(smoke_store, tmp_path):
    out = tmp_path / "c.zarr"
    r = runner.invoke(app, ["verify", str(smoke_store.path), "--starts", "1500", "--tube-nodes",
                            "200", "--adversaries", "worst,switch", "--repair", "--out", str(out),
                            "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["repair"]["certified"] and doc["files"]["certified_store"] == str(out)
    d = runner.invoke(app, ["decide", str(out), "--state", "0,10,2,8"])
    assert d.exit_code == 0 and "store certified for th = -0.2 m" in d.stderr
