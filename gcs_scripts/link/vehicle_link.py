"""Driving the vehicle with pymavlink, step by step, the way a ground station does: wait until
it is ready, set parameters, upload a mission, change mode, arm, send commands and wait for
their acknowledgement. Every step raises ``FlightError`` naming what failed.

Nothing here is specific to morphquad except the fold command: it works with any PX4 vehicle.
Timeouts are in wall seconds; the vehicle's own time comes from its telemetry
(``time_boot_ms``), which is simulation time.
"""

from __future__ import annotations

import math
import struct
import threading
import time

from pymavlink import mavutil

from autopilot.wire import (
    MAV_CMD_FOLD,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    px4_custom_mode,
    px4_mode_parts,
)
from gcs_scripts.link import GCS_COMPONENT, GCS_SYSTEM
from gcs_scripts.link.mavconn import MavlinkOpenError, open_mavlink

M = mavutil.mavlink
#: SYS_STATUS bits a PX4 vehicle reports healthy when it may arm.
READY_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                 | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)


class FlightError(Exception):
    """A step of the flight failed; the message names the step."""


class VehicleLink:
    """One pymavlink connection to one vehicle (system id learnt from its heartbeat)."""

    def __init__(self, address: str, source_system: int = GCS_SYSTEM) -> None:
        try:
            self.conn = open_mavlink(address, source_system=source_system,
                                     source_component=GCS_COMPONENT)
        except MavlinkOpenError as exc:
            raise FlightError(str(exc)) from None
        self.sysid = 0
        self.time_boot_ms = 0  #: the vehicle's simulation time, from its telemetry
        self.last: dict[str, object] = {}  #: the latest message of each type
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeats, name="gcs-heartbeat", daemon=True)

    # -- receiving ---------------------------------------------------------------------------

    def recv(self, timeout_s: float = 0.1):  # noqa: ANN201 (a pymavlink message or None)
        """The next message of our vehicle (others and bad frames are skipped)."""
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None or msg.get_type() == "BAD_DATA":
            return None
        if self.sysid and msg.get_srcSystem() != self.sysid:
            return None
        self.last[msg.get_type()] = msg
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None and msg.get_srcComponent() == 1:
            self.time_boot_ms = max(self.time_boot_ms, int(boot))
        return msg

    def wait_for(self, what: str, types: str | tuple[str, ...], timeout_s: float,
                 condition=lambda m: True):  # noqa: ANN001, ANN201
        """The first message of ``types`` meeting ``condition``; FlightError naming ``what``
        after ``timeout_s``."""
        types = (types,) if isinstance(types, str) else types
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(min(0.2, deadline - time.monotonic()))
            if msg is not None and msg.get_type() in types and condition(msg):
                return msg
        raise FlightError(f"{what}: nothing within {timeout_s:g} s")

    @property
    def sim_time_s(self) -> float:
        return self.time_boot_ms / 1000.0

    # -- getting ready -------------------------------------------------------------------------

    def connect(self, timeout_s: float = 30.0) -> None:
        """Wait for the vehicle's heartbeat, then send ours at 1 Hz (a ground station's)."""
        hb = self.wait_for("waiting for the vehicle's heartbeat", "HEARTBEAT", timeout_s,
                           lambda m: m.get_srcComponent() == 1 and m.type != M.MAV_TYPE_GCS)
        self.sysid = hb.get_srcSystem()
        self.conn.target_system, self.conn.target_component = self.sysid, 1
        self._beat.start()

    def _heartbeats(self) -> None:
        while not self._stop.wait(1.0):
            with self._lock:
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait_ready(self, timeout_s: float = 30.0) -> tuple[float, float, float]:
        """Wait until the vehicle has a home and reports itself healthy and on the ground;
        returns home (lat, lon, alt AMSL)."""
        self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION, wait=False)
        home = self.wait_for("waiting for the vehicle's home position", "HOME_POSITION",
                             timeout_s)
        self.wait_for("waiting for the vehicle's health (gyro, accel, GPS, pre-arm checks)",
                      "SYS_STATUS", timeout_s,
                      lambda m: m.onboard_control_sensors_health & READY_SENSORS == READY_SENSORS)
        return home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3

    # -- commands ------------------------------------------------------------------------------

    def command(self, command: int, *params: float, wait: bool = True,
                timeout_s: float = 10.0, accept_in_progress: bool = False) -> int:
        """COMMAND_LONG to the vehicle; waits for its COMMAND_ACK and raises FlightError unless
        ACCEPTED (or IN_PROGRESS when ``accept_in_progress``). Returns the result."""
        p = [*params, *[0.0] * (7 - len(params))]
        with self._lock:
            self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)
        if not wait:
            return M.MAV_RESULT_ACCEPTED
        ack = self.wait_for(f"waiting for the answer to command {command}", "COMMAND_ACK",
                            timeout_s, lambda m: m.command == command)
        ok = {M.MAV_RESULT_ACCEPTED} | ({M.MAV_RESULT_IN_PROGRESS} if accept_in_progress else set())
        if ack.result not in ok:
            reason = self.last_text()
            result = M.enums["MAV_RESULT"][ack.result].name
            raise FlightError(f"command {command} refused ({result})"
                              + (f": {reason}" if reason else ""))
        return ack.result

    def last_text(self) -> str:
        msg = self.last.get("STATUSTEXT")
        return msg.text if msg is not None else ""

    def set_param(self, name: str, value: float, integer: bool = False,
                  timeout_s: float = 10.0) -> None:
        """PARAM_SET, then wait for the PARAM_VALUE that confirms it (a refused value comes
        back as the old one). PX4 carries an INT32 parameter's bytes in the float field
        ("byte-wise" encoding), so ``integer`` ones are packed and unpacked so."""
        if integer:
            raw = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            kind = M.MAV_PARAM_TYPE_INT32
        else:
            raw, kind = float(value), M.MAV_PARAM_TYPE_REAL32
        for _ in range(3):
            with self._lock:
                self.conn.mav.param_set_send(self.sysid, 1, name.encode(), raw, kind)
            try:
                echo = self.wait_for(f"setting parameter {name}", "PARAM_VALUE", timeout_s / 3,
                                     lambda m: m.param_id == name)
            except FlightError:
                continue
            got = (struct.unpack("<i", struct.pack("<f", echo.param_value))[0]
                   if echo.param_type == M.MAV_PARAM_TYPE_INT32 else echo.param_value)
            if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
                raise FlightError(f"parameter {name} = {value} refused (kept {got}): "
                                  f"{self.last_text()}")
            return
        raise FlightError(f"setting parameter {name}: no PARAM_VALUE")

    def set_mode(self, main: int, sub: int = 0, timeout_s: float = 10.0) -> None:
        """MAV_CMD_DO_SET_MODE with a PX4 custom mode, then wait for the heartbeat to show it."""
        self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        want = px4_custom_mode(main, sub)
        self.wait_for(f"waiting for mode {px4_mode_parts(want)}", "HEARTBEAT", timeout_s,
                      lambda m: m.get_srcComponent() == 1 and m.custom_mode == want)

    def arm(self, timeout_s: float = 10.0) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.wait_for("waiting for the vehicle to arm", "HEARTBEAT", timeout_s,
                      lambda m: m.get_srcComponent() == 1 and m.base_mode
                      & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def fold(self, config_id: int, wait: bool = False) -> None:
        """The fold command; with ``wait`` until the arms are there (its final ACK)."""
        self.command(MAV_CMD_FOLD, config_id, accept_in_progress=True)
        if wait:
            ack = self.wait_for("waiting for the fold to finish", "COMMAND_ACK", 30.0,
                                lambda m: m.command == MAV_CMD_FOLD
                                and m.result != M.MAV_RESULT_IN_PROGRESS)
            if ack.result != M.MAV_RESULT_ACCEPTED:
                raise FlightError(f"fold to {config_id} failed: {self.last_text()}")

    def send_position_target(self, pos_ned, vel_ned, acc_ned, yaw_ned: float) -> None:  # noqa: ANN001
        """An offboard setpoint: SET_POSITION_TARGET_LOCAL_NED with position, velocity,
        acceleration and yaw (type_mask ignores only the yaw rate)."""
        with self._lock:
            self.conn.mav.set_position_target_local_ned_send(
                self.time_boot_ms, self.sysid, 1, M.MAV_FRAME_LOCAL_NED,
                M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, *pos_ned, *vel_ned, *acc_ned,
                yaw_ned, 0.0)

    def start_mission(self) -> None:
        self.set_mode(PX4_MAIN_AUTO, 4)  # Mission

    def start_offboard(self) -> None:
        self.set_mode(PX4_MAIN_OFFBOARD)

    # -- missions ------------------------------------------------------------------------------

    def upload_mission(self, items: list, timeout_s: float = 10.0) -> None:
        """The mission protocol: MISSION_COUNT, then each MISSION_ITEM_INT the vehicle asks
        for, until its MISSION_ACK. ``items`` are (command, frame, params4, x, y, z) tuples
        with x, y in degE7 for global frames."""
        with self._lock:
            self.conn.mav.mission_count_send(self.sysid, 1, len(items),
                                             M.MAV_MISSION_TYPE_MISSION)
        sent = set()
        while True:
            msg = self.wait_for("uploading the mission", ("MISSION_REQUEST_INT",
                                "MISSION_REQUEST", "MISSION_ACK"), timeout_s)
            if msg.get_type() == "MISSION_ACK":
                if msg.type != M.MAV_MISSION_ACCEPTED or len(sent) < len(items):
                    name = M.enums["MAV_MISSION_RESULT"][msg.type].name
                    raise FlightError(f"mission upload refused: {name} {self.last_text()}")
                return
            seq = msg.seq
            if not 0 <= seq < len(items):
                raise FlightError(f"mission upload: the vehicle asked for item {seq}")
            command, frame, p, x, y, z = items[seq]
            with self._lock:
                self.conn.mav.mission_item_int_send(
                    self.sysid, 1, seq, frame, command, 0, 1, *p, x, y, z,
                    M.MAV_MISSION_TYPE_MISSION)
            sent.add(seq)

    def close(self) -> None:
        self._stop.set()
        if self._beat.is_alive():
            self._beat.join(timeout=2.0)
        self.conn.close()
