"""Sweeps over demand x CAV share x seed x policy: one summary row per run."""

from __future__ import annotations

from collections.abc import Callable

from brtcli.traffic.engine import prepare_kernels, timed_simulate
from brtcli.traffic.metrics import summarize
from brtcli.traffic.spec import TrafficSpec

SWEEP_COLUMNS = ("policy", "demand", "cav_share", "seed", "arrived", "finished", "unfinished",
                 "mean_delay", "p95_delay", "worst_delay", "throughput_veh_h", "violations",
                 "violations_outside_dilemma", "violations_in_dilemma", "dilemma_events",
                 "min_gap_m", "wall_s")


def run_one(tables, spec: TrafficSpec, policy: str) -> dict:
    """One run's summary row (SWEEP_COLUMNS) plus the full summary under 'summary'."""
    r, wall, _ = timed_simulate(tables, spec, policy)
    s = summarize(r["intersection"], wall)
    d = s["delay"]
    return {"policy": policy, "demand": spec.demand[0], "cav_share": spec.cav_share,
            "seed": spec.seed, "arrived": s["vehicles"]["arrived"],
            "finished": s["vehicles"]["finished"], "unfinished": s["vehicles"]["unfinished"],
            "mean_delay": d["mean"], "p95_delay": d["p95"], "worst_delay": d["max"],
            "throughput_veh_h": s["throughput_veh_h"], "violations": s["violations"],
            "violations_outside_dilemma": s["violations_outside_dilemma"],
            "violations_in_dilemma": s["violations_in_dilemma"],
            "dilemma_events": s["dilemma_events"], "min_gap_m": s["min_gap_m"],
            "wall_s": wall, "summary": s}


def sweep(tables, spec: TrafficSpec, policies, demands, shares, seeds,
          progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Every combination, demand applied to both approaches; rows in a fixed order."""
    combos = [(d, p, s, pol) for d in demands for p in shares for s in seeds for pol in policies]
    for pol in dict.fromkeys(policies):  # so that no run's wall_s holds Numba compiling
        prepare_kernels(tables, spec, pol)
    rows = []
    for k, (d, p, s, pol) in enumerate(combos):
        sp = spec.with_changes(demand=[float(d), float(d)], cav_share=float(p), seed=int(s))
        rows.append(run_one(tables, sp, pol))
        if progress is not None:
            progress(k + 1, len(combos))
    return rows


def aggregate(rows: list[dict]) -> list[dict]:
    """Per (policy, demand, cav_share): means over seeds of the delays, the worst delay over
    seeds, and totals of violations, dilemma events and unfinished vehicles."""
    keys = list(dict.fromkeys((r["policy"], r["demand"], r["cav_share"]) for r in rows))
    out = []
    for pol, d, p in keys:
        sel = [r for r in rows if (r["policy"], r["demand"], r["cav_share"]) == (pol, d, p)]

        def mean(k, sel=sel):
            v = [r[k] for r in sel if r[k] is not None]
            return sum(v) / len(v) if v else None

        out.append({"policy": pol, "demand": d, "cav_share": p, "runs": len(sel),
                    "mean_delay": mean("mean_delay"), "p95_delay": mean("p95_delay"),
                    "worst_delay": max((r["worst_delay"] for r in sel if r["worst_delay"] is not None),
                                       default=None),
                    "throughput_veh_h": mean("throughput_veh_h"),
                    "violations_outside_dilemma": sum(r["violations_outside_dilemma"] for r in sel),
                    "violations_in_dilemma": sum(r["violations_in_dilemma"] for r in sel),
                    "dilemma_events": sum(r["dilemma_events"] for r in sel),
                    "unfinished": sum(r["unfinished"] for r in sel)})
    return out
