"""The traffic simulation: arrivals, the passing order, pair decisions, and the run loop.

``Intersection`` holds the state (the per-vehicle tables of ``kernel``, the lanes, the passing
order) and the decision logic that runs between kernel calls:

* **join** (a vehicle reaches the join point, upstream where any human can still stop at red):
  it is appended to the passing order, or placed right behind its lane leader when that leader
  may go (platoon extension; only while nobody on the other approach has waited longer than
  ``max_green`` and every vehicle it would pass can still yield). Then the per-approach signal
  is made consistent with the order (``_resolve_cuts``).
* **head pair** (reachability policies): when the first two vehicles of the order are a CAV and a
  CHV on different approaches, both in the control zone (s >= 0) and neither in the conflict
  zone, their pair is decided once from the stored tubes (``pairs.decide_pair``) and the order,
  the CAV's plan and the permissions follow the decision.

``simulate`` runs a whole traffic spec; ``Intersection.inject`` places given vehicles for tests
and for the two-vehicle case. docs/traffic.md has the design and the safety argument.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from brtcli.model.exact import earliest_clear_time
from brtcli.simulation.params import YIELD_MARGIN_S
from brtcli.traffic import kernel as K
from brtcli.traffic.pairs import decide_pair
from brtcli.traffic.spec import HUMAN_MODELS, TrafficSpec, check_against_scenario

POLICY_CODES = {"paper": K.POL_PAPER, "min-delay": K.POL_MINDELAY, "fcfs": K.POL_FCFS,
                "fixed-time": K.POL_FIXED, "actuated": K.POL_ACTUATED}
TIMED = ("fixed-time", "actuated")  # a signal for every vehicle: no passing order, no pairs
JOIN_MARGIN = 5.0  # m: the join point lies this far before the last point a human can stop from v_max
DONE_AFTER_EXIT = 60.0  # m past the zone exit where a vehicle leaves the simulation
HOLD_MIN, HOLD_MAX = 0.5, 2.0  # s, random human: hold of one acceleration (as simulate)


def poisson_arrivals(demand: float, duration: float, cav_share: float, seed: int,
                     approach: int) -> tuple[np.ndarray, np.ndarray]:
    """Arrival times (s) in [0, duration) of a Poisson stream of ``demand`` veh/h and the kind of
    each vehicle (0 CAV with probability cav_share, else 1 CHV); one independent stream per
    (seed, approach)."""
    rng = np.random.default_rng([int(seed), int(approach), 7])
    if demand <= 0:
        return np.empty(0), np.empty(0, dtype=np.int64)
    rate = demand / 3600.0
    n_guess = int(rate * duration + 10 * np.sqrt(rate * duration + 1) + 10)
    gaps = rng.exponential(1.0 / rate, size=n_guess)
    t = np.cumsum(gaps)
    while t[-1] < duration:
        more = np.cumsum(rng.exponential(1.0 / rate, size=n_guess)) + t[-1]
        t = np.concatenate([t, more])
    t = t[t < duration]
    kind = np.where(rng.random(t.size) < cav_share, K.CAV, K.CHV).astype(np.int64)
    return t, kind


@dataclass
class Stats:
    decisions: dict = field(default_factory=lambda: {"1": 0, "2": 0, "3": 0})
    downgraded: int = 0  # decision 1 refused: the CAV's lane is not free enough
    extensions: int = 0
    cuts: int = 0
    holds: int = 0  # due cuts resolved by the max-green rule (the other approach moved behind)
    plans_ended: int = 0  # pair plans ended because a phase cut reversed the pair's order
    pair_log: list = field(default_factory=list)


class Intersection:
    """State and decision logic of one run (one store, one spec, one policy)."""

    def __init__(self, tables, spec: TrafficSpec, policy: str, n_capacity: int,
                 lookahead: bool = True):
        if policy not in POLICY_CODES:
            raise ValueError(f"unknown policy {policy!r}")
        sc = tables.scenario
        check_against_scenario(spec, sc)
        self.tables, self.spec, self.policy, self.sc = tables, spec, policy, sc
        self.timed = policy in TIMED
        z, lim = sc.zone, sc.limits
        s_stop = lim.v_max ** 2 / (2 * sc.control.red_decel_max)
        self.s_join = min(z.s1_enter - s_stop - JOIN_MARGIN, -1.0)
        self.s_spawn = min(-spec.upstream, self.s_join - 10.0)
        P = np.zeros(K.N_P)
        P[K.P_S_ENTER], P[K.P_S_EXIT], P[K.P_V_MAX] = z.s1_enter, z.s1_exit, lim.v_max
        P[K.P_U_MIN], P[K.P_U_MAX], P[K.P_D_MIN], P[K.P_D_MAX] = lim.u_min, lim.u_max, lim.d_min, lim.d_max
        P[K.P_TH], P[K.P_RED_MAX], P[K.P_DT] = sc.control.threshold, sc.control.red_decel_max, spec.dt
        P[K.P_LEN], P[K.P_GAP], P[K.P_BMAX], P[K.P_HCAV] = spec.length, spec.min_gap, spec.max_decel, spec.cav_headway
        P[K.P_IDM_T], P[K.P_IDM_S0], P[K.P_IDM_B], P[K.P_IDM_DELTA] = (
            spec.idm_headway, spec.idm_gap, spec.idm_decel, spec.idm_delta)
        P[K.P_BCOMF], P[K.P_S_SPAWN], P[K.P_S_JOIN] = spec.cav_comfort_decel, self.s_spawn, self.s_join
        P[K.P_S_DONE], P[K.P_V_ENTRY] = z.s1_exit + DONE_AFTER_EXIT, spec.entry_speed
        P[K.P_POLICY], P[K.P_HUMAN] = POLICY_CODES[policy], HUMAN_MODELS.index(spec.human)
        P[K.P_FIX_G], P[K.P_FIX_Y], P[K.P_FIX_R] = spec.fixed_green, spec.fixed_yellow, spec.fixed_all_red
        P[K.P_LOOKAHEAD], P[K.P_HOLD_MIN], P[K.P_HOLD_MAX] = float(lookahead), HOLD_MIN, HOLD_MAX
        P[K.P_YIELD_MARGIN] = YIELD_MARGIN_S
        P[K.P_ACT_MIN], P[K.P_ACT_MAX] = spec.actuated_min_green, spec.actuated_max_green
        P[K.P_ACT_PASS], P[K.P_S_DET] = spec.actuated_passage, z.s1_enter - spec.actuated_detector
        self.P = P
        n = max(int(n_capacity), 1)
        self.F = np.full((n, K.N_F), np.nan)
        self.IV = np.zeros((n, K.N_I), dtype=np.int64)
        self.IV[:, K.I_PARTNER] = -1
        self.IV[:, K.I_DECIDED] = -1
        self.lanes = np.full((2, n), -1, dtype=np.int64)
        self.lane_n = np.zeros(2, dtype=np.int64)
        self.C = np.zeros(K.N_C, dtype=np.int64)
        self.C[K.C_CUTSTEP] = -1
        self.C[K.C_SIG0], self.C[K.C_SIG1] = -1, -1
        self.order = np.full(n, -1, dtype=np.int64)
        self.tvec = np.zeros(K.N_T)  # now; actuated phase start, last detection; signal changes
        self.n = 0
        self.stats = Stats()
        self.s_hi = float(tables.grid.hi[0])
        self._acc = np.zeros(n)  # kernel outputs of a dry step (control_inputs)
        self._sig = np.ones(2, dtype=np.int64)

    # ---- vehicles
    def add_arrivals(self, times, kinds, approach: int, seed: int) -> None:
        """Queue arrivals (times ascending) on an approach; they appear at the spawn point."""
        for t, k in zip(times, kinds, strict=True):
            i = self._new(approach, int(k), float(t), seed)
            self.IV[i, K.I_STATUS] = K.WAITING

    def _new(self, approach: int, kind: int, t_arr: float, seed: int) -> int:
        i = self.n
        if i >= self.F.shape[0]:
            raise ValueError("vehicle capacity exceeded")
        self.n += 1
        self.IV[i, K.I_APPR], self.IV[i, K.I_KIND] = approach, kind
        self.IV[i, K.I_SEED] = (int(seed) * 1_000_003 + i) % (2**62)
        self.F[i, K.F_TARR] = t_arr
        self.lanes[approach, self.lane_n[approach]] = i
        self.lane_n[approach] += 1
        return i

    def inject(self, approach: int, kind: int, s: float, v: float, seed: int = 0) -> int:
        """Place a vehicle at (s, v) now (tests, the two-vehicle case); vehicles of one approach
        must be injected from the front backwards."""
        t = float(self.tvec[0])
        i = self._new(approach, kind, t, seed)
        F, IV = self.F, self.IV
        F[i, K.F_S], F[i, K.F_V], F[i, K.F_S0], F[i, K.F_V0] = s, v, s, v
        F[i, K.F_TSPAWN], F[i, K.F_MINGAP] = t, np.inf
        IV[i, K.I_STATUS] = K.ACTIVE
        if s >= self.s_join:
            IV[i, K.I_JOINED] = 1
            F[i, K.F_TJOIN] = t
        if s >= 0:
            IV[i, K.I_TRIG] = 2
            F[i, K.F_TTRIG] = t
        if self.spec.human == "random":
            from brtcli.simulation.humans import random_segment
            dur, acc = random_segment(int(IV[i, K.I_SEED]), 0, self.sc.limits.d_min,
                                      self.sc.limits.d_max, HOLD_MIN, HOLD_MAX)
            F[i, K.F_SEGEND], F[i, K.F_SEGACC] = t + dur, acc
        self.C[K.C_NEXT0 + approach] = self.lane_n[approach]
        return i

    # ---- the order
    def order_list(self) -> list[int]:
        return self.order[: self.C[K.C_NORDER]].tolist()

    def _set_order(self, ids: list[int]) -> None:
        self.order[: len(ids)] = ids
        self.C[K.C_NORDER] = len(ids)
        self._end_reversed_plans(ids)
        K.compute_go(self.F, self.IV, self.order, self.C[K.C_NORDER])

    def _end_reversed_plans(self, ids: list[int]) -> None:
        """End every pair plan whose passing order the order no longer has (a phase cut moved a
        decision-2 CHV behind its CAV): a CAV's plan may make it wait only for a vehicle before
        it in the order, never for one after it (liveness, docs/traffic.md section 3a). The
        pair then runs as decision 3 (CAV first, CHV red), safe because a cut moves only a human
        who can still stop at its line."""
        IV = self.IV
        pos = {i: k for k, i in enumerate(ids)}
        for k, i in enumerate(ids):
            if IV[i, K.I_KIND] != K.CAV or IV[i, K.I_PGOAL] == 0:
                continue
            j = int(IV[i, K.I_PARTNER])
            if j < 0 or IV[i, K.I_OUT] == 1 or IV[j, K.I_OUT] == 1 or j not in pos:
                continue
            cav_first = k < pos[j]
            if cav_first == (IV[i, K.I_PGOAL] == 1):
                continue
            for v in (i, j):
                IV[v, K.I_PARTNER], IV[v, K.I_PGOAL], IV[v, K.I_PLAN] = -1, 0, 0
            IV[i, K.I_PERM] = 0
            self.stats.plans_ended += 1
            for e in reversed(self.stats.pair_log):
                if e["cav"] == i and e["chv"] == j:
                    e["ended_t"], e["realised"] = float(self.tvec[0]), 3
                    break

    def _lane_pred(self, i: int) -> int:
        a = int(self.IV[i, K.I_APPR])
        ids = self.lanes[a, : self.lane_n[a]]
        k = int(np.nonzero(ids == i)[0][0])
        return int(ids[k - 1]) if k > 0 else -1

    def _stoppable(self, i: int, decel: float) -> bool:
        return bool(K.can_stop_at_line(self.F[i, K.F_S], self.F[i, K.F_V],
                                       self.sc.zone.s1_enter, decel))

    def _cav_brake(self, j: int) -> float:
        """Braking (m/s^2) with which a CAV asked to yield must still stop at its line: |u_min|
        less the distance of one step at its speed (the guard acts from the next step)."""
        v = self.F[j, K.F_V]
        b = -self.sc.limits.u_min
        room = self.sc.zone.s1_enter - self.F[j, K.F_S] - v * self.spec.dt
        return b if room > 0 and v * v / (2 * room) <= b else 0.0

    def on_join(self, n: int) -> None:
        IV, F = self.IV, self.F
        order = self.order_list()
        K.compute_go(F, IV, self.order, self.C[K.C_NORDER])
        pos = len(order)
        p = self._lane_pred(n)
        if not self.timed and p >= 0 and p in order and IV[p, K.I_GO] == 1:
            k = order.index(p)
            after = order[k + 1:]
            t = float(self.tvec[0])
            ok = bool(after)
            for j in after:
                if IV[j, K.I_APPR] == IV[n, K.I_APPR] or IV[j, K.I_IN] == 1:
                    ok = False
                elif IV[j, K.I_KIND] == K.CHV and IV[j, K.I_GO] == 1:
                    ok = False
                elif IV[j, K.I_KIND] == K.CAV and not self._stoppable(j, self._cav_brake(j)):
                    ok = False
                if t - F[j, K.F_TJOIN] > self.spec.max_green:
                    ok = False
            if ok:
                pos = k + 1
                self.stats.extensions += 1
        order.insert(pos, n)
        IV[n, K.I_JOINED] = 2
        if np.isnan(F[n, K.F_TJOIN]):
            F[n, K.F_TJOIN] = float(self.tvec[0])
        self._set_order(order)
        if not self.timed:
            self._resolve_cuts()

    def _resolve_cuts(self) -> None:
        """Make the per-approach signal consistent with the order: where a CHV of an approach
        must wait (red) while a CHV ahead of it on the same approach may go and could still stop
        at the red (``kernel.cut_index``), that one and every vehicle behind it on the approach
        move to the end of the order (a signal phase ends; the ones that cannot stop any more
        keep going). Max-green rule: if that CHV has waited longer than ``max_green`` since its
        join and none of the other approach's vehicles behind it has, and all of those can
        still yield, they move behind the approach's vehicles instead (the green is held for
        the long-waiting platoon; ``_holds_green``). Runs after every join and pair decision and
        whenever the kernel finds a cut due (a clearance can leave a CHV that may go facing
        red)."""
        IV = self.IV
        red_max, s_enter = self.sc.control.red_decel_max, self.sc.zone.s1_enter
        for _ in range(8):
            n = int(self.C[K.C_NORDER])
            for a in (0, 1):
                cut = K.cut_index(self.F, IV, self.order, n, a, s_enter, red_max)
                if cut >= 0:
                    break
            else:
                return
            order = self.order_list()
            own = [i for i in order[cut:] if IV[i, K.I_APPR] == a]
            other = [i for i in order[cut:] if IV[i, K.I_APPR] != a]
            if self._holds_green(order[cut], other):
                self._set_order(order[:cut] + own + other)
                self.stats.holds += 1
            else:
                self._set_order(order[:cut] + other + own)
                self.stats.cuts += 1

    def _holds_green(self, chv: int, other: list[int]) -> bool:
        """The max-green rule of a due cut: ``chv`` (the first CHV that would be cut) has
        waited longer than max_green since its join, no vehicle of ``other`` (the other
        approach's vehicles behind it in the order, all waiting for it) has, and each of them
        can still yield (a human that can stop at red_decel_max, a CAV that can stop with
        |u_min| after one more step, none in the zone or holding a permission)."""
        IV, F = self.IV, self.F
        t, g = float(self.tvec[0]), self.spec.max_green
        if not other or t - F[chv, K.F_TJOIN] <= g:
            return False
        red_max = self.sc.control.red_decel_max
        for j in other:
            if t - F[j, K.F_TJOIN] > g or IV[j, K.I_IN] == 1 or IV[j, K.I_PERM] == 1:
                return False
            decel = red_max if IV[j, K.I_KIND] == K.CHV else self._cav_brake(j)
            if not self._stoppable(j, decel):
                return False
        return True

    def on_head_pair(self) -> None:
        IV, F = self.IV, self.F
        order = self.order_list()
        h0, h1 = order[0], order[1]
        cav, chv = (h0, h1) if IV[h0, K.I_KIND] == K.CAV else (h1, h0)
        IV[h0, K.I_DECIDED], IV[h1, K.I_DECIDED] = h1, h0
        if self.policy == "fcfs":
            # FCFS keeps its order; only the worst-case human needs to know the pair's goal
            IV[chv, K.I_PARTNER] = cav
            IV[chv, K.I_PGOAL] = 1 if h0 == cav else 2
            return
        r = decide_pair(self.tables, F[cav, K.F_S], F[cav, K.F_V], F[chv, K.F_S], F[chv, K.F_V],
                        self.policy)
        d = r["decision"]
        self.stats.decisions[str(d)] += 1
        self.stats.pair_log.append({"t": float(self.tvec[0]), "cav": cav, "chv": chv, **r})
        if d == 1 and not self._lane_free(cav):
            self.stats.downgraded += 1
            return
        rest = order[2:]
        if d == 2:
            new = [chv, cav]
            IV[cav, K.I_PERM] = 0
        else:
            new = [cav, chv]
            IV[cav, K.I_PERM] = 1 if d == 1 else 0
        if d in (1, 2):
            IV[cav, K.I_PARTNER], IV[chv, K.I_PARTNER] = chv, cav
            IV[cav, K.I_PGOAL] = IV[chv, K.I_PGOAL] = d
            IV[cav, K.I_PLAN] = r["plan"]  # how the CAV drives it (min-delay: the timed yield...)
        self._set_order(new + rest)
        self._resolve_cuts()

    def _lane_free(self, cav: int) -> bool:
        """Decision 1 needs the CAV's own lane free: its leader (if any, already past the zone)
        at constant speed never binds the CAV's headway while the CAV, at full acceleration,
        clears the zone."""
        lead = self._lane_pred(cav)
        if lead < 0 or self.IV[lead, K.I_STATUS] != K.ACTIVE:
            return True
        lim, z, sp = self.sc.limits, self.sc.zone, self.spec
        s, v = self.F[cav, K.F_S], self.F[cav, K.F_V]
        sl, vl = self.F[lead, K.F_S], self.F[lead, K.F_V]
        t_clear = float(earliest_clear_time(s, v, z.s1_exit, lim.u_max, lim.v_max))
        ts = np.linspace(0.0, t_clear, 41)
        vv = np.minimum(v + lim.u_max * ts, lim.v_max)
        t_sat = max((lim.v_max - v) / lim.u_max, 0.0)
        ss = np.where(ts <= t_sat, s + v * ts + 0.5 * lim.u_max * ts**2,
                      s + v * t_sat + 0.5 * lim.u_max * t_sat**2 + lim.v_max * (ts - t_sat))
        gap = sl + vl * ts - sp.length - ss
        need = sp.min_gap + sp.cav_headway * vv + vv**2 / (2 * sp.max_decel) - vl**2 / (2 * sp.max_decel)
        return bool(np.all(gap >= need))

    # ---- running
    def run_until(self, t_stop: float) -> None:
        """Advance to t_stop, taking every decision that falls due on the way."""
        tab = self.tables
        while True:
            code = K.advance(self.F[: self.n], self.IV[: self.n], self.lanes, self.lane_n, self.C,
                             self.order, self.tvec, float(t_stop), tab.value, tab.p_v1, tab.p_v2,
                             tab.lo, tab.h, self.s_hi, self.P, False, self._acc, self._sig)
            if code == 0:
                return
            if code == 1:
                live = np.concatenate([self.lanes[a, self.C[K.C_HEAD0 + a]: self.C[K.C_NEXT0 + a]]
                                       for a in (0, 1)])
                pending = live[self.IV[live, K.I_JOINED] == 1].tolist()
                pending.sort(key=self._join_key)
                for i in pending:
                    self.on_join(i)
            elif code == 2:
                self.on_head_pair()
            else:
                self._resolve_cuts()

    def _join_key(self, i: int):
        """Joins in time order; simultaneous ones front first, then by constant-speed arrival
        at the conflict zone, then CAV first (the tie rule of ``simulation.fcfs``)."""
        s, v = self.F[i, K.F_S], self.F[i, K.F_V]
        gap = self.sc.zone.s1_enter - s
        arrive = 0.0 if gap <= 0 else (gap / v if v > 0 else np.inf)
        return (round(float(self.F[i, K.F_TJOIN]), 9), -round(float(s), 9), arrive,
                int(self.IV[i, K.I_KIND]), i)

    def all_done(self) -> bool:
        return bool(np.all(self.IV[: self.n, K.I_STATUS] == K.DONE))


def capacity_for(spec: TrafficSpec) -> int:
    lam = sum(spec.demand) / 3600.0 * spec.duration
    return int(lam + 10 * np.sqrt(lam + 1) + 64)


def simulate(tables, spec: TrafficSpec, policy: str, *, trace_window: float = 0.0,
             trace_every: float = 0.1, lookahead: bool = True) -> dict:
    """Run a traffic spec: arrivals over spec.duration, then drain until every vehicle has left
    or spec.drain has passed. Returns the Intersection and, with trace_window > 0, samples of
    every vehicle's (s, v) and the signals every trace_every s over [0, trace_window]."""
    arrivals = [poisson_arrivals(spec.demand[a], spec.duration, spec.cav_share, spec.seed, a)
                for a in (0, 1)]
    cap = sum(t.size for t, _ in arrivals) + 8
    x = Intersection(tables, spec, policy, cap, lookahead=lookahead)
    merged = sorted([(float(t), a, int(k)) for a in (0, 1) for t, k in zip(*arrivals[a], strict=True)])
    # ids in global arrival order, appended per lane in that order
    for t, a, k in merged:
        x.add_arrivals([t], [k], a, spec.seed)
    trace = []
    t_end = spec.duration + spec.drain
    if trace_window > 0:
        t = 0.0
        while t < min(trace_window, t_end) - 1e-9:
            t = min(t + trace_every, trace_window)
            x.run_until(t)
            trace.append(_snapshot(x))
    chunk = 60.0
    t = float(x.tvec[0])
    while t < t_end - 1e-9:
        t = min(t + chunk, t_end)
        x.run_until(t)
        if t >= spec.duration and x.all_done():
            break
    return {"intersection": x, "trace": trace}


PREPARE_DURATION = 30.0  # s of arrivals, and of drain at most, of the kernel-preparing run


def prepare_kernels(tables, spec: TrafficSpec, policy: str) -> float:
    """Compile (on first use) or load from Numba's cache the kernels a run of ``spec`` with
    ``policy`` calls, so that a run timed after it (its wall time, the simulated seconds per
    wall second) times the simulation alone; returns the seconds it took (s).

    It runs the same spec over PREPARE_DURATION s of arrivals, with a trace over its first
    second (the trace's snapshots call kernels of their own): the engine's one compiled
    ``advance`` takes the policy, the lookahead flag and the spec as run-time values, so the
    real run then compiles only the helpers that Python calls on rare events (a pair's
    decision, a phase cut), which ``timed_simulate`` takes out of the run's wall time (tested)."""
    t0 = time.perf_counter()
    short = spec.with_changes(duration=min(spec.duration, PREPARE_DURATION),
                              drain=min(spec.drain, PREPARE_DURATION))
    simulate(tables, short, policy, trace_window=1.0)
    return time.perf_counter() - t0


def timed_simulate(tables, spec: TrafficSpec, policy: str, *,
                   trace_window: float = 0.0) -> tuple[dict, float, float]:
    """``simulate``, with its wall time (s) less what Numba compiled during it (helpers of rare
    events that ``prepare_kernels`` cannot be sure to reach), and that compile time (s)."""
    from brtcli.jit_time import compile_seconds

    with compile_seconds() as compiling:
        t0 = time.perf_counter()
        r = simulate(tables, spec, policy, trace_window=trace_window)
        wall = time.perf_counter() - t0
    return r, wall - compiling[0], compiling[0]


def _snapshot(x: Intersection) -> dict:
    IV, F, n = x.IV, x.F, x.n
    act = np.nonzero(IV[:n, K.I_STATUS] == K.ACTIVE)[0]
    sig = np.ones(2, dtype=np.int64)
    if x.policy == "fixed-time":
        sig = np.array([K.fixed_time_signal(float(x.tvec[0]), a, x.P) for a in (0, 1)])
    elif x.policy == "actuated":  # the phase in force over the last step
        sig = np.array([K.actuated_signal(x.C, a) for a in (0, 1)])
    else:
        K.compute_go(F, IV, x.order, x.C[K.C_NORDER])
        K.approach_signals(F, IV, x.order, x.C[K.C_NORDER], sig)
    # the kernel's record: the signal each approach showed over the last step and the step
    # start at which it took that state (what the time-space diagram draws)
    shown = x.C[K.C_SIG0:K.C_SIG1 + 1].copy()
    since = x.tvec[K.T_SIG0:K.T_SIG1 + 1].copy()
    return {"t": float(x.tvec[0]), "ids": act.copy(), "s": F[act, K.F_S].copy(),
            "v": F[act, K.F_V].copy(), "signal": sig.copy(), "shown": shown, "since": since}
