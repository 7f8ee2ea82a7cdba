"""``gcs_tools.lockstep.fly_summary`` gives the figures ``tandem fly --json`` gives: the same flight,
flown once by the real ground station over UDP against the two processes and once in one process,
leaves the same logs record for record and the same summary, number for number. paper-main
(parameters, fence and mission over MAVLink, armed and started at the ready tick), shortened, for a
peer on a plant other than the scenario's, without its plant change."""
from mcap.reader import make_reader

from gcs_tools.fly import fly
from gcs_tools.lockstep import fly_summary

FIGURES = ("rms_position_error_m", "max_position_error_m", "phases", "parameter_estimates", "crashed",
           "sim_time_s", "controller", "scenario", "seed")


def _records(path, topics) -> list:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(topics=topics)]


def test_fly_summary_is_what_tandem_fly_reports(tmp_path):
    sets = ["plant.m_p_kg=3", "plant.c_t=0.8", "plant_change=[]", "scenario.duration_s=25"]
    want = fly("paper-main", controller="pid", seed=1, out=str(tmp_path / "fly"), sets=sets, plots=False)
    got = fly_summary("paper-main", 1, controller="pid", sets=tuple(sets), keep_logs=str(tmp_path / "here"))
    assert not want["problems"]
    assert {k: got[k] for k in FIGURES} == {k: want[k] for k in FIGURES}
    assert got["ground_station"]["reached"] == want["ground_station"]["reached"] != []
    assert got["ground_station"]["uploaded"] == want["ground_station"]["uploaded"] == {"fence": 3, "rally": 0, "mission": 5}
    for name, topics in (("sim.mcap", ["/sim/truth", "/sim/events"]),
                         ("autopilot.mcap", ["/autopilot/truth", "/autopilot/control", "/autopilot/reference"])):
        a, b = _records(tmp_path / "fly" / name, topics), _records(tmp_path / "here" / name, topics)
        assert len(a) > 1000 and a == b, name
