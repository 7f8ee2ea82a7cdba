"""Scenario files: one TOML schema, declared once, validated with errors that name file, key and value.

Every simulator setting is declared here exactly once (name with its SI unit, default, range,
doc); the same table validates files, fills defaults, answers ``--set KEY=VALUE`` and prints the
README's parameter table (``python -m simulator.scenario --markdown``).

Sections the autopilot and the ground-station tools own (``autopilot``, ``reference``, ``start``,
``mission``, ``fence``, ``rally``) are carried through untouched: their readers validate them.
"""
from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from .wind import PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message is one line naming file, key and value."""


@dataclass(frozen=True)
class Field:
    kind: type
    default: Any
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # True: value must be > lo (not >=)


def _f(default, unit, doc, lo=None, hi=None, lo_open=False):
    return Field(float, default, unit, doc, lo, hi, lo_open)


PLANT_FIELDS: dict[str, Field] = {
    "l_m": _f(0.5, "m", "distance between the two rotors (Table I: l)", 0.0, None, True),
    "m_kg": _f(3.0, "kg", "vehicle mass without payload", 0.0, None, True),
    "m_p_kg": _f(2.0, "kg", "payload mass", 0.0),
    "l_p_m": _f(0.4, "m", "payload offset from the centre of mass (moment m_p l_p g sin th)", -5.0, 5.0),
    "c_t": _f(1.0, "", "thrust coefficient: rotor thrust settles at c_t times its command", 0.0, 10.0, True),
    "c_d_kg_per_m": _f(1.57, "kg/m", "quadratic drag coefficient c_d on both axes", 0.0),
    "tau_s": _f(0.05, "s", "rotor time constant of c_t/(tau s + 1)", 0.0, 10.0, True),
    "T_max_N": _f(80.0, "N", "largest thrust of one rotor; commands are fractions of it", 0.0, None, True),
    "g_mps2": _f(9.81, "m/s^2", "gravity", 0.0, 100.0, True),
}

SCHEMA: dict[str, dict[str, Field]] = {
    "scenario": {
        "name": Field(str, "", "", "short name (defaults to the file's stem)"),
        "description": Field(str, "", "", "one line on what the scenario is for"),
        "extends": Field(str, "", "", "a scenario (name or file, relative to this one) whose settings this one starts from"),
        "duration_s": _f(60.0, "s", "simulated time after which the simulator ends the run (0: run until stopped)", 0.0),
    },
    "simulation": {
        "physics_rate_hz": Field(int, 1000, "Hz", "RK4 step rate; an exact multiple of the frame rate", 1, 1_000_000),
        "frame_rate_hz": Field(int, 250, "Hz", "sensor and control frame rate (one HIL_SENSOR, one actuator reply)", 1, 100_000),
        "crash_speed_mps": _f(2.0, "m/s", "touch-down faster than this is recorded as a crash", 0.0, None, True),
        "ground": Field(bool, True, "", "a ground at z = 0 that the vehicle cannot pass"),
    },
    "home": {
        "lat_deg": _f(47.397742, "deg", "latitude of the home point (x = 0, z = 0)", -89.0, 89.0),
        "lon_deg": _f(8.545594, "deg", "longitude of the home point", -180.0, 180.0),
        "alt_m": _f(488.0, "m", "altitude (AMSL) of the home point", -500.0, 9000.0),
        "heading_deg": _f(0.0, "deg", "heading of the plane's x axis, clockwise from north", -360.0, 360.0),
    },
    "plant": PLANT_FIELDS,
    "initial": {
        "x_m": _f(0.0, "m", "initial position along the plane"),
        "z_m": _f(0.0, "m", "initial height above the ground (0: on the ground)", 0.0),
        "th_rad": _f(0.0, "rad", "initial pitch, positive nose-up", -math.pi, math.pi),
        "xd_mps": _f(0.0, "m/s", "initial horizontal velocity"),
        "zd_mps": _f(0.0, "m/s", "initial vertical velocity"),
        "thd_radps": _f(0.0, "rad/s", "initial pitch rate"),
        "T_L_N": _f(-1.0, "N", "initial thrust of rotor L (front); -1: hover thrust in the air, 0 on the ground", -1.0),
        "T_R_N": _f(-1.0, "N", "initial thrust of rotor R (rear); -1: as T_L_N", -1.0),
    },
    "wind": {
        "intensity": _f(0.0, "1/Hz", "power spectral density of the white noise nu (1: the paper's unit intensity; 0: calm)", 0.0, 1e4),
        "steady_x_mps": _f(0.0, "m/s", "steady wind along x, felt through the drag"),
        "steady_z_mps": _f(0.0, "m/s", "steady vertical wind, felt through the drag"),
        "force_filters": Field(list, [list(f) for f in PAPER_FORCE_FILTERS], "[N, s^2, s]",
                               "terms [k, a2, a1] of F_W = nu sum k/(a2 s^2 + a1 s + 1) (eq. 40)"),
        "moment_filters": Field(list, [list(f) for f in PAPER_MOMENT_FILTERS], "[N m, s^2, s]",
                                "terms [k, b2, b1] of M_W = nu sum k/(b2 s^2 + b1 s + 1) (eq. 41)"),
    },
    "sensors": {
        "noiseless": Field(bool, False, "", "switch every sensor noise, bias and random walk off"),
        "accel_noise_density_mps2_rthz": _f(4.0e-3, "m/s^2/sqrt(Hz)", "accelerometer white noise", 0.0),
        "accel_bias_rw_mps3_rthz": _f(6.0e-3, "m/s^3/sqrt(Hz)", "accelerometer bias random walk", 0.0),
        "accel_turn_on_bias_mps2": _f(0.196, "m/s^2", "standard deviation of the accelerometer turn-on bias", 0.0),
        "gyro_noise_density_radps_rthz": _f(3.4e-4, "rad/s/sqrt(Hz)", "gyro white noise", 0.0),
        "gyro_bias_rw_radps2_rthz": _f(3.9e-5, "rad/s^2/sqrt(Hz)", "gyro bias random walk", 0.0),
        "gyro_turn_on_bias_radps": _f(8.7e-3, "rad/s", "standard deviation of the gyro turn-on bias", 0.0),
        "gps_rate_hz": _f(10.0, "Hz", "GPS fix rate (0: no GPS)", 0.0, 100.0),
        "gps_latency_s": _f(0.1, "s", "delay between a fix's sample time and its delivery", 0.0, 2.0),
        "gps_pos_noise_m": _f(0.3, "m", "standard deviation of GPS position noise, per axis", 0.0),
        "gps_vel_noise_mps": _f(0.1, "m/s", "standard deviation of GPS velocity noise, per axis", 0.0),
        "baro_rate_hz": _f(50.0, "Hz", "barometer rate (0: no barometer)", 0.0, 1000.0),
        "baro_noise_m": _f(0.1, "m", "standard deviation of barometric altitude noise", 0.0),
    },
}

# Array of tables: time-triggered plant changes (Tables I and III).
CHANGE_TIME = _f(0.0, "s", "simulated time of a plant change", 0.0)

# Sections other components own and validate; the simulator only checks they are tables.
FOREIGN_SECTIONS = ("autopilot", "reference", "start", "mission", "fence", "rally")


@dataclass(frozen=True)
class Scenario:
    path: str
    name: str
    values: dict[str, dict[str, Any]]      # every schema section, defaults filled in
    plant_changes: tuple[tuple[float, dict[str, float]], ...]  # sorted by time
    foreign: dict[str, Any]               # sections owned by the autopilot and tools

    def section(self, name: str) -> dict[str, Any]:
        return self.values[name]


def _check_value(where: str, key: str, field: Field, value: Any) -> Any:
    """Return the value converted to the field's kind, or raise naming where, key and value."""
    def bad(why: str) -> ScenarioError:
        return ScenarioError(f"{where}: key '{key}' = {value!r}: {why}")

    if field.kind is bool:
        if not isinstance(value, bool):
            raise bad("must be true or false")
        return value
    if field.kind is str:
        if not isinstance(value, str):
            raise bad("must be a string")
        return value
    if field.kind is list:
        if not isinstance(value, list) or not all(
                isinstance(t, list) and len(t) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                            and math.isfinite(v) for v in t) for t in value):
            raise bad("must be a list of [k, a2, a1] triples of finite numbers")
        for k, a2, a1 in value:
            if a2 < 0.0 or a1 <= 0.0:
                raise bad(f"filter [{k}, {a2}, {a1}] is not stable: need a2 >= 0 and a1 > 0")
        return [[float(v) for v in t] for t in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise bad(f"must be a number{' (an integer)' if field.kind is int else ''}")
    if field.kind is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise bad("must be an integer")
            value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value):
        raise bad("must be finite")
    unit = f" {field.unit}" if field.unit else ""
    if field.lo is not None and (value <= field.lo if field.lo_open else value < field.lo):
        raise bad(f"must be {'>' if field.lo_open else '>='} {field.lo:g}{unit}")
    if field.hi is not None and value > field.hi:
        raise bad(f"must be <= {field.hi:g}{unit}")
    return value


