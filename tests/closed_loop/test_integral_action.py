"""paper-main (the ground station's mission among the obstacles, EKF in the loop) in a steady
headwind: the integral sliding surfaces hold the pitch on its command at cruise, where the paper's
surfaces leave the wind's bias inside the boundary layers (docs/paper.md, "Reproducing the paper")."""
import math

import harness
import parallel

WIND = ("wind.intensity=0", "wind.steady_x_mps=-1.5")   # a steady 1.5 m/s headwind, no gusts


def cruise_pitch_bias(params: tuple = ()) -> tuple[float, float]:
    """Mean ``th - th_d`` (rad) over the mission while flying faster than 1.5 m/s, and the RMS
    position error (m) over the mission."""
    f = harness.fly("paper-main", 0, None, sets=WIND, params=params, controller="full", record_every=5,
                    ground_station=True)          # uploaded, armed and started as tandem fly does
    assert not f.sim.crashed
    mission = [r for r in f.records if r["mode"] == "MISSION" and r["ctl"] is not None]
    cruise = [r["truth"][2] - r["ctl"].th_d_rad for r in mission if abs(r["truth"][3]) > 1.5]
    assert len(cruise) > 250                     # more than 5 s at cruise
    err = [math.hypot(r["truth"][0] - r["ref"][0], r["truth"][1] - r["ref"][1]) for r in mission]
    return sum(cruise) / len(cruise), math.sqrt(sum(e * e for e in err) / len(err))


# the paper's law, same flight: eqs. 19-20 with Table II's lam 2, no integral, started at 0.5x
# (started at the nominal model, as paper-main now is, it hits the second obstacle at 36.4 s)
PAPER = ("CTL_INT=0", "CTL_LAM_X=2", "CTL_LAM_Z=2", "CTL_INIT_SCALE=0.5")


def test_full_holds_the_pitch_at_cruise_in_a_steady_wind():
    with parallel.pool() as pool:                # the two flights side by side
        full, paper = pool.submit(cruise_pitch_bias), pool.submit(cruise_pitch_bias, PAPER)
        (bias, rms), (paper_bias, paper_rms) = full.result(), paper.result()
    assert abs(bias) < 0.01, bias
    # (0.085 rad on the straight legs before the planner; 0.04 rad on the planned legs, which cruise
    # less of the time above 1.5 m/s)
    assert abs(paper_bias) > max(0.02, 3 * abs(bias)), (paper_bias, bias)
    assert rms < 0.7 * paper_rms, (rms, paper_rms)
