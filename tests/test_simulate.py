"""brtcli simulate: the least-restrictive plan, the human models, events, metrics and safety.

Facts checked come from outside the simulator: closed-form kinematics (exact.time_to_cover,
exact.earliest_clear_time), the closed-form time windows (exact.time_window), the decision
served by ``decide`` (decision.Decider), and an independent re-check of the occupancy intervals
from the recorded trajectory.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from brtcli.cli.app import app
from brtcli.model import exact
from brtcli.model.dynamics import advance_exact, input_range
from brtcli.model.kinematics import cover_time
from brtcli.model.scenario import with_overrides
from brtcli.online.control import (
    load_tables,
    lookahead_value,
    plan_inputs,
    value_and_gradient,
    value_at,
)
from brtcli.online.decision import Decider
from brtcli.simulation.core import simulate_states
from brtcli.simulation.humans import random_segment
from brtcli.simulation.metrics import summarize, tw_tolerance
from brtcli.simulation.params import SimSettings
from brtcli.store.cells import INTERPOLATION_SNAP, locate_cells
from brtcli.store.interp import multilinear, node_gradient

runner = CliRunner()

# The safety properties are checked on the shipped defaults (the one-step look-ahead, the
# envelope lookup rule) at the paper's threshold th = -0.2 m on the 25-point test grid, with the
# store certified for them (``paper25_certified``: a value margin per goal from the failures of
# a falsification, docs/verify.md). Uncertified, the store's numerical goal-2 tube holds states
# the exact one does not (grid error, more on this coarse grid than on the paper's 51 points),
# and the default rule admits some of them: the certification's first round finds 112 failures
# (20,000 random starts, 300 tube nodes per goal, worst-case and switching humans), and the
# random starts below see 1 in 20,000 even at th = -0.4 m (a start the exact tube does not hold:
# the CAV cannot stop before its line and the CHV clears 0.05 s after it must enter).
TH = -0.2


def _cell_of(grid, states):
    """(lower node, fraction) of states by the package's one locator (``cells``), as the
    controller's interpolation reads them."""
    lo, _, frac = locate_cells(grid, states, INTERPOLATION_SNAP)
    return lo, frac


@pytest.fixture(scope="module")
def tables(paper25_store):
    return load_tables(paper25_store)


@pytest.fixture(scope="module")
def tables_th(tables, paper25_certified):
    """The store certified for the defaults at the paper's threshold, with that threshold."""
    return dataclasses.replace(paper25_certified.tables,
                               scenario=with_overrides(tables.scenario, control__threshold=TH))


@pytest.fixture(scope="module")
def tables_lit(tables_th):
    """The certified store with a threshold of less margin, th = -0.1 m."""
    return dataclasses.replace(tables_th, scenario=with_overrides(tables_th.scenario,
                                                                  control__threshold=-0.1))


def random_starts(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, 18, n), rng.uniform(0, 20, n),
                            rng.uniform(0, 18, n), rng.uniform(0, 20, n)])


# --------------------------------------------------------------------------------------------
# building blocks

def test_cover_time_matches_the_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(300):
        dist, v, a = rng.uniform(0, 40), rng.uniform(0, 20), rng.uniform(-8, 3)
        ref = float(exact.time_to_cover(dist, v, a, 20.0))
        got = cover_time(dist, v, a, 20.0)
        assert (np.isinf(ref) and np.isinf(got)) or abs(ref - got) < 1e-9


