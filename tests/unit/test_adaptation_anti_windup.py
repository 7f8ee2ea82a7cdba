"""Anti-windup of the adaptation (autopilot/control/sliding.py, ``aw_adapt``, CTL_AW_ADAPT): while a
rotor is clamped the estimates' step loses its component that would deepen the clamp (bit 1 the
outer estimates, bit 4 the inner ones), and while ``u1 < u1_min`` the one that would lower ``u1``
(bit 2); the rest of the step adapts as before.

Each case steps the law twice on the same state, the second time with only the estimates updated
(the command filter as in the first step), so that what changes in the demand is the adaptation's
doing. Table IV gains, Table III plant: a_out = (5, 1.57), a_in = (0.414, -7.848)."""

import pytest

from autopilot.control.interface import PlantModel, VehicleState, hover_reference
from autopilot.control.sliding import SlidingController, adaptation_anti_windup, thrust_command

TRUE = PlantModel()
EXACT = dict(a_hat_out0=TRUE.a_out, a_hat_in0=TRUE.a_in, integral=True)
REF = hover_reference(0.0, 10.0)


def twice(vs, **overrides):
    """(first output, second output, state after the first) on ``vs`` with ``overrides``."""
    c = SlidingController("full")
    p = c.default_params().with_(**{**EXACT, **overrides})
    st = c.init_state(p)
    out1, st1 = c.step(st, vs, REF, p, 0.004)
    again = st1._replace(th_f=st.th_f, thd_f=st.thd_f, filt_ready=st.filt_ready)
    out2, _ = c.step(again, vs, REF, p, 0.004)
    return out1, out2, st1


def collective(out, u1_min=0.0):
    return thrust_command(out.u1, out.u2, u1_min, True)[1]


LOW = VehicleState(3.0, -20.0, 0.0, 1.0, -2.0, 0.0)    # 30 m under the reference, sinking: both rotors above T_max


def test_rotors_above_t_max_the_collective_does_not_grow_by_adaptation():
    out1, out2, _ = twice(LOW)
    assert out1.saturated and out1.F_T_d_N / 2 > 80.0
    assert collective(out2) > collective(out1) + 1e-3            # the paper's law winds it up
    out1, out2, st1 = twice(LOW, aw_adapt=1)
    assert out1.saturated
    assert collective(out2) <= collective(out1) + 1e-9           # anti-windup: it does not grow
    # the step is projected, not dropped: the estimates still move (along the clamp)
    assert (st1.a_out1, st1.a_out2) != tuple(TRUE.a_out)


TUMBLE = VehicleState(0.0, 10.0, 1.0, 0.0, 0.0, 5.0)    # pitched up 1 rad and rising at 5 rad/s


def test_left_rotor_below_zero_the_moment_does_not_fall_by_adaptation():
    out1, out2, _ = twice(TUMBLE, gamma_th=20.0)
    assert out1.saturated and out1.F_T_d_N / 2 + out1.M_T_d_Nm / 0.5 < 0.0     # T_L,d < 0: clamped
    assert out2.M_T_d_Nm < out1.M_T_d_Nm - 1e-6                 # the paper's law asks for more of it
    out1, out2, st1 = twice(TUMBLE, gamma_th=20.0, aw_adapt=4)
    assert out2.M_T_d_Nm == pytest.approx(out1.M_T_d_Nm, abs=1e-9)   # anti-windup: no deeper
    # the inner step is along its own regressor, which is the moment's gradient (k_th fixed): the
    # projection stops it whole, but only in this direction (a step that relieves the clamp passes)
    assert (st1.a_in1, st1.a_in2) == pytest.approx(tuple(TRUE.a_in))
    # the outer bits alone leave the inner estimates to the paper's law
    out1, out2, _ = twice(TUMBLE, gamma_th=20.0, aw_adapt=3)
    assert out2.M_T_d_Nm < out1.M_T_d_Nm - 1e-6


GUST = VehicleState(0.3, 10.3, 0.0, 0.0, 3.0, 0.0)      # climbing at 3 m/s: u1 below u1_min = 40 N


def test_below_u1_min_the_outer_adaptation_does_not_lower_u1():
    out1, out2, _ = twice(GUST, u1_min=40.0)
    assert out1.u1 < 40.0 and not out1.saturated
    assert out2.u1 < out1.u1 - 1e-6
    out1, out2, st1 = twice(GUST, u1_min=40.0, aw_adapt=2)
    assert out2.u1 == pytest.approx(out1.u1, abs=1e-9)
    # above u1_min and unclamped, it is the paper's law bit for bit
    near = VehicleState(0.3, 10.2, 0.0, 0.0, 0.0, 0.0)
    a = twice(near)[2]
    b = twice(near, aw_adapt=7)[2]
    assert a == b


def test_the_projection_hand_values():
    """The pure core: the component of the step along the gradient that deepens the clamp goes."""
    Yz, Yx, dM = (10.0, 0.0), (0.0, 1.0), (2.0, 0.5)
    # T_L above T_max, thrust axis straight up (u2 = 0): F rises with Yz . da; da = (0.1, 0.2) -> (0, 0.2)
    a1n, a2n, b1n, b2n = adaptation_anti_windup(5.0, 1.5, 0.4, -7.0, 5.1, 1.7, 0.5, -7.0, 5,
                                                90.0, 50.0, 80.0, 60.0, 0.0, 20.0, Yz, Yx, dM)
    assert (a1n, a2n) == pytest.approx((5.0, 1.7))
    # T_L above T_max: M may not rise; db = (0.1, 0) has dM = 0.2 > 0, projected onto dM . db = 0
    assert dM[0] * (b1n - 0.4) + dM[1] * (b2n + 7.0) == pytest.approx(0.0, abs=1e-12)
    # a step that relieves the clamp passes untouched (the very same floats)
    assert adaptation_anti_windup(5.0, 1.5, 0.4, -7.0, 4.9, 1.5, 0.3, -7.0, 5, 90.0, 50.0, 80.0, 60.0,
                                  0.0, 20.0, Yz, Yx, dM) == (4.9, 1.5, 0.3, -7.0)
    # one rotor above T_max, the other below 0: the collective is left alone, the moment may not rise
    a1n, a2n, b1n, b2n = adaptation_anti_windup(5.0, 1.5, 0.4, -7.0, 5.1, 1.5, 0.5, -7.0, 5,
                                                90.0, -5.0, 80.0, 60.0, 0.0, 20.0, Yz, Yx, dM)
    assert (a1n, a2n) == (5.1, 1.5)
    assert dM[0] * (b1n - 0.4) + dM[1] * (b2n + 7.0) == pytest.approx(0.0, abs=1e-12)
    # nothing clamped and u1 above u1_min: untouched
    assert adaptation_anti_windup(5.0, 1.5, 0.4, -7.0, 5.1, 1.7, 0.5, -7.0, 7, 40.0, 40.0, 80.0, 60.0,
                                  0.0, 20.0, Yz, Yx, dM) == (5.1, 1.7, 0.5, -7.0)
