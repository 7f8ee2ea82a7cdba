"""The simulator's scenario sections, declared once: name with its SI unit, default, range, doc.

The file format (reading, ``extends``, ``--set``, built-in scenarios, the checks) is
``tandem_common.scenario``; the sections the three programs share (``[scenario]``, ``[home]``,
``[initial]``) are declared in ``tandem_common.sections``. Declared here: ``[simulation]``,
``[plant]``, ``[wind]``, ``[sensors]`` and the time-triggered ``[[plant_change]]`` tables. The
same table validates files, fills defaults, answers ``--set KEY=VALUE`` and prints the README's
parameter table (``python -m simulator.scenario --markdown``).

Sections the autopilot and the ground-station tools own (``autopilot``, ``reference``, ``start``,
``mission``, ``fence``, ``rally``) are carried through untouched: their readers validate them.
The simulator reads one of them too: the exclusion shapes of ``[fence]`` are its solid obstacles
(``tandem_common.obstacles``, checked here with the ground station's wording).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

from tandem_common import scenario as fmt
from tandem_common.obstacles import Obstacles, read_fence
from tandem_common.scenario import Field, ScenarioError, builtin_names, num, parse_override, resolve  # noqa: F401
from tandem_common.sections import HOME_FIELDS, INITIAL_FIELDS

from .wind import PAPER_FORCE_FILTERS, PAPER_MOMENT_FILTERS


def _filters(value: list) -> list[list[float]]:
    """Wind filter terms [k, a2, a1]: finite numbers, stable (ValueError saying why not)."""
    if not all(isinstance(t, list) and len(t) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                           and math.isfinite(v) for v in t) for t in value):
        raise ValueError("must be a list of [k, a2, a1] triples of finite numbers")
    for k, a2, a1 in value:
        if a2 < 0.0 or a1 <= 0.0:
            raise ValueError(f"filter [{k}, {a2}, {a1}] is not stable: need a2 >= 0 and a1 > 0")
    return [[float(v) for v in t] for t in value]


PLANT_FIELDS: dict[str, Field] = {
    "l_m": num(0.5, "m", "distance between the two rotors (Table I: l)", 0.0, None, True),
    "m_kg": num(3.0, "kg", "vehicle mass without payload", 0.0, None, True),
    "m_p_kg": num(2.0, "kg", "payload mass", 0.0),
    "l_p_m": num(0.4, "m", "payload offset from the centre of mass (moment m_p l_p g sin th)", -5.0, 5.0),
    "c_t": num(1.0, "", "thrust coefficient: rotor thrust settles at c_t times its command", 0.0, 10.0, True),
    "c_d_kg_per_m": num(1.57, "kg/m", "quadratic drag coefficient c_d on both axes", 0.0),
    "tau_s": num(0.05, "s", "rotor time constant of c_t/(tau s + 1)", 0.0, 10.0, True),
    "T_max_N": num(80.0, "N", "largest thrust of one rotor; commands are fractions of it", 0.0, None, True),
    "g_mps2": num(9.81, "m/s^2", "gravity", 0.0, 100.0, True),
}

SCHEMA: dict[str, dict[str, Field]] = {
    "scenario": fmt.SCENARIO_FIELDS,
    "simulation": {
        "physics_rate_hz": Field(int, 1000, "Hz", "RK4 step rate; an exact multiple of the frame rate", 1, 1_000_000),
        "frame_rate_hz": Field(int, 250, "Hz", "sensor and control frame rate (one HIL_SENSOR, one actuator reply)", 1, 100_000),
        "crash_speed_mps": num(2.0, "m/s", "touch-down faster than this is recorded as a crash", 0.0, None, True),
        "ground": Field(bool, True, "", "a ground at z = 0 that the vehicle cannot pass"),
        "esc_timeout_s": num(0.5, "s", "real time: no actuator command for this long (simulated time) cuts the rotors "
                             "to zero until the next one (0: hold the last command for ever); lockstep waits for "
                             "every command", 0.0, 60.0),
    },
    "home": HOME_FIELDS,
    "plant": PLANT_FIELDS,
    "initial": INITIAL_FIELDS,
    "wind": {
        "intensity": num(0.0, "1/Hz", "power spectral density of the white noise nu (1: the paper's unit intensity; 0: calm)", 0.0, 1e4),
        "steady_x_mps": num(0.0, "m/s", "steady wind along x, felt through the drag"),
        "steady_z_mps": num(0.0, "m/s", "steady vertical wind, felt through the drag"),
        "force_filters": Field(list, [list(f) for f in PAPER_FORCE_FILTERS], "[N, s^2, s]",
                               "terms [k, a2, a1] of F_W = nu sum k/(a2 s^2 + a1 s + 1) (eq. 40)", check=_filters),
        "moment_filters": Field(list, [list(f) for f in PAPER_MOMENT_FILTERS], "[N m, s^2, s]",
                                "terms [k, b2, b1] of M_W = nu sum k/(b2 s^2 + b1 s + 1) (eq. 41)", check=_filters),
    },
    "sensors": {
        "noiseless": Field(bool, False, "", "switch every sensor noise, bias and random walk off"),
        "accel_noise_density_mps2_rthz": num(4.0e-3, "m/s^2/sqrt(Hz)", "accelerometer white noise", 0.0),
        "accel_bias_rw_mps3_rthz": num(6.0e-3, "m/s^3/sqrt(Hz)", "accelerometer bias random walk", 0.0),
        "accel_turn_on_bias_mps2": num(0.196, "m/s^2", "standard deviation of the accelerometer turn-on bias", 0.0),
        "gyro_noise_density_radps_rthz": num(3.4e-4, "rad/s/sqrt(Hz)", "gyro white noise", 0.0),
        "gyro_bias_rw_radps2_rthz": num(3.9e-5, "rad/s^2/sqrt(Hz)", "gyro bias random walk", 0.0),
        "gyro_turn_on_bias_radps": num(8.7e-3, "rad/s", "standard deviation of the gyro turn-on bias", 0.0),
        "gps_rate_hz": num(10.0, "Hz", "GPS fix rate (0: no GPS)", 0.0, 100.0),
        "gps_latency_s": num(0.1, "s", "delay between a fix's sample time and its delivery", 0.0, 2.0),
        "gps_pos_noise_m": num(0.3, "m", "standard deviation of GPS position noise, per axis", 0.0),
        "gps_vel_noise_mps": num(0.1, "m/s", "standard deviation of GPS velocity noise, per axis", 0.0),
        "baro_rate_hz": num(50.0, "Hz", "barometer rate (0: no barometer)", 0.0, 1000.0),
        "baro_noise_m": num(0.1, "m", "standard deviation of barometric altitude noise", 0.0),
    },
}

# Array of tables: time-triggered plant changes (Tables I and III).
CHANGE_TIME = num(0.0, "s", "simulated time of a plant change", 0.0)


@dataclass(frozen=True)
class Scenario(fmt.Scenario):
    plant_changes: tuple[tuple[float, dict[str, float]], ...] = ()  # sorted by time
    obstacles: Obstacles = Obstacles()   # the [fence] exclusion shapes: solid


def validate(raw: dict[str, Any], path: str) -> Scenario:
    """Check a parsed TOML document against the simulator's schema; fill defaults."""
    sc = fmt.validate(raw, path, SCHEMA)
    foreign = dict(sc.foreign)
    changes = []
    for i, ch in enumerate(foreign.pop("plant_change", [])):
        where = f"plant_change[{i}]"
        if not isinstance(ch, dict):
            raise ScenarioError(f"{path}: key '{where}' = {ch!r}: must be a table")
        if "t_s" not in ch:
            raise ScenarioError(f"{path}: key '{where}.t_s' is missing: every plant change needs its time")
        t = fmt.check_value(path, f"{where}.t_s", CHANGE_TIME, ch["t_s"])
        new = {}
        for k, v in ch.items():
            if k == "t_s":
                continue
            if k not in PLANT_FIELDS:
                raise ScenarioError(f"{path}: key '{where}.{k}' = {v!r}: not a plant parameter (known: {', '.join(PLANT_FIELDS)})")
            new[k] = fmt.check_value(path, f"{where}.{k}", PLANT_FIELDS[k], v)
        if not new:
            raise ScenarioError(f"{path}: key '{where}' = {ch!r}: changes no plant parameter")
        changes.append((t, new))
    changes.sort(key=lambda c: c[0])
    sim = sc.values["simulation"]
    if sim["physics_rate_hz"] % sim["frame_rate_hz"] != 0:
        raise ScenarioError(
            f"{path}: key 'simulation.physics_rate_hz' = {sim['physics_rate_hz']}: must be an exact multiple of "
            f"simulation.frame_rate_hz = {sim['frame_rate_hz']}")
    if 1_000_000 % sim["frame_rate_hz"] != 0:
        raise ScenarioError(
            f"{path}: key 'simulation.frame_rate_hz' = {sim['frame_rate_hz']}: the frame period must be a whole "
            f"number of microseconds (a divisor of 1000000)")
    obstacles, _ = read_fence(foreign.get("fence", {}), path)   # inclusion shapes are a geofence, not solid
    return Scenario(path=path, name=sc.name, values=sc.values, foreign=foreign, plant_changes=tuple(changes),
                    obstacles=obstacles)


def load(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read (following ``extends``), apply ``--set`` overrides, validate; ScenarioError on a problem."""
    path, raw = fmt.read(name_or_path, overrides)
    return validate(raw, path)


def markdown_table() -> str:
    rows = ["| key | default | unit | range | meaning |", "|---|---|---|---|---|"] + fmt.markdown_rows(SCHEMA)
    rows.append("| `plant_change[].t_s` | | s | >= 0 | time of a change; the other keys of the table are `plant` keys |")
    return "\n".join(rows)


if __name__ == "__main__":
    if "--markdown" in sys.argv:
        print(markdown_table())