def test_interpolated_value_and_gradient_match_interp_module(tables):
    """The kernel's scalar interpolation equals interp.multilinear of V and of the node
    gradient (interp.node_gradient), so controller and decide read the same numbers."""
    grid = tables.grid
    states = random_starts(200, 1)
    idx, _, frac = locate_cells(grid, states, INTERPOLATION_SNAP)
    for g in (1, 2):
        v = tables.value[g - 1]
        grads = node_gradient(v, grid)
        ref_v = multilinear(v, idx, frac)
        ref_p1 = multilinear(grads[1], idx, frac)
        ref_p2 = multilinear(grads[3], idx, frac)
        for k, x in enumerate(states):
            val, p1, p2 = value_and_gradient(tables.value, tables.p_v1, tables.p_v2, g - 1,
                                             tables.lo, tables.h, *x)
            assert val == pytest.approx(ref_v[k], abs=1e-5)
            assert p1 == pytest.approx(ref_p1[k], abs=1e-5)
            assert p2 == pytest.approx(ref_p2[k], abs=1e-5)
            assert value_at(tables.value, g - 1, tables.lo, tables.h, *x) == val


def kinematics(s, v, a, t, v_max):
    """Position and speed after t at constant acceleration a, the speed saturating in
    [0, v_max] (closed form, arrays): accelerate until the bound, then roll at it."""
    s, v, a, t = np.broadcast_arrays(*(np.asarray(q, dtype=float) for q in (s, v, a, t)))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_sat = np.where(a > 0, (v_max - v) / a, np.where(a < 0, -v / a, np.inf))
    t_acc = np.clip(t_sat, 0.0, t)
    v_end = np.clip(v + a * t_acc, 0.0, v_max)
    return s + v * t_acc + 0.5 * a * t_acc ** 2 + v_end * (t - t_acc), v_end


def desired_and_extremes(v1, v2, lim):
    """u_d (u_max below v_max, 0 at it) and the human's admissible extremes d_lo, d_hi
    (d_min, d_max; 0 instead of a deceleration at rest, of an acceleration at v_max)."""
    u_d = np.where(v1 >= lim.v_max, 0.0, lim.u_max)
    d_lo = np.where(v2 <= 0.0, 0.0, lim.d_min)
    d_hi = np.where(v2 >= lim.v_max, 0.0, lim.d_max)
    return u_d, d_lo, d_hi


def worst_end_value(field, grid, x, u, d_lo, d_hi, step, v_max):
    """max over d in {d_lo, d_hi} of V(x_next(u, d)) after step, V by interp.multilinear."""
    s1n, v1n = kinematics(x[:, 0], x[:, 1], u, step, v_max)
    ends = []
    for d in (d_lo, d_hi):
        s2n, v2n = kinematics(x[:, 2], x[:, 3], d, step, v_max)
        ends.append(multilinear(field, *_cell_of(grid, np.column_stack([s1n, v1n, s2n, v2n]))))
    return np.maximum(*ends)


def test_lookahead_value_is_the_worst_end_of_step_value(tables):
    """lookahead_value = max over the two admissible extremes of the human's input of V at the
    end of the step, the end states by closed-form kinematics with saturation (not
    advance_exact) and V by interp.multilinear."""
    grid = tables.grid
    lim = tables.scenario.limits
    rng = np.random.default_rng(21)
    states = random_starts(300, 20)
    states[:40, 3] = rng.choice([0.0, 20.0], 40)  # the human at a speed bound
    states[40:60, 1] = 20.0  # the CAV at v_max: u_d = 0
    steps = rng.uniform(0.001, 0.05, 300)
    u_d, d_lo, d_hi = desired_and_extremes(states[:, 1], states[:, 3], lim)
    for g in (1, 2):
        ref = worst_end_value(tables.value[g - 1], grid, states, u_d, d_lo, d_hi, steps,
                              lim.v_max)
        for k, x in enumerate(states):
            got = lookahead_value(tables.value, g - 1, tables.lo, tables.h, *x, u_d[k],
                                  *input_range(x[3], lim.d_min, lim.d_max, lim.v_max),
                                  steps[k], lim.v_max)
            assert got == pytest.approx(ref[k], abs=1e-5), (k, g)


