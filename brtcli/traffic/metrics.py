"""Per-vehicle results, violations and the summary of a traffic run.

Delay of a vehicle: the time its rear clears the conflict zone minus the earliest time it could
clear alone from its arrival (appearing at the spawn point at the entry speed at its arrival
time, then full acceleration to v_max: u_max for a CAV, d_max for a human). Waiting upstream
for room to appear counts as delay. A violation is a pair of vehicles of different approaches
whose conflict-zone occupancies [entry, exit) overlap; it is a dilemma violation when either
vehicle had a dilemma event (a human without permission to go who could not stop at its red;
for the fixed-time and the actuated signal, a vehicle that entered on red).
"""

from __future__ import annotations

import numpy as np

from brtcli.model.exact import earliest_clear_time
from brtcli.traffic import kernel as K

VEHICLE_COLUMNS = ("id", "approach", "kind", "t_arrival", "t_appear", "t_join", "t_enter",
                   "t_exit", "t_leave", "delay", "min_gap", "dilemma", "saw_red", "finished")


def vehicle_table(x) -> dict[str, np.ndarray]:
    """Per-vehicle arrays of an Intersection after a run (times in s, nan = not happened)."""
    F, IV, n = x.F[: x.n], x.IV[: x.n], x.n
    lim, z = x.sc.limits, x.sc.zone
    kind = IV[:, K.I_KIND]
    a_max = np.where(kind == K.CAV, lim.u_max, lim.d_max)
    free = np.array([float(earliest_clear_time(x.s_spawn, x.spec.entry_speed, z.s1_exit, a, lim.v_max))
                     for a in a_max]) if n else np.empty(0)
    s0 = F[:, K.F_S0]
    injected = np.isfinite(s0) & (np.abs(s0 - x.s_spawn) > 1e-9)
    if injected.any():
        for i in np.nonzero(injected)[0]:
            free[i] = float(earliest_clear_time(s0[i], F[i, K.F_V0], z.s1_exit, a_max[i], lim.v_max))
    t_out = F[:, K.F_TOUT]
    delay = np.maximum(t_out - (F[:, K.F_TARR] + free), 0.0)
    return {"id": np.arange(n), "approach": IV[:, K.I_APPR] + 1,
            "kind": np.where(kind == K.CAV, "CAV", "CHV"), "t_arrival": F[:, K.F_TARR],
            "t_appear": F[:, K.F_TSPAWN], "t_join": F[:, K.F_TJOIN], "t_enter": F[:, K.F_TIN],
            "t_exit": t_out, "t_leave": F[:, K.F_TDONE], "delay": delay,
            "min_gap": F[:, K.F_MINGAP], "dilemma": IV[:, K.I_DILEMMA] == 1,
            "saw_red": IV[:, K.I_RED] == 1, "finished": np.isfinite(t_out)}


def violations(x, t_end: float) -> list[tuple[int, int]]:
    """Pairs (i, j) of different approaches whose zone occupancies overlap (an occupancy not
    closed by t_end runs to t_end)."""
    F, IV, n = x.F[: x.n], x.IV[: x.n], x.n
    t_in = F[:, K.F_TIN]
    t_out = np.where(np.isnan(F[:, K.F_TOUT]), t_end, F[:, K.F_TOUT])
    ent = ~np.isnan(t_in)
    out = []
    idx = [np.nonzero(ent & (IV[:, K.I_APPR] == a))[0] for a in (0, 1)]
    b = idx[1][np.argsort(t_in[idx[1]])]
    b_in = t_in[b]
    for i in idx[0]:
        # candidates of approach 2 entering before i leaves
        hi = np.searchsorted(b_in, t_out[i], side="left")
        for j in b[:hi]:
            if max(t_in[i], t_in[j]) < min(t_out[i], t_out[j]) - 1e-12:
                out.append((int(i), int(j)))
    del n
    return out


def _dist(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(x.mean()), "p95": float(np.percentile(x, 95)), "max": float(x.max()),
            "n": int(x.size)}


def summarize(x, wall_s: float | None = None) -> dict:
    """Summary of a run: delays (mean, p95, worst), throughput, violations (outside and inside
    dilemma events), dilemma events, unfinished vehicles, decisions, conservation."""
    vt = vehicle_table(x)
    t_end = float(x.tvec[0])
    vio = violations(x, t_end)
    dil = vt["dilemma"]
    vio_dil = [(i, j) for i, j in vio if dil[i] or dil[j]]
    n = x.n
    finished = vt["finished"]
    appeared = np.isfinite(vt["t_appear"])
    status = x.IV[:n, K.I_STATUS]
    gaps = vt["min_gap"][np.isfinite(vt["min_gap"])]
    res = {
        "policy": x.policy, "human": x.spec.human, "demand_veh_h": list(x.spec.demand),
        "cav_share": x.spec.cav_share, "seed": x.spec.seed, "duration_s": x.spec.duration,
        "simulated_s": t_end, "vehicles": {
            "arrived": int(n), "finished": int(finished.sum()),
            "unfinished": int(n - finished.sum()),
            "in_network_at_end": int((status == K.ACTIVE).sum()),
            "waiting_to_appear_at_end": int((~appeared).sum()),
            "cav": int((vt["kind"] == "CAV").sum()), "chv": int((vt["kind"] == "CHV").sum())},
        "delay": _dist(vt["delay"]),
        "delay_cav": _dist(vt["delay"][vt["kind"] == "CAV"]),
        "delay_chv": _dist(vt["delay"][vt["kind"] == "CHV"]),
        "throughput_veh_h": float(finished.sum() / t_end * 3600.0) if t_end > 0 else 0.0,
        "violations": len(vio), "violations_outside_dilemma": len(vio) - len(vio_dil),
        "violations_in_dilemma": len(vio_dil), "dilemma_events": int(dil.sum()),
        "min_gap_m": float(gaps.min()) if gaps.size else None,
        "decisions": dict(x.stats.decisions), "decision1_refused_lane_not_free": x.stats.downgraded,
        "platoon_extensions": x.stats.extensions, "phase_cuts": x.stats.cuts,
        "pair_plans_ended_by_cuts": x.stats.plans_ended, "max_green_holds": x.stats.holds,
        "steps": int(x.C[K.C_STEPS]),
    }
    if wall_s is not None:
        res["wall_s"] = wall_s
        res["simulated_s_per_wall_s"] = t_end / wall_s if wall_s > 0 else None
    return res
