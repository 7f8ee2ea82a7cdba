"""The scenario sections more than one program reads, each declared and read here once.

- ``[home]`` (all three): the flight plane's origin and heading -> ``home_frame``;
- ``[initial]`` (all three): where the vehicle starts; the simulator starts its plant there, the
  autopilot its estimate (when airborne), the ground station its mission's first x;
- ``[autopilot]`` (the autopilot and the ground station): ``controller`` (a name of
  ``tandem_common.controllers``) and ``params`` (parameter name -> number) -> ``autopilot_section``.
  Which names exist and their ranges are the autopilot's to check (``autopilot.params``): it
  checks the scenario at start-up and every ``PARAM_SET`` a ground station sends.

``SHARED`` is the schema of the shared sections (with the file's own ``[scenario]``) for
``tandem_common.scenario.load``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .controllers import CONTROLLERS
from .geo import PlaneFrame
from .scenario import SCENARIO_FIELDS, Field, Schema, Scenario, ScenarioError, load as _load, num
from .validate import number

HOME_FIELDS: dict[str, Field] = {
    "lat_deg": num(47.397742, "deg", "latitude of the home point (x = 0, z = 0)", -89.0, 89.0),
    "lon_deg": num(8.545594, "deg", "longitude of the home point", -180.0, 180.0),
    "alt_m": num(488.0, "m", "altitude (AMSL) of the home point", -500.0, 9000.0),
    "heading_deg": num(0.0, "deg", "heading of the plane's x axis, clockwise from north", -360.0, 360.0),
}

INITIAL_FIELDS: dict[str, Field] = {
    "x_m": num(0.0, "m", "initial position along the plane"),
    "z_m": num(0.0, "m", "initial height above the ground (0: on the ground)", 0.0),
    "th_rad": num(0.0, "rad", "initial pitch, positive nose-up", -math.pi, math.pi),
    "xd_mps": num(0.0, "m/s", "initial horizontal velocity"),
    "zd_mps": num(0.0, "m/s", "initial vertical velocity"),
    "thd_radps": num(0.0, "rad/s", "initial pitch rate"),
    "T_L_N": num(-1.0, "N", "initial thrust of rotor L (front); -1: hover thrust in the air, 0 on the ground", -1.0),
    "T_R_N": num(-1.0, "N", "initial thrust of rotor R (rear); -1: as T_L_N", -1.0),
}

DEFAULT_HOME = PlaneFrame(*(f.default for f in HOME_FIELDS.values()))   # a scenario without [home]

SHARED: Schema = {"scenario": SCENARIO_FIELDS, "home": HOME_FIELDS, "initial": INITIAL_FIELDS}

# Parameters the autopilot reads once, when it starts (the flight plane, the link's identity): a
# ground station cannot change them in flight, so it passes them on the autopilot's command line.
BOOT_ONLY = ("NAV_PLANE_HDG", "MAV_SYS_ID")


def load(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """A scenario with its shared sections checked (ScenarioError); the rest in ``foreign``."""
    return _load(name_or_path, overrides, SHARED)


def home_frame(sc: Scenario, heading_deg: float | None = None) -> PlaneFrame:
    """The flight plane of ``[home]`` (``heading_deg`` overrides its heading)."""
    h = sc.values["home"]
    return PlaneFrame(h["lat_deg"], h["lon_deg"], h["alt_m"], h["heading_deg"] if heading_deg is None else heading_deg)


@dataclass(frozen=True)
class AutopilotSection:
    controller: str | None        # None: the autopilot's CTL_TYPE stays as it is
    params: dict[str, float]      # name -> value, in the file's order

    def ctl_type(self) -> int | None:
        return None if self.controller is None else CONTROLLERS.index(self.controller)


def autopilot_section(sc: Scenario) -> AutopilotSection:
    """``[autopilot]``: its keys, the controller's name, and that every parameter is a finite
    number or true/false (ScenarioError naming file, key and value)."""
    where = sc.path
    sec = sc.foreign.get("autopilot", {})
    if not isinstance(sec, dict):
        raise ScenarioError(f"{where}: key 'autopilot' = {sec!r}: must be a table [autopilot]")
    for k in sec:
        if k not in ("controller", "params"):
            raise ScenarioError(f"{where}: key 'autopilot.{k}' = {sec[k]!r}: unknown key (known: controller, params)")
    controller = sec.get("controller")
    if controller is not None and controller not in CONTROLLERS:
        raise ScenarioError(f"{where}: key 'autopilot.controller' = {controller!r}: "
                            f"must be one of {', '.join(CONTROLLERS)}")
    raw = sec.get("params", {})
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: key 'autopilot.params' = {raw!r}: must be a table [autopilot.params]")
    params = {}
    for k, v in raw.items():
        try:      # true/false are 1/0 (the autopilot's on/off parameters)
            params[k] = float(v) if isinstance(v, bool) else number(v, f"key 'autopilot.params.{k}'")
        except ValueError as e:
            raise ScenarioError(f"{where}: {e}") from None
    return AutopilotSection(controller, params)


def param_assignment(text: str) -> tuple[str, float]:
    """A command line's ``NAME=VALUE`` (``--param``): the upper-case name and the value (ValueError)."""
    if "=" not in text:
        raise ValueError(f"--param {text!r}: expected NAME=VALUE")
    k, v = (s.strip() for s in text.split("=", 1))
    try:
        value = float(v)
    except ValueError:
        raise ValueError(f"--param {text!r}: {v!r} is not a number") from None
    return k.upper(), value
