"""The Numba kernel of the traffic simulation: spawning, signals, inputs, motion and events.

State lives in two per-vehicle tables (``F`` float64 and ``IV`` int64, columns below), per-lane
lists of vehicle ids in arrival order, and the passing order (an array of vehicle ids). The
kernel advances fixed steps of dt (inputs held over a step, exact motion inside it with speed
saturation) and returns to Python when a decision is due: a vehicle has reached the join point
(code 1), for the reachability policies the two first vehicles of the order form a CAV-CHV
pair that has not been decided yet (code 2), or a phase cut is due (code 3: a CHV that may go
faces red because a later CHV of its approach may not). The timed signals (fixed-time, actuated) are
computed here too. docs/traffic.md describes the model (section 8: what keeps it fast).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from brtcli.model.dynamics import advance_exact, input_range
from brtcli.model.kinematics import cover_time, stop_at_line_accel
from brtcli.online.vocabulary import PLAN_RULE, CavRule
from brtcli.simulation.humans import random_segment
from brtcli.traffic.pairs import cav_plan_input, worst_human

# ---- per-vehicle float columns
F_TARR, F_S, F_V, F_A, F_TSPAWN, F_TJOIN, F_TTRIG, F_TIN, F_TOUT, F_TDONE, F_MINGAP, \
    F_SEGEND, F_SEGACC, F_TDIL, F_S0, F_V0 = range(16)
N_F = 16
# ---- per-vehicle int columns
I_APPR, I_KIND, I_STATUS, I_JOINED, I_TRIG, I_IN, I_OUT, I_GO, I_PERM, I_PARTNER, I_PGOAL, \
    I_DILEMMA, I_SEGK, I_GAVEUP, I_SEED, I_DECIDED, I_RED, I_GO2, I_PLAN = range(19)
N_I = 19
CAV, CHV = 0, 1
# status
WAITING, ACTIVE, DONE = 0, 1, 2
# policies (kernel codes)
POL_PAPER, POL_MINDELAY, POL_FCFS, POL_FIXED, POL_ACTUATED = 0, 1, 2, 3, 4
# human models (kernel codes, the order of spec.HUMAN_MODELS)
H_IDM, H_WORST, H_RANDOM, H_CONSTANT = 0, 1, 2, 3
# ---- parameters
(P_S_ENTER, P_S_EXIT, P_V_MAX, P_U_MIN, P_U_MAX, P_D_MIN, P_D_MAX, P_TH, P_RED_MAX, P_DT,
 P_LEN, P_GAP, P_BMAX, P_HCAV, P_IDM_T, P_IDM_S0, P_IDM_B, P_IDM_DELTA, P_BCOMF, P_S_SPAWN,
 P_S_JOIN, P_S_DONE, P_V_ENTRY, P_POLICY, P_HUMAN, P_FIX_G, P_FIX_Y, P_FIX_R, P_LOOKAHEAD,
 P_HOLD_MIN, P_HOLD_MAX, P_YIELD_MARGIN, P_ACT_MIN, P_ACT_MAX, P_ACT_PASS, P_S_DET) = range(36)
N_P = 36
RULE_LRC = int(CavRule.LEAST_RESTRICTIVE)
EPS_S = 1e-6  # m: a rear bumper exactly on s_enter (a stop at the line) is not in the zone
# ---- counters (C_CUTSTEP: the step at which the kernel last asked for a phase cut; C_SIG0/1:
# the signal each approach showed over the last step, -1 before the first)
C_HEAD0, C_HEAD1, C_NEXT0, C_NEXT1, C_NORDER, C_STEPS, C_PH_APPR, C_PH_STATE, C_CUTSTEP, \
    C_SIG0, C_SIG1 = range(11)
N_C = 11
# ---- the time vector: now, the actuated signal's phase start and last detector occupancy, and
# the time (a step start) at which each approach's signal last changed
T_NOW, T_PHASE, T_DET, T_SIG0, T_SIG1 = range(5)
N_T = 5
# actuated signal phase states (of the approach C_PH_APPR; the other approach is red)
PH_GREEN, PH_YELLOW, PH_ALL_RED = 0, 1, 2


@njit(cache=True, inline="always")
def fixed_time_signal(t, appr, P):
    """Fixed-time signal of an approach at time t: 1 green, 2 yellow, 0 red. The cycle is
    green 1, yellow 1, all-red, green 2, yellow 2, all-red."""
    g, y, r = P[P_FIX_G], P[P_FIX_Y], P[P_FIX_R]
    half = g + y + r
    x = t % (2.0 * half)
    own = x if appr == 0 else (x - half) % (2.0 * half)
    if own < g:
        return 1
    if own < g + y:
        return 2
    return 0


@njit(cache=True, inline="always")
def actuated_signal(C, appr):
    """Actuated signal of an approach: 1 green, 2 yellow, 0 red (the other approach's phase,
    or the all-red clearance)."""
    if appr != C[C_PH_APPR]:
        return 0
    st = C[C_PH_STATE]
    return 1 if st == PH_GREEN else (2 if st == PH_YELLOW else 0)


@njit(cache=True, inline="always")
def _presence(F, IV, lanes, C, a, P):
    """The actuated signal's detection zone of approach a (from actuated_detector m before the
    stop line to the line) is occupied: the approach's first vehicle that has not entered the
    conflict zone has its front at or past the zone's start."""
    for k in range(C[C_HEAD0 + a], C[C_NEXT0 + a]):
        i = lanes[a, k]
        if IV[i, I_STATUS] != ACTIVE or IV[i, I_IN] == 1:
            continue
        return F[i, F_S] + P[P_LEN] >= P[P_S_DET]
    return False