def test_least_restrictive_rule(tables):
    """u = u_d (u_max below v_max, 0 at v_max) where V < th, else argmin_u p_v1 u."""
    sc = tables.scenario
    th = sc.control.threshold
    states = random_starts(400, 2)
    states[:50, 1] = 20.0  # CAV at v_max
    for g in (1, 2):
        r = plan_inputs(tables, g, states)
        desired = np.where(states[:, 1] >= 20.0, 0.0, sc.limits.u_max)
        inside = r["value"] < th
        assert np.all(r["u"][inside] == desired[inside])
        safe = ~inside & (r["p_v1"] != 0)
        expect = np.where(r["p_v1"] > 0, sc.limits.u_min, sc.limits.u_max)
        expect = np.where((states[:, 1] >= 20.0) & (expect > 0), 0.0, expect)
        assert np.all(r["u"][safe] == expect[safe])


def plan_steps(res, s1_targets, lim):
    """The steps of a recorded decision-1/2 trip on which the plan was active (mode desired or
    safety), as arrays: state, u, mode, V at the state, and the step u_d would be held for: the
    recorded step, cut at the CAV's own zone entry or exit under u_d (exact.time_to_cover).
    Steps that end on a CAV event are left out (there the recorded step may be the one under
    u*, not the one under u_d)."""
    tr = res["trajectory"]
    cav_events = np.array([t for t in (res["t1_in"][0], res["t1_out"][0]) if np.isfinite(t)])
    t_next = tr[1:, 0]
    keep = np.isin(tr[:-1, 8], (0, 1))
    if cav_events.size:
        keep &= np.abs(t_next[:, None] - cav_events[None, :]).min(axis=1) > 1e-12
    rows = tr[:-1][keep]
    x = rows[:, [1, 2, 4, 5]]
    step = (t_next - tr[:-1, 0])[keep]
    u_d = desired_and_extremes(x[:, 1], x[:, 3], lim)[0]
    for target in s1_targets:
        for a in np.unique(u_d):  # time_to_cover takes one acceleration at a time
            m = (x[:, 0] < target) & (u_d == a)
            cut = exact.time_to_cover(target - x[m, 0], x[m, 1], a, lim.v_max)
            step[m] = np.minimum(step[m], cut)
    return x, rows[:, 3], rows[:, 8].astype(int), rows[:, 9], step


@pytest.mark.parametrize("human", ["random", "worst"])
def test_lookahead_rule_holds_on_every_step(tables, human):
    """The shipped rule, re-checked from recorded trajectories: on every step of a decision-1/2
    plan the CAV drives u_d exactly where V_i(x) < th and V_i(x_next) < th for both extreme
    human inputs, x_next after the step u_d would be held for (closed-form kinematics), V by
    interp.multilinear; elsewhere u = argmin_u p_v1 u (p_v1 from interp.node_gradient). So u_d
    is never held into V_i >= th, whatever the human does within its bounds over the step."""
    sc = tables.scenario
    lim = sc.limits
    th = sc.control.threshold
    grid = tables.grid
    starts = random_starts(400, 22)
    res = simulate_states(tables, starts, SimSettings(human=human), seeds=np.arange(400))
    picked = np.flatnonzero(res["plan"] < 3)[:40]
    assert (res["plan"][picked] == 1).any() and (res["plan"][picked] == 2).any()
    p_v1 = {g: node_gradient(tables.value[g], grid)[1] for g in (0, 1)}
    targets = (sc.zone.s1_enter + 1e-6, sc.zone.s1_exit)  # the CAV's entry and exit events
    n_desired = n_safety = n_switched = 0
    for i in picked:
        r = simulate_states(tables, starts[i:i + 1], SimSettings(human=human, seed=i),
                            record=True)
        g = int(r["plan"][0]) - 1
        x, u, mode, val, step = plan_steps(r, targets, lim)
        u_d, d_lo, d_hi = desired_and_extremes(x[:, 1], x[:, 3], lim)
        end = worst_end_value(tables.value[g], grid, x, u_d, d_lo, d_hi, step, lim.v_max)
        margin = np.maximum(val, end) - th
        clear = np.abs(margin) > 1e-9
        desired = clear & (margin < 0)
        safety = clear & (margin > 0)
        assert np.all(mode[desired] == 0) and np.all(u[desired] == u_d[desired])
        assert np.all(mode[safety] == 1)
        p1 = multilinear(p_v1[g], *_cell_of(grid, x))
        lo_u = np.where(x[:, 1] <= 0, 0.0, lim.u_min)
        hi_u = np.where(x[:, 1] >= lim.v_max, 0.0, lim.u_max)
        firm = safety & (np.abs(p1) > 1e-6)
        assert np.all(u[firm] == np.where(p1 > 0, lo_u, hi_u)[firm])
        n_desired += int(desired.sum())
        n_safety += int(safety.sum())
        n_switched += int((safety & (val < th)).sum())  # switched by the look-ahead alone
    assert n_desired > 100 and n_safety > 10 and n_switched > 0


