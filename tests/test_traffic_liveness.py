"""brtcli traffic: liveness (no wait-for cycle lasts) and the signal bar of the time-space diagram.

Facts checked come from outside the engine's bookkeeping: the zone occupancies of every vehicle
(entry and exit times, overlaps), the Poisson counts of the arrivals, the clock of the
fixed-time signal and the timings of the actuated one (docs/traffic.md sections 3a and 4).
"""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from brtcli.online.control import load_tables
from brtcli.online.vocabulary import Plan
from brtcli.traffic import engine as E
from brtcli.traffic import kernel as K
from brtcli.traffic.engine import Intersection, poisson_arrivals, simulate
from brtcli.traffic.figures import SIGNAL_BAR_COLORS, _time_space_panels, signal_intervals
from brtcli.traffic.metrics import summarize, vehicle_table, violations

from .conftest import SCENARIOS

TRAFFIC = SCENARIOS / "traffic.yaml"
A1, A2 = 0, 1  # approaches (internal index)


@pytest.fixture(scope="module")
def tables(paper25_store):
    return load_tables(paper25_store)


@pytest.fixture(scope="module")
def spec():
    from brtcli.traffic.spec import load_traffic

    return load_traffic(TRAFFIC).with_changes(demand=[0.0, 0.0], duration=1.0)


def _joined(x: Intersection, order: list[int]) -> None:
    """Put injected vehicles in the passing order as if they had joined in that order."""
    for i in order:
        x.IV[i, K.I_JOINED] = 2
    x._set_order(order)


def _finish(x: Intersection, t_end: float) -> None:
    x.run_until(t_end)
    F = x.F[: x.n]
    assert np.all(np.isfinite(F[:, K.F_TOUT])), F[:, K.F_S]  # every vehicle cleared the zone
    assert violations(x, t_end) == []


def test_a_decision_2_reversed_by_a_phase_cut_does_not_deadlock(tables, spec, monkeypatch):
    """The recorded standoff (51^4 paper store, 600 veh/h, 50 % CAVs, seed 2): a CHV (approach 2)
    stopped at its line, the CAV of approach 1 stopped 1.31 m before its line, and a second CHV
    of approach 2 that joined behind the CAV. The tubes decide 2 for the head pair (CHV first:
    the decision the 51^4 store took there; the 25^4 test store decides 3 at these rest states,
    so the decision is imposed); the follower must wait for the CAV, so the phase cut moves the
    first CHV (who can stop: it stands at its line) behind the CAV and turns its light red. The
    CAV's decision-2 plan (yield to that CHV on V2) used to survive the cut: CHV and CAV then
    waited for each other to the end of the run. The plan now ends with the cut: the CAV
    drives first, then both humans, and nobody shares the zone."""
    x = Intersection(tables, spec, "paper", 8)
    chv = x.inject(A2, K.CHV, 20.0, 0.0)       # at its stop line, red
    follower = x.inject(A2, K.CHV, 12.0, 0.0)  # behind it
    cav = x.inject(A1, K.CAV, 18.69, 0.0)      # stopped just before its line
    _joined(x, [chv, cav, follower])  # the follower joined while the CHV was held by another CAV
    forced = []

    def decision_2(tables, s_cav, v_cav, s_chv, v_chv, policy="paper"):
        forced.append((s_cav, v_cav, s_chv, v_chv))
        return {"decision": 2, "plan": int(Plan.LRC2), "paper_decision": 2, "tw1": np.inf,
                "tw2": 8.0, "dilemma": False}

    monkeypatch.setattr(E, "decide_pair", decision_2)
    _finish(x, 60.0)
    F = x.F
    assert forced == [(18.69, 0.0, 20.0, 0.0)]  # the head pair was decided once
    assert x.stats.cuts >= 1 and x.stats.plans_ended == 1
    assert x.stats.pair_log[0]["realised"] == 3  # run as decision 3: CAV first, CHV red
    assert F[cav, K.F_TOUT] <= F[chv, K.F_TIN] + 1e-9
    assert F[chv, K.F_TIN] < F[follower, K.F_TIN]
    assert x.IV[chv, K.I_DILEMMA] == 0 and x.IV[follower, K.I_DILEMMA] == 0


