"""``morphquad sitl`` as a subprocess, flown by a pymavlink script over UDP: connect, the full
parameter list, arm, takeoff, an offboard square, fold to H and back, land, disarm; a mission
with a fold item flown to the end. Runs at --speed max; every wait is bounded in wall time and
judged on the vehicle's own (simulated) telemetry, never on wall-clock durations."""

from __future__ import annotations

import bisect
import math
import os
import time

import pytest
from _sitl_process import sitl

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from autopilot import frames  # noqa: E402
from autopilot.wire import (  # noqa: E402
    DEFAULT_HOME,
    MAV_CMD_FOLD,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    px4_custom_mode,
)

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

M = mavutil.mavlink
NAN = math.nan
WALL_TIMEOUT = 60.0
#: how near a held or landed position is [m]: the default (realistic) world's wind and
#: turbulence push the vehicle, and LOCAL_POSITION_NED is its GNSS-aided estimate, which walks
#: with the GPS error (RMS about 1 m at rest, README "On-board state estimation"; 0.36 and
#: 0.59 m seen here)
NEAR_M = 1.5


class Client:
    """A pymavlink ground station listening where the vehicle sends (udpin)."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="common")
        hb = self.conn.wait_heartbeat(timeout=WALL_TIMEOUT)
        assert hb is not None, "no heartbeat"
        self.hb = hb
        self.sysid = hb.get_srcSystem()
        self.last: dict[str, object] = {}

    def close(self) -> None:
        self.conn.close()

    def recv(self, types, timeout: float = 1.0):
        msg = self.conn.recv_match(type=types, blocking=True, timeout=timeout)
        if msg is not None:
            self.last[msg.get_type()] = msg
        return msg

    def wait(self, types, pred=lambda m: True, timeout: float = WALL_TIMEOUT, tick=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if tick is not None:
                tick()
            m = self.recv(types, timeout=0.05 if tick else 0.5)
            if m is not None and pred(m):
                return m
        raise AssertionError(f"timed out waiting for {types}")

    def wait_armable(self, tick=None) -> None:
        """Until SYS_STATUS says the pre-arm checks pass (the estimator has converged), as
        QGroundControl waits before it offers to arm."""
        ok = M.MAV_SYS_STATUS_PREARM_CHECK
        self.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & ok, tick=tick)

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)

    def ack(self, command: int, *params: float, final: bool = True, tick=None):
        self.command(command, *params)
        return self.wait("COMMAND_ACK", lambda m: m.command == command and (
            not final or m.result != M.MAV_RESULT_IN_PROGRESS), tick=tick)

    def set_mode(self, main: int, sub: int = 0, tick=None):
        return self.ack(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                        tick=tick)

    def heartbeat_mode(self, tick=None) -> int:
        return self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, tick=tick).custom_mode


def _setpoint(c: Client, n: float, e: float, d: float) -> None:
    c.conn.mav.set_position_target_local_ned_send(0, c.sysid, 1, M.MAV_FRAME_LOCAL_NED, 2552, n, e,
                                                  d, 0, 0, 0, 0, 0, 0, 0.0, 0)


def test_connect_params_arm_takeoff_offboard_square_fold_land() -> None:
    with sitl() as s:
        c = Client(s.gcs)
        try:
            hb = c.hb
            assert (hb.type, hb.autopilot, hb.get_srcComponent()) == (2, 12, 1)
            assert c.sysid == 1
            # the whole parameter list
            c.conn.mav.param_request_list_send(c.sysid, 0)
            got = {}
            count = None
            end = time.monotonic() + WALL_TIMEOUT
            while time.monotonic() < end and (count is None or len(got) < count):
                m = c.recv("PARAM_VALUE", timeout=1.0)
                if m is not None:
                    got[m.param_index] = m.param_id
                    count = m.param_count
            assert count is not None and sorted(got) == list(range(count))
            assert {"MIS_TAKEOFF_ALT", "SYS_AUTOSTART", "CTL_KAP_X", "MORPH_TIME"} <= set(
                got.values())
            # takeoff (MAVSDK style: NaN altitude = MIS_TAKEOFF_ALT), arm
            assert c.ack(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN).result == 0
            c.wait_armable()
            assert c.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
            c.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2300)
            loiter = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
            c.wait("HEARTBEAT", lambda m: m.custom_mode == loiter and m.base_mode & 128)

            # offboard square at 2.5 m: stream, switch, fly the corners
            here = [0.0, 0.0, -2.5]

            def stream() -> None:
                _setpoint(c, *here)

            for _ in range(5):
                stream()
            assert c.set_mode(PX4_MAIN_OFFBOARD, tick=stream).result == 0
            for n, e in ((0.0, 2.0), (2.0, 2.0), (2.0, 0.0), (0.0, 0.0)):
                here[:] = [n, e, -2.5]
                c.wait("LOCAL_POSITION_NED", lambda m, n=n, e=e: math.hypot(m.x - n, m.y - e)
                       < 0.15 and abs(m.vx) + abs(m.vy) < 0.1, tick=stream)
            # fold to H and back to X while holding the last corner
            ack = c.ack(MAV_CMD_FOLD, 4, 0, final=False, tick=stream)
            assert ack.result == M.MAV_RESULT_IN_PROGRESS
            ack = c.wait("COMMAND_ACK", lambda m: m.command == MAV_CMD_FOLD and m.result !=
                         M.MAV_RESULT_IN_PROGRESS, tick=stream)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            c.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "FOLD_CFG" and m.value == 4,
                   tick=stream)
            aos = c.wait("ACTUATOR_OUTPUT_STATUS", tick=stream)
            assert aos.actuator[4] == pytest.approx(math.pi / 2, abs=0.05)
            assert c.ack(MAV_CMD_FOLD, 1, 0.5, tick=stream).result == M.MAV_RESULT_ACCEPTED
            c.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "FOLD_CFG" and m.value == 1,
                   tick=stream)
            pos = c.wait("LOCAL_POSITION_NED", tick=stream)
            assert math.hypot(pos.x, pos.y) < NEAR_M and pos.z == pytest.approx(-2.5, abs=0.3)
            # land and disarm by itself
            assert c.ack(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN).result == 0
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not m.base_mode & 128)
            state = c.wait("EXTENDED_SYS_STATE")
            assert state.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        finally:
            c.close()
    assert "stopped (signal 15)" in s.output()


def _upload(c: Client, items: list) -> int:
    c.conn.mav.mission_count_send(c.sysid, 1, len(items), 0)
    end = time.monotonic() + WALL_TIMEOUT
    while time.monotonic() < end:
        m = c.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=1.0)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        assert m.get_type() == "MISSION_REQUEST_INT"
        c.conn.mav.send(items[m.seq])
    raise AssertionError("upload timed out")


def test_mission_with_a_fold_item_flown_to_the_end() -> None:
    with sitl() as s:
        c = Client(s.gcs)
        try:
            origin = frames.TangentPlane(*DEFAULT_HOME)

            def wp(seq: int, command: int, east: float, north: float, up: float, p=(0, 0, 0, NAN)):
                lat, lon, _ = origin.to_global(east, north, 0.0)
                return c.conn.mav.mission_item_int_encode(
                    c.sysid, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command,
                    1 if seq == 0 else 0, 1, *p, round(lat * 1e7), round(lon * 1e7), up, 0)

            def do(seq: int, command: int, p):
                return c.conn.mav.mission_item_int_encode(c.sysid, 1, seq, M.MAV_FRAME_MISSION,
                                                          command, 0, 1, *p, 0, 0, 0.0, 0)

            items = [
                wp(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 2.0),
                wp(1, M.MAV_CMD_NAV_WAYPOINT, 2.0, 0, 2.0),
                do(2, MAV_CMD_FOLD, (2, 0, 0, 0)),  # Y
                wp(3, M.MAV_CMD_NAV_WAYPOINT, 2.0, 2.0, 2.0),
                do(4, MAV_CMD_FOLD, (1, 0, 0, 0)),  # back to X
                wp(5, M.MAV_CMD_NAV_LAND, 0.0, 2.0, 0.0),
            ]
            assert _upload(c, items) == M.MAV_MISSION_ACCEPTED
            # download it back
            c.conn.mav.mission_request_list_send(c.sysid, 1, 0)
            count = c.wait("MISSION_COUNT")
            assert count.count == len(items)
            assert c.set_mode(PX4_MAIN_AUTO, PX4_AUTO_MISSION).result == 0
            c.wait_armable()
            assert c.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
            reached = set()
            folds = set()
            end = time.monotonic() + WALL_TIMEOUT
            while time.monotonic() < end:
                m = c.recv(["MISSION_ITEM_REACHED", "HEARTBEAT", "NAMED_VALUE_FLOAT"], 0.5)
                if m is None:
                    continue
                if m.get_type() == "MISSION_ITEM_REACHED":
                    reached.add(m.seq)
                elif m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "FOLD_CFG":
                    folds.add(int(m.value))
                elif m.get_srcComponent() == 1 and not m.base_mode & 128 and 5 in reached:
                    break
            assert reached == set(range(len(items)))
            assert 2 in folds
            cur = c.wait("MISSION_CURRENT")
            assert cur.seq == len(items) - 1
            pos = c.wait("LOCAL_POSITION_NED")
            assert math.hypot(pos.x - 2.0, pos.y) < NEAR_M  # the landing point, 2 m north
        finally:
            c.close()


def test_a_client_that_writes_first_gets_the_replies() -> None:
    with sitl("--gcs", "off") as s:
        # nothing listens where telemetry goes; a client writing to the vehicle's API port
        # from any port gets the answers there
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{s.api_local}", source_system=255,
                                          source_component=190, dialect="common")
        try:
            hb = None
            end = time.monotonic() + WALL_TIMEOUT
            while hb is None and time.monotonic() < end:
                conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            assert hb is not None and hb.autopilot == 12
            conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=WALL_TIMEOUT)
            assert m is not None and m.param_id == "MIS_TAKEOFF_ALT"
        finally:
            conn.close()


def test_a_crash_of_the_plant_reaches_the_process_and_its_ground_station() -> None:
    """Flight termination at 3 m: the plant hits the ground at ~7.8 m/s, the process reports
    the crash (STATUSTEXT, disarmed), keeps running and answering, and stops cleanly."""
    with sitl() as s:
        c = Client(s.gcs)
        try:
            assert c.ack(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 3.0).result == 0
            c.wait_armable()
            assert c.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
            c.wait("LOCAL_POSITION_NED", lambda m: m.z < -2.8)
            assert c.ack(M.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == 0
            crash = c.wait("STATUSTEXT", lambda m: m.text.startswith("Crash"))
            assert "hit the ground" in crash.text, crash.text
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                   and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            assert s.process.poll() is None
            c.conn.mav.param_request_read_send(c.sysid, 1, b"MIS_TAKEOFF_ALT", -1)
            c.wait("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        finally:
            c.close()
        assert s.stop() == 0, s.output()


def _take_off_then_fall_silent(c: Client) -> None:
    """Take off to 2 m with the ground station's heartbeat going, then send its last one."""
    def heartbeat() -> None:
        c.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    assert c.ack(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 2.0, tick=heartbeat).result == 0
    c.wait_armable(tick=heartbeat)
    assert c.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, tick=heartbeat).result == 0
    c.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.8, tick=heartbeat)
    heartbeat()  # the last one


