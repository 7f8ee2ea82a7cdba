"""paper-main as the ground station flies it: the mission waits on the skids (reference under the
ground) for its first planned leg; the outer law must not learn the ground's reaction meanwhile
(it drove a_hat_out1 from 2.5 to its floor 1.5 there, and the take-off overshot relearning it)."""
import harness


def test_the_outer_estimates_do_not_move_while_the_mission_waits_on_the_ground():
    f = harness.fly("paper-main", 0, 2.3, controller="full", record_every=5, ground_station=True)
    wait = [r for r in f.records if r["mode"] == "MISSION" and r["ctl"] is not None and r["ref"][1] < 0.0]
    assert len(wait) > 50                           # more than a second of waiting
    assert all(r["truth"][1] < 0.01 for r in wait)  # on the skids
    first = wait[0]["ctl"].a_hat_out
    assert first[0] > 2.0                           # 0.5 x the nominal 5 kg / c_t
    assert all(r["ctl"].a_hat_out == first for r in wait)
