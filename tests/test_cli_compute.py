"""``brtcli compute`` as a user runs it: help, version, JSON summary, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from brtcli import __version__

from .conftest import SCENARIOS


def run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "brtcli", *args], capture_output=True, text=True, **kw)


def test_version_and_help_document_every_option():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"brtcli {__version__}"
    h = run("compute", "--help")
    assert h.returncode == 0
    for opt in ("--out", "--resume", "--force", "--threads", "--checkpoint-seconds", "--json", "--quiet"):
        assert opt in h.stdout


def test_compute_json_summary_reports_grid_steps_time_and_tube_fractions(tmp_path):
    out = tmp_path / "brt.zarr"
    r = run("compute", str(SCENARIOS / "smoke.yaml"), "--out", str(out), "--json", "--threads", "1")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["store"] == str(out) and not s["reused"]
    assert s["grid"] == [17, 17, 17, 17] and s["grid_points"] == 17**4
    assert s["steps"] > 0 and s["solve_wall_s"] > 0 and s["mupdates_per_s"] > 0
    assert s["threads"] == 1
    assert set(s["tube_fractions"]) == {"1", "2"}
    assert all(0 < f < 1 for f in s["tube_fractions"].values())
    assert "100% step" in r.stderr  # plain progress lines when not on a terminal
    # the kernels are prepared (compiled or loaded) before the march, and timed apart
    assert s["kernels_s"] >= 0 and "preparing the solver kernels" in r.stderr
    again = run("compute", str(SCENARIOS / "smoke.yaml"), "--out", str(out), "--json")
    assert again.returncode == 0 and json.loads(again.stdout)["reused"]


@pytest.mark.parametrize("args,code,text", [
    (["--threads", "0"], 2, "--threads"),
    (["--checkpoint-seconds", "-1"], 2, "--checkpoint-seconds"),
])
def test_bad_options_exit_2_naming_the_option(tmp_path, args, code, text):
    out = tmp_path / "brt.zarr"
    r = run("compute", str(SCENARIOS / "smoke.yaml"), "--out", str(out), *args)
    assert r.returncode == code and text in r.stderr
    assert not out.exists()


def test_store_of_another_scenario_is_refused_with_exit_3(tmp_path):
    out = tmp_path / "brt.zarr"
    assert run("compute", str(SCENARIOS / "smoke.yaml"), "--out", str(out), "-q").returncode == 0
    other = tmp_path / "other.yaml"
    other.write_text((SCENARIOS / "smoke.yaml").read_text().replace("d_max: 1.0", "d_max: 0.5"))
    r = run("compute", str(other), "--out", str(out))
    assert r.returncode == 3 and "--force" in r.stderr
