"""The paper's scenarios as MAVLink missions, from the same data the offline run flies
(``sitl.scenarios``): waypoints, leg times and the fold points.

The vehicle plans each leg as a rest-to-rest minimum-jerk move whose peak speed is the mission
speed, so a leg of length L flown in T seconds has the speed 1.875 L / T (the peak of the
quintic blend); climbs and descents use the vertical speed parameters the same way. The fold
command (MAV_CMD_USER_1, param1 = configuration id) is an ordinary mission item between the
waypoints. Positions are local ENU metres from home here and become latitude/longitude
(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, as QGroundControl writes them) when uploaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mav

from autopilot.wire import CONFIG_BY_NAME, MAV_CMD_FOLD
from sitl.scenarios import CircleScenario, Scenario, WaypointScenario

#: Peak speed of a rest-to-rest quintic of length L in T seconds, over L / T.
QUINTIC_PEAK = 1.875


@dataclass(frozen=True)
class Item:
    """One mission item; ``x, y, z`` are ENU metres from home (z above home) or NaN."""

    command: int
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    x: float = math.nan
    y: float = math.nan
    z: float = math.nan


@dataclass(frozen=True)
class Mission:
    items: tuple[Item, ...]
    #: Vehicle parameters the flight needs (takeoff climb rate, descent rate).
    params: dict[str, float] = field(default_factory=dict)
    #: The scenario's part of the flight: between the completion of two mission items
    #: (indices; None for the first: from the arming).
    window: tuple[int | None, int] = (None, 0)


def _speed(length: float, duration_s: float) -> float:
    return QUINTIC_PEAK * length / duration_s


def fold(name: str) -> Item:
    return Item(MAV_CMD_FOLD, (float(CONFIG_BY_NAME[name].id), 0.0, 0.0, 0.0))


def change_speed(speed: float) -> Item:
    return Item(mav.MAV_CMD_DO_CHANGE_SPEED, (1.0, speed, -1.0, 0.0))  # ground speed


def waypoint(x: float, y: float, z: float) -> Item:
    return Item(mav.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, math.nan), x, y, z)


def square_mission(scenario: WaypointScenario) -> Mission:
    """Take off (the first leg), fly each leg in its time, fold at each corner, land."""
    first, *legs = scenario.segments
    climb = _speed(first.end[2] - scenario.start[2], first.duration_s)
    items = [Item(mav.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, math.nan), *first.end)]
    config, begin, descent = first.config, first.end, climb
    for leg in legs:
        if leg.config != config:
            items.append(fold(leg.config))
            config = leg.config
        length = math.dist(begin, leg.end)
        horizontal = math.dist(begin[:2], leg.end[:2])
        if horizontal > 0.0:
            items.append(change_speed(_speed(length, leg.duration_s)))
        else:
            descent = _speed(length, leg.duration_s)
        items.append(waypoint(*leg.end))
        begin = leg.end
    last_leg = len(items) - 1
    items.append(Item(mav.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan), *begin[:2], 0.0))
    return Mission(tuple(items), {"MPC_TKO_SPEED": climb, "MPC_Z_VEL_MAX_DN": descent},
                   window=(None, last_leg))


def circle_mission(scenario: CircleScenario) -> Mission:
    """Take off, go to the circle's start, fly its laps as a loiter (counter-clockwise, as
    the scenario), land at home; the scenario's part is the loiter."""
    r, z = scenario.radius, scenario.altitude
    laps = scenario.duration_s / scenario.period_s
    speed = 2.0 * math.pi * r / scenario.period_s
    cruise = _speed(r, 10.0)
    items = [
        Item(mav.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, math.nan), 0.0, 0.0, z),
        change_speed(cruise),
        waypoint(r, 0.0, z),
        change_speed(speed),
        # MAVLink: a positive radius loiters clockwise seen from above; the scenario turns
        # counter-clockwise.
        Item(mav.MAV_CMD_NAV_LOITER_TURNS, (laps, 0.0, -r, 0.0), 0.0, 0.0, z),
        change_speed(cruise),
        Item(mav.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan), 0.0, 0.0, 0.0),
    ]
    loiter = 4
    return Mission(tuple(items), {"MPC_TKO_SPEED": _speed(z, 10.0)},
                   window=(loiter - 1, loiter))


def mission_for(scenario: Scenario) -> Mission:
    if isinstance(scenario, WaypointScenario):
        return square_mission(scenario)
    return circle_mission(scenario)
