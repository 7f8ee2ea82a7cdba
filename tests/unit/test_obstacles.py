"""Solid obstacles: the plane geometry on exact cases, the rotor arm against the fence's exclusion
shapes (the arm's tip touching while its centre is clear), the simulator's contact (a crash, the
vehicle stopped), the fence reader's errors, and the clearance of a path."""
import math
import random
from pathlib import Path

import pytest

from simulator import plant
from simulator import scenario as scn
from simulator.app import main as sim_main
from simulator.session import Simulation
from tandem_common import obstacles as O
from tandem_common.obstacles import Circle, Obstacles, Polygon

DATA = str(Path(__file__).resolve().parent.parent / "data")
SQUARE = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
# an L: the unit square's notch (1..2, 1..2) cut out of the 2 x 2 square
ELL = ((0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0), (1.0, 2.0), (0.0, 2.0))


def test_point_segment_distance_exact_cases():
    assert O.point_segment_distance(0.0, 1.0, -1.0, 0.0, 1.0, 0.0) == 1.0       # above the middle
    assert O.point_segment_distance(3.0, 0.0, -1.0, 0.0, 1.0, 0.0) == 2.0       # beyond the end B
    assert O.point_segment_distance(-4.0, 4.0, -1.0, 0.0, 1.0, 0.0) == 5.0      # beyond A: 3-4-5
    assert O.point_segment_distance(3.0, 4.0, 0.0, 0.0, 0.0, 0.0) == 5.0        # a segment of length 0
    assert O.point_segment_distance(0.5, 0.0, -1.0, 0.0, 1.0, 0.0) == 0.0       # on it


def test_segment_circle_distance_exact_cases():
    seg = (-1.0, 0.0, 1.0, 0.0)
    assert O.segment_circle_distance(*seg, 0.0, 2.0, 1.0) == 1.0     # circle above the middle
    assert O.segment_circle_distance(*seg, 0.0, 2.0, 2.0) == 0.0     # touching
    assert O.segment_circle_distance(*seg, 0.0, 0.5, 1.0) == 0.0     # crossing
    assert O.segment_circle_distance(*seg, 4.0, 0.0, 1.0) == 2.0     # beyond the end: from B
    assert O.segment_circle_distance(-0.1, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0) == 0.0   # wholly inside


def test_segment_polygon_distance_exact_cases():
    assert O.segment_polygon_distance(2.0, 0.5, 3.0, 0.5, SQUARE) == 1.0          # beside it
    assert O.segment_polygon_distance(-1.0, 0.5, 2.0, 0.5, SQUARE) == 0.0         # through it
    assert O.segment_polygon_distance(0.25, 0.5, 0.75, 0.5, SQUARE) == 0.0        # wholly inside
    assert O.segment_polygon_distance(1.0, 1.0, 2.0, 2.0, SQUARE) == 0.0          # touching a corner
    assert O.segment_polygon_distance(1.0, 0.25, 1.0, 0.75, SQUARE) == 0.0        # lying on an edge
    # the nearest feature is the corner (1, 1) against the segment's middle: x + z = 3
    assert O.segment_polygon_distance(3.0, 0.0, 0.0, 3.0, SQUARE) == pytest.approx(1.0 / math.sqrt(2.0), abs=1e-15)
    # in the L's notch, clear of it, then reaching into it
    assert O.segment_polygon_distance(1.5, 1.5, 1.75, 1.75, ELL) == 0.5
    assert O.segment_polygon_distance(1.5, 1.5, 1.5, 0.5, ELL) == 0.0


def test_signed_point_distances():
    assert O.point_circle_distance(3.0, 4.0, 0.0, 0.0, 2.0) == 3.0
    assert O.point_circle_distance(0.0, 0.0, 0.0, 0.0, 2.0) == -2.0
    assert O.point_polygon_distance(0.5, 0.5, SQUARE) == -0.5
    assert O.point_polygon_distance(0.5, 0.25, SQUARE) == -0.25
    assert O.point_polygon_distance(4.0, 5.0, SQUARE) == 5.0       # 3-4-5 from the corner (1, 1)
    assert O.point_polygon_distance(1.5, 1.5, ELL) == 0.5          # in the notch: outside
    assert O.point_polygon_distance(0.5, 1.5, ELL) == -0.5


def test_the_arm_follows_the_pitch_sign_of_the_conventions():
    # th > 0 is nose-up: the front rotor L (at +x) rises
    assert O.arm_segment(1.0, 2.0, 0.0, 0.25) == (1.25, 2.0, 0.75, 2.0)
    xL, zL, xR, zR = O.arm_segment(0.0, 0.0, math.pi / 6, 0.5)
    assert zL == pytest.approx(0.25) and zR == pytest.approx(-0.25) and xL > 0.0 > xR


