"""``brtcli compute SCENARIO.yaml``: solve and write the BRT store."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from brtcli.cli.output import FIRST_USE, NOTE_SECONDS, emit_json, err_console, fail, out_console
from brtcli.errors import BrtError


def compute_command(
    scenario: Annotated[Path, typer.Argument(help="Scenario YAML file (e.g. scenarios/paper.yaml).")],
    out: Annotated[str | None, typer.Option(
        "--out", metavar="PATH|URL", show_default="artifacts/<scenario name>/brt.zarr",
        help="Store path, or an fsspec URL (s3://bucket/key/brt.zarr, memory://...; the lock "
             "and checkpoint of a remote store stay local, in BRTCLI_STATE_DIR).")] = None,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Continue from the checkpoint <store>.checkpoint/ (refused if it "
                         "is of another scenario or damaged).")] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Recompute even if a complete store of this scenario exists; replace "
                        "a brtcli store of another scenario; discard a checkpoint. Never "
                        "replaces anything that is not a brtcli store.")] = False,
    replace: Annotated[bool, typer.Option(
        "--replace", help="Replace a complete store of another scenario at the path; a store "
                          "of this scenario is still reused (for make and CI).")] = False,
    threads: Annotated[int | None, typer.Option(
        "--threads", show_default="all cores", help="Numba worker threads.")] = None,
    checkpoint_seconds: Annotated[float, typer.Option(
        "--checkpoint-seconds", help="Least wall time between checkpoints (s), longer "
                                     "when saving is slow (saves take at most 5 % of the "
                                     "wall time); 0 checkpoints every step, inf only on "
                                     "interruption.")] = 60.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Solve both reach-avoid HJI problems of a scenario and write its Zarr store."""
    from brtcli.model.scenario import load_scenario
    from brtcli.solver.compute import compute, describe_estimate

    try:
        sc = load_scenario(scenario)
        bar = not quiet and (err_console.is_terminal or _force_bar())
        progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                            TextColumn("{task.completed}/{task.total} steps"),
                            TextColumn("tau {task.fields[tau]:.2f} s"), TimeElapsedColumn(),
                            TimeRemainingColumn(), console=err_console, disable=not bar)
        log_lines = not quiet and not bar  # logs (CI, make | tee): a plain line every 10 %
        started = [time.monotonic()]  # of the march, once the kernels are ready (on_kernels)
        with progress:
            task = progress.add_task(f"HJI {sc.name}", total=None, tau=0.0)
            last_decile = [0]

            def on_progress(step, n_steps, tau):
                progress.update(task, completed=step, total=n_steps, tau=tau)
                decile = 10 * step // n_steps
                if log_lines and decile > last_decile[0]:
                    last_decile[0] = decile
                    el = time.monotonic() - started[0]
                    eta = el / max(step, 1) * (n_steps - step)
                    err_console.print(f"compute {sc.name}: {10 * decile:3d}% step {step}/{n_steps} "
                                      f"tau {tau:.2f} s, elapsed {el:.0f} s, eta {eta:.0f} s",
                                      highlight=False)

            def on_estimate(est):
                progress.update(task, total=est.steps)
                text, long = describe_estimate(est)
                if long:
                    err_console.print(f"[bold yellow]warning:[/] compute {sc.name}: {text}; it "
                                      "checkpoints every --checkpoint-seconds, --resume continues "
                                      "after an interruption", highlight=False, soft_wrap=True)
                elif not quiet:
                    err_console.print(f"compute {sc.name}: {text}", highlight=False,
                                      soft_wrap=True)

            def on_kernels(seconds):
                if seconds is None:  # a cold Numba cache compiles for a minute or more
                    progress.update(task, description=f"HJI {sc.name}: preparing kernels")
                    if log_lines:
                        err_console.print(f"compute {sc.name}: preparing the solver kernels "
                                          f"({FIRST_USE})", highlight=False, soft_wrap=True)
                    return
                progress.update(task, description=f"HJI {sc.name}")
                started[0] = time.monotonic()
                if not quiet and seconds >= NOTE_SECONDS:
                    err_console.print(f"compute {sc.name}: solver kernels ready in "
                                      f"{seconds:.1f} s ({FIRST_USE}; not in the solve time)",
                                      highlight=False, soft_wrap=True)

            def notify(text):
                err_console.print(f"note: {text}", highlight=False, soft_wrap=True)

            summary = compute(sc, out, resume=resume, force=force, replace=replace,
                              threads=threads,
                              checkpoint_seconds=checkpoint_seconds, progress=on_progress,
                              notify=notify, on_estimate=on_estimate, on_kernels=on_kernels)
    except BrtError as exc:
        fail(exc)
    summary["peak_rss_mib"] = _peak_rss_mib()
    if as_json:
        emit_json(summary, kind="compute")
        return
    _print_summary(summary)


def _peak_rss_mib() -> float | None:
    """This process's peak resident memory (MiB), where the platform reports it.

    Linux: ``VmHWM`` of /proc/self/status, the high-water mark of this program's own memory.
    ``ru_maxrss`` is only the fallback: it starts from the parent's resident size at the fork
    (Linux keeps it across exec), so a compute started by a large process would report the
    parent's memory, not its own."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024, 1)  # kB
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource
    except ImportError:  # not on Windows
        return None
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(kib / 1024, 1)  # Linux reports KiB


def _force_bar() -> bool:
    import os

    return os.environ.get("BRTCLI_PROGRESS") == "1"


def _print_summary(s: dict) -> None:
    t = Table(title=f"brtcli compute: {s['scenario']}", show_header=False)
    t.add_column("what", style="bold")
    t.add_column("value")
    t.add_row("store", s["store"] + ("  (reused, same scenario hash)" if s["reused"] else ""))
    t.add_row("scenario hash", f"{s['scenario_hash']} (solver), {s['online_hash']} (online)"
              + ("  online parameters recorded" if s.get("online_parameters_updated") else ""))
    t.add_row("grid", " x ".join(map(str, s["grid"])) + f"  ({s['grid_points']:,} points)")
    t.add_row("horizon", f"{s['t_max_s']} s, accuracy {s['accuracy']}")
    t.add_row("steps", f"{s.get('steps')} (dt {s.get('dt_s', 0):.4f} s)")
    if s.get("kernels_s") is not None:
        t.add_row("kernels", f"{s['kernels_s']} s ({FIRST_USE})")
    t.add_row("solve wall time", f"{s.get('solve_wall_s')} s")
    t.add_row("throughput", f"{s.get('mupdates_per_s')} M point-updates/s "
                            f"on {s.get('threads')} threads")
    if s.get("peak_rss_mib") is not None:
        t.add_row("peak memory", f"{s['peak_rss_mib']:.0f} MiB (resident)")
    fr = s.get("tube_fractions", {})
    t.add_row("tube volume", ", ".join(f"goal {g}: {100 * f:.1f}%" for g, f in fr.items()))
    if s.get("resumed_from_step") is not None:
        t.add_row("resumed", f"from step {s['resumed_from_step']}")
    out_console.print(t)
