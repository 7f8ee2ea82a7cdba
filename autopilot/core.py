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
adapt: the skids hold the pitch, and an inner loop adapting to that learns nonsense. The outer
law keeps adapting: that is how the paper's controller, started at half its parameters, finds
the thrust to lift off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from . import params as P
from .commander.sequencer import LAND, LANDED, TAKEOFF, Commander, StartPlan
from .control.interface import PlantModel, Reference, VehicleConstants, VehicleState
from .control.variants import make_controller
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
    """The controller's parameter object from the registry (the sliding family maps every CTL_*)."""
    base = ctl.default_params()
    vehicle = VehicleConstants(l_m=store["VEH_ARM_L"], T_max_N=store["VEH_TMAX"], g_mps2=store["VEH_GRAVITY"])
    if name in ("full", "nonadaptive", "linear"):
        return replace(base, variant=name, vehicle=vehicle, plant=nominal_model(store),
                       Phi_x=store["CTL_PHI_X"], Phi_z=store["CTL_PHI_Z"], Phi_th=store["CTL_PHI_TH"],
                       lam_x=store["CTL_LAM_X"], lam_z=store["CTL_LAM_Z"], lam_th=store["CTL_LAM_TH"],
                       k_x=store["CTL_K_X"], k_z=store["CTL_K_Z"], k_th=store["CTL_K_TH"],
                       gamma_x=store["CTL_GAM_X"], gamma_z=store["CTL_GAM_Z"], gamma_th=store["CTL_GAM_TH"],
                       init_scale=store["CTL_INIT_SCALE"], cmd_wn_radps=store["CTL_CMD_WN"],
                       projection=bool(store["CTL_PROJ"]), k_th_balanced=bool(store["CTL_KTH_BAL"]),
                       airmode=bool(store["CTL_AIRMODE"]),
                       k_D_x=store["CTL_KD_X"], k_D_z=store["CTL_KD_Z"], k_D_th=store["CTL_KD_TH"],
                       a_out_min=(store["CTL_AOUT1_MIN"], store["CTL_AOUT2_MIN"]),
                       a_out_max=(store["CTL_AOUT1_MAX"], store["CTL_AOUT2_MAX"]),
                       a_in_min=(store["CTL_AIN1_MIN"], store["CTL_AIN2_MIN"]),
                       a_in_max=(store["CTL_AIN1_MAX"], store["CTL_AIN2_MAX"]))
    changes = {}
    names = getattr(base, "__dataclass_fields__", {})
    if "vehicle" in names:
        changes["vehicle"] = vehicle
    if "plant" in names:
        changes["plant"] = nominal_model(store)
    return replace(base, **changes) if changes else base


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
    events: list = field(default_factory=list)
    faults: int = 0

    def __post_init__(self):
        self.controller_name = self.store.controller_name()
        self.ctl = make_controller(self.controller_name)
        self.ctl_params = controller_params(self.controller_name, self.ctl, self.store)
        self.ctl_state = self.ctl.init_state(self.ctl_params)
        # on the ground the skids hold the pitch: the pitch law must not adapt to that
        self.ctl_params_ground = (replace(self.ctl_params, gamma_th=0.0)
                                  if hasattr(self.ctl_params, "gamma_th") else self.ctl_params)
        self.ekf = PlanarEkf(ekf_params(self.store))
        self._ekf_seeded = False
        self.commander = Commander(self.store, self.plan, self.reference)
        self._t_prev_us: int | None = None
        self.last: TickOutput | None = None
        self._tmax = self.store["VEH_TMAX"]

    def _event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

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
        dt = 0.004 if self._t_prev_us is None else (f.t_us - self._t_prev_us) / 1e6
        self._t_prev_us = f.t_us
        est = self._estimate(f, t_s)
        vs = f.truth if self.feedback == "truth" else est
        if vs is not None and not all(map(math.isfinite, (vs.x_m, vs.z_m, vs.th_rad, vs.xd_mps, vs.zd_mps, vs.thd_radps))):
            self.faults += 1
            self._event(t_s, "non-finite state estimate: safe command")
            vs = None
        cmd = self.commander
        ref = cmd.step(t_s, vs.x_m, vs.z_m, vs.zd_mps) if vs is not None else (
            cmd.step(t_s, 0.0, 0.0, 0.0) if self.initial_state is None else None)
        out = None
        left = right = 0.0
        if cmd.armed and cmd.mode != LANDED:
            if vs is None or ref is None:
                left = right = self._safe_fraction(vs)
            else:
                on_ground = vs.z_m < GROUND_Z_M and cmd.mode in (TAKEOFF, LAND)
                out, st = self.ctl.step(self.ctl_state, vs, ref,
                                        self.ctl_params_ground if on_ground else self.ctl_params, dt)
                if out.fault is not None or not (math.isfinite(out.T_L_d_N) and math.isfinite(out.T_R_d_N)):
                    self.faults += 1
                    self._event(t_s, f"controller fault ({out.fault or 'non-finite output'}): safe command")
                    left = right = self._safe_fraction(vs)
                else:
                    self.ctl_state = st
                    left, right = out.T_L_d_N / self._tmax, out.T_R_d_N / self._tmax
        self.last = TickOutput(min(max(left, 0.0), 1.0), min(max(right, 0.0), 1.0), cmd.armed, ref, vs, out)
        return self.last

    def _safe_fraction(self, vs: VehicleState | None) -> float:
        """Level, nominal hover thrust in the air; nothing on (or near) the ground."""
        if vs is not None and vs.z_m < 0.3:
            return 0.0
        m = nominal_model(self.store)
        return min((m.m_kg + m.m_p_kg) * m.g_mps2 / (2.0 * m.c_t) / self._tmax, 1.0)
