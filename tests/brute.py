"""An independent brute-force simulator for tests: explicit small-step integration of both
vehicles with speed clipping, written without the package's dynamics code."""

from __future__ import annotations

import numpy as np


def simulate(sc, states, cav_accel, human_accel, t_end, dt=1e-3):
    """March many states at once. cav_accel(t, S) and human_accel(t, S) return arrays of
    accelerations (m/s^2) for the state matrix S = [s1, v1, s2, v2] (n, 4).

    Returns dict with first time reaching goal 1 / goal 2 (inf if not), and whether the
    conflict set was entered before that.
    """
    z, vmax = sc.zone, sc.limits.v_max
    S = np.array(states, dtype=float)
    n = S.shape[0]
    reach = {1: np.full(n, np.inf), 2: np.full(n, np.inf)}
    conflict_time = np.full(n, np.inf)
    t = 0.0
    steps = int(np.ceil(t_end / dt))
    for _ in range(steps + 1):
        s1, v1, s2, v2 = S.T
        in_c = (s1 >= z.s1_enter) & (s1 <= z.s1_exit) & (s2 >= z.s2_enter) & (s2 <= z.s2_exit)
        g1 = (s1 >= z.s1_exit) & (s2 <= z.s2_enter)
        g2 = (s2 >= z.s2_exit) & (s1 <= z.s1_enter)
        conflict_time = np.where(in_c & np.isinf(conflict_time), t, conflict_time)
        for g, m in ((1, g1), (2, g2)):
            reach[g] = np.where(m & np.isinf(reach[g]) & np.isinf(conflict_time), t, reach[g])
        a = np.asarray(cav_accel(t, S), dtype=float) * np.ones(n)
        d = np.asarray(human_accel(t, S), dtype=float) * np.ones(n)
        # speed saturation: no braking at 0, no acceleration at v_max
        a = np.where((v1 <= 0) & (a < 0), 0.0, np.where((v1 >= vmax) & (a > 0), 0.0, a))
        d = np.where((v2 <= 0) & (d < 0), 0.0, np.where((v2 >= vmax) & (d > 0), 0.0, d))
        v1n = np.clip(v1 + a * dt, 0.0, vmax)
        v2n = np.clip(v2 + d * dt, 0.0, vmax)
        S = np.column_stack([s1 + 0.5 * (v1 + v1n) * dt, v1n, s2 + 0.5 * (v2 + v2n) * dt, v2n])
        t += dt
    return {"reach": reach, "conflict": conflict_time}


def random_piecewise(lo, hi, n, seed, period=0.5, t_end=10.0):
    """A bounded random acceleration, piecewise constant over ``period`` (s), per state."""
    rng = np.random.default_rng(seed)
    table = rng.uniform(lo, hi, size=(int(t_end / period) + 2, n))

    def accel(t, S):
        return table[int(t / period)]

    return accel
