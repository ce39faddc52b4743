"""brtcli traffic: streams of mixed traffic decided pairwise from the stored tubes.

Facts checked come from outside the traffic engine: ``brtcli simulate`` (the two-vehicle case),
the Poisson process (counts), the definitions of the passing order and of the per-approach
signal (recomputed here from the order), kinematics (gaps, lane order, event order), and the
pair decisions recorded by the engine against the realised zone occupancies.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from brtcli.cli.app import app
from brtcli.errors import ScenarioError
from brtcli.online.control import load_tables
from brtcli.online.vocabulary import Plan
from brtcli.simulation.core import simulate_states
from brtcli.simulation.params import SimSettings
from brtcli.traffic import kernel as K
from brtcli.traffic.engine import Intersection, poisson_arrivals, simulate
from brtcli.traffic.metrics import summarize, vehicle_table, violations
from brtcli.traffic.spec import load_traffic, traffic_from_dict

from .conftest import SCENARIOS, png_size

runner = CliRunner()
TRAFFIC = SCENARIOS / "traffic.yaml"
# Tolerance of the two-vehicle reproduction: simulate cuts its steps at every zone entry and
# exit so that the inputs switch exactly there; the traffic kernel holds its inputs over whole
# steps of dt = 0.01 s, so a switch (green, goal reached, look-ahead step) lands up to one step
# later. 0.05 s = 5 dt; measured: at most 0.032 s over 200 random starts on the 25^4 store.
CLEAR_TOL = 0.05
# The minimum gap is held by a stopping-distance invariant solved in closed form each step; it
# holds to round-off and to the approximation of a stop inside a step (measured: 6e-6 m).
GAP_TOL = 1e-3  # m


@pytest.fixture(scope="module")
def tables(paper25_store):
    return load_tables(paper25_store)


@pytest.fixture(scope="module")
def spec():
    return load_traffic(TRAFFIC)


# ---------------------------------------------------------------------------------------------
# the spec

def test_traffic_spec_loads_with_defaults(spec):
    assert spec.demand == (600.0, 600.0)
    assert spec.cav_share == 0.5
    assert spec.human == "idm"
    assert spec.dt == 0.01


@pytest.mark.parametrize("dotted, value, words", [
    ("demand.approach1", -5, "demand.approach1"),
    ("vehicles.cav_share", 1.5, "vehicles.cav_share"),
    ("vehicles.length", 0, "vehicles.length"),
    ("human.model", "robot", "human.model"),
    ("run.dt", 0.5, "run.dt"),
    ("run.seed", "x", "run.seed"),
    ("vehicles.colour", 3, "vehicles.colour"),
    ("signals.actuated_max_green", 1.0, "signals.actuated_max_green"),
    ("signals.actuated_passage", 0, "signals.actuated_passage"),
])
def test_bad_traffic_spec_names_file_key_and_rule(tmp_path, dotted, value, words):
    raw = yaml.safe_load(TRAFFIC.read_text())
    sec, key = dotted.split(".")
    raw[sec][key] = value
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ScenarioError) as e:
        load_traffic(p)
    msg = str(e.value)
    assert str(p) in msg and words in msg


def test_missing_demand_is_refused():
    raw = yaml.safe_load(TRAFFIC.read_text())
    del raw["demand"]
    with pytest.raises(ScenarioError, match="demand"):
        traffic_from_dict(raw, source="t.yaml")


def test_poisson_arrivals_match_the_rate_and_the_share():
    # 1200 veh/h over 10 h: 12,000 expected, sd about 110; share 0.3 of CAVs, sd about 0.004
    t, kind = poisson_arrivals(1200.0, 36_000.0, 0.3, seed=3, approach=0)
    assert abs(t.size - 12_000) < 5 * 110
    assert abs((kind == K.CAV).mean() - 0.3) < 0.02
    assert np.all(np.diff(t) > 0) and t[0] >= 0 and t[-1] < 36_000
    # exponential gaps: mean 3 s, coefficient of variation 1
    g = np.diff(t)
    assert abs(g.mean() - 3.0) < 0.1 and abs(g.std() / g.mean() - 1.0) < 0.05
    t2, k2 = poisson_arrivals(1200.0, 36_000.0, 0.3, seed=3, approach=0)
    assert np.array_equal(t, t2) and np.array_equal(kind, k2)
    t3, _ = poisson_arrivals(1200.0, 36_000.0, 0.3, seed=3, approach=1)
    assert not np.array_equal(t[:100], t3[:100])


# ---------------------------------------------------------------------------------------------
# the two-vehicle case reproduces brtcli simulate

@pytest.mark.parametrize("policy, ref_policy", [("paper", "paper"), ("fcfs", "fcfs"),
                                                ("min-delay", "min-delay")])
def test_two_vehicle_case_reproduces_simulate(tables, spec, policy, ref_policy):
    rng = np.random.default_rng(11)
    n = 40
    X = np.column_stack([rng.uniform(0, 18, n), rng.uniform(0, 20, n),
                         rng.uniform(0, 18, n), rng.uniform(0, 20, n)])
    ref = simulate_states(tables, X, SimSettings(human="worst"), policy=ref_policy)
    sp = spec.with_changes(human="worst")
    plans = set()
    for k in range(n):
        x = Intersection(tables, sp, policy, 4)
        x.inject(0, K.CAV, X[k, 0], X[k, 1])
        x.inject(1, K.CHV, X[k, 2], X[k, 3])
        x.run_until(40.0)
        if policy != "fcfs":
            # the same decision and plan (min-delay: e.g. decision 2 with the timed yield,
            # driven by the same rule as simulate's kernel)
            assert len(x.stats.pair_log) == 1
            assert x.stats.pair_log[0]["decision"] == ref["decision"][k], X[k]
            assert x.stats.pair_log[0]["plan"] == ref["plan"][k], X[k]
            plans.add(int(ref["plan"][k]))
        for i, key in ((0, "t1_out"), (1, "t2_out")):
            assert abs(x.F[i, K.F_TOUT] - ref[key][k]) <= CLEAR_TOL, (X[k], key)
        assert bool(violations(x, 40.0)) == bool(ref["violation"][k])
    if policy == "min-delay":
        assert Plan.LRC2_TIMED in plans  # the timed yield is exercised


# ---------------------------------------------------------------------------------------------
# streams

@pytest.fixture(scope="module")
def runs(tables, spec):
    """Short streams of every policy at a demand near saturation, and a pure-CAV/pure-CHV pair."""
    out = {}
    for pol in ("paper", "min-delay", "fcfs", "fixed-time", "actuated"):
        sp = spec.with_changes(duration=150.0, demand=[900.0, 900.0], seed=4)
        out[pol] = simulate(tables, sp, pol, trace_window=90.0, trace_every=0.1)
    for share in (0.0, 1.0):
        sp = spec.with_changes(duration=150.0, demand=[900.0, 900.0], cav_share=share, seed=5)
        out[f"paper-{share}"] = simulate(tables, sp, "paper")
    return out


@pytest.mark.parametrize("name", ["paper", "min-delay", "fcfs", "fixed-time", "actuated",
                                  "paper-0.0", "paper-1.0"])
def test_every_arrival_is_accounted_for(runs, name, spec):
    x = runs[name]["intersection"]
    sp = x.spec
    t_arr = [poisson_arrivals(sp.demand[a], sp.duration, sp.cav_share, sp.seed, a)[0]
             for a in (0, 1)]
    vt = vehicle_table(x)
    assert x.n == sum(t.size for t in t_arr)
    for a in (0, 1):
        assert np.allclose(np.sort(vt["t_arrival"][vt["approach"] == a + 1]), t_arr[a])
    s = summarize(x)
    v = s["vehicles"]
    assert v["finished"] + v["unfinished"] == v["arrived"] == x.n
    assert v["unfinished"] == v["in_network_at_end"] + v["waiting_to_appear_at_end"] + int(
        (np.isfinite(vt["t_appear"]) & ~vt["finished"] & (x.IV[: x.n, K.I_STATUS] == K.DONE)).sum())
    fin = vt["finished"]
    # event order of every finished vehicle
    for a, b in (("t_arrival", "t_appear"), ("t_appear", "t_join"), ("t_join", "t_enter"),
                 ("t_enter", "t_exit"), ("t_exit", "t_leave")):
        assert np.all(vt[a][fin] <= vt[b][fin] + 1e-9), (a, b)
    assert np.all(vt["delay"][fin] >= 0)


@pytest.mark.parametrize("name", ["paper", "min-delay", "fcfs", "fixed-time", "actuated",
                                  "paper-0.0", "paper-1.0"])
def test_no_gap_below_the_minimum_and_no_overtaking(runs, name):
    x = runs[name]["intersection"]
    vt = vehicle_table(x)
    g = vt["min_gap"][np.isfinite(vt["min_gap"])]
    assert g.size > 0 and g.min() >= x.spec.min_gap - GAP_TOL
    # zone entries and exits in arrival order on each lane
    for a in (1, 2):
        sel = (vt["approach"] == a) & vt["finished"]
        order = np.argsort(vt["t_arrival"][sel])
        assert np.all(np.diff(vt["t_enter"][sel][order]) > 0)
        assert np.all(np.diff(vt["t_exit"][sel][order]) > 0)
    # positions in the trace: in each lane, the earlier arrival is ahead by at least a length
    for snap in runs[name]["trace"]:
        for a in (0, 1):
            ids = [i for i in snap["ids"] if x.IV[i, K.I_APPR] == a]
            s = np.array([snap["s"][list(snap["ids"]).index(i)] for i in sorted(ids)])
            assert np.all(np.diff(s) <= -(x.spec.length + x.spec.min_gap) + GAP_TOL)


@pytest.mark.parametrize("name", ["paper", "min-delay", "paper-0.0", "paper-1.0"])
def test_reachability_policy_has_no_violation_outside_dilemma_events(runs, name):
    s = summarize(runs[name]["intersection"])
    assert s["violations_outside_dilemma"] == 0
    assert s["vehicles"]["arrived"] > 50


def test_pair_decisions_are_kept_in_the_realised_order(runs):
    """Decision 1 and 3: the CAV clears before the CHV enters; decision 2: the other way round
    (unless a dilemma event or a refused decision 1 intervenes)."""
    checked = 0
    for name in ("paper", "min-delay", "paper-0.0", "paper-1.0"):
        x = runs[name]["intersection"]
        F = x.F
        for e in x.stats.pair_log:
            cav, chv, d = e["cav"], e["chv"], e.get("realised", e["decision"])
            if x.IV[chv, K.I_DILEMMA] or np.isnan(F[cav, K.F_TOUT]) or np.isnan(F[chv, K.F_TOUT]):
                continue
            if d == 1 and x.IV[cav, K.I_PERM] == 0:
                continue  # refused (lane not free): the join order stands
            if d in (1, 3):
                assert F[cav, K.F_TOUT] <= F[chv, K.F_TIN] + 1e-9
            else:
                assert F[chv, K.F_TOUT] <= F[cav, K.F_TIN] + 1e-9
            checked += 1
    assert checked > 0


def _independent_signals(x):
    """The per-approach signal from its definition: green unless a joined CHV of the approach
    that has not entered the zone has, before it in the order, a conflicting vehicle that has not
    cleared and holds no decision-1 permission."""
    IV = x.IV
    order = x.order_list()
    sig = [1, 1]
    for k, i in enumerate(order):
        if IV[i, K.I_KIND] != K.CHV or IV[i, K.I_IN]:
            continue
        for j in order[:k]:
            if IV[j, K.I_APPR] != IV[i, K.I_APPR] and not IV[j, K.I_OUT] and not IV[j, K.I_PERM]:
                sig[IV[i, K.I_APPR]] = 0
    return sig


def test_signals_agree_with_the_order_and_the_order_is_a_lane_consistent_sequence(tables, spec):
    sp = spec.with_changes(duration=150.0, demand=[900.0, 900.0], seed=8)
    arrivals = [poisson_arrivals(sp.demand[a], sp.duration, sp.cav_share, sp.seed, a) for a in (0, 1)]
    x = Intersection(tables, sp, "paper", sum(t.size for t, _ in arrivals) + 4)
    merged = sorted((float(t), a, int(k)) for a in (0, 1) for t, k in zip(*arrivals[a], strict=True))
    for t, approach, k in merged:
        x.add_arrivals([t], [k], approach, sp.seed)
    sig = np.ones(2, dtype=np.int64)
    seen_red = False
    for t in np.arange(0.1, 150.0, 0.1):
        x.run_until(t)
        order = x.order_list()
        assert len(set(order)) == len(order)
        for a in (0, 1):  # lane order inside the passing order: no vehicle before its leader
            lane = [i for i in order if x.IV[i, K.I_APPR] == a]
            assert lane == sorted(lane)
        K.compute_go(x.F, x.IV, x.order, x.C[K.C_NORDER])
        K.approach_signals(x.F, x.IV, x.order, x.C[K.C_NORDER], sig)
        assert list(sig) == _independent_signals(x)
        seen_red |= 0 in sig
        # a CHV that may go has no uncleared, unpermitted conflicting vehicle before it
        for k, i in enumerate(order):
            if x.IV[i, K.I_GO]:
                assert all(x.IV[j, K.I_OUT] or x.IV[j, K.I_PERM] for j in order[:k]
                           if x.IV[j, K.I_APPR] != x.IV[i, K.I_APPR])
    assert seen_red


def test_fixed_time_signal_follows_the_clock(spec, tables):
    x = Intersection(tables, spec, "fixed-time", 2)
    g, y, r = spec.fixed_green, spec.fixed_yellow, spec.fixed_all_red
    half = g + y + r
    assert K.fixed_time_signal(0.5, 0, x.P) == 1 and K.fixed_time_signal(0.5, 1, x.P) == 0
    assert K.fixed_time_signal(g + 0.5 * y, 0, x.P) == 2
    assert K.fixed_time_signal(g + y + 0.5 * r, 0, x.P) == 0
    assert K.fixed_time_signal(g + y + 0.5 * r, 1, x.P) == 0
    assert K.fixed_time_signal(half + 0.5, 1, x.P) == 1 and K.fixed_time_signal(half + 0.5, 0, x.P) == 0


def _phases(trace, approach):
    """(start, end, state) intervals of one approach's sampled signal (1 green, 2 yellow, 0 red)."""
    out, start, prev = [], trace[0]["t"], int(trace[0]["signal"][approach])
    for snap in trace[1:]:
        st = int(snap["signal"][approach])
        if st != prev:
            out.append((start, snap["t"], prev))
            start, prev = snap["t"], st
    return out