@pytest.mark.parametrize("shape", [Circle(1.0, 0.0, 0.5), Polygon(((0.5, -1.0), (2.0, -1.0), (2.0, 1.0), (0.5, 1.0)))])
def test_the_arm_tip_touching_is_contact_while_the_centre_is_clear(shape):
    obs = Obstacles((shape,), ("fence.x[0]",))
    half_l = 0.5
    assert O.point_distance(0.0, 0.0, shape) == 0.5               # the centre: half a metre clear
    assert obs.arm_contact(0.0, 0.0, 0.0, half_l) == 0            # level: the front tip at (0.5, 0) touches
    assert obs.arm_contact(-0.001, 0.0, 0.0, half_l) is None      # a millimetre back: clear
    assert obs.arm_contact(0.0, 0.0, math.pi / 2, half_l) is None  # pitched up 90 degrees: the arm is vertical
    assert obs.arm_contact(0.0, 0.0, 0.0, 0.499) is None          # a shorter arm: clear


def test_the_bounding_box_pre_check_agrees_with_the_plain_check():
    shapes = (Circle(3.0, 5.0, 1.0), Polygon(ELL), Polygon(((6.0, 0.0), (8.0, 0.0), (7.0, 3.0))))
    obs = Obstacles(shapes, ("a", "b", "c"))
    rng = random.Random(4)
    hits = 0
    for _ in range(4000):
        x, z, th = rng.uniform(-2.0, 10.0), rng.uniform(-2.0, 8.0), rng.uniform(-math.pi, math.pi)
        seg = O.arm_segment(x, z, th, 0.4)
        want = next((i for i, s in enumerate(shapes) if O.segment_distance(*seg, s) <= 0.0), None)
        assert obs.arm_contact(x, z, th, 0.4) == want
        hits += want is not None
    assert 200 < hits < 3800          # both answers are exercised


def test_path_clearance():
    obs = Obstacles((Circle(0.0, 0.0, 1.0), Polygon(((5.0, -1.0), (7.0, -1.0), (7.0, 1.0), (5.0, 1.0)))), ("c", "p"))
    assert obs.clearance_m([(-3.0, 2.0), (3.0, 2.0)]) == 1.0             # above the circle, between samples
    assert obs.clearance_m([(-3.0, 0.0), (3.0, 0.0)]) == 0.0             # through it, no sample inside
    assert obs.clearance_m([(-3.0, 0.0), (0.0, 0.0), (3.0, 0.0)]) == -1.0  # a sample at its centre
    assert obs.clearance_m([(6.0, 0.5)]) == -0.5                          # inside the square
    assert obs.clearance_m([]) is None and Obstacles().clearance_m([(0.0, 0.0)]) is None


def test_the_fence_reader_splits_exclusion_from_inclusion():
    sc = scn.load(f"{DATA}/obstacle-drift.toml")
    assert sc.obstacles.names == ("fence.circles[1]", "fence.polygons[0]")
    assert sc.obstacles.shapes[0] == Circle(2.5, 5.0, 0.5)
    excl, incl = O.read_fence(sc.foreign["fence"], sc.path)
    assert excl == sc.obstacles and incl.names == ("fence.circles[0]",)
    assert not scn.load("hover").obstacles