def test_decision_equals_decide(tables, paper25_store):
    states = random_starts(300, 3)
    res = simulate_states(tables, states, SimSettings())
    d = Decider(paper25_store).decide(states)
    assert np.array_equal(res["decision"], d.decision)
    np.testing.assert_array_equal(res["tw1"], d.tw1)
    np.testing.assert_array_equal(res["tw2"], d.tw2)


def test_random_human_is_seeded_bounded_and_dt_independent(tables):
    sc = tables.scenario
    accs = [random_segment(7, k, -1.0, 1.0, 0.5, 2.0) for k in range(200)]
    durs = np.array([a[0] for a in accs])
    vals = np.array([a[1] for a in accs])
    assert durs.min() >= 0.5 and durs.max() <= 2.0
    assert vals.min() >= -1.0 and vals.max() <= 1.0 and vals.std() > 0.4
    assert random_segment(7, 3, -1.0, 1.0, 0.5, 2.0) == accs[3]
    assert random_segment(8, 3, -1.0, 1.0, 0.5, 2.0) != accs[3]
    x = np.array([[0.0, 5.0, 0.0, 8.0]])
    a = simulate_states(tables, x, SimSettings(human="random", seed=11, dt=0.01), record=True)
    b = simulate_states(tables, x, SimSettings(human="random", seed=11, dt=0.01), record=True)
    c = simulate_states(tables, x, SimSettings(human="random", seed=11, dt=0.002), record=True)
    np.testing.assert_array_equal(a["trajectory"], b["trajectory"])
    tr = a["trajectory"]
    assert tr[:, 6].min() >= sc.limits.d_min - 1e-12 and tr[:, 6].max() <= sc.limits.d_max + 1e-12
    # the human's own clearing time does not depend on the controller step (switches are events)
    assert a["t2_out"][0] == pytest.approx(c["t2_out"][0], abs=1e-6)


# --------------------------------------------------------------------------------------------
# one trip, against hand computation

def test_lone_trips_have_zero_delay_and_exact_clear_times(tables):
    """A CAV far ahead of the human (decision 1, u = u_max): both clear at their closed-form
    earliest times, so both delays are 0 (DESIGN.md: never negative)."""
    x = np.array([[10.0, 15.0, 0.0, 2.0]])
    r = simulate_states(tables, x, SimSettings(human="worst"), record=True)
    assert r["decision"][0] == 1
    t1 = float(exact.earliest_clear_time(10.0, 15.0, 25.0, 3.0, 20.0))
    t2 = float(exact.earliest_clear_time(0.0, 2.0, 25.0, 1.0, 20.0))
    assert r["t1_out"][0] == pytest.approx(t1, abs=1e-9)
    assert r["t2_out"][0] == pytest.approx(t2, abs=1e-9)
    assert r["delay1"][0] == pytest.approx(0.0, abs=1e-9)
    assert r["delay2"][0] == pytest.approx(0.0, abs=1e-9)
    # events inside the step: the CAV enters at the exact closed-form time
    t_in = float(exact.time_to_cover(20.0 - 10.0, 15.0, 3.0, 20.0))
    assert r["t1_in"][0] == pytest.approx(t_in, abs=1e-6)