@pytest.mark.parametrize("policy", ["paper", "fcfs"])
def test_a_clearance_that_leaves_a_chv_facing_red_is_cut_at_once(tables, spec, policy):
    """Order [X, A, Y, B]: X a CAV of approach 1 in the zone, A a CHV of approach 2 stopped at
    its line waiting for X, Y a CHV of approach 1 stopped at its line behind X, B a CHV of
    approach 2 behind A. When X clears, A may go but B may not (Y is before it), so approach 2
    stays red for A, and Y waits for A: no join or pair decision follows (no arrivals), so the
    phase cut must come from the clearance itself. Y goes first, then A and B."""
    x = Intersection(tables, spec, policy, 8)
    cav = x.inject(A1, K.CAV, 21.0, 6.0)
    x.IV[cav, K.I_IN], x.F[cav, K.F_TIN] = 1, 0.0  # already in the zone (no pair decision due)
    y = x.inject(A1, K.CHV, 12.0, 0.0)
    a = x.inject(A2, K.CHV, 20.0, 0.0)
    b = x.inject(A2, K.CHV, 12.0, 0.0)
    _joined(x, [cav, a, y, b])
    x._resolve_cuts()  # consistent now: A and B both wait for X
    assert x.order_list() == [cav, a, y, b]
    _finish(x, 90.0)
    F = x.F
    assert x.stats.cuts == 1
    assert F[y, K.F_TOUT] <= F[a, K.F_TIN] + 1e-9 and F[a, K.F_TIN] < F[b, K.F_TIN]


@pytest.mark.parametrize("other_waited", [5.0, 31.0])
def test_max_green_holds_the_green_for_a_long_waiting_platoon(tables, spec, other_waited):
    """Order [V, Z, W]: V a CHV of approach 1 at its line that joined 40 s ago and may go, Z a
    CHV of approach 2 that joined behind V, W a CHV of approach 1 behind Z (it must wait for
    Z): a cut is due at V. When Z has waited less than max_green (30 s), the max-green rule moves
    Z behind W (the platoon that has waited longer keeps the green); when Z too has waited more
    than max_green, V and W are cut behind Z. Either way everybody clears, in that order."""
    x = Intersection(tables, spec, "paper", 8)
    v = x.inject(A1, K.CHV, 20.0, 0.0)
    w = x.inject(A1, K.CHV, 8.0, 0.0)
    z = x.inject(A2, K.CHV, 10.0, 0.0)
    x.F[v, K.F_TJOIN], x.F[w, K.F_TJOIN], x.F[z, K.F_TJOIN] = -40.0, -36.0, -other_waited
    _joined(x, [v, z, w])
    x._resolve_cuts()
    hold = other_waited < spec.max_green
    assert x.order_list() == ([v, w, z] if hold else [z, v, w])
    assert (x.stats.holds, x.stats.cuts) == ((1, 0) if hold else (0, 1))
    _finish(x, 90.0)
    F = x.F
    first, second = ((v, w), (z,)) if hold else ((z,), (v, w))
    assert max(F[i, K.F_TOUT] for i in first) <= min(F[i, K.F_TIN] for i in second) + 1e-9


LIVENESS_RUNS = [(d, p, s) for d in (300.0, 600.0, 900.0) for p in (0.25, 0.5, 0.75)
                 for s in range(4)]


@pytest.mark.parametrize("policy", ["paper", "min-delay", "fcfs"])
def test_every_vehicle_finishes_below_capacity(tables, policy):
    """36 runs per policy (300-900 veh/h per approach, 25-75 % CAVs, 4 seeds, 300 s of arrivals
    and up to 600 s of drain, below the 25^4 intersection's capacity at these shares): every
    Poisson arrival is in the run and cleared the zone, and no two vehicles of different
    approaches shared the zone outside a dilemma event. Before the liveness fixes the paper
    policy left 12, 16 and 126 vehicles unfinished at 900 veh/h, 25 % CAVs, seeds 0, 2, 3."""
    from brtcli.traffic.spec import load_traffic

    base = load_traffic(TRAFFIC)
    for d, p, seed in LIVENESS_RUNS:
        sp = base.with_changes(duration=300.0, drain=600.0, demand=[d, d], cav_share=p, seed=seed)
        x = simulate(tables, sp, policy)["intersection"]
        n_arr = sum(poisson_arrivals(d, sp.duration, p, seed, a)[0].size for a in (0, 1))
        s = summarize(x)
        assert s["vehicles"]["arrived"] == n_arr == x.n
        assert s["vehicles"]["unfinished"] == 0, (d, p, seed)
        assert np.all(vehicle_table(x)["finished"])
        assert s["violations_outside_dilemma"] == 0, (d, p, seed)


