"""What crosses between the core, the commander, the links and the log: plain frozen values.

- ``SensorFrame`` (with its ``GpsFix`` es) goes into ``Autopilot.tick``; the HIL link decodes it
  (``link/hil.py``), so the core never holds a MAVLink message.
- Commands (``Arm``, ``Takeoff``, ``SetList``, ``GcsLost``, ...) are what a link asks of the
  vehicle. The commander checks one against the latest status at once (``Verdict``: a
  ``COMMAND_ACK`` must go out now); an accepted one is handed to the next tick and carried out
  there. ``SetList`` and ``OffboardSetpoint`` are data, not actions: they take effect at once.
- ``PlantEstimate`` goes from the core to the commander each tick: the adaptive loops' estimates
  (the planner replans with them, ``PLN_REPLAN_EST``), never the controller's own objects. The
  ``VehicleStatus`` carries the same value (``estimate``) for the links (``NAMED_VALUE_FLOAT``).
- ``TickResult`` comes out of every tick: the rotor command (``TickOutput``), the
  ``VehicleStatus`` the links and the log read, and the ``Event`` s of that tick only.

An ``Event``'s ``text`` is what goes out as ``STATUSTEXT`` and into the log's ``foxglove.Log``;
tools read its ``kind`` and ``fields``, never the text.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from tandem_common.events import EventKind  # noqa: F401 (the kinds are shared with the analysis)
from tandem_common.modes import Mode
from tandem_common.quickinit import quick_init

from .control.interface import Reference, VehicleState


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One GPS fix: in the flight plane (for the estimator) and as sent (for ``GPS_RAW_INT``)."""
    t_us: int                 # the fix's own time (HIL_GPS.time_usec)
    x_m: float
    z_m: float
    xd_mps: float
    zd_mps: float
    fix_type: int
    lat_e7: int
    lon_e7: int
    alt_mm: int
    eph: int
    epv: int
    vel_cmps: int
    cog_cdeg: int
    satellites: int

    @property
    def usable(self) -> bool:
        """A 3D fix: the estimator takes it."""
        return self.fix_type >= 3


@quick_init
@dataclass(frozen=True, slots=True)
class SensorFrame:
    t_us: int
    gyro_y_radps: float
    accel_x_mps2: float
    accel_z_mps2: float
    baro_alt_m: float | None          # above home, when the frame carries a new baro sample
    gps: tuple                        # GpsFix es received since the last frame (any fix type)
    truth: VehicleState | None        # from HIL_STATE_QUATERNION, when present


@dataclass(slots=True)
class TickOutput:
    left: float
    right: float
    armed: bool
    reference: Reference | None
    state: VehicleState | None
    control: object | None
    mode: Mode = Mode.STANDBY


class LandedState(StrEnum):
    ON_GROUND = "on_ground"
    TAKEOFF = "takeoff"
    IN_AIR = "in_air"
    LANDING = "landing"


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """What the links and the log need after each tick (and before the first one)."""
    t_us: int
    mode: Mode
    armed: bool
    airborne: bool
    landed_state: LandedState
    booted: bool                      # a sensor frame has been run
    state: VehicleState | None        # the state flown on
    reference: Reference | None
    left: float                       # rotor commands, fractions of T_max
    right: float
    mission_index: int                # the current item's index (what MISSION_CURRENT reports, clipped)
    mission_count: int
    mission_state: str                # none, ready, active, complete
    items_reached: int                # how many items have been reached so far
    ekf: object                       # the estimator's EkfHealth
    pre_arm_failure: str | None
    gps: GpsFix | None                # the last fix received
    faults: int
    controller: str
    tasked: bool                      # armed and given something to do (a flying mode)
    controlling: bool = True          # False: no sensor frames (the simulator silent): the rotors hold the last command
    fence_breached: bool = False      # the estimate is outside the fence's inclusion shape or inside an exclusion shape
    estimate: PlantEstimate | None = None   # the controller's estimates of its latest tick; None: none yet, or a law without them


@quick_init
@dataclass(frozen=True, slots=True)
class PlantEstimate:
    """The adaptive loops' parameter estimates, as the controller used them in its latest tick
    (``ControlOutput.a_hat_out`` / ``a_hat_in``, and ``w_hat`` when the law has a wind estimate):
    what the core hands the commander, so that the mission planner may plan with the vehicle the
    loops have learned (``PLN_REPLAN_EST``), and what the status carries for the ground stations
    (``NAMED_VALUE_FLOAT``, ``link/telemetry.py``)."""
    a_out: tuple                      # ((m + m_p)/c_t, c_d/c_t), kg and kg/m
    a_in: tuple                       # (I_yy/c_t, -m_p l_p g/c_t), kg m^2 and N m
    w_hat: tuple | None = None        # the wind estimate (x force N, z force N, moment N m, before c_t), with CTL_WIND

    @property
    def mass_per_ct_kg(self) -> float:
        """``a_hat_out[0] = (m + m_p)/c_t``: with ``VEH_CT`` it sets the planner's thrust limits."""
        return self.a_out[0]