@njit(cache=True, inline="always")
def actuated_update(F, IV, lanes, C, tvec, t, P):
    """Advance the gap-out actuated controller to time t (the start of a step), from the
    vehicles' positions. Each approach has a presence detector from actuated_detector m before
    its stop line to the line (``_presence``). The green of an approach lasts at least
    min_green; after that it ends (yellow, then all-red, then the other approach's green) when
    the other approach has a call (its detector is occupied) and either the green's detector has
    been free for the passage time (gap-out) or the green has lasted max_green (max-out).
    Without a call the green rests."""
    ga = C[C_PH_APPR]
    st = C[C_PH_STATE]
    elapsed = t - tvec[T_PHASE]
    eps = 1e-9
    if st == PH_GREEN:
        if _presence(F, IV, lanes, C, ga, P):
            tvec[T_DET] = t
        if (elapsed >= P[P_ACT_MIN] - eps and _presence(F, IV, lanes, C, 1 - ga, P)
                and (t - tvec[T_DET] >= P[P_ACT_PASS] - eps or elapsed >= P[P_ACT_MAX] - eps)):
            C[C_PH_STATE] = PH_YELLOW
            tvec[T_PHASE] = t
    elif st == PH_YELLOW:
        if elapsed >= P[P_FIX_Y] - eps:
            C[C_PH_STATE] = PH_ALL_RED
            tvec[T_PHASE] = t
    elif elapsed >= P[P_FIX_R] - eps:
        C[C_PH_APPR] = 1 - ga
        C[C_PH_STATE] = PH_GREEN
        tvec[T_PHASE] = t
        tvec[T_DET] = t


@njit(cache=True, inline="always")
def compute_go(F, IV, order, n_order):
    """I_GO of every vehicle of the order: 1 when every conflicting (other-approach) vehicle
    before it in the order has cleared the zone, or is a CAV holding a decision-1 permission.
    I_GO2: 1 when at most its decided pair partner is such a vehicle."""
    n0, n1, last0, last1 = 0, 0, -1, -1  # blocking vehicles of each approach so far
    for k in range(n_order):
        i = order[k]
        a = IV[i, I_APPR]
        nb, lb = (n1, last1) if a == 0 else (n0, last0)
        IV[i, I_GO] = 0 if nb > 0 else 1
        # I_GO2: the only vehicle it waits for is its decided pair partner (the tube's yield)
        IV[i, I_GO2] = 1 if (nb == 0 or (nb == 1 and lb == IV[i, I_PARTNER])) else 0
        if IV[i, I_OUT] == 0 and IV[i, I_PERM] == 0:
            if a == 0:
                n0 += 1
                last0 = i
            else:
                n1 += 1
                last1 = i


@njit(cache=True, inline="always")
def approach_signals(F, IV, order, n_order, sig):
    """sig[a] = 1 (green) when every joined CHV of approach a that has not entered the zone may
    go, else 0 (red). Call after compute_go."""
    sig[0] = 1
    sig[1] = 1
    for k in range(n_order):
        i = order[k]
        if IV[i, I_KIND] == CHV and IV[i, I_IN] == 0 and IV[i, I_GO] == 0:
            sig[IV[i, I_APPR]] = 0


