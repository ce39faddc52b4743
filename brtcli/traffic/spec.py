"""Traffic files: load and validate the YAML that describes the streams at the intersection.

A traffic spec holds the demand (veh/h per approach), the CAV share, the duration, the vehicle
length and gaps, the car-following parameters, the human model, the signal parameters of the
baselines and the simulation step. Loading checks every key before any work starts; each
violation is reported with the file, the dotted key and the rule (the style of
``brtcli.model.scenario``). docs/traffic.md has the table of keys.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from brtcli.errors import ScenarioError

HUMAN_MODELS = ("idm", "worst", "random", "constant")
POLICIES = ("paper", "min-delay", "fcfs", "fixed-time", "actuated")


@dataclass(frozen=True)
class TrafficSpec:
    """One validated traffic description (units: veh/h, m, m/s, m/s^2, s)."""

    name: str
    demand: tuple[float, float]  # veh/h on approach 1 and approach 2
    cav_share: float  # probability that an arriving vehicle is a CAV, in [0, 1]
    duration: float  # s of arrivals; the run goes on until the last vehicle leaves (drain)
    drain: float  # s after the last arrival before unfinished vehicles are counted
    seed: int
    dt: float  # s, step of the sampled controllers
    upstream: float  # m before the control zone where vehicles appear
    entry_speed: float  # m/s, speed at which vehicles appear (if the gap allows)
    length: float  # m, vehicle length (bumper to bumper)
    min_gap: float  # m, smallest bumper-to-bumper gap to the leader in a lane
    max_decel: float  # m/s^2, emergency braking of every vehicle behind a leader
    cav_headway: float  # s, CAV constant-time-headway constraint: gap >= min_gap + h v
    idm_headway: float  # s, IDM desired time headway T of the humans
    idm_gap: float  # m, IDM standstill gap s0
    idm_decel: float  # m/s^2, IDM comfortable deceleration b
    idm_delta: float  # IDM free-road exponent
    human: str  # human model: idm, worst, random, constant
    cav_comfort_decel: float  # m/s^2, a yielding CAV keeps able to stop at its line with this
    max_green: float  # s, an approach waiting longer than this stops platoon extension and keeps its green at a cut
    fixed_green: float  # s, fixed-time signal: green per approach
    fixed_yellow: float  # s, fixed-time signal: yellow (a vehicle that cannot stop proceeds)
    fixed_all_red: float  # s, fixed-time signal: all-red clearance after the yellow
    actuated_min_green: float = 5.0  # s, actuated signal: shortest green
    actuated_max_green: float = 40.0  # s, actuated signal: longest green
    actuated_passage: float = 3.0  # s, actuated signal: gap-out when its detector is free this long
    actuated_detector: float = 40.0  # m before the stop line: the actuated signal's detector
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("source")
        d["demand"] = list(self.demand)
        return d

    def with_changes(self, **kw) -> TrafficSpec:
        """A copy with fields replaced, re-validated (for the command's overrides and sweeps)."""
        d = self.to_dict()
        d.update(kw)
        if "demand" in kw and not isinstance(kw["demand"], (list, tuple)):
            d["demand"] = [kw["demand"], kw["demand"]]
        return traffic_from_dict(_nest(d), source=self.source or "<traffic>")


# key -> (kind, default); None default = required
_SCHEMA: dict[str, dict[str, tuple[str, Any]]] = {
    "demand": {"approach1": ("float", None), "approach2": ("float", None)},
    "vehicles": {
        "cav_share": ("float", 0.5),
        "length": ("float", 4.5),
        "min_gap": ("float", 2.0),
        "max_decel": ("float", 8.0),
        "cav_headway": ("float", 0.6),
        "cav_comfort_decel": ("float", 4.0),
        "entry_speed": ("float", 15.0),
    },
    "human": {
        "model": ("str", "idm"),
        "idm_headway": ("float", 1.5),
        "idm_gap": ("float", 2.0),
        "idm_decel": ("float", 2.0),
        "idm_delta": ("float", 4.0),
    },
    "signals": {
        "max_green": ("float", 30.0),
        "fixed_green": ("float", 20.0),
        "fixed_yellow": ("float", 3.0),
        "fixed_all_red": ("float", 4.0),
        "actuated_min_green": ("float", 5.0),
        "actuated_max_green": ("float", 40.0),
        "actuated_passage": ("float", 3.0),
        "actuated_detector": ("float", 40.0),
    },
    "run": {
        "duration": ("float", 3600.0),
        "drain": ("float", 300.0),
        "seed": ("int", 0),
        "dt": ("float", 0.01),
        "upstream": ("float", 150.0),
    },
}
_TOP = {"name": ("name", None), "description": ("str", "")}


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    """The YAML layout of a flat to_dict()."""
    human = {"model": flat["human"]}
    for k in ("idm_headway", "idm_gap", "idm_decel", "idm_delta"):
        human[k] = flat[k]
    return {
        "name": flat["name"],
        "demand": {"approach1": flat["demand"][0], "approach2": flat["demand"][1]},
        "vehicles": {k: flat[k] for k in _SCHEMA["vehicles"]},
        "human": human,
        "signals": {k: flat[k] for k in _SCHEMA["signals"]},
        "run": {k: flat[k] for k in _SCHEMA["run"]},
    }


def _fail(source: str, key: str, rule: str) -> None:
    raise ScenarioError(f"{source}: key '{key}': {rule}")


def _coerce(source: str, key: str, kind: str, value: Any) -> Any:
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(source, key, f"must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            _fail(source, key, f"must be finite, got {value!r}")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(source, key, f"must be an integer, got {value!r}")
        return int(value)
    if not isinstance(value, str):
        _fail(source, key, f"must be a string, got {value!r}")
    if kind == "name" and not (value and all(c.isalnum() or c in "-_." for c in value)):
        _fail(source, key, f"must be a non-empty name of letters, digits, '-', '_', '.', got {value!r}")
    return value


def load_traffic(path: str | Path) -> TrafficSpec:
    """Read and validate a traffic YAML file; ScenarioError naming file, key and rule."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: traffic file not found")
    try:
        raw = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: not valid YAML: {exc}") from None
    return traffic_from_dict(raw, source=str(p))


def traffic_from_dict(raw: Any, source: str = "<traffic>") -> TrafficSpec:
    """Validate a traffic spec given as plain data (as parsed from YAML)."""
    if not isinstance(raw, dict):
        _fail(source, "(top)", f"the traffic spec must be a mapping of keys, got {type(raw).__name__}")
    allowed = set(_TOP) | set(_SCHEMA)
    for key in raw:
        if key not in allowed:
            _fail(source, str(key), f"unknown key (allowed: {', '.join(sorted(allowed))})")
    r: dict[str, Any] = {}
    for key, (kind, default) in _TOP.items():
        if key in raw:
            r[key] = _coerce(source, key, kind, raw[key])
        elif default is None:
            _fail(source, key, "missing (required)")
    for section, fields in _SCHEMA.items():
        given = raw.get(section, {} if section != "demand" else None)
        if given is None:
            _fail(source, section, "missing (required section)")
        if not isinstance(given, dict):
            _fail(source, section, f"must be a mapping, got {given!r}")
        for key in given:
            if key not in fields:
                _fail(source, f"{section}.{key}", f"unknown key (allowed: {', '.join(fields)})")
        for key, (kind, default) in fields.items():
            dotted = f"{section}.{key}"
            if key in given:
                r[dotted] = _coerce(source, dotted, kind, given[key])
            elif default is None:
                _fail(source, dotted, "missing (required)")
            else:
                r[dotted] = default
    _check(source, r)
    return TrafficSpec(
        name=r["name"], demand=(r["demand.approach1"], r["demand.approach2"]),
        cav_share=r["vehicles.cav_share"], duration=r["run.duration"], drain=r["run.drain"],
        seed=r["run.seed"], dt=r["run.dt"], upstream=r["run.upstream"],
        entry_speed=r["vehicles.entry_speed"], length=r["vehicles.length"],
        min_gap=r["vehicles.min_gap"], max_decel=r["vehicles.max_decel"],
        cav_headway=r["vehicles.cav_headway"], idm_headway=r["human.idm_headway"],
        idm_gap=r["human.idm_gap"], idm_decel=r["human.idm_decel"],
        idm_delta=r["human.idm_delta"], human=r["human.model"],
        cav_comfort_decel=r["vehicles.cav_comfort_decel"], max_green=r["signals.max_green"],
        fixed_green=r["signals.fixed_green"], fixed_yellow=r["signals.fixed_yellow"],
        fixed_all_red=r["signals.fixed_all_red"],
        actuated_min_green=r["signals.actuated_min_green"],
        actuated_max_green=r["signals.actuated_max_green"],
        actuated_passage=r["signals.actuated_passage"],
        actuated_detector=r["signals.actuated_detector"], source=source)


MAX_DEMAND = 3600.0  # veh/h per approach: one vehicle a second


def _check(source: str, r: dict[str, Any]) -> None:
    for k in ("demand.approach1", "demand.approach2"):
        if not 0 <= r[k] <= MAX_DEMAND:
            _fail(source, k, f"must be in [0, {MAX_DEMAND:g}] veh/h, got {r[k]:g}")
    if not 0 <= r["vehicles.cav_share"] <= 1:
        _fail(source, "vehicles.cav_share", f"must be in [0, 1], got {r['vehicles.cav_share']:g}")
    positive = ("vehicles.length", "vehicles.min_gap", "vehicles.max_decel",
                "vehicles.cav_comfort_decel", "vehicles.entry_speed", "human.idm_headway",
                "human.idm_decel", "human.idm_delta", "signals.max_green", "signals.fixed_green",
                "signals.fixed_yellow", "signals.actuated_min_green", "signals.actuated_passage",
                "signals.actuated_detector", "run.duration", "run.dt", "run.upstream")
    for k in positive:
        if r[k] <= 0:
            _fail(source, k, f"must be > 0, got {r[k]:g}")
    for k in ("vehicles.cav_headway", "human.idm_gap", "signals.fixed_all_red", "run.drain"):
        if r[k] < 0:
            _fail(source, k, f"must be >= 0, got {r[k]:g}")
    if r["signals.actuated_max_green"] < r["signals.actuated_min_green"]:
        _fail(source, "signals.actuated_max_green",
              f"must be >= signals.actuated_min_green ({r['signals.actuated_min_green']:g} s), "
              f"got {r['signals.actuated_max_green']:g}")
    if r["run.dt"] > 0.1:
        _fail(source, "run.dt", f"must be <= 0.1 s for the sampled controllers, got {r['run.dt']:g}")
    if r["run.duration"] > 86_400:
        _fail(source, "run.duration", f"at most one day (86400 s), got {r['run.duration']:g}")
    if r["run.seed"] < 0:
        _fail(source, "run.seed", f"must be >= 0, got {r['run.seed']}")
    if r["human.model"] not in HUMAN_MODELS:
        _fail(source, "human.model", f"must be one of {', '.join(HUMAN_MODELS)}, got {r['human.model']!r}")
    if r["vehicles.cav_comfort_decel"] > r["vehicles.max_decel"]:
        _fail(source, "vehicles.cav_comfort_decel",
              f"must be <= vehicles.max_decel ({r['vehicles.max_decel']:g}), got {r['vehicles.cav_comfort_decel']:g}")


def check_against_scenario(spec: TrafficSpec, sc) -> None:
    """Rules that need the store's scenario: symmetric zones (a CAV may come from either
    approach and always reads the CAV axes of the tubes), speeds and braking within the bounds."""
    z, lim = sc.zone, sc.limits
    if (z.s1_enter, z.s1_exit) != (z.s2_enter, z.s2_exit):
        raise ScenarioError(f"{sc.source or 'store scenario'}: traffic needs the same conflict zone "
                            f"on both approaches (zone.s1_enter/s1_exit = {z.s1_enter:g}/{z.s1_exit:g}, "
                            f"s2_enter/s2_exit = {z.s2_enter:g}/{z.s2_exit:g})")
    if spec.entry_speed > lim.v_max:
        _fail(spec.source, "vehicles.entry_speed",
              f"must be <= the store's limits.v_max ({lim.v_max:g} m/s), got {spec.entry_speed:g}")
    if spec.actuated_detector >= z.s1_enter + spec.upstream:
        _fail(spec.source, "signals.actuated_detector",
              f"must lie after the spawn point: < zone entry + run.upstream "
              f"({z.s1_enter + spec.upstream:g} m), got {spec.actuated_detector:g}")
    if spec.max_decel > -lim.u_min:
        _fail(spec.source, "vehicles.max_decel",
              f"must be <= the CAV's braking |limits.u_min| ({-lim.u_min:g} m/s^2): every vehicle, "
              f"CAVs included, must be able to brake this hard behind a leader; got {spec.max_decel:g}")
