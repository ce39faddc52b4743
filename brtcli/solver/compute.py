"""``compute``: solve a scenario's two reach-avoid problems and write its BRT store.

What sits at the store path decides what happens (``store_status``):

* nothing (or an empty folder): compute and write;
* a complete store whose every chunk verifies: reused if it is of the same solver hash (unless
  ``force``; if only the online parameters differ they are recorded in it, metadata only); of
  another scenario, replaced only with ``force`` or ``replace``;
* a damaged brtcli store: recomputed when it is of this scenario; of another (or an unknown)
  scenario only with ``force``;
* anything else (a file, a folder of other files, another program's store): never replaced.

The store path may be an fsspec URL (``s3://bucket/key/brt.zarr``, ``memory://...``): the store
is then written in place with the completion mark last (``write_store``), and its lock and
checkpoint stay local, under ``Location.state_path()`` (``BRTCLI_STATE_DIR``).

A checkpoint at ``<store>.checkpoint/`` is never dropped silently: with ``resume`` the run
continues from it (a checkpoint of another scenario or a damaged one is refused, naming it); with
``force`` it is discarded; with neither the run refuses. A lock beside the store (``.NAME.lock``)
makes a second ``compute`` on the same path refuse at once. Under the lock, temporaries left by
dead runs (``.NAME.tmp-PID``, ``.NAME.old-PID``, ``.state.PID.npz``) are removed (an old store
moved aside by a run killed between its two renames is put back).

Interruption (SIGINT/SIGTERM) at any phase stops at the next step or array boundary, saves a
checkpoint and raises ComputeInterrupted, also while the store is being written; ``resume``
continues from the checkpoint. Before any work the cost is estimated (``solver.estimate``) and a
computation that does not fit the machine's memory is refused.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from brtcli.errors import (
    CheckpointError,
    ComputeInterrupted,
    InputError,
    ResourceError,
    StoreBusyError,
    StoreError,
    StoreExistsError,
)
from brtcli.model.scenario import Scenario
from brtcli.solver.checkpoint import Checkpointer
from brtcli.solver.estimate import (
    WARN_SECONDS,
    Estimate,
    available_memory,
    estimate,
    format_bytes,
    format_seconds,
)
from brtcli.store.location import Location, location
from brtcli.store.zarr_store import (
    WriteStopped,
    is_brtcli_store_dir,
    record_online_parameters,
    remove_path,
    stale_temporaries,
    store_status,
    stored_scenario,
    write_store,
)

Notify = Callable[[str], None]


def default_store_path(sc: Scenario, root: str | Path = "artifacts") -> Location:
    return location(Path(root) / sc.name / "brt.zarr")


def store_path(out: str | Path | Location) -> Location:
    """The store path or URL as given; a local path is made absolute when it has no usable last
    component ('.', '..', '/'): such a path names a folder the user already has, never a new
    store."""
    loc = location(out)
    if loc.is_remote:
        return loc
    p = loc.local
    if p.name in ("", ".", ".."):
        p = p.resolve()
    if p.name == "":
        raise InputError(f"--out {out}: not a usable store path")
    return location(p)


def set_threads(threads: int | None) -> int:
    """Set Numba's worker count (None: leave the default); returns the count in use."""
    import numba

    if threads is not None:
        limit = numba.config.NUMBA_NUM_THREADS
        if not 1 <= threads <= limit:
            raise InputError(f"--threads: must be between 1 and {limit}, got {threads}")
        numba.set_num_threads(threads)
    return numba.get_num_threads()


def check_fits(est: Estimate) -> None:
    """ResourceError when the estimated peak memory exceeds what the machine has available."""
    avail = available_memory()
    if avail is not None and est.memory_bytes > avail:
        raise ResourceError(
            f"this computation needs about {format_bytes(est.memory_bytes)} of memory "
            f"({est.steps:,} steps on {est.grid_points:,} grid points), more than the "
            f"{format_bytes(avail)} available; use fewer grid points, fewer snapshots or a "
            "shorter solver.t_max")


