"""IMU, GPS and barometer models, each on its own seeded random stream.

- IMU, every frame: specific force on body x and z (FRD) and pitch rate, each with white
  noise (given as a density, std = density * sqrt(rate)), a bias random walk and a turn-on bias.
- GPS at its rate: position as WGS-84 latitude/longitude/altitude around the home point (the
  plane's x axis along ``heading_deg``, z up) and NED velocity, with white noise, delivered
  ``latency_s`` after it was sampled. Each fix keeps its sample time, so that a receiver can
  tell how old it is.
- Barometer at its rate: altitude with white noise, and the ISA pressure of that altitude.

``noiseless`` turns every noise, bias and random walk off (latency stays).
"""
from __future__ import annotations

import math
from collections import deque
from itertools import chain
from dataclasses import dataclass

import numpy as np

from tandem_common.geo import PlaneFrame
from tandem_common.quickinit import quick_init

def normal_stream(rng: np.random.Generator, block: int = 4096):
    """Standard normal numbers from a seeded generator, drawn in blocks (numpy per draw is slow):
    a function of no arguments that gives the next number. The blocks are drawn as they are used
    up (the next one at the draw after the last number of a block), each as a list, and chained:
    a draw is one call into C."""
    blocks = iter(lambda: rng.standard_normal(block).tolist(), None)   # (a list is never None)
    return chain.from_iterable(blocks).__next__


@dataclass(frozen=True)
class SensorParams:
    noiseless: bool
    accel_noise_density_mps2_rthz: float
    accel_bias_rw_mps3_rthz: float
    accel_turn_on_bias_mps2: float
    gyro_noise_density_radps_rthz: float
    gyro_bias_rw_radps2_rthz: float
    gyro_turn_on_bias_radps: float
    gps_rate_hz: float
    gps_latency_s: float
    gps_pos_noise_m: float
    gps_vel_noise_mps: float
    baro_rate_hz: float
    baro_noise_m: float


@quick_init
@dataclass(frozen=True)
class ImuSample:
    fx_mps2: float
    fz_mps2: float
    gyro_y_radps: float


@quick_init
@dataclass(frozen=True)
class GpsFix:
    sample_time_us: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_mps: tuple[float, float, float]
    eph_m: float
    epv_m: float


@quick_init
@dataclass(frozen=True)
class BaroSample:
    alt_m: float
    pressure_hpa: float
    temperature_degc: float


def isa_pressure_hpa(alt_m: float) -> float:
    """ISA troposphere pressure at a geometric altitude (good to a few Pa below 11 km)."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588


def isa_temperature_degc(alt_m: float) -> float:
    return 15.0 - 0.0065 * alt_m


class Sensors:
    """All sensor models; ``sample(...)`` once per frame gives what is new in that frame."""

    def __init__(self, p: SensorParams, home: PlaneFrame, frame_rate_hz: int, seeds: np.random.SeedSequence):
        self.p = p
        self.home = home
        imu_ss, gps_ss, baro_ss = seeds.spawn(3)
        self._n_imu = normal_stream(np.random.default_rng(imu_ss))
        self._n_gps = normal_stream(np.random.default_rng(gps_ss))
        self._n_baro = normal_stream(np.random.default_rng(baro_ss))
        dt = 1.0 / frame_rate_hz
        on = 0.0 if p.noiseless else 1.0
        rt = math.sqrt(frame_rate_hz)
        self._acc_sd = on * p.accel_noise_density_mps2_rthz * rt
        self._gyr_sd = on * p.gyro_noise_density_radps_rthz * rt
        self._acc_rw = on * p.accel_bias_rw_mps3_rthz * math.sqrt(dt)
        self._gyr_rw = on * p.gyro_bias_rw_radps2_rthz * math.sqrt(dt)
        n = self._n_imu
        self.accel_bias_mps2 = [on * p.accel_turn_on_bias_mps2 * n(), on * p.accel_turn_on_bias_mps2 * n()]
        self.gyro_bias_radps = on * p.gyro_turn_on_bias_radps * n()
        self._gps_sd = on * p.gps_pos_noise_m
        self._gps_vsd = on * p.gps_vel_noise_mps
        self._baro_sd = on * p.baro_noise_m
        self._gps_every = self._every(frame_rate_hz, p.gps_rate_hz)
        self._baro_every = self._every(frame_rate_hz, p.baro_rate_hz)
        self._gps_delay_us = int(round(p.gps_latency_s * 1e6))
        self._gps_queue: deque[GpsFix] = deque()
        self._frame = 0

    @staticmethod
    def _every(frame_rate_hz: int, rate_hz: float) -> int:
        return 0 if rate_hz <= 0.0 else max(1, int(round(frame_rate_hz / rate_hz)))

    def imu(self, fx: float, fz: float, thd: float) -> ImuSample:
        n = self._n_imu
        b = self.accel_bias_mps2
        if self._acc_rw:
            b[0] += self._acc_rw * n()
            b[1] += self._acc_rw * n()
            self.gyro_bias_radps += self._gyr_rw * n()
        if self._acc_sd:
            return ImuSample(fx + b[0] + self._acc_sd * n(), fz + b[1] + self._acc_sd * n(),
                             thd + self.gyro_bias_radps + self._gyr_sd * n())
        return ImuSample(fx + b[0], fz + b[1], thd + self.gyro_bias_radps)

    def sample(self, t_us: int, x: float, z: float, xd: float, zd: float, fx: float, fz: float, thd: float
               ) -> tuple[ImuSample, BaroSample | None, GpsFix | None]:
        """The frame's IMU sample, and a barometer sample and a delivered GPS fix when due.

        The IMU's draws and sums are ``imu``'s, written out here (the same numbers in the same
        order: the bias walks, then the white noise, x, z, pitch rate)."""
        k = self._frame
        self._frame = k + 1
        n = self._n_imu
        b = self.accel_bias_mps2
        if self._acc_rw:
            rw = self._acc_rw
            b[0] = b0 = b[0] + rw * n()
            b[1] = b1 = b[1] + rw * n()
            self.gyro_bias_radps = g = self.gyro_bias_radps + self._gyr_rw * n()
        else:
            b0, b1 = b
            g = self.gyro_bias_radps
        if self._acc_sd:
            sd = self._acc_sd
            imu = ImuSample(fx + b0 + sd * n(), fz + b1 + sd * n(), thd + g + self._gyr_sd * n())
        else:
            imu = ImuSample(fx + b0, fz + b1, thd + g)
        baro = None
        if self._baro_every and k % self._baro_every == 0:
            alt = self.home.alt_m + z + self._baro_sd * self._n_baro()
            baro = BaroSample(alt, isa_pressure_hpa(alt), isa_temperature_degc(alt))
        if self._gps_every and k % self._gps_every == 0:
            n = self._n_gps
            sd, vsd = self._gps_sd, self._gps_vsd
            lat, lon, alt = self.home.to_global(x + sd * n(), z + sd * n(), sd * n())
            vn, ve, vd = self.home.vel_to_ned(xd + vsd * n(), zd + vsd * n(), vsd * n())
            self._gps_queue.append(GpsFix(t_us, lat, lon, alt, (vn, ve, vd),
                                          max(self._gps_sd, 0.01), max(self._gps_sd, 0.01)))
        q = self._gps_queue
        if q and q[0].sample_time_us + self._gps_delay_us <= t_us:
            return imu, baro, q.popleft()
        return imu, baro, None
