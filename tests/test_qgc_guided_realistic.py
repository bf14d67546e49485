"""A QGroundControl-style guided flight with a fold, in the realistic world, over real UDP.

pymavlink plays QGC (system 255, component 190) against ``morphquad sitl --world realistic
--gains robust --speed max``: QGC's connect sequence (heartbeat, AUTOPILOT_VERSION, the whole
parameter list, the mission, fence and rally downloads), waiting until SYS_STATUS's pre-arm bit
says ready (the EKF converged), QGC's takeoff (AMSL altitude) then arm, "Go to location"
(COMMAND_INT MAV_CMD_DO_REPOSITION in MAV_FRAME_GLOBAL), the fold custom action to O and back
to X, a hold, Land as QGC sets it (the SET_MODE message) and the auto-disarm.

Where the vehicle is, is judged twice: by what QGC shows (the EKF's GLOBAL_POSITION_INT), which
the controller brings to the target (to 1 m; measured 0.45 m in O), and by the truth
(SIM_STATE, asked for as a ground station would), which differs from it by the estimate's
error: the simulated GNSS error is a 1 m (per horizontal axis, 12 s correlation) Gauss-Markov
process the EKF cannot remove (README: RMS 0.9 / 0.7 m in the square), so the truth is held to
3.5 m of the target horizontally (3.5 sigma of a 1 m Rayleigh radius: exceeded with probability
0.2 %; measured 0.97 m), the goto being 8 m long so that a vehicle that stayed put fails.
Vertically the barometer's 0.3 m RMS: 1.5 m (measured 0.13 m).
Every wait is bounded in wall time and judged on the vehicle's telemetry (simulated time)."""

from __future__ import annotations

import math
import time

import pytest
from _sitl_process import sitl
from pymavlink import mavutil
from test_sitl_pymavlink import WALL_TIMEOUT, Client  # sets MAVLINK20 before pymavlink

from autopilot.frames import TangentPlane
from autopilot.wire import (
    CONFIG_BY_NAME,
    DEFAULT_HOME,
    MAV_CMD_FOLD,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_MAIN_AUTO,
    px4_custom_mode,
)

pytestmark = pytest.mark.slow  # a vehicle process: about 10 s of wall time at --speed max

M = mavutil.mavlink
NAN = math.nan
TAKEOFF_M = 3.0  #: above home
GOTO_EN_M = (6.0, 5.3)  #: east, north of home: 8 m away
HOLD_S = 3.0  #: simulated seconds held in O
#: the estimate (what QGC shows) to the target, arrived and all through the hold in O: it
#: jumps with the 5 Hz GNSS fixes and the tracking error grows in O (measured: 0.45 m)
SHOWN_TOL_M = 1.0
TRUTH_TOL_H_M = 3.5  #: the truth to the target, horizontally (module docstring)
TRUTH_TOL_V_M = 1.5


class Qgc(Client):
    """The test's ground station: the pymavlink client, also keeping the latest truth and
    every crash report it sees."""

    def __init__(self, port: int) -> None:
        super().__init__(port)
        self.crashes: list[str] = []

    def recv(self, types, timeout: float = 1.0):  # noqa: ANN001, ANN201 (pymavlink's)
        wanted = [types] if isinstance(types, str) else list(types)
        msg = super().recv([*wanted, "SIM_STATE", "STATUSTEXT"], timeout)
        if msg is not None and msg.get_type() == "STATUSTEXT" and msg.text.startswith("Crash"):
            self.crashes.append(msg.text)
        return msg if msg is None or msg.get_type() in wanted else None

    def shown_en(self) -> tuple[float, float, float]:
        """East, north [m] of home and height [m] over it of what QGC shows."""
        g = self.last["GLOBAL_POSITION_INT"]
        east, north, _ = PLANE.to_local(g.lat / 1e7, g.lon / 1e7, 0.0)
        return east, north, g.relative_alt / 1000.0

    def truth_en(self) -> tuple[float, float, float]:
        """East, north [m] of home and height [m] over it of the plant (SIM_STATE)."""
        s = self.last["SIM_STATE"]
        east, north, up = PLANE.to_local(s.lat_int / 1e7, s.lon_int / 1e7, s.alt)
        return east, north, up


PLANE = TangentPlane(*DEFAULT_HOME)