@njit(cache=True, inline="always")
def can_stop_at_line(s, v, s_enter, decel):
    """A vehicle at (s, v) can stop its rear at s_enter (+ EPS_S: a rear on the line is not in
    the zone) with at most ``decel`` (m/s^2)."""
    gap = s_enter - s
    if v <= 0.0:
        return gap > -EPS_S
    return gap > 0.0 and v * v / (2.0 * gap) <= decel + 1e-9


@njit(cache=True, inline="always")
def cut_index(F, IV, order, n_order, a, s_enter, red_max):
    """Index in the order of the CHV at which approach a's signal must be cut, or -1: the first
    CHV of the approach that has not entered the zone, may go and can still stop at its line
    within red_max, found before the first such CHV that may not go (the per-approach signal
    cannot be green to one and red to the other). Call after compute_go."""
    cand = -1
    for k in range(n_order):
        i = order[k]
        if IV[i, I_APPR] != a or IV[i, I_KIND] != CHV or IV[i, I_IN] != 0:
            continue
        if IV[i, I_GO] == 0:
            return cand
        if cand < 0 and can_stop_at_line(F[i, F_S], F[i, F_V], s_enter, red_max):
            cand = k
    return -1


@njit(cache=True, inline="always")
def signal_conflict(IV, order, n_order, sig):
    """Some CHV that may go and has not entered the zone faces red (a later CHV of its approach
    may not go): a phase cut may be due. Call after approach_signals."""
    for k in range(n_order):
        i = order[k]
        if IV[i, I_KIND] == CHV and IV[i, I_IN] == 0 and IV[i, I_GO] == 1 and sig[IV[i, I_APPR]] == 0:
            return True
    return False


@njit(cache=True, inline="always")
def _safe_cap(s, v, s_lead, v_lead, P):
    """Largest acceleration over the coming step that keeps the stopping-distance invariant
    behind the leader's next state: s' + v'^2/2b + gap_min <= s_lead' - L + v_lead'^2/2b."""
    dt, b, L, g = P[P_DT], P[P_BMAX], P[P_LEN], P[P_GAP]
    rhs = s_lead - L - g + v_lead * v_lead / (2.0 * b)
    # f(x) = s + v dt + x dt^2/2 + (v + x dt)^2 / 2b, increasing in x where v + x dt >= 0
    qa = dt * dt / (2.0 * b)
    qb = dt * dt / 2.0 + v * dt / b
    qc = s + v * dt + v * v / (2.0 * b) - rhs
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return -b
    x = (-qb + math.sqrt(disc)) / (2.0 * qa)
    if v + x * dt < 0.0:
        # it stops within the step: the constant deceleration that stops it short of the point
        # gap_min behind the leader's next rear (the root above assumes it keeps moving)
        room = s_lead - L - g - s
        return -v * v / (2.0 * room) if room > 0.0 else -b
    if x < -b:
        return -b
    return x


@njit(cache=True, inline="always")
def _safe_cap_may_bind(acc, s, v, s_lead, v_lead, inv_2b, P):
    """False where ``_safe_cap`` certainly exceeds acc, so that min(acc, cap) is acc: acc keeps
    the invariant with 1e-6 m to spare and the vehicle does not stop inside the step. The cap
    is the larger root x of the invariant's quadratic f(x) = rhs; f is convex with slope
    f'(x) >= dt^2/2 where v + x dt >= 0, so the root lies at least 1e-6 m / f'(root) above
    acc, orders of magnitude beyond the root's rounding error (at most ~1e-10 m/s^2 at the
    scales of a lane). A cheap test (inv_2b = 1 / (2 max_decel); its rounding is far inside
    the margin) that saves the square root and five divisions."""
    dt = P[P_DT]
    v1 = v + acc * dt
    if v1 < 0.0:
        return True
    lhs = s + v * dt + 0.5 * acc * dt * dt + v1 * v1 * inv_2b + P[P_LEN] + P[P_GAP]
    return lhs > s_lead + v_lead * v_lead * inv_2b - 1e-6


@njit(cache=True, inline="always")
def _headway_cap(s, v, s_lead, P):
    """Largest CAV acceleration that keeps gap' >= gap_min + h v' at the end of the step."""
    dt, L, g, hh = P[P_DT], P[P_LEN], P[P_GAP], P[P_HCAV]
    return (s_lead - L - s - v * dt - g - hh * v) / (dt * dt / 2.0 + hh * dt)


