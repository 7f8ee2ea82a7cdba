"""Flight logs: every channel round-trips and validates, a SIGKILL leaves a readable log,
metrics against synthetic logs with known answers, figures drawn."""
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from autopilot.log.flight_log import SCHEMAS as AP_SCHEMAS
from gcs_tools import analysis
from gcs_tools.fly import fly
from gcs_tools.logs import Log
from simulator.log import SCHEMAS as SIM_SCHEMAS

STEP = str(Path(__file__).parent.parent / "data" / "step.toml")


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    s = fly(STEP, seed=2, out=str(d), sets=["scenario.duration_s=12", "wind.intensity=1",
                                        "plant_change=[{t_s = 11.0, c_t = 0.95}]",
                                        "fence.circles=[{x_m = 8.0, z_m = 6.0, radius_m = 1.0}]"])
    assert s["problems"] == []
    return s


def test_every_channel_round_trips_and_validates_against_its_schema(step_run):
    for key, declared in (("autopilot", AP_SCHEMAS), ("simulator", SIM_SCHEMAS)):
        with open(step_run["logs"][key], "rb") as fh:
            reader = make_reader(fh)           # the stock reader: a clean stop wrote summary and index
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count > 0
            seen, validators = {}, {}
            for schema, channel, message in reader.iter_messages():
                assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
                if channel.topic not in validators:      # the schema checked once a channel, as validate() does
                    sch = json.loads(schema.data)
                    assert sch == declared[channel.topic]
                    cls = jsonschema.validators.validator_for(sch)
                    cls.check_schema(sch)
                    validators[channel.topic] = (schema.data, cls(sch))
                data, validator = validators[channel.topic]
                assert schema.data == data                  # one schema a channel
                validator.validate(json.loads(message.data))
                seen[channel.topic] = seen.get(channel.topic, 0) + 1
        # /autopilot/plan carries the planner's legs: this flight has no mission (see
        # tests/closed_loop/test_planned_mission.py, which validates it on paper-main)
        expected = set(declared) - {"/autopilot/plan"}
        assert set(seen) == expected, (key, expected ^ set(seen))
        meta = {m.name: m.metadata for m in make_reader(open(step_run["logs"][key], "rb")).iter_metadata()}
        assert meta["run"]["wall_clock_start"] and meta["run"]["scenario"] == "step" and meta["run"]["seed"] == "2"
        assert meta["run"]["version"]
    # the project's own reader gives the same messages
    ap = Log(step_run["logs"]["autopilot"])
    assert ap.complete and len(ap.get("/autopilot/estimate")) == len(ap.times_ns["/autopilot/estimate"])
    # every event twice: its text for Foxglove (foxglove.Log), typed for tools (tandem.Event)
    evs = ap.get("/autopilot/events")
    assert [e["text"] for e in evs] == [r["message"] for r in ap.get("/autopilot/log")]
    assert {"armed", "mode_change"} <= {e["kind"] for e in evs}
    assert all(e["fields"].keys() == {"from", "to"} for e in evs if e["kind"] == "mode_change")


def test_scene_shows_the_scenario_obstacles(step_run):
    scene = Log(step_run["logs"]["simulator"]).get("/sim/scene")
    assert len(scene) == 1
    (cyl,) = scene[0]["entities"][0]["cylinders"]
    assert cyl["pose"]["position"] == {"x": 8.0, "y": 0.0, "z": 6.0} and cyl["size"]["x"] == 2.0


def test_foxglove_pose_matches_the_truth(step_run):
    sim = Log(step_run["logs"]["simulator"])
    truth, pose = sim.get("/sim/truth"), sim.get("/sim/pose")
    assert len(truth) == len(pose) > 100
    for t, p in zip(truth[::50], pose[::50]):
        assert p["translation"] == {"x": t["x_m"], "y": 0.0, "z": t["z_m"]}
        assert 2 * math.atan2(-p["rotation"]["y"], p["rotation"]["w"]) == pytest.approx(t["th_rad"], abs=2e-7)  # microradians