def _connect_as_qgc(c: Qgc) -> None:
    """QGC's initial connect: AUTOPILOT_VERSION, every parameter, the three plan downloads."""
    assert (c.hb.type, c.hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert c.ack(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == \
        M.MAV_RESULT_ACCEPTED
    caps = c.wait("AUTOPILOT_VERSION").capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT and caps & \
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    c.conn.mav.param_request_list_send(c.sysid, 0)
    got, count = set(), None
    end = time.monotonic() + WALL_TIMEOUT
    while time.monotonic() < end and (count is None or len(got) < count):
        m = c.recv("PARAM_VALUE", timeout=1.0)
        if m is not None:
            got.add(m.param_index)
            count = m.param_count
    assert count is not None and got == set(range(count))
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                         M.MAV_MISSION_TYPE_RALLY):
        c.conn.mav.mission_request_list_send(c.sysid, 1, mission_type)
        assert c.wait("MISSION_COUNT", lambda m, t=mission_type: m.mission_type == t).count == 0
    # the truth, as a ground station asks for it (the API link streams it by default)
    assert c.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SIM_STATE, 100_000).result == \
        M.MAV_RESULT_ACCEPTED


def _fold(c: Qgc, name: str) -> None:
    """The custom action of the configuration, and its arms as reported."""
    cfg = CONFIG_BY_NAME[name]
    assert c.ack(MAV_CMD_FOLD, cfg.id, final=False).result == M.MAV_RESULT_IN_PROGRESS
    assert c.wait("COMMAND_ACK", lambda m: m.command == MAV_CMD_FOLD
                  and m.result != M.MAV_RESULT_IN_PROGRESS).result == M.MAV_RESULT_ACCEPTED
    c.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "FOLD_CFG" and m.value == cfg.id)
    arms = c.wait("ACTUATOR_OUTPUT_STATUS").actuator[4:8]
    assert arms == pytest.approx(cfg.sigma, abs=0.05)  # the potentiometers: 0.2 deg noise


def test_qgc_guided_flight_with_a_fold_to_o_and_back_in_the_realistic_world() -> None:
    with sitl("--world", "realistic", "--gains", "robust") as s:
        c = Qgc(s.gcs)
        try:
            _connect_as_qgc(c)
            c.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health
                   & M.MAV_SYS_STATUS_PREARM_CHECK)  # QGC's "Ready To Fly": the EKF converged
            c.wait("SIM_STATE")
            home_amsl = c.wait("GLOBAL_POSITION_INT").alt / 1000.0 - \
                c.last["GLOBAL_POSITION_INT"].relative_alt / 1000.0
            # QGC's takeoff: p1 -1, position NaN, altitude AMSL; then it arms
            assert c.ack(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN,
                         home_amsl + TAKEOFF_M).result == M.MAV_RESULT_ACCEPTED
            assert c.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            loiter = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == loiter
                   and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            start = c.truth_en()
            # "Go to location": COMMAND_INT, MAV_FRAME_GLOBAL, x/y degE7, z the current AMSL
            lat, lon, _ = PLANE.to_global(*GOTO_EN_M, 0.0)
            alt = c.wait("GLOBAL_POSITION_INT").alt / 1000.0
            c.conn.mav.command_int_send(c.sysid, 1, M.MAV_FRAME_GLOBAL,
                                        M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
                                        M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                                        round(lat * 1e7), round(lon * 1e7), alt)
            assert c.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_REPOSITION
                          ).result == M.MAV_RESULT_ACCEPTED
            c.wait("GLOBAL_POSITION_INT", lambda m: math.dist(c.shown_en()[:2], GOTO_EN_M)
                   < SHOWN_TOL_M and math.hypot(m.vx, m.vy) < 20)  # cm/s: settled there
            _fold(c, "O")
            c.wait("SIM_STATE")
            held_from = c.last["SIM_STATE"]
            worst_shown = worst_truth_h = worst_truth_v = 0.0
            t0 = c.wait("GLOBAL_POSITION_INT").time_boot_ms
            while c.wait("GLOBAL_POSITION_INT").time_boot_ms - t0 < HOLD_S * 1000:
                east, north, up = c.shown_en()
                worst_shown = max(worst_shown, math.dist((east, north), GOTO_EN_M))
                te, tn, tu = c.truth_en()
                worst_truth_h = max(worst_truth_h, math.dist((te, tn), GOTO_EN_M))
                worst_truth_v = max(worst_truth_v, abs(tu - TAKEOFF_M))
            assert c.last["SIM_STATE"] is not held_from  # the truth kept coming
            assert worst_shown < SHOWN_TOL_M, worst_shown
            assert worst_truth_h < TRUTH_TOL_H_M and worst_truth_v < TRUTH_TOL_V_M, (
                worst_truth_h, worst_truth_v)
            assert math.dist(c.truth_en()[:2], start[:2]) > 8.0 - TRUTH_TOL_H_M  # it went
            _fold(c, "X")
            # Land as QGC sets a mode with a PX4 identity: the SET_MODE message, no ACK
            land = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND)
            c.conn.mav.set_mode_send(c.sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, land)
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == land)
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                   and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            assert c.wait("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
            c.wait("SIM_STATE")
            assert abs(c.truth_en()[2]) < 0.3  # on the ground, truly
            assert c.crashes == []
        finally:
            c.close()
    assert "stopped (signal 15)" in s.output()