def validate(raw: dict[str, Any], path: str) -> Scenario:
    """Check a parsed TOML document against the schema; fill defaults."""
    values: dict[str, dict[str, Any]] = {}
    for section, fields in SCHEMA.items():
        given = raw.get(section, {})
        if not isinstance(given, dict):
            raise ScenarioError(f"{path}: key '{section}' = {given!r}: must be a table [{section}]")
        for key in given:
            if key not in fields:
                known = ", ".join(fields)
                raise ScenarioError(f"{path}: key '{section}.{key}' = {given[key]!r}: unknown key (known: {known})")
        values[section] = {k: _check_value(path, f"{section}.{k}", f, given[k]) if k in given else f.default
                           for k, f in fields.items()}
    changes = []
    raw_changes = raw.get("plant_change", [])
    if not isinstance(raw_changes, list):
        raise ScenarioError(f"{path}: key 'plant_change' = {raw_changes!r}: must be an array of tables [[plant_change]]")
    for i, ch in enumerate(raw_changes):
        where = f"plant_change[{i}]"
        if not isinstance(ch, dict):
            raise ScenarioError(f"{path}: key '{where}' = {ch!r}: must be a table")
        if "t_s" not in ch:
            raise ScenarioError(f"{path}: key '{where}.t_s' is missing: every plant change needs its time")
        t = _check_value(path, f"{where}.t_s", CHANGE_TIME, ch["t_s"])
        new = {}
        for k, v in ch.items():
            if k == "t_s":
                continue
            if k not in PLANT_FIELDS:
                raise ScenarioError(f"{path}: key '{where}.{k}' = {v!r}: not a plant parameter (known: {', '.join(PLANT_FIELDS)})")
            new[k] = _check_value(path, f"{where}.{k}", PLANT_FIELDS[k], v)
        if not new:
            raise ScenarioError(f"{path}: key '{where}' = {ch!r}: changes no plant parameter")
        changes.append((t, new))
    changes.sort(key=lambda c: c[0])
    foreign = {}
    for key, v in raw.items():
        if key in SCHEMA or key == "plant_change":
            continue
        if key not in FOREIGN_SECTIONS:
            known = ", ".join(list(SCHEMA) + ["plant_change"] + list(FOREIGN_SECTIONS))
            raise ScenarioError(f"{path}: key '{key}' = {v!r}: unknown section (known: {known})")
        if not isinstance(v, dict):
            raise ScenarioError(f"{path}: key '{key}' = {v!r}: must be a table [{key}]")
        foreign[key] = v
    sim = values["simulation"]
    if sim["physics_rate_hz"] % sim["frame_rate_hz"] != 0:
        raise ScenarioError(
            f"{path}: key 'simulation.physics_rate_hz' = {sim['physics_rate_hz']}: must be an exact multiple of "
            f"simulation.frame_rate_hz = {sim['frame_rate_hz']}")
    if 1_000_000 % sim["frame_rate_hz"] != 0:
        raise ScenarioError(
            f"{path}: key 'simulation.frame_rate_hz' = {sim['frame_rate_hz']}: the frame period must be a whole "
            f"number of microseconds (a divisor of 1000000)")
    name = values["scenario"]["name"] or Path(path).stem
    return Scenario(path=path, name=name, values=values, plant_changes=tuple(changes), foreign=foreign)


