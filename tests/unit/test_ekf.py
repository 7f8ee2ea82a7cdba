"""Tests of the planar EKF (autopilot.estimation.ekf) on a seeded simulated sensor stream.

The truth is an analytic, smooth trajectory (rest on the ground, climb, 10 m/s cruise with
altitude changes, braking, reversing, short pitch manoeuvres).  Pitch follows the thrust
direction of a quadrotor (body x specific force = 0), the IMU specific force is computed with
the project frame formulas and corrupted with white noise, turn-on biases and bias random
walks; GPS (10 Hz, 0.1 s latency, stamped with its sample time) and baro (50 Hz) add white
noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Optional

import numpy as np
import pytest

from autopilot.estimation.ekf import (
    IBAX,
    IBAZ,
    IBG,
    ITH,
    IX,
    IXD,
    IZ,
    IZD,
    NX,
    EkfParams,
    PlanarEkf,
    level_pitch_from_accel,
    transition,
    transition_jacobian,
)

G = 9.81
IMU_HZ = 250
DT = 1.0 / IMU_HZ
GPS_EVERY = 25  # frames (10 Hz)
BARO_EVERY = 5  # frames (50 Hz)

# Simulator sensor defaults.
ACC_ND, ACC_RW = 4e-3, 6e-3
GYR_ND, GYR_RW = 3.4e-4, 3.9e-5
GPS_POS_STD, GPS_VEL_STD, BARO_STD = 0.3, 0.1, 0.1

# True turn-on biases (about 1 sigma of the simulator defaults).
B_G0, B_AX0, B_AZ0 = 8.7e-3, 0.15, -0.2


# ------------------------------------------------------------------------------------------
# Truth: sums of smooth velocity ramps (min-jerk smoothstep), with analytic derivatives.
# ------------------------------------------------------------------------------------------

def _ramp(t, t0, T, dv):
    """Velocity ramp of size dv over [t0, t0+T]: returns (pos, vel, acc, jerk)."""
    tau = np.clip((t - t0) / T, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
    inside = (t > t0) & (t < t0 + T)
    integ = np.where(t >= t0 + T, T * ((t - t0) / T - 0.5), T * (2.5 * tau**4 - 3 * tau**5 + tau**6))
    return dv * integ, dv * s, dv * ds * inside, dv * dds * inside


# (t0, T, dv) velocity ramps.
X_RAMPS = [(10.0, 4.0, 10.0), (30.0, 4.0, -10.0), (38.0, 3.0, -5.0), (44.0, 3.0, 5.0),
           (52.0, 1.5, 3.0), (54.0, 1.5, -6.0), (56.0, 1.5, 3.0)]
Z_RAMPS = [(5.0, 2.0, 2.5), (8.0, 2.0, -2.5), (20.0, 2.0, 2.0), (24.0, 2.0, -2.0),
           (46.0, 2.0, -1.5), (50.0, 2.0, 1.5)]
DURATION_S = 62.0
CRUISE = (17.0, 29.0)  # constant 10 m/s segment


def _axis(t, ramps):
    out = [np.zeros_like(t) for _ in range(4)]
    for r in ramps:
        for o, v in zip(out, _ramp(t, *r)):
            o += v
    return out


@dataclass
class Stream:
    t: np.ndarray
    truth: np.ndarray  # (N, 8) true state incl. biases
    gyro: np.ndarray
    acc_x: np.ndarray
    acc_z: np.ndarray
    gps: list  # (arrival_frame, sample_time, x, z, xd, zd)
    baro: list  # (frame, time, alt)


@lru_cache(maxsize=None)
def make_stream(seed: int = 1, latency_s: float = 0.1, outage: Optional[tuple] = None,
                outlier_t: Optional[float] = None) -> Stream:
    rng = np.random.default_rng(seed)
    n = int(round(DURATION_S * IMU_HZ)) + 1
    t = np.arange(n) * DT
    px, vx, ax, jx = _axis(t, X_RAMPS)
    pz, vz, az, jz = _axis(t, Z_RAMPS)
    # Quadrotor attitude: thrust along body -z => th = atan2(-ax, az + g).
    fwx, fwz = ax, az + G
    th = np.arctan2(-fwx, fwz)
    thd = (fwz * (-jx) + fwx * jz) / (fwx**2 + fwz**2)
    # Body specific force: the frame map is its own inverse (a reflection).
    c, s = np.cos(th), np.sin(th)
    fbx = fwx * c + fwz * s
    fbz = fwx * s - fwz * c
    # Biases: turn-on value + random walk.
    bg = B_G0 + np.cumsum(rng.normal(0, GYR_RW * math.sqrt(DT), n))
    bax = B_AX0 + np.cumsum(rng.normal(0, ACC_RW * math.sqrt(DT), n))
    baz = B_AZ0 + np.cumsum(rng.normal(0, ACC_RW * math.sqrt(DT), n))
    gyro = thd + bg + rng.normal(0, GYR_ND * math.sqrt(IMU_HZ), n)
    acc_x = fbx + bax + rng.normal(0, ACC_ND * math.sqrt(IMU_HZ), n)
    acc_z = fbz + baz + rng.normal(0, ACC_ND * math.sqrt(IMU_HZ), n)
    truth = np.stack([px, pz, th, vx, vz, bg, bax, baz], axis=1)
    lat = int(round(latency_s * IMU_HZ))
    gps = []
    for k in range(0, n, GPS_EVERY):
        m = [px[k] + rng.normal(0, GPS_POS_STD), pz[k] + rng.normal(0, GPS_POS_STD),
             vx[k] + rng.normal(0, GPS_VEL_STD), vz[k] + rng.normal(0, GPS_VEL_STD)]
        if outage is not None and outage[0] <= t[k] < outage[1]:
            continue  # (noise drawn anyway: the rest of the stream is unchanged)
        if outlier_t is not None and abs(t[k] - outlier_t) < 1e-9:
            m[0] += 50.0
        gps.append((k + lat, t[k], *m))
    baro = [(k, t[k], pz[k] + rng.normal(0, BARO_STD)) for k in range(0, n, BARO_EVERY)]
    return Stream(t, truth, gyro, acc_x, acc_z, gps, baro)


@dataclass
class Run:
    est: np.ndarray  # (N, 8) estimate after each frame (NaN before init)
    sig: np.ndarray  # (N, 8) sqrt(diag P)
    ekf: PlanarEkf
    converged_at: Optional[float]


def run_filter(stream: Stream, params: EkfParams = EkfParams(), x0=None, corrupt=None) -> Run:
    """Feed the stream frame by frame (IMU, then baro, then GPS arriving in that frame)."""
    ekf = PlanarEkf(params, x0=x0, t0_s=0.0 if x0 is not None else None)
    n = stream.t.shape[0]
    est = np.full((n, NX), np.nan)
    sig = np.full((n, NX), np.nan)
    gi = bi = 0
    conv = None
    corrupt = corrupt or {}
    for k in range(n):
        tk = stream.t[k]
        imu = corrupt.get(("imu", k), (stream.gyro[k], stream.acc_x[k], stream.acc_z[k]))
        ekf.predict_imu(tk, *imu)
        while bi < len(stream.baro) and stream.baro[bi][0] <= k:
            _, tb, alt = stream.baro[bi]
            ekf.update_baro(tb, corrupt.get(("baro", bi), alt))
            bi += 1
        while gi < len(stream.gps) and stream.gps[gi][0] <= k:
            _, ts, *m = stream.gps[gi]
            ekf.update_gps(ts, *corrupt.get(("gps", gi), m))
            gi += 1
        if ekf.initialised:
            est[k] = ekf.x
            sig[k] = np.sqrt(ekf.P_diag)
        if conv is None and ekf.converged():
            conv = tk
    return Run(est, sig, ekf, conv)


@lru_cache(maxsize=None)
def nominal_run() -> Run:
    return run_filter(make_stream())


def _err(run: Run, stream: Stream) -> np.ndarray:
    e = run.est - stream.truth
    e[:, ITH] = (e[:, ITH] + np.pi) % (2 * np.pi) - np.pi
    return e


def _window(stream: Stream, t0: float, t1: float) -> np.ndarray:
    return (stream.t >= t0) & (stream.t < t1)


# ------------------------------------------------------------------------------------------
# Model
# ------------------------------------------------------------------------------------------

def test_jacobian_matches_finite_differences():
    x = np.array([1.0, 2.0, 0.3, 4.0, -1.0, 0.01, 0.2, -0.1])
    u = (0.5, 1.2, -9.0)
    F = transition_jacobian(x, u, 0.01)
    num = np.zeros((NX, NX))
    for j in range(NX):
        d = np.zeros(NX)
        d[j] = 1e-6
        num[:, j] = (transition(x + d, u, 0.01) - transition(x - d, u, 0.01)) / 2e-6
    np.testing.assert_allclose(F, num, atol=1e-8)


def test_transition_frame_signs():
    # Level at rest: fx = 0, fz = -g keeps the vehicle still.
    x = transition(np.zeros(NX), (0.0, 0.0, -G), 0.1)
    np.testing.assert_allclose(x, 0.0, atol=1e-12)
    # Nose down (th < 0) with thrust along body -z accelerates forward and keeps altitude.
    th = -0.2
    f = G / math.cos(th)
    x0 = np.zeros(NX)
    x0[ITH] = th
    x = transition(x0, (0.0, 0.0, -f), 0.1)
    assert x[IXD] == pytest.approx(G * math.tan(-th) * 0.1, rel=1e-9)
    assert x[IZD] == pytest.approx(0.0, abs=1e-12)
    # Gyro bias is removed from the pitch rate.
    x0 = np.zeros(NX)
    x0[IBG] = 0.01
    x = transition(x0, (0.01, 0.0, -G), 0.1)
    assert x[ITH] == pytest.approx(0.0, abs=1e-15)


def test_level_pitch_from_accel():
    for th in (-0.4, 0.0, 0.25):
        assert level_pitch_from_accel(G * math.sin(th), -G * math.cos(th)) == pytest.approx(th)


# ------------------------------------------------------------------------------------------
# Nominal accuracy
# ------------------------------------------------------------------------------------------

def test_initialises_levelled_from_first_gps_and_converges():
    # Pitched 0.1 rad at rest: the levelling must find it.
    th = 0.1
    ekf = PlanarEkf()
    for k in range(20):
        ekf.predict_imu(k * DT, 0.002, G * math.sin(th), -G * math.cos(th))
    assert not ekf.initialised and not ekf.converged()
    ekf.update_baro(19 * DT, 0.05)
    assert ekf.update_gps(0.0, 1.0, 0.0, 0.0, 0.0)
    assert ekf.initialised
    x = ekf.x
    assert x[ITH] == pytest.approx(th, abs=1e-9)
    assert x[IBG] == pytest.approx(0.002, abs=1e-9)
    assert x[IX] == pytest.approx(1.0) and x[IZ] == pytest.approx(0.05)
    # On the nominal stream it is converged shortly after the first GPS.
    run = nominal_run()
    assert run.converged_at is not None and run.converged_at < 2.0
    assert run.ekf.converged() and run.ekf.health().gps_fresh and run.ekf.health().baro_fresh


def test_position_velocity_pitch_errors_bounded():
    st = make_stream()
    run = nominal_run()
    e = _err(run, st)
    w = _window(st, 5.0, DURATION_S)
    rms = np.sqrt(np.mean(e[w] ** 2, axis=0))
    mx = np.max(np.abs(e[w]), axis=0)
    assert rms[IX] < 0.12 and rms[IZ] < 0.04, rms
    assert rms[IXD] < 0.05 and rms[IZD] < 0.03, rms
    assert rms[ITH] < math.radians(0.8), rms
    assert mx[IX] < 0.4 and mx[IZ] < 0.12 and mx[IXD] < 0.25 and mx[IZD] < 0.12, mx
    # After the first manoeuvre has separated pitch from the accel x bias.
    assert np.max(np.abs(e[_window(st, 15.0, DURATION_S), ITH])) < math.radians(1.5)
    c = run.ekf.counters
    assert c.nonfinite_resets == 0 and c.gps_resets == 0 and c.baro_resets == 0
    # 99.9 % gate on consistent innovations: almost nothing rejected.
    assert c.gps_accepted > 600 and c.gps_rejected <= 3
    assert c.baro_accepted > 3000 and c.baro_rejected <= 10


def test_covariance_is_consistent():
    # Errors stay within 3 sigma most of the time (catches an over-confident P).
    st = make_stream()
    run = nominal_run()
    e = _err(run, st)
    w = _window(st, 5.0, DURATION_S)
    for i in (IX, IZ, ITH, IXD, IZD):
        frac = np.mean(np.abs(e[w, i]) < 3.0 * run.sig[w, i])
        assert frac > 0.95, (i, frac)


def test_bias_convergence():
    st = make_stream()
    run = nominal_run()
    e = _err(run, st)
    k_init = int(np.argmax(~np.isnan(e[:, IX])))
    # All biases start at 0 (gyro at the at-rest average): real errors to remove.
    assert abs(e[k_init, IBAX]) > 0.1 and abs(e[k_init, IBAZ]) > 0.15
    end = _window(st, DURATION_S - 20.0, DURATION_S + 1)
    rms = np.sqrt(np.mean(e[end] ** 2, axis=0))
    p = EkfParams()
    # Gyro bias: well observed through pitch -> horizontal acceleration -> GPS velocity.
    assert rms[IBG] < 1e-3
    # Accel z bias: directly observed by baro/GPS vertical channel.
    assert rms[IBAZ] < 0.2 * abs(B_AZ0)
    assert run.sig[-1, IBAZ] < 0.1 * p.accel_bias_init_sigma_mps2
    # Accel x bias: only separable from pitch when the thrust magnitude changes, so it
    # converges more slowly; it must still move toward the truth and be covered by P.
    assert rms[IBAX] < 0.7 * abs(B_AX0)
    assert run.sig[-1, IBAX] < 0.5 * p.accel_bias_init_sigma_mps2
    assert np.all(np.abs(e[end, IBAX]) < 3.0 * run.sig[end, IBAX])


def test_gyro_bias_converges_without_rest_initialisation():
    st = make_stream()
    p = EkfParams(init_gyro_bias_from_rest=False)
    run = run_filter(st, p, x0=np.zeros(NX))
    e = _err(run, st)
    assert abs(e[0, IBG]) > 8e-3  # starts at 0 vs 8.7e-3 true
    assert run.sig[0, IBG] == pytest.approx(p.gyro_bias_init_sigma_radps)
    end = _window(st, 20.0, DURATION_S + 1)
    assert np.max(np.abs(e[end, IBG])) < 1.5e-3
    assert np.max(np.abs(e[end, ITH])) < math.radians(1.5)


# ------------------------------------------------------------------------------------------
# GPS outage, outliers, NaN
# ------------------------------------------------------------------------------------------

def test_gps_outage_error_bounded_and_recovers():
    outage = (33.0, 41.0)  # braking and reversing without GPS (baro still on)
    st = make_stream(outage=outage)
    run = run_filter(st)
    e = _err(run, st)
    k0 = int(np.searchsorted(st.t, outage[0]))
    k1 = int(np.searchsorted(st.t, outage[1] + 0.1))  # first GPS after the outage arrives
    # Uncertainty grows during the outage; the error stays bounded and covered by P.
    assert run.sig[k1 - 1, IX] > 3.0 * run.sig[k0 - 1, IX]
    assert run.sig[k1 - 1, IXD] > 2.0 * run.sig[k0 - 1, IXD]
    w = _window(st, *outage)
    assert np.max(np.abs(e[w, IX])) < 3.0
    assert np.max(np.abs(e[w, IXD])) < 0.6
    assert np.max(np.abs(e[w, IZ])) < 0.15  # baro keeps the altitude
    assert np.all(np.abs(e[w, IX]) < 4.0 * run.sig[w, IX])
    # GPS is accepted again (no reset needed) and the error recovers within 3 s.
    assert run.ekf.counters.gps_resets == 0
    assert run.ekf.counters.gps_rejected <= 3
    assert run.sig[k1 + 250, IX] < 0.5 * run.sig[k1 - 1, IX]
    after = _window(st, outage[1] + 3.0, DURATION_S)
    assert np.max(np.abs(e[after, IX])) < 0.4
    assert np.sqrt(np.mean(e[after, IXD] ** 2)) < 0.08


def test_gps_outlier_is_rejected_and_counted():
    t_out = 25.0  # during the 10 m/s cruise
    st_bad = make_stream(outlier_t=t_out)
    run_bad = run_filter(st_bad)
    run_ok = nominal_run()
    c_bad, c_ok = run_bad.ekf.counters, run_ok.ekf.counters
    assert c_bad.gps_rejected == c_ok.gps_rejected + 1
    assert c_bad.gps_accepted == c_ok.gps_accepted - 1
    assert c_bad.gps_resets == 0
    # A rejected sample is not fused: the estimate equals that of the same stream with
    # this one sample dropped.
    run_drop = run_filter(make_stream(outage=(t_out, t_out + 0.01)))
    np.testing.assert_array_equal(run_bad.est, run_drop.est)
    assert np.max(np.abs(_err(run_bad, st_bad)[:, IX][_window(st_bad, 20.0, 30.0)])) < 0.4
    # The innovation log at the moment of rejection.
    ekf = run_filter_until(st_bad, PlanarEkf(), t_out + 0.1 + 1e-9)
    inn = ekf.last_innovation["gps"]
    assert inn.sensor == "gps" and inn.t_s == pytest.approx(t_out) and not inn.accepted
    assert inn.nis > inn.gate and inn.y[0] == pytest.approx(50.0, abs=2.0)
    assert inn.S.shape == (4, 4) and inn.gate == pytest.approx(18.4668, abs=1e-3)
    # Without the outlier the same sample is accepted.
    ekf_ok = run_filter_until(make_stream(), PlanarEkf(), t_out + 0.1 + 1e-9)
    assert ekf_ok.last_innovation["gps"].accepted


def test_persistent_gps_offset_triggers_reset():
    # A filter far from the truth (e.g. after a GPS glitch at init) must not reject forever.
    p = EkfParams(gps_max_consecutive_rejects=5)
    ekf = PlanarEkf(p, x0=np.zeros(NX), t0_s=0.0)
    for k in range(1, 251):
        t = k * DT
        ekf.predict_imu(t, 0.0, 0.0, -G)
        if k % GPS_EVERY == 0:
            ekf.update_gps(t, 100.0, 0.0, 0.0, 0.0)
    assert ekf.counters.gps_rejected == 5 and ekf.counters.gps_resets == 1
    assert ekf.counters.gps_accepted == 5
    assert ekf.x[IX] == pytest.approx(100.0, abs=0.5)


def run_filter_until(stream: Stream, ekf: PlanarEkf, t_end: float) -> PlanarEkf:
    gi = bi = 0
    for k in range(stream.t.shape[0]):
        if stream.t[k] > t_end:
            break
        ekf.predict_imu(stream.t[k], stream.gyro[k], stream.acc_x[k], stream.acc_z[k])
        while bi < len(stream.baro) and stream.baro[bi][0] <= k:
            ekf.update_baro(stream.baro[bi][1], stream.baro[bi][2])
            bi += 1
        while gi < len(stream.gps) and stream.gps[gi][0] <= k:
            ekf.update_gps(*stream.gps[gi][1:])
            gi += 1
    return ekf


def test_nan_inputs_skipped_and_counted():
    st = make_stream()
    nan, inf = float("nan"), float("inf")
    corrupt = {}
    imu_frames = [3000, 3001, 7000, 9000, 12000]
    for j, k in enumerate(imu_frames):
        bad = [st.gyro[k], st.acc_x[k], st.acc_z[k]]
        bad[j % 3] = nan if j % 2 == 0 else -inf
        corrupt[("imu", k)] = tuple(bad)
    gps_idx = [100, 200, 300]
    for gi in gps_idx:
        m = list(st.gps[gi][2:])
        m[gi % 4] = nan
        corrupt[("gps", gi)] = m
    baro_idx = [500, 501, 1500]
    for bi in baro_idx:
        corrupt[("baro", bi)] = inf
    run = run_filter(st, corrupt=corrupt)
    c = run.ekf.counters
    assert c.imu_nonfinite == len(imu_frames)
    assert c.gps_nonfinite == len(gps_idx)
    assert c.baro_nonfinite == len(baro_idx)
    assert c.nonfinite_resets == 0
    assert np.all(np.isfinite(run.est[~np.isnan(run.est[:, 0])]))
    assert np.all(np.isfinite(run.ekf.P))
    e = _err(run, st)
    w = _window(st, 5.0, DURATION_S)
    assert np.sqrt(np.mean(e[w, IX] ** 2)) < 0.12
    assert np.sqrt(np.mean(e[w, ITH] ** 2)) < math.radians(0.8)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning",
                            "ignore:invalid value encountered:RuntimeWarning")
def test_nonfinite_state_is_reset_and_reported():
    # A finite but absurd IMU sample is past the accelerometer's range: skipped. With the range
    # opened up, it overflows the state: the filter must recover.
    st = make_stream()
    ekf = run_filter_until(st, PlanarEkf(), 20.0)
    assert not ekf.predict_imu(20.004, 0.0, 1e300, -1e300)
    assert ekf.counters.imu_out_of_range == 1 and ekf.counters.nonfinite_resets == 0
    ekf = run_filter_until(st, PlanarEkf(EkfParams(accel_range_mps2=1e308)), 20.0)
    x_before = ekf.x
    assert not ekf.predict_imu(20.004, 0.0, 1e300, -1e300)
    assert ekf.counters.nonfinite_resets == 1
    assert ekf.last_reset_reason is not None and ekf.health().nonfinite_resets == 1
    assert np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))
    np.testing.assert_allclose(ekf.x, x_before)  # newest finite state
    # ... and keeps working.
    assert ekf.predict_imu(20.008, st.gyro[5002], st.acc_x[5002], st.acc_z[5002])
    assert ekf.update_baro(20.008, st.truth[5002, IZ])


# ------------------------------------------------------------------------------------------
# Delayed GPS
# ------------------------------------------------------------------------------------------

def test_delay_compensation_beats_ignoring_the_delay():
    st = make_stream(latency_s=0.1)
    comp = nominal_run()
    naive = run_filter(st, EkfParams(delay_compensation=False))
    w = _window(st, *CRUISE)
    e_c, e_n = _err(comp, st), _err(naive, st)
    rms_c = np.sqrt(np.mean(e_c[w, IX] ** 2))
    rms_n = np.sqrt(np.mean(e_n[w, IX] ** 2))
    assert rms_c < 0.15
    assert rms_n > 3.0 * rms_c, (rms_c, rms_n)
    # Ignoring a 0.1 s latency at 10 m/s: ~1 m lag of the position estimate.
    assert rms_n > 0.5


def test_delayed_update_sees_corrections_made_after_its_sample_time():
    # Truth: at rest at z = 1.  The filter starts at z = 0 (sigma 1 m); a baro sample fused at
    # t = 0.95 pulls it to ~1; a GPS sampled at 0.9 (arriving at 1.0) must then see only the
    # remaining ~0.01 m innovation, not the 1 m error the buffered state had at 0.9.
    ekf = PlanarEkf(x0=np.zeros(NX), t0_s=0.0,
                    P0=np.diag([1.0, 1.0, 1e-4, 0.01, 0.01, 1e-6, 1e-4, 1e-4]))
    for k in range(1, 251):
        ekf.predict_imu(k * DT, 0.0, 0.0, -G)
        if k == int(round(0.95 * IMU_HZ)):
            assert ekf.update_baro(k * DT, 1.0)
    z_after_baro = ekf.x[IZ]
    assert 0.95 < z_after_baro < 1.0
    assert ekf.update_gps(0.9, 0.0, 1.0, 0.0, 0.0)
    assert ekf.last_innovation["gps"].y[1] == pytest.approx(1.0 - z_after_baro, abs=1e-3)
    assert z_after_baro <= ekf.x[IZ] <= 1.0 + 1e-3


def test_sample_time_older_than_history_is_counted():
    ekf = PlanarEkf(EkfParams(history_length_s=0.2), x0=np.zeros(NX), t0_s=0.0)
    for k in range(1, 101):
        ekf.predict_imu(k * DT, 0.0, 0.0, -G)
    assert not ekf.update_gps(0.05, 0.0, 0.0, 0.0, 0.0)
    assert ekf.counters.gps_too_old == 1
    assert ekf.update_gps(0.3, 0.0, 0.0, 0.0, 0.0)
    assert ekf.counters.gps_accepted == 1


def test_given_initial_state_takes_time_base_from_first_sample():
    ekf = PlanarEkf(x0=np.zeros(NX))
    assert ekf.initialised and ekf.t_s is None
    assert ekf.update_baro(5.0, 0.0) and ekf.t_s == 5.0
    assert ekf.predict_imu(5.0 + DT, 0.0, 0.0, -G)
    assert not ekf.predict_imu(5.0 + DT, 0.0, 0.0, -G)  # dt = 0: skipped and counted
    assert ekf.counters.imu_bad_dt == 1 and ekf.counters.imu_steps == 1
    h = ekf.health()
    assert h.initialised and h.baro_fresh and not h.gps_fresh


# ------------------------------------------------------------------------------------------
# GPS lost: a touch-down the IMU cannot see (the baro reset of height and vertical velocity)
# ------------------------------------------------------------------------------------------

def test_innovation_line_fit_recovers_a_line_and_its_covariance():
    from autopilot.estimation.ekf import innovation_line_fit
    t = 10.0 + 0.02 * np.arange(25)
    a, b, C = innovation_line_fit(t, 0.4 - 0.7 * (t - t[-1]), 0.1, t[-1])
    assert a == pytest.approx(0.4, abs=1e-12) and b == pytest.approx(-0.7, abs=1e-12)
    # The covariance is sigma^2 (A'A)^-1 of the design [1, t - t_end].
    A = np.stack([np.ones_like(t), t - t[-1]], axis=1)
    np.testing.assert_allclose(C, 0.01 * np.linalg.inv(A.T @ A), rtol=1e-9)
    assert math.sqrt(C[1, 1]) == pytest.approx(0.139, abs=1e-3)   # 25 samples at 50 Hz, 0.1 m
    assert innovation_line_fit([1.0], [0.3], 0.1, 1.0) is None
    assert innovation_line_fit([1.0, 1.0], [0.3, 0.2], 0.1, 1.0) is None


def _descent_to_touchdown(gps_until_s: float, seed: int = 3, duration_s: float = 16.0,
                          baro_glitch: Optional[tuple] = None):
    """A converged filter in a 0.7 m/s descent from 5 m onto the ground (z = 0), GPS until
    ``gps_until_s``. The touch-down stops the vehicle within one IMU sample: the IMU reads the
    same specific force (-g, level) in the steady descent and at rest on the skids, so only the
    baro shows it. ``baro_glitch``: (t0, t1, offset_m) added to the baro. Returns the filter and
    the (t, z, zd, z_true) rows after each IMU sample."""
    rng = np.random.default_rng(seed)
    v0 = -0.7
    t_td = 5.0 / -v0
    ekf = PlanarEkf(EkfParams(), x0=[0.0, 5.0, 0.0, 0.0, v0, 0.0, 0.0, 0.0], t0_s=0.0)
    rows = []
    for k in range(1, int(duration_s * IMU_HZ) + 1):
        t = k * DT
        z, zd = (5.0 + v0 * t, v0) if t < t_td else (0.0, 0.0)
        ekf.predict_imu(t, rng.normal(0, GYR_ND * math.sqrt(IMU_HZ)),
                        rng.normal(0, ACC_ND * math.sqrt(IMU_HZ)), -G + rng.normal(0, ACC_ND * math.sqrt(IMU_HZ)))
        if k % BARO_EVERY == 0:
            alt = z + rng.normal(0, BARO_STD)
            if baro_glitch and baro_glitch[0] <= t < baro_glitch[1]:
                alt += baro_glitch[2]
            ekf.update_baro(t, alt)
        if k % GPS_EVERY == 0 and t < gps_until_s:
            ekf.update_gps(t, rng.normal(0, GPS_POS_STD), z + rng.normal(0, GPS_POS_STD),
                           rng.normal(0, GPS_VEL_STD), zd + rng.normal(0, GPS_VEL_STD))
        rows.append((t, float(ekf.x[IZ]), float(ekf.x[IZD]), z))
    return ekf, np.array(rows), t_td


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_gps_lost_touchdown_the_estimate_comes_to_rest_on_the_ground(seed):
    """GPS lost 4 s before the touch-down: without GPS only the baro sees that the vehicle
    stopped. The gate rejects the baro while the estimate keeps the descent; the height-only
    reset kept the velocity error (still 0.16-0.29 m/s 3 s after the touch-down on these seeds,
    and in closed loop the controller then flew the vehicle away). Now the reset takes the
    vertical velocity from the rejected samples too: from 3 s after the touch-down on, the
    estimate is at rest (under 0.15 m/s, 0.06-0.12 here) on the ground, after one reset."""
    ekf, rows, t_td = _descent_to_touchdown(gps_until_s=3.0, seed=seed)
    c = ekf.counters
    assert c.baro_resets == 1 and c.baro_vel_resets == 1
    after = rows[rows[:, 0] >= t_td + 3.0]
    assert np.abs(after[:, 2]).max() < 0.15, "vertical velocity estimate does not come to rest"
    assert np.abs(after[:, 1]).max() < 0.15, "height estimate is not on the ground"


def test_gps_present_the_baro_reset_is_height_only():
    """With GPS fused the GPS velocity holds the vertical velocity: a baro reset (a 2 m baro step
    for 1 s in the descent) resets the height only, as before."""
    ekf, rows, _ = _descent_to_touchdown(gps_until_s=1e9, duration_s=5.0, baro_glitch=(2.0, 3.0, 2.0))
    assert ekf.counters.baro_resets >= 1 and ekf.counters.baro_vel_resets == 0


def test_gps_lost_a_baro_glitch_in_a_descent_keeps_the_descent_rate():
    """GPS lost, a 2 m baro step for 1 s in the 0.7 m/s descent: the reset follows the baro's
    height (nothing tells a glitch from the truth without GPS) but keeps the descent rate the
    IMU integrated (the innovations' slope is 0), unlike a reset of the velocity to 0."""
    ekf, rows, _ = _descent_to_touchdown(gps_until_s=1.0, duration_s=5.0, baro_glitch=(2.0, 3.0, 2.0))
    assert ekf.counters.baro_vel_resets == 2                   # onto the glitch and off it
    after = rows[rows[:, 0] >= 2.0]
    assert np.abs(after[after[:, 0] < 3.0][:, 2] + 0.7).max() < 0.3   # a reset to 0 is 0.7 off
    # off the glitch the run straddles the step (not a line): a smaller error, soon gone
    assert np.abs(after[:, 2] + 0.7).max() < 0.5
    assert np.abs(after[after[:, 0] >= 4.0][:, 2] + 0.7).max() < 0.15


def _hover_at_rest(ekf: PlanarEkf, k0: int, k1: int, rng, gps=True) -> None:
    """IMU, baro and GPS of a vehicle at rest 5 m up at the origin (sensor noise), frames k0..k1."""
    for k in range(k0, k1):
        t = k * DT
        ekf.predict_imu(t, rng.normal(0, 0.005), rng.normal(0, 0.06), -G + rng.normal(0, 0.06))
        if k % BARO_EVERY == 0:
            ekf.update_baro(t, 5.0 + rng.normal(0, 0.1))
        if gps and k % GPS_EVERY == 0:
            ekf.update_gps(t, rng.normal(0, 0.3), 5.0 + rng.normal(0, 0.3), rng.normal(0, 0.1), rng.normal(0, 0.1))


def _converged_hover(rng) -> PlanarEkf:
    ekf = PlanarEkf(EkfParams(), x0=[0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], t0_s=0.0)
    _hover_at_rest(ekf, 1, 20 * IMU_HZ, rng)
    assert abs(ekf.x[ITH]) < 0.02 and ekf.counters.gps_resets == 0
    return ekf


def test_a_pitch_error_with_gps_working_is_corrected_not_locked_out():
    """A pitch estimate 0.13 rad off while GPS works (what a long soak's estimator showed): it is an
    acceleration error of 1.3 m/s^2, the velocity drifts off faster than P allows, and the gate
    rejects the fixes. A reset of position and velocity alone, decorrelated from the pitch, kept the
    filter sure of its wrong pitch: 16 resets and 85 fixes rejected over 20 s, the pitch still 0.03
    rad off after 20 s ("no recent GPS" in between). The reset re-opens the pitch and b_ax
    covariance, and the next fixes correct them."""
    rng = np.random.default_rng(0)
    ekf = _converged_hover(rng)
    ekf._kf.x[ITH] += 0.13
    ekf._hist_x[:, ITH] += 0.13
    c = ekf.counters
    _hover_at_rest(ekf, 20 * IMU_HZ, 30 * IMU_HZ, rng)
    assert abs(ekf.x[ITH]) < 0.02, ekf.x[ITH]
    assert c.gps_resets <= 2 and c.gps_rejected <= 15, (c.gps_resets, c.gps_rejected)
    _hover_at_rest(ekf, 30 * IMU_HZ, 40 * IMU_HZ, rng)
    assert c.gps_resets <= 2 and ekf.health().gps_fresh and ekf.converged()


def test_gps_back_after_an_outage_resets_at_the_first_fix():
    """After an outage the dead-reckoned state is what is wrong: the first fix back that fails the
    gate resets position and velocity at once (the autopilot anchors its hold again where that fix
    puts the vehicle; five rejected fixes later the estimate jumped under an anchored hold)."""
    rng = np.random.default_rng(1)
    ekf = _converged_hover(rng)
    _hover_at_rest(ekf, 20 * IMU_HZ, 26 * IMU_HZ, rng, gps=False)
    ekf._kf.x[IX] += 15.0                 # the drift of a 6 s outage with a wrong pitch
    ekf._kf.x[IXD] -= 5.0
    t = 26 * IMU_HZ * DT
    ekf.predict_imu(t, 0.0, 0.0, -G)
    assert not ekf.update_gps(t, 0.0, 5.0, 0.0, 0.0)
    c = ekf.counters
    assert c.gps_rejected == 1 and c.gps_resets == 1
    assert ekf.x[IX] == pytest.approx(0.0, abs=1e-9) and ekf.x[IXD] == pytest.approx(0.0, abs=1e-9)
    assert ekf.health().gps_fresh


def _at_rest(ekf: PlanarEkf, k0: int, k1: int, rng, z_m: float, b_ax: float = 0.0, airborne: bool = True) -> None:
    """IMU, baro and GPS of a vehicle at rest, level, ``z_m`` up at the origin (sensor noise; an
    accelerometer bias ``b_ax`` on body x); GPS fused with the caller's word ``airborne``."""
    for k in range(k0, k1):
        t = k * DT
        ekf.predict_imu(t, rng.normal(0, 0.005), b_ax + rng.normal(0, 0.06), -G + rng.normal(0, 0.06))
        if k % BARO_EVERY == 0:
            ekf.update_baro(t, z_m + rng.normal(0, 0.1))
        if k % GPS_EVERY == 0:
            ekf.update_gps(t, rng.normal(0, 0.3), z_m + rng.normal(0, 0.3), rng.normal(0, 0.1),
                           rng.normal(0, 0.1), airborne)


def _touched_down_with_a_pitch(seed: int) -> PlanarEkf:
    """Converged at rest on the ground, then the pitch estimate put 0.07 rad nose-up: what a
    touch-down leaves (the skids level the vehicle within one IMU sample, unseen by the gyro; the
    soak's estimate stood on the ground 0.070 rad off with a 1-sigma of 0.004 rad)."""
    rng = np.random.default_rng(seed)
    ekf = PlanarEkf(EkfParams(), x0=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0], t0_s=0.0)
    _at_rest(ekf, 1, 20 * IMU_HZ, rng, 0.0, b_ax=0.1)
    assert ekf.converged() and ekf.counters.gps_resets == 0
    ekf._kf.x[ITH] += 0.07
    ekf._hist_x[:, ITH] += 0.07
    return ekf, rng


