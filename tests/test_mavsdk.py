"""MAVSDK (4.x, in-process C++ core) as a user would fly the vehicle: parameters, arm, take off,
land, against `tandem sitl` over real UDP."""
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402


def test_mavsdk_parameters_arm_takeoff_land(sitl_process):
    _, port = sitl_process
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(m.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        s = m.first_autopilot(10.0)
        assert s is not None and s.is_connected()
        p = Param(s)
        assert p.get_param_float("CTL_LAM_TH") == pytest.approx(6.0)
        p.set_param_float("COM_DISARM_PRFLT", -1.0)       # lockstep-max: simulated time runs fast
        assert p.get_param_float("COM_DISARM_PRFLT") == -1.0
        t, a = Telemetry(s), Action(s)
        a.arm()
        a.set_takeoff_altitude(3.0)
        a.takeoff()
        end = time.monotonic() + 20
        while time.monotonic() < end and not abs(t.position().relative_altitude_m - 3.0) <= 0.3:   # (NaN until the first fix)
            time.sleep(0.1)
        assert abs(t.position().relative_altitude_m - 3.0) <= 0.3
        end = time.monotonic() + 3                        # armed shows in the next 1 Hz HEARTBEAT
        while time.monotonic() < end and not t.armed():
            time.sleep(0.1)
        assert t.armed()
        a.land()
        end = time.monotonic() + 20
        while time.monotonic() < end and t.armed():
            time.sleep(0.1)
        assert not t.armed() and t.position().relative_altitude_m < 0.3
    finally:
        m.destroy()