@pytest.mark.parametrize("edit, words", [
    (("radius_m = 0.5", "radius_m = -0.5"), "key 'fence.circles[1].radius_m' = -0.5: out of range [0.001, inf)"),
    (("x_m = 2.5, ", ""), "key 'fence.circles[1].x_m' is missing"),
    (("inclusion = true", 'inclusion = "yes"'), "key 'fence.circles[0].inclusion' = 'yes': must be true or false"),
    (("[-3.0, 10.0]", "[-3.0]"), "key 'fence.polygons[0].vertices[2]' = [-3.0]: expected [x_m, z_m]"),
    (("[-4.0, 0.0], ", ""), "a polygon needs 3 or more vertices"),
    (("z_m = 5.0, radius_m = 0.5", 'z_m = "high", radius_m = 0.5'), "key 'fence.circles[1].z_m' = 'high': must be a finite number"),
])
def test_a_bad_fence_is_a_scenario_error_for_the_simulator(tmp_path, capsys, edit, words):
    from gcs_tools.scenario_plan import ScenarioPlanError, fence_of
    from tandem_common import sections
    text = open(f"{DATA}/obstacle-drift.toml").read()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(*edit, 1))
    with pytest.raises(scn.ScenarioError) as e:
        scn.load(str(bad))
    assert str(bad) in str(e.value) and words in str(e.value)
    gsc = sections.load(str(bad))             # the ground station's fence items: the same validation
    with pytest.raises(ScenarioPlanError) as g:
        fence_of(gsc, sections.home_frame(gsc))
    assert str(g.value) == str(e.value)
    assert sim_main(["--scenario", str(bad), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "scenario error" in err and words in err and "Traceback" not in err


def _drift(overrides=()):
    sim = Simulation(scn.load(f"{DATA}/obstacle-drift.toml", list(overrides)), 0)
    u = sim.params.hover_thrust_per_rotor_N() / sim.params.T_max_N
    xs = []
    while not sim.finished:
        sim.advance(u, u)
        xs.append(sim.state[0])
    return sim, xs


def test_touching_an_obstacle_is_a_crash_and_the_obstacle_stops_the_vehicle():
    sim, xs = _drift()
    crashes = [e for e in sim.events if e["event"] == "crash"]
    assert sim.crashed and len(crashes) == 1                  # leaving the inclusion circle at x = 1 m is not
    c = crashes[0]
    assert c["obstacle"] == "fence.circles[1]" and 1.0 < c["t_s"] < 1.5 and 1.0 < c["speed_mps"] < 1.5
    # stopped where its front rotor met the circle's near side (x = 2 m), its centre 0.25 m short
    assert max(xs) < 1.75 and xs[-1] == pytest.approx(1.75, abs=0.01)
    assert sim.state[3] == 0.0 and sim.state[5] == 0.0 and sim.state[1] == pytest.approx(5.0, abs=1e-9)


def test_without_the_obstacle_the_same_flight_is_bit_for_bit_the_plain_one():
    # a fence far away takes the obstacle code path; away from it the flight is the same floats
    far, xs_far = _drift(["fence.circles=[{x_m = 2.5, z_m = 50.0, radius_m = 0.5}]", "fence.polygons=[]"])
    none, xs_none = _drift(["fence.circles=[]", "fence.polygons=[]"])
    assert far.obstacles and not none.obstacles
    assert xs_far == xs_none and far.state == none.state and not far.crashed and not none.crashed
    assert xs_none[-1] > 3.0                                  # it would have flown through x = 2.5


def test_step_frame_among_a_clear_fence_equals_step_frame():
    d = plant.derive(plant.PlantParams(0.5, 3.0, 2.0, 0.4, 1.0, 1.57, 0.05, 80.0, 9.81))
    s = (0.0, 10.0, 0.05, 1.0, 0.2, 0.0, 24.5, 24.5)
    obs = Obstacles((Circle(0.5, 10.0, 0.1),), ("c",))       # near enough for the full check
    a, impact_a = plant.step_frame(s, 24.6, 24.4, 1.0, 0.1, d, 0.001, 4)
    b, impact_b, contact, clear = plant.step_frame_among(s, 24.6, 24.4, 1.0, 0.1, d, 0.001, 4, True, obs)
    assert a == b and impact_a == impact_b and contact is None and clear
    # a vehicle inside a shape at the start of the frame is free to leave it (the contact is reported)
    inside = Obstacles((Circle(0.0, 10.0, 1.0),), ("c",))
    b, _, contact, clear = plant.step_frame_among(s, 24.6, 24.4, 1.0, 0.1, d, 0.001, 4, True, inside, False)
    assert b == a and contact is not None and contact[0] == 0 and not clear
    # ... while a clear one is stopped where it was, its rotor lags running on
    b, _, contact, clear = plant.step_frame_among(s, 24.6, 24.4, 1.0, 0.1, d, 0.001, 4, True, inside, True)
    assert b[:6] == (0.0, 10.0, 0.05, 0.0, 0.0, 0.0) and b[6:] == a[6:] and contact[0] == 0 and clear


def test_a_flight_that_starts_inside_an_obstacle_crashes_at_once_and_may_leave():
    sim, xs = _drift(["initial.x_m=2.5"])                 # in the circle's centre, drifting on at 2 m/s
    crash = [e for e in sim.events if e["event"] == "crash"]
    assert crash[0]["obstacle"] == "fence.circles[1]" and crash[0]["t_s"] == pytest.approx(0.004)
    assert xs[-1] > 3.5 and len(crash) == 1                # it drifted out of it


def _ev(t_s, kind, **fields):
    return {"t_s": t_s, "kind": kind, "text": kind, "fields": fields}


def test_mission_completed_needs_the_last_item_then_landed_and_disarmed():
    from gcs_tools.analysis import mission_completed
    flown = [_ev(0.5, "armed"), _ev(3.0, "item_reached", seq=0), _ev(9.0, "item_reached", seq=1),
             _ev(15.0, "landed"), _ev(15.0, "item_reached", seq=2), _ev(17.0, "disarmed")]
    assert mission_completed(flown, 3)
    assert not mission_completed(flown[:-1], 3)                     # landed, still armed
    assert not mission_completed(flown, 4)                           # the last item never reached
    assert not mission_completed(flown, 0)                           # no mission
    # landed and disarmed before the last item (an earlier landing, then the item): not completed
    early = [_ev(1.0, "landed"), _ev(2.0, "disarmed"), _ev(5.0, "item_reached", seq=0)]
    assert not mission_completed(early, 1)
