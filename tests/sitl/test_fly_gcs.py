"""`tandem fly` as a ground station: the scenario's parameters, fence and mission go over MAVLink
(before the simulator's clock starts), the vehicle is armed and started over MAVLink, and the
flight is followed to landing. Also the scenario-to-items conversion, and the autopilot's
ground-station link before the simulator is there."""
import math
import subprocess
import sys

import pytest

from autopilot.commander import mission as MI
from tandem_common.geo import PlaneFrame
from gcs_tools import scenario_plan as SP
from gcs_tools.client import Vehicle, local_port, mission_download, mission_upload, open_connection
from gcs_tools.fly import FlyError, fly
from gcs_tools.logs import Log
from gcs_tools.missionfile import FENCE, MISSION, Item
from simulator import scenario as scn
from tandem_common.children import stop as stop_children


def _write(tmp_path, text: str, name: str = "s.toml") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


MINI = """
[scenario]
name = "mini-mission"
duration_s = 60.0
[autopilot]
controller = "full"
[autopilot.params]
CTL_LAM_TH = 5.5
NAV_CRUISE_SPEED = 3.0
[mission]
items = [
  { command = "takeoff", z_m = 3.0 },
  { command = "waypoint", x_m = 6.0, z_m = 4.0, acceptance_radius_m = 0.8 },
  { command = "land" },
]
[fence]
circles = [ { x_m = 3.0, z_m = 8.0, radius_m = 1.0, inclusion = false } ]
"""


def test_scenario_items_project_back_onto_the_plane():
    sc = scn.load("paper-main")
    plan = SP.from_scenario(sc)
    h = sc.values["home"]
    frame = PlaneFrame(h["lat_deg"], h["lon_deg"], h["alt_m"], h["heading_deg"])
    want = [(0.0, 5.0), (15.0, 8.0), (30.0, 4.0), (40.0, 6.0), (40.0, 0.0)]   # land: the previous item's x
    assert [it.command for it in plan.mission] == [22, 16, 16, 16, 21]
    for it, (x, z) in zip(plan.mission, want):
        raw = MI.RawItem(0, it.frame, it.command, 0, 1, it.params, it.x, it.y, it.z)
        px, pz, cross = MI.to_plane(raw, frame)
        assert px == pytest.approx(x, abs=1e-6) and pz == pytest.approx(z) and abs(cross) < 1e-6
    assert plan.mission[3].params[0] == 3.0 and plan.mission[1].params[1] == 1.0   # hold, acceptance radius
    assert [it.command for it in plan.lists[FENCE]] == [5004, 5004, 5004]
    assert plan.lists[FENCE][1].params[0] == 2.5
    assert plan.params["CTL_LAM_TH"] == 6.0 and plan.params["CTL_TYPE"] == 0.0
    assert plan.boot_params == {}


def test_scenario_plan_heading_is_a_start_up_parameter(tmp_path):
    sc = scn.load(_write(tmp_path, MINI.replace("CTL_LAM_TH = 5.5", "CTL_LAM_TH = 5.5\nNAV_PLANE_HDG = 90.0")))
    plan = SP.from_scenario(sc)
    assert plan.boot_params == {"NAV_PLANE_HDG": 90.0} and "NAV_PLANE_HDG" not in plan.params
    wp = plan.mission[1]                        # 6 m along heading 90: east of home, same latitude
    assert wp.x == pytest.approx(sc.values["home"]["lat_deg"], abs=1e-9) and wp.y > sc.values["home"]["lon_deg"]


@pytest.mark.parametrize("edit, words", [
    (('command = "land"', 'command = "hover"'), "mission.items[2].command' = 'hover'"),
    (("x_m = 6.0, ", ""), "mission.items[1].x_m' is missing"),
    (("z_m = 4.0,", "z_m = 4.0, speed = 2,"), "mission.items[1].speed' = 2: unknown key"),
    (("radius_m = 1.0", 'radius_m = "big"'), "fence.circles[0].radius_m' = 'big': must be a finite number"),
    (("CTL_LAM_TH = 5.5", 'CTL_LAM_TH = "steep"'), "autopilot.params.CTL_LAM_TH' = 'steep': must be a finite number"),
    (('controller = "full"', 'controller = "fast"'), "autopilot.controller' = 'fast'"),
])
def test_scenario_plan_errors_name_file_key_and_value(tmp_path, edit, words):
    path = _write(tmp_path, MINI.replace(*edit))
    # a bad fence is refused by the simulator's reader already (its obstacles), in the same words
    with pytest.raises((SP.ScenarioPlanError, scn.ScenarioError)) as e:
        SP.from_scenario(scn.load(path))
    assert path in str(e.value) and words in str(e.value)


def test_fly_bad_scenario_is_a_clear_error_before_anything_starts(tmp_path):
    path = _write(tmp_path, MINI.replace('command = "land"', 'command = "hover"'))
    with pytest.raises(FlyError, match=r"mission.items\[2\].command"):
        fly(path, out=str(tmp_path / "run"), plots=False)
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", path, "--out", str(tmp_path / "run2")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "mission.items[2].command' = 'hover'" in r.stderr and "Traceback" not in r.stderr


def test_fly_parameter_out_of_range_is_refused_by_the_vehicle_naming_file_key_and_value(tmp_path):
    # the ground station checks only that parameters are numbers (it does not import the autopilot);
    # the autopilot checks names and ranges of the scenario it is started with, before anything flies
    path = _write(tmp_path, MINI.replace("CTL_LAM_TH = 5.5", "CTL_LAM_TH = -1.0"))
    plan = SP.from_scenario(scn.load(path))
    assert plan.params["CTL_LAM_TH"] == -1.0
    with pytest.raises(FlyError) as e:
        fly(path, out=str(tmp_path / "run"), plots=False, timeout_s=60)
    msg = str(e.value)
    assert path in msg and "autopilot.params.CTL_LAM_TH' = -1.0: out of range [2, 20] 1/s" in msg


