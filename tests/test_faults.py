"""Fault injection: damaged stores, checkpoints, concurrent runs, interrupted writes, bad outputs.

Every command that reads a store must refuse a damaged one with exit code 3 and one line naming
the array (and the chunk), never a traceback and never an answer computed from fill values.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from brtcli.cli.app import app
from brtcli.errors import (
    CheckpointError,
    ResourceError,
    StoreBusyError,
    StoreError,
    StoreExistsError,
)
from brtcli.model.scenario import with_overrides
from brtcli.solver.checkpoint import Checkpointer
from brtcli.solver.compute import compute, describe_estimate
from brtcli.solver.estimate import count_steps, estimate
from brtcli.solver.march import Solver, schedule
from brtcli.store.zarr_store import open_store

from .conftest import SCENARIOS

runner = CliRunner()
CHUNK0 = ("c", "0", "0", "0", "0")


def _copy(store, tmp_path, name="damaged.zarr"):
    dst = tmp_path / name
    shutil.copytree(store.path, dst)
    return dst


def _chunk(path, array, cid=CHUNK0):
    return path.joinpath(array, *cid)


def _edit_json(path, fn):
    meta = json.loads(path.read_text())
    fn(meta)
    path.write_text(json.dumps(meta))


# -- the damages ---------------------------------------------------------------------------------
def delete_chunk(p, array, cid):
    _chunk(p, array, cid).unlink()
    return ["missing"]


def truncate_chunk(p, array, cid):
    f = _chunk(p, array, cid)
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    return ["cannot be read or decoded"]


def garble_chunk(p, array, cid):
    f = _chunk(p, array, cid)
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside the compressed stream
    f.write_bytes(bytes(data))
    return [array]


def swap_chunk(p, array, cid):
    other = array.replace("goal1", "goal2") if "goal1" in array else array.replace("goal2", "goal1")
    src, dst = _chunk(p, other, cid), _chunk(p, array, cid)
    assert src.read_bytes() != dst.read_bytes()
    shutil.copyfile(src, dst)
    return ["checksum"]


CHUNK_FAULTS = [delete_chunk, truncate_chunk, garble_chunk, swap_chunk]


def _edit_array_meta(p, array, fn):
    """Edit an array's metadata where the readers read it (its consolidated copy in the root
    zarr.json) and in its own zarr.json."""
    _edit_json(p / array / "zarr.json", fn)
    _edit_json(p / "zarr.json", lambda m: fn(m["consolidated_metadata"]["metadata"][array]))


def edit_shape(p, array, cid):
    _edit_array_meta(p, array, lambda m: m.__setitem__("shape", [*m["shape"][:-1], m["shape"][-1] - 1]))
    return ["shape"]


def edit_dtype(p, array, cid):
    _edit_array_meta(p, array, lambda m: m.__setitem__("data_type", "float64"))
    return ["data type"]


def break_array_json(p, array, cid):
    (p / array / "zarr.json").write_text('{"zarr_format": 3, "node_type": "array", ')
    _edit_json(p / "zarr.json", lambda m: m["consolidated_metadata"]["metadata"].__setitem__(
        array, {"zarr_format": 3, "node_type": "array"}))
    return ["unreadable"]


def remove_scenario_attr(p, array, cid):
    _edit_json(p / "zarr.json", lambda m: m["attributes"].pop("scenario"))
    return ["scenario"]


def remove_manifest_attr(p, array, cid):
    _edit_json(p / "zarr.json", lambda m: m["attributes"].pop("arrays"))
    return ["manifest"]


def break_root_json(p, array, cid):
    (p / "zarr.json").write_text("{not json")
    return ["metadata"]


METADATA_FAULTS = [edit_shape, edit_dtype, break_array_json, remove_scenario_attr,
                   remove_manifest_attr, break_root_json]


# the reading commands, each with the array whose chunk (0, 0, 0, 0) it certainly reads
def _commands(store, out):
    return {
        "decide": (["decide", str(store), "--state", "0,1,0,1"], "goal1_tw"),
        "simulate": (["simulate", str(store), "--state", "0,10,2,8"], "goal1_tw"),
        "compare-fcfs": (["compare-fcfs", str(store), "--at", "s1=0,v1=10,s2=2",
                          "--sweep", "v2=0:20:3"], "goal1_tw"),
        "chart decision": (["chart", "decision", str(store), "--out", str(out / "d.png")],
                           "goal1_tw"),
        "chart value": (["chart", "value", str(store), "--out", str(out / "v.png")],
                        "goal1_value_snapshots"),
        "chart all": (["chart", "all", str(store), "--out-dir", str(out / "all")], "goal1_tw"),
    }


COMMANDS = ["decide", "simulate", "compare-fcfs", "chart decision", "chart value", "chart all"]


def _assert_refused(res, needles):
    assert res.exit_code == 3, (res.exit_code, res.output)
    assert isinstance(res.exception, SystemExit), res.exception
    text = res.stderr
    assert "Traceback" not in res.output and "Traceback" not in text
    assert text.startswith("error:") and text.count("\n") == 1, text
    for n in needles:
        assert n in text, (n, text)


@pytest.mark.parametrize("fault", CHUNK_FAULTS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("command", COMMANDS)
def test_every_reading_command_refuses_a_damaged_chunk(smoke_store, tmp_path, command, fault):
    p = _copy(smoke_store, tmp_path)
    args, array = _commands(p, tmp_path)[command]
    cid = CHUNK0 if "snapshots" not in array else ("c", "0", "0", "0", "0", "0")
    needles = fault(p, array, cid)
    res = runner.invoke(app, args)
    _assert_refused(res, [array, "chunk c/0/0/0/0", *needles])
    assert not (tmp_path / "d.png").exists() and not (tmp_path / "v.png").exists()


@pytest.mark.parametrize("fault", METADATA_FAULTS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("command", COMMANDS)
def test_every_reading_command_refuses_damaged_metadata(smoke_store, tmp_path, command, fault):
    p = _copy(smoke_store, tmp_path)
    args, _ = _commands(p, tmp_path)[command]
    needles = fault(p, "goal2_tw", CHUNK0)
    _assert_refused(res := runner.invoke(app, args), needles)
    assert str(p) in res.stderr


def test_a_permission_denied_chunk_is_refused(smoke_store, tmp_path, monkeypatch):
    """chmod 000 on a chunk; as root (who reads anything) the store's file read is made to fail
    the way the kernel fails it for other users."""
    p = _copy(smoke_store, tmp_path)
    f = _chunk(p, "goal1_tw")
    f.chmod(0)
    if os.geteuid() == 0:
        import zarr.storage._local as local

        real = local._get

        def denied(path, *a, **k):
            if os.path.samefile(path, f):
                raise PermissionError(13, "Permission denied", str(path))
            return real(path, *a, **k)

        monkeypatch.setattr(local, "_get", denied)
    for command in ("decide", "simulate", "chart decision"):
        args, _ = _commands(p, tmp_path)[command]
        _assert_refused(runner.invoke(app, args), ["goal1_tw", "chunk c/0/0/0/0", "Permission denied"])


def test_a_deleted_chunk_far_from_the_state_does_not_change_the_answer_nor_pass_silently(
        smoke_store, tmp_path):
    """The issue's case: goal1_tw chunk c/0/1/0/0 deleted. simulate and compare-fcfs read whole
    arrays and refuse; decide of a state whose cell lies in chunk (0, 0, 0, 0) answers exactly
    as from the intact store, and refuses a state that needs the missing chunk."""
    p = _copy(smoke_store, tmp_path)
    delete_chunk(p, "goal1_tw", ("c", "0", "1", "0", "0"))
    for args in (["simulate", str(p), "--state", "0,10,2,8"],
                 ["compare-fcfs", str(p), "--at", "s1=0,v1=10,s2=2", "--sweep", "v2=0:20:3"]):
        _assert_refused(runner.invoke(app, args), ["goal1_tw", "chunk c/0/1/0/0", "missing"])
    near = runner.invoke(app, ["decide", str(p), "--state", "0,1,0,1", "--json"])
    ref = runner.invoke(app, ["decide", str(smoke_store.path), "--state", "0,1,0,1", "--json"])
    assert near.exit_code == 0 and near.stdout == ref.stdout
    _assert_refused(runner.invoke(app, ["decide", str(p), "--state", "0,20,0,1"]),
                    ["chunk c/0/1/0/0"])


def test_the_library_reader_verifies_whole_and_partial_reads(smoke_store, tmp_path):
    p = _copy(smoke_store, tmp_path)
    swap_chunk(p, "goal2_value", ("c", "1", "0", "0", "0"))
    st = open_store(p)  # metadata is intact
    np.testing.assert_array_equal(st.value(2)[:16, :, :, :], smoke_store.value(2)[:16])
    assert st.value(2)[0, 3, 4, 5] == smoke_store.value(2)[0, 3, 4, 5]
    with pytest.raises(StoreError, match=r"goal2_value', chunk c/1/0/0/0: does not match"):
        st.value(2)[...]
    with pytest.raises(StoreError, match="c/1/0/0/0"):
        open_store(p, verify=True)


# -- compute over damaged stores, folders and files ------------------------------------------------
@pytest.fixture()
def small(smoke_scenario):
    return with_overrides(smoke_scenario, name="small", grid__points=11)


def test_compute_recomputes_a_damaged_store_of_its_own_scenario(small, tmp_path):
    out = tmp_path / "brt.zarr"
    compute(small, out)
    def only_own_doc():  # the array's own document only: caught by the full verification
        _edit_json(out / "goal1_tw" / "zarr.json", lambda m: m.__setitem__("data_type", "float64"))

    for damage in (lambda: delete_chunk(out, "goal2_tw", CHUNK0),
                   lambda: edit_dtype(out, "goal1_value", CHUNK0), only_own_doc):
        damage()
        notes = []
        s = compute(small, out, notify=notes.append)
        assert not s["reused"] and any("replacing the damaged store" in n for n in notes), notes
        open_store(out, verify=True)
    assert compute(small, out)["reused"]


def test_full_verification_checks_each_array_document_against_the_consolidated_copy(
        smoke_store, tmp_path):
    """Readers use the consolidated metadata; a damaged array document of its own (what a
    reader without consolidation would read) is caught by verify, naming the array."""
    p = _copy(smoke_store, tmp_path)
    _edit_json(p / "goal2_value" / "zarr.json", lambda m: m.__setitem__("shape", [1, 1, 1, 1]))
    open_store(p)  # the readers' copy is intact
    with pytest.raises(StoreError, match=r"'goal2_value'.*differs from the consolidated copy"):
        open_store(p, verify=True)
    (p / "goal1_tw" / "zarr.json").unlink()
    with pytest.raises(StoreError, match=r"'goal1_tw': unreadable metadata"):
        open_store(p, verify=True)


def test_force_never_replaces_what_is_not_a_brtcli_store(small, tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("years of work")
    with pytest.raises(StoreExistsError, match="not a brtcli store.*not even with --force"):
        compute(small, folder, force=True)
    assert (folder / "thesis.tex").read_text() == "years of work"
    f = tmp_path / "notes.txt"
    f.write_text("keep")
    with pytest.raises(StoreExistsError, match="a file"):
        compute(small, f, force=True)
    assert f.read_text() == "keep" and sorted(x.name for x in tmp_path.iterdir()) == ["mine", "notes.txt"]
    # a brtcli store with a file of the user's inside is not only brtcli's either
    out = tmp_path / "brt.zarr"
    compute(small, out)
    (out / "README").write_text("mine")
    with pytest.raises(StoreExistsError):
        compute(small, out, force=True)
    # the CLI: '--out .' is the current folder, refused without a traceback
    r = subprocess.run([sys.executable, "-m", "brtcli", "compute", str(SCENARIOS / "smoke.yaml"),
                        "--out", ".", "--force"], cwd=folder, capture_output=True, text=True)
    assert r.returncode == 3 and "not a brtcli store" in r.stderr and "Traceback" not in r.stderr
    assert "--force to replace" not in r.stderr
    assert (folder / "thesis.tex").exists()


def test_force_replaces_a_brtcli_store_of_another_scenario_leaving_no_debris(small, tmp_path):
    out = tmp_path / "brt.zarr"
    compute(small, out)
    other = with_overrides(small, limits__d_max=0.5)
    with pytest.raises(StoreExistsError, match="--force"):
        compute(other, out)
    assert compute(other, out, force=True)["scenario_hash"] == other.hash
    assert open_store(out, verify=True).scenario_hash == other.hash
    assert sorted(x.name for x in tmp_path.iterdir()) == ["brt.zarr"]


# -- checkpoints --------------------------------------------------------------------------------
def _checkpoint_of(sc, out, step=3):
    """A real checkpoint of ``sc`` after ``step`` steps, as an interrupted run leaves it."""
    solver = Solver(sc)
    n = [0]
    res = solver.run(should_stop=lambda: n[0] >= step, on_step=lambda st: n.__setitem__(0, st.step))
    Checkpointer(out, sc.hash, 60.0, scenario_name=sc.name).save(res.state)
    return res.state


def test_a_present_checkpoint_is_never_dropped_silently(small, tmp_path):
    out = tmp_path / "brt.zarr"
    _checkpoint_of(small, out)
    with pytest.raises(CheckpointError, match="step 3.*--resume.*--force"):
        compute(small, out)
    assert (tmp_path / "brt.zarr.checkpoint" / "state.npz").is_file()
    assert compute(small, out, resume=True)["resumed_from_step"] == 3
    _checkpoint_of(small, out)
    notes = []
    s = compute(small, out, force=True, notify=notes.append)
    assert s["resumed_from_step"] is None and any("discarded" in n for n in notes)


def test_a_foreign_checkpoint_is_refused_naming_its_scenario(small, tmp_path):
    out = tmp_path / "brt.zarr"
    other = with_overrides(small, name="elsewhere", limits__u_max=2.0)
    _checkpoint_of(other, out)
    with pytest.raises(CheckpointError, match="scenario 'elsewhere'"):
        compute(small, out, resume=True)
    with pytest.raises(CheckpointError, match="scenario 'elsewhere'"):
        compute(small, out)
    assert (tmp_path / "brt.zarr.checkpoint" / "state.npz").is_file()


def test_a_corrupt_checkpoint_is_refused_without_traceback(small, tmp_path):
    out = tmp_path / "brt.zarr"
    _checkpoint_of(small, out)
    ck = tmp_path / "brt.zarr.checkpoint" / "state.npz"
    ck.write_bytes(ck.read_bytes()[:1000])
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(small.to_dict()))
    r = runner.invoke(app, ["compute", str(path), "--out", str(out), "--resume", "-q"])
    assert r.exit_code == 3 and "checkpoint is damaged" in r.stderr and "--force" in r.stderr
    assert isinstance(r.exception, SystemExit)
    r = runner.invoke(app, ["compute", str(path), "--out", str(out), "--resume", "--force", "-q"])
    assert r.exit_code == 0, r.output


# -- stale temporaries, interrupted writes, locks ---------------------------------------------------
def test_stale_temporaries_of_dead_runs_are_removed_by_the_next_run(small, tmp_path):
    out = tmp_path / "brt.zarr"
    compute(small, out)
    dead = 2**22 + 12345  # above the default pid_max: no such process
    shutil.copytree(out, tmp_path / f".brt.zarr.tmp-{dead}")
    shutil.copytree(out, tmp_path / f".brt.zarr.old-{dead}")
    ck = tmp_path / "brt.zarr.checkpoint"
    ck.mkdir()
    (ck / f".state.{dead}.npz").write_bytes(b"partial")
    notes = []
    assert compute(small, out, notify=notes.append)["reused"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["brt.zarr"], notes
    assert len(notes) >= 3


def test_an_old_store_moved_aside_by_a_killed_replacement_is_put_back(small, tmp_path):
    out = tmp_path / "brt.zarr"
    compute(small, out)
    os.replace(out, tmp_path / ".brt.zarr.old-999999999")
    notes = []
    assert compute(small, out, notify=notes.append)["reused"]
    assert any("restored" in n for n in notes)


def test_sigterm_during_the_store_write_leaves_a_checkpoint_and_no_partial_directory(
        small, tmp_path, monkeypatch):
    import brtcli.store.zarr_store as store_mod

    out = tmp_path / "brt.zarr"
    real = store_mod._array
    calls = {"n": 0}

    def signalled(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` from another shell
        return real(*a, **k)

    monkeypatch.setattr(store_mod, "_array", signalled)
    from brtcli.errors import ComputeInterrupted

    with pytest.raises(ComputeInterrupted, match="while writing the store"):
        compute(small, out)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["brt.zarr.checkpoint"]
    monkeypatch.setattr(store_mod, "_array", real)
    s = compute(small, out, resume=True)
    assert s["steps_this_run"] == 0 and s["resumed_from_step"] == s["steps"]
    open_store(out, verify=True)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["brt.zarr"]


def test_a_second_compute_on_the_same_out_refuses_at_once(paper_scenario, tmp_path):
    sc = with_overrides(paper_scenario, name="busy", grid__points=25)
    path = tmp_path / "busy.yaml"
    path.write_text(yaml.safe_dump(sc.to_dict()))
    out = tmp_path / "brt.zarr"
    cmd = [sys.executable, "-m", "brtcli", "compute", str(path), "--out", str(out), "-q",
           "--threads", "1"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lock = tmp_path / ".brt.zarr.lock"
        t0 = time.monotonic()
        while not (lock.exists() and lock.read_text().strip()):
            assert first.poll() is None and time.monotonic() - t0 < 120
            time.sleep(0.05)
        t1 = time.monotonic()
        second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert second.returncode == 3, second.stderr
        assert f"another brtcli compute (pid {first.pid})" in second.stderr
        assert "Traceback" not in second.stderr
        assert time.monotonic() - t1 < 30  # refused at start-up, not after a solve
        with pytest.raises(StoreBusyError):
            compute(sc, out)
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    assert first.returncode == 130
    assert sorted(x.name for x in tmp_path.iterdir()) == ["brt.zarr.checkpoint", "busy.yaml"]


# -- estimates ------------------------------------------------------------------------------------
def test_step_count_is_known_before_the_schedule_is_built(paper_scenario, smoke_scenario):
    for sc in (paper_scenario, smoke_scenario,
               with_overrides(smoke_scenario, solver__snapshots=[0.5, 1.25, 3.999]),
               with_overrides(paper_scenario, solver__t_max=13.37, grid__points=33)):
        solver = Solver(sc)
        assert count_steps(sc.solver.t_max, sc.solver.snapshots, solver.dt) == len(solver.steps)
        assert len(schedule(sc.solver.t_max, sc.solver.snapshots, solver.dt)) == len(solver.steps)


def test_memory_estimate_bounds_the_measured_peak(tmp_path):
    """The estimate is an upper bound of the peak resident memory of a real compute, and not a
    wild one. A first run in a fresh clone also compiles every Numba kernel the command modules
    import, whose memory depends on the cache state, so the kernels are compiled first."""
    warm = subprocess.run([sys.executable, "-m", "brtcli", "compute", str(SCENARIOS / "smoke.yaml"),
                           "--out", str(tmp_path / "warm.zarr"), "--json", "-q"],
                          capture_output=True, text=True)
    assert warm.returncode == 0, warm.stderr
    r = subprocess.run([sys.executable, "-m", "brtcli", "compute", str(SCENARIOS / "smoke.yaml"),
                        "--out", str(tmp_path / "brt.zarr"), "--json", "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    est_mib, peak = s["estimate"]["memory_mib"], s["peak_rss_mib"]
    assert peak <= est_mib <= peak + 600, (peak, est_mib)


def test_impossible_horizons_are_refused_before_any_work(smoke_scenario, tmp_path):
    sc = with_overrides(smoke_scenario, solver__t_max=1e9)
    t0 = time.monotonic()
    with pytest.raises(ResourceError, match=r"memory.*steps.*available"):
        compute(sc, tmp_path / "brt.zarr")
    assert time.monotonic() - t0 < 5 and not any(tmp_path.iterdir())
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(sc.to_dict()))
    r = runner.invoke(app, ["compute", str(path), "--out", str(tmp_path / "x.zarr")])
    assert r.exit_code == 2 and "GiB of memory" in r.stderr and isinstance(r.exception, SystemExit)


def test_hours_long_computations_are_announced(paper_scenario):
    sc = with_overrides(paper_scenario, grid__points=61, solver__t_max=300.0)
    est = estimate(sc, 2)
    text, long = describe_estimate(est)
    assert long and "h on 2 threads" in text and est.steps > 5000


# -- output paths and streams ---------------------------------------------------------------------
def test_outputs_are_checked_before_the_work(smoke_store, tmp_path):
    st = str(smoke_store.path)
    grid = ["--grid", "s1=0:5:2,v1=5,s2=0,v2=5"]
    cases = [
        (["simulate", st, *grid, "--out", str(tmp_path / "r.csv"), "--plot", str(tmp_path / "r.png")],
         "would both write"),
        (["compare-fcfs", st, *grid, "--out", str(tmp_path / "r.csv"), "--plot", str(tmp_path / "r.png")],
         "would both write"),
        (["simulate", st, "--state", "0,10,2,8", "--trajectory", str(tmp_path / "dir.csv")],
         "is a folder"),
        (["simulate", st, *grid, "--out", str(tmp_path / "dir.csv")], "is a folder"),
        (["simulate", st, "--state", "0,10,2,8", "--plot", str(tmp_path / "f.txt" / "p.png")],
         "is a file, not a folder"),
        (["chart", "decision", st, "--out", str(tmp_path / "f.txt" / "x.png")], "is a file"),
        (["chart", "all", st, "--out-dir", str(tmp_path / "f.txt")], "is a file"),
        (["simulate", st, "--state", "0,10,2,8", "--human", "random", "--seed", str(2**70)],
         "--seed"),
    ]
    (tmp_path / "dir.csv").mkdir()
    (tmp_path / "f.txt").write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    for args, needle in cases:
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert needle in r.stderr and isinstance(r.exception, SystemExit), (args, r.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_an_unwritable_output_folder_is_found_before_the_simulation(smoke_store, tmp_path,
                                                                    monkeypatch):
    import brtcli.cli.paths as paths

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() == 0:  # root writes anywhere: make the probe fail as it does for a user
        real = paths.tempfile.mkstemp

        def denied(*a, dir=None, **k):
            if dir is not None and os.path.samefile(dir, ro):
                raise PermissionError(13, "Permission denied")
            return real(*a, dir=dir, **k)

        monkeypatch.setattr(paths.tempfile, "mkstemp", denied)
    import brtcli.simulation.core as core

    monkeypatch.setattr(core, "simulate_many", lambda *a, **k: pytest.fail("simulated first"))
    r = runner.invoke(app, ["simulate", str(smoke_store.path), "--grid", "s1=0:5:2,v1=5,s2=0,v2=5",
                            "--out", str(ro / "r.csv")])
    assert r.exit_code == 2 and "cannot write into" in r.stderr and "Permission denied" in r.stderr


def test_standard_output_full_or_closed_is_one_line_and_exit_4(smoke_store):
    base = [sys.executable, "-m", "brtcli", "decide", str(smoke_store.path), "--state", "0,1,0,1"]
    with open("/dev/full", "w") as full:
        r = subprocess.run([*base, "--json"], stdout=full, stderr=subprocess.PIPE, text=True)
    assert r.returncode == 4 and "No space left on device" in r.stderr
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    r = subprocess.run(base, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                       preexec_fn=lambda: os.close(1))
    assert r.returncode == 4 and "standard output" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("as_json", [True, False], ids=["json", "table"])
def test_reader_closing_the_pipe_ends_quietly_with_141(smoke_store, tmp_path, as_json):
    """`brtcli decide ... | head -1`: the shell's code for a closed pipe (128 + SIGPIPE), no
    message and no traceback, whichever layer (ours or Click's) meets the closed pipe."""
    states = tmp_path / "states.csv"
    states.write_text("s1,v1,s2,v2\n" + "".join(f"0,{k % 20},2,5\n" for k in range(20_000)))
    cmd = [sys.executable, "-m", "brtcli", "decide", str(smoke_store.path), "--states", str(states)]
    proc = subprocess.Popen([*cmd, *(["--json"] if as_json else [])], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()
    proc.stdout.close()  # the reader goes away after one line (far less than the output)
    err = proc.stderr.read()
    assert proc.wait() == 141, err
    assert first and err == ""


def test_decide_streams_large_inputs_in_bounded_memory(smoke_store, tmp_path):
    """300,000 states through stdin: the answers are those of the library, line by line, and the
    peak memory does not grow with the input (compared with a 3,000-state run)."""
    rng = np.random.default_rng(11)
    states = rng.uniform([0, 0, 0, 0], [30, 20, 30, 20], (300_000, 4))

    def run(x, *extra):
        text = "s1,v1,s2,v2\n" + "\n".join(",".join(map(repr, r)) for r in x.tolist()) + "\n"
        code = ("import resource, runpy, sys; sys.argv = ['brtcli'] + sys.argv[1:]\n"
                "try:\n    runpy.run_module('brtcli', run_name='__main__')\n"
                "finally:\n    sys.stderr.write('PEAK %d\\n' % resource.getrusage("
                "resource.RUSAGE_SELF).ru_maxrss)\n")
        r = subprocess.run([sys.executable, "-c", code, "decide", str(smoke_store.path),
                            "--states", "-", *extra], input=text, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        peak = int(r.stderr.rsplit("PEAK", 1)[1])
        return r.stdout, peak

    from brtcli.online.decision import decide_states

    out, peak_big = run(states, "--json")
    decisions = [json.loads(ln)["decision"] for ln in out.splitlines()]
    assert decisions == decide_states(smoke_store, states).decision.tolist()
    _, peak_small = run(states[:3000], "--json")
    assert peak_big < peak_small + 60 * 1024, (peak_small, peak_big)  # KiB: one block, not 300k rows
    table, _ = run(states[:5000])
    rows = [ln for ln in table.splitlines()[2:-1]]
    assert len(rows) == 5000
    assert [int(r.split()[4]) for r in rows] == decide_states(smoke_store, states[:5000]).decision.tolist()


def test_small_input_quirks(smoke_store, tmp_path):
    st = str(smoke_store.path)
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbfs1,v1,s2,v2\r\n0,1,0,1\r\n")
    r = runner.invoke(app, ["decide", st, "--states", str(bom), "--json"])
    assert r.exit_code == 0, r.output
    head = tmp_path / "head.csv"
    head.write_text("s1,v1,s2,v2\n")
    r = runner.invoke(app, ["decide", st, "--states", str(head)])
    assert r.exit_code == 2 and r.stderr.count("\n") == 1 and "no states after the header" in r.stderr
    r = runner.invoke(app, ["decide", st, "--states", "-"],
                      input='{"s1": 0, "v1": 1, "s2": 0, "v2": 1, "v2": 5}\n')
    assert r.exit_code == 2 and "line 1" in r.stderr and "'v2' given twice" in r.stderr
    dup = tmp_path / "dup.yaml"
    dup.write_text((SCENARIOS / "smoke.yaml").read_text() + "\nname: other\n")
    r = runner.invoke(app, ["compute", str(dup)])
    assert r.exit_code == 2 and "'name' is given twice" in r.stderr and r.stderr.count("\n") == 1
    r = runner.invoke(app, ["compute", str(SCENARIOS / "smoke.yaml"), "--out",
                            str(tmp_path / "n.zarr"), "--checkpoint-seconds", "nan"])
    assert r.exit_code == 2 and "--checkpoint-seconds" in r.stderr
    assert not (tmp_path / "n.zarr").exists()


def test_ctrl_c_while_importing_exits_130_without_traceback(monkeypatch, capsys):
    """A Ctrl-C that lands while the command's libraries are imported (the first half second of
    every run) ends as an interrupt later would: exit 130 and one line."""
    import importlib.abc

    import brtcli.cli

    class InterruptedImport(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "brtcli.cli.app":
                raise KeyboardInterrupt
            return None

    monkeypatch.delitem(sys.modules, "brtcli.cli.app")
    monkeypatch.setattr(sys, "meta_path", [InterruptedImport(), *sys.meta_path])
    monkeypatch.setattr(sys, "argv", ["brtcli", "--version"])
    with pytest.raises(SystemExit) as exc:
        brtcli.cli.main()
    assert exc.value.code == 130
    assert capsys.readouterr().err == "interrupted\n"


def test_slow_checkpoint_saves_stretch_the_interval_to_a_bounded_share(small, tmp_path,
                                                                       monkeypatch):
    """Saving never takes more than MAX_SAVE_SHARE of the wall time: after a save of w seconds
    the next waits w / MAX_SAVE_SHARE (when that exceeds --checkpoint-seconds); 0 still saves
    every step."""
    from brtcli.solver import checkpoint as ckmod

    clock = [1000.0]
    monkeypatch.setattr(ckmod, "time", type("FakeClock", (), {"monotonic": lambda: clock[0]}))
    real_savez = np.savez

    def slow_savez(fh, **arrays):  # a save that takes 4 s of (fake) wall time
        clock[0] += 4.0
        real_savez(fh, **arrays)

    monkeypatch.setattr(ckmod.np, "savez", slow_savez)
    state = Solver(small).initial_state()
    ck = Checkpointer(tmp_path / "brt.zarr", small.hash, 60.0, scenario_name=small.name)
    clock[0] += 60.0
    ck.maybe_save(state)
    assert ck.saves == 1 and ck.last_save_s == pytest.approx(4.0)
    assert ck.interval() == pytest.approx(4.0 / ckmod.MAX_SAVE_SHARE)  # 80 s > 60 s
    clock[0] += 79.0
    ck.maybe_save(state)
    assert ck.saves == 1
    clock[0] += 1.0
    ck.maybe_save(state)
    assert ck.saves == 2
    fast = Checkpointer(tmp_path / "b.zarr", small.hash, 0.0, scenario_name=small.name)
    fast.save(state)
    assert fast.interval() == 0.0


def test_a_temporary_of_a_running_writer_is_left_alone(small, tmp_path):
    """A temporary whose writer is alive (its lock file deleted by hand) is never removed
    under it; the run says so and goes on."""
    out = tmp_path / "brt.zarr"
    compute(small, out)
    writer = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp_path / f".brt.zarr.tmp-{writer.pid}"
        shutil.copytree(out, live)
        notes = []
        assert compute(small, out, notify=notes.append)["reused"]
        assert live.is_dir() and any(str(writer.pid) in n and "still running" in n for n in notes)
    finally:
        writer.kill()
        writer.wait()
    notes = []
    assert compute(small, out, notify=notes.append)["reused"]  # now it is a dead run's
    assert not live.exists() and any("removed" in n for n in notes)
