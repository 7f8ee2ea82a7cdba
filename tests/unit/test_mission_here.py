"""Latitude/longitude 0/0 (ArduPilot, MAVProxy) or NaN (PX4) in a take-off, land or loiter item
mean "where the vehicle is when the item starts"; in a waypoint they are refused, and why.

The validation on its own (the flights are in sitl/test_mission_here_flights.py)."""
import math

import pytest


from autopilot.commander import mission as MI  # noqa: E402
from tandem_common.geo import PlaneFrame  # noqa: E402

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
HOME = PlaneFrame(HOME_LAT, HOME_LON, HOME_ALT, 0.0)
HERE_TEXT = "latitude/longitude 0/0 means 'here' only for take-off, land and loiter items"


def lat_of(x_m):
    return HOME.to_global(x_m, 0.0)[0]


def raw(cmd, lat, lon, alt, frame=MI.F_GLOBAL_REL, p1=0.0, seq=0):
    return MI.RawItem(seq, frame, cmd, 0, 1, (p1, 0.0, 0.0, 0.0), lat, lon, alt)


# -- validate_list ----------------------------------------------------------------------------

HERE = [(0.0, 0.0), (math.nan, math.nan), (math.nan, 0.0)]
KINDS = [(MI.NAV_TAKEOFF, 4.0), (MI.NAV_LAND, 0.0), (MI.NAV_LOITER_TIME, 5.0)]


@pytest.mark.parametrize("lat, lon", HERE)
@pytest.mark.parametrize("cmd, alt", KINDS)
@pytest.mark.parametrize("frame, alt_offset", [(MI.F_GLOBAL_REL, 0.0), (MI.F_GLOBAL_REL_INT, 0.0),
                                               (MI.F_GLOBAL, HOME_ALT), (MI.F_GLOBAL_INT, HOME_ALT)])
def test_zero_or_nan_position_means_here_for_takeoff_land_and_loiter(lat, lon, cmd, alt, frame, alt_offset):
    items = MI.validate_list(MI.MISSION, [raw(cmd, lat, lon, alt + alt_offset, frame, p1=2.0)], HOME, 2.0)
    assert len(items) == 1
    assert items[0].x_m is None                        # the commander's "where the vehicle is"
    assert items[0].z_m == pytest.approx(alt)          # the altitude still counts (AMSL or above home)


@pytest.mark.parametrize("lat, lon", HERE)
def test_a_whole_mission_with_here_items_validates(lat, lon):
    raws = [raw(MI.NAV_TAKEOFF, lat, lon, 4.0, seq=0),
            raw(MI.NAV_WAYPOINT, lat_of(6.0), HOME_LON, 4.0, seq=1),
            raw(MI.NAV_LOITER_TIME, lat, lon, 5.0, p1=1.0, seq=2),
            raw(MI.NAV_RTL, lat, lon, 0.0, seq=3),
            raw(MI.NAV_LAND, lat, lon, 0.0, seq=4)]
    items = MI.validate_list(MI.MISSION, raws, HOME, 2.0)
    assert [it.x_m is None for it in items] == [True, False, True, True, True]
    assert items[1].x_m == pytest.approx(6.0)
    assert MI.startable(items, on_ground=True) is None


@pytest.mark.parametrize("lat, lon", HERE)
@pytest.mark.parametrize("frame", [MI.F_GLOBAL_REL, MI.F_GLOBAL_INT])
def test_a_waypoint_at_zero_or_nan_is_refused_and_says_why(lat, lon, frame):
    with pytest.raises(MI.ItemError) as e:
        MI.validate_list(MI.MISSION, [raw(MI.NAV_TAKEOFF, 0.0, 0.0, 4.0, seq=0),
                                      raw(MI.NAV_WAYPOINT, lat, lon, 5.0, frame, seq=1)], HOME, 2.0)
    assert e.value.result == MI.INVALID_PARAM5_X
    assert str(e.value).startswith("item 1: ") and HERE_TEXT in str(e.value)


def test_here_still_needs_a_takeoff_altitude():
    with pytest.raises(MI.ItemError) as e:
        MI.validate_list(MI.MISSION, [raw(MI.NAV_TAKEOFF, 0.0, 0.0, math.nan)], HOME, 2.0)
    assert e.value.result == MI.INVALID_PARAM7 and "no altitude" in str(e.value)
    with pytest.raises(MI.ItemError) as e:
        MI.validate_list(MI.MISSION, [raw(MI.NAV_TAKEOFF, 0.0, 0.0, 0.1)], HOME, 2.0)
    assert "take-off altitude 0.1 m" in str(e.value)


def test_only_both_zero_is_here_and_not_in_local_frames_fences_or_rally_points():
    with pytest.raises(MI.ItemError) as e:           # longitude 0 alone: a real place, far off the plane
        MI.validate_list(MI.MISSION, [raw(MI.NAV_TAKEOFF, HOME_LAT, 0.0, 4.0)], HOME, 2.0)
    assert e.value.result == MI.INVALID_PARAM6_Y and "off the flight plane" in str(e.value)
    local = MI.validate_list(MI.MISSION, [raw(MI.NAV_LAND, 0.0, 0.0, 0.0, MI.F_LOCAL_NED)], HOME, 2.0)
    assert local[0].x_m == 0.0                       # LOCAL_NED 0, 0 is home itself
    with pytest.raises(MI.ItemError, match="off the flight plane"):
        MI.validate_list(MI.RALLY, [raw(MI.RALLY_POINT, 0.0, 0.0, 10.0)], HOME, 2.0)
    with pytest.raises(MI.ItemError, match="off the flight plane"):
        MI.validate_list(MI.FENCE, [MI.RawItem(0, 3, MI.FENCE_CIRCLE_EX, 0, 1, (2.0, 0, 0, 0), 0.0, 0.0, 5.0)],
                         HOME, 2.0)