def test_a_gps_reset_on_the_ground_levels_the_pitch_and_stays_converged():
    """Issue 14's soak: on the ground after a landing the estimate kept the landing's pitch, the
    velocity ran off, five fixes were rejected and the reset re-opened the pitch to 0.2 rad: the
    arming was refused ("estimator not converged ... pitch sigma 0.200 rad"). On the ground
    (``airborne=False``) the reset sets the pitch from the gravity direction instead: converged,
    the pitch right, and no more rejections."""
    ekf, rng = _touched_down_with_a_pitch(2)
    c = ekf.counters
    _at_rest(ekf, 20 * IMU_HZ, 25 * IMU_HZ, rng, 0.0, b_ax=0.1, airborne=False)
    assert c.gps_resets == 1 and c.ground_levels == 1, c
    # the pitch as sure as b_ax over g (0.02 rad here, from a start with b_ax unknown), not 0.2 rad
    assert ekf.converged() and ekf.health().pitch_sigma_rad < 0.025, ekf.health()
    assert abs(ekf.x[ITH]) < 0.01, ekf.x[ITH]
    rejected = c.gps_rejected
    _at_rest(ekf, 25 * IMU_HZ, 35 * IMU_HZ, rng, 0.0, b_ax=0.1, airborne=False)
    assert c.gps_resets == 1 and c.gps_rejected - rejected <= 1, c
    assert ekf.converged() and ekf.health().gps_fresh