def test_actuated_signal_keeps_its_timings_and_gaps_out_on_a_free_detector(runs):
    """The sampled phases against the controller's definition: never both approaches green or
    yellow; each green between min and max green, then exactly the yellow, then at least the
    all-red; a green that ends before max green ends after its detection zone (from the
    detector to the line) held no vehicle that had not entered the conflict zone for the passage
    time (positions in the trace), while the other approach's zone held one (a call)."""
    r = runs["actuated"]
    x, trace = r["intersection"], r["trace"]
    sp, every = x.spec, 0.1
    s_det = x.sc.zone.s1_enter - sp.actuated_detector

    def present(snap, a):
        s = snap["s"][x.IV[snap["ids"], K.I_APPR] == a]
        return bool(np.any((s + sp.length >= s_det) & (s < x.sc.zone.s1_enter + K.EPS_S)))

    for snap in trace:
        assert not (snap["signal"][0] != 0 and snap["signal"][1] != 0)
    n_gap_out = 0
    for a in (0, 1):
        ph = _phases(trace, a)
        for k, (t0, t1, st) in enumerate(ph):
            if k == 0 or k == len(ph) - 1:
                continue  # cut by the trace window
            if st == 1:
                assert sp.actuated_min_green - every - 1e-6 <= t1 - t0 <= sp.actuated_max_green + every + 1e-6
                if t1 - t0 < sp.actuated_max_green - every:
                    n_gap_out += 1
                    for snap in trace:
                        if t1 - sp.actuated_passage + every < snap["t"] < t1 - every:
                            assert not present(snap, a), (a, t1)
                    # the call (the last sample before the switch: a waiting vehicle stays)
                    snap = max((q for q in trace if q["t"] <= t1 - every + 1e-9),
                               key=lambda q: q["t"])
                    assert present(snap, 1 - a), (a, t1)
                assert ph[k + 1][2] == 2 and abs((ph[k + 1][1] - ph[k + 1][0]) - sp.fixed_yellow) <= every + 1e-6
    assert n_gap_out > 0
    s = summarize(x)
    assert s["violations"] == 0 and s["dilemma_events"] == 0