def test_analyze_and_figures(step_run, tmp_path):
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "analyze", str(Path(step_run["logs"]["autopilot"]).parent),
                        "--json", "--plots", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout.strip().splitlines()[-1])
    assert s["rms_position_error_m"] == pytest.approx(step_run["rms_position_error_m"])
    assert s["ekf"]["rms_error"]["x_m"] < 0.3 and s["ekf"]["nis"]["gps"]["count"] > 50
    assert 0.0 <= s["saturation"]["commanded_saturation_fraction"] <= 1.0
    assert [l["mode"] for l in s["legs"]][:3] == ["STANDBY", "TAKEOFF", "HOLD"]
    for f in s["plots"]:
        data = Path(f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert {Path(f).name for f in s["plots"]} == {"path.png", "errors.png", "pitch.png", "thrust.png", "estimates.png"}
    assert all(Path(f).exists() for f in step_run["plots"])         # fly drew them too
    c = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "compare", str(Path(step_run["logs"]["autopilot"]).parent),
                        str(Path(step_run["logs"]["autopilot"]).parent), "--plots", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert c.returncode == 0 and c.stdout.count("| full |") == 2 and (tmp_path / "compare.png").exists()


def test_a_sigkilled_autopilot_leaves_a_log_that_reads_to_about_a_second_before(tmp_path):
    sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", "paper-appendix-robust", "--port", "0",
                            "--timeout-s", "1", "--log", str(tmp_path / "sim.mcap")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    port = sim.stdout.readline().split()[4].rsplit(":", 1)[1]
    ap = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{port}", "--scenario",
                           "paper-appendix-robust", "--log", str(tmp_path / "autopilot.mcap")],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    log = tmp_path / "autopilot.mcap"
    deadline = time.monotonic() + 60
    while (not log.exists() or log.stat().st_size < 200_000) and time.monotonic() < deadline:
        time.sleep(0.1)                                    # in flight, several chunks written
    time.sleep(0.5)
    ap.send_signal(signal.SIGKILL)
    ap.wait(10)
    assert sim.wait(30) == 3                               # the simulator notices the silence
    with open(tmp_path / "autopilot.mcap", "rb") as fh:    # no summary: the stock reader gives up
        with pytest.raises(Exception):
            list(make_reader(fh).iter_messages())
    run = analysis.open_run([str(tmp_path)])
    assert not run.ap.complete and run.sim.complete
    refs = run.ap.get("/autopilot/reference")
    assert refs, (log.stat().st_size, {k: len(v) for k, v in run.ap.topics.items()})
    t_ap = refs[-1]["t_s"]
    t_sim = max(e["t_s"] for e in run.sim.get("/sim/link"))
    assert t_sim > 5.0 and t_ap >= t_sim - 2.0             # one flushed chunk a simulated second
    s = analysis.analyze(run)
    assert s["rms_position_error_m"] is not None and s["logs_complete"]["autopilot"] is False


