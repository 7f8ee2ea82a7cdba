"""IMU, GPS and barometer models."""
import math

import numpy as np
import pytest

from simulator.scenario import load
from simulator.sensors import isa_pressure_hpa
from tandem_common.geo import PlaneFrame
from simulator.session import Simulation


def _hover_sim(*overrides):
    return Simulation(load("hover", ["initial.z_m=20", *overrides]), seed=1)


def _fly(sim, n):
    u = sim.params.hover_thrust_per_rotor_N() / sim.params.T_max_N
    return [sim.advance(u, u) for _ in range(n)]


def test_noiseless_sensors_read_the_truth():
    sim = _hover_sim("sensors.noiseless=true")
    frames = _fly(sim, 100)
    for f in frames:
        assert f.imu.fx_mps2 == pytest.approx(0.0, abs=1e-9)
        assert f.imu.fz_mps2 == pytest.approx(-9.81, abs=1e-9)
        assert f.imu.gyro_y_radps == 0.0
    baro = [f.baro for f in frames if f.baro]
    assert baro and all(b.alt_m == pytest.approx(508.0) for b in baro)
    gps = [f.gps for f in frames if f.gps]
    assert gps and all(g.alt_m == pytest.approx(508.0) and g.lat_deg == pytest.approx(47.397742) for g in gps)


def test_imu_noise_matches_its_density_and_biases_are_drawn_once():
    sim = _hover_sim("sensors.accel_bias_rw_mps3_rthz=0", "sensors.gyro_bias_rw_radps2_rthz=0")
    frames = _fly(sim, 20000)
    fz = np.array([f.imu.fz_mps2 for f in frames])
    gy = np.array([f.imu.gyro_y_radps for f in frames])
    assert fz.std() == pytest.approx(4e-3 * math.sqrt(250), rel=0.05)
    assert gy.std() == pytest.approx(3.4e-4 * math.sqrt(250), rel=0.05)
    b_acc, b_gyr = sim.sensors.accel_bias_mps2, sim.sensors.gyro_bias_radps
    assert b_acc[1] != 0.0 and b_gyr != 0.0
    assert fz.mean() == pytest.approx(-9.81 + b_acc[1], abs=4 * fz.std() / math.sqrt(len(fz)))
    assert gy.mean() == pytest.approx(b_gyr, abs=4 * gy.std() / math.sqrt(len(gy)))


def test_bias_random_walk_grows_like_sqrt_time():
    sims = [Simulation(load("hover", ["initial.z_m=20"]), seed=s) for s in range(40)]
    start = [s.sensors.gyro_bias_radps for s in sims]
    for s in sims:
        _fly(s, 2500)                      # 10 s
    drift = np.array([s.sensors.gyro_bias_radps - b for s, b in zip(sims, start)])
    assert drift.std() == pytest.approx(3.9e-5 * math.sqrt(10.0), rel=0.35)


def test_gps_is_late_by_its_latency_and_at_its_rate():
    sim = _hover_sim("sensors.gps_latency_s=0.2", "sensors.gps_rate_hz=5")
    got = [(f.t_us, f.gps) for f in _fly(sim, 500) if f.gps]
    assert all(t - g.sample_time_us == 200_000 for t, g in got)
    assert [g.sample_time_us for _, g in got][:3] == [0, 200_000, 400_000]


def test_gps_position_and_velocity_follow_the_heading():
    home = PlaneFrame(47.0, 8.0, 400.0, 90.0)      # the plane's x axis points east
    lat, lon, alt = home.to_global(1000.0, 50.0)
    assert lat == pytest.approx(47.0, abs=1e-9) and alt == 450.0
    assert (lon - 8.0) * math.pi / 180 * 6378137.0 * math.cos(math.radians(47.0)) == pytest.approx(1000.0, rel=1e-9)
    vn, ve, vd = home.vel_to_ned(3.0, 2.0)
    assert vn == pytest.approx(0.0, abs=1e-12) and ve == pytest.approx(3.0) and vd == -2.0
    vn, ve, vd = home.vel_to_ned(3.0, 2.0, 1.0)     # 1 m/s cross-track, to the right of east: south
    assert vn == pytest.approx(-1.0) and ve == pytest.approx(3.0) and vd == -2.0
    north = PlaneFrame(47.0, 8.0, 400.0, 0.0)
    lat, lon, _ = north.to_global(1000.0, 0.0)
    assert lon == 8.0 and (lat - 47.0) * math.pi / 180 * 6378137.0 == pytest.approx(1000.0, rel=1e-9)


