"""``brtcli traffic STORE TRAFFIC.yaml``: streams of mixed traffic decided pairwise from the
stored tubes, against FCFS, a fixed-time and an actuated signal (docs/traffic.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from brtcli.cli.figure_options import DEFAULT_DPI, FigureDpi
from brtcli.cli.output import (
    FigureFormat,
    choice_value,
    emit_json,
    err_console,
    fail,
    out_console,
    write_csv,
)
from brtcli.errors import BrtError, InputError

POLICY_HELP = ("paper: pairwise Algorithm 1 from the tubes; min-delay: the admissible pair "
               "decision with the least predicted delay; fcfs: first come first served at the "
               "join point; fixed-time: a fixed-time signal for every vehicle; actuated: a "
               "gap-out actuated signal for every vehicle")


def _floats(text: str, option: str, lo: float, hi: float) -> list[float]:
    out = []
    for part in text.split(","):
        try:
            x = float(part)
        except ValueError:
            raise InputError(f"{option}: {part.strip()!r} is not a number") from None
        if not (math.isfinite(x) and lo <= x <= hi):
            raise InputError(f"{option}: {x:g} is outside [{lo:g}, {hi:g}]")
        out.append(x)
    if not out:
        raise InputError(f"{option}: give at least one value")
    return out


def traffic_command(
    store: Annotated[str, typer.Argument(metavar="STORE", help="BRT store (from 'brtcli compute'): a path or "
                                              "a URL (s3://bucket/key/brt.zarr).")],
    spec_file: Annotated[Path, typer.Argument(metavar="TRAFFIC.yaml",
                                              help="Traffic spec (scenarios/traffic.yaml).")],
    policy: Annotated[str, typer.Option("--policy", help=POLICY_HELP + " (with --sweep: a "
                                        "comma-separated list)")] = "paper",
    demand: Annotated[str | None, typer.Option(
        "--demand", help="veh/h per approach: one number for both or D1,D2 [default: the "
                         "spec's]; with --sweep a list applied to both.")] = None,
    cav_share: Annotated[str | None, typer.Option(
        "--cav-share", help="CAV share in [0, 1] [default: the spec's]; with --sweep a list.")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Arrival and human seed [default: "
                                             "the spec's]; with --sweep the first of --seeds.")] = None,
    seeds: Annotated[int, typer.Option("--seeds", help="With --sweep: seeds per point.")] = 5,
    duration: Annotated[float | None, typer.Option("--duration", help="Seconds of arrivals.")] = None,
    human: Annotated[str | None, typer.Option("--human", help="Human model: idm, worst, random, "
                                              "constant [default: the spec's].")] = None,
    sweep: Annotated[bool, typer.Option("--sweep", help="Sweep demand x CAV share x seeds x "
                                        "policies and draw delay-vs-demand curves.")] = False,
    out: Annotated[Path | None, typer.Option(
        "--out", help="Directory for vehicles.csv, summary.json, time_space.png/.csv (or the "
                      "sweep's sweep.csv/.json and delay figures).")] = None,
    fmt: Annotated[FigureFormat, typer.Option(
        "--format", help="File format of the figures written into --out.")] = FigureFormat.png,
    dpi: FigureDpi = DEFAULT_DPI,
    window: Annotated[float, typer.Option("--window", help="Seconds drawn in the time-space "
                                          "diagram.")] = 180.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON on stdout.")] = False,
) -> None:
    """Simulate streams of CAVs and CHVs at the intersection, decided pairwise from the tubes."""
    try:
        from brtcli.figures.style import check_dpi

        figure = ("." + choice_value(fmt), check_dpi(dpi))
        _run(store, spec_file, policy, demand, cav_share, seed, seeds, duration, human, sweep,
             out, window, as_json, figure)
    except BrtError as exc:
        fail(exc)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        raise typer.Exit(130) from None


def _run(store, spec_file, policy, demand, cav_share, seed, seeds, duration, human, sweep, out,
         window, as_json, figure):
    from brtcli.online.control import load_tables
    from brtcli.store.zarr_store import open_store
    from brtcli.traffic.spec import HUMAN_MODELS, POLICIES, check_against_scenario, load_traffic

    spec = load_traffic(spec_file)
    policies = [p.strip() for p in policy.split(",")]
    for p in policies:
        if p not in POLICIES:
            raise InputError(f"--policy: unknown policy {p!r} (choose from {', '.join(POLICIES)})")
    if len(policies) > 1 and not sweep:
        raise InputError("--policy: a list of policies needs --sweep")
    if human is not None and human not in HUMAN_MODELS:
        raise InputError(f"--human: unknown model {human!r} (choose from {', '.join(HUMAN_MODELS)})")
    changes = {}
    if duration is not None:
        if not (math.isfinite(duration) and 0 < duration <= 86_400):
            raise InputError(f"--duration: must be in (0, 86400] s, got {duration:g}")
        changes["duration"] = float(duration)
    if human is not None:
        changes["human"] = human
    if seed is not None:
        if seed < 0:
            raise InputError(f"--seed: must be >= 0, got {seed}")
        changes["seed"] = int(seed)
    demands = _floats(demand, "--demand", 0, 3600) if demand else None
    shares = _floats(cav_share, "--cav-share", 0, 1) if cav_share else None
    if not sweep:
        if demands is not None:
            if len(demands) > 2:
                raise InputError("--demand: one value for both approaches or D1,D2 (a list needs --sweep)")
            changes["demand"] = demands if len(demands) == 2 else [demands[0], demands[0]]
        if shares is not None:
            if len(shares) != 1:
                raise InputError("--cav-share: one value (a list needs --sweep)")
            changes["cav_share"] = shares[0]
    if changes:
        spec = spec.with_changes(**changes)
    st = open_store(store)
    check_against_scenario(spec, st.scenario)
    tables = load_tables(st)
    if sweep:
        if seeds < 1:
            raise InputError(f"--seeds: must be >= 1, got {seeds}")
        _sweep(tables, spec, policies, demands or [spec.demand[0]], shares or [spec.cav_share],
               seeds, out, as_json, figure)
    else:
        _single(tables, spec, policies[0], out, window, as_json, figure)


def _single(tables, spec, policy, out, window, as_json, figure):
    from brtcli.traffic.engine import prepare_kernels, timed_simulate
    from brtcli.traffic.figures import TRACE_COLUMNS, time_space, trace_rows
    from brtcli.traffic.metrics import VEHICLE_COLUMNS, summarize, vehicle_table

    kernels_s = prepare_kernels(tables, spec, policy)  # compiled on first use: not in the wall
    r, wall, compiled_s = timed_simulate(tables, spec, policy,
                                         trace_window=window if out else 0.0)
    kernels_s += compiled_s
    x = r["intersection"]
    summary = summarize(x, wall)
    summary["kernels_s"] = round(kernels_s, 3)
    if out:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        vt = vehicle_table(x)
        rows = []
        for k in range(x.n):
            row = []
            for c in VEHICLE_COLUMNS:
                v = vt[c][k]
                if isinstance(v, float | int) or hasattr(v, "item"):
                    v = v.item() if hasattr(v, "item") else v
                if isinstance(v, float) and not math.isfinite(v):
                    v = None
                row.append(v)
            rows.append(row)
        write_csv(out / "vehicles.csv", VEHICLE_COLUMNS, rows)
        write_csv(out / "time_space.csv", TRACE_COLUMNS, trace_rows(r["trace"], x))
        title = (f"{policy}, {spec.demand[0]:g}/{spec.demand[1]:g} veh/h, CAV share "
                 f"{spec.cav_share * 100:.0f} %, seed {spec.seed}, human {spec.human}")
        suffix, dpi = figure
        time_space(r["trace"], x, out / f"time_space{suffix}", title=title, dpi=dpi)
        summary["files"] = {k: str(out / f) for k, f in (
            ("vehicles", "vehicles.csv"), ("time_space", f"time_space{suffix}"),
            ("time_space_data", "time_space.csv"), ("summary", "summary.json"))}
        from brtcli.cli.output import jsonable

        (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1) + "\n")
    if as_json:
        emit_json(summary, kind="traffic-summary")
        return
    t = Table(title=f"brtcli traffic: {policy}")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    v = summary["vehicles"]
    d = summary["delay"]

    def f(x, nd=2):
        return "-" if x is None else f"{x:.{nd}f}"

    for name, val in (
            ("demand (veh/h, approach 1 / 2)", f"{spec.demand[0]:g} / {spec.demand[1]:g}"),
            ("CAV share", f"{spec.cav_share:g}"), ("human model", spec.human),
            ("vehicles arrived / finished / unfinished", f"{v['arrived']} / {v['finished']} / {v['unfinished']}"),
            ("delay mean / p95 / worst (s)", f"{f(d['mean'])} / {f(d['p95'])} / {f(d['max'])}"),
            ("throughput (veh/h)", f"{summary['throughput_veh_h']:.0f}"),
            ("violations outside dilemma events", str(summary["violations_outside_dilemma"])),
            ("violations in dilemma events", str(summary["violations_in_dilemma"])),
            ("dilemma events", str(summary["dilemma_events"])),
            ("smallest gap in a lane (m)", f(summary["min_gap_m"], 3)),
            ("pair decisions 1 / 2 / 3", " / ".join(str(summary["decisions"][k]) for k in "123")),
            ("simulated s per wall s", f(summary.get("simulated_s_per_wall_s"), 0)),
            ("kernels, prepared before the run (s)", f(summary["kernels_s"]))):
        t.add_row(name, val)
    out_console.print(t)
    if out:
        out_console.print(f"wrote {out}/vehicles.csv, summary.json, time_space{figure[0]}, "
                          "time_space.csv", highlight=False, soft_wrap=True)


def _sweep(tables, spec, policies, demands, shares, n_seeds, out, as_json, figure):
    from brtcli.cli.output import jsonable
    from brtcli.traffic.figures import delay_curves
    from brtcli.traffic.sweep import SWEEP_COLUMNS, aggregate, sweep

    seeds = [spec.seed + k for k in range(n_seeds)]

    def progress(done, total):
        if not as_json:
            err_console.print(f"run {done}/{total}", highlight=False)

    rows = sweep(tables, spec, policies, demands, shares, seeds, progress=progress)
    agg = aggregate(rows)
    if out:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / "sweep.csv", SWEEP_COLUMNS, [[r[c] for c in SWEEP_COLUMNS] for r in rows])
        (out / "sweep.json").write_text(json.dumps(jsonable({"runs": [
            {k: v for k, v in r.items() if k != "summary"} for r in rows], "aggregate": agg}),
            indent=1) + "\n")
        suffix, dpi = figure
        delay_curves(rows, out / f"delay_mean{suffix}", "mean_delay", dpi=dpi)
        delay_curves(rows, out / f"delay_worst{suffix}", "worst_delay", dpi=dpi)
    if as_json:
        emit_json({"aggregate": agg}, kind="traffic-sweep")
        return
    t = Table(title="brtcli traffic --sweep (means over seeds; worst = largest over seeds)")
    for c in ("policy", "demand", "CAV share", "mean delay", "worst delay", "throughput",
              "violations outside dilemma", "dilemma events", "unfinished"):
        t.add_column(c, justify="right")
    for a in agg:
        t.add_row(a["policy"], f"{a['demand']:g}", f"{a['cav_share']:g}",
                  "-" if a["mean_delay"] is None else f"{a['mean_delay']:.2f}",
                  "-" if a["worst_delay"] is None else f"{a['worst_delay']:.2f}",
                  f"{a['throughput_veh_h']:.0f}", str(a["violations_outside_dilemma"]),
                  str(a["dilemma_events"]), str(a["unfinished"]))
    out_console.print(t)
