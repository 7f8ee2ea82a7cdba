"""One autopilot tick without I/O: estimate, command, control, mix.

``Autopilot.tick(frame)`` takes one sensor frame (the simulator's ``HIL_SENSOR`` with whatever
``HIL_GPS`` and ``HIL_STATE_QUATERNION`` came with it, already decoded into plain numbers) and
returns the two rotor commands as fractions of T_max and the armed flag. Its clock is the
frame's ``time_usec``; nothing here reads the wall clock.

Truth (``HIL_STATE_QUATERNION``) reaches the controller only with ``feedback="truth"``, the
paper's own setting; by default the controller flies on the EKF's estimate.

The loop is never poisoned: a non-finite estimate or controller output is caught here, counted,
reported as an event, and answered with a safe command (level, the hover thrust of the nominal
model while airborne; zero thrust on the ground), and the controller state is kept.

On the ground (estimate below ``GROUND_Z_M`` in take-off or landing) the pitch law does not
adapt: the skids hold the pitch, and an inner loop adapting to that learns nonsense. In take-off
the outer law keeps adapting: that is how the paper's controller, started at half its
parameters, finds the thrust to lift off. After a touch-down in LAND it stops too: the ground
carries the weight, and the estimates the flight learned are kept for the next take-off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from . import params as P
from .commander.sequencer import HOLD, LAND, LANDED, STANDBY, TAKEOFF, Commander, StartPlan
from .control.interface import PlantModel, Reference, VehicleState
from .control import registry
from .estimation.ekf import EkfParams, PlanarEkf


GROUND_Z_M = 0.15   # below this, in take-off or landing, the vehicle counts as on the ground


@dataclass(frozen=True)
class SensorFrame:
    t_us: int
    gyro_y_radps: float
    accel_x_mps2: float
    accel_z_mps2: float
    baro_alt_m: float | None          # above home, when the frame carries a new baro sample
    gps: tuple                        # fixes (sample_t_us, x_m, z_m, xd_mps, zd_mps) in the plane
    truth: VehicleState | None        # from HIL_STATE_QUATERNION, when present


def ekf_params(store: P.ParamStore) -> EkfParams:
    return EkfParams(
        gravity_mps2=store["VEH_GRAVITY"],
        gyro_noise_density_radps_rthz=store["EKF_GYR_NOISE"],
        gyro_bias_rw_radps2_rthz=store["EKF_GYR_BIAS_RW"],
        accel_noise_density_mps2_rthz=store["EKF_ACC_NOISE"],
        accel_bias_rw_mps3_rthz=store["EKF_ACC_BIAS_RW"],
        gps_pos_sigma_m=store["EKF_GPS_P_NOISE"],
        gps_vel_sigma_mps=store["EKF_GPS_V_NOISE"],
        baro_sigma_m=store["EKF_BARO_NOISE"],
        gate_probability=store["EKF_GATE_PROB"],
        delay_compensation=bool(store["EKF_DELAY_COMP"]),
    )


def nominal_model(store: P.ParamStore) -> PlantModel:
    return PlantModel(m_kg=store["VEH_MASS"], m_p_kg=store["VEH_PAY_MASS"], l_p_m=store["VEH_PAY_ARM"],
                      c_t=store["VEH_CT"], c_d_kgpm=store["VEH_CD"], l_m=store["VEH_ARM_L"], g_mps2=store["VEH_GRAVITY"])


def controller_params(name: str, ctl, store: P.ParamStore):
    """The controller's parameter object from the registry (``control/registry.py`` maps them)."""
    return registry.controller_params(name, ctl, store)


@dataclass
class OffboardSetpoint:
    """The latest SET_POSITION_TARGET_LOCAL_NED, in plane coordinates; a field the message
    masks is taken from the vehicle (position) or zero (velocity, acceleration)."""
    x_m: float | None = None
    z_m: float | None = None
    xd_mps: float | None = None
    zd_mps: float | None = None
    xdd_mps2: float | None = None
    zdd_mps2: float | None = None
    here: tuple = (0.0, 0.0)          # where the vehicle was when the setpoint came

    def sample(self, t_s: float) -> Reference:
        return Reference(self.here[0] if self.x_m is None else self.x_m, self.xd_mps or 0.0, self.xdd_mps2 or 0.0,
                         self.here[1] if self.z_m is None else self.z_m, self.zd_mps or 0.0, self.zdd_mps2 or 0.0)


