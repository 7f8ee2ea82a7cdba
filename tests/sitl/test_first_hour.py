"""A new user's first hour with `tandem sitl` and the one-shot client commands, over real UDP:
a mission flown with `tandem mission upload`, `arm`, `start`; `start --arm`; several vehicles
side by side; a held port."""
import os
import random
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from gcs_tools.sitl import instance_ports, port_in_use  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

MISSION = str(Path(__file__).parent.parent.parent / "examples" / "mission.waypoints")




def free_instance(count: int = 1) -> int:
    """An instance number N whose ports (and those of N+1 ... N+count-1) are all free."""
    for _ in range(200):
        n = random.randint(100, 249 - count)
        ports = [p for k in range(count) for key, p in instance_ports(n + k).items() if key != "sysid"]
        if not any(port_in_use(h, p) for p in ports for h in ("127.0.0.1", "0.0.0.0")):
            return n
    raise RuntimeError("no free instance")


def tandem(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@contextmanager
def sitl(tmp_path, *args):
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--out",
                          str(tmp_path / f"sitl-{time.monotonic_ns()}"), *map(str, args)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert "ready" in line, line + p.stderr.read()
        p.ready_line = line
        yield p
    finally:
        (p.out, p.err), = stop_children(p, wait_s=30, collect=True)


def _until_landed(port: int, timeout_s: float = 60.0):
    """A listener that sends nothing (not a ground station): (items reached, texts, disarmed)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    reached, texts, disarmed = set(), [], False
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end and not disarmed:
            msg = conn.recv_match(type=["HEARTBEAT", "MISSION_ITEM_REACHED", "STATUSTEXT"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ITEM_REACHED":
                reached.add(msg.seq)
            elif msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif msg.type != mavutil.mavlink.MAV_TYPE_GCS and not msg.base_mode & 128 and reached:
                disarmed = True
    finally:
        conn.close()
    return reached, texts, disarmed


def _texts_until(port: int, text: str, timeout_s: float = 60.0) -> list[str]:
    """Listen (sending nothing) until a STATUSTEXT ``text`` comes: the texts seen."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    texts = []
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end and text not in texts:
            msg = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
            if msg is not None:
                texts.append(msg.text)
    finally:
        conn.close()
    return texts


def test_a_mission_flown_with_the_one_shot_commands_only(tmp_path):
    n = free_instance()
    port = instance_ports(n)["gcs_port"]
    # real time x4: the flight lasts longer in wall time than the vehicle's ground-station timeout
    with sitl(tmp_path, "--speed", "4", "--instance", n) as p:
        r = tandem("param", "get", "COM_GCSL_ACT", "--instance", n)
        assert r.returncode == 0 and r.stdout.split() == ["COM_GCSL_ACT", "0"], r.stdout + r.stderr   # the default
        # with the failsafe on, the one-shot commands must still not look like a ground station that vanished
        for name, value in (("com_gcsl_act", 2), ("COM_DISARM_PRFLT", -1)):    # lower case works, as in MAVProxy
            r = tandem("param", "set", name, value, "--instance", n)
            assert r.returncode == 0, r.stdout + r.stderr
        r = tandem("mission", "upload", MISSION, "--instance", n)
        assert r.returncode == 0 and "mission upload of 4 items: accepted" in r.stdout, r.stdout + r.stderr
        assert f"system id {1 + n}" in r.stderr                    # the client says which vehicle it talks to
        r = tandem("arm", "--instance", n)
        assert r.returncode == 0, r.stdout + r.stderr
        r = tandem("start", "--instance", n)
        assert r.returncode == 0 and "mission start: accepted" in r.stdout, r.stdout + r.stderr
        reached, texts, disarmed = _until_landed(port)
    assert disarmed and reached == {0, 1, 2, 3}, (reached, texts)
    assert not any("ground station lost" in t for t in texts), texts
    status = [line for line in p.out.splitlines() if line.startswith("tandem sitl: t ")]
    assert any("MISSION" in line and "armed" in line and "alt" in line for line in status), p.out


def test_start_arm_and_the_not_armed_refusal_explains_itself(tmp_path):
    n = free_instance()
    with sitl(tmp_path, "--lockstep-max", "--instance", n, "--no-upload"):
        assert tandem("mission", "upload", MISSION, "--instance", n).returncode == 0
        assert tandem("arm", "--instance", n).returncode == 0
        # lockstep-max: the 10 s of COM_DISARM_PRFLT pass in well under a second of wall time on an
        # idle machine; wait for the disarm itself, whatever the load
        assert "disarmed" in _texts_until(instance_ports(n)["gcs_port"], "disarmed")
        r = tandem("start", "--instance", n)
        assert r.returncode == 1
        assert ("mission start refused: not armed — the vehicle disarms itself COM_DISARM_PRFLT = 10 s after arming"
                in r.stdout and "`tandem start --arm`" in r.stdout), r.stdout + r.stderr
        r = tandem("start", "--arm", "--instance", n)
        assert r.returncode == 0 and "arm: accepted" in r.stdout and "mission start: accepted" in r.stdout, \
            r.stdout + r.stderr
        reached, texts, disarmed = _until_landed(instance_ports(n)["gcs_port"])
    # at --lockstep-max the take-off (item 0) can be reached while `tandem start` itself still holds
    # the ground-station port, before this listener hears anything; the items after it come in
    # order, so the last one reached says the take-off was
    assert disarmed and {1, 2, 3} <= reached, (reached, texts)


def test_two_instances_side_by_side_and_a_shared_port(tmp_path):
    n = free_instance(3)
    with sitl(tmp_path, "--lockstep-max", "--instance", n), sitl(tmp_path, "--lockstep-max", "--instance", n + 1) as q:
        assert f"system id {n + 2}" in q.ready_line and str(instance_ports(n + 1)["gcs_port"]) in q.ready_line
        for k in (n, n + 1):
            r = tandem("param", "get", "MAV_SYS_ID", "--instance", k)
            assert r.returncode == 0 and r.stdout.split() == ["MAV_SYS_ID", str(1 + k)], r.stdout + r.stderr
            r = tandem("param", "get", "MAV_SYS_ID", "--connect",
                       f"udpout:127.0.0.1:{instance_ports(k)['vehicle_port']}")    # the vehicle's own port
            assert r.returncode == 0 and r.stdout.split() == ["MAV_SYS_ID", str(1 + k)], r.stdout + r.stderr
        # a third vehicle sending to the first one's ground-station port: two vehicles on one port,
        # the client names both and asks for --sysid
        shared = instance_ports(n)["gcs_port"]
        with sitl(tmp_path, "--lockstep-max", "--instance", n + 2, "--gcs", f"127.0.0.1:{shared}"):
            r = tandem("param", "get", "MAV_SYS_ID", "--instance", n)
            assert r.returncode == 2, r.stdout + r.stderr
            assert "two vehicles" in r.stderr and f"system id {n + 1}" in r.stderr \
                and f"system id {n + 3}" in r.stderr and "--sysid" in r.stderr, r.stderr
            r = tandem("param", "get", "MAV_SYS_ID", "--instance", n, "--sysid", n + 3)
            assert r.returncode == 0 and r.stdout.split() == ["MAV_SYS_ID", str(n + 3)], r.stdout + r.stderr


@pytest.mark.parametrize("which", ["sim_port", "vehicle_port"])
def test_a_held_port_is_named_with_the_way_out(tmp_path, which):
    n = free_instance()
    port = instance_ports(n)[which]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1" if which == "sim_port" else "0.0.0.0", port))
        t0 = time.monotonic()
        r = tandem("sitl", "--instance", n, "--out", tmp_path / "held", timeout=30)
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"UDP port {port}" in r.stderr and "in use" in r.stderr and f"--instance {n + 1}" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 10 and "Traceback" not in r.stderr


# -- runs: exit codes, failed runs, the controller that flew -------------------------------------------

STEP = str(Path(__file__).parent.parent / "data" / "step.toml")
MINI = """
[scenario]
name = "mini-mission"
duration_s = 60.0
[autopilot]
controller = "full"
[mission]
items = [
  { command = "takeoff", z_m = 3.0 },
  { command = "waypoint", x_m = 6.0, z_m = 4.0, acceptance_radius_m = 0.8 },
  { command = "land" },
]
"""


def _fly(*args):
    return tandem("fly", *args, "--no-plots", timeout=180)


def test_fly_exit_codes_usage_crash_incomplete(tmp_path):
    r = _fly("no-such-scenario", "--out", tmp_path / "bad")
    assert r.returncode == 2 and "no such scenario" in r.stderr and "Traceback" not in r.stderr
    r = _fly("hover", "--set", "no_such_section.key=1", "--out", tmp_path / "bad2")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert tandem("fly", "hover", "--no-such-option").returncode == 2
    # every touch-down a crash: exit 3, and 0 with --allow-crash
    crash = ["hover", "--set", "scenario.duration_s=30", "--set", "simulation.crash_speed_mps=0.05"]
    r = _fly(*crash, "--out", tmp_path / "crash")
    assert r.returncode == 3 and "CRASHED" in r.stdout, r.stdout + r.stderr
    r = _fly(*crash, "--allow-crash", "--out", tmp_path / "crash2")
    assert r.returncode == 0 and "CRASHED" in r.stdout, r.stdout + r.stderr
    mini = tmp_path / "mini.toml"
    mini.write_text(MINI)
    r = _fly(mini, "--set", "scenario.duration_s=6", "--out", tmp_path / "short")       # ends before the mission does
    assert r.returncode == 4 and "mission not completed" in r.stdout, r.stdout + r.stderr
    r = _fly(mini, "--out", tmp_path / "whole")
    assert r.returncode == 0, r.stdout + r.stderr
    assert not (tmp_path / "whole" / "FAILED").exists()
    help_text = tandem("fly", "--help").stdout
    assert all(f"  {code}  " in help_text for code in range(5)) and "--allow-crash" in help_text


def test_a_refused_run_stops_promptly_and_analyze_says_why(tmp_path):
    from gcs_tools.fly import FlyError, fly
    path = tmp_path / "refused.toml"
    path.write_text(MINI.replace("x_m = 6.0, z_m = 4.0", "x_m = 6.0, z_m = 4000.0"))
    for k in range(3):                     # the slow stop came now and then: try a few times
        t0 = time.monotonic()
        with pytest.raises(FlyError, match="invalid param7/z"):
            fly(str(path), out=str(tmp_path / f"run{k}"), plots=False, timeout_s=60)
        assert time.monotonic() - t0 < 7.0
        why = (tmp_path / f"run{k}" / "FAILED").read_text()
        assert "refused the mission" in why and "invalid param7/z" in why
    r = tandem("analyze", tmp_path / "run0")
    assert r.returncode == 2 and "this run failed" in r.stderr and "invalid param7/z" in r.stderr, r.stderr


def test_figures_and_compare_name_the_controller_that_flew_and_ground_legs_have_no_rms(tmp_path, monkeypatch):
    from gcs_tools import analysis, plots
    texts = []

    def save(fig, path):                   # keep every title and legend text of the figures drawn
        for ax in fig.axes:
            texts.append(ax.get_title())
            if ax.get_legend() is not None:
                texts.extend(t.get_text() for t in ax.get_legend().get_texts())
        texts.append(fig._suptitle.get_text() if fig._suptitle else "")
        fig.clf()
        return str(path)

    monkeypatch.setattr(plots, "_save", save)
    from gcs_tools.fly import fly
    s = fly(STEP, controller="pid", seed=0, out=str(tmp_path / "pid"), sets=["scenario.duration_s=5"])
    assert s["controller"] == "pid" and s["plots"]
    titles = [t for t in texts if "step /" in t]
    assert titles and all(t.endswith("step / pid") for t in titles), texts
    texts.clear()
    run = analysis.open_run([str(tmp_path / "pid")])
    plots.plot_compare([run], str(tmp_path / "cmp"))
    assert "pid (pid)" in texts, texts
    legs = analysis.analyze(run)["legs"]
    ground = [leg for leg in legs if leg["mode"] in ("STANDBY", "LANDED")]
    assert ground and all(leg["on_ground"] and leg["rms_position_error_m"] is None for leg in ground), legs
    assert any(not leg["on_ground"] and leg["rms_position_error_m"] is not None for leg in legs), legs
    r = tandem("analyze", tmp_path / "pid")
    assert r.returncode == 0 and "step / pid /" in r.stdout
    assert [line for line in r.stdout.splitlines() if "leg STANDBY" in line or "leg LANDED" in line] and all(
        "on the ground" in line for line in r.stdout.splitlines() if "leg STANDBY" in line or "leg LANDED" in line)


# -- benchmarks: a missed target is a failure -------------------------------------------------------

BENCH = Path(__file__).parent.parent.parent / "bench"


def test_bench_mission_upload_prints_progress_and_fails_on_a_missed_target(tmp_path):
    r = subprocess.run([sys.executable, str(BENCH / "mission_upload.py"), "--items", "5", "--repeat", "1",
                        "--targets-s", "0.000001,60"], capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "loopback 1/1: upload" in r.stdout and "MISSED: loopback" in r.stdout and "MISSED: 20 %" not in r.stdout


def test_bench_analyze_fails_on_a_missed_target(tmp_path):
    r = subprocess.run([sys.executable, str(BENCH / "analyze.py"), "--scenario", STEP, "--rates", "50",
                        "--target-analyze-s", "0.001"], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       env=dict(os.environ, TMPDIR=str(tmp_path)))
    assert r.returncode == 1 and "MISSED: tandem analyze with plots" in r.stdout, r.stdout + r.stderr


# -- small things: one mode vocabulary, what the client prints ---------------------------------------

def test_mode_names_are_the_vehicle_s_own():
    from pymavlink.dialects.v20 import common as m

    from gcs_tools.client import MODES, mode_name
    from gcs_tools.fly import _Follow
    from tandem_common import modes as M
    assert mode_name(M.REPORTED[M.STANDBY], armed=False) == "STANDBY"
    assert mode_name(M.REPORTED[M.LANDED], armed=True) == "LANDED"
    for mode in (M.TAKEOFF, M.HOLD, M.MISSION, M.RTL, M.LAND, M.OFFBOARD):
        assert mode_name(M.REPORTED[mode]) == mode
    for name, mode in M.NAMES.items():           # what `tandem mode NAME` sends is what the vehicle reports
        main, sub = MODES[name]
        assert M.requested_mode(M.px4(main, sub)) == mode
    f = _Follow(0)                               # the progress bar of tandem fly
    f.see(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_GENERIC, 0, M.REPORTED[M.STANDBY], 3, 3))
    assert f.note() == "STANDBY"


def test_watch_piped_param_load_and_downloads_say_what_happened(tmp_path):
    n = free_instance()
    with sitl(tmp_path, "--lockstep-max", "--instance", n, "--no-upload"):
        r = tandem("watch", "--seconds", "4", "--instance", n)            # piped: not a terminal
        lines = [line for line in r.stdout.splitlines() if line.strip() and not line.startswith("  ")]
        assert r.returncode == 0 and 2 <= len(lines) <= 6, r.stdout      # about one line a second
        assert all(line.startswith("STANDBY ") and "disarmed" in line for line in lines), r.stdout
        good = tmp_path / "p.params"
        good.write_text("# two parameters\nnav_tko_alt 3.5\nNAV_CRUISE_SPEED,2.5\n")
        r = tandem("param", "load", good, "--instance", n)
        assert r.returncode == 0 and f"{good}: 2 parameters set" in r.stdout, r.stdout + r.stderr
        assert tandem("param", "get", "nav_tko_alt", "--instance", n).stdout.split() == ["NAV_TKO_ALT", "3.5"]
        empty = tmp_path / "empty.params"
        empty.write_text("# nothing\n")
        r = tandem("param", "load", empty, "--instance", n)
        assert r.returncode == 0 and "0 parameters set" in r.stdout and "no 'NAME VALUE' line" in r.stdout
        r = tandem("mission", "download", "--instance", n)
        assert r.returncode == 0 and "the vehicle has no mission items" in r.stdout, r.stdout + r.stderr
        r = tandem("fence", "download", tmp_path / "f.waypoints", "--instance", n)
        assert r.returncode == 0 and "0 items saved" in r.stdout and "no fence items" in r.stdout, r.stdout
        assert tandem("mission", "upload", MISSION, "--instance", n).returncode == 0
        r = tandem("mission", "download", "--instance", n)
        rows = r.stdout.splitlines()
        assert len(rows) == 4 and all(" lat 47.39" in row and " lon 8.54" in row and " alt " in row for row in rows)
        assert " x " not in r.stdout and "p [0, 0.8, 0, 0]" in rows[1], r.stdout
