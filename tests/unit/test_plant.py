"""The plant of eq. 2 (signs of docs/conventions.md), rotor lag, thrust limits, ground, RK4."""
import math

import pytest

from simulator import plant
from simulator.scenario import load
from simulator.session import Simulation

TABLE_I = plant.PlantParams(l_m=0.5, m_kg=3.0, m_p_kg=2.0, l_p_m=0.4, c_t=1.0, c_d_kg_per_m=1.57,
                            tau_s=0.05, T_max_N=80.0, g_mps2=9.81)
AFTER = plant.PlantParams(l_m=0.5, m_kg=3.0, m_p_kg=1.0, l_p_m=0.3, c_t=0.92, c_d_kg_per_m=1.57,
                          tau_s=0.05, T_max_N=80.0, g_mps2=9.81)


def fly(p, s, u_left, u_right, seconds, h=0.001, ground=False):
    d = plant.derive(p)
    TcL, TcR = plant.commanded_thrust_N(u_left, d), plant.commanded_thrust_N(u_right, d)
    for _ in range(int(round(seconds / h))):
        s, _ = plant.step_frame(s, TcL, TcR, 0.0, 0.0, d, h, 1, ground)
    return s


def test_inertia_of_table_I_and_after_the_change():
    assert TABLE_I.I_yy_kgm2 == pytest.approx(0.414, abs=5e-4)
    assert AFTER.I_yy_kgm2 == pytest.approx(0.184, abs=5e-4)


def test_hover_equilibrium_at_mass_g_over_2_ct():
    for p in (TABLE_I, AFTER):
        T = p.mass_kg * p.g_mps2 / (2.0 * p.c_t)       # commanded thrust per rotor
        u = T / p.T_max_N
        hover = p.hover_thrust_per_rotor_N()
        s = fly(p, (0.0, 10.0, 0.0, 0.0, 0.0, 0.0, hover, hover), u, u, 5.0)
        assert abs(s[1] - 10.0) < 1e-9 and abs(s[4]) < 1e-9 and abs(s[0]) < 1e-12 and abs(s[2]) < 1e-12
        # and 1 % more thrust climbs
        s = fly(p, (0.0, 10.0, 0.0, 0.0, 0.0, 0.0, hover, hover), 1.01 * u, 1.01 * u, 1.0)
        assert s[4] > 0.05


