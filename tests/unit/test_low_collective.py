"""The collective when the outer law asks for less than the rotors can give (``CTL_F_ALIGN``):
below ``CTL_U1_MIN``, ``F_T,d`` is the demand's component along the commanded thrust axis, never
negative. Eq. 27's ``sqrt(u1^2 + u2^2)`` grows again as ``u1`` goes negative: on the appendix
circle a lift gust (and, with ``lam`` 4, the stiffer surface) asked to descend faster than free
fall, got more thrust, up, and the vehicle climbed away (seed 7: 4.97 m, seed 10 crashed)."""
import math
import random

import pytest

from autopilot.control.interface import Reference, VehicleState, hover_reference
from autopilot.control.sliding import SlidingController, sliding_params, thrust_command


def test_above_u1_min_it_is_eqs_26_27_bit_for_bit():
    rng = random.Random(0)
    for _ in range(2000):
        u1_min = rng.choice([0.0, 20.0, rng.uniform(0.0, 40.0)])
        u1 = u1_min + abs(rng.gauss(0.0, 30.0))
        u2 = rng.gauss(0.0, 20.0)
        for align in (False, True):
            assert thrust_command(u1, u2, u1_min, align) == (-math.atan2(u2, u1), math.sqrt(u1 * u1 + u2 * u2))


def test_below_u1_min_the_tilt_is_bounded_and_the_thrust_is_the_component_along_it():
    rng = random.Random(1)
    for _ in range(2000):
        u1_min = rng.uniform(1.0, 40.0)
        u1 = u1_min - abs(rng.gauss(0.0, 40.0)) - 1e-9
        u2 = rng.gauss(0.0, 20.0)
        th, F = thrust_command(u1, u2, u1_min, True)
        th0, F0 = thrust_command(u1, u2, u1_min, False)
        assert th == th0 == -math.atan2(u2, u1_min)
        assert F0 == math.sqrt(u1 * u1 + u2 * u2)                 # eq. 27, without the option
        axis = (-math.sin(th), math.cos(th))                        # thrust direction (x, z) at th
        assert F == pytest.approx(max(0.0, u2 * axis[0] + u1 * axis[1]), abs=1e-9)
        assert 0.0 <= F <= F0 + 1e-12


def test_the_thrust_falls_as_the_demand_to_descend_grows_and_is_continuous_at_u1_min():
    u2, u1_min = 6.0, 20.0
    Fs = [thrust_command(u1, u2, u1_min, True)[1] for u1 in [20.0 - 0.5 * k for k in range(200)]]
    assert all(b <= a for a, b in zip(Fs, Fs[1:]))                 # never more thrust for a lower u1
    assert Fs[-1] == 0.0                                            # at u1 <= -u2^2/u1_min: none
    assert thrust_command(-u2 * u2 / u1_min, u2, u1_min, True)[1] == pytest.approx(0.0, abs=1e-12)
    just_below = thrust_command(u1_min - 1e-9, u2, u1_min, True)[1]
    assert just_below == pytest.approx(math.hypot(u1_min, u2), rel=1e-9)
    # eq. 27 instead: the lower u1, the more thrust
    old = [thrust_command(u1, u2, u1_min, False)[1] for u1 in (0.0, -10.0, -40.0)]
    assert old[0] < old[1] < old[2]


def test_u1_min_zero_and_no_demand_give_no_thrust_not_a_division_by_zero():
    assert thrust_command(-5.0, 0.0, 0.0, True) == (-0.0, 0.0)
    assert thrust_command(-5.0, 3.0, 0.0, True)[1] == pytest.approx(3.0)


def test_the_step_flies_it_and_only_below_u1_min():
    """Far above the reference and climbing: u1 < 0; the step's F_T,d is thrust_command's, and
    the aligned collective is less than eq. 27's. At hover both options fly bit for bit alike."""
    c = SlidingController("full")
    vs = VehicleState(0.0, 18.0, 0.0, 0.0, 4.0, 0.0)
    ref = hover_reference(0.0, 15.0)
    outs = {}
    for align in (False, True):
        p = sliding_params("full", u1_min=20.0, f_align=align, lam_z=4.0, integral=True, lam_I_z=4.0)
        out, _ = c.step(c.init_state(p), vs, ref, p, 0.004)
        assert out.u1 < 0.0
        assert (out.th_d_cmd_rad, out.F_T_d_N) == thrust_command(out.u1, out.u2, 20.0, align)
        outs[align] = out
    assert outs[True].F_T_d_N < outs[False].F_T_d_N
    hover = VehicleState(0.0, 15.0, 0.0, 0.0, 0.0, 0.0)
    a, b = (c.step(c.init_state(p), hover, ref, p, 0.004)[0] for p in
            (sliding_params("full", u1_min=20.0, f_align=f) for f in (False, True)))
    assert a == b and a.u1 > 20.0