# ---------------------------------------------------------------------------------------------
# the signal bar of the time-space diagram


def _drawn_changes(trace, x, approach):
    """(t, state) of every change of the drawn signal bar (from the figure's own artists)."""
    fig = Figure()
    axes = fig.subplots(2, 1)
    _time_space_panels(fig, axes, trace, x, x.sc.zone, "")
    colors = {v: k for k, v in SIGNAL_BAR_COLORS.items()}
    segs = [(ln.get_xdata()[0], ln.get_xdata()[1], colors[ln.get_color()])
            for ln in axes[approach].lines if ln.get_gid() == f"signal-{approach}"]
    segs.sort()
    for (_, t1, _), (t0, _, _) in zip(segs, segs[1:], strict=False):
        assert t1 == t0  # the bar is continuous
    return [(t0, st) for k, (t0, _, st) in enumerate(segs) if k > 0 and st != segs[k - 1][2]]


@pytest.fixture(scope="module")
def timed_runs(tables):
    from brtcli.traffic.spec import load_traffic

    sp = load_traffic(TRAFFIC).with_changes(duration=120.0, demand=[600.0, 600.0], seed=3)
    return {pol: simulate(tables, sp, pol, trace_window=120.0, trace_every=0.1)
            for pol in ("fixed-time", "actuated", "paper")}


def test_fixed_time_bar_changes_on_the_clock(timed_runs):
    """The fixed-time cycle (green 20 s, yellow 3 s, all-red 4 s per approach, approach 1 first)
    drawn at its clock times: each change at the first 0.01 s step start at or after the cycle
    boundary (the kernel's clock adds dt per step, so "at or after" is up to one step)."""
    r = timed_runs["fixed-time"]
    x, trace = r["intersection"], r["trace"]
    sp, dt = x.spec, x.spec.dt
    g, y, red = sp.fixed_green, sp.fixed_yellow, sp.fixed_all_red
    half = g + y + red
    for a in (0, 1):
        drawn = _drawn_changes(trace, x, a)
        assert len(drawn) >= 5
        t_last = trace[-1]["t"]
        want = []
        for k in range(int(t_last // (2 * half)) + 2):
            c0 = 2 * half * k + a * half
            want += [(c0, 1), (c0 + g, 2), (c0 + g + y, 0)]
        want = [(t, st) for t, st in want if 0 < t < t_last - 0.1]
        assert [st for _, st in drawn] == [st for _, st in want]
        lag = np.array([t for t, _ in drawn]) - np.array([t for t, _ in want])
        assert np.all(lag >= -1e-9) and np.all(lag <= dt + 1e-9), lag


@pytest.mark.parametrize("policy", ["actuated", "paper"])
def test_drawn_signal_changes_are_the_engines_change_times(timed_runs, policy):
    """The bar changes exactly where the engine changed the signal: for the actuated signal at
    the phase starts of its controller (a yellow lasts exactly fixed_yellow, to the step grid),
    for the order-based signal at the step starts the kernel recorded; and the drawn state over
    each sample interval is the one the kernel's record says was shown."""
    r = timed_runs[policy]
    x, trace = r["intersection"], r["trace"]
    n_changes = 0
    for a in (0, 1):
        drawn = _drawn_changes(trace, x, a)
        n_changes += len(drawn)
        recorded = sorted({(float(s["since"][a]), int(s["shown"][a])) for s in trace})
        recorded = [(t, st) for k, (t, st) in enumerate(recorded)
                    if k > 0 and st != recorded[k - 1][1]]
        assert drawn == recorded
        for snap in trace:  # the bar's state at each sample is the state shown over its last step
            t = snap["t"] - 0.5 * x.spec.dt
            st = [s for t0, t1, s in signal_intervals(trace, a) if t0 <= t < t1]
            assert st == [int(snap["shown"][a])]
        if policy == "actuated":
            # the record is the controller's phase in force over the last step
            assert all(int(s["shown"][a]) == int(s["signal"][a]) for s in trace)
            ivs = signal_intervals(trace, a)
            yellows = [t1 - t0 for k, (t0, t1, st) in enumerate(ivs)
                       if st == 2 and 0 < k < len(ivs) - 1]
            assert yellows and np.allclose(yellows, x.spec.fixed_yellow, atol=1e-6)
    assert n_changes >= 4
