"""``brtcli verify STORE``: falsify a store's safety guarantees by closed-loop simulation against
strong humans; with ``--repair``, write a certified store (docs/verify.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from brtcli.cli.output import FIRST_USE, emit_json, err_console, fail, out_console, write_csv
from brtcli.cli.sim_options import ControllerStep
from brtcli.errors import BrtError, InputError
from brtcli.store.lookup import DEFAULT_RULE as DEFAULT_LOOKUP_RULE
from brtcli.store.lookup import RULES as LOOKUP_RULES


def verify_command(
    store: Annotated[str, typer.Argument(metavar="STORE", help="BRT store (from 'brtcli compute'): a path or "
                                              "a URL (s3://bucket/key/brt.zarr).")],
    starts: Annotated[int, typer.Option("--starts", help="Random off-grid starts (iid; before "
                                                         "and inside the control zone).")] = 100_000,
    tube_nodes: Annotated[str, typer.Option(
        "--tube-nodes", help="Tube nodes per goal run with that goal's plan: a number (a seeded "
                             "random subset), 'all', or 0.")] = "20000",
    adversaries: Annotated[str, typer.Option(
        "--adversaries", help="Comma-separated humans: worst (d*), random, switch (random "
                              "bang-bang), search (bang-bang, switch times searched).")]
        = "worst,random,switch,search",
    threshold: Annotated[float | None, typer.Option(
        "--threshold", help="Least-restrictive threshold th (m, <= 0) [default: the "
                            "scenario's].")] = None,
    rule: Annotated[str, typer.Option(
        "--rule", help="Least-restrictive rule: lookahead (the simulator's default) or "
                       "literal (the paper's eq. 20).")] = "lookahead",
    lookup_rule: Annotated[str | None, typer.Option(
        "--lookup-rule", help="How the decision at the trigger reads Tw between grid nodes: "
                              f"{' or '.join(LOOKUP_RULES)} (docs/decide.md) [default: "
                              f"{DEFAULT_LOOKUP_RULE}, decide's].")] = None,
    dt: ControllerStep = 0.01,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the starts and humans.")] = 0,
    beta: Annotated[float, typer.Option(
        "--beta", help="1 - confidence of the statistical statement.")] = 1e-3,
    focus_gap: Annotated[float, typer.Option(
        "--focus-gap", help="search: the starts whose smallest gap (s) under the other humans "
                            "is below this are searched.")] = 0.05,
    repair: Annotated[bool, typer.Option(
        "--repair", help="Repair by a value margin from the failures, re-verify with fresh "
                         "samples until none fails, write the certified store to --out.")] = False,
    out: Annotated[str | None, typer.Option(
        "--out", metavar="PATH|URL", help="--repair: the certified store, a path or URL [default: "
                      "NAME.certified.zarr beside STORE].")] = None,
    max_rounds: Annotated[int, typer.Option("--max-rounds", help="--repair: most rounds.")] = 6,
    worst: Annotated[Path | None, typer.Option(
        "--worst", help="Write the trips with the smallest gaps (failures first) and their "
                        "states to FILE.csv.")] = None,
    worst_count: Annotated[int, typer.Option("--worst-count", help="Rows of --worst.")] = 50,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON on stdout.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Falsify the store's guarantees by closed-loop trips; exit 5 on a failure."""
    try:
        _run(store, starts, tube_nodes, adversaries, threshold, rule, lookup_rule, dt, seed, beta,
             focus_gap, repair, out, max_rounds, worst, worst_count, as_json, quiet)
    except BrtError as exc:
        fail(exc)


def _nodes(text: str) -> int | None:
    t = text.strip().lower()
    if t == "all":
        return None
    try:
        k = int(t)
    except ValueError:
        raise InputError(f"--tube-nodes {text!r}: a number of nodes per goal, 'all' or 0") from None
    if k < 0:
        raise InputError(f"--tube-nodes {text!r}: must be >= 0")
    return k