def test_red_light_human_stops_at_the_line_then_goes(tables):
    """Decision 3 outside the dilemma zone: the human brakes at v^2/(2 gap) to stop with its rear
    at s2_enter, waits until the CAV has cleared, then the light turns green."""
    sc = tables.scenario
    res = simulate_states(tables, random_starts(4000, 4), SimSettings(human="constant"))
    red = np.flatnonzero((res["decision"] == 3) & ~res["dilemma"])
    assert red.size > 10
    for i in red[:5]:
        x = res["x0"][i:i + 1]
        r = simulate_states(tables, x, SimSettings(human="constant"), record=True)
        tr = r["trajectory"]
        t, s2, d, sig = tr[:, 0], tr[:, 4], tr[:, 6], tr[:, 7]
        red_rows = sig == 2
        assert np.all(s2[red_rows] <= sc.zone.s2_enter + 1e-6)
        gap = sc.zone.s2_enter - x[0, 2]
        need = x[0, 3] ** 2 / (2 * gap) if gap > 0 else 0.0
        if x[0, 3] > 0 and gap > 0:
            assert -d[0] == pytest.approx(need, rel=1e-9)
        # green exactly when the CAV clears
        first_green = np.flatnonzero(sig == 1)[0]
        assert t[first_green] == pytest.approx(r["t1_out"][0], abs=1e-9)
        assert not r["violation"][0]


def test_occupancy_intervals_agree_with_the_trajectory(tables):
    """Re-derive each vehicle's entry and exit from the recorded states (piecewise-constant
    inputs, exact motion between rows) and compare with the reported intervals."""
    sc = tables.scenario
    for i, x in enumerate(random_starts(12, 5)):
        r = simulate_states(tables, x[None], SimSettings(human="random", seed=i), record=True)
        tr = r["trajectory"]
        for k, (s_col, a_col, lo, hi, key) in enumerate(((1, 3, sc.zone.s1_enter, sc.zone.s1_exit, "1"),
                                                          (4, 6, sc.zone.s2_enter, sc.zone.s2_exit, "2"))):
            _ = k
            s = tr[:, s_col]
            for target, name in ((lo + 1e-6, f"t{key}_in"), (hi, f"t{key}_out")):
                if s[0] >= target:
                    continue  # already there at the start
                j = np.flatnonzero(s >= target - 1e-9)
                if j.size == 0:
                    assert np.isnan(r[name][0])
                    continue
                j = j[0]
                t_cross = tr[j - 1, 0] + float(exact.time_to_cover(
                    target - tr[j - 1, s_col], tr[j - 1, s_col + 1], tr[j - 1, a_col], 20.0))
                assert r[name][0] == pytest.approx(t_cross, abs=1e-6)


def test_trajectory_obeys_bounds_and_dynamics(tables):
    sc = tables.scenario
    lim = sc.limits
    for human in ("worst", "constant", "random", "idm"):
        for x in random_starts(6, 6):
            r = simulate_states(tables, x[None], SimSettings(human=human, seed=3), record=True)
            tr = r["trajectory"]
            t, s1, v1, u, s2, v2, d, sig = (tr[:, k] for k in range(8))
            assert v1.min() >= 0 and v1.max() <= lim.v_max + 1e-12
            assert v2.min() >= 0 and v2.max() <= lim.v_max + 1e-12
            assert u.min() >= lim.u_min and u.max() <= lim.u_max
            green = sig == 1
            assert d[green].min() >= lim.d_min - 1e-12 and d[green].max() <= lim.d_max + 1e-12
            assert np.all(np.diff(t) > -1e-12) and np.all(np.diff(s1) >= -1e-12)
            # each row follows from the previous one by exact motion under the held inputs
            for j in range(1, min(len(t), 200)):
                h = t[j] - t[j - 1]
                a1 = advance_exact(s1[j - 1], v1[j - 1], u[j - 1], h, lim.v_max)
                a2 = advance_exact(s2[j - 1], v2[j - 1], d[j - 1], h, lim.v_max)
                assert a1[0] == pytest.approx(s1[j], abs=1e-6) and a1[1] == pytest.approx(v1[j], abs=1e-9)
                assert a2[0] == pytest.approx(s2[j], abs=1e-6) and a2[1] == pytest.approx(v2[j], abs=1e-9)


