"""Scenario loading: the paper's values, validation messages, exit codes, stable hashing."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest
import yaml

from brtcli.errors import ScenarioError
from brtcli.model.scenario import load_scenario, scenario_from_dict

from .conftest import SCENARIOS


def test_paper_scenario_holds_the_paper_section_v_values(paper_scenario):
    z, lim, ctl = paper_scenario.zone, paper_scenario.limits, paper_scenario.control
    assert (z.s1_enter, z.s1_exit, z.s2_enter, z.s2_exit) == (20.0, 25.0, 20.0, 25.0)
    assert (lim.v_max, lim.u_min, lim.u_max, lim.d_min, lim.d_max) == (20.0, -8.0, 3.0, -1.0, 1.0)
    assert ctl.threshold == -0.2
    assert ctl.red_decel_max == 3.4
    assert min(paper_scenario.grid.points) >= 51
    assert paper_scenario.solver.t_max >= 8.0
    assert 3.0 in paper_scenario.solver.snapshots
    assert paper_scenario.solver.accuracy == "high"


def _raw():
    return yaml.safe_load((SCENARIOS / "smoke.yaml").read_text())


def _set(d, dotted, value):
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d[k]
    if value is _DELETE:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value


_DELETE = object()

BAD = [
    ("limits.u_min", _DELETE, "limits.u_min", "missing"),
    ("name", _DELETE, "name", "missing"),
    ("zone", _DELETE, "zone", "missing"),
    ("limits.jerk", 1.0, "limits.jerk", "unknown key"),
    ("colour", "red", "colour", "unknown key"),
    ("limits.v_max", "fast", "limits.v_max", "must be a number"),
    ("limits.v_max", True, "limits.v_max", "must be a number"),
    ("limits.d_max", float("nan"), "limits.d_max", "finite"),
    ("limits.d_max", float("inf"), "limits.d_max", "finite"),
    ("limits.u_min", 3.0, "limits.u_min", "< limits.u_max"),
    ("limits.d_min", 2.0, "limits.d_min", "<= limits.d_max"),
    ("zone.s1_enter", 25.0, "zone.s1_enter", "< zone.s1_exit"),
    ("zone.s2_enter", 26.0, "zone.s2_enter", "< zone.s2_exit"),
    ("zone.s2_exit", 30.0, "zone.s2_exit", "< zone.s_large"),
    ("zone.s1_enter", 0.0, "zone.s1_enter", "> 0"),
    ("limits.v_max", 0.0, "limits.v_max", "> 0"),
    ("limits.v_max", -3.0, "limits.v_max", "> 0"),
    ("grid.points", 4, "grid.points", "at least"),
    ("grid.points", [17, 17, 17], "grid.points", "list of 4"),
    ("grid.points", 2.5, "grid.points", "integer"),
    ("grid.points", 1000, "grid.points", "exceed"),
    ("solver.t_max", 0.0, "solver.t_max", "> 0"),
    ("solver.t_max", -1.0, "solver.t_max", "> 0"),
    ("solver.snapshots", [5.0], "solver.snapshots[0]", "(0, solver.t_max"),
    ("solver.accuracy", "ultra", "solver.accuracy", "one of"),
    ("solver.cfl", 1.5, "solver.cfl", "(0, 1]"),
    ("control.red_decel_max", 0.0, "control.red_decel_max", "> 0"),
    ("control.threshold", 0.5, "control.threshold", "<= 0"),
    ("name", "../escape", "name", "name of letters"),
]


# ids name a deleted key "<deleted>", not by the sentinel's address (which differs between
# pytest-xdist workers, and they must collect the same ids)
@pytest.mark.parametrize("dotted,value,key,rule", BAD,
                         ids=[f"{d}=" + ("<deleted>" if v is _DELETE else repr(v))
                              for d, v, _, _ in BAD])
def test_invalid_scenarios_name_file_key_and_rule(tmp_path, dotted, value, key, rule):
    raw = _raw()
    _set(raw, dotted, value)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert f"'{key}'" in msg
    assert rule in msg


def test_not_yaml_and_missing_file_are_scenario_errors(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("zone: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "absent.yaml")
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="mapping"):
        load_scenario(top)


def test_cli_rejects_bad_scenario_with_exit_2_and_writes_nothing(tmp_path):
    raw = _raw()
    raw["limits"]["u_min"] = 5.0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    out = tmp_path / "out" / "brt.zarr"
    r = subprocess.run([sys.executable, "-m", "brtcli", "compute", str(path), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "limits.u_min" in r.stderr and str(path) in r.stderr
    assert not (tmp_path / "out").exists()


def test_hash_fills_defaults_and_ignores_order_and_description():
    raw = _raw()
    a = scenario_from_dict(raw)
    explicit = copy.deepcopy(raw)
    explicit["zone"]["s_large"] = 30.0  # the default, written out
    explicit["description"] = "another description"
    reordered = {k: explicit[k] for k in reversed(list(explicit))}
    b = scenario_from_dict(reordered)
    assert a.hash == b.hash
    assert len(a.hash) == 16


@pytest.mark.parametrize("dotted,value", [("limits.d_max", 0.9), ("zone.s_large", 31.0),
                                          ("grid.points", 19), ("solver.accuracy", "low"),
                                          ("solver.t_max", 7.0)])
def test_solver_hash_changes_with_physics_and_numerics_not_online_hash(dotted, value):
    raw = _raw()
    base = scenario_from_dict(raw)
    _set(raw, dotted, value)
    changed = scenario_from_dict(raw)
    assert changed.hash != base.hash
    assert changed.online_hash == base.online_hash


@pytest.mark.parametrize("dotted,value", [("control.threshold", -0.3),
                                          ("control.red_decel_max", 4.0)])
def test_online_parameters_change_only_the_online_hash(dotted, value):
    """DESIGN 5: threshold and red_decel_max are read at decision time, so they never change
    the store's identity (the solver hash), only the online hash."""
    raw = _raw()
    base = scenario_from_dict(raw)
    _set(raw, dotted, value)
    changed = scenario_from_dict(raw)
    assert changed.hash == base.hash
    assert changed.online_hash != base.online_hash


def test_name_is_a_label_in_neither_hash():
    raw = _raw()
    base = scenario_from_dict(raw)
    raw["name"] = "other"
    renamed = scenario_from_dict(raw)
    assert (renamed.hash, renamed.online_hash) == (base.hash, base.online_hash)


def test_grid_points_accepts_a_list_per_axis():
    raw = _raw()
    raw["grid"]["points"] = [17, 13, 15, 11]
    assert scenario_from_dict(raw).grid.points == (17, 13, 15, 11)
