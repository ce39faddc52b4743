"""The Makefile's dependency graph (issue: file targets, an edited scenario rebuilds only its own
artifacts, a no-op make does nothing, a solver edit recomputes the store, a reader edit only
redraws). Checked with ``make -q``/``make -n -W FILE`` on a copy whose targets are stamped up to
date, so nothing is computed."""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import pytest

from .conftest import ROOT

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")


@pytest.fixture()
def built(tmp_path):
    """A copy of the Makefile, scenarios and sources with every paper and smoke target newer
    than what it is made from (as after `make paper ci SCENARIO=smoke`)."""
    shutil.copy(ROOT / "Makefile", tmp_path)
    for f in ("pyproject.toml", "requirements.lock"):
        shutil.copy(ROOT / f, tmp_path)
    shutil.copytree(ROOT / "scenarios", tmp_path / "scenarios")
    shutil.copytree(ROOT / "brtcli", tmp_path / "brtcli",
                    ignore=shutil.ignore_patterns("__pycache__"))
    names = _make(tmp_path, "-pn", "paper").stdout
    paper_files = next(line for line in names.splitlines() if line.startswith("PAPER_FILES :="))
    targets = paper_files.split(":=", 1)[1].replace("$(P)", "artifacts/paper").split()
    t0 = time.time() - 1000
    for p in [*tmp_path.rglob("*.py"), *tmp_path.rglob("*.yaml"), tmp_path / "Makefile",
              tmp_path / "pyproject.toml", tmp_path / "requirements.lock"]:
        os.utime(p, (t0, t0))
    stamps = [(".venv/.installed", 1), ("artifacts/paper/brt.zarr/zarr.json", 2),
              ("artifacts/smoke/brt.zarr/zarr.json", 2), ("artifacts/smoke/charts.json", 3),
              ("artifacts/smoke/brt.certified.zarr/zarr.json", 3),
              ("artifacts/smoke/.gate-threshold", 3),
              ("artifacts/smoke/safety_gate.json", 4), *((t, 3) for t in targets)]
    for rel, dt in stamps:
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("scenario\n" if p.name == ".gate-threshold" else "")
        os.utime(p, (t0 + dt, t0 + dt))
    return tmp_path, targets


def _make(cwd, *args):
    return subprocess.run(["make", "--no-print-directory", *args], cwd=cwd, capture_output=True,
                          text=True, env={**os.environ, "MAKEFLAGS": ""})


def _commands(cwd, *args) -> list[str]:
    out = _make(cwd, "-n", *args)
    assert out.returncode == 0, out.stderr
    return [line for line in out.stdout.splitlines() if "brtcli " in line]


def test_nothing_to_do_when_everything_is_up_to_date(built):
    cwd, targets = built
    assert len(targets) >= 10
    assert _make(cwd, "-q", "paper").returncode == 0
    assert _make(cwd, "-q", "ci", "SCENARIO=smoke").returncode == 0


def test_an_edited_scenario_rebuilds_its_own_artifacts_only(built):
    cwd, targets = built
    # the store is recomputed only if the solver hash changed (--replace), never with --force
    args = ("-W", "scenarios/paper.yaml", "paper", "ci", "SCENARIO=smoke")
    paper = _commands(cwd, *args)
    compute = [c for c in paper if " compute " in c]
    assert len(compute) == 1 and "scenarios/paper.yaml" in compute[0] and "--replace" in compute[0]
    assert "--force" not in _make(cwd, "-n", *args).stdout
    assert len(paper) == 1 + len(targets) and not any("artifacts/smoke" in c for c in paper)
    smoke = _commands(cwd, "-W", "scenarios/smoke.yaml", "paper", "ci", "SCENARIO=smoke")
    assert smoke and all("artifacts/smoke" in c or "scenarios/smoke.yaml" in c for c in smoke)


def test_a_solver_edit_recomputes_and_a_reader_edit_only_redraws(built):
    cwd, targets = built
    solver = _commands(cwd, "-W", "brtcli/solver/march.py", "paper")
    assert sum(" compute " in c for c in solver) == 1 and len(solver) == 1 + len(targets)
    # a solver file newer than the store: recompute even though the solver hash is the same
    assert "--force" in _make(cwd, "-n", "-W", "brtcli/solver/march.py", "paper").stdout
    reader = _commands(cwd, "-W", "brtcli/online/policies/paper.py", "paper")
    assert reader and not any(" compute " in c for c in reader)
    assert len(reader) == len(targets)


def test_another_gate_threshold_reruns_the_gate_and_so_does_going_back(built):
    """The gate's report depends on GATE_THRESHOLD: a new value reruns it (at that value), the
    same value again does not, and returning to the scenario's own threshold reruns it."""
    cwd, _ = built
    first = _commands(cwd, "gate", "SCENARIO=smoke", "GATE_THRESHOLD=-0.5")
    assert len(first) == 1 and " simulate " in first[0]
    assert "--threshold -0.5" in _make(cwd, "-n", "gate", "SCENARIO=smoke",
                                       "GATE_THRESHOLD=-0.5").stdout
    run = _make(cwd, "gate", "SCENARIO=smoke", "GATE_THRESHOLD=-0.5", "BRTCLI=true")
    assert run.returncode == 0, run.stderr  # "runs" the gate without brtcli
    assert _make(cwd, "-q", "gate", "SCENARIO=smoke", "GATE_THRESHOLD=-0.5").returncode == 0
    back = _commands(cwd, "gate", "SCENARIO=smoke")
    assert len(back) == 1 and " simulate " in back[0]
    assert "--threshold" not in _make(cwd, "-n", "gate", "SCENARIO=smoke").stdout