def test_states_before_the_control_zone_are_advanced_to_the_trigger(tables):
    """s1 < 0: the CAV drives u_max until it enters; the CHV keeps its speed meanwhile."""
    x = np.array([[-10.0, 5.0, 3.0, 4.0]])
    r = simulate_states(tables, x, SimSettings(human="constant"), record=True)
    t_enter = float(exact.time_to_cover(10.0, 5.0, 3.0, 20.0))
    assert r["t_trigger"][0] == pytest.approx(t_enter, abs=1e-12)
    xt = r["x_trigger"][0]
    assert xt[0] == pytest.approx(0.0, abs=1e-9)
    assert xt[1] == pytest.approx(5.0 + 3.0 * t_enter, abs=1e-9)
    assert xt[2] == pytest.approx(3.0 + 4.0 * t_enter, abs=1e-9)
    assert xt[3] == 4.0
    # the delay reference is the given state at t = 0
    assert r["clear1_ref"][0] == pytest.approx(float(exact.earliest_clear_time(-10, 5, 25, 3, 20)))


# --------------------------------------------------------------------------------------------
# safety verification

@pytest.mark.parametrize("human", ["worst", "random", "idm", "constant"])
def test_no_violation_outside_the_dilemma_zone(tables_th, human):
    """Property of the shipped defaults (look-ahead rule, envelope lookup rule) on a store
    certified for them at the paper's th = -0.2 m: over random starts (and random humans) that
    the certification never saw (another distribution: positions inside the control zone, the
    IDM and constant humans besides), no violation where decision 1 or 2 was made, nor where
    decision 3 was made outside the dilemma zone."""
    assert SimSettings().lookahead  # the default is what is verified here
    x = random_starts(20_000, 10)
    res = simulate_states(tables_th, x, SimSettings(human=human), seeds=np.arange(x.shape[0]))
    s = summarize(res, tables_th.scenario, tables_th.grid, 0.01)
    assert s["trips"] == 20_000
    assert s["violations_where_guaranteed"] == 0, s["by_category"]
    assert {"decision 1", "decision 2", "red, outside the dilemma zone"} <= set(s["by_category"])


def test_worst_case_human_reaches_the_goal_within_tw(tables_th):
    """Under decisions 1 and 2 the worst-case human lets the plan reach its goal within
    Tw + tolerance; the only late goals are at states the numerical tube holds and the exact one
    does not (solver error at the goal-2 stopping boundary, told apart by the closed form: there
    the worst-case human comes to rest before clearing, then drives off)."""
    sc = tables_th.scenario
    x = random_starts(20_000, 11)
    res = simulate_states(tables_th, x, SimSettings(human="worst"))
    lrc = res["plan"] < 3
    tol = tw_tolerance(0.01)
    reached = res["goal"] == res["planned_goal"]
    elapsed = res["t_goal"] - res["t_trigger"]
    on_time = reached & (elapsed <= res["tw_planned"] + tol)
    te = np.where(res["planned_goal"] == 1, exact.time_window(sc, 1, *x.T),
                  exact.time_window(sc, 2, *x.T))
    late = lrc & ~on_time
    assert np.all(~np.isfinite(te[late]))
    assert late.sum() <= 0.001 * lrc.sum()
    # no admissible human makes the goal come later than the exact window, and the worst case
    # from the value's gradient realises it (d*_i is the extremal input) on nearly every start
    ok = lrc & on_time & np.isfinite(te)
    assert np.all(elapsed[ok] <= te[ok] + 1e-6)
    assert np.mean(np.abs(elapsed[ok] - te[ok]) <= 1e-6) > 0.95