def _run(store_path, starts, tube_nodes, adversaries, threshold, rule, lookup_rule, dt, seed,
         beta, focus_gap, repair, out, max_rounds, worst, worst_count, as_json, quiet) -> None:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from brtcli.certify import falsify as fz
    from brtcli.certify.certificate import status_line
    from brtcli.certify.sim_api import load_tables
    from brtcli.store.zarr_store import open_store

    st = fz.VerifySettings(starts=starts, tube_nodes=_nodes(tube_nodes),
                           adversaries=tuple(a.strip() for a in adversaries.split(",") if a.strip()),
                           threshold=threshold, rule=rule, lookup_rule=lookup_rule, dt=dt,
                           seed=seed, beta=beta,
                           focus_gap=focus_gap)
    st.validate()
    if worst is not None and worst.suffix.lower() != ".csv":
        raise InputError(f"--worst {worst}: must end in .csv")
    if worst_count < 1:
        raise InputError(f"--worst-count: must be >= 1, got {worst_count}")
    if out is not None and not repair:
        raise InputError("--out: only with --repair (the certified store)")
    if max_rounds < 1:
        raise InputError(f"--max-rounds: must be >= 1, got {max_rounds}")
    store = open_store(store_path)
    if repair:
        from brtcli.store.location import location
        from brtcli.store.zarr_store import remote_entries

        out = location(out) if out else store.path.with_name(f"{store.path.stem}.certified.zarr")
        if out.resolve() == store.path.resolve():
            raise InputError(f"--out {out}: is the store being verified; choose another path")
        if out.is_remote:
            names = remote_entries(out)
            foreign = bool(names) and "zarr.json" not in names
        else:
            foreign = out.local.exists() and not (out.local / "zarr.json").is_file()
        if foreign:
            raise InputError(f"--out {out}: exists and is not a Zarr store; refusing to replace it")
    tables = load_tables(store)
    sc = store.scenario
    cols = [TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,}"),
            TimeRemainingColumn()]
    show = err_console.is_terminal and not quiet
    rounds_log = []
    with Progress(*cols, console=err_console, disable=not show, transient=True) as bar:
        task = bar.add_task("verifying", total=1)

        def progress(done, total, what):
            bar.update(task, completed=done, total=total, description=f"trips ({what})")

        bar.update(task, description="preparing kernels")  # a cold Numba cache compiles them
        kernels_s = fz.prepare_kernels(tables, st)
        if repair:
            from brtcli.certify.repair import certify, write_certified_store

            def log(rec):
                rounds_log.append(rec)
                if show:
                    err_console.print(f"round {rec['round']}: {rec['trips']:,} trips, "
                                      f"{rec['failures']} failures, margin {rec['margin']}")

            res = certify(tables, st, max_rounds=max_rounds, progress=progress, log=log)
            f = res.final
        else:
            f = fz.falsify(tables, st, progress=progress)
    summ = fz.summary(f, sc)
    summ["kernels_s"] = round(kernels_s, 3)  # before the timed trips, not in their wall time
    files = {}
    if worst is not None:
        write_csv(worst, *fz.worst_rows(f, worst_count))
        files["worst"] = str(worst)
    ctx = {"store": str(store.path), "scenario": sc.name, "scenario_hash": store.scenario_hash,
           "grid": list(store.grid.shape),
           "store_certificate": status_line(store, st.threshold_for(sc), st.rule,
                                            lookup_rule=st.lookup)}
    payload = {**ctx, "summary": summ, "files": files}
    if repair:
        payload["repair"] = {"certified": res.certified, "margin": res.margins,
                             "rounds": res.rounds}
        if res.certified:
            write_certified_store(store, out, res)
            files["certified_store"] = str(out)
    if as_json:
        emit_json(payload, kind="verification")
    else:
        _print(summ, ctx, payload.get("repair"), files)
    if repair and not res.certified:
        raise fz.VerificationFailed(f"no certificate after {max_rounds} rounds: the last fresh "
                                    f"sample still has {summ['failures']} failures")
    if not repair and summ["failures"]:
        raise fz.VerificationFailed(f"{summ['failures']} failures where a decision guarantees "
                                    "safety" + (f" (see {worst})" if worst else
                                                " (--worst FILE.csv lists them)"))


def _print(s, ctx, rep, files) -> None:
    t = Table(title=f"brtcli verify: {ctx['scenario']} ({'x'.join(map(str, ctx['grid']))})",
              show_header=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    st = s["settings"]
    t.add_row("store", ctx["store"])
    t.add_row("certificate", ctx["store_certificate"])
    t.add_row("controller", f"th = {st['threshold']:g} m, {st['rule']} rule, dt = {st['dt']:g} s, "
                            f"{st['lookup_rule']} lookup rule at the trigger")
    t.add_row("starts", ", ".join(f"{k}: {v:,}" for k, v in s["starts"].items()))
    t.add_row("random decisions", ", ".join(f"{k}: {v:,}" for k, v in s["decisions_random"].items())
              + f" ({s['dilemma_random']:,} red in the dilemma zone, not guaranteed)")
    t.add_row("kernels", f"{s['kernels_s']} s ({FIRST_USE}; not in the trips' time)")
    t.add_row("trips", f"{s['trips']:,} in {s['wall_s']:.1f} s ({s['trips_per_s']:,.0f} trips/s)")
    fl = s["failures"]
    t.add_row("failures", f"[bold red]{fl:,} where a decision guarantees safety[/]" if fl
              else "0 where a decision guarantees safety")
    out_console.print(t)
    a = Table(title="failures (violations where guaranteed) by adversary and start")
    a.add_column("category")
    names = list(s["adversaries"])
    for n in names:
        a.add_column(n, justify="right")
    cats = list(dict.fromkeys(c for n in names for c in s["adversaries"][n]["by_category"]))
    for c in cats:
        cells = []
        for n in names:
            r = s["adversaries"][n]["by_category"].get(c)
            cells.append("-" if r is None else f"{r['failures']:,} / {r['starts']:,}")
        a.add_row(c, *cells)
    a.add_row("smallest gap (s)", *[("-" if s["adversaries"][n]["smallest_gap_s"] is None else
                                     f"{s['adversaries'][n]['smallest_gap_s']:.3f}") for n in names])
    out_console.print(a)
    for n, v in s["statistics"].items():
        out_console.print(f"{n}: {v['statement']}")
    if rep is not None:
        out_console.print(f"repair: {'certified' if rep['certified'] else 'NOT certified'}, "
                          f"margin goal 1 = {rep['margin'][0]:.3f} m, goal 2 = "
                          f"{rep['margin'][1]:.3f} m after {len(rep['rounds'])} round(s)")
    for k, v in files.items():
        out_console.print(f"{k}: {v}")