def test_actuated_green_rests_without_a_call(tables, spec):
    """Demand on approach 1 only: no call on approach 2, so its green never ends; demand on
    approach 2 only: one switch (min green, yellow, all-red), then approach 2 keeps green."""
    sp = spec.with_changes(duration=120.0, demand=[900.0, 0.0], seed=1)
    r = simulate(tables, sp, "actuated", trace_window=120.0, trace_every=0.1)
    assert all(snap["signal"][0] == 1 and snap["signal"][1] == 0 for snap in r["trace"])
    sp = spec.with_changes(duration=120.0, demand=[0.0, 900.0], seed=1)
    r = simulate(tables, sp, "actuated", trace_window=120.0, trace_every=0.1)
    ph = _phases(r["trace"], 1)
    assert [p[2] for p in ph] == [0]  # red until the switch, then green to the end
    assert summarize(r["intersection"])["violations"] == 0


def test_a_dilemma_start_is_counted(tables, spec):
    """Decision 3 for a human that cannot stop at red (s2 = 15 m at 15 m/s needs 22.5 m/s^2
    against red_decel_max 3.4; the CAV at 15 m and 20 m/s can neither clear first nor stop):
    the paper's Algorithm 1 takes it, and the event is counted, never hidden."""
    state = [15.0, 20.0, 15.0, 15.0]
    ref = simulate_states(tables, np.array([state]), SimSettings(human="worst"))
    assert ref["decision"][0] == 3 and ref["dilemma"][0]
    x = Intersection(tables, spec.with_changes(human="worst"), "paper", 4)
    x.inject(0, K.CAV, state[0], state[1])
    x.inject(1, K.CHV, state[2], state[3])
    x.run_until(30.0)
    s = summarize(x)
    assert s["decisions"]["3"] == 1 and s["dilemma_events"] == 1
    assert s["violations"] == s["violations_in_dilemma"] == int(ref["violation"][0])
    assert s["violations_outside_dilemma"] == 0


