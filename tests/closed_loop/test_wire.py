"""The in-process lockstep hands each frame and reply across as the messages' unpacked values
(``HilCodec.frame_carried`` / ``actuators_carried``), not as bytes: it flies what the byte path (``wire_bytes=True``: pack, parse)
flies, record for record, byte for byte in both logs (GPS, baro, a plant change and wind in the
flight; tests/sitl/test_harness_equals_sitl.py compares the default path with the two processes)."""
from mcap.reader import make_reader

from closed_loop import harness


def _records(path) -> list:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def test_the_messages_carried_across_fly_what_the_bytes_fly(tmp_path):
    logs = {}
    for wire_bytes in (True, False):
        d = tmp_path / str(wire_bytes)
        d.mkdir()
        f = harness.fly("paper-appendix-robust", 2, 6.0, record_every=1, wire_bytes=wire_bytes,
                        sets=("wind.intensity=1.0", "plant_change=[{t_s = 3.0, m_p_kg = 1.0}]"),
                        truth_log=str(d / "sim.mcap"), autopilot_log=str(d / "autopilot.mcap"))
        logs[wire_bytes] = (f.records, _records(d / "sim.mcap"), _records(d / "autopilot.mcap"),
                            f.autopilot.ekf.counters, f.sim.events)
    assert logs[True][0][-1]["t_s"] > 5.9 and logs[True][4]                  # flown, with the plant change
    assert logs[True][3].gps_accepted > 40 and logs[True][3].baro_accepted > 250
    assert logs[True] == logs[False]


def test_truth_feedback_and_an_odd_log_rate_fly_what_the_bytes_fly(tmp_path):
    """The ground truth goes across in-process only where the autopilot reads it: every frame
    when it flies on it (``feedback="truth"``), and its log's samples at a rate whose period is not
    a whole number of frames (30 Hz: 33,333 us against 4,000 a frame, a sample every 9 frames)."""
    logs = {}
    for wire_bytes in (True, False):
        d = tmp_path / str(wire_bytes)
        d.mkdir()
        f = harness.fly("paper-appendix-robust", 1, 3.0, record_every=1, wire_bytes=wire_bytes, feedback="truth",
                        autopilot_log=str(d / "autopilot.mcap"), autopilot_log_rate_hz=30.0)
        logs[wire_bytes] = (f.records, _records(d / "autopilot.mcap"))
    truth = [r for r in logs[True][1] if r[0] == "/autopilot/truth"]
    assert 80 <= len(truth) <= 90 and logs[True][0][-1]["t_s"] > 2.9
    assert logs[True] == logs[False]


def test_the_summary_from_the_records_kept_is_the_summary_from_the_files(tmp_path):
    """``fly_summary`` summarises the records its logs were written with (kept in memory), not the
    files read back: the same figures to the last bit, from a flight with a mission and a fence."""
    from gcs_tools import analysis
    from gcs_tools.logs import Log
    s = harness.fly_summary("paper-main", 0, duration_s=40.0, skip_s=5.0, keep_logs=str(tmp_path))
    ap, sim = Log(str(tmp_path / "autopilot.mcap")), Log(str(tmp_path / "sim.mcap"))
    want = analysis.summarize(ap, sim)
    assert s["min_obstacle_clearance_m"] is not None and s["phases"]
    assert {k: s[k] for k in want} == want
    sk = analysis.summarize(ap, sim, 5.0)
    assert s["skip"] == {"skip_s": 5.0, **{k: sk[k] for k in ("rms_position_error_m", "max_position_error_m", "phases")}}