def test_unsafe_plan_is_caught(tables_th):
    """The CAV ignoring the value function (u_d always) under decision 2 runs into the human:
    the checker must report those violations."""
    x = random_starts(5000, 12)
    res = simulate_states(tables_th, x, SimSettings(human="worst", cav="desired"))
    d2 = res["plan"] == 2
    assert d2.sum() > 500
    assert res["violation"][d2].mean() > 0.2
    s = summarize(res, tables_th.scenario, tables_th.grid, 0.01)
    assert s["violations_where_guaranteed"] == int(res["violation"][d2].sum()) > 100
    # the same starts with the plan: none
    planned = simulate_states(tables_th, x, SimSettings(human="worst"))
    assert not planned["violation"][d2].any()


def test_literal_rule_is_caught_where_the_lookahead_holds(tables_lit):
    """The paper's literal rule (no look-ahead: u_d held for a whole step whenever V_i(x) < th)
    on the certified store at th = -0.1 m, where the look-ahead rule holds: the checker reports
    decision-2 trips that touch the conflict zone (3 of these 20,000; at the certified -0.2 m
    none: the certificate's goal-2 margin, 0.355 m, is a threshold margin of its own). Every
    such start is inside the exact goal-2 tube (a safe plan exists) with a short overlap: the sampled controller
    switching one step late, not a wrong decision. Decision 1 never fails (its u* is u_max, the
    same as u_d). The look-ahead rule from the same starts: none."""
    sc = tables_lit.scenario
    x = random_starts(20_000, 13)
    res = simulate_states(tables_lit, x, SimSettings(human="worst", lookahead=False))
    bad = res["violation"] & (res["plan"] < 3)
    assert bad.sum() > 0
    s = summarize(res, sc, tables_lit.grid, 0.01)
    assert s["violations_where_guaranteed"] == int(bad.sum())
    assert not (bad & (res["plan"] == 1)).any()
    assert np.all(np.isfinite(exact.time_window(sc, 2, *x[bad].T)))
    overlap = np.minimum(res["t1_out"], res["t2_out"]) - np.maximum(res["t1_in"], res["t2_in"])
    assert np.all(overlap[bad] < 0.3)
    ahead = simulate_states(tables_lit, x, SimSettings(human="worst"))
    assert not (ahead["violation"] & (ahead["plan"] < 3)).any()


def test_dilemma_zone_is_reported_not_hidden(tables):
    x = random_starts(20_000, 14)
    res = simulate_states(tables, x, SimSettings(human="constant"))
    s = summarize(res, tables.scenario, tables.grid, 0.01)
    dz = s["dilemma_starts"]
    assert dz["trips"] > 0
    assert dz["violations"] == s["by_category"]["red, in the dilemma zone"]["violations"]
    assert dz["violations"] > 0  # a human that cannot stop runs into the CAV's path


# --------------------------------------------------------------------------------------------
# CLI