@njit(cache=True, inline="always")
def _stop_guard(s, v, s_line, b, P):
    """Largest acceleration that keeps the vehicle able to stop with deceleration b before
    s_line at the end of the step (the yield guard of a CAV); -b when it no longer can."""
    dt = P[P_DT]
    qa = dt * dt / (2.0 * b)
    qb = dt * dt / 2.0 + v * dt / b
    qc = s + v * dt + v * v / (2.0 * b) - s_line
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return -b
    x = (-qb + math.sqrt(disc)) / (2.0 * qa)
    if v + x * dt < 0.0:
        # it stops within the step: the constant deceleration that stops it at the line
        room = s_line - s
        return -v * v / (2.0 * room) if room > 0.0 else -b
    return max(x, -b)


@njit(cache=True, inline="always")
def _clamp_state(s, v, s_hi, v_hi):
    return min(max(s, 0.0), s_hi), min(max(v, 0.0), v_hi)


@njit(cache=True, inline="always")
def _free_term(v, v_max, delta):
    """(v / v_max)^delta of IDM, with the common delta = 4 as two squarings."""
    x = min(v, v_max) / v_max
    if delta == 4.0:
        x2 = x * x
        return x2 * x2
    return x ** delta


@njit(cache=True, inline="always")
def _plan_active(IV, i):
    """Vehicle i has a decided pair and the conflict is not over: neither vehicle has cleared
    the zone yet (simulate's rule: the plan ends when a goal is reached or, after a violation,
    when either vehicle has cleared)."""
    j = IV[i, I_PARTNER]
    if j < 0 or IV[i, I_PGOAL] == 0:
        return False
    return IV[i, I_OUT] == 0 and IV[j, I_OUT] == 0


@njit(cache=True, inline="always")
def _cav_fixed_input(u, s, v, st, before_line, P):
    """A CAV under a timed signal (fixed-time or actuated; st: 1 green, 2 yellow, 0 red) stops
    at yellow if it can with its comfortable braking, at red if it can with |u_min|."""
    if st != 1 and before_line:
        s_enter, u_min = P[P_S_ENTER], P[P_U_MIN]
        need = 0.0
        gap = s_enter - s
        if v > 0.0:
            need = v * v / (2.0 * gap) if gap > 0.0 else np.inf
        limit = P[P_BCOMF] if st == 2 else -u_min
        if need <= limit:
            u = min(u, stop_at_line_accel(s, v, s_enter, -u_min))
    return u


@njit(cache=True, inline="always")
def _yield_guard(u, s, v, mode_tube, P):
    """The yield guard of a waiting CAV: u capped so that it can still stop at its line at the
    end of the step (comfortably without a plan, with u_min beside one or once it no longer
    can comfortably)."""
    s_enter = P[P_S_ENTER]
    b = P[P_BCOMF]
    if mode_tube or s + v * v / (2.0 * b) > s_enter + 1e-9:
        b = -P[P_U_MIN]
    gu = _stop_guard(s, v, s_enter, b, P)
    return gu if gu < u else u


@njit(cache=True, inline="always")
def _idm_free(v, P):
    """IDM's free-road acceleration towards v_max, with the human's d_max as IDM's a."""
    a = _idm_a(P) * (1.0 - _free_term(v, P[P_V_MAX], P[P_IDM_DELTA]))
    lo_a, hi_a = input_range(v, P[P_D_MIN], P[P_D_MAX], P[P_V_MAX])
    return min(max(a, lo_a), hi_a)


@njit(cache=True, inline="always")
def _idm_a(P):
    """IDM's maximum acceleration a: the human's d_max (1 m/s^2 if d_max is not positive)."""
    d_max = P[P_D_MAX]
    return d_max if d_max > 0.0 else 1.0


@njit(cache=True, inline="always")
def _idm_follow(a, s, v, s_lead, v_lead, den, P):
    """a capped by IDM's interaction term with the leader (every human model follows this way);
    den = 2 sqrt(a b) of IDM, computed once per kernel call."""
    a_idm = _idm_a(P)
    gap = max(s_lead - P[P_LEN] - s, 1e-3)
    dv = v - v_lead
    s_star = P[P_IDM_S0] + max(0.0, v * P[P_IDM_T] + v * dv / den)
    r = s_star / gap
    a_f = a_idm * (1.0 - _free_term(v, P[P_V_MAX], P[P_IDM_DELTA]) - r * r)
    return a_f if a_f < a else a