def scenario_dir():
    return resources.files("simulator") / "scenarios"


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in scenario_dir().iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str) -> str:
    """A built-in scenario's name or a file path -> the path of the file to read."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in name_or_path:
        if not p.is_file():
            raise ScenarioError(f"{name_or_path}: no such scenario file")
        return str(p)
    f = scenario_dir() / f"{name_or_path}.toml"
    if not f.is_file():
        raise ScenarioError(f"{name_or_path}: no such scenario (built-in: {', '.join(builtin_names())})")
    return str(f)


def parse_override(text: str) -> tuple[list[str], Any]:
    """'section.key=value' with a TOML value (a bare word is taken as a string).

    ``plant_change=[{t_s = 10.0, m_p_kg = 1.0}]`` replaces the list of plant changes.
    """
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected SECTION.KEY=VALUE")
    key, val = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts) or (len(parts) < 2 and parts[0] != "plant_change"):
        raise ScenarioError(f"--set {text!r}: expected SECTION.KEY=VALUE (or plant_change=[{{t_s = ..., ...}}])")
    try:
        value = tomllib.loads(f"v = {val.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = val.strip()
    return parts, value


def _merge(base: dict, top: dict) -> dict:
    """Tables merge key by key; everything else (values, arrays) in ``top`` replaces ``base``."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read(path: str, chain: tuple[str, ...] = ()) -> dict:
    """The TOML document at path with its ``scenario.extends`` chain resolved."""
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None
    parent = raw.get("scenario", {}).get("extends") if isinstance(raw.get("scenario"), dict) else None
    if not parent:
        return raw
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: must be a scenario name or file")
    local = Path(path).parent / parent
    try:
        base_path = str(local) if local.is_file() else resolve(parent)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: {e}") from None
    if base_path in chain or base_path == path:
        raise ScenarioError(f"{path}: key 'scenario.extends' = {parent!r}: extends itself (cycle)")
    base = _read(base_path, chain + (path,))
    base.get("scenario", {}).pop("name", None)
    merged = _merge(base, raw)
    merged["scenario"].pop("extends", None)
    return merged


def load(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read (following ``extends``), apply ``--set`` overrides, validate; ScenarioError on a problem."""
    path = resolve(name_or_path)
    raw = _read(path)
    for text in overrides:
        parts, value = parse_override(text)
        node = raw
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {text!r}: '{part}' is not a table")
        node[parts[-1]] = value
    return validate(raw, path)


def markdown_table() -> str:
    rows = ["| key | default | unit | range | meaning |", "|---|---|---|---|---|"]
    for section, fields in SCHEMA.items():
        for key, f in fields.items():
            lo = "" if f.lo is None else (f"> {f.lo:g}" if f.lo_open else f">= {f.lo:g}")
            hi = "" if f.hi is None else f"<= {f.hi:g}"
            rng = ", ".join(x for x in (lo, hi) if x)
            default = str(f.default).lower() if f.kind is bool else f.default
            rows.append(f"| `{section}.{key}` | `{default}` | {f.unit} | {rng} | {f.doc} |")
    rows.append("| `plant_change[].t_s` | | s | >= 0 | time of a change; the other keys of the table are `plant` keys |")
    return "\n".join(rows)


if __name__ == "__main__":
    if "--markdown" in sys.argv:
        print(markdown_table())