def test_the_same_reset_in_the_air_reopens_the_pitch():
    """The same stream with ``airborne`` (the default): the reset re-opens the pitch and ``b_ax``
    covariance (``_reopen_attitude``), as in flight, and does not level."""
    ekf, rng = _touched_down_with_a_pitch(2)
    c = ekf.counters
    k = 20 * IMU_HZ
    while c.gps_resets == 0 and k < 25 * IMU_HZ:
        _at_rest(ekf, k, k + 1, rng, 0.0, b_ax=0.1)
        k += 1
    assert c.gps_resets == 1 and c.ground_levels == 0, c
    assert ekf.health().pitch_sigma_rad >= 0.2 - 1e-9 and not ekf.converged()


def test_level_at_rest_needs_the_vehicle_at_rest():
    """The caller's word "on the ground" is not enough: in a free fall (no specific force) or
    while rotating the pitch is left alone."""
    ekf = PlanarEkf(EkfParams(), x0=[0.0, 5.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0], t0_s=0.0)
    for k in range(1, IMU_HZ):
        ekf.predict_imu(k * DT, 0.0, 0.0, 0.0)          # free fall
    P = ekf.P
    assert not ekf.level_at_rest() and ekf.x[ITH] == pytest.approx(0.05) and np.array_equal(ekf.P, P)
    for k in range(IMU_HZ, 2 * IMU_HZ):
        ekf.predict_imu(k * DT, 0.3, 0.0, -G)           # turning at 0.3 rad/s
    assert not ekf.level_at_rest() and ekf.counters.ground_levels == 0
    for k in range(2 * IMU_HZ, 3 * IMU_HZ):
        ekf.predict_imu(k * DT, 0.0, G * math.sin(0.02), -G * math.cos(0.02))   # at rest, 0.02 rad up
    assert ekf.level_at_rest() and ekf.x[ITH] == pytest.approx(0.02, abs=1e-3)
    P = ekf.P
    assert P[ITH, IBAX] == pytest.approx(-P[IBAX, IBAX] / G)
    assert np.all(np.linalg.eigvalsh(P) > -1e-12)