@njit(cache=True, inline="always")
def head_pair_due(F, IV, order, n_order, s_hi):
    """The first two vehicles of the order are a CAV and a CHV of different approaches, both in
    the control zone (s >= 0, inside the tubes' grid), neither in the conflict zone, and their
    pair has not been decided yet."""
    if n_order < 2:
        return False
    i0, i1 = order[0], order[1]
    return (IV[i0, I_APPR] != IV[i1, I_APPR] and IV[i0, I_KIND] != IV[i1, I_KIND]
            and IV[i0, I_TRIG] == 2 and IV[i1, I_TRIG] == 2 and IV[i0, I_IN] == 0
            and IV[i1, I_IN] == 0 and not (IV[i0, I_DECIDED] == i1 and IV[i1, I_DECIDED] == i0)
            and F[i0, F_S] <= s_hi and F[i1, F_S] <= s_hi)


def control_inputs(F, IV, lanes, lane_n, C, order, tvec, value, p_v1, p_v2, lo, h, s_hi, P,
                   acc, sig):
    """Signals (sig[a]: 1 green, 0 red; timed signals 2 = yellow) and the acceleration every
    active vehicle would take over the coming step (acc[i]; for a CAV its input, for a CHV the
    model's prediction) at time tvec[0], from the current states only: the per-step decision
    logic without the motion (the entry point of co-simulations): one dry step of ``advance``
    (the actuated signal's controller advances to tvec[0]).

    A Python function, not a kernel: it calls ``advance`` with the same argument types as
    ``engine.Intersection.run_until`` (``dry`` a run-time flag), so both use one compiled
    ``advance`` (a kernel passing the constant True would compile a second specialisation,
    about 35 s in a cold cache on a 2-core machine)."""
    advance(F, IV, lanes, lane_n, C, order, tvec, float(tvec[0]), value, p_v1, p_v2, lo, h,
            float(s_hi), P, True, acc, sig)


@njit(cache=True, inline="always")
def _event_time(t, ds, v, a, v_max):
    """Time at which a vehicle covering ds (m) from speed v under a reaches the point."""
    return t + cover_time(ds, v, a, v_max)


