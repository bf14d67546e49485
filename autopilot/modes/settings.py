"""Parameters of the flight modes and failsafes, under the PX4 names that ground tools read and
write (MAVSDK reads MIS_TAKEOFF_ALT and RTL_RETURN_ALT; QGC reads MPC_XY_VEL_MAX; PX4 users
know the failsafe names). Semantics follow PX4 where the name is PX4's; defaults suit this
small vehicle (PX4's are for larger multicopters) and say so where they differ.
"""

from __future__ import annotations

from autopilot.params import ParamSpec, ParamTable

#: NAV_DLL_ACT values (PX4): what to do when the ground station link is lost.
DLL_DISABLED, DLL_HOLD, DLL_RETURN, DLL_LAND = 0, 1, 2, 3
#: COM_OBL_RC_ACT values used here (PX4 numbering): after offboard setpoints are lost.
OBL_RETURN, OBL_LAND, OBL_HOLD = 3, 4, 5

NAV_PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m",
              "takeoff altitude above home when a takeoff gives none (PX4 default 2.5)"),
    ParamSpec("MPC_TKO_SPEED", 1.0, 0.2, 5.0, "m/s", "climb rate of a takeoff"),
    ParamSpec("MPC_XY_CRUISE", 2.0, 0.2, 10.0, "m/s",
              "horizontal speed of Mission, Return and Hold repositioning (PX4: 5)"),
    ParamSpec("MPC_XY_VEL_MAX", 4.0, 0.5, 12.0, "m/s",
              "largest horizontal speed, also of offboard setpoints (PX4: 12)"),
    ParamSpec("MPC_VEL_MANUAL", 2.0, 0.2, 10.0, "m/s", "horizontal speed at full stick, Position"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 1.5, 0.2, 5.0, "m/s", "largest climb rate (PX4: 3)"),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.0, 0.2, 4.0, "m/s", "largest descent rate (PX4: 1.5)"),
    ParamSpec("MPC_ACC_HOR", 1.5, 0.2, 10.0, "m/s^2", "horizontal acceleration of planned moves"),
    ParamSpec("MPC_ACC_VERT", 1.5, 0.2, 10.0, "m/s^2", "vertical acceleration of planned moves"),
    ParamSpec("MPC_ACC_HOR_MAX", 5.0, 0.5, 15.0, "m/s^2",
              "horizontal acceleration of offboard velocity changes (PX4 default)"),
    ParamSpec("MPC_ACC_UP_MAX", 4.0, 0.5, 15.0, "m/s^2",
              "vertical acceleration of offboard velocity changes, up and down (PX4 default)"),
    ParamSpec("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "deg/s", "yaw rate of planned turns"),
    ParamSpec("MPC_MAN_Y_MAX", 90.0, 5.0, 360.0, "deg/s", "yaw rate at full stick, Position"),
    ParamSpec("MPC_LAND_SPEED", 0.5, 0.1, 2.0, "m/s", "final descent rate of a landing"),
    ParamSpec("MPC_LAND_ALT2", 2.0, 0.2, 20.0, "m",
              "below this height above home a landing slows to MPC_LAND_SPEED"),
    ParamSpec("NAV_ACC_RAD", 0.3, 0.05, 20.0, "m", "waypoint acceptance radius (PX4: 10)"),
    ParamSpec("NAV_LOITER_RAD", 2.0, 0.5, 100.0, "m", "loiter radius when an item gives none"),
    ParamSpec("RTL_RETURN_ALT", 5.0, 0.5, 150.0, "m", "Return climbs to this height above home"),
    ParamSpec("RTL_LAND_DELAY", 0.0, 0.0, 300.0, "s", "hover over home this long, then land"),
    ParamSpec("COM_DISARM_LAND", 2.0, 0.0, 20.0, "s", "auto-disarm this long after landing"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, 0.0, 60.0, "s",
              "auto-disarm when armed on the ground without taking off this long"),
    ParamSpec("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s",
              "ground-station heartbeat silence that counts as link loss (x speed factor)"),
    ParamSpec("NAV_DLL_ACT", DLL_RETURN, 0, 3, "",
              "link-loss action: 0 none, 1 Hold, 2 Return, 3 Land (PX4 default 0)", integer=True),
    ParamSpec("COM_OF_LOSS_T", 1.0, 0.1, 60.0, "s",
              "offboard setpoint silence that counts as loss (x speed factor)"),
    ParamSpec("COM_OBL_RC_ACT", OBL_LAND, 3, 5, "",
              "offboard-loss action after the hold: 3 Return, 4 Land, 5 Hold", integer=True),
    ParamSpec("COM_FAIL_ACT_T", 5.0, 0.0, 30.0, "s",
              "a failsafe holds this long before its action (x speed factor)"),
)


def nav_params() -> ParamTable:
    """A fresh table of the flight-mode parameters with their defaults."""
    return ParamTable(NAV_PARAM_SPECS)
