"""``brtcli simulate STORE``: least-restrictive low-level plans against human models, with
events, metrics and the safety verification over samples and grids (docs/simulate.md)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from brtcli.cli import gates, parsing
from brtcli.cli.figure_options import DEFAULT_DPI, FigureDpi
from brtcli.cli.output import (
    NOTE_SECONDS,
    CavMode,
    HumanModel,
    PolicyName,
    Progress,
    choice_value,
    emit_json,
    err_console,
    fail,
    out_console,
    write_csv,
    write_json,
)
from brtcli.cli.paths import check_outputs
from brtcli.cli.sim_options import ControllerStep, ControllerThreshold, SimulatedTime
from brtcli.errors import BrtError, InputError

MAX_DRAWN_SAMPLES = 30  # trajectories overlaid in a --samples plot


def _fmt(x, nd=3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def _tw(x) -> str:
    return "inf (not reachable within t_max)" if x is None else f"{x:.3f} s"


def simulate_command(
    store: Annotated[str, typer.Argument(metavar="STORE", help="BRT store (from 'brtcli compute'): a path or "
                                              "a URL (s3://bucket/key/brt.zarr).")],
    state: Annotated[str | None, typer.Option(
        "--state", help="Initial state S1,V1,S2,V2 (m, m/s, m, m/s); s < 0: before the control "
                        "zone (advanced until the later vehicle enters it).")] = None,
    grid: Annotated[str | None, typer.Option(
        "--grid", help="Many starts: s1=LO:HI:N,v1=...,s2=...,v2=... (each axis a range or one "
                       "value); every combination is simulated.")] = None,
    human: Annotated[HumanModel | None, typer.Option(
        "--human", show_default="worst; random with --samples > 1",
        help="CHV model: worst, constant, random, idm.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random human (the first of "
                                                     "--samples consecutive seeds).")] = 0,
    samples: Annotated[int, typer.Option(
        "--samples", help="Seeded random humans per start.")] = 1,
    dt: ControllerStep = 0.01,
    t_end: SimulatedTime = 60.0,
    threshold: ControllerThreshold = None,
    lookahead: Annotated[bool, typer.Option(
        "--lookahead/--no-lookahead",
        help="Least-restrictive rule of the sampled controller. --lookahead (default): u_d "
             "only if V_i stays below th at the end of the coming step for both extreme human "
             "inputs, else u*_i. --no-lookahead: the paper's literal eq. 20, u_d where "
             "V_i(x) < th at the start of the step (misses by one step near the tube's edge; "
             "docs/simulate.md section 4).")] = True,
    policy: Annotated[PolicyName, typer.Option(
        "--policy", help="Decision policy at the trigger: paper (Algorithm 1, the default: "
                         "what the paper reproduces), min-delay (the admissible decision with "
                         "the smallest predicted worst trip delay) or fcfs (the benchmark); "
                         "docs/policies.md.")] = PolicyName.paper,
    cav: Annotated[CavMode, typer.Option(
        "--cav", help="plan: the least-restrictive plan; desired: the CAV ignores the value "
                      "function (u_d always), an unsafe baseline.")] = CavMode.plan,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="Figure FILE.png, .pdf or .svg (+ FILE.csv, FILE.json beside it).")] = None,
    dpi: FigureDpi = DEFAULT_DPI,
    trajectory: Annotated[Path | None, typer.Option(
        "--trajectory", help="Write the trajectory to FILE.csv or FILE.json (one start, one "
                             "human).")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="Write one CSV row per trip (with --samples or --grid), and the summary "
                      "to FILE.json beside it.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON on stdout.")] = False,
    fail_on_violation: gates.FailOnViolation = False,
) -> None:
    """Simulate the decision and the least-restrictive plan from one start or many."""
    try:
        bad = _run(store, state, grid, None if human is None else choice_value(human), seed,
                   samples, dt, t_end, threshold, lookahead, choice_value(policy), choice_value(cav), plot,
                   trajectory, out, as_json, dpi)
        gates.check_violations(bad, fail_on_violation)
    except BrtError as exc:
        fail(exc)


def _run(store_path, state, grid, human, seed, samples, dt, t_end, threshold, lookahead,
         policy, cav, plot, trajectory, out, as_json, dpi) -> int:
    import numpy as np

    from brtcli.cli.starts import parse_grid, policy_name, sim_settings
    from brtcli.online.control import load_tables
    from brtcli.simulation.params import HUMAN_MODELS
    from brtcli.store.catalog import open_store_arg

    if (state is None) == (grid is None):
        raise InputError("give exactly one of --state S1,V1,S2,V2 and --grid "
                         "s1=LO:HI:N,v1=...,s2=...,v2=...")
    if samples < 1:
        raise InputError(f"--samples: must be >= 1, got {samples}")
    if human is None:
        human = "random" if samples > 1 else "worst"
    if human not in HUMAN_MODELS:
        raise InputError(f"--human: unknown model {human!r} (choose from {', '.join(HUMAN_MODELS)})")
    if samples > 1 and human != "random":
        raise InputError(f"--samples {samples}: only the random human varies between samples; "
                         f"--human {human} is deterministic (use --samples 1)")
    policy_name(policy)
    settings = sim_settings(human=human, seed=seed, dt=dt, t_end=t_end, cav=cav,
                            threshold=threshold, lookahead=lookahead)
    if plot is not None:
        from brtcli.figures.style import check_dpi
        from brtcli.figures.trajectories import check_png

        check_png(plot)
        check_dpi(dpi)
    if trajectory is not None and trajectory.suffix.lower() not in (".csv", ".json"):
        raise InputError(f"--trajectory {trajectory}: must end in .csv or .json")
    if state is not None:
        states = np.array([parsing.state(state)])
    else:
        states = parse_grid(grid)
    if trajectory is not None and (grid is not None or samples > 1):
        raise InputError("--trajectory: only for one start with one human (no --grid, "
                         "--samples 1); use --out for per-trip rows")
    if out is not None and out.suffix.lower() != ".csv":
        raise InputError(f"--out {out}: must end in .csv")
    parsing.seed(seed, samples)
    check_outputs(("--out", out, (".json",)), ("--plot", plot, (".csv", ".json")),
                  ("--trajectory", trajectory, ()))
    st = open_store_arg(store_path)
    tables = load_tables(st)
    ctx = {"store": str(st.path), "scenario": st.scenario.name,
           "scenario_hash": st.scenario_hash, "grid": list(st.grid.shape),
           "settings": {"human": human, "seed": seed, "samples": samples, "dt": dt,
                        "t_end": t_end, "cav": cav,
                        "threshold": settings.threshold_for(st.scenario),
                        "lookahead": lookahead, "policy": policy}}
    from brtcli.certify.certificate import status, status_line
    from brtcli.store.lookup import DEFAULT_RULE

    rule = "lookahead" if lookahead else "literal"
    pol = getattr(policy, "name", policy)
    th = settings.threshold_for(st.scenario)
    ctx["certificate"] = status(st, th, rule, pol, DEFAULT_RULE)
    if not as_json:
        err_console.print(f"note: {status_line(st, th, rule, pol, DEFAULT_RULE)}",
                          highlight=False, soft_wrap=True)
    from brtcli.jit_time import compile_seconds

    with compile_seconds() as compiling:
        if state is not None and samples == 1:
            code = _single(tables, states, settings, policy, ctx, plot, trajectory, out, as_json,
                           dpi)
        else:
            code = _batch(tables, states, settings, policy, samples, ctx, plot, out, as_json,
                          single_start=state is not None, dpi=dpi)
    if not as_json and compiling[0] >= NOTE_SECONDS:  # a first run: say where the time went
        err_console.print(f"note: {compiling[0]:.1f} s of this run was Numba compiling the "
                          "simulation kernels (first use; cached for later runs)",
                          highlight=False, soft_wrap=True)
    return code



def _single(tables, states, settings, policy, ctx, plot, trajectory, out, as_json, dpi) -> int:
    from brtcli.simulation.core import simulate_states
    from brtcli.simulation.reports import trajectory_rows, trip_events, trip_report, trip_table

    res = simulate_states(tables, states, settings, policy=policy, record=True, what="--state")
    rep = trip_report(res, 0, settings)
    events = trip_events(res, 0)
    cols, rows = trajectory_rows(res)
    files = {}
    if plot is not None:
        from brtcli.figures.trajectories import plot_trajectory

        meta = plot_trajectory(plot, tables.scenario, rep, events, cols, rows, dpi=dpi)
        files.update(plot=meta["png"], plot_csv=meta["csv"], plot_json=meta["json"])
    if trajectory is not None:
        _write_trajectory(trajectory, cols, rows, rep, events)
        files["trajectory"] = str(trajectory)
    if out is not None:
        write_csv(out, *trip_table(res))
        files["out"] = str(out)
    if as_json:
        emit_json({**ctx, "mode": "single", "trip": rep, "events": events,
                   "trajectory": {"columns": cols, "rows": rows}, "files": files}, kind="trip")
    else:
        _print_trip(rep, events, ctx, files)
    return int(rep["violation"] and rep["guaranteed_safe"])


def _write_trajectory(path: Path, cols, rows, rep, events) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".csv":
        write_csv(path, cols, rows)
    else:
        write_json(path, "trajectory", {"columns": cols, "rows": rows, "trip": rep,
                                        "events": events})


def _print_trip(rep, events, ctx, files) -> None:
    t = Table(title=f"brtcli simulate: {ctx['scenario']}", show_header=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("start", "(s1, v1, s2, v2) = (" + ", ".join(f"{x:g}" for x in rep["state"]) + ")")
    if rep["trigger"]["t"] > 0:
        t.add_row("trigger", f"t = {rep['trigger']['t']:.3f} s at (" +
                  ", ".join(f"{x:.3f}" for x in rep["trigger"]["state"]) + ")")
    t.add_row("time windows", f"Tw1 = {_tw(rep['tw1'])}, Tw2 = {_tw(rep['tw2'])}")
    dz = "  [bold red](dilemma zone: no decision is guaranteed safe)[/]" \
        if rep["dilemma_zone"] and rep["decision"] == 3 else ""
    t.add_row("policy", rep["policy"])
    t.add_row("decision", rep["decision_text"] + dz)
    t.add_row("plan", rep["plan_text"])
    t.add_row("human", f"{rep['human']}" + (f" (seed {rep['seed']})" if rep["human"] == "random"
                                             else ""))
    g = rep["goal"]
    goal = f"goal {g['reached']} at t = {_fmt(g['t'])} s" if g["reached"] else "no goal reached"
    if g["tw"] is not None:
        ok = "within" if g["within_tw"] else "[bold red]NOT within[/]"
        goal += f"; {_fmt(g['after_trigger'])} s after the trigger, {ok} Tw{g['planned']} + " \
                f"{g['tolerance']:.2f} s"
    t.add_row("goal", goal)
    o = rep["occupancy"]
    t.add_row("conflict zone", f"CAV [{_fmt(o['cav'][0])}, {_fmt(o['cav'][1])}] s, "
                               f"CHV [{_fmt(o['chv'][0])}, {_fmt(o['chv'][1])}] s; "
                               f"{rep['passing_order']}")
    t.add_row("violation", "[bold red]YES: both in the conflict zone[/]" if rep["violation"]
              else "no")
    t.add_row("post-encroachment", f"{_fmt(rep['pet'])} s")
    d = rep["delay"]
    t.add_row("trip delay", f"CAV {_fmt(d['cav'])} s, CHV {_fmt(d['chv'])} s; worst "
                            f"{_fmt(d['worst'])} s")
    c = rep["comfort"]
    t.add_row("comfort", f"{c['input_switches']} input switches (|du| >= 1 m/s^2), max jerk "
                         f"{_fmt(c['max_jerk'], 1)} m/s^3")
    if not rep["finished"]:
        t.add_row("unfinished", f"a vehicle had not cleared by t_end = {rep['t_end']:g} s")
    for k, v in files.items():
        t.add_row(k, v)
    out_console.print(t)
    ev = Table(title="events", show_header=True)
    ev.add_column("t (s)", justify="right")
    ev.add_column("event")
    for e in events:
        ev.add_row(f"{e['t']:.3f}", e["event"])
    out_console.print(ev)


def _batch(tables, states, settings, policy, samples, ctx, plot, out, as_json,
           single_start, dpi) -> int:
    import numpy as np

    from brtcli.online.vocabulary import Plan
    from brtcli.simulation.core import simulate_many, simulate_states
    from brtcli.simulation.metrics import summarize
    from brtcli.simulation.reports import trip_report, trip_table

    n0 = states.shape[0]
    x = np.repeat(states, samples, axis=0)
    seeds = np.tile(settings.seed + np.arange(samples, dtype=np.int64), n0)
    with Progress("simulate", unit="trips") as progress:
        res = simulate_many(tables, x, settings, policy=policy, seeds=seeds, what="--state",
                            progress=progress.update)
    summ = summarize(res, tables.scenario, tables.grid, settings.dt)
    summ.update(starts=n0, samples_per_start=samples, human=settings.human, policy=policy)
    files = {}
    if out is not None:
        write_csv(out, *trip_table(res))
        js = out.with_suffix(".json")
        write_json(js, "simulation-summary",
                   {**ctx, "mode": "samples" if single_start else "grid", "summary": summ})
        files.update(out=str(out), summary=str(js))
    if plot is not None:
        if single_start:
            from dataclasses import replace

            from brtcli.figures.trajectories import plot_samples

            drawn = []
            for k in range(min(samples, MAX_DRAWN_SAMPLES)):
                r1 = simulate_states(tables, states, replace(settings, seed=int(seeds[k])),
                                     policy=policy, record=True)
                drawn.append((r1["trajectory"], trip_report(r1, 0, settings)))
            meta = plot_samples(plot, tables.scenario, drawn, summ, *trip_table(res), dpi=dpi)
        else:
            from brtcli.figures.trajectories import plot_delay_histogram

            # the chart groups decision 2's two plans together
            d2 = (res["plan"] == Plan.LRC2_TIMED) | (res["plan"] == Plan.LRC2_STOP)
            shown = {**res, "plan": np.where(d2, Plan.LRC2, res["plan"])}
            meta = plot_delay_histogram(plot, tables.scenario, shown, summ, *trip_table(res),
                                        dpi=dpi)
        files.update(plot=meta["png"], plot_csv=meta["csv"], plot_json=meta["json"])
    if as_json:
        payload = {**ctx, "mode": "samples" if single_start else "grid", "summary": summ,
                   "files": files}
        if single_start:
            payload["trips"] = [trip_report(res, i, settings) for i in range(x.shape[0])]
        emit_json(payload, kind="simulation-summary")
    else:
        _print_summary(summ, ctx, files, single_start)
    return summ["violations_where_guaranteed"]


def _print_summary(s, ctx, files, single_start) -> None:
    title = "samples from one start" if single_start else "grid of starts"
    t = Table(title=f"brtcli simulate: {ctx['scenario']}, {title}", show_header=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("trips", f"{s['trips']:,} ({s['starts']:,} starts x {s['samples_per_start']} "
                       f"human{'s' if s['samples_per_start'] > 1 else ''}, {s['human']})")
    t.add_row("policy", s["policy"])
    t.add_row("decisions", ", ".join(f"{k}: {v:,}" for k, v in s["decisions"].items()))
    vg = s["violations_where_guaranteed"]
    t.add_row("violations", f"{s['violations']:,} in all; "
              + (f"[bold red]{vg:,} where a decision guarantees safety[/]" if vg
                 else "0 where a decision guarantees safety"))
    for k, v in s["by_category"].items():
        t.add_row(f"  {k}", f"{v['trips']:,} trips, {v['violations']:,} violations")
    dz = s["dilemma_starts"]
    t.add_row("dilemma-zone starts", f"{dz['trips']:,} (red light, the CHV cannot stop): "
                                     f"{dz['violations']:,} violations, {dz['human_entered_on_red']:,} "
                                     "entered on red")
    t.add_row("goal within Tw", f"{s['goal_checked'] - s['goal_late_or_missed']:,} of "
                                f"{s['goal_checked']:,} (decisions 1, 2)")
    if s["unfinished"]:
        t.add_row("unfinished", f"{s['unfinished']:,} trips not cleared by --t-end")
    for key, name in (("delay_cav", "CAV delay"), ("delay_chv", "CHV delay"),
                      ("worst_delay", "worst trip delay")):
        d = s[key]
        t.add_row(name, f"mean {_fmt(d['mean'])} s, p95 {_fmt(d['p95'])} s, max "
                        f"{_fmt(d['max'])} s")
    sw, jk = s["input_switches"], s["max_jerk"]
    t.add_row("comfort", f"input switches mean {_fmt(sw['mean'], 2)}, max {_fmt(sw['max'], 0)}; "
                         f"max jerk p95 {_fmt(jk['p95'], 1)}, max {_fmt(jk['max'], 1)} m/s^3")
    for k, v in files.items():
        t.add_row(k, v)
    out_console.print(t)