def test_min_delay_picks_an_admissible_plan(tables):
    """Each plan where it is admissible (docs/policies.md): decision 1 where Tw1 is finite, the
    tube yields where Tw2 is finite, FCFS's stop at the line where the CAV can still stop within
    |u_min| (kinematics: v1^2 / (2 |u_min|) <= s1_enter - s1), red where the human can stop; with
    nothing admissible, paper's plan."""
    from brtcli.model.redlight import in_dilemma_zone
    from brtcli.traffic.pairs import decide_pair

    sc = tables.scenario
    rng = np.random.default_rng(2)
    n_diff = 0
    for _ in range(300):
        s1, v1, s2, v2 = rng.uniform(0, 18), rng.uniform(0, 20), rng.uniform(0, 18), rng.uniform(0, 20)
        p = decide_pair(tables, s1, v1, s2, v2, "paper")
        m = decide_pair(tables, s1, v1, s2, v2, "min-delay")
        can_stop = v1 * v1 / (2 * -sc.limits.u_min) <= sc.zone.s1_enter - s1
        ok = {Plan.LRC1: np.isfinite(p["tw1"]), Plan.LRC2: np.isfinite(p["tw2"]),
              Plan.LRC2_TIMED: np.isfinite(p["tw2"]), Plan.LRC2_STOP: np.isfinite(p["tw2"]),
              Plan.STOP_AT_LINE: can_stop,
              Plan.RED: not bool(in_dilemma_zone(sc, s2, v2))}
        if any(ok.values()):
            assert ok[Plan(m["plan"])], (s1, v1, s2, v2, m)
        else:
            assert m["plan"] == p["plan"]
        assert m["decision"] == {1: 1, 2: 2, 3: 3, 4: 2, 5: 2, 6: 2}[m["plan"]]
        n_diff += m["decision"] != p["decision"]
    assert p["paper_decision"] == p["decision"] and p["plan"] == p["decision"]
    assert n_diff > 0


