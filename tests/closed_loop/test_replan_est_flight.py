"""Replanning with the adaptive loops' estimates in flight (PLN_REPLAN_EST 1): paper-main with a
heavier payload from 16 s on (6 kg, (m+m_p)/c_t 9.8 kg against the nominal 5), in lockstep as
``tandem fly`` flies it. The legs not yet flown are replanned with the estimate, the mission
completes clear of the obstacles, and the replans are in the log with their reason."""
from gcs_tools import lockstep
from gcs_tools.logs import Log
from gcs_tools.plots import planned_legs

HEAVY = ("plant_change=[{t_s = 16.0, m_p_kg = 6.0, l_p_m = 0.3, c_t = 0.92}]",)


def test_a_heavier_payload_is_replanned_with_the_estimate_and_the_mission_completes(tmp_path):
    s = lockstep.fly_summary("paper-main", 0, sets=HEAVY, params=("PLN_REPLAN_EST=1", "CTL_AOUT1_MAX=12"),
                             keep_logs=str(tmp_path))
    assert not s["crashed"]
    assert s["mission_completed"], s["ground_station"]
    assert s["min_obstacle_clearance_m"] > 0.25           # more than half the arm, as without the replans
    ap = Log(str(tmp_path / "autopilot.mcap"))
    plans = [e for e in ap.get("/autopilot/events") if e["kind"] == "plan"]
    starts = [e for e in plans if e["fields"]["state"] == "replan"]
    assert starts and all(e["fields"]["reason"] == "estimate" and e["t_s"] > 16.0 for e in starts)
    assert all(abs(e["fields"]["change"]) > 0.1 for e in starts)
    assert starts[-1]["fields"]["a_out_hat"][0] > 1.5 * 5.0                   # the payload, learned
    done = [e for e in plans if e["fields"]["state"] == "replanned"]
    assert done and all(e["fields"]["reason"] == "estimate" and e["fields"]["leg"] in (3, 4) for e in done)
    assert max(e["fields"]["a_out_used"] for e in done) > 1.5 * 5.0
    # every leg flown is drawn once, the replanned ones with their last plan
    legs = planned_legs(ap)
    assert len(legs) == 4 and legs[3] == done[-1]["fields"]["path_xz"]
