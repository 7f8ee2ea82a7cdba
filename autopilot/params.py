"""The autopilot's parameters, each declared once: name (MAVLink's 16 characters), default,
range, unit, one line of doc.

The same table feeds the MAVLink parameter protocol, the scenario's ``[autopilot.params]``
validation and the README's parameter table (``python -m autopilot.params --markdown``).
Parameters are looked up by name only. Values are floats on the wire (``PARAM_VALUE`` REAL32);
``kind`` says how the autopilot reads them (``int``/``bool`` values must be whole numbers).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

from tandem_common.validate import number


@dataclass(frozen=True)
class Param:
    name: str
    default: float
    lo: float
    hi: float
    unit: str
    doc: str
    kind: str = "float"   # float | int | bool


from tandem_common.controllers import CONTROLLERS  # noqa: E402  (CTL_TYPE numbers, shared with the ground station)
# read once when the autopilot starts (the flight plane, the link's identity): a ground station
# cannot change them in flight; give them with --param or in the scenario
from tandem_common.sections import BOOT_ONLY  # noqa: E402,F401

# The gains' ranges are ones the loop flies a hover over: tests/closed_loop/test_gain_ranges.py
# sets each gain to its minimum and to its maximum in a hover and holds it within 1 m (narrowed
# where the old range lost or crashed it: CTL_LAM_X 50, CTL_LAM_TH 0.01 and 100, CTL_K_X 100, CTL_CMD_WN 1 and 30-200,
# CTL_U1_MIN 1000, CTL_KD_X 100, CTL_LAMI_* 1000 and 10000).
# The defaults are the paper's Table IV gains with the documented fixes that keep the full
# controller stable in unit-intensity wind (CTL_PHI_TH 0.5, CTL_KTH_BAL 1, CTL_CMD_WN 8,
# CTL_PROJ 1 with CTL_AOUT1_MIN 1.5, CTL_U1_MIN 20, CTL_F_ALIGN 1); the paper-appendix scenario sets the
# literal values back.

_P = Param
PARAMS: tuple[Param, ...] = (
    # -- controller choice and the paper's gains (Table IV defaults; Table II in paper-main)
    _P("CTL_TYPE", 0, 0, len(CONTROLLERS) - 1, "", "controller: " + ", ".join(f"{i} {n}" for i, n in enumerate(CONTROLLERS)), "int"),
    _P("CTL_PHI_X", 0.4, 1e-3, 10.0, "m/s", "boundary layer Phi_x of s_x"),
    _P("CTL_PHI_Z", 0.4, 1e-3, 10.0, "m/s", "boundary layer Phi_z of s_z"),
    _P("CTL_PHI_TH", 0.5, 1e-3, 10.0, "rad/s", "boundary layer Phi_th of s_th (Table IV: 0.1; 0.5 holds the wind moment)"),
    _P("CTL_LAM_X", 2.0, 0.01, 10.0, "1/s", "sliding-surface slope lambda_x (eq. 20)"),
    _P("CTL_LAM_Z", 2.0, 0.01, 50.0, "1/s", "sliding-surface slope lambda_z (eq. 19)"),
    _P("CTL_LAM_TH", 6.0, 2.0, 20.0, "1/s", "sliding-surface slope lambda_th (eq. 29)"),
    _P("CTL_K_X", 6.0, 0.0, 20.0, "N", "robustness gain k_x (eq. 21)"),
    _P("CTL_K_Z", 6.0, 0.0, 100.0, "N", "robustness gain k_z (eq. 21)"),
    _P("CTL_K_TH", 0.05, 0.0, 50.0, "N m", "robustness gain k_th (eq. 30)"),
    _P("CTL_GAM_X", 0.2, 0.0, 100.0, "", "adaptation gain gamma_x (eq. 23)"),
    _P("CTL_GAM_Z", 0.2, 0.0, 100.0, "", "adaptation gain gamma_z (eq. 23)"),
    _P("CTL_GAM_TH", 2.0, 0.0, 100.0, "", "adaptation gain Gamma (eq. 32)"),
    _P("CTL_INIT_SCALE", 0.5, 0.0, 10.0, "", "initial estimates a_hat(0) = this x nominal values (paper: 0.5)"),
    _P("CTL_CMD_WN", 8.0, 4.0, 20.0, "rad/s", "natural frequency of the th_d command filter giving thd_d, thdd_d (between lam_th and 1/tau)"),
    _P("CTL_PROJ", 1, 0, 1, "", "1: keep a_hat inside the bounds CTL_A*_MIN/MAX (projection); 0: the paper's literal law", "bool"),
    # projection bounds: the envelope payload 0-3 kg at 0-0.6 m, c_t 0.8-1.2, c_d 1-2.5 kg/m
    _P("CTL_AOUT1_MIN", 1.5, 0.01, 1000.0, "kg", "projection: lower bound of a_hat_out1 = (m+m_p)/c_t (1.5: 3 kg at c_t 1.2 less a 2-sigma wind lift of 12 N)"),
    _P("CTL_AOUT1_MAX", 7.5, 0.01, 1000.0, "kg", "projection: upper bound of a_hat_out1"),
    _P("CTL_AOUT2_MIN", 0.5, 0.0, 1000.0, "kg/m", "projection: lower bound of a_hat_out2 = c_d/c_t"),
    _P("CTL_AOUT2_MAX", 3.0, 0.0, 1000.0, "kg/m", "projection: upper bound of a_hat_out2"),
    _P("CTL_AIN1_MIN", 0.05, 0.001, 1000.0, "kg m^2", "projection: lower bound of a_hat_in1 = I_yy/c_t"),
    _P("CTL_AIN1_MAX", 1.5, 0.001, 1000.0, "kg m^2", "projection: upper bound of a_hat_in1"),
    _P("CTL_AIN2_MIN", -22.0, -1000.0, 1000.0, "N m", "projection: lower bound of a_hat_in2 = -m_p l_p g/c_t"),
    _P("CTL_AIN2_MAX", 22.0, -1000.0, 1000.0, "N m", "projection: upper bound of a_hat_in2"),
    _P("CTL_KTH_BAL", 1, 0, 1, "", "1: k_th = lam_th Phi_th a_hat_in1 (Slotine's balance); 0: CTL_K_TH, the paper's literal law", "bool"),
    _P("CTL_AIRMODE", 0, 0, 1, "", "1: the mixer keeps the moment and shifts the collective (PX4 airmode); 0: eqs. 34-35 clipped per rotor", "bool"),
    _P("CTL_U1_MIN", 20.0, 0.0, 100.0, "N", "th_d = -atan2(u2, max(u1, this)): bounds the tilt-command gain 1/u1 at low collective (0: eq. 26)"),
    _P("CTL_F_ALIGN", 1, 0, 1, "", "1: below CTL_U1_MIN, F_T,d = the demand's component along th_d's thrust axis, >= 0 (eq. 27's |u| grew as u1 went negative); 0: sqrt(u1^2 + u2^2) (eq. 27)", "bool"),
    _P("CTL_AW_ADAPT", 0, 0, 7, "", "anti-windup of the adaptation (bits): while a rotor is clamped the step loses its component that deepens the clamp, 1 of a_hat_out, 4 of a_hat_in; 2: while u1 < CTL_U1_MIN, a_hat_out's that lowers u1; 0: the paper's law", "int"),
    _P("CTL_KD_X", 0.0, 0.0, 30.0, "N s/m", "extra -k_D s_x term (0: the paper's law)"),
    _P("CTL_KD_Z", 0.0, 0.0, 100.0, "N s/m", "extra -k_D s_z term (0: the paper's law)"),
    _P("CTL_KD_TH", 0.0, 0.0, 100.0, "N m s", "extra -k_D s_th term (0: the paper's law)"),
    # -- integral action and wind estimate of the sliding law (control/sliding.py; docs/paper.md,
    # "Reproducing the paper"): both 0 is the paper's law
    _P("CTL_INT", 1, 0, 1, "", "1: integral sliding surfaces s = e_dot + lam e + lam_I int e (Slotine and Li 7.1.3); 0: eqs. 19-20, 29", "bool"),
    _P("CTL_LAMI_X", 2.0, 0.0, 10.0, "1/s^2", "integral slope lam_I of s_x (2 with lam_x 2: roots of s_x = 0 at -1 +- i)"),
    _P("CTL_LAMI_Z", 2.0, 0.0, 10.0, "1/s^2", "integral slope lam_I of s_z"),
    _P("CTL_LAMI_TH", 9.0, 0.0, 50.0, "1/s^2", "integral slope lam_I of s_th (lam_th^2/4: both roots of s_th = 0 at -lam_th/2)"),
    _P("CTL_EI_MAX_X", 2.0, 0.0, 1000.0, "m s", "anti-windup: bound of int x_tilde"),
    _P("CTL_EI_MAX_Z", 2.0, 0.0, 1000.0, "m s", "anti-windup: bound of int z_tilde"),
    _P("CTL_EI_MAX_TH", 0.1, 0.0, 100.0, "rad s", "anti-windup: bound of int th_tilde"),
    _P("CTL_WIND", 0, 0, 1, "", "1: adaptive wind estimate w_hat (force x, z and moment) in u1, u2, M_T,d; 0: the paper's law", "bool"),
    _P("CTL_GAM_WX", 2.0, 0.0, 1000.0, "N s/m", "wind estimate: adaptation gain, w_hat_x_dot = this x s_x (per s)"),
    _P("CTL_GAM_WZ", 2.0, 0.0, 1000.0, "N s/m", "wind estimate: adaptation gain, w_hat_z_dot = this x s_z (per s)"),
    _P("CTL_GAM_WTH", 1.0, 0.0, 1000.0, "N m s", "wind estimate: adaptation gain, w_hat_th_dot = this x s_th (per s)"),
    _P("CTL_WMAX_X", 20.0, 0.0, 1000.0, "N", "wind estimate: projection bound |w_hat_x| (before c_t)"),
    _P("CTL_WMAX_Z", 20.0, 0.0, 1000.0, "N", "wind estimate: projection bound |w_hat_z| (before c_t)"),
    _P("CTL_WMAX_TH", 3.0, 0.0, 1000.0, "N m", "wind estimate: projection bound |w_hat_th| (before c_t)"),
    # -- the 'pid' baseline, a PX4-style cascade (control/pid.py): PX4's names where PX4 has the
    # gain; defaults are the ones pid.py documents (PX4's, or why not)
    _P("MPC_XY_P", 0.95, 0.0, 3.0, "1/s", "pid: position P gain, x"),
    _P("MPC_Z_P", 1.0, 0.0, 20.0, "1/s", "pid: position P gain, z"),
    _P("MPC_XY_VEL_MAX", 5.0, 0.1, 50.0, "m/s", "pid: largest velocity setpoint, x (PX4 12)"),
    _P("MPC_Z_VEL_MAX_UP", 5.0, 0.1, 50.0, "m/s", "pid: largest climb-rate setpoint (PX4 3)"),
    _P("MPC_Z_VEL_MAX_DN", 5.0, 0.1, 50.0, "m/s", "pid: largest descent-rate setpoint (PX4 1.5)"),
    _P("MPC_XY_VEL_P_ACC", 3.0, 1.0, 10.0, "1/s", "pid: velocity P gain, x (PX4 1.8)"),
    _P("MPC_XY_VEL_I_ACC", 1.0, 0.0, 8.0, "1/s^2", "pid: velocity I gain, x (PX4 0.4)"),
    _P("MPC_XY_VEL_D_ACC", 0.2, 0.0, 1.5, "", "pid: velocity D gain, x (on the measured acceleration)"),
    _P("MPC_Z_VEL_P_ACC", 4.0, 0.0, 50.0, "1/s", "pid: velocity P gain, z"),
    _P("MPC_Z_VEL_I_ACC", 2.0, 0.0, 50.0, "1/s^2", "pid: velocity I gain, z"),
    _P("MPC_Z_VEL_D_ACC", 0.0, 0.0, 10.0, "", "pid: velocity D gain, z (on the measured acceleration)"),
    _P("PID_VINT_MAX_X", 9.81, 0.0, 100.0, "m/s^2", "pid: bound of the x velocity integrator (PX4: tracking anti-windup only)"),
    _P("PID_VINT_MAX_Z", 9.81, 0.0, 100.0, "m/s^2", "pid: bound of the z velocity integrator (PX4: g)"),
    _P("MPC_VELD_LP", 5.0, 0.1, 200.0, "Hz", "pid: cutoff of the low-pass on the differenced velocity"),
    _P("MPC_TILTMAX_AIR", 45.0, 10.0, 89.0, "deg", "pid: largest tilt of the thrust vector"),
    _P("MPC_THR_MIN", 0.12, 0.0, 0.15, "", "pid: least collective, fraction of 2 VEH_TMAX"),
    _P("MPC_THR_MAX", 1.0, 0.5, 1.0, "", "pid: largest collective, fraction of 2 VEH_TMAX"),
    _P("MPC_THR_XY_MARG", 0.3, 0.0, 1.0, "", "pid: collective kept for the horizontal thrust, fraction of the largest"),
    _P("PID_HTE_EN", 1, 0, 1, "", "pid: 1: estimate the hover thrust (PX4 mc_hover_thrust_estimator)", "bool"),
    _P("PID_HTE_TAU", 2.0, 0.01, 100.0, "s", "pid: hover-thrust estimator time constant"),
    _P("PID_HTE_RESID", 3.0, 0.0, 100.0, "m/s^2", "pid: hover-thrust estimator residual clip"),
    _P("PID_HTE_MIN", 0.1, 0.05, 1.0, "", "pid: least hover thrust, fraction of 2 VEH_TMAX"),
    _P("PID_HTE_MAX", 0.9, 0.2, 1.0, "", "pid: largest hover thrust, fraction of 2 VEH_TMAX"),
    _P("PID_HTE_MIN_ALT", 0.3, 0.0, 100.0, "m", "pid: hover-thrust estimator runs above this height (PX4: its land detector)"),
    _P("MC_PITCH_P", 3.0, 1.0, 8.0, "1/s", "pid: pitch P gain (PX4 6.5)"),
    _P("MC_PITCHRATE_MAX", 220.0, 10.0, 2000.0, "deg/s", "pid: largest pitch-rate setpoint"),
    _P("MC_PITCHRATE_P", 0.35, 0.2, 3.0, "", "pid: pitch-rate P gain, normalised torque per rad/s (PX4 0.15)"),
    _P("MC_PITCHRATE_I", 1.0, 0.0, 50.0, "", "pid: pitch-rate I gain, normalised torque per rad (PX4 0.2)"),
    _P("MC_PITCHRATE_D", 0.003, 0.0, 0.03, "", "pid: pitch-rate D gain, normalised torque per rad/s^2"),
    _P("MC_PITCHRATE_FF", 0.0, 0.0, 0.5, "", "pid: pitch-rate feed-forward, normalised torque per rad/s"),
    _P("MC_PR_INT_LIM", 0.3, 0.0, 10.0, "", "pid: bound of the pitch-rate integrator, normalised torque"),
    _P("IMU_DGYRO_CUTOFF", 30.0, 0.1, 1000.0, "Hz", "pid: cutoff of the low-pass on the differenced pitch rate"),
    _P("PID_TORQUE_SCL", 0.0, 0.0, 100.0, "N m", "pid: moment of normalised torque 1 (0: VEH_TMAX VEH_ARM_L/2; else at least 10)"),
    _P("MC_AIRMODE", 1, 0, 1, "", "pid: 1: the mixer keeps the moment and shifts the collective (PX4 airmode, PX4 default 0)", "bool"),
    # -- the 'lqr' baseline (control/lqr.py): Bryson's rule, Q_ii = 1/dev_i^2, R_jj = 1/dev_j^2
    _P("LQR_DEV_X", 0.25, 0.05, 100.0, "m", "lqr: allowed deviation of x"),
    _P("LQR_DEV_Z", 0.25, 0.01, 100.0, "m", "lqr: allowed deviation of z"),
    _P("LQR_DEV_TH", 0.5, 0.05, 10.0, "rad", "lqr: allowed deviation of the pitch"),
    _P("LQR_DEV_XD", 1.0, 0.1, 100.0, "m/s", "lqr: allowed deviation of xd"),
    _P("LQR_DEV_ZD", 1.0, 1e-3, 100.0, "m/s", "lqr: allowed deviation of zd"),
    _P("LQR_DEV_THD", 2.0, 0.1, 100.0, "rad/s", "lqr: allowed deviation of the pitch rate"),
    _P("LQR_DEV_IX", 0.5, 0.1, 100.0, "m s", "lqr: allowed deviation of the x integral"),
    _P("LQR_DEV_IZ", 0.5, 1e-3, 100.0, "m s", "lqr: allowed deviation of the z integral"),
    _P("LQR_DEV_F", 10.0, 1e-3, 1000.0, "N", "lqr: allowed deviation of the collective"),
    _P("LQR_DEV_M", 2.0, 0.1, 20.0, "N m", "lqr: allowed deviation of the moment"),
    _P("LQR_POS_ERR_MAX", 1.0, 1e-3, 100.0, "m", "lqr: position error fed to the law clipped to this, per axis"),
    _P("LQR_INT_MAX", 2.0, 1e-3, 100.0, "m s", "lqr: bound of the integrators"),
    _P("LQR_INT_VBAND", 0.5, 0.0, 100.0, "m/s", "lqr: an axis integrates only while its velocity error is below this"),
    _P("LQR_TILT_MAX", 45.0, 1.0, 89.0, "deg", "lqr: largest trim pitch"),
    _P("LQR_AIRMODE", 1, 0, 1, "", "lqr: 1: the mixer keeps the moment and shifts the collective; 0: only lowers it", "bool"),
    # -- the vehicle as the autopilot knows it (nominal values: initial estimates, baselines)
    _P("VEH_ARM_L", 0.5, 0.05, 5.0, "m", "distance between the two rotors l"),
    _P("VEH_TMAX", 80.0, 1.0, 1000.0, "N", "largest thrust of one rotor (actuator commands are fractions of it)"),
    _P("VEH_MASS", 3.0, 0.1, 100.0, "kg", "nominal vehicle mass m"),
    _P("VEH_PAY_MASS", 2.0, 0.0, 100.0, "kg", "nominal payload mass m_p"),
    _P("VEH_PAY_ARM", 0.4, -5.0, 5.0, "m", "nominal payload offset l_p"),
    _P("VEH_CT", 1.0, 0.05, 10.0, "", "nominal thrust coefficient c_t"),
    _P("VEH_CD", 1.57, 0.0, 100.0, "kg/m", "nominal drag coefficient c_d"),
    _P("VEH_GRAVITY", 9.81, 1.0, 30.0, "m/s^2", "gravity"),
    # -- estimator
    _P("EKF_GYR_NOISE", 3.4e-4, 1e-6, 1.0, "rad/s/rtHz", "gyro white-noise density"),
    _P("EKF_GYR_BIAS_RW", 3.9e-5, 0.0, 1.0, "rad/s^2/rtHz", "gyro bias random walk"),
    _P("EKF_ACC_NOISE", 4.0e-3, 1e-6, 10.0, "m/s^2/rtHz", "accelerometer white-noise density"),
    _P("EKF_ACC_BIAS_RW", 6.0e-3, 0.0, 10.0, "m/s^3/rtHz", "accelerometer bias random walk"),
    _P("EKF_GPS_P_NOISE", 0.3, 0.01, 100.0, "m", "GPS position noise (1 sigma)"),
    _P("EKF_GPS_V_NOISE", 0.1, 0.01, 100.0, "m/s", "GPS velocity noise (1 sigma)"),
    _P("EKF_BARO_NOISE", 0.1, 0.01, 100.0, "m", "barometer noise (1 sigma)"),
    _P("EKF_GATE_PROB", 0.999, 0.5, 0.999999, "", "innovation gate: chi-square quantile of the NIS"),
    _P("EKF_DELAY_COMP", 1, 0, 1, "", "1: fuse GPS against the state at its sample time", "bool"),
    # -- navigation and flight
    _P("NAV_PLANE_HDG", 0.0, -360.0, 360.0, "deg", "heading of the flight plane's x axis, clockwise from north"),
    _P("NAV_TKO_SPEED", 1.0, 0.1, 10.0, "m/s", "take-off climb speed"),
    _P("NAV_LAND_SPEED", 0.7, 0.1, 5.0, "m/s", "landing descent speed"),
    _P("NAV_CRUISE_SPEED", 2.0, 0.1, 10.0, "m/s", "peak speed between mission waypoints (DO_CHANGE_SPEED changes it)"),
    _P("NAV_ACC_RAD", 1.0, 0.05, 50.0, "m", "waypoint acceptance radius when the item gives none"),
    _P("NAV_XTRACK_TOL", 2.0, 0.0, 1000.0, "m", "largest cross-track offset of an item from the flight plane"),
    _P("NAV_TKO_ALT", 2.5, 0.5, 500.0, "m", "take-off altitude when a command gives none (PX4 MIS_TAKEOFF_ALT)"),
    _P("NAV_RTL_ALT", 5.0, 0.5, 500.0, "m", "return-to-launch altitude (no lower than the current one; PX4 RTL_RETURN_ALT)"),
    _P("NAV_RTL_SPEED", 2.0, 0.1, 10.0, "m/s", "return-to-launch speed"),
    _P("NAV_MAX_DIST", 1000.0, 10.0, 10000.0, "m", "farthest from home along the plane an offboard setpoint or a reposition may go (PX4 GF_MAX_HOR_DIST)"),
    _P("COM_DISARM_LAND", 1.0, -1.0, 60.0, "s", "disarm this long after landing is detected (-1: never)"),
    _P("COM_DISARM_PRFLT", 10.0, -1.0, 600.0, "s", "disarm this long after arming if no take-off follows (-1: never)"),
    _P("COM_ARM_EKF", 1, 0, 1, "", "1: arming needs a converged estimator and fresh GPS and baro", "bool"),
    _P("COM_GCS_TO", 3.0, 0.5, 600.0, "s", "ground station lost after this long without its HEARTBEAT (wall time; MAVSDK uses 3 s)"),
    _P("COM_GCSL_ACT", 0, 0, 3, "", "on ground-station loss while flying: 0 nothing (the default, as PX4 and ArduPilot ship), 1 hold, 2 return to launch, 3 land", "int"),
    _P("COM_FENCE_ACT", 0, 0, 3, "", "on a geofence breach in flight (outside the inclusion shape, inside an exclusion shape): 0 announce only, 1 hold, 2 return to launch, 3 land (PX4 GF_ACTION)", "int"),
    _P("COM_GPSL_LAND_T", 10.0, 0.0, 600.0, "s", "GPS lost in flight (no 3D fix for 1 s): hold on the IMU and barometer, and land after this long"),
    _P("COM_OF_LOSS_T", 0.5, 0.05, 60.0, "s", "offboard: hold when no setpoint has come for this long (wall time, PX4 COM_OF_LOSS_T)"),
    _P("MIS_RETRY_S", 0.02, 0.005, 10.0, "s", "mission upload: ask again for an item after this much silence (wall time; SITL loopback answers in 0.1 ms: raise it on a radio link)"),
    _P("MAV_SYS_ID", 1, 1, 250, "", "MAVLink system id towards the ground station", "int"),
    _P("MAV_GCS_SYSID", 255, 1, 255, "", "the ground station's system id: only its HEARTBEATs feed the ground-station-loss failsafe (ArduPilot SYSID_MYGCS; QGroundControl and MAVProxy 255, MAVSDK 245)", "int"),
    _P("MAV_GCS_ENFORCE", 0, 0, 1, "", "1: messages that change anything (commands, modes, parameters, missions, fence, rally, offboard, signing) are refused from every system id but MAV_GCS_SYSID (ArduPilot SYSID_ENFORCE)", "bool"),
    _P("MAV_SIGN_READS", 1, 0, 1, "", "with a signing key: 1 unsigned reads are answered (heartbeats, parameter and mission downloads, REQUEST_MESSAGE); 0 every unsigned message is dropped. What changes anything must be signed either way", "bool"),
    _P("COM_LINK_TO", 10.0, 0.5, 600.0, "s", "end the session when the simulator link is silent this long (wall time)"),
    _P("COM_RDY_HOLD_S", 0.0, 0.0, 600.0, "s", "lockstep: when first ready to arm, stop the clock until a ground station "
       "has armed the vehicle and given it something to do (or a command of it was refused), at most this long "
       "(wall time; 0: never; tandem fly: 60)"),
    _P("COM_END_DISARM", 0, 0, 1, "", "1: end the simulation session when the vehicle disarms after having been armed "
       "(tandem fly)", "bool"),
    # -- the kinodynamic RRT* planner (planning/rrt_star.py, docs/planner.md)
    _P("PLN_ENABLE", 1, 0, 1, "", "1: a mission flies the planner's legs among the fence's obstacles (planning/mission_plan.py); 0: straight minimum-jerk segments", "bool"),
    _P("PLN_MARGIN_M", 0.5, 0.0, 20.0, "m", "planner: clearance kept from every obstacle and the boundary (plus VEH_ARM_L/2) and the ground"),
    _P("PLN_R", 0.5, 1e-3, 1000.0, "s^5/m^2", "planner: control weight R of the cost integral (1 + u^T R u) dt (eq. 11), per axis"),
    _P("PLN_ITER", 3000, 1, 1000000, "", "planner: iterations budget per plan", "int"),
    _P("PLN_ITER_TICK", 5, 1, 100000, "", "planner: iterations run per control tick while a plan improves (about 1-4 ms of CPU at 5; the tick is 4 ms)", "int"),
    _P("PLN_V_MAX_MPS", 5.0, 0.1, 50.0, "m/s", "planner: largest horizontal speed"),
    _P("PLN_VZ_MAX_MPS", 3.0, 0.1, 50.0, "m/s", "planner: largest vertical speed"),
    _P("PLN_PITCHMAX_RAD", 0.6, 0.01, 1.5, "rad", "planner: largest pitch |atan2(xdd, zdd + g)|"),
    _P("PLN_THR_MARGIN", 0.15, 0.0, 0.45, "", "planner: collective kept for the controller at both ends, fraction of 2 c_t VEH_TMAX"),
    _P("PLN_MODEL", 0, 0, 1, "", "planner: 0 double integrator (closed form), 1 hover linearisation eq. 3 (numerical)", "int"),
    _P("PLN_SEED", 0, 0, 2147483647, "", "planner: seed of its random samples", "int"),
    _P("PLN_REPLAN_EST", 0, 0, 1, "", "1: replan the mission's legs not yet flown with the adaptive loops' estimate (m+m_p)/c_t when it moves by more than PLN_REPLAN_TOL from the value the plan used (docs/planner.md)", "bool"),
    _P("PLN_REPLAN_TOL", 0.1, 0.01, 10.0, "", "planner: relative change of the estimate that starts a replan (PLN_REPLAN_EST)"),
)

BY_NAME: dict[str, Param] = {p.name: p for p in PARAMS}
# 0 means "derived from the vehicle"; any other value must be at least this (below it the loop
# has too little authority: PID_TORQUE_SCL = 5 crashed a hover, tests/closed_loop/test_gain_ranges.py)
NONZERO_LO: dict[str, float] = {"PID_TORQUE_SCL": 10.0}
# read-only while armed: the controller's type, the vehicle's constants (the nominal model the
# flying loop was built on; VEH_TMAX = 1000 in flight scaled every rotor command and crashed it)
# and the initial estimates' scale (set while disarmed it re-initialises the adaptive estimates,
# as a fresh boot would: in flight it would mean nothing or throw away what the loop has learned)
ARMED_READ_ONLY: tuple[str, ...] = ("CTL_TYPE", "CTL_INIT_SCALE") + tuple(p.name for p in PARAMS if p.name.startswith("VEH_"))


def armed_refusal(name: str) -> str | None:
    """Why ``name`` may not be set while the vehicle is armed, or None."""
    if name not in ARMED_READ_ONLY:
        return None
    what = ("the controller" if name == "CTL_TYPE" else
            "the adaptive estimates' starting point, re-initialised when it is set disarmed" if name == "CTL_INIT_SCALE"
            else "a vehicle constant")
    return f"{name} cannot change while armed ({what}; set it on the ground)"
assert all(len(p.name) <= 16 and p.name.isupper() for p in PARAMS)
assert len(BY_NAME) == len(PARAMS)


class ParamError(ValueError):
    pass


def check(name: str, value) -> float:
    """The value as stored, or ParamError saying why it is refused."""
    p = BY_NAME.get(name)
    if p is None:
        raise ParamError(f"unknown parameter {name!r}")
    if isinstance(value, bool):
        value = float(value)
    v = number(value, name, p.lo, p.hi, unit=p.unit, whole=p.kind != "float", error=ParamError)
    least = NONZERO_LO.get(name)
    if least is not None and 0.0 < v < least:
        e = ParamError(f"{name} = {value!r}: 0 (derived from the vehicle) or at least {least:g} {p.unit}")
        e.why = f"0 (derived from the vehicle) or at least {least:g} {p.unit}"
        raise e
    return v


class ParamStore:
    """Current values by name; every set goes through ``check``."""

    def __init__(self, overrides: dict | None = None):
        self.version = 0         # grows with every accepted set: readers rebuild what they derive
        self._v = {p.name: float(p.default) for p in PARAMS}
        for k, v in (overrides or {}).items():
            self._v[k] = check(k, v)
        _check_bounds(self)       # bounds are checked as pairs once all overrides are in

    def __getitem__(self, name: str) -> float:
        return self._v[name]

    def set(self, name: str, value) -> float:
        old = self._v.get(name)
        self._v[name] = check(name, value)
        if name.endswith(("_MIN", "_MAX")) and name.startswith("CTL_A") and old is not None:
            try:
                _check_bounds(self)
            except ParamError:
                self._v[name] = old
                raise
        self.version += 1
        return self._v[name]

    def as_dict(self) -> dict[str, float]:
        return dict(self._v)

    def controller_name(self) -> str:
        return CONTROLLERS[int(self._v["CTL_TYPE"])]


def _check_bounds(store: "ParamStore") -> None:
    for a in ("AOUT1", "AOUT2", "AIN1", "AIN2"):
        if store[f"CTL_{a}_MIN"] > store[f"CTL_{a}_MAX"]:
            raise ParamError(f"CTL_{a}_MIN = {store[f'CTL_{a}_MIN']:g} is above CTL_{a}_MAX = {store[f'CTL_{a}_MAX']:g}")


def markdown_table() -> str:
    rows = ["| name | default | range | unit | meaning |", "|---|---|---|---|---|"]
    for p in PARAMS:
        rows.append(f"| `{p.name}` | {p.default:g} | [{p.lo:g}, {p.hi:g}] | {p.unit} | {p.doc} |")
    return "\n".join(rows)


if __name__ == "__main__":
    if "--markdown" in sys.argv:
        print(markdown_table())