def test_ground_station_loss_at_speed_10_is_px4s_timeout_times_ten() -> None:
    """``--speed 10`` and COM_DL_LOSS_T = 2 s: the failsafe comes 20 s of simulated time (2 s of
    the wall) after the last heartbeat of the ground station, judged on the vehicle's own
    clock (time_boot_ms), not the wall's."""
    with sitl("--set", "COM_DL_LOSS_T=2", "--set", "COM_FAIL_ACT_T=0", "--set", "NAV_DLL_ACT=3",
              speed="10") as s:
        c = Client(s.gcs)
        try:
            _take_off_then_fall_silent(c)
            t0 = c.wait("LOCAL_POSITION_NED").time_boot_ms
            c.wait("STATUSTEXT", lambda m: "ground station link lost" in m.text)
            t1 = c.wait("LOCAL_POSITION_NED").time_boot_ms
            assert 19.0 <= (t1 - t0) / 1000 <= 21.0, (t0, t1)
            mode = c.heartbeat_mode()
            assert mode == px4_custom_mode(PX4_MAIN_AUTO, 6), mode  # Land (NAV_DLL_ACT 3)
        finally:
            c.close()



def _speeds(stamps: list[tuple[float, int]], window_s: float = 0.25) -> list[float]:
    """The vehicle's speed over each ``window_s`` of the receiver's clock: its own simulated
    time (time_boot_ms) gone by, per wall second (``stamps``: (wall s, time_boot_ms))."""
    walls = [w for w, _ in stamps]
    out = []
    for i, (w, boot) in enumerate(stamps):
        j = bisect.bisect_left(walls, w + window_s, i)
        if j < len(stamps):
            out.append((stamps[j][1] - boot) / 1000 / (stamps[j][0] - w))
    return out


