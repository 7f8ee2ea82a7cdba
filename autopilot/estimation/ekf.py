"""Planar (x-z) inertial state estimator: an IMU-driven extended Kalman filter on filterpy.

Frames and signs (fixed for the project): world ``x`` forward (north), ``z`` UP,
``g = 9.81 m/s^2``; pitch ``th`` positive nose-up; body frame FRD.  The body forward axis in
world (x, z-up) coordinates is ``(cos th, sin th)`` and the body down axis ``(sin th, -cos th)``,
so an accelerometer specific force ``f_b = (fx, fz)`` (body x forward, body z down) maps to the
world as::

    f_wx = fx cos th + fz sin th
    f_wz = fx sin th - fz cos th        a = f_w + (0, -g)

(level and at rest: ``fx = 0, fz = -g``).  The gyro measures the pitch rate (body y, FRD).

State ``x = [x, z, th, xd, zd, b_g, b_ax, b_az]`` (m, m, rad, m/s, m/s, rad/s, m/s^2, m/s^2):
position, pitch, velocity, gyro bias and accelerometer biases on body x and z.  Measured
``gyro = thd + b_g + noise`` and ``accel = f_b + b_a + noise``.

* Prediction (every IMU sample): nonlinear kinematic model (:func:`propagate_inplace`, pitch by
  Euler, velocity with the mid-interval pitch, position with the constant-acceleration term)
  and its analytic Jacobian ``F``; filterpy's ``ExtendedKalmanFilter.predict`` is used for the
  covariance ``P = F P F' + Q`` with the state step supplied by an overridden ``predict_x``
  (filterpy's own ``predict_x`` would use ``x = F x``, wrong for this model).  ``Q`` is the
  exact discretisation of the IMU noise densities (white-noise acceleration on each world axis;
  the accelerometer noise is isotropic, so ``Q`` does not depend on the pitch) and of the bias
  random walks; it is cached per ``dt``. A step is one kernel call (``predict_frame``: the full
  scale, ``dt``, ``predict_step``'s arithmetic and guards, the history's push, the averages for
  levelling on the ground).
* Updates: GPS position + velocity (linear ``H``) and barometric altitude, through filterpy's
  ``ExtendedKalmanFilter.update`` (Joseph form), after a chi-square gate on the normalised
  innovation squared (NIS); the arithmetic in compiled kernels (``scalar_update`` for the baro,
  with ``x`` and ``P`` written in place by ``scalar_fuse``; for the GPS ``gps_innovation``, the
  delayed state's look-up, ``y``, ``S`` and the NIS, then ``gain_update`` after scipy's inverse of
  ``S``), tested to the bit against the Python.  Rejected samples are counted per sensor; after a long streak of
  rejections the measured components are reset to the measurement (so a filter that lost
  track cannot lock itself out); a GPS reset whose horizontal innovation failed also re-opens
  the pitch and ``b_ax`` covariance (``_reopen_attitude``) in the air, and on the ground (the
  caller's ``airborne``) sets the pitch from the gravity direction at rest (``level_at_rest``,
  which the caller also asks for while landed); GPS back after an outage is reset to at its
  first rejected fix.  A baro reset while no GPS is fused also resets the vertical
  velocity (nothing else observes it then): height and velocity from a line fitted through the
  run's rejected innovations (``_reset_height_and_velocity``; ``counters.baro_vel_resets``).

Delayed GPS ("innovation at the sample time, correction at the current time")
    Each IMU step pushes ``(t, x)`` into a short ring buffer (``history_length_s``).  A
    measurement stamped with its sample time ``t_s < t_now`` is compared with the buffered
    state at ``t_s`` (linear interpolation between the two bracketing IMU frames):
    ``y = z - H x(t_s)``.  Equivalently the measurement is shifted to the present by the
    filter's own motion since ``t_s`` (``z + H (x_now - x(t_s))``).  ``S`` and ``K`` use the
    current ``P`` and the correction ``K y`` is applied to the current state; the same
    correction is added to every buffered state, so the buffer always holds the current best
    trajectory and corrections made between ``t_s`` and now (e.g. 50 Hz baro updates) are not
    counted twice.  Why this and not rewind-and-replay: it costs one buffer look-up per
    measurement instead of re-running ~25 IMU steps (0.1 s latency at 250 Hz) and re-fusing the
    baro samples in between, and its only approximation -- ignoring how ``P`` changed over the
    latency, i.e. using ``P(now)`` instead of the cross-covariance ``P(now, t_s)`` -- is small
    for latencies of a few tenths of a second.  The position/velocity
    error it removes is ``v * latency`` (1 m at 10 m/s with 0.1 s latency).

Robustness
    Non-finite inputs are skipped and counted (the IMU time is not advanced, so the next
    sample integrates over the gap), and so are values no real sensor can give: an IMU sample
    past the full scale of a MEMS IMU (``accel_range_mps2``, 16 g; ``gyro_range_radps``,
    2000 deg/s), a GPS fix further than ``gps_range_m`` from home or faster than
    ``gps_speed_range_mps``, a barometric altitude beyond ``baro_range_m`` (``counters.*_out_of_range``).
    The state has an envelope (``envelope``: position, pitch, velocity, biases).  If the state
    or ``P`` ever becomes non-finite, or the state leaves its envelope, the filter resets to the
    newest buffered state inside the envelope (or level at rest at the origin) with the initial
    covariance, and counts/reports it (``counters.nonfinite_resets`` / ``envelope_resets``,
    ``last_reset_reason``); the autopilot lands on a reset (``core.py``).

Pure core: parameters in, no I/O, no MAVLink, no wall clock.  All times are float seconds on
the caller's clock (IMU, GPS sample time and baro time on the same time base).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.linalg import inv as _inv   # what filterpy's update inverts S with

from tandem_common import jit
from tandem_common.jit import kernel
from tandem_common.quickinit import quick_init

try:   # scipy.linalg.inv's own worker (scipy >= 1.16), without its argument checks
    from scipy.linalg._batched_linalg import _inv as _scipy_inv_core
except ImportError:  # pragma: no cover - an older scipy: inv itself
    _scipy_inv_core = None


def _inv_as_scipy(S: np.ndarray, finite: bool = False) -> np.ndarray:
    """``scipy.linalg.inv(S)`` for a finite square float64 ``S``: its worker called directly (the
    same call ``inv`` makes, so the same bits), and ``inv`` itself for anything it would warn
    about or refuse. ``finite``: the caller knows every entry of ``S`` is finite (else its sum says
    whether they are: an overflowing sum goes the long way, to the same answer)."""
    if _scipy_inv_core is not None and (finite or math.isfinite(float(_sum(S, None)))):
        out, errors = _scipy_inv_core(S, -1, False, False)
        if not errors:
            return out
    return _inv(S)

__all__ = [
    "NX",
    "IX",
    "IZ",
    "ITH",
    "IXD",
    "IZD",
    "IBG",
    "IBAX",
    "IBAZ",
    "STATE_NAMES",
    "EkfParams",
    "EkfCounters",
    "EkfHealth",
    "Innovation",
    "PlanarEkf",
    "propagate_inplace",
    "transition",
    "transition_jacobian",
    "process_noise",
    "level_pitch_from_accel",
]

# State layout.
NX = 8
IX, IZ, ITH, IXD, IZD, IBG, IBAX, IBAZ = range(NX)
STATE_NAMES = (
    "x_m",
    "z_m",
    "th_rad",
    "xd_mps",
    "zd_mps",
    "gyro_bias_radps",
    "accel_bias_x_mps2",
    "accel_bias_z_mps2",
)

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class EkfParams:
    """Estimator parameters (SI units in the names; defaults = simulator sensor defaults)."""

    gravity_mps2: float = 9.81
    # IMU noise model: white-noise densities and bias random walks (continuous time).
    gyro_noise_density_radps_rthz: float = 3.4e-4
    gyro_bias_rw_radps2_rthz: float = 3.9e-5
    gyro_bias_init_sigma_radps: float = 8.7e-3
    accel_noise_density_mps2_rthz: float = 4e-3
    accel_bias_rw_mps3_rthz: float = 6e-3
    accel_bias_init_sigma_mps2: float = 0.196
    # Measurement noise (1-sigma).
    gps_pos_sigma_m: float = 0.3
    gps_vel_sigma_mps: float = 0.1
    baro_sigma_m: float = 0.1
    # Innovation gate: chi-square quantile of the NIS (per measurement dimension).
    gate_probability: float = 0.999
    # Consecutive rejections after which the measured components are reset to the measurement:
    # half a second of each sensor (GPS at 10 Hz, baro at 50 Hz). A touchdown stops the vehicle
    # within one IMU sample, which the filter cannot see; it must not then reject the sensors for
    # long while it believes it is still descending through the ground.
    gps_max_consecutive_rejects: int = 5
    baro_max_consecutive_rejects: int = 25
    # Without GPS the baro reset also resets the vertical velocity, from the rejected samples
    # (``PlanarEkf._reset_height_and_velocity``); its 1-sigma after the reset is at least this.
    baro_reset_vel_sigma_mps: float = 0.5
    # Delayed measurements: compare with the buffered state at the sample time.
    delay_compensation: bool = True
    history_length_s: float = 0.5
    nominal_imu_dt_s: float = 0.004
    max_imu_dt_s: float = 0.05  # longer IMU gaps are integrated as this step (and counted)
    # Initialisation (when no initial state is given: on the first GPS sample).
    init_level_from_accel: bool = True  # pitch from the averaged gravity direction
    init_gyro_bias_from_rest: bool = True  # gyro bias = averaged gyro if the vehicle is at rest
    init_average_tau_s: float = 1.0  # time constant of the pre-init IMU averages
    init_rest_accel_tol_mps2: float = 0.7  # | |f| - g | below this counts as at rest
    init_rest_gyro_tol_radps: float = 0.05  # |mean gyro| below this counts as at rest
    init_pitch_sigma_rad: float = 0.2  # pitch sigma when not levelled from the accelerometer
    init_rest_gyro_bias_sigma_radps: float = 2e-3
    # On the ground (the caller's word): the pitch from the gravity direction at rest, averaged
    # over this time constant (``PlanarEkf.level_at_rest``).
    rest_average_tau_s: float = 0.25
    # Health / pre-arm thresholds (1-sigma).
    converged_pos_sigma_m: float = 1.0
    converged_vel_sigma_mps: float = 0.5
    converged_pitch_sigma_rad: float = 0.035
    sensor_timeout_s: float = 0.5
    # Physical ranges of the sensors: a value outside is not a measurement (skipped, counted).
    accel_range_mps2: float = 16.0 * 9.80665    # a MEMS accelerometer's widest full scale, 16 g
    gyro_range_radps: float = math.radians(2000.0)   # a MEMS gyro's widest full scale
    gps_range_m: float = 100_000.0              # from home, in the plane
    gps_speed_range_mps: float = 515.0          # a civil receiver's speed limit
    baro_range_m: float = 20_000.0              # above or below home
    # The state's envelope (absolute bound per state, in STATE_NAMES order): outside, the filter
    # has diverged and resets.
    envelope: tuple = (100_000.0, 100_000.0, 2.0 * math.pi, 300.0, 300.0, 1.0, 20.0, 20.0)

    def __post_init__(self) -> None:
        positive = (
            "gravity_mps2",
            "gyro_noise_density_radps_rthz",
            "accel_noise_density_mps2_rthz",
            "gyro_bias_init_sigma_radps",
            "accel_bias_init_sigma_mps2",
            "gps_pos_sigma_m",
            "gps_vel_sigma_mps",
            "baro_sigma_m",
            "baro_reset_vel_sigma_mps",
            "history_length_s",
            "nominal_imu_dt_s",
            "max_imu_dt_s",
            "init_average_tau_s",
            "init_pitch_sigma_rad",
            "init_rest_gyro_bias_sigma_radps",
            "rest_average_tau_s",
            "accel_range_mps2",
            "gyro_range_radps",
            "gps_range_m",
            "gps_speed_range_mps",
            "baro_range_m",
        )
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"EkfParams.{name} must be finite and > 0, got {v!r}")
        for name in ("gyro_bias_rw_radps2_rthz", "accel_bias_rw_mps3_rthz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"EkfParams.{name} must be finite and >= 0, got {v!r}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError("EkfParams.gate_probability must be in (0, 1)")
        if len(self.envelope) != NX or not all(math.isfinite(v) and v > 0.0 for v in self.envelope):
            raise ValueError(f"EkfParams.envelope must be {NX} finite bounds > 0, got {self.envelope!r}")
        if self.gps_max_consecutive_rejects < 1 or self.baro_max_consecutive_rejects < 1:
            raise ValueError("EkfParams.*_max_consecutive_rejects must be >= 1")


@dataclass(slots=True)
class EkfCounters:
    """Event counters (monotonic; for logs and health)."""

    imu_steps: int = 0
    imu_nonfinite: int = 0
    imu_out_of_range: int = 0  # past the IMU's full scale (skipped)
    imu_bad_dt: int = 0  # dt <= 0 (skipped) or dt > max_imu_dt_s (clamped)
    gps_accepted: int = 0
    gps_rejected: int = 0
    gps_nonfinite: int = 0
    gps_out_of_range: int = 0
    gps_too_old: int = 0  # sample time older than the history buffer
    gps_resets: int = 0
    baro_accepted: int = 0
    baro_rejected: int = 0
    baro_nonfinite: int = 0
    baro_out_of_range: int = 0
    baro_too_old: int = 0
    baro_resets: int = 0
    baro_vel_resets: int = 0  # baro resets without GPS: the vertical velocity reset too
    ground_levels: int = 0  # on the ground: the pitch set from the gravity direction at rest
    nonfinite_resets: int = 0
    envelope_resets: int = 0  # the state left its envelope: reset


@quick_init
@dataclass(frozen=True, slots=True)
class Innovation:
    """One gated measurement, for logs: ``y = z - h(x(t_s))``, ``S``, NIS and the decision."""

    sensor: str
    t_s: float
    y: np.ndarray
    S: np.ndarray
    nis: float
    gate: float
    accepted: bool


@dataclass(frozen=True, slots=True)
class EkfHealth:
    """Snapshot for pre-arm checks and logs."""

    initialised: bool
    converged: bool
    pos_sigma_m: float  # max of the x and z 1-sigma
    vel_sigma_mps: float
    pitch_sigma_rad: float
    gps_fresh: bool
    baro_fresh: bool
    nonfinite_resets: int
    last_reset_reason: Optional[str]


# --------------------------------------------------------------------------------------------
# Pure model functions
# --------------------------------------------------------------------------------------------


@kernel
def propagate_inplace(
    x: np.ndarray,
    F: np.ndarray,
    gyro_y_radps: float,
    accel_x_mps2: float,
    accel_z_mps2: float,
    dt_s: float,
    g_mps2: float,
) -> None:
    """One IMU step in place: ``x <- f(x, u, dt)`` and ``F <- df/dx`` evaluated at the old ``x``.

    ``F`` must already hold the identity on its diagonal and zeros elsewhere except the entries
    written here (the same entries are overwritten on every call). A kernel (``tandem_common.jit``).
    """
    px, pz, th, vx, vz, bg, bax, baz = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    # Bias-corrected IMU.
    w = gyro_y_radps - bg
    fx = accel_x_mps2 - bax
    fz = accel_z_mps2 - baz
    # Mid-interval pitch rotates the specific force to the world frame.
    hdt = 0.5 * dt_s
    thm = th + w * hdt
    c = math.cos(thm)
    s = math.sin(thm)
    ax = fx * c + fz * s
    az_g = fx * s - fz * c  # world specific force z (= az + g)
    az = az_g - g_mps2
    hdt2 = hdt * dt_s  # dt^2 / 2
    # State step (constant acceleration over dt).
    th_new = th + w * dt_s
    if th_new > math.pi:  # keep the pitch in [-pi, pi)
        th_new -= _TWO_PI
    elif th_new < -math.pi:
        th_new += _TWO_PI
    x[0] = px + vx * dt_s + ax * hdt2
    x[1] = pz + vz * dt_s + az * hdt2
    x[2] = th_new
    x[3] = vx + ax * dt_s
    x[4] = vz + az * dt_s
    # Jacobian: d(ax, az)/d(thm) = (-(az + g), ax); d thm/d th = 1, d thm/d bg = -dt/2;
    # d(ax, az)/d(bax, baz) = -(c, s), -(s, -c).
    dax_th = -az_g
    daz_th = ax
    dax_bg = -dax_th * hdt
    daz_bg = -daz_th * hdt
    F[IX, IXD] = dt_s
    F[IZ, IZD] = dt_s
    F[ITH, IBG] = -dt_s
    F[IXD, ITH] = dax_th * dt_s
    F[IXD, IBG] = dax_bg * dt_s
    F[IXD, IBAX] = -c * dt_s
    F[IXD, IBAZ] = -s * dt_s
    F[IZD, ITH] = daz_th * dt_s
    F[IZD, IBG] = daz_bg * dt_s
    F[IZD, IBAX] = -s * dt_s
    F[IZD, IBAZ] = c * dt_s
    F[IX, ITH] = dax_th * hdt2
    F[IX, IBG] = dax_bg * hdt2
    F[IX, IBAX] = -c * hdt2
    F[IX, IBAZ] = -s * hdt2
    F[IZ, ITH] = daz_th * hdt2
    F[IZ, IBG] = daz_bg * hdt2
    F[IZ, IBAX] = -s * hdt2
    F[IZ, IBAZ] = c * hdt2


def _sum64(P: np.ndarray) -> float:
    """``np.add.reduce(P, None)`` of an 8 x 8 C-ordered ``P`` in numpy's order (its pairwise sum:
    eight running sums down the columns, then one level of pairs), to the bit, overflow included
    (tests/unit/test_jit.py). For the compiled predict (``_sum_P``); the Python one calls numpy."""
    r0, r1, r2, r3, r4, r5, r6, r7 = P[0, 0], P[0, 1], P[0, 2], P[0, 3], P[0, 4], P[0, 5], P[0, 6], P[0, 7]
    for i in range(1, 8):
        r0 += P[i, 0]
        r1 += P[i, 1]
        r2 += P[i, 2]
        r3 += P[i, 3]
        r4 += P[i, 4]
        r5 += P[i, 5]
        r6 += P[i, 6]
        r7 += P[i, 7]
    return ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))


# P's sum in the predict's guard: _sum64 compiled, or numpy's own call in the Python predict
_sum_P = kernel(_sum64, "_sum_P") if jit.ENABLED else (lambda P: float(np.add.reduce(P, None)))

PREDICT_OK, PREDICT_NONFINITE, PREDICT_OUTSIDE = 0, 1, 2


@jit.warm_up
def _warm_up() -> None:
    """``predict_step``'s first call, on the filter's types, as the first filter is made (not at the
    first frame: ``tandem_common.jit``)."""
    predict_step(np.zeros(NX), np.eye(NX), np.eye(NX), np.eye(NX), 0.0, 0.0, -9.81, 0.004, 9.81,
                 np.ones(NX))
    predict_frame(np.zeros(NX), np.eye(NX), np.eye(NX), np.eye(NX), 0.0, 0.004, 0.0, 0.0, -9.81,
                  np.array([35.0, 157.0, 0.05, 9.81, 0.25]), np.ones(NX), np.zeros(2), np.zeros((2, NX)), 0,
                  np.array([0.004, 0.0, 0.0, 0.0, 0.0]))
    scalar_update(np.zeros(NX), np.zeros(NX), np.eye(NX), IZ, np.zeros(1), np.eye(1), 10.0, 2.0,
                  np.ones(NX), np.zeros((2, NX)))
    scalar_fuse(np.zeros(NX), np.zeros(NX), np.eye(NX), IZ, np.zeros(1), np.eye(1), 10.0, 2.0,
                np.ones(NX), np.zeros((2, NX)))
    gps = np.array(_GPS_IDX, dtype=np.intp)
    gps_innovation(np.zeros(NX), np.eye(NX), np.zeros(2), np.zeros((2, NX)), 0.0, True, gps, np.zeros(4), np.eye(4))
    gain_update(np.zeros(NX), np.eye(NX), gps, np.zeros(4), _inv_as_scipy(2.0 * np.eye(4)), np.eye(4),
                np.ones(NX), np.zeros((2, NX)))


@kernel
def predict_step(x: np.ndarray, F: np.ndarray, P: np.ndarray, Q: np.ndarray, gyro_y_radps: float,
                 accel_x_mps2: float, accel_z_mps2: float, dt_s: float, g_mps2: float,
                 envelope: np.ndarray) -> tuple:
    """The prediction's arithmetic, a kernel: ``propagate_inplace`` (``x`` and ``F`` in place), then
    ``P = F P F' + Q`` (``np.dot``: numpy's products, or numba's call of the same BLAS routine), and
    the guards. Returns the new ``P`` and ``PREDICT_OK``, ``PREDICT_NONFINITE`` (``P`` or ``x`` not
    finite: ``P``'s sum plus ``x``'s in numpy's order is not), or ``PREDICT_OUTSIDE`` (``x`` outside
    ``envelope``, the bound of each state)."""
    propagate_inplace(x, F, gyro_y_radps, accel_x_mps2, accel_z_mps2, dt_s, g_mps2)
    P_new = np.dot(np.dot(F, P), F.T) + Q
    # x's sum as _sum8's (np.add.reduce's order at 8 values)
    sx = ((x[0] + x[1]) + (x[2] + x[3])) + ((x[4] + x[5]) + (x[6] + x[7]))
    if not math.isfinite(_sum_P(P_new) + sx):
        return P_new, PREDICT_NONFINITE
    for i in range(NX):
        e = envelope[i]
        if not -e <= x[i] <= e:            # False for NaN
            return P_new, PREDICT_OUTSIDE
    return P_new, PREDICT_OK


# predict_frame's further answers: the sample past the IMU's full scale, a time not after the last,
# Q stale for this dt (nothing done: the caller makes Q and calls again); and a flag added to the
# answer when dt was clamped to the longest step
PREDICT_OUT_OF_RANGE, PREDICT_BAD_DT, PREDICT_NEW_Q, PREDICT_CLAMPED = 3, 4, 5, 8
# predict_frame's limits (``PlanarEkf._limits``) and its filter state (``PlanarEkf._pstate``), by index
LIM_GYRO, LIM_ACCEL, LIM_MAX_DT, LIM_G, LIM_REST_TAU = range(5)
PS_Q_DT, PS_REST_N, PS_REST_FX, PS_REST_FZ, PS_REST_GYRO = range(5)


@kernel
def predict_frame(x: np.ndarray, F: np.ndarray, P: np.ndarray, Q: np.ndarray, t_prev_s: float, t_s: float,
                  gyro_y_radps: float, accel_x_mps2: float, accel_z_mps2: float, limits: np.ndarray,
                  envelope: np.ndarray, hist_t: np.ndarray, hist_x: np.ndarray, hist_i: int,
                  state: np.ndarray) -> int:
    """``PlanarEkf.predict_imu`` of an initialised filter with a time, past its non-finite check, in
    one call: the IMU's full scale (``limits``: ``LIM_*``), ``dt = t_s - t_prev_s`` (not positive:
    ``PREDICT_BAD_DT``; past the longest step: clamped, ``PREDICT_CLAMPED`` added to the answer),
    ``Q``'s staleness for this ``dt`` (``state[PS_Q_DT]``: ``PREDICT_NEW_Q``, nothing changed), then
    ``predict_step`` (``x`` and ``F`` in place, the new ``P`` written into ``P``) and its guards; past
    them, the history's push at ``hist_i`` (``t_s`` and ``x``) and the averages for levelling on the
    ground (``state[PS_REST_*]``: an EMA with a cumulative-mean start). Returns ``PREDICT_OK``,
    ``PREDICT_NONFINITE`` or ``PREDICT_OUTSIDE`` (plus ``PREDICT_CLAMPED``), or one of the
    answers above that changed nothing."""
    if (abs(gyro_y_radps) > limits[LIM_GYRO] or abs(accel_x_mps2) > limits[LIM_ACCEL]
            or abs(accel_z_mps2) > limits[LIM_ACCEL]):
        return PREDICT_OUT_OF_RANGE
    dt = t_s - t_prev_s
    if dt <= 0.0:
        return PREDICT_BAD_DT
    clamped = 0
    if dt > limits[LIM_MAX_DT]:
        clamped = PREDICT_CLAMPED
        dt = limits[LIM_MAX_DT]
    q_dt = state[PS_Q_DT]
    if abs(dt - q_dt) > 1e-3 * q_dt:
        return PREDICT_NEW_Q
    P_new, status = predict_step(x, F, P, Q, gyro_y_radps, accel_x_mps2, accel_z_mps2, dt, limits[LIM_G],
                                 envelope)
    P[:, :] = P_new
    if status:
        return status + clamped
    hist_t[hist_i] = t_s
    hist_x[hist_i, :] = x
    n = state[PS_REST_N] + 1.0
    state[PS_REST_N] = n
    a = max(1.0 / n, min(1.0, dt / limits[LIM_REST_TAU]))
    state[PS_REST_FX] += a * (accel_x_mps2 - state[PS_REST_FX])
    state[PS_REST_FZ] += a * (accel_z_mps2 - state[PS_REST_FZ])
    state[PS_REST_GYRO] += a * (gyro_y_radps - state[PS_REST_GYRO])
    return clamped


UPDATE_REJECTED, UPDATE_FUSED, UPDATE_IN_PYTHON, UPDATE_NONFINITE, UPDATE_OUTSIDE = 0, 1, 2, 3, 4


@kernel
def scalar_update(x: np.ndarray, xs: np.ndarray, P: np.ndarray, i: int, z: np.ndarray, R: np.ndarray,
                  gate: float, two: float, envelope: np.ndarray, hist_x: np.ndarray) -> tuple:
    """A measurement of the one state ``i`` (the baro's height: ``H`` one-hot), gated and fused, a
    kernel: ``y = z - x_s[i]`` (``xs``: the state at the sample time), ``S = P[i, i] + R``, the NIS
    ``y^2 / S`` against ``gate``; if it passes, ``update_selected``'s arithmetic (``K = P[:, i] /
    S``, ``x + K y``, the Joseph form with ``np.dot``), ``P``'s symmetrisation ``(P + P') / 2``,
    the guards of ``PlanarEkf._fuse`` (``predict_step``'s: the sums of ``P`` and ``x`` finite, ``x``
    inside ``envelope``) and, past them, the buffered states ``hist_x`` shifted by the correction
    (in place). Returns ``(x, P, y, S, nis, status)``: ``UPDATE_FUSED`` with the new ``x`` and
    ``P``; ``UPDATE_NONFINITE`` or ``UPDATE_OUTSIDE`` with them (the caller recovers, ``hist_x``
    untouched); ``UPDATE_REJECTED`` (``x`` and ``P`` as given); or ``UPDATE_IN_PYTHON`` for a
    passing ``S`` that is not finite (which scipy's inverse must answer: the caller fuses it in
    Python).

    ``two`` is the NIS's exponent, passed by the caller (numba compiles a default as a constant)
    so that ``y ** two`` stays libm's ``pow``, as Python's ``float ** 2`` is: a constant 2 is
    compiled to ``y * y``, which differs from ``pow`` in the last bit about once in a thousand."""
    y = z - xs[i:i + 1]
    S = P[i:i + 1, i:i + 1] + R
    s00 = S[0, 0]
    nis = float(y[0]) ** two / float(s00) if s00 > 0.0 else math.inf
    if not nis <= gate:                # False for NaN
        return x, P, y, S, nis, UPDATE_REJECTED
    if not math.isfinite(s00):
        return x, P, y, S, nis, UPDATE_IN_PYTHON
    K = P[:, i:i + 1] * (1.0 / S)
    x_new = x + np.dot(K, y)
    I_KH = np.eye(NX)
    I_KH[:, i:i + 1] -= K
    P_new = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)
    P_new = 0.5 * (P_new + P_new.T)
    return x_new, P_new, y, S, nis, _guard_and_shift(x, x_new, P_new, envelope, hist_x)


@kernel
def scalar_fuse(x: np.ndarray, xs: np.ndarray, P: np.ndarray, i: int, z: np.ndarray, R: np.ndarray,
                gate: float, two: float, envelope: np.ndarray, hist_x: np.ndarray) -> tuple:
    """``scalar_update`` with the new ``x`` and ``P`` written into ``x`` and ``P`` (in place) when it
    fused, or gave them to the caller's recovery (``UPDATE_FUSED``, ``UPDATE_NONFINITE``,
    ``UPDATE_OUTSIDE``). Returns ``(y, S, nis, status)``."""
    x_new, P_new, y, S, nis, status = scalar_update(x, xs, P, i, z, R, gate, two, envelope, hist_x)
    if status != UPDATE_REJECTED and status != UPDATE_IN_PYTHON:
        x[:] = x_new
        P[:, :] = P_new
    return y, S, nis, status


@kernel
def gain_update(x: np.ndarray, P: np.ndarray, idx: np.ndarray, y: np.ndarray, SI: np.ndarray,
                R: np.ndarray, envelope: np.ndarray, hist_x: np.ndarray) -> tuple:
    """``update_selected``'s arithmetic for a measurement of the states ``idx`` (the GPS), from the
    innovation ``y`` and ``SI = S^-1`` (scipy's inverse, which the caller takes: it picks its
    factorisation from ``S``'s structure), with the symmetrisation, the guards and the shift of
    ``scalar_update``: ``K = P[:, idx] SI``, ``x + K y``, the Joseph form with ``np.dot``. Returns
    ``(x, P, status)`` as ``scalar_update`` does."""
    m = idx.shape[0]
    PHT = np.empty((NX, m))
    for c in range(m):
        PHT[:, c] = P[:, idx[c]]
    K = np.dot(PHT, SI)
    x_new = x + np.dot(K, y)
    I_KH = np.eye(NX)
    for c in range(m):
        I_KH[:, idx[c]] -= K[:, c]
    P_new = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)
    P_new = 0.5 * (P_new + P_new.T)
    return x_new, P_new, _guard_and_shift(x, x_new, P_new, envelope, hist_x)


@kernel
def _guard_and_shift(x: np.ndarray, x_new: np.ndarray, P_new: np.ndarray, envelope: np.ndarray,
                     hist_x: np.ndarray) -> int:
    """An update's guards (``predict_step``'s: the sums of ``P`` and ``x`` finite, ``x`` inside
    ``envelope``), and past them the buffered states ``hist_x`` shifted by the correction
    ``x_new - x`` (in place). Returns ``UPDATE_FUSED``, ``UPDATE_NONFINITE`` or ``UPDATE_OUTSIDE``."""
    # x's sum as _sum8's (np.add.reduce's order at 8 values)
    sx = ((x_new[0] + x_new[1]) + (x_new[2] + x_new[3])) + ((x_new[4] + x_new[5]) + (x_new[6] + x_new[7]))
    if not math.isfinite(_sum_P(P_new) + sx):
        return UPDATE_NONFINITE
    for k in range(NX):
        e = envelope[k]
        if not -e <= x_new[k] <= e:        # False for NaN
            return UPDATE_OUTSIDE
    hist_x += x_new - x
    return UPDATE_FUSED


GATE_SOLVED, GATE_IN_PYTHON, GATE_TOO_OLD = 0, 1, 2


@kernel
def gps_innovation(x: np.ndarray, P: np.ndarray, hist_t: np.ndarray, hist_x: np.ndarray, t_s: float,
                   delayed: bool, idx: np.ndarray, z: np.ndarray, R: np.ndarray) -> tuple:
    """The GPS gate's arithmetic up to the NIS, a kernel: the state at the sample time (``delayed``:
    ``PlanarEkf._state_at``'s look-up in the history, else ``x``), ``y = z - x_s[idx]``, ``S = P[idx,
    idx] + R`` and, when every entry of ``S`` and ``y`` is finite, the NIS ``y . solve(S, y)`` (numba's
    ``solve``, numpy's bits). Nothing is changed. Returns ``(y, S, nis, status)``: ``GATE_SOLVED``;
    ``GATE_IN_PYTHON`` (a non-finite entry, which numba's ``solve`` refuses where numpy's answers:
    the caller solves); ``GATE_TOO_OLD`` (no buffered state at or before ``t_s``). A singular ``S``
    raises ``LinAlgError``, as numpy's ``solve`` does."""
    m = idx.shape[0]
    xs = x
    if delayed:
        n = hist_t.shape[0]
        # np.argmax(np.where(hist_t <= t_s, hist_t, -inf)): the first of the largest
        found = False
        j = 0
        best = -math.inf
        for c in range(n):
            v = hist_t[c]
            if v <= t_s:                   # False for NaN (an empty slot)
                found = True
            else:
                v = -math.inf
            if c == 0 or v > best:
                best = v
                j = c
        if not found:
            return np.empty(0), np.empty((0, 0)), math.inf, GATE_TOO_OLD
        k = (j + 1) % n                    # the next write after j: its successor in time
        tj = hist_t[j]
        tk = hist_t[k]
        if not (tk > tj):                  # j is the newest entry (cannot happen when t_s < t_now)
            xs = hist_x[j]
        else:
            w = (t_s - tj) / (tk - tj)
            xs = hist_x[j] + w * (hist_x[k] - hist_x[j])
    y = np.empty(m)
    S = np.empty((m, m))
    finite = True
    for a in range(m):
        y[a] = z[a] - xs[idx[a]]
        finite = finite and math.isfinite(y[a])
        for b in range(m):
            S[a, b] = P[idx[a], idx[b]] + R[a, b]
            finite = finite and math.isfinite(S[a, b])
    if not finite:
        return y, S, math.inf, GATE_IN_PYTHON
    return y, S, y @ np.linalg.solve(S, y), GATE_SOLVED


def transition(x: Sequence[float], imu: Tuple[float, float, float], dt_s: float,
               g_mps2: float = 9.81) -> np.ndarray:
    """Pure ``f(x, u, dt)``; ``imu = (gyro_y_radps, accel_x_mps2, accel_z_mps2)``."""
    xn = np.array(x, dtype=float)
    propagate_inplace(xn, np.eye(NX), imu[0], imu[1], imu[2], dt_s, g_mps2)
    return xn


def transition_jacobian(x: Sequence[float], imu: Tuple[float, float, float], dt_s: float,
                        g_mps2: float = 9.81) -> np.ndarray:
    """Pure ``F = df/dx`` at ``(x, u, dt)``."""
    F = np.eye(NX)
    propagate_inplace(np.array(x, dtype=float), F, imu[0], imu[1], imu[2], dt_s, g_mps2)
    return F


def process_noise(params: EkfParams, dt_s: float) -> np.ndarray:
    """Discrete ``Q`` for one IMU step of length ``dt_s``.

    Accelerometer white noise -> white-noise acceleration on each world axis (isotropic, so
    independent of the pitch): ``[dt^3/3, dt^2/2; dt^2/2, dt] * N_a^2``; gyro white noise ->
    pitch ``N_g^2 dt``; bias random walks -> ``N_b^2 dt``.
    """
    Q = np.zeros((NX, NX))
    qa = params.accel_noise_density_mps2_rthz ** 2
    for ip, iv in ((IX, IXD), (IZ, IZD)):
        Q[ip, ip] = qa * dt_s ** 3 / 3.0
        Q[ip, iv] = Q[iv, ip] = qa * dt_s ** 2 / 2.0
        Q[iv, iv] = qa * dt_s
    Q[ITH, ITH] = params.gyro_noise_density_radps_rthz ** 2 * dt_s
    Q[IBG, IBG] = params.gyro_bias_rw_radps2_rthz ** 2 * dt_s
    Q[IBAX, IBAX] = Q[IBAZ, IBAZ] = params.accel_bias_rw_mps3_rthz ** 2 * dt_s
    return Q


def level_pitch_from_accel(accel_x_mps2: float, accel_z_mps2: float) -> float:
    """Pitch from the gravity direction at rest: ``fx = g sin th, fz = -g cos th``."""
    return math.atan2(accel_x_mps2, -accel_z_mps2)


def innovation_line_fit(t_s: Sequence[float], y: Sequence[float], sigma: float,
                        t_end_s: float) -> Optional[Tuple[float, float, np.ndarray]]:
    """Least-squares line ``y(t) = a + b (t - t_end_s)`` through innovations of known 1-sigma.

    Returns ``(a, b, C)``: the line's value at ``t_end_s``, its slope and their 2x2 covariance
    ``sigma^2 (A'A)^-1``; None for fewer than two samples or no spread in time.  Innovations
    taken while no measurement corrected the state (IMU dead-reckoning only) grow as
    ``y(t) = e_z + e_v (t - t_end)``: the fit is the height error ``e_z`` and the vertical
    velocity error ``e_v`` of the estimate.
    """
    n = len(t_s)
    if n < 2:
        return None
    t = np.asarray(t_s, dtype=float) - t_end_s
    yy = np.asarray(y, dtype=float)
    tm = float(t.mean())
    d = t - tm
    sxx = float(d @ d)
    if not sxx > 0.0:
        return None
    b = float(d @ (yy - yy.mean())) / sxx
    a = float(yy.mean()) - b * tm
    s2 = sigma * sigma
    C = np.array([[s2 * (1.0 / n + tm * tm / sxx), -s2 * tm / sxx],
                  [-s2 * tm / sxx, s2 / sxx]])
    return a, b, C


def _chi2_ppf(p: float, dof: int) -> float:
    # Only at construction (scipy is kept out of the hot path).
    from scipy.stats import chi2

    return float(chi2.ppf(p, dof))


# --------------------------------------------------------------------------------------------
# Filter
# --------------------------------------------------------------------------------------------


class _ImuDrivenEKF(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction is the nonlinear IMU model (``u = (w, fx, fz, dt)``)."""

    def __init__(self, g_mps2: float) -> None:
        super().__init__(dim_x=NX, dim_z=4)
        self.x = np.zeros(NX)
        self.g_mps2 = g_mps2

    def predict_x(self, u=0) -> None:  # noqa: D401 - filterpy hook
        # Nonlinear x <- f(x, u, dt); also leaves F = df/dx for filterpy's P = F P F' + Q.
        w, fx, fz, dt = u
        propagate_inplace(self.x, self.F, w, fx, fz, dt, self.g_mps2)

    def predict(self, u=0) -> None:
        """filterpy's ``predict``, the same arithmetic, without its copies of the prior
        (``x_prior``, ``P_prior``: nothing here reads them; a tick's allocations)."""
        self.predict_x(u)
        self.P = np.dot(self.F, self.P).dot(self.F.T) + self.Q

    def update(self, z, HJacobian, Hx, R=None, args=(), hx_args=(), residual=np.subtract) -> None:
        """filterpy's ``update`` (Joseph form), the same arithmetic in the same order, for the way
        ``PlanarEkf._fuse`` calls it (an array ``z``, a matrix ``R``), without its deep copy of
        ``z`` and its copies of the posterior (``x_post``, ``P_post``: nothing here reads them)."""
        H = HJacobian(self.x, *args)
        PHT = np.dot(self.P, H.T)
        self.S = np.dot(H, PHT) + R
        self.SI = _inv(self.S)
        self.K = PHT.dot(self.SI)
        hx = Hx(self.x, *hx_args)
        self.y = residual(z, hx)
        self.x = self.x + np.dot(self.K, self.y)
        I_KH = self._I - np.dot(self.K, H)
        self.P = np.dot(I_KH, self.P).dot(I_KH.T) + np.dot(self.K, R).dot(self.K.T)
        self.z = z
        self._log_likelihood = self._likelihood = self._mahalanobis = None

    def update_selected(self, z: np.ndarray, idx: list, S: np.ndarray, R: np.ndarray, y: np.ndarray) -> None:
        """``update`` for a measurement of the states ``idx`` (``H``'s rows one-hot), with ``S = H P
        H' + R`` and the innovation ``y`` already computed, its products with ``H`` written out:
        ``P H'`` is P's columns ``idx``, ``K H`` is K placed in the columns ``idx``, the values the
        matrix products give (every other term of their sums is a product with zero). ``S`` is
        inverted as ``update`` inverts it (a 1 x 1 ``S`` as ``1 / S``, scipy's own answer for one),
        and the gain, the state step and the Joseph form are ``update``'s numpy products
        (tests/unit/test_ekf.py compares the two)."""
        P = self.P
        if len(idx) == 1:
            i = idx[0]
            PHT = P[:, i:i + 1]
            s00 = float(S[0, 0])
            self.SI = 1.0 / S if s00 > 0.0 and math.isfinite(s00) else _inv(S)
            self.K = PHT * self.SI
        else:
            PHT = P[:, idx]
            self.SI = _inv_as_scipy(S)
            self.K = PHT.dot(self.SI)
        self.S = S
        self.y = y
        self.x = self.x + np.dot(self.K, y)
        I_KH = self._I.copy()
        if len(idx) == 1:
            I_KH[:, i:i + 1] -= self.K      # the column idx as a slice: the same values, no fancy indexing
        else:
            I_KH[:, idx] -= self.K
        self.P = np.dot(I_KH, P).dot(I_KH.T) + np.dot(self.K, R).dot(self.K.T)
        self.z = z
        self._log_likelihood = self._likelihood = self._mahalanobis = None


_GPS_IDX = (IX, IZ, IXD, IZD)
_ACCEPTED = {"gps": "gps_accepted", "baro": "baro_accepted"}   # the counters' names, made once
_sum = np.add.reduce    # what ndarray.sum() calls (axis None: every entry), without its Python wrapper


def _sum8(v: list) -> float:
    """``np.add.reduce`` of 8 float64 values, in its order (numpy's pairwise sum: at 8 values, one
    level of pairs), on floats: the same value to the bit, overflow included (tests/unit/test_ekf.py),
    without a numpy call's 1 us of overhead."""
    return ((v[0] + v[1]) + (v[2] + v[3])) + ((v[4] + v[5]) + (v[6] + v[7]))


class PlanarEkf:
    """IMU-driven EKF for the planar quadrotor.

    Typical use (all times in seconds on the caller's clock)::

        ekf = PlanarEkf(EkfParams())           # or PlanarEkf(p, x0=..., t0_s=...)
        ekf.predict_imu(t, gyro_y, accel_x, accel_z)        # every IMU sample
        ekf.update_baro(t, alt_m)                           # when a baro sample arrives
        ekf.update_gps(t_sample, x_m, z_m, xd_mps, zd_mps)  # GPS, stamped with its sample time
        ekf.x, ekf.P, ekf.health(), ekf.last_innovation["gps"], ekf.counters
    """

    def __init__(
        self,
        params: EkfParams = EkfParams(),
        x0: Optional[Sequence[float]] = None,
        t0_s: Optional[float] = None,
        P0: Optional[np.ndarray] = None,
    ) -> None:
        self.params = params
        p = params
        self._kf = _ImuDrivenEKF(p.gravity_mps2)
        self.counters = EkfCounters()
        self.last_innovation: dict[str, Innovation] = {}
        self.innovations = 0   # how many have been gated (a log sees a new one without walking the dict)
        self.last_reset_reason: Optional[str] = None
        self.last_reset_t_s: Optional[float] = None
        self._initialised = False
        self._t: Optional[float] = None  # time of the current state
        self._gyro_corr = 0.0  # last bias-corrected gyro (pitch rate)
        # Chi-square gates per measurement dimension.
        self._gate = {d: _chi2_ppf(p.gate_probability, d) for d in (1, 2, 3, 4)}
        self._gate_baro = self._gate[1]
        # Measurement models (linear).
        eye = np.eye(NX)
        self._H_gps = eye[list(_GPS_IDX)].copy()
        self._R_gps = np.diag([p.gps_pos_sigma_m ** 2] * 2 + [p.gps_vel_sigma_mps ** 2] * 2)
        self._H_baro = eye[[IZ]].copy()
        self._measured = {"gps": np.array(_GPS_IDX, dtype=np.intp), "baro": [IZ]}   # the states H selects
        self._block = {"gps": np.ix_(_GPS_IDX, _GPS_IDX)}                           # and H P H' of them
        self._R_baro = np.array([[p.baro_sigma_m ** 2]])
        self._reject_streak = {"gps": 0, "baro": 0}
        # Rejected baro innovations (t, y) since the state was last corrected (for the velocity reset).
        self._baro_run: list[Tuple[float, float]] = []
        self._envelope = np.array(p.envelope, dtype=float)
        self._envelope_list = self._envelope.tolist()
        _warm_up()                      # the predict's kernel, before the first IMU sample
        self._last_meas_t = {"gps": -math.inf, "baro": -math.inf}
        # Process noise cache (Q depends only on dt).
        self._kf.Q = process_noise(p, p.nominal_imu_dt_s)
        # predict_frame's limits and its state (PS_*: the dt Q is made for, the levelling averages)
        self._limits = np.array([p.gyro_range_radps, p.accel_range_mps2, p.max_imu_dt_s, p.gravity_mps2,
                                 p.rest_average_tau_s])
        self._pstate = np.array([p.nominal_imu_dt_s, 0.0, 0.0, 0.0, 0.0])
        # Ring buffer of (t, x) for delayed measurements.
        n = max(2, int(math.ceil(p.history_length_s / p.nominal_imu_dt_s)) + 1)
        self._hist_t = np.full(n, np.nan)
        self._hist_x = np.zeros((n, NX))
        self._hist_i = 0
        self._hist_n = n
        # Pre-initialisation IMU averages (levelling and gyro bias at rest).
        self._avg_n = 0
        self._avg_acc = [0.0, 0.0]
        self._avg_gyro = 0.0
        self._avg_t: Optional[float] = None
        self._last_baro: Optional[Tuple[float, float]] = None  # (t, alt) before init
        # IMU averages after initialisation (time constant rest_average_tau_s), for levelling on
        # the ground (``level_at_rest``): specific force (body x, z) and gyro, in ``_pstate``.
        if x0 is not None:
            self.initialise(0.0 if t0_s is None else t0_s, x0, P0)
            if t0_s is None:
                self._t = None  # take the time base from the first IMU sample

    # ---------------------------------------------------------------- read-only views
    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def t_s(self) -> Optional[float]:
        """Time of the current state estimate."""
        return self._t

    @property
    def x(self) -> np.ndarray:
        """Copy of the state ``[x, z, th, xd, zd, b_g, b_ax, b_az]``."""
        return self._kf.x.copy()

    def x_list(self) -> list:
        """The state as a list of floats (``x.tolist()`` without the copy of the array)."""
        return self._kf.x.tolist()

    def P_diag_list(self) -> list:
        """``P``'s diagonal as a list of floats (``P_diag.tolist()`` without the copy)."""
        return self._kf.P.diagonal().tolist()

    @property
    def P(self) -> np.ndarray:
        """Copy of the state covariance."""
        return self._kf.P.copy()

    @property
    def P_diag(self) -> np.ndarray:
        return self._kf.P.diagonal().copy()

    @property
    def pitch_rate_radps(self) -> float:
        """Last bias-corrected gyro sample (pitch rate estimate)."""
        return self._gyro_corr

    # ---------------------------------------------------------------- initialisation
    def initial_covariance(self, levelled: bool = False, gyro_from_rest: bool = False) -> np.ndarray:
        """Default initial ``P``; when levelled, pitch and ``b_ax`` are correlated (th0 absorbs b_ax/g)."""
        p = self.params
        sb = p.accel_bias_init_sigma_mps2
        s_th = sb / p.gravity_mps2 if levelled else p.init_pitch_sigma_rad
        s_bg = p.init_rest_gyro_bias_sigma_radps if gyro_from_rest else p.gyro_bias_init_sigma_radps
        P = np.diag([
            p.gps_pos_sigma_m ** 2,
            p.gps_pos_sigma_m ** 2,
            s_th ** 2 + 1e-6,
            p.gps_vel_sigma_mps ** 2,
            p.gps_vel_sigma_mps ** 2,
            s_bg ** 2,
            sb ** 2,
            sb ** 2,
        ])
        if levelled:
            # At rest th0 = th + b_ax/g: errors e_th = b_ax/g, e_bax = -b_ax (rho ~ -1).
            P[ITH, IBAX] = P[IBAX, ITH] = -0.99 * s_th * sb
        return P

    def initialise(self, t_s: float, x0: Sequence[float], P0: Optional[np.ndarray] = None) -> None:
        """Start (or restart) from a given state at time ``t_s``."""
        x0 = np.asarray(x0, dtype=float).reshape(NX)
        if not np.all(np.isfinite(x0)) or not math.isfinite(t_s):
            raise ValueError("initial state and time must be finite")
        P0 = self.initial_covariance() if P0 is None else np.array(P0, dtype=float).reshape(NX, NX)
        self._kf.x = x0.copy()
        self._kf.P = P0.copy()
        self._t = float(t_s)
        self._initialised = True
        self._hist_reset()

    def _init_from_gps(self, t_sample: float, zg: np.ndarray) -> None:
        # First GPS: position/velocity from GPS (altitude from a recent baro if available),
        # pitch levelled from the averaged accelerometer, gyro bias from the average at rest.
        p = self.params
        t_now = t_sample if self._avg_t is None else max(t_sample, self._avg_t)
        lag = t_now - t_sample
        x0 = np.zeros(NX)
        x0[IX] = zg[0] + zg[2] * lag
        x0[IZ] = zg[1] + zg[3] * lag
        x0[IXD], x0[IZD] = zg[2], zg[3]
        levelled = gyro_rest = False
        if self._avg_n > 0:
            fx, fz = self._avg_acc
            at_rest = (abs(math.hypot(fx, fz) - p.gravity_mps2) < p.init_rest_accel_tol_mps2
                       and abs(self._avg_gyro) < p.init_rest_gyro_tol_radps)
            if p.init_level_from_accel and at_rest:
                x0[ITH] = level_pitch_from_accel(fx, fz)
                levelled = True
            if p.init_gyro_bias_from_rest and at_rest:
                x0[IBG] = self._avg_gyro
                gyro_rest = True
        P0 = self.initial_covariance(levelled, gyro_rest)
        if self._last_baro is not None and t_now - self._last_baro[0] < p.sensor_timeout_s:
            x0[IZ] = self._last_baro[1] + zg[3] * (t_now - self._last_baro[0])
            P0[IZ, IZ] = p.baro_sigma_m ** 2
        self.initialise(t_now, x0, P0)

    # ---------------------------------------------------------------- history buffer
    def _hist_reset(self) -> None:
        self._baro_run.clear()
        self._hist_t.fill(np.nan)
        self._hist_i = 0
        self._hist_push()

    def _hist_push(self) -> None:
        i = self._hist_i
        self._hist_t[i] = self._t
        self._hist_x[i] = self._kf.x
        self._hist_i = (i + 1) % self._hist_t.shape[0]

    def _state_at(self, t_s: float) -> Optional[np.ndarray]:
        """Buffered state at ``t_s`` (interpolated); current state if ``t_s`` is not in the past."""
        if not self.params.delay_compensation or t_s >= self._t:
            return self._kf.x
        ht = self._hist_t
        older = ht <= t_s  # NaN (empty) slots compare False
        if not older.any():
            return None
        j = int(np.argmax(np.where(older, ht, -np.inf)))
        k = (j + 1) % ht.shape[0]  # the next write after j: its successor in time
        tj, tk = ht[j], ht[k]
        if not (tk > tj):  # j is the newest entry (cannot happen when t_s < t_now)
            return self._hist_x[j]
        w = (t_s - tj) / (tk - tj)
        return self._hist_x[j] + w * (self._hist_x[k] - self._hist_x[j])

    # ---------------------------------------------------------------- prediction
    def predict_imu(self, t_s: float, gyro_y_radps: float, accel_x_mps2: float,
                    accel_z_mps2: float) -> bool:
        """Propagate from the previous IMU time to ``t_s`` with the sample taken at ``t_s``.

        Returns True if the state was propagated (False: skipped input, first sample, or not
        initialised yet -- before initialisation the samples feed the levelling averages).
        """
        # Reject non-finite input (state untouched, time not advanced): a finite sum says all are (one
        # call), else each is asked (the sum of finite values can overflow)
        if not math.isfinite(t_s + gyro_y_radps + accel_x_mps2 + accel_z_mps2) and not (
                math.isfinite(t_s) and math.isfinite(gyro_y_radps) and math.isfinite(accel_x_mps2)
                and math.isfinite(accel_z_mps2)):
            self.counters.imu_nonfinite += 1
            return False
        if self._initialised and self._t is not None:
            # the filter's step in one kernel call (predict_frame): the full scale, dt, filterpy's
            # predict (``_ImuDrivenEKF.predict``: the model's step, then P = F P F' + Q), its guards
            # (P.sum() is NaN/inf if any entry is; x checked the same way), the history's push and
            # the averages for levelling on the ground
            kf = self._kf
            i = self._hist_i
            status = predict_frame(kf.x, kf.F, kf.P, kf.Q, self._t, t_s, gyro_y_radps, accel_x_mps2, accel_z_mps2,
                                   self._limits, self._envelope, self._hist_t, self._hist_x, i, self._pstate)
            if status == PREDICT_NEW_Q:     # Q cached per dt (jitter below 0.1 % does not make a new one)
                dt = min(t_s - self._t, self.params.max_imu_dt_s)
                self._pstate[PS_Q_DT] = dt
                kf.Q = process_noise(self.params, dt)
                status = predict_frame(kf.x, kf.F, kf.P, kf.Q, self._t, t_s, gyro_y_radps, accel_x_mps2,
                                       accel_z_mps2, self._limits, self._envelope, self._hist_t, self._hist_x, i,
                                       self._pstate)
            if status == PREDICT_OUT_OF_RANGE:
                self.counters.imu_out_of_range += 1
                return False
            if status == PREDICT_BAD_DT:
                self.counters.imu_bad_dt += 1
                return False
            self._t = t_s
            if status >= PREDICT_CLAMPED:   # dt past max_imu_dt_s: integrated as that (and counted)
                self.counters.imu_bad_dt += 1
                status -= PREDICT_CLAMPED
            if status:
                if status == PREDICT_NONFINITE:
                    self._recover("non-finite state after predict")
                else:
                    self._recover("state outside its envelope after predict", envelope=True)
                return False
            self._gyro_corr = gyro_y_radps - kf.x.item(IBG)
            self._hist_i = (i + 1) % self._hist_n
            self.counters.imu_steps += 1
            return True
        p = self.params
        if (abs(gyro_y_radps) > p.gyro_range_radps or abs(accel_x_mps2) > p.accel_range_mps2
                or abs(accel_z_mps2) > p.accel_range_mps2):
            self.counters.imu_out_of_range += 1
            return False
        if not self._initialised:
            self._accumulate_rest(t_s, gyro_y_radps, accel_x_mps2, accel_z_mps2)
            return False
        # first sample after a time-less initialisation
        self._t = t_s
        self._hist_reset()
        return False

    def _accumulate_rest(self, t_s: float, w: float, fx: float, fz: float) -> None:
        # Running averages for levelling (EMA with a cumulative-mean start).
        self._avg_n += 1
        dt = self.params.nominal_imu_dt_s if self._avg_t is None else max(t_s - self._avg_t, 0.0)
        a = max(1.0 / self._avg_n, min(1.0, dt / self.params.init_average_tau_s))
        self._avg_acc[0] += a * (fx - self._avg_acc[0])
        self._avg_acc[1] += a * (fz - self._avg_acc[1])
        self._avg_gyro += a * (w - self._avg_gyro)
        self._avg_t = t_s if self._avg_t is None else max(self._avg_t, t_s)

    # ---------------------------------------------------------------- updates
    def update_gps(self, t_sample_s: float, x_m: float, z_m: float, xd_mps: float,
                   zd_mps: float, airborne: bool = True) -> bool:
        """Fuse one GPS fix stamped with its *sample* time. Returns True if fused.

        ``airborne``: the caller's word whether the vehicle flies (False: it stands on the
        ground). It decides what a GPS reset whose horizontal part failed does to the pitch: in
        the air it re-opens the pitch and ``b_ax`` covariance (``_reopen_attitude``); on the
        ground the pitch is set from the gravity direction at rest (``level_at_rest``)."""
        zg = np.array([x_m, z_m, xd_mps, zd_mps], dtype=float)
        v0, v1, v2, v3 = zg.tolist()
        if not math.isfinite(t_sample_s + v0 + v1 + v2 + v3) and not (
                math.isfinite(t_sample_s) and math.isfinite(v0) and math.isfinite(v1) and math.isfinite(v2)
                and math.isfinite(v3)):
            self.counters.gps_nonfinite += 1
            return False
        p = self.params
        if (abs(x_m) > p.gps_range_m or abs(z_m) > p.gps_range_m or abs(xd_mps) > p.gps_speed_range_mps
                or abs(zd_mps) > p.gps_speed_range_mps):
            self.counters.gps_out_of_range += 1
            return False
        if not self._initialised:
            self._init_from_gps(t_sample_s, zg)
            self._last_meas_t["gps"] = t_sample_s
            return True
        return self._fuse("gps", t_sample_s, zg, self._H_gps, self._R_gps, airborne)

    def update_baro(self, t_s: float, alt_m: float) -> bool:
        """Fuse one barometric altitude (m, up) sampled at ``t_s``. Returns True if fused."""
        if not (math.isfinite(t_s) and math.isfinite(alt_m)):
            self.counters.baro_nonfinite += 1
            return False
        if abs(alt_m) > self.params.baro_range_m:
            self.counters.baro_out_of_range += 1
            return False
        if not self._initialised:
            self._last_baro = (t_s, float(alt_m))
            return False
        z = np.array([alt_m], dtype=float)
        t = self._t
        if t is None or t_s < t:            # no time yet, or a delayed sample
            return self._fuse("baro", t_s, z, self._H_baro, self._R_baro)
        # _fuse's way for a sample at the current time, without its look-ups: the gate and the
        # update in one kernel call (scalar_fuse), then what follows the gate (_gated)
        kf = self._kf
        R, gate = self._R_baro, self._gate_baro
        y, S, nis, status = scalar_fuse(kf.x, kf.x, kf.P, IZ, z, R, gate, 2.0, self._envelope, self._hist_x)
        return self._gated("baro", t_s, z, self._H_baro, R, True, y, S, float(nis), gate, status != UPDATE_REJECTED,
                           status)

    def _fuse(self, sensor: str, t_s: float, z: np.ndarray, H: np.ndarray, R: np.ndarray,
              airborne: bool = True) -> bool:
        c = self.counters
        if self._t is None:  # initialised without a time and no IMU yet: adopt this time
            self._t = t_s
            self._hist_reset()
        # Predicted measurement from the state at the sample time (the current one unless delayed).
        kf = self._kf
        # H x and H P H' + R: H's rows are one-hot, the products select (the values they give)
        idx = self._measured[sensor]
        gate = self._gate[z.shape[0]]
        if len(idx) == 1:
            xs = kf.x if t_s >= self._t else self._state_at(t_s)
            if xs is None:
                setattr(c, sensor + "_too_old", getattr(c, sensor + "_too_old") + 1)
                return False
            # the gate and the update in one kernel call (scalar_fuse: scalar_update, x and P in place)
            y, S, nis, status = scalar_fuse(kf.x, xs, kf.P, idx[0], z, R, gate, 2.0, self._envelope,
                                            self._hist_x)
            nis = float(nis)
            accepted = status != UPDATE_REJECTED
        else:
            # the state at the sample time, y, S and the NIS in one kernel call (gps_innovation)
            try:
                y, S, nis, gated = gps_innovation(kf.x, kf.P, self._hist_t, self._hist_x, t_s,
                                                  t_s < self._t and self.params.delay_compensation, idx, z, R)
            except np.linalg.LinAlgError:   # a singular S: numpy's solve raises too
                gated = GATE_IN_PYTHON
            if gated == GATE_TOO_OLD:
                setattr(c, sensor + "_too_old", getattr(c, sensor + "_too_old") + 1)
                return False
            if gated == GATE_IN_PYTHON:
                y, S, nis = self._gate_in_python(sensor, t_s, z, R)
            else:
                nis = float(nis)
            accepted = nis <= gate  # False for NaN
            status = gated                  # the GPS's: whether the gate saw every entry of S finite
        return self._gated(sensor, t_s, z, H, R, airborne, y, S, nis, gate, accepted, status)

    def _gated(self, sensor: str, t_s: float, z: np.ndarray, H: np.ndarray, R: np.ndarray, airborne: bool,
               y: np.ndarray, S: np.ndarray, nis: float, gate: float, accepted: bool, status: int) -> bool:
        """``_fuse`` past the gate: the innovation's record, a rejection's count and resets, or the
        update (the GPS's, or one left to Python) and its guards. ``status``: the baro's kernel's
        answer (``UPDATE_*``), or the GPS gate's (``GATE_SOLVED``: ``S`` is finite)."""
        c = self.counters
        kf = self._kf
        self.last_innovation[sensor] = Innovation(sensor, t_s, y, S, nis, gate, accepted)
        self.innovations += 1
        if not accepted:
            setattr(c, sensor + "_rejected", getattr(c, sensor + "_rejected") + 1)
            self._reject_streak[sensor] += 1
            if sensor == "baro":
                self._baro_run.append((t_s, float(y[0])))
            limit = (self.params.gps_max_consecutive_rejects if sensor == "gps"
                     else self.params.baro_max_consecutive_rejects)
            # GPS back after an outage (fused before, then nothing for sensor_timeout_s before this
            # run of rejections): the dead-reckoned state is what is wrong, reset at once (PX4's EKF2
            # resets to GPS when it resumes): the autopilot re-anchors its hold where the first fix
            # back puts the vehicle, which must already be the corrected estimate.
            back = (sensor == "gps" and self._reject_streak[sensor] == 1
                    and math.isfinite(self._last_meas_t[sensor])
                    and t_s - self._last_meas_t[sensor] > self.params.sensor_timeout_s)
            if back or self._reject_streak[sensor] >= limit:
                self._reset_to_measurement(sensor, H, R, y, airborne)
                self._last_meas_t[sensor] = t_s
            return False
        self._reject_streak[sensor] = 0
        # filterpy EKF update (Joseph form) with the delay-compensated innovation y = z - H x(t_s).
        idx = self._measured[sensor]
        if sensor == "gps":                 # scipy's inverse, then the rest in one kernel call
            try:
                SI = _inv_as_scipy(S, status == GATE_SOLVED)
            except (ValueError, np.linalg.LinAlgError):
                # an S the gate passed that scipy will not invert (an infinite variance in P gives a
                # finite NIS): the covariance is not a number to fuse with
                self._recover("non-finite GPS innovation covariance")
                return False
            x_new, P_new, status = gain_update(kf.x, kf.P, idx, y, SI, R, self._envelope, self._hist_x)
            kf.x, kf.P, kf.S, kf.y, kf.z = x_new, P_new, S, y, z
        elif status == UPDATE_IN_PYTHON:
            x_before = kf.x                 # update_selected makes a new x
            kf.update_selected(z, idx, S, R, y)
            kf.P = 0.5 * (kf.P + kf.P.T)
            xs = kf.x.tolist()
            if not math.isfinite(float(_sum(kf.P, None)) + _sum8(xs)):
                status = UPDATE_NONFINITE
            elif not self._inside_values(xs):
                status = UPDATE_OUTSIDE
            else:
                # Shift the buffered trajectory by the same correction.
                self._hist_x += kf.x - x_before
        else:                               # the kernel's update, guards and shift (scalar_fuse)
            kf.S, kf.y, kf.z = S, y, z
        if status == UPDATE_NONFINITE:
            self._recover(f"non-finite state after {sensor} update")
            return False
        if status == UPDATE_OUTSIDE:
            self._recover(f"state outside its envelope after {sensor} update", envelope=True)
            return False
        self._baro_run.clear()   # the state was corrected: earlier innovations no longer apply
        self._last_meas_t[sensor] = t_s
        name = _ACCEPTED[sensor]
        setattr(c, name, getattr(c, name) + 1)
        return True

    def _gate_in_python(self, sensor: str, t_s: float, z: np.ndarray, R: np.ndarray) -> tuple:
        """``gps_innovation``'s ``(y, S, nis)`` with numpy's ``solve`` (a singular ``S``: NIS inf), for
        the entries it leaves to Python (not finite) and a singular ``S``."""
        kf = self._kf
        xs = kf.x if t_s >= self._t else self._state_at(t_s)
        y = z - xs[self._measured[sensor]]
        S = kf.P[self._block[sensor]] + R
        # Chi-square gate on the NIS.
        try:
            nis = float(y @ np.linalg.solve(S, y))
        except np.linalg.LinAlgError:
            nis = math.inf
        return y, S, nis

    def _reset_to_measurement(self, sensor: str, H: np.ndarray, R: np.ndarray, y: np.ndarray,
                              airborne: bool = True) -> None:
        # Too many rejections in a row: adopt the measured components (shifted to now by the
        # filter's motion since the sample time) and decorrelate them.
        run, self._baro_run = self._baro_run, []
        if sensor == "baro" and self._t - self._last_meas_t["gps"] > self.params.sensor_timeout_s:
            if self._reset_height_and_velocity(run):
                return
        kf = self._kf
        dx = H.T @ y
        x = kf.x + dx
        idx = np.flatnonzero(H.any(axis=0))
        P = kf.P.copy()
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        if sensor == "gps":
            # the horizontal part of the innovation (x, xd) alone past its gate: the pitch drove it
            Sh = (H @ kf.P @ H.T + R)[np.ix_((0, 2), (0, 2))]
            yh = y[[0, 2]]
            try:
                horizontal = float(yh @ np.linalg.solve(Sh, yh)) > self._gate[2]
            except np.linalg.LinAlgError:
                horizontal = True
        P[idx, idx] = np.diag(R)
        if sensor == "gps" and horizontal and airborne:
            self._reopen_attitude(P)
        kf.x, kf.P = x, P
        self._hist_x += dx
        self._reject_streak[sensor] = 0
        setattr(self.counters, sensor + "_resets", getattr(self.counters, sensor + "_resets") + 1)
        if sensor == "gps" and horizontal and not airborne:
            self.level_at_rest()

    def _reopen_attitude(self, P: np.ndarray) -> None:
        """A GPS reset also re-opens the pitch and accelerometer-bias covariance (in place).

        A run of rejected fixes means the velocity drifted away from GPS faster than ``P``
        allowed; in a GPS-aided flight what drives the horizontal velocity is the pitch (and
        ``b_ax``): a pitch error ``e`` is an acceleration error ``g e``. Resetting position and
        velocity alone, decorrelated from the rest, kept the filter's confidence in the wrong
        pitch: the velocity drifted off again, the next fixes were rejected and reset again
        (a soak showed 1,507 of 21,239 fixes rejected, 250 resets, and "no recent GPS" on
        the ground), while the only measurement that observes the pitch was locked out. After
        the reset the pitch and the accelerometer biases get back at least their initial
        1-sigma (``init_pitch_sigma_rad``, ``accel_bias_init_sigma_mps2``), decorrelated, so
        the next fixes, accepted against the reset position and velocity, correct them.
        """
        p = self.params
        for i, var in ((ITH, p.init_pitch_sigma_rad ** 2), (IBAX, p.accel_bias_init_sigma_mps2 ** 2)):
            if P[i, i] < var:
                P[i, :] = 0.0
                P[:, i] = 0.0
                P[i, i] = var

    def level_at_rest(self) -> bool:
        """The caller's word that the vehicle stands on the ground: set the pitch from the
        gravity direction (the averaged accelerometer, bias-corrected), if the averages say the
        vehicle is at rest. Returns True if it did (``counters.ground_levels``).

        On its skids the vehicle's pitch is the ground's, and a touch-down levels it within one
        IMU sample (the simulator's skids do: no rotation the gyro sees), so the filter keeps the
        pitch it landed with: a soak's estimate stood on the ground 0.070 rad nose-up, with a
        1-sigma of 0.004 rad. At rest a pitch error ``e`` is an acceleration error ``g e``
        (less what ``b_ax`` absorbed: 0.4 m/s^2 there): the velocity ran off, the fixes were
        rejected and reset, and a reset in flight's answer, re-opening the pitch
        (``_reopen_attitude``), then refused the arming ("estimator not converged", pitch 1-sigma 0.2 rad: at rest only ``g th + b_ax``
        is observed, so the pitch converges only slowly). At rest the specific force is
        gravity's: ``th = atan2(fx - b_ax, -(fz - b_az))``, the way the initialisation levels
        (``level_pitch_from_accel``), keeping the bias estimates. The pitch error is then the
        ``b_ax`` error over ``g`` (with the average's noise): its covariance is that of
        ``-b_ax / g``, so ``g th + b_ax`` is as certain as the averaged accelerometer and the
        velocity stops running off. Not at rest (| |f| - g | or the gyro past the
        initialisation's tolerances): nothing is changed.
        """
        p = self.params
        _, rest_n, fx, fz, rest_gyro = self._pstate.tolist()
        if not self._initialised or rest_n == 0.0:
            return False
        if not (abs(math.hypot(fx, fz) - p.gravity_mps2) < p.init_rest_accel_tol_mps2
                and abs(rest_gyro) < p.init_rest_gyro_tol_radps):
            return False
        kf = self._kf
        x = kf.x.copy()
        th = level_pitch_from_accel(fx - float(x[IBAX]), fz - float(x[IBAZ]))
        dth = th - float(x[ITH])
        x[ITH] = th
        g = p.gravity_mps2
        P = kf.P.copy()
        row = -P[IBAX, :] / g               # e_th = -e_bax / g (+ the average's noise)
        P[ITH, :] = row
        P[:, ITH] = row
        noise = p.accel_noise_density_mps2_rthz ** 2 / (2.0 * p.rest_average_tau_s) / (g * g)
        P[ITH, ITH] = P[IBAX, IBAX] / (g * g) + noise + 1e-6
        kf.x, kf.P = x, P
        self._hist_x[:, ITH] += dth
        self.counters.ground_levels += 1
        return True

    def _reset_height_and_velocity(self, run: Sequence[Tuple[float, float]]) -> bool:
        """Baro reset with no GPS fused for ``sensor_timeout_s``: height AND vertical velocity.

        Without GPS nothing but the baro observes the vertical velocity, and the velocity that
        drove the height away from the baro is as wrong as the height. A height-only reset keeps
        it: the height runs away again and the gate locks the baro out once more (a touch-down
        with GPS lost kept the 0.7 m/s descent in the estimate for good, a reset every 0.5 s,
        and the vehicle climbed away). The rejected samples of the run were taken on
        dead-reckoning alone, so their innovations lie on a line whose value now is the height
        error and whose slope is the vertical velocity error (:func:`innovation_line_fit`);
        both states are reset by it, decorrelated from the rest, with the fit's covariance and
        a velocity 1-sigma of at least ``baro_reset_vel_sigma_mps``: the fit assumes the error
        was constant over the run, and what caused the run (an impact the IMU did not see) can
        happen again at any sample (the bounce and second touch-down after it); with the fit's
        own 0.14 m/s a second touch-down went unseen for over a second (one landing in six
        tipped over). (PX4's EKF2 resets the vertical
        velocity to 0 with a variance of 10 m^2/s^2 in this case; the fit keeps a descent's or
        climb's velocity through a baro glitch.) Returns False (the caller resets the height
        only) if the run cannot be fitted (fewer than two samples).
        """
        if not run:
            return False
        fit = innovation_line_fit([t for t, _ in run], [y for _, y in run], self.params.baro_sigma_m, self._t)
        if fit is None:
            return False
        a, b, C = fit
        floor = self.params.baro_reset_vel_sigma_mps ** 2
        if C[1, 1] < floor:
            C = C.copy()
            C[1, 1] = floor
        kf = self._kf
        x = kf.x.copy()
        x[IZ] += a
        x[IZD] += b
        idx = [IZ, IZD]
        P = kf.P.copy()
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        P[np.ix_(idx, idx)] = C
        kf.x, kf.P = x, P
        # The buffered trajectory by the same line (its heights at their own times).
        ht = self._hist_t
        dt = np.where(np.isfinite(ht), ht - self._t, 0.0)
        self._hist_x[:, IZ] += a + b * dt
        self._hist_x[:, IZD] += b
        self._reject_streak["baro"] = 0
        self.counters.baro_resets += 1
        self.counters.baro_vel_resets += 1
        return True

    def _inside(self, x: np.ndarray) -> bool:
        """The state is finite and inside its envelope (a loop over floats: a third of the numpy
        expression's cost at this size, the same answer)."""
        return self._inside_values(x.tolist())

    def _inside_values(self, xs: list) -> bool:
        """``_inside`` of the state's values as a list."""
        for v, e in zip(xs, self._envelope_list):
            if not -e <= v <= e:           # False for NaN
                return False
        return True

    def _recover(self, reason: str, envelope: bool = False) -> None:
        # Reset to the newest buffered state inside the envelope (else level at rest at the origin).
        n = self._hist_t.shape[0]
        x_safe = np.zeros(NX)
        for k in range(1, n + 1):
            j = (self._hist_i - k) % n
            if math.isfinite(self._hist_t[j]) and self._inside(self._hist_x[j]):
                x_safe = self._hist_x[j].copy()
                break
        self._kf.x = x_safe
        self._kf.P = self.initial_covariance()
        self._kf.F = np.eye(NX)
        if envelope:
            self.counters.envelope_resets += 1
        else:
            self.counters.nonfinite_resets += 1
        self.last_reset_reason = reason
        self.last_reset_t_s = self._t
        self._hist_reset()

    # ---------------------------------------------------------------- health
    def converged(self) -> bool:
        """Pre-arm check: initialised and position/velocity/pitch 1-sigma below thresholds."""
        if not self._initialised:
            return False
        p = self.params
        d = self._kf.P.diagonal()
        return bool(
            max(d[IX], d[IZ]) < p.converged_pos_sigma_m ** 2
            and max(d[IXD], d[IZD]) < p.converged_vel_sigma_mps ** 2
            and d[ITH] < p.converged_pitch_sigma_rad ** 2
        )

    def health(self) -> EkfHealth:
        d = self._kf.P.diagonal()
        t = self._t if self._t is not None else -math.inf
        to = self.params.sensor_timeout_s
        return EkfHealth(
            initialised=self._initialised,
            converged=self.converged(),
            pos_sigma_m=math.sqrt(max(d[IX], d[IZ])),
            vel_sigma_mps=math.sqrt(max(d[IXD], d[IZD])),
            pitch_sigma_rad=math.sqrt(d[ITH]),
            gps_fresh=t - self._last_meas_t["gps"] <= to,
            baro_fresh=t - self._last_meas_t["baro"] <= to,
            nonfinite_resets=self.counters.nonfinite_resets,
            last_reset_reason=self.last_reset_reason,
        )