def test_the_selected_update_is_filterpys_update_bit_for_bit():
    """``update_selected`` (H's products written out as selections) gives what the Joseph-form
    ``update`` with the matrix ``H`` gives, to the last bit, for the baro (1-D) and GPS (4-D)."""
    from autopilot.estimation.ekf import _ImuDrivenEKF, _GPS_IDX
    rng = np.random.default_rng(7)
    eye = np.eye(8)
    for k in range(400):
        A = rng.normal(size=(8, 8)) * 10.0 ** rng.integers(-4, 1)
        P0 = A @ A.T + np.diag(rng.uniform(1e-6, 1.0, 8))
        x0 = rng.normal(size=8) * 10.0
        idx = list(_GPS_IDX) if k % 2 else [1]
        H = eye[idx].copy()
        R = np.diag(rng.uniform(1e-3, 1.0, len(idx)))
        z = H @ x0 + rng.normal(size=len(idx))
        a, b = _ImuDrivenEKF(9.81), _ImuDrivenEKF(9.81)
        for f in (a, b):
            f.x, f.P = x0.copy(), P0.copy()
        hz = H @ x0
        a.update(z, HJacobian=lambda _x: H, Hx=lambda _x: hz, R=R)
        S = b.P[np.ix_(idx, idx)] + R
        assert np.array_equal(S, H @ P0 @ H.T + R)
        b.update_selected(z, idx, S, R, z - x0[idx])
        assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P), k
        assert np.array_equal(a.K, b.K) and np.array_equal(a.S, b.S) and np.array_equal(a.y, b.y), k


