"""The tracking metric counts the flight only (gcs_tools/analysis.py, docs/paper.md)."""
from gcs_tools.analysis import ON_GROUND_Z_M, in_flight


def test_ground_modes_and_disarmed_samples_are_not_flight():
    assert not in_flight("LANDED", True, 5.0, 5.0)
    assert not in_flight("STANDBY", False, 0.0, 0.0)
    assert not in_flight("MISSION", False, 3.0, 3.0)
    assert in_flight("MISSION", True, 3.0, 3.1)


def test_vehicle_and_reference_both_on_the_ground_is_no_tracking():
    assert not in_flight("MISSION", True, 0.0, -1.0)      # a mission waiting on the skids for its leg
    assert not in_flight("LAND", True, 0.02, -0.3)        # between touch-down and detection
    assert not in_flight("LAND", True, ON_GROUND_Z_M - 0.01, ON_GROUND_Z_M - 0.01)


def test_either_one_in_the_air_counts_in_full():
    assert in_flight("TAKEOFF", True, 0.0, 0.5)           # a slow lift-off
    assert in_flight("MISSION", True, 0.0, 4.0)           # a vehicle fallen while its reference flies
    assert in_flight("LAND", True, 0.8, -0.3)             # a late landing
    assert in_flight("MISSION", True, 0.0, -1.0, ground=False)   # no ground in the scenario: all counts