@dataclass
class TickOutput:
    left: float
    right: float
    armed: bool
    reference: Reference | None
    state: VehicleState | None
    control: object | None


@dataclass
class Autopilot:
    store: P.ParamStore
    plan: StartPlan = field(default_factory=StartPlan)
    reference: object | None = None
    feedback: str = "estimate"
    initial_state: tuple | None = None      # (x, z, th, xd, zd) if the flight starts in the air
    home: object | None = None              # the flight plane (tandem_common.geo.PlaneFrame) for missions
    events: list = field(default_factory=list)
    faults: int = 0

    def __post_init__(self):
        self._configure_controller(initial=True)
        self.ekf = PlanarEkf(ekf_params(self.store))
        self._ekf_seeded = False
        self.commander = Commander(self.store, self.plan, self.reference)
        self._t_prev_us: int | None = None
        self.last: TickOutput | None = None
        self.gps_raw = None                  # the latest HIL_GPS as received (for GPS_RAW_INT)
        self._pending: list = []       # ground-station requests, carried out at the next tick
        self.lists = {0: [], 1: [], 2: []}   # mission, fence, rally as uploaded (raw items), for download
        self.offboard_sp: OffboardSetpoint | None = None
        self.offboard_wall_s = -1e9          # when the last setpoint came (wall clock: a link timer)
        self.fence: list = []
        self.rally: list = []

    def _event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

    @property
    def t_us(self) -> int:
        return self._t_prev_us or 0

    def _configure_controller(self, initial: bool = False) -> None:
        """(Re)build the controller's parameters from the registry; a new controller type starts
        from its initial state, a gain change keeps the adaptive state."""
        name = self.store.controller_name()
        if initial or name != self.controller_name:
            self.controller_name = name
            self.ctl = registry.make_controller(name)
            self.ctl_params = controller_params(name, self.ctl, self.store)
            self.ctl_state = self.ctl.init_state(self.ctl_params)
        else:
            self.ctl_params = controller_params(name, self.ctl, self.store)
        # on the ground the skids hold the pitch: the pitch law must not adapt to that
        self.ctl_params_ground = (replace(self.ctl_params, gamma_th=0.0)
                                  if hasattr(self.ctl_params, "gamma_th") else self.ctl_params)
        # after a touch-down the ground carries the weight: the outer law must not learn that either
        # (it drove a_hat_out to its floor while LAND waited for the land detector)
        self.ctl_params_landed = (replace(self.ctl_params_ground, gamma_x=0.0, gamma_z=0.0)
                                  if hasattr(self.ctl_params, "gamma_x") else self.ctl_params_ground)
        self._tmax = self.store["VEH_TMAX"]
        self._params_version = self.store.version

    def _estimate(self, f: SensorFrame, t_s: float) -> VehicleState | None:
        ekf = self.ekf
        if not self._ekf_seeded:
            self._ekf_seeded = True
            if self.initial_state is not None:   # the scenario starts the flight in the air
                x0 = list(self.initial_state) + [0.0, 0.0, 0.0]
                ekf.initialise(t_s, x0, ekf.initial_covariance())
        ekf.predict_imu(t_s, f.gyro_y_radps, f.accel_x_mps2, f.accel_z_mps2)
        if f.baro_alt_m is not None:
            ekf.update_baro(t_s, f.baro_alt_m)
        for ts, x, z, xd, zd in f.gps:
            ekf.update_gps(ts / 1e6, x, z, xd, zd)
        if not ekf.initialised:
            return None
        x = ekf.x
        return VehicleState(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]), ekf.pitch_rate_radps)

    def tick(self, f: SensorFrame) -> TickOutput:
        t_s = f.t_us / 1e6
        if self.store.version != self._params_version:    # a parameter was set: gains take effect now
            self._configure_controller()
        dt = 0.004 if self._t_prev_us is None else (f.t_us - self._t_prev_us) / 1e6
        self._t_prev_us = f.t_us
        est = self._estimate(f, t_s)
        vs = f.truth if self.feedback == "truth" else est
        if vs is not None and not all(map(math.isfinite, (vs.x_m, vs.z_m, vs.th_rad, vs.xd_mps, vs.zd_mps, vs.thd_radps))):
            self.faults += 1
            self._event(t_s, "non-finite state estimate: safe command")
            vs = None
        cmd = self.commander
        if self._pending and vs is not None:
            for action, kw in self._pending:
                self._carry_out(action, kw, t_s, vs)
            self._pending.clear()
        ref = cmd.step(t_s, vs.x_m, vs.z_m, vs.zd_mps) if vs is not None else (
            cmd.step(t_s, 0.0, 0.0, 0.0) if self.initial_state is None else None)
        out = None
        left = right = 0.0
        if cmd.armed and cmd.mode != LANDED:
            if vs is None or ref is None:
                left = right = self._safe_fraction(vs)
            else:
                on_ground = vs.z_m < GROUND_Z_M and cmd.mode in (TAKEOFF, LAND)
                params = (self.ctl_params if not on_ground else
                          self.ctl_params_landed if cmd.mode == LAND else self.ctl_params_ground)
                out, st = self.ctl.step(self.ctl_state, vs, ref, params, dt)
                if out.fault is not None or not (math.isfinite(out.T_L_d_N) and math.isfinite(out.T_R_d_N)):
                    self.faults += 1
                    self._event(t_s, f"controller fault ({out.fault or 'non-finite output'}): safe command")
                    left = right = self._safe_fraction(vs)
                else:
                    self.ctl_state = st
                    left, right = out.T_L_d_N / self._tmax, out.T_R_d_N / self._tmax
        self.last = TickOutput(min(max(left, 0.0), 1.0), min(max(right, 0.0), 1.0), cmd.armed, ref, vs, out)
        return self.last

    # -- ground-station requests ----------------------------------------------------------------
    def pre_arm_failure(self) -> str | None:
        """Why the vehicle may not arm now, or None."""
        if self.last is None:
            return "no sensor data yet (waiting for the simulator)"
        if not self.store["COM_ARM_EKF"]:
            return None
        h = self.ekf.health()
        if not h.initialised:
            return "estimator not initialised (no GPS fix yet)"
        if not h.converged:
            return f"estimator not converged (position sigma {h.pos_sigma_m:.2f} m, pitch sigma {h.pitch_sigma_rad:.3f} rad)"
        if not h.gps_fresh:
            return "no recent GPS"
        if not h.baro_fresh:
            return "no recent barometer"
        return None

    def tasked(self) -> bool:
        """Armed (or about to be) and given something to do: a flying mode, or a request for one."""
        if any(a not in ("arm", "disarm", "set_current", "change_speed") for a, _ in self._pending):
            return True
        return self.commander.armed and self.commander.mode not in (STANDBY, LANDED)

    def airborne(self) -> bool:
        vs = self.last.state if self.last is not None else None
        return self.commander.armed and vs is not None and vs.z_m > 0.3

    def store_list(self, mission_type: int, raws: list) -> tuple[int, str]:
        """Validate and keep an uploaded list whole, or keep the old one: (MAV_MISSION_RESULT, text)."""
        from .commander import mission as MI
        if mission_type == MI.MISSION and self.commander.mode == "MISSION":
            return MI.DENIED, "mission upload denied: the vehicle is flying the mission (switch to HOLD first)"
        try:
            items = MI.validate_list(mission_type, raws, self.home, self.store["NAV_XTRACK_TOL"])
        except MI.ItemError as e:
            return e.result, str(e)
        self.lists[mission_type] = list(raws)
        if mission_type == MI.MISSION:
            self.commander.set_mission(items)
        elif mission_type == MI.FENCE:
            self.fence = items
        else:
            self.rally = items
        return MI.ACCEPTED, f"{['mission', 'fence', 'rally'][mission_type]} of {len(raws)} items accepted"

    def request(self, action: str, **kw) -> tuple[bool, str]:
        """Check a ground-station request against the latest tick; if it is accepted it is carried
        out at the next tick. Returns (accepted, reason or what will be done)."""
        cmd = self.commander
        armed = cmd.armed or any(a == "arm" for a, _ in self._pending)   # an accepted arm not yet carried out
        if action == "arm":
            if armed:
                return True, "already armed"
            why = None if kw.get("force") else self.pre_arm_failure()
            if why:
                return False, f"arming refused: {why}"
        elif action == "disarm":
            if cmd.armed and self.airborne() and not kw.get("force"):
                return False, "disarm refused: in flight (land first, or force)"
        elif action == "takeoff":
            if not armed:
                return False, "takeoff refused: not armed"
            if self.airborne() and cmd.mode not in (HOLD, TAKEOFF, LANDED):
                return False, f"takeoff refused: flying in {cmd.mode}"
        elif action in ("land", "rtl", "hold"):
            if not self.airborne():
                return False, f"{action} refused: not flying"
        elif action == "change_speed":
            sp = kw.get("speed_mps")
            if sp is not None and not 0.1 <= sp <= 10.0:
                return False, f"change speed refused: {sp:g} m/s outside [0.1, 10]"
        elif action == "goto":
            if not self.airborne():
                return False, "reposition refused: not flying (take off first)"
            if kw.get("z_m") is not None and not 0.5 <= kw["z_m"] <= 1000.0:
                return False, f"reposition refused: altitude {kw['z_m']:.1f} m above home outside [0.5, 1000]"
            sp = kw.get("speed_mps")
            if sp is not None and not 0.1 <= sp <= 10.0:
                return False, f"reposition refused: speed {sp:g} m/s outside [0.1, 10]"
        elif action == "mission_start":
            from .commander import mission as MI
            if not armed:
                return False, "mission start refused: not armed"
            why = MI.startable(cmd.mission, not self.airborne())
            if why:
                return False, f"mission start refused: {why}"
        elif action == "offboard":
            if not armed:
                return False, "offboard refused: not armed"
            if self.offboard_sp is None or kw["now_s"] - self.offboard_wall_s > self.store["COM_OF_LOSS_T"]:
                return False, "offboard refused: no recent SET_POSITION_TARGET_LOCAL_NED (send setpoints first)"
        elif action == "set_current":
            if not 0 <= kw["seq"] < len(cmd.mission):
                return False, f"set current refused: item {kw['seq']} is not in the mission of {len(cmd.mission)}"
        else:
            return False, f"{action}: not supported"
        self._pending.append((action, kw))
        return True, action

    def _carry_out(self, action: str, kw: dict, t_s: float, vs: VehicleState) -> None:
        cmd = self.commander
        if action == "arm":
            cmd.arm(t_s)
            if cmd.mode == STANDBY:      # armed on the ground: idle until a take-off (PX4 COM_DISARM_PRFLT)
                cmd.idle_on_ground(t_s, vs.x_m, self.store["COM_DISARM_PRFLT"])
        elif action == "disarm":
            cmd.disarm(t_s)
        elif action == "takeoff":
            cmd.takeoff(t_s, vs.x_m, vs.z_m, kw.get("alt_m") or self.store["NAV_TKO_ALT"])
        elif action == "land":
            cmd.land(t_s, vs.x_m, vs.z_m)
        elif action == "rtl":
            cmd.rtl(t_s, vs.x_m, vs.z_m)
        elif action == "hold":
            cmd.hold(t_s, vs.x_m, vs.z_m)
        elif action == "change_speed":    # missions and repositions from now (-1: NAV_CRUISE_SPEED)
            cmd.set_speed(kw.get("speed_mps"))
        elif action == "goto":        # a position not given stays where the vehicle is
            tx = vs.x_m if kw.get("x_m") is None else kw["x_m"]
            tz = vs.z_m if kw.get("z_m") is None else kw["z_m"]
            cmd.goto(t_s, vs.x_m, vs.z_m, tx, tz, kw.get("speed_mps"))
        elif action == "mission_start":
            cmd.start_mission(t_s, vs.x_m, vs.z_m)
        elif action == "offboard":
            cmd.offboard(t_s, self.offboard_sp)
        elif action == "set_current":
            if cmd.mode == "MISSION":
                cmd.start_mission(t_s, vs.x_m, vs.z_m, kw["seq"])
            else:
                cmd.mission_index = kw["seq"]

    def _safe_fraction(self, vs: VehicleState | None) -> float:
        """Level, nominal hover thrust in the air; nothing on (or near) the ground."""
        if vs is not None and vs.z_m < 0.3:
            return 0.0
        m = nominal_model(self.store)
        return min((m.m_kg + m.m_p_kg) * m.g_mps2 / (2.0 * m.c_t) / self._tmax, 1.0)