def test_the_state_sum_on_floats_is_numpys_to_the_bit():
    # ekf._sum8 (the non-finite guard's sum of x, on floats) against np.add.reduce, which it
    # stands in for: magnitudes 1e-8 to 1e8 mixed (the order of the additions shows), values near
    # overflow (whether the sum overflows depends on that order), infinities and NaN
    from autopilot.estimation.ekf import _sum8
    rng = np.random.default_rng(3)
    for k in range(20_000):
        x = rng.standard_normal(8) * 10.0 ** rng.integers(-8, 9, 8)
        if k % 10 == 1:
            x = rng.choice([-1.0, 1.0], 8) * 1.7e308 * rng.random(8)
        if k % 100 == 2:
            x[rng.integers(8)] = rng.choice([np.inf, -np.inf, np.nan])
        with np.errstate(over="ignore", invalid="ignore"):
            want = float(np.add.reduce(x, None))
        got = _sum8(x.tolist())
        assert got == want or (math.isnan(got) and math.isnan(want)), (x.tolist(), got, want)
        assert math.isfinite(got) == math.isfinite(want)


@pytest.mark.filterwarnings("ignore:An ill-conditioned matrix")
@pytest.mark.parametrize("case", ["nan", "singular", "overflow"])
def test_a_gps_gate_that_the_kernel_leaves_to_python_is_numpys(case):
    # the GPS gate's kernel (gps_innovation) hands a non-finite S to numpy's solve, and a singular S
    # raises as numpy's does: the fix is gated as numpy gates it (NaN or inf NIS: rejected), counted,
    # and the filter goes on
    p = EkfParams()
    ekf = PlanarEkf(p, x0=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], t0_s=0.0)
    for k in range(1, 51):
        ekf.predict_imu(k * DT, 0.0, 0.0, -G)
    P = ekf._kf.P
    if case == "nan":
        P[IXD, IXD] = np.nan
    elif case == "singular":                 # S's first row and column zero
        P[IX, :] = P[:, IX] = 0.0
        P[IX, IX] = -p.gps_pos_sigma_m ** 2
    else:                                    # finite entries whose sum overflows: the kernel solves
        P[IX, IZ] = P[IZ, IX] = 1.5e308
    xs = ekf._hist_x[(ekf._hist_i - 1 - 25) % ekf._hist_n]       # the buffered state 0.1 s back
    t_s = 50 * DT - 0.1
    z = np.array([0.05, 1.02, 0.01, 0.0])
    idx = [IX, IZ, IXD, IZD]
    y = z - xs[idx]
    S = P[np.ix_(idx, idx)] + np.diag([p.gps_pos_sigma_m ** 2] * 2 + [p.gps_vel_sigma_mps ** 2] * 2)
    try:
        want = float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        want = math.inf
    fused = ekf.update_gps(t_s, *z)
    inn = ekf.last_innovation["gps"]
    assert np.array_equal(inn.y, y) and np.array_equal(inn.S, S, equal_nan=True)
    assert type(inn.nis) is float and (inn.nis == want or (math.isnan(inn.nis) and math.isnan(want)))
    assert fused == inn.accepted == (want <= inn.gate)
    assert ekf.counters.gps_rejected + ekf.counters.gps_accepted == 1
    ekf.predict_imu(51 * DT, 0.0, 0.0, -G)


def test_a_gps_fix_gated_in_with_an_infinite_variance_resets_the_filter_instead_of_raising():
    # an infinite variance on the GPS block's diagonal makes the NIS finite (y^2 / inf): the gate
    # passes it, and scipy's inverse refuses an S with an inf: the filter is reset and says why
    p = EkfParams()
    ekf = PlanarEkf(p, x0=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], t0_s=0.0)
    for k in range(1, 51):
        ekf.predict_imu(k * DT, 0.0, 0.0, -G)
    ekf._kf.P[IXD, IXD] = np.inf
    assert ekf.update_gps(50 * DT, 0.0, 1.0, 0.0, 0.0) is False
    assert ekf.counters.nonfinite_resets == 1
    assert "GPS innovation covariance" in ekf.last_reset_reason
    assert np.isfinite(ekf._kf.P).all() and np.isfinite(ekf.x).all()
    assert ekf.predict_imu(51 * DT, 0.0, 0.0, -G)
