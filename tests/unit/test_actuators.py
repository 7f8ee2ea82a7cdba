"""The simulator's rotor commands from ``HIL_ACTUATOR_CONTROLS``: a command in [0, 1] taken as it
is, anything else made safe and counted (NaN and infinities to 0, the rest clamped)."""
import math

from simulator.actuators import MAV_MODE_FLAG_SAFETY_ARMED, RotorCommand


def test_commands_in_range_are_taken_as_they_are_and_the_rest_made_safe_and_counted():
    cases = [(0.3, 0.3, 0, 0), (0.0, 0.0, 0, 0), (-0.0, -0.0, 0, 0), (1.0, 1.0, 0, 0), (1e-300, 1e-300, 0, 0),
             (-1e-300, 0.0, 0, 1), (-0.5, 0.0, 0, 1), (1.0000001, 1.0, 0, 1), (7.0, 1.0, 0, 1),
             (math.nan, 0.0, 1, 0), (math.inf, 0.0, 1, 0), (-math.inf, 0.0, 1, 0)]
    for u, want, non_finite, clamped in cases:
        for side in (0, 1):
            cmd = RotorCommand()
            controls = [0.5, 0.5] + [0.0] * 14
            controls[side] = u
            cmd.set_from(controls, MAV_MODE_FLAG_SAFETY_ARMED)
            got = (cmd.left, cmd.right)[side]
            assert repr(got) == repr(want), (u, side)               # the sign of a zero kept
            assert (cmd.left, cmd.right)[1 - side] == 0.5
            assert (cmd.stats.non_finite, cmd.stats.clamped) == (non_finite, clamped), (u, side)
            assert cmd.armed and cmd.fractions() == (cmd.left, cmd.right)
    cmd = RotorCommand()
    cmd.set_from((0.4, 0.6), 0)
    assert not cmd.armed and cmd.fractions() == (0.0, 0.0) and (cmd.left, cmd.right) == (0.4, 0.6)