def test_fly_refused_mission_names_the_vehicle_s_reason(tmp_path):
    path = _write(tmp_path, MINI.replace("x_m = 6.0, z_m = 4.0", "x_m = 6.0, z_m = 4000.0"))
    with pytest.raises(FlyError) as e:
        fly(path, out=str(tmp_path / "run"), plots=False, timeout_s=60)
    assert "refused the mission" in str(e.value) and "invalid param7/z" in str(e.value)
    assert "altitude 4000.0 m" in str(e.value)


def test_fly_uploads_arms_starts_follows_and_lands(tmp_path):
    s = fly(_write(tmp_path, MINI), out=str(tmp_path / "run"), plots=False, timeout_s=120)
    assert s["problems"] == [] and not s["crashed"], s
    g = s["ground_station"]
    assert g["start"] == "ground station" and g["uploaded"] == {"fence": 1, "rally": 0, "mission": 3}
    # CTL_TYPE, CTL_LAM_TH, NAV_CRUISE_SPEED, and the ground station's COM_END_DISARM, COM_RDY_HOLD_S
    assert g["params_set"] == 5
    assert g["reached"] == [0, 1, 2] and g["landed"]
    assert s["sim_time_s"] < 60.0                    # the vehicle ended the session when it disarmed
    assert s["exit_codes"] == {"simulator": 0, "autopilot": 0}
    ap = Log(s["logs"]["autopilot"])
    first = ap.get("/autopilot/params")[0]["params"]  # in force when the clock started
    assert first["CTL_LAM_TH"] == 5.5 and first["NAV_CRUISE_SPEED"] == 3.0
    assert ap.metadata["params"]["CTL_LAM_TH"] == "6.0"   # the start-up value, before the ground station
    msgs = [r["message"] for r in ap.get("/autopilot/log")]
    assert "armed" in msgs and "landed" in msgs
    assert (tmp_path / "run" / "mission.waypoints").read_text().startswith("QGC WPL 110")


def test_unattended_scenario_is_not_armed_by_the_ground_station(tmp_path):
    s = fly("hover", out=str(tmp_path / "run"), plots=False, sets=["scenario.duration_s=8"])
    assert s["problems"] == [] and s["ground_station"]["start"] == "scenario"
    assert s["sim_time_s"] == pytest.approx(8.0)


def test_ground_station_link_works_before_the_simulator_starts(tmp_path):
    """Parameters and missions can be set while the autopilot waits for its simulator; the
    heartbeat says BOOT and arming is refused with the reason."""
    conn = open_connection("udpin:127.0.0.1:0")
    ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", "127.0.0.1:9", "--scenario", "ground",
                           "--gcs", f"127.0.0.1:{local_port(conn)}", "--wait-s", "30"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        v = Vehicle(conn=conn, timeout_s=20, alive=lambda: ap.poll() is None)
        hb = v.recv(["HEARTBEAT"], 5)
        assert hb is not None and hb.system_status == 1          # MAV_STATE_BOOT
        ok, now, _ = v.param_set("NAV_CRUISE_SPEED", 2.5)
        assert ok and now == 2.5
        ok, now, why = v.param_set("NAV_PLANE_HDG", 45.0)
        assert not ok and now == 0.0 and "start-up" in why
        items = [Item(3, 22, (0, 0, 0, math.nan), 47.397742, 8.545594, 4.0)]
        assert mission_upload(v, items, MISSION)[0] == 0
        assert [it.command for it in mission_download(v, MISSION)] == [22]
        result, words = v.arm()
        assert result != 0 and "waiting for the simulator" in words
    finally:
        stop_children(ap, wait_s=10)


def test_a_flight_started_by_the_ground_station_repeats_bit_for_bit(tmp_path):
    """The clock waits for the ground station when the vehicle becomes ready (COM_RDY_HOLD_S), and
    the vehicle ends the session at the frame it disarms (COM_END_DISARM): twice the same flight."""
    path = _write(tmp_path, MINI)
    runs = [fly(path, seed=3, out=str(tmp_path / f"run{i}"), plots=False, timeout_s=120) for i in (0, 1)]
    assert all(r["problems"] == [] and r["ground_station"]["landed"] for r in runs)
    assert runs[0]["sim_time_s"] == runs[1]["sim_time_s"]
    for log, channels in (("autopilot", ("/autopilot/truth", "/autopilot/control", "/autopilot/log")),
                          ("simulator", ("/sim/truth", "/sim/events"))):
        a, b = (Log(r["logs"][log]) for r in runs)
        for ch in channels:
            ra, rb = (_flight_records(x.get(ch)) for x in (a, b))
            assert ra and ra == rb, (ch, [m for m in ra if m not in rb][:3], [m for m in rb if m not in ra][:3])


# The autopilot's word that the simulator's frames stopped for SIM_QUIET_S of wall time, and that
# they came back (autopilot/app.py, SensorWatch), is about the wall clock by design: on a loaded
# machine a lockstep simulator can pause that long between two frames. It changes the status
# only, never the flight (the truth and control channels are compared whole).
_WALL_CLOCK_EVENTS = ("sensor fault: no frame for ", "sensor frames back after ")


def _flight_records(records):
    return [r for r in records if not str(r.get("message", "")).startswith(_WALL_CLOCK_EVENTS)]