@dataclass(frozen=True, slots=True)
class Event:
    t_s: float
    kind: EventKind
    text: str
    fields: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"t_s": self.t_s, "kind": str(self.kind), "text": self.text, "fields": dict(self.fields)}


class TickResult:
    """What one tick returns: ``output`` (the rotor command), ``events`` (this tick's only) and
    ``status`` (the ``VehicleStatus`` after the tick). The status is built when first read (the
    links read it every few milliseconds of wall time, not every tick): read it before the next
    tick runs."""
    __slots__ = ("output", "events", "_status_of")

    def __init__(self, output: TickOutput, events: tuple, status_of):
        self.output, self.events, self._status_of = output, events, status_of

    @property
    def status(self) -> VehicleStatus:
        return self._status_of()


@dataclass(frozen=True, slots=True)
class Verdict:
    accepted: bool
    text: str
    result: int | None = None         # a protocol result code where one is due (MAV_MISSION_RESULT)
    act: bool = True                  # False: accepted, but nothing to carry out ("already armed")


# -- commands ------------------------------------------------------------------------------------
class Command:
    """A request to the vehicle. ``tasks``: carrying it out gives the vehicle something to do
    (COM_RDY_HOLD_S waits for one). ``at_once``: data, applied when accepted, not at the next tick."""
    tasks = True
    at_once = False


@dataclass(frozen=True)
class Arm(Command):
    force: bool = False
    tasks = False


@dataclass(frozen=True)
class Disarm(Command):
    force: bool = False
    tasks = False


@dataclass(frozen=True)
class Takeoff(Command):
    alt_m: float | None = None        # above home; None: NAV_TKO_ALT


@dataclass(frozen=True)
class Land(Command):
    pass


@dataclass(frozen=True)
class Rtl(Command):
    pass


@dataclass(frozen=True)
class Hold(Command):
    pass


@dataclass(frozen=True)
class ChangeSpeed(Command):
    speed_mps: float | None = None    # None: back to NAV_CRUISE_SPEED
    tasks = False


@dataclass(frozen=True)
class Goto(Command):
    """Fly to a point of the plane and hold there; a coordinate not given stays where the vehicle is."""
    x_m: float | None = None
    z_m: float | None = None
    speed_mps: float | None = None
    cross_track_m: float = 0.0        # how far off the plane the asked position is


@dataclass(frozen=True)
class MissionStart(Command):
    pass


@dataclass(frozen=True)
class Offboard(Command):
    setpoint_age_s: float = float("inf")   # wall time since the last setpoint (link timing)


@dataclass(frozen=True)
class SetCurrent(Command):
    seq: int = 0
    tasks = False


@dataclass(frozen=True)
class OffboardSetpoint(Command):
    """A SET_POSITION_TARGET_LOCAL_NED in plane coordinates; None: masked."""
    x_m: float | None = None
    z_m: float | None = None
    xd_mps: float | None = None
    zd_mps: float | None = None
    xdd_mps2: float | None = None
    zdd_mps2: float | None = None
    here: tuple = (0.0, 0.0)          # where the vehicle was when the setpoint came
    tasks = False
    at_once = True

    def sample(self, t_s: float) -> Reference:
        """A masked position is where the vehicle was; a masked velocity or acceleration is zero."""
        return Reference(self.here[0] if self.x_m is None else self.x_m, self.xd_mps or 0.0, self.xdd_mps2 or 0.0,
                         self.here[1] if self.z_m is None else self.z_m, self.zd_mps or 0.0, self.zdd_mps2 or 0.0)


@dataclass(frozen=True)
class SetList(Command):
    """A mission (0), fence (1) or rally (2) list as uploaded (mission RawItems); empty: clear."""
    mission_type: int = 0
    items: tuple = ()
    tasks = False
    at_once = True


@dataclass(frozen=True)
class Terminate(Command):
    """Flight termination: rotors off at once, wherever the vehicle is."""
    tasks = False


@dataclass(frozen=True)
class GcsLost(Command):
    tasks = False


@dataclass(frozen=True)
class GcsRegained(Command):
    tasks = False


@dataclass(frozen=True)
class OffboardLost(Command):
    tasks = False