@contextlib.contextmanager
def store_lock(path: Path):
    """Hold an exclusive lock on ``.NAME.lock`` beside the store; StoreBusyError at once if
    another process holds it. The lock file is removed when released."""
    import fcntl

    lock = path.with_name(f".{path.name}.lock")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StoreError(f"{path.parent}: cannot create the store's folder: {exc}") from None
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StoreError(f"{path.parent}: cannot write into the store's folder: {exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                pid = os.read(fd, 32).decode().strip() or "?"
            except OSError:
                pid = "?"
            os.close(fd)
            raise StoreBusyError(f"{path}: another brtcli compute (pid {pid}) is writing this "
                                 "store; wait for it to finish or use another --out") from None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed the file between our open and lock: take a new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)


def clean_stale(loc: Location, ckpt: Checkpointer, notify: Notify) -> None:
    """Remove what dead runs left beside the store (call under the lock: no writer is alive).
    A remote store has no temporaries (a partial one is replaced by the write)."""
    path = loc.local if not loc.is_remote else None
    for p in stale_temporaries(path) if path is not None else []:
        pid = int(p.name.rsplit("-", 1)[1])
        if pid != os.getpid() and _process_alive(pid):
            # only possible when the lock file was deleted by hand while that run held it
            notify(f"left {p} alone: process {pid}, which is writing it, is still running")
            continue
        is_old = p.name.startswith(f".{path.name}.old-")
        if is_old and not path.exists() and is_brtcli_store_dir(p):
            os.replace(p, path)
            notify(f"restored {path} from {p.name} (a run was killed while replacing it)")
            continue
        try:
            remove_path(p)
        except OSError as exc:
            raise StoreError(f"{p}: could not remove what an interrupted run left: "
                             f"{exc.strerror or exc}") from None
        notify(f"removed {p} (left by an interrupted run)")
    for p in ckpt.stale_files():
        p.unlink(missing_ok=True)
        notify(f"removed {p} (a checkpoint save that did not finish)")
    if ckpt.dir.is_dir() and not any(ckpt.dir.iterdir()):
        ckpt.dir.rmdir()


