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
import weakref
from collections import deque
from itertools import chain, repeat
from dataclasses import dataclass

import numpy as np

from tandem_common.geo import PlaneFrame
from tandem_common.quickinit import quick_init

_IMU_BLOCK = 2048   # frames of IMU terms made at a time (Sensors._imu_block)


def normal_stream(rng: np.random.Generator, block: int = 4096):
    """Standard normal numbers from a seeded generator, drawn in blocks (numpy per draw is slow):
    a function of no arguments that gives the next number. The blocks are drawn as they are used
    up (the next one at the draw after the last number of a block), each as a list, and chained:
    a draw is one call into C."""
    blocks = iter(lambda: rng.standard_normal(block).tolist(), None)   # (a list is never None)
    return chain.from_iterable(blocks).__next__


def block_stream(make_block):
    """The items of the iterators that the bound method ``make_block`` returns, one block after
    another, as a function of no arguments that gives the next item (one call into C). The
    method is held weakly: its object holding this function is no reference cycle, so that a
    flight's blocks are freed with it (a cycle would wait for a full collection, which
    ``gcs_tools.lockstep.fly`` holds off while a flight flies)."""
    method = weakref.WeakMethod(make_block)
    return chain.from_iterable(iter(lambda: method()(), None)).__next__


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
        imu_rng = np.random.default_rng(imu_ss)
        self._n_gps = normal_stream(np.random.default_rng(gps_ss))
        self._n_baro = normal_stream(np.random.default_rng(baro_ss))
        dt = 1.0 / frame_rate_hz
        on = 0.0 if p.noiseless else 1.0
        rt = math.sqrt(frame_rate_hz)
        self._acc_sd = on * p.accel_noise_density_mps2_rthz * rt
        self._gyr_sd = on * p.gyro_noise_density_radps_rthz * rt
        self._acc_rw = on * p.accel_bias_rw_mps3_rthz * math.sqrt(dt)
        self._gyr_rw = on * p.gyro_bias_rw_radps2_rthz * math.sqrt(dt)
        n = iter(imu_rng.standard_normal(3).tolist()).__next__     # the IMU stream's first three
        bias = (on * p.accel_turn_on_bias_mps2 * n(), on * p.accel_turn_on_bias_mps2 * n(),
                on * p.gyro_turn_on_bias_radps * n())
        self._imu_rng = imu_rng
        self._imu_end = bias            # the biases after the last frame made (``_imu_block``)
        self._imu_now = bias            # the last frame's IMU terms: its biases first
        self._imu_next = block_stream(self._imu_block)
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

    @property
    def accel_bias_mps2(self) -> list[float]:
        """The accelerometers' biases (x, z) at the last frame: the turn-on bias and its walk."""
        t = self._imu_now
        return [t[0], t[1]]

    @property
    def gyro_bias_radps(self) -> float:
        """The gyro's bias at the last frame."""
        return self._imu_now[2]

    def _imu_block(self):
        """The next ``_IMU_BLOCK`` frames' IMU terms, an iterator of tuples: the biases after the
        frame's walk ``(b_x, b_z, b_gyro)``, then with white noise on, the frame's noise ``(e_x,
        e_z, e_gyro)``. The IMU's stream gives a frame its walk's three numbers (while
        ``_acc_rw`` is not zero), then its noise's three (while ``_acc_sd`` is not zero), drawn
        here for the whole block at once (one stream of standard normals whatever the calls'
        sizes); each walk is its sum from the bias before, a frame at a time (``np.cumsum``: the
        additions in order, not pairwise), each noise its standard deviation times the number:
        the draws, products and sums a frame at a time would make (tests/unit/test_sensors.py)."""
        walk, noise = bool(self._acc_rw), bool(self._acc_sd)
        b0, b1, g = self._imu_end
        if not walk and not noise:
            return repeat((b0, b1, g))
        X = self._imu_rng.standard_normal((_IMU_BLOCK, 3 * walk + 3 * noise))
        if walk:
            terms = [np.cumsum(np.concatenate(([b], rw * X[:, i])))[1:].tolist()
                     for i, (b, rw) in enumerate(((b0, self._acc_rw), (b1, self._acc_rw), (g, self._gyr_rw)))]
            self._imu_end = (terms[0][-1], terms[1][-1], terms[2][-1])
        else:
            terms = [repeat(b0), repeat(b1), repeat(g)]
        if noise:
            j = 3 * walk
            terms += [(sd * X[:, j + i]).tolist() for i, sd in enumerate((self._acc_sd, self._acc_sd, self._gyr_sd))]
        return zip(*terms)

    def imu(self, fx: float, fz: float, thd: float) -> ImuSample:
        """The next frame's IMU sample (``sample`` takes it among the frame's others)."""
        t = self._imu_now = self._imu_next()
        if self._acc_sd:
            b0, b1, g, e0, e1, e2 = t
            return ImuSample(fx + b0 + e0, fz + b1 + e1, thd + g + e2)
        b0, b1, g = t
        return ImuSample(fx + b0, fz + b1, thd + g)

    def sample(self, t_us: int, x: float, z: float, xd: float, zd: float, fx: float, fz: float, thd: float
               ) -> tuple[ImuSample, BaroSample | None, GpsFix | None]:
        """The frame's IMU sample, and a barometer sample and a delivered GPS fix when due."""
        k = self._frame
        self._frame = k + 1
        imu = self.imu(fx, fz, thd)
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