def test_barometer_pressure_is_isa():
    assert isa_pressure_hpa(0.0) == pytest.approx(1013.25)
    assert isa_pressure_hpa(1000.0) == pytest.approx(898.75, abs=0.1)
    frames = _fly(_hover_sim(), 500)
    alts = np.array([f.baro.alt_m for f in frames if f.baro])
    assert len(alts) == 100 and alts.std() == pytest.approx(0.1, rel=0.25)
    assert alts.mean() == pytest.approx(508.0, abs=0.05)


def _imu_as_first_written(p, frame_rate_hz, seeds):
    """The IMU model a frame at a time, every number one draw on the IMU's stream (the
    specification ``Sensors``' blocks of IMU terms are held to): a function of the frame's true
    (fx, fz, thd) giving the sample's three values and the biases after the frame."""
    from simulator.sensors import normal_stream
    n = normal_stream(np.random.default_rng(seeds.spawn(3)[0]))
    on = 0.0 if p.noiseless else 1.0
    rt, dt = math.sqrt(frame_rate_hz), 1.0 / frame_rate_hz
    acc_sd, gyr_sd = on * p.accel_noise_density_mps2_rthz * rt, on * p.gyro_noise_density_radps_rthz * rt
    acc_rw, gyr_rw = on * p.accel_bias_rw_mps3_rthz * math.sqrt(dt), on * p.gyro_bias_rw_radps2_rthz * math.sqrt(dt)
    b = [on * p.accel_turn_on_bias_mps2 * n(), on * p.accel_turn_on_bias_mps2 * n(), on * p.gyro_turn_on_bias_radps * n()]

    def frame(fx, fz, thd):
        if acc_rw:
            b[0] += acc_rw * n()
            b[1] += acc_rw * n()
            b[2] += gyr_rw * n()
        if acc_sd:
            return (fx + b[0] + acc_sd * n(), fz + b[1] + acc_sd * n(), thd + b[2] + gyr_sd * n()), tuple(b)
        return (fx + b[0], fz + b[1], thd + b[2]), tuple(b)
    return frame


@pytest.mark.parametrize("overrides", [(), ("sensors.accel_bias_rw_mps3_rthz=0",),
                                       ("sensors.accel_noise_density_mps2_rthz=0",),
                                       ("sensors.accel_bias_rw_mps3_rthz=0", "sensors.accel_noise_density_mps2_rthz=0"),
                                       ("sensors.noiseless=true",)])
def test_the_imu_is_its_model_a_draw_at_a_time_to_the_last_bit(overrides):
    # Sensors makes its IMU terms a block of frames at a time: against the model drawn a number at
    # a time, over three blocks, with the walk or the white noise or both off
    from simulator.sensors import SensorParams, Sensors
    sc = load("hover", ["initial.z_m=20", *overrides])
    p = SensorParams(**sc.values["sensors"])
    home = _hover_sim().home
    a, b = Sensors(p, home, 250, np.random.SeedSequence(4)), Sensors(p, home, 250, np.random.SeedSequence(4))
    ref = _imu_as_first_written(p, 250, np.random.SeedSequence(4))
    rng = np.random.default_rng(3)
    for k in range(5000):
        fx, fz, thd = (float(v) for v in rng.standard_normal(3) * (2, 2, 0.5) + (0, -9.81, 0))
        if k % 101 == 0:
            fx, fz, thd = -0.0, 0.0, -0.0
        imu, _, _ = a.sample(k * 4000, 0.0, 20.0, 0.0, 0.0, fx, fz, thd)
        other = b.imu(fx, fz, thd)
        want, bias = ref(fx, fz, thd)
        for got in (imu, other):
            assert [v.hex() for v in (got.fx_mps2, got.fz_mps2, got.gyro_y_radps)] == [v.hex() for v in want], k
        assert [v.hex() for v in (*a.accel_bias_mps2, a.gyro_bias_radps)] == [v.hex() for v in bias], k