# ---------------------------------------------------------------------------------------------
# the command

def test_traffic_command_writes_its_outputs(paper25_store, tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["traffic", str(paper25_store.path), str(TRAFFIC), "--duration", "120",
                              "--demand", "600", "--cav-share", "0.5", "--seed", "2", "--out",
                              str(out), "--window", "60", "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["kind"] == "traffic-summary" and s["format_version"] >= 1
    assert s["vehicles"]["arrived"] > 0 and s["violations_outside_dilemma"] == 0
    for f in ("vehicles.csv", "summary.json", "time_space.png", "time_space.csv"):
        assert (out / f).stat().st_size > 0
    lines = (out / "vehicles.csv").read_text().splitlines()
    assert len(lines) == s["vehicles"]["arrived"] + 1


def test_traffic_sweep_draws_curves(paper25_store, tmp_path):
    out = tmp_path / "sweep"
    res = runner.invoke(app, ["traffic", str(paper25_store.path), str(TRAFFIC), "--sweep",
                              "--policy", "paper,fcfs", "--demand", "300,600", "--cav-share",
                              "0.5", "--seeds", "1", "--duration", "60", "--out", str(out),
                              "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["kind"] == "traffic-sweep"
    agg = doc["aggregate"]
    assert {(a["policy"], a["demand"]) for a in agg} == {("paper", 300.0), ("paper", 600.0),
                                                          ("fcfs", 300.0), ("fcfs", 600.0)}
    assert (out / "delay_mean.png").stat().st_size > 0 and (out / "sweep.csv").exists()


@pytest.mark.parametrize("fmt, magic", [("pdf", b"%PDF-"), ("svg", b"<?xml")])
def test_traffic_figures_in_the_format_asked_for(paper25_store, tmp_path, fmt, magic):
    out = tmp_path / fmt
    res = runner.invoke(app, ["traffic", str(paper25_store.path), str(TRAFFIC), "--duration", "30",
                              "--demand", "300", "--out", str(out), "--window", "20",
                              "--format", fmt])
    assert res.exit_code == 0, res.output
    assert (out / f"time_space.{fmt}").read_bytes().startswith(magic)
    assert not (out / "time_space.png").exists()


def test_traffic_dpi_scales_the_png(paper25_store, tmp_path):
    widths = []
    for dpi in (50, 100):
        out = tmp_path / str(dpi)
        res = runner.invoke(app, ["traffic", str(paper25_store.path), str(TRAFFIC), "--duration",
                                  "30", "--demand", "300", "--out", str(out), "--window", "20",
                                  "--dpi", str(dpi)])
        assert res.exit_code == 0, res.output
        widths.append(png_size(out / "time_space.png")[0])
    assert abs(widths[1] - 2 * widths[0]) <= 1, widths
    res = runner.invoke(app, ["traffic", str(paper25_store.path), str(TRAFFIC), "--dpi", "3",
                              "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2 and "--dpi" in res.output and not (tmp_path / "bad").exists()


@pytest.mark.parametrize("args, words", [
    (["--policy", "nope"], "--policy"),
    (["--demand", "abc"], "--demand"),
    (["--cav-share", "2"], "--cav-share"),
    (["--duration", "-1"], "--duration"),
    (["--human", "robot"], "--human"),
])
def test_traffic_command_bad_input_exits_2(paper25_store, args, words):
    res = runner.invoke(app, ["traffic", str(paper25_store.path), str(TRAFFIC), *args])
    assert res.exit_code == 2
    assert words in res.output


def test_traffic_command_missing_store_exits_3(tmp_path):
    res = runner.invoke(app, ["traffic", str(tmp_path / "none.zarr"), str(TRAFFIC)])
    assert res.exit_code == 3


def test_step_controller_matches_simulate_at_the_first_step(tables, spec):
    """The co-simulation entry point: given the two vehicles' (s, v, kind), the signal and the
    CAV input of the coming step are those of brtcli simulate's first step."""
    from brtcli.traffic.controller import PairwiseController

    rng = np.random.default_rng(5)
    same_u = 0
    n = 30
    for _ in range(n):
        st = [rng.uniform(0, 18), rng.uniform(0, 20), rng.uniform(0, 18), rng.uniform(0, 20)]
        ref = simulate_states(tables, np.array([st]), SimSettings(human="worst"), record=True)
        row = ref["trajectory"][0]  # t, s1, v1, u, s2, v2, d, signal, ...
        c = PairwiseController(tables, spec.with_changes(human="worst"), "paper", capacity=8)
        r = c.step(0.0, [("cav", 1, "CAV", st[0], st[1]), ("chv", 2, "CHV", st[2], st[3])])
        assert r.signals[2] == ("red" if ref["decision"][0] == 3 else "green")
        assert r.signals[1] == "green"
        assert set(r.order) == {"cav", "chv"}
        assert r.order[0] == ("chv" if ref["decision"][0] == 2 else "cav")
        same_u += abs(r.cav_accel["cav"] - row[3]) < 1e-9
    # simulate may cut its first step at an event (then its look-ahead spans a shorter step)
    assert same_u >= 0.9 * n