def test_ground_station_loss_at_speed_max_is_the_timeout_times_twice_the_measured_speed() -> None:
    """``--speed max`` and COM_DL_LOSS_T = 2 s: the timeout is scaled by MAX_SPEED_MARGIN (2)
    times the speed the vehicle measured over its last quarter second of wall time, so the
    failsafe comes 2 x 2 s x that speed of simulated time after the ground station's last
    heartbeat. An unpaced run's speed follows the machine's load, so the gap is judged against
    the speeds the vehicle ran at during it: its own clock (time_boot_ms) over quarter seconds
    of the receiver's, the slowest and the fastest. It fires at a dip of the speed, so near the
    band's low end: in 13 runs at load 7 to 11 on 2 cores (speeds 5.7x to 44x within one gap)
    from 1.04 times the low end to 0.85 times the high end. Held to 0.6 x low .. 1.5 x high (the
    receiver's own jitter, a receiver that falls behind reads the speeds low). Unscaled the gap
    would be 2 s; scaled by the speed alone (margin 1), about half the low end; by the start-up
    guess of 200, 800 s."""
    from sitl.process import MAX_SPEED_MARGIN

    loss_s = 2.0
    stamps: list[tuple[float, int]] = []
    with sitl("--set", f"COM_DL_LOSS_T={loss_s:g}", "--set", "COM_FAIL_ACT_T=0",
              "--set", "NAV_DLL_ACT=3") as s:
        c = Client(s.gcs)
        try:
            _take_off_then_fall_silent(c)
            # a command right behind the last heartbeat: the first position after its answer
            # is stamped after the vehicle took the heartbeat in
            assert c.ack(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == 0
            t0 = c.wait("LOCAL_POSITION_NED").time_boot_ms
            end = time.monotonic() + WALL_TIMEOUT
            while True:
                assert time.monotonic() < end, "no link-loss failsafe"
                m = c.conn.recv_match(blocking=True, timeout=1.0)
                if m is None:
                    continue
                if getattr(m, "time_boot_ms", None) is not None:
                    stamps.append((time.monotonic(), m.time_boot_ms))
                if m.get_type() == "STATUSTEXT" and "ground station link lost" in m.text:
                    break
            t1 = c.wait("LOCAL_POSITION_NED").time_boot_ms
            mode = c.heartbeat_mode()
            assert mode == px4_custom_mode(PX4_MAIN_AUTO, 6), mode  # Land (NAV_DLL_ACT 3)
        finally:
            c.close()
    speeds = _speeds(stamps)
    gap_s = (t1 - t0) / 1000
    low, high = (loss_s * MAX_SPEED_MARGIN * v for v in (min(speeds), max(speeds)))
    print(f"--speed max: gap {gap_s:.1f} s simulated; speeds {min(speeds):.1f}x to "
          f"{max(speeds):.1f}x: band {low:.1f} to {high:.1f} s")
    assert 0.6 * low <= gap_s <= 1.5 * high, (gap_s, low, high)