def test_cli_single_json_and_plot(paper25_store, tmp_path):
    png = tmp_path / "trip.png"
    traj = tmp_path / "trajectory.csv"  # trip.csv is the plot's data file
    r = runner.invoke(app, ["simulate", str(paper25_store.path), "--state", "0,10,2,15",
                            "--plot", str(png), "--trajectory", str(traj), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["trip"]["decision"] == 2
    assert doc["trajectory"]["columns"][:7] == ["t", "s1", "v1", "u", "s2", "v2", "d"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.with_suffix(".csv").is_file() and png.with_suffix(".json").is_file()
    assert traj.read_text().splitlines()[0].startswith("t,s1,v1,u,s2,v2,d,signal,decision")


def test_cli_samples_and_grid(paper25_store, tmp_path):
    r = runner.invoke(app, ["simulate", str(paper25_store.path), "--state", "0,10,2,12",
                            "--samples", "50", "--seed", "3", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["summary"]["trips"] == 50 and len(doc["trips"]) == 50
    assert [t["seed"] for t in doc["trips"]] == list(range(3, 53))
    out = tmp_path / "grid.csv"
    r = runner.invoke(app, ["simulate", str(paper25_store.path), "--grid",
                            "s1=0:10:3,v1=5:15:3,s2=0,v2=0:20:5", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["summary"]["trips"] == 45
    assert len(out.read_text().splitlines()) == 46


def test_cli_lookahead_flag(paper25_store):
    """--no-lookahead selects the paper's literal rule, reported in the settings; the default is
    the look-ahead. From the paper's decision-2 start both stay clear of the conflict, and the
    look-ahead rule stops driving u_d no later than the literal one."""
    docs = {}
    for flag in ([], ["--no-lookahead"]):
        r = runner.invoke(app, ["simulate", str(paper25_store.path), "--state", "0,10,2,15",
                                "--json", *flag])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)
        docs[doc["settings"]["lookahead"]] = doc
    assert set(docs) == {True, False}
    first_safety = {}
    for k, doc in docs.items():
        assert doc["trip"]["decision"] == 2 and not doc["trip"]["violation"]
        cols = doc["trajectory"]["columns"]
        modes = [row[cols.index("cav_mode")] for row in doc["trajectory"]["rows"]]
        first_safety[k] = modes.index("safety")
    assert first_safety[True] <= first_safety[False]
    r = runner.invoke(app, ["compare-fcfs", str(paper25_store.path), "--at", "s1=0,v1=10,s2=2",
                            "--sweep", "v2=10:20:3", "--no-lookahead", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout.splitlines()[-1])  # JSON lines: the points, then the summary
    assert summary["kind"] == "comparison-summary" and summary["settings"]["lookahead"] is False


@pytest.mark.parametrize("args, needle", [
    (["--state", "0,10,40,5"], "s2 = 40"),
    (["--state", "0,-1,2,5"], "v1 = -1"),
    (["--state", "0,10,2"], "expected 4"),
    (["--state", "0,10,2,5", "--dt", "0"], "--dt"),
    (["--state", "0,10,2,5", "--dt", "-0.1"], "--dt"),
    (["--state", "0,10,2,5", "--human", "alien"], "alien"),
    (["--state", "0,10,2,5", "--samples", "0"], "--samples"),
    (["--state", "0,10,2,5", "--samples", "5", "--human", "worst"], "deterministic"),
    (["--grid", "s1=0:10:1,v1=0,s2=0,v2=0"], "N >= 2"),
    (["--grid", "s1=0:10:3,v1=0,s2=0"], "missing v2"),
    (["--grid", "q=0,s1=0,v1=0,s2=0,v2=0"], "'q'"),
    ([], "exactly one of"),
    (["--state", "0,10,2,5", "--plot", "x.jpg"], ".png"),
])
def test_cli_bad_input_exits_2(paper25_store, args, needle):
    r = runner.invoke(app, ["simulate", str(paper25_store.path), *args])
    assert r.exit_code == 2, r.output
    assert needle in r.output


def test_cli_missing_store_exits_3(tmp_path):
    r = runner.invoke(app, ["simulate", str(tmp_path / "none.zarr"), "--state", "0,10,2,5"])
    assert r.exit_code == 3
    assert "no such store" in r.output


def test_cli_names_the_compiling_of_a_first_run(paper25_store, monkeypatch):
    """A run that compiled the simulation kernels (a cold Numba cache: about 10 s) says so on
    standard error; a warm run says nothing about it."""
    from contextlib import contextmanager

    import brtcli.jit_time

    args = ["simulate", str(paper25_store.path), "--state", "0,10,2,15"]
    warm = runner.invoke(app, args)
    assert warm.exit_code == 0 and "Numba compiling" not in warm.stderr

    @contextmanager
    def compiled_for_2_5_s():
        yield [2.5]

    monkeypatch.setattr(brtcli.jit_time, "compile_seconds", compiled_for_2_5_s)
    cold = runner.invoke(app, args)
    assert cold.exit_code == 0
    assert "note: 2.5 s of this run was Numba compiling the simulation kernels" in cold.stderr
    assert cold.stdout == warm.stdout  # the same trip