def test_terminal_velocity_in_free_fall():
    s = fly(TABLE_I, (0.0, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 20.0)
    v_t = math.sqrt(TABLE_I.mass_kg * TABLE_I.g_mps2 / TABLE_I.c_d_kg_per_m)
    assert s[4] == pytest.approx(-v_t, rel=1e-6)
    # the same drag law on x: a vehicle thrown forward slows as 1/(1 + c_d v0 t/m)
    d = plant.derive(plant.PlantParams(**{**TABLE_I.__dict__, "g_mps2": 1e-9}))
    s = (0.0, 1000.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(2000):
        s = plant.rk4_step(s, 0.0, 0.0, 0.0, 0.0, d, 0.001)
    assert s[3] == pytest.approx(10.0 / (1.0 + TABLE_I.c_d_kg_per_m * 10.0 * 2.0 / TABLE_I.mass_kg), rel=1e-6)


def test_signs_of_pitch_moment_and_horizontal_acceleration():
    d = plant.derive(TABLE_I)
    hover = TABLE_I.hover_thrust_per_rotor_N()
    # front rotor (L) stronger: nose-up pitch acceleration, M = (T_L - T_R) l/2 > 0
    k = plant.derivatives((0, 10, 0, 0, 0, 0, hover + 1.0, hover - 1.0), 0, 0, 0, 0, d)
    assert k[5] == pytest.approx((2.0 * 0.25) / TABLE_I.I_yy_kgm2)
    # nose-up pitch tilts thrust backwards: xdd = -F sin(th)/(m+m_p) < 0
    k = plant.derivatives((0, 10, 0.1, 0, 0, 0, hover, hover), 0, 0, 0, 0, d)
    assert k[3] == pytest.approx(-2 * hover * math.sin(0.1) / TABLE_I.mass_kg)
    assert k[3] < 0
    # the payload moment m_p l_p g sin(th) pushes the way the vehicle leans
    k = plant.derivatives((0, 10, 0.1, 0, 0, 0, hover, hover), 0, 0, 0, 0, d)
    assert k[5] == pytest.approx(2.0 * 0.4 * 9.81 * math.sin(0.1) / TABLE_I.I_yy_kgm2)
    # wind force adds to thrust along body up, wind moment adds to M
    k0 = plant.derivatives((0, 10, 0, 0, 0, 0, hover, hover), 0, 0, 0, 0, d)
    k1 = plant.derivatives((0, 10, 0, 0, 0, 0, hover, hover), 0, 0, 5.0, 0.5, d)
    assert k1[4] - k0[4] == pytest.approx(5.0 / TABLE_I.mass_kg)
    assert k1[5] - k0[5] == pytest.approx(0.5 / TABLE_I.I_yy_kgm2)


def test_accelerometer_reads_specific_force_in_frd():
    d = plant.derive(TABLE_I)
    hover = TABLE_I.hover_thrust_per_rotor_N()
    fx, fz = plant.specific_force_body((0, 10, 0, 0, 0, 0, hover, hover), 0.0, d)
    assert fx == pytest.approx(0.0, abs=1e-12) and fz == pytest.approx(-9.81)
    # in free fall the accelerometer reads zero; at rest on the ground it reads -g
    assert plant.specific_force_body((0, 10, 0, 0, 0, 0, 0, 0), 0.0, d) == pytest.approx((0.0, 0.0))
    assert plant.specific_force_body((0, 0, 0, 0, 0, 0, 0, 0), 0.0, d) == pytest.approx((0.0, -9.81))
    # pitched with thrust only: the reading is along body -z, whatever the pitch
    fx, fz = plant.specific_force_body((0, 10, 0.3, 0, 0, 0, hover, hover), 0.0, d)
    assert fx == pytest.approx(0.0, abs=1e-12) and fz == pytest.approx(-2 * hover / TABLE_I.mass_kg)


def test_rotor_step_reaches_63_percent_at_tau():
    d = plant.derive(TABLE_I)
    s = (0.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    Tc = plant.commanded_thrust_N(0.5, d)
    h = 0.001
    n_tau = int(round(TABLE_I.tau_s / h))
    s, _ = plant.step_frame(s, Tc, Tc, 0.0, 0.0, d, h, n_tau, False)
    assert s[6] / Tc == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)
    assert s[7] == s[6]


def test_thrust_is_bounded_to_zero_and_T_max_and_scaled_by_c_t():
    d = plant.derive(TABLE_I)
    assert plant.commanded_thrust_N(1.0, d) == 80.0
    assert plant.commanded_thrust_N(-0.3, d) == 0.0
    d2 = plant.derive(plant.PlantParams(**{**TABLE_I.__dict__, "c_t": 1.5}))
    assert plant.commanded_thrust_N(1.0, d2) == 80.0          # c_t > 1 cannot exceed T_max
    assert plant.commanded_thrust_N(0.5, plant.derive(AFTER)) == pytest.approx(0.92 * 40.0)
    s = fly(TABLE_I, (0, 100, 0, 0, 0, 0, 0, 0), 1.0, 1.0, 2.0)
    assert s[6] <= 80.0 and s[6] == pytest.approx(80.0, rel=1e-6)


def test_rk4_written_out_matches_the_textbook_form():
    d = plant.derive(TABLE_I)
    s = (0.3, 10.0, 0.2, 1.0, -0.5, 0.3, 24.5, 20.5)
    a = plant.rk4_step(s, 30.0, 10.0, 2.0, 0.5, d, 0.01)
    b = plant.rk4_step_reference(s, 30.0, 10.0, 2.0, 0.5, d, 0.01)
    assert max(abs(x - y) for x, y in zip(a, b)) < 1e-12


def test_rk4_is_fourth_order():
    d = plant.derive(TABLE_I)
    # velocities keep their sign over the run: |v| v is not smooth through v = 0
    s0 = (0.0, 10.0, 0.3, 5.0, 2.0, 0.5, 40.0, 30.0)

    def run(h):
        s = s0
        for _ in range(int(round(0.25 / h))):
            s = plant.rk4_step(s, 45.0, 35.0, 3.0, 0.2, d, h)
        return s

    ref = run(0.25 / 4096)
    errs = [max(abs(a - b) for a, b in zip(run(h), ref)) for h in (0.25 / 16, 0.25 / 32, 0.25 / 64)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert ref[3] > 0.0 and ref[4] > 0.0
    assert all(3.7 < o < 4.3 for o in orders), (errs, orders)


def test_ground_holds_the_vehicle_and_a_hard_landing_is_a_crash():
    sc = load("hover", ["initial.z_m=0.0"])
    sim = Simulation(sc, 0)
    for _ in range(250):
        sim.advance(0.1, 0.1)            # less than hover: stays on the ground
    assert sim.state[1] == 0.0 and sim.state[4] == 0.0 and not sim.events
    # dropped from 2 m: 4.7 m/s at impact with drag, a crash; from 0.1 m: a touchdown
    for z0, kind in ((2.0, "crash"), (0.1, "touchdown")):
        sim = Simulation(load("hover", [f"initial.z_m={z0}", "initial.T_L_N=0.0", "initial.T_R_N=0.0"]), 0)
        for _ in range(500):
            sim.advance(0.0, 0.0)
        assert sim.state[1] == 0.0
        ev = [e for e in sim.events if e["event"] in ("crash", "touchdown")]
        assert ev and ev[0]["event"] == kind
        v_t2 = sim.params.mass_kg * 9.81 / sim.params.c_d_kg_per_m   # speed after a fall of z0 with drag
        assert ev[0]["speed_mps"] == pytest.approx(math.sqrt(v_t2 * (1 - math.exp(-2 * 9.81 * z0 / v_t2))), rel=0.02)
        assert sim.crashed == (kind == "crash")


def test_liftoff_needs_more_than_weight():
    sim = Simulation(load("hover"), 0)
    u = 1.05 * sim.params.hover_thrust_per_rotor_N() / sim.params.T_max_N
    for _ in range(500):
        sim.advance(u, u)
    assert sim.state[1] > 0.05 and sim.state[4] > 0.0


def test_plant_change_applies_at_its_time_and_recomputes_inertia():
    sc = load("paper-appendix", ["plant_change=[{t_s = 0.1, m_p_kg = 1.0, l_p_m = 0.3, c_t = 0.92}]",
                                 "wind.intensity=0"])
    sim = Simulation(sc, 0)
    u = 0.4
    for _ in range(24):
        sim.advance(u, u)
    assert sim.params.m_p_kg == 2.0 and sim.t_us == 96_000
    sim.advance(u, u)                                   # t = 0.1 s
    assert sim.params.m_p_kg == 1.0 and sim.params.c_t == 0.92
    assert sim.params.I_yy_kgm2 == pytest.approx(0.184, abs=5e-4)
    ev = [e for e in sim.events if e["event"] == "plant_change"]
    assert len(ev) == 1 and ev[0]["t_s"] == pytest.approx(0.1) and ev[0]["I_yy_kgm2"] == pytest.approx(0.18375)
    # and the rotors now settle at c_t = 0.92 of their command
    for _ in range(250):
        sim.advance(u, u)
    assert sim.state[6] == pytest.approx(0.92 * u * 80.0, rel=1e-6)


def test_frame_sensed_is_the_thrusts_the_frame_and_the_specific_force_to_the_last_bit():
    """plant.frame_sensed (the session's one call a frame among no obstacles) against the three
    calls it fuses: commanded_thrust_N of each command, step_frame, specific_force_body of the new
    state under the next frame's wind force; out-of-range commands, the ground and touch-downs in."""
    import numpy as np
    rng = np.random.default_rng(21)
    d = plant.derive(TABLE_I, 0.3, -0.1)
    for i in range(3000):
        s = tuple(float(v) for v in rng.standard_normal(8) * (5, 0.05, 1.0, 4, 4, 3, 15, 15) + (0, 0.02, 0, 0, -1, 0, 25, 25))
        if i % 7 == 0:
            s = (s[0], 0.0) + s[2:]
        u_L, u_R = (float(v) for v in rng.uniform(-0.3, 1.3, 2))
        if i % 11 == 0:
            u_L, u_R = -0.0, 1.0
        F_W, M_W, F_W1 = (float(v) for v in rng.standard_normal(3) * (3, 0.5, 3))
        ground = i % 5 != 0
        st, impact = plant.step_frame(s, plant.commanded_thrust_N(u_L, d), plant.commanded_thrust_N(u_R, d),
                                      F_W, M_W, d, 0.001, 4, ground)
        want = st + (impact,) + plant.specific_force_body(st, F_W1, d)
        got = plant.frame_sensed(s, u_L, u_R, F_W, M_W, F_W1, d, 0.001, 4, ground)
        assert [x.hex() for x in got[0] + got[1:]] == [x.hex() for x in want], i