@njit(cache=True, error_model="numpy")
def advance(F, IV, lanes, lane_n, C, order, tvec, t_stop, value, p_v1, p_v2, lo, h, s_hi, P,
            dry, acc_out, sig_out):
    """Advance the simulation from tvec[0] until t_stop or until a decision is due.

    Returns 0 at t_stop, 1 when a vehicle has reached the join point (I_JOINED == 1),
    2 when the head pair of the order needs a decision (reachability policies), 3 when a phase
    cut is due (``cut_index``; at most once per step).
    dry: compute the signals (sig_out) and every active vehicle's input over the coming step
    (acc_out) from the current states and return, moving nothing (``control_inputs``).
    tvec: [now, actuated phase start, actuated last detector occupancy, the step starts at
    which each approach's signal last changed] (s); C[C_SIG0 + a]: the signal approach a showed
    over the last step (a moving step records both).

    The per-vehicle code is written out in this one function, with scalar helpers only: a
    helper taking the arrays costs two atomic reference-count operations per array per call."""
    dt = P[P_DT]
    pol = int(P[P_POLICY])
    timed = pol == POL_FIXED or pol == POL_ACTUATED  # a signal for every vehicle, no order
    human = int(P[P_HUMAN])
    v_max = P[P_V_MAX]
    u_min, u_max, d_min, d_max = P[P_U_MIN], P[P_U_MAX], P[P_D_MIN], P[P_D_MAX]
    b_max, red_max, th = P[P_BMAX], P[P_RED_MAX], P[P_TH]
    lookahead = P[P_LOOKAHEAD] != 0.0
    idm_den = 2.0 * math.sqrt(_idm_a(P) * P[P_IDM_B])
    inv_2b = 0.5 / b_max
    s_enter, s_exit, s_join, s_done = P[P_S_ENTER], P[P_S_EXIT], P[P_S_JOIN], P[P_S_DONE]
    n = F.shape[0]
    cur_s = np.empty(n)
    cur_v = np.empty(n)
    sig = np.ones(2, dtype=np.int64)  # the order's signals (reachability policies, FCFS)
    sig_t = np.ones(2, dtype=np.int64)  # a timed signal: 1 green, 2 yellow, 0 red
    t = tvec[0]
    # The order, the go flags and the signals change only where a vehicle enters or leaves the
    # zone (or between calls, in Python), and joins happen only in the motion below: the
    # bookkeeping passes run on entry and after such events only (same results, fewer passes).
    changed = True  # a zone entry or exit since the order and the signals were last computed
    joined = True  # a vehicle may have reached the join point
    conflict = False  # a CHV that may go faces red: check for a due phase cut every step
    while True:
        if not dry:
            if changed:
                # ---- the order loses cleared vehicles; go flags and signals follow
                m = 0
                for k in range(C[C_NORDER]):
                    i = order[k]
                    if IV[i, I_OUT] == 0:
                        order[m] = i
                        m += 1
                C[C_NORDER] = m
                if not timed:
                    compute_go(F, IV, order, C[C_NORDER])
                    approach_signals(F, IV, order, C[C_NORDER], sig)
                    conflict = signal_conflict(IV, order, C[C_NORDER], sig)
                    changed = False
            # ---- decisions due?
            due = 0
            if joined:
                for a in range(2):
                    for k in range(C[C_HEAD0 + a], C[C_NEXT0 + a]):
                        if IV[lanes[a, k], I_JOINED] == 1:
                            due = 1
                joined = False
            if due == 0 and not timed and head_pair_due(F, IV, order, C[C_NORDER], s_hi):
                due = 2
            if (due == 0 and conflict and C[C_CUTSTEP] != C[C_STEPS]
                    and (cut_index(F, IV, order, C[C_NORDER], 0, s_enter, red_max) >= 0
                         or cut_index(F, IV, order, C[C_NORDER], 1, s_enter, red_max) >= 0)):
                # a CHV that may go and can still stop faces red because a later CHV of its
                # approach may not go (after a clearance, say): the phase cut, at once, so that
                # no wait-for cycle through the per-approach signal can last (liveness)
                C[C_CUTSTEP] = C[C_STEPS]
                due = 3
            if due:
                tvec[0] = t
                return due
            if t >= t_stop - 1e-12:
                break
            # ---- spawn arrivals whose entry point is free
            for a in range(2):
                while C[C_NEXT0 + a] < lane_n[a]:
                    i = lanes[a, C[C_NEXT0 + a]]
                    if F[i, F_TARR] > t + 1e-12:
                        break
                    s0 = P[P_S_SPAWN]
                    v0 = P[P_V_ENTRY]
                    k = C[C_NEXT0 + a]
                    if k > C[C_HEAD0 + a]:
                        lead = lanes[a, k - 1]
                        if IV[lead, I_STATUS] == ACTIVE:
                            gap = F[lead, F_S] - P[P_LEN] - s0
                            need = P[P_GAP] + P[P_HCAV] * v0 + v0 * v0 / (2.0 * b_max) \
                                - F[lead, F_V] ** 2 / (2.0 * b_max)
                            if gap < need:
                                # enter slower if that is safe, else wait (a queue upstream)
                                v0 = min(v0, F[lead, F_V])
                                need = P[P_GAP] + P[P_HCAV] * v0
                                if gap < need:
                                    break
                    F[i, F_S] = s0
                    F[i, F_V] = v0
                    F[i, F_S0] = s0
                    F[i, F_V0] = v0
                    F[i, F_TSPAWN] = t
                    F[i, F_MINGAP] = np.inf
                    IV[i, I_STATUS] = ACTIVE
                    if human == H_RANDOM:
                        dur, acc = random_segment(IV[i, I_SEED], 0, d_min, d_max,
                                                  P[P_HOLD_MIN], P[P_HOLD_MAX])
                        F[i, F_SEGEND] = t + dur
                        F[i, F_SEGACC] = acc
                        IV[i, I_SEGK] = 0
                    C[C_NEXT0 + a] += 1
        # ---- signals
        if not timed:
            if changed:  # (a dry step; a moving one computed them above)
                compute_go(F, IV, order, C[C_NORDER])
                approach_signals(F, IV, order, C[C_NORDER], sig)
                changed = False
        elif pol == POL_FIXED:
            for a in range(2):
                sig_t[a] = fixed_time_signal(t, a, P)
        else:
            actuated_update(F, IV, lanes, C, tvec, t, P)
            for a in range(2):
                sig_t[a] = actuated_signal(C, a)
        if not dry:
            # the record of signal changes (the time-space diagram draws it)
            for a in range(2):
                st_a = sig_t[a] if timed else sig[a]
                if st_a != C[C_SIG0 + a]:
                    C[C_SIG0 + a] = st_a
                    tvec[T_SIG0 + a] = t
        for a in range(2):
            for k in range(C[C_HEAD0 + a], C[C_NEXT0 + a]):
                i = lanes[a, k]
                cur_s[i] = F[i, F_S]
                cur_v[i] = F[i, F_V]
        # ---- inputs and motion, lane by lane from the head (a leader moves before its follower)
        for a in range(2):
            lead = -1
            for k in range(C[C_HEAD0 + a], C[C_NEXT0 + a]):
                i = lanes[a, k]
                if IV[i, I_STATUS] != ACTIVE:
                    continue
                s, v = cur_s[i], cur_v[i]
                before_line = s < s_enter + EPS_S and IV[i, I_IN] == 0
                cav = IV[i, I_KIND] == CAV
                # ---- the vehicle's own input, before the following caps
                if cav:
                    acc = input_range(v, u_min, u_max, v_max)[1]  # u_d
                    if timed:
                        acc = _cav_fixed_input(acc, s, v, sig_t[a], before_line, P)
                    else:
                        mode_tube = False
                        if pol != POL_FCFS and _plan_active(IV, i):
                            j = IV[i, I_PARTNER]
                            s1, v1 = _clamp_state(s, v, s_hi, v_max)
                            s2, v2 = _clamp_state(cur_s[j], cur_v[j], s_hi, v_max)
                            plan = IV[i, I_PLAN]
                            acc, _mode = cav_plan_input(value, p_v1, p_v2, plan, lo, h, s1, v1,
                                                        s2, v2, th, u_min, u_max, d_min, d_max,
                                                        v_max, dt, lookahead, s_enter, s_exit,
                                                        P[P_YIELD_MARGIN])
                            # a tube plan (least-restrictive): its guarantee replaces the guard
                            mode_tube = PLAN_RULE[plan] == RULE_LRC
                        waiting = IV[i, I_JOINED] == 2 and IV[i, I_GO] == 0
                        if pol == POL_FCFS and waiting and IV[i, I_OUT] == 0:
                            # FCFS (simulate's plan 4): brake to stop at the line until the
                            # reservation is free
                            acc = min(acc, stop_at_line_accel(s, v, s_enter, -u_min))
                        elif waiting and before_line and not (mode_tube and IV[i, I_GO2] == 1):
                            # waiting for vehicles the tube plan does not cover
                            acc = _yield_guard(acc, s, v, mode_tube, P)
                else:
                    if timed:
                        st = sig_t[a]
                        red = st != 1 and before_line
                        if red and st == 2:
                            gap_l = s_enter - s
                            need = v * v / (2.0 * gap_l) if gap_l > 0.0 else np.inf
                            red = need <= red_max  # yellow: stop only if it can
                    else:
                        # the red-light model; a human without permission keeps it after
                        # entering the zone (simulate's dilemma human brakes at red_decel_max
                        # until the light turns green)
                        red = (sig[a] == 0 and before_line) or (
                            IV[i, I_GO] == 0 and IV[i, I_IN] == 1 and IV[i, I_OUT] == 0
                            and IV[i, I_JOINED] == 2)
                    if human == H_WORST:
                        if _plan_active(IV, i) and not red:
                            if v <= 0.0 and s < s_exit:
                                IV[i, I_GAVEUP] = 1
                            if IV[i, I_GAVEUP] == 1:
                                acc = input_range(v, d_min, d_max, v_max)[1]
                            else:
                                j = IV[i, I_PARTNER]
                                s1, v1 = _clamp_state(cur_s[j], cur_v[j], s_hi, v_max)
                                s2, v2 = _clamp_state(s, v, s_hi, v_max)
                                acc = worst_human(value, p_v1, p_v2, IV[i, I_PGOAL] - 1, lo, h,
                                                  s1, v1, s2, v2, d_min, d_max, v_max)
                        else:
                            acc = input_range(v, d_min, d_max, v_max)[1]
                    elif human == H_RANDOM:
                        while t >= F[i, F_SEGEND] - 1e-12:
                            IV[i, I_SEGK] += 1
                            dur, seg_a = random_segment(IV[i, I_SEED], IV[i, I_SEGK], d_min,
                                                        d_max, P[P_HOLD_MIN], P[P_HOLD_MAX])
                            F[i, F_SEGEND] += dur
                            F[i, F_SEGACC] = seg_a
                        lo_a, hi_a = input_range(v, d_min, d_max, v_max)
                        acc = min(max(F[i, F_SEGACC], lo_a), hi_a)
                    elif human == H_CONSTANT:
                        acc = 0.0
                    else:
                        acc = _idm_free(v, P)
                    if lead >= 0:
                        acc = _idm_follow(acc, s, v, cur_s[lead], cur_v[lead], idm_den, P)
                    if red:
                        acc = min(acc, stop_at_line_accel(s, v, s_enter, red_max))
                # ---- following caps (the leader has already moved) and the input bounds
                if lead >= 0:
                    if cav:
                        acc = min(acc, _headway_cap(s, v, F[lead, F_S], P))
                    if _safe_cap_may_bind(acc, s, v, F[lead, F_S], F[lead, F_V], inv_2b, P):
                        acc = min(acc, _safe_cap(s, v, F[lead, F_S], F[lead, F_V], P))
                if cav:
                    lo_a, hi_a = input_range(v, u_min, u_max, v_max)
                else:
                    lo_a, hi_a = input_range(v, -b_max, d_max, v_max)
                acc = min(max(acc, max(lo_a, -b_max)), hi_a)
                if dry:
                    acc_out[i] = acc
                    lead = i
                    continue
                s_new, v_new = advance_exact(s, v, acc, dt, v_max)
                F[i, F_A] = acc
                # events inside the step, at their exact times under the held input
                if IV[i, I_JOINED] == 0 and s_new >= s_join:
                    IV[i, I_JOINED] = 1
                    F[i, F_TJOIN] = _event_time(t, s_join - s, v, acc, v_max)
                    joined = True
                if IV[i, I_TRIG] == 0 and s_new >= 0.0:
                    IV[i, I_TRIG] = 2
                    F[i, F_TTRIG] = _event_time(t, -s, v, acc, v_max)
                if IV[i, I_IN] == 0 and s_new >= s_enter + EPS_S:
                    IV[i, I_IN] = 1
                    F[i, F_TIN] = _event_time(t, s_enter + EPS_S - s, v, acc, v_max)
                    changed = True
                    if timed and (fixed_time_signal(F[i, F_TIN], a, P) == 0
                                  if pol == POL_FIXED else sig_t[a] == 0):
                        IV[i, I_DILEMMA] = 1  # entered on red
                        F[i, F_TDIL] = F[i, F_TIN]
                if IV[i, I_OUT] == 0 and s_new >= s_exit:
                    IV[i, I_OUT] = 1
                    F[i, F_TOUT] = _event_time(t, s_exit - s, v, acc, v_max)
                    changed = True
                if s_new >= s_done:
                    IV[i, I_STATUS] = DONE
                    F[i, F_TDONE] = _event_time(t, s_done - s, v, acc, v_max)
                F[i, F_S] = s_new
                F[i, F_V] = v_new
                if lead >= 0:
                    gap = F[lead, F_S] - P[P_LEN] - s_new
                    if gap < F[i, F_MINGAP]:
                        F[i, F_MINGAP] = gap
                # a human without permission facing red that cannot stop: a dilemma event
                if (not timed and not cav and IV[i, I_DILEMMA] == 0
                        and IV[i, I_JOINED] == 2 and IV[i, I_GO] == 0 and IV[i, I_IN] == 0
                        and sig[a] == 0):
                    gap_l = s_enter - s
                    need = v * v / (2.0 * gap_l) if gap_l > 0.0 else np.inf
                    if v > 0.0 and need > red_max + 1e-9:
                        IV[i, I_DILEMMA] = 1
                        F[i, F_TDIL] = t
                if not cav and (sig_t[a] if timed else sig[a]) == 0 and IV[i, I_IN] == 0:
                    IV[i, I_RED] = 1
                lead = i
            if not dry:
                # drop finished vehicles at the head of the lane
                while (C[C_HEAD0 + a] < C[C_NEXT0 + a]
                       and IV[lanes[a, C[C_HEAD0 + a]], I_STATUS] == DONE):
                    C[C_HEAD0 + a] += 1
        if dry:
            for a in range(2):
                sig_out[a] = sig_t[a] if timed else sig[a]
            return 0
        t = t + dt
        C[C_STEPS] += 1
    tvec[0] = t
    return 0