def _synthetic(tmp_path) -> analysis.Run:
    """Two logs written by hand: the error is 0.3 m before the change at 10 s and 0.1 m after."""
    def writer(path, topics, meta):
        fh = open(path, "wb")
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        ch = {t: w.register_channel(t, "json", w.register_schema(t, "jsonschema", b"{}")) for t in topics}
        w.add_metadata("run", meta)
        return fh, w, ch

    def put(w, ch, topic, t, rec):
        w.add_message(ch[topic], int(t * 1e9), json.dumps(rec).encode(), int(t * 1e9))

    fh, w, ch = writer(tmp_path / "autopilot.mcap", ["/autopilot/reference", "/autopilot/truth", "/autopilot/control",
                                                     "/autopilot/estimate", "/autopilot/innovation", "/autopilot/log",
                                                     "/autopilot/events"],
                       {"program": "tandem-autopilot", "controller": "full", "feedback": "truth"})
    for k in range(0, 2001):
        t = k * 0.01
        e = 0.3 if t < 10.0 else 0.1
        put(w, ch, "/autopilot/reference", t, {"t_s": t, "mode": "REFERENCE", "armed": True, "x_d_m": 1.0, "z_d_m": 5.0})
        put(w, ch, "/autopilot/truth", t, {"t_s": t, "x_m": 1.0 + e, "z_m": 5.0, "th_rad": 0.02, "xd_mps": 0, "zd_mps": 0})
        put(w, ch, "/autopilot/control", t, {"t_s": t, "u_L": 0.3, "u_R": 0.3, "saturated": k % 4 == 0, "th_d_rad": 0.0,
                                             "a_hat_out": [5.0, 1.5], "a_hat_in": [0.4, -7.0]})
        put(w, ch, "/autopilot/estimate", t, {"t_s": t, "x": [1.0 + e + 0.05, 5.0, 0.02, 0, 0, 0, 0, 0], "initialised": True})
        if k % 10 == 0:
            put(w, ch, "/autopilot/innovation", t, {"t_s": t, "sensor": "baro", "y": [0.1], "nis": 1.0 if k % 20 else 6.0,
                                                    "gate": 10.8, "accepted": True})
    for t, text, kind, fields in ((2.0, "mode HOLD -> MISSION", "mode_change", {"from": "HOLD", "to": "MISSION"}),
                                  (6.0, "mission item 0 reached", "item_reached", {"seq": 0}),
                                  (15.0, "mission item 1 reached", "item_reached", {"seq": 1})):
        put(w, ch, "/autopilot/log", t, {"timestamp": {"sec": int(t), "nsec": 0}, "level": 2, "message": text,
                                         "name": "autopilot", "file": "", "line": 0})
        put(w, ch, "/autopilot/events", t, {"t_s": t, "kind": kind, "text": text, "fields": fields})
    w.finish()
    fh.close()
    fh, w, ch = writer(tmp_path / "sim.mcap", ["/sim/plant", "/sim/events", "/sim/truth"], {"program": "tandem-sim"})
    plant = {"m_kg": 3.0, "m_p_kg": 2.0, "l_p_m": 0.4, "c_t": 1.0, "c_d_kg_per_m": 1.57, "g_mps2": 9.81,
             "I_yy_kgm2": 0.41375, "T_max_N": 80.0}
    put(w, ch, "/sim/plant", 0.0, {"t_s": 0.0, **plant})
    put(w, ch, "/sim/events", 10.0, {"event": "plant_change", "t_s": 10.0})
    put(w, ch, "/sim/plant", 10.0, {"t_s": 10.0, **plant, "c_t": 0.5})
    w.finish()
    fh.close()
    return analysis.open_run([str(tmp_path)])


def test_metrics_against_a_synthetic_run_with_known_answers(tmp_path):
    s = analysis.analyze(_synthetic(tmp_path))
    before, after = s["phases"]
    assert before["rms_position_error_m"] == pytest.approx(0.3) and after["rms_position_error_m"] == pytest.approx(0.1)
    assert before["t_end_s"] == 10.0 and after["max_position_error_m"] == pytest.approx(0.1)
    assert s["rms_position_error_m"] == pytest.approx(math.sqrt((1000 * 0.09 + 1001 * 0.01) / 2001))
    assert s["reconvergence"] == [{"t_change_s": 10.0, "reconverged_after_s": 0.0}]
    (m0, m1) = s["mission_items"]
    assert (m0["seq"], m0["t_s"], m0["leg_s"]) == (0, 6.0, 4.0) and m0["rms_position_error_m"] == pytest.approx(0.3)
    assert (m1["seq"], m1["leg_s"]) == (1, 9.0) and m1["max_position_error_m"] == pytest.approx(0.3)
    assert s["pitch"]["rms_pitch_error_rad"] == pytest.approx(0.02)
    assert s["saturation"]["commanded_saturation_fraction"] == pytest.approx(501 / 2001)
    assert s["ekf"]["rms_error"]["x_m"] == pytest.approx(0.05)
    nis = s["ekf"]["nis"]["baro"]
    assert nis["count"] == 201 and nis["fraction_inside_95"] == pytest.approx(100 / 201)   # 6.0 is outside
    est = s["estimates_per_phase"]
    assert est[0]["a_out_true"] == pytest.approx([5.0, 1.57]) and est[1]["a_out_true"] == pytest.approx([10.0, 3.14])
    assert est[1]["a_out_rel_error"][0] == pytest.approx(-0.5)


def test_open_run_says_what_is_missing(tmp_path):
    with pytest.raises(analysis.RunError, match="no such log file"):
        analysis.open_run([str(tmp_path)])