def _process_alive(pid: int) -> bool:
    """True if a process with this PID exists (a reused PID errs on the side of keeping)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


@contextlib.contextmanager
def _stop_on_signals(flag: threading.Event):
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(signum, frame):
        flag.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def compute(sc: Scenario, out: str | Path | None = None, *, resume: bool = False,
            force: bool = False, replace: bool = False, threads: int | None = None,
            checkpoint_seconds: float = 60.0, progress: Callable[[int, int, float], None] | None = None,
            notify: Notify | None = None, on_estimate: Callable[[Estimate], None] | None = None,
            on_kernels: Callable[[float | None], None] | None = None) -> dict:
    """Compute (or reuse) the store of ``sc``; returns a JSON-ready summary.

    ``progress(step, n_steps, tau)`` is called after every step; ``notify(text)`` with a line
    about each thing done besides the computation (stale files removed, a checkpoint discarded,
    a damaged store replaced); ``on_estimate(est)`` once, before the solve; ``on_kernels(None)``
    when the solver's kernels start to be prepared (``march.prepare_kernels``: compiled on
    first use, else loaded from Numba's cache) and ``on_kernels(seconds)`` when they are ready,
    before the first step. The preparation is timed apart (``kernels_s``), so ``solve_wall_s``
    and the throughput are the solve's alone. ``replace``: a complete store of another scenario
    at ``out`` is recomputed (one of this scenario is reused).
    """
    note = notify or (lambda text: None)
    out = store_path(out) if out is not None else default_store_path(sc)
    if math.isnan(checkpoint_seconds) or checkpoint_seconds < 0:
        raise InputError(f"--checkpoint-seconds: must be a number >= 0 (or inf for checkpoints "
                         f"only on interruption), got {checkpoint_seconds}")
    n_threads = set_threads(threads)
    est = estimate(sc, n_threads)
    check_fits(est)
    stop = threading.Event()  # set by SIGINT/SIGTERM from here on, acted on at the next boundary
    with _stop_on_signals(stop), store_lock(out.state_path()):
        ckpt = Checkpointer(out.state_path(), sc.hash, checkpoint_seconds, scenario_name=sc.name)
        clean_stale(out, ckpt, note)
        status, existing, why = store_status(out)
        if status == "foreign":
            raise StoreExistsError(f"{out}: is {why}, not a brtcli store; brtcli never replaces "
                                   "it (not even with --force): choose another --out or move it "
                                   "away")
        if status == "complete":
            if existing.scenario_hash == sc.hash and not force:
                if ckpt.exists():
                    ckpt.remove()
                    note(f"removed {ckpt.dir}: the store is complete, the checkpoint was left "
                         "by a run killed after writing it")
                online_updated = existing.attrs.get("online_hash") != sc.online_hash
                if online_updated:
                    record_online_parameters(out, sc)
                return {**_summary(sc, out, existing.attrs["timings"], reused=True,
                                   fractions=existing.attrs.get("tube_fractions", {})),
                        "online_parameters_updated": online_updated}
            if existing.scenario_hash != sc.hash and not force and not replace:
                raise StoreExistsError(
                    f"{out}: holds a store of scenario hash {existing.scenario_hash} "
                    f"('{existing.scenario.name}'), not {sc.hash} ('{sc.name}'); use --replace "
                    "(or --force) to replace it or --out for another path")
        if status == "damaged":
            h, name = stored_scenario(out)
            if h != sc.hash and not force:
                who = f"scenario '{name}' ({h})" if h else "an unknown scenario"
                raise StoreExistsError(f"{out}: a damaged brtcli store of {who}: {why}; use "
                                       "--force to replace it or --out for another path")
            note(f"replacing the damaged store {out} ({why})")
        state = _starting_state(sc, ckpt, resume, force, note)
        return _solve_and_write(sc, out, ckpt, state, n_threads, est, progress, on_estimate,
                                on_kernels, stop)


def _starting_state(sc, ckpt: Checkpointer, resume: bool, force: bool, note: Notify):
    """The checkpoint to continue from (None: from the start), by the rules in the module doc."""
    if not ckpt.exists():
        if ckpt.dir.exists() and not any(ckpt.dir.iterdir()):
            ckpt.remove()
        return None
    if resume:
        from brtcli.solver.march import Solver

        solver = Solver(sc)
        try:
            return ckpt.load(solver.grid.shape, solver.steps, sc.solver.snapshots)
        except CheckpointError as exc:
            if not force:
                raise CheckpointError(f"{exc}; use --force to discard it and start over, or "
                                      "--out for another path") from None
            ckpt.remove()
            note(f"discarded {ckpt.dir} (--force): {exc}")
            return None
    try:
        info = ckpt.info()
        what = (f"a checkpoint of this scenario at step {info.step}" if info.scenario_hash == sc.hash
                else f"a checkpoint of scenario '{info.scenario_name or info.scenario_hash}'")
    except CheckpointError:
        what = "a damaged checkpoint"
    if force:
        ckpt.remove()
        note(f"discarded {ckpt.dir} ({what}; --force)")
        return None
    hint = ("use --resume to continue from it or --force to discard it and start over"
            if "this scenario" in what else "use --force to discard it or --out for another path")
    raise CheckpointError(f"{ckpt.dir}: holds {what}; {hint}")


def _solve_and_write(sc, out, ckpt, state, n_threads, est, progress, on_estimate, on_kernels,
                     stop: threading.Event) -> dict:
    from brtcli.solver.march import GOALS, Solver, prepare_kernels

    solver = Solver(sc)
    resumed_from = state.step if state is not None else None
    n_steps = len(solver.steps)
    if on_estimate is not None:
        on_estimate(est)
    if on_kernels is not None:
        on_kernels(None)
    t_kernels = prepare_kernels(sc, should_stop=stop.is_set)
    if stop.is_set():
        kept = f"; the checkpoint in {ckpt.dir} is kept" if state is not None else ""
        raise ComputeInterrupted("interrupted while preparing the solver kernels, before the "
                                 f"first step: nothing was computed or written at {out}{kept}")
    if on_kernels is not None:
        on_kernels(t_kernels)

    def on_step(st):
        ckpt.maybe_save(st)
        if progress is not None:
            progress(st.step, n_steps, st.tau)

    t0 = time.perf_counter()
    result = solver.run(state, on_step=on_step, should_stop=stop.is_set)
    live = result.state
    if live.step < n_steps:
        ckpt.save(live)
        raise ComputeInterrupted(
            f"interrupted at step {live.step}/{n_steps} (tau = {live.tau:.3f} s); checkpoint "
            f"saved in {ckpt.dir}; rerun with --resume to continue")
    t_solve = time.perf_counter() - t0
    fractions = {str(g): float(np.isfinite(live.tw[g]).mean()) for g in GOALS}
    timings = {
        "kernels_s": round(t_kernels, 3),
        "solve_wall_s": round(t_solve, 3),
        "steps": n_steps,
        "steps_this_run": n_steps - (resumed_from or 0),
        "dt_s": solver.dt,
        "point_updates": result.point_updates,
        "mupdates_per_s": round(result.point_updates / max(result.wall_s, 1e-9) / 1e6, 2),
        "threads": n_threads,
        "resumed_from_step": resumed_from,
    }
    t1 = time.perf_counter()
    try:
        write_store(out, sc, solver.grid, live.value, live.tw, live.snapshots,
                    solver.scheme.to_dict(), timings, extra_attrs={"tube_fractions": fractions},
                    should_stop=stop.is_set)
    except WriteStopped:
        ckpt.save(live)
        raise ComputeInterrupted(
            f"interrupted while writing the store (nothing written at {out}); the solved "
            f"state is saved in {ckpt.dir}; rerun with --resume to write the store") from None
    except StoreError as exc:
        try:
            ckpt.save(live)
            kept = f"the solved state is saved in {ckpt.dir} (--resume writes the store)"
        except CheckpointError as exc2:
            kept = f"the solved state could not be saved either ({exc2})"
        raise StoreError(f"{exc}; {kept}") from None
    timings["store_write_s"] = round(time.perf_counter() - t1, 3)
    ckpt.remove()
    summary = _summary(sc, out, timings, reused=False, fractions=fractions)
    summary["estimate"] = est.to_dict()
    return summary


def describe_estimate(est: Estimate) -> tuple[str, bool]:
    """A one-line description of an estimate, and whether it deserves a warning (hours)."""
    text = (f"{est.steps:,} steps on {est.grid_points:,} grid points, about "
            f"{format_bytes(est.memory_bytes)} of memory and {format_seconds(est.seconds)} on "
            f"{est.threads} thread{'s' if est.threads != 1 else ''}")
    return text, est.seconds >= WARN_SECONDS


def _summary(sc: Scenario, out: Path, timings: dict, reused: bool, fractions: dict) -> dict:
    return {
        "scenario": sc.name,
        "scenario_hash": sc.hash,
        "online_hash": sc.online_hash,
        "store": str(out),
        "reused": reused,
        "grid": list(sc.grid.points),
        "grid_points": int(np.prod(sc.grid.points)),
        "t_max_s": sc.solver.t_max,
        "accuracy": sc.solver.accuracy,
        "tube_fractions": fractions,
        **{k: v for k, v in timings.items()},
    }
