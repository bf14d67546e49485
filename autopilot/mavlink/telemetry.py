"""Telemetry: the message streams of each link and their rates (each message is built in
``telemetry_messages``).

Two profiles, as PX4's "Normal" (ground station, 14550) and "Onboard" (API, 14540) stream sets
(reference mavlink-interop.md §1.8). Rates are in simulation time, so a capture holds the same
samples at any speed; SET_MESSAGE_INTERVAL changes them per link and per message. Every stream
is aligned to multiples of its interval, so streams with common periods share one snapshot of
the vehicle (the conversions to NED, FRD and lat/lon are done once per snapshot).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autopilot import frames
from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import API_PROFILE, GCS_PROFILE, Link
from autopilot.mavlink.telemetry_messages import MessageBuilders, View

if TYPE_CHECKING:
    from autopilot.io import GroundTruth
    from autopilot.modes.commander import Commander
    from autopilot.vehicle import Autopilot

M = mavlink
#: Default rates [Hz] of each profile (PX4 Normal / Onboard, plus the arm configuration).
PROFILES: dict[str, dict[int, float]] = {
    GCS_PROFILE: {
        M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0, M.MAVLINK_MSG_ID_ATTITUDE: 15.0,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
        M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0, M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5, M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        M.MAVLINK_MSG_ID_ALTITUDE: 1.0, M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
        M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0,
    },
    API_PROFILE: {
        M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
        M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
        M.MAVLINK_MSG_ID_ATTITUDE: 100.0, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
        M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0, M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
        M.MAVLINK_MSG_ID_VFR_HUD: 10.0, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
        M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0, M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        M.MAVLINK_MSG_ID_ALTITUDE: 10.0, M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 10.0,
        M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 2.0,
    },
}
#: ESTIMATOR_STATUS's rate [Hz] per profile (PX4 Normal / Onboard, mavlink-interop.md §1.8),
#: streamed by default when the vehicle flies on its EKF (SET_MESSAGE_INTERVAL asks for it
#: otherwise).
ESTIMATOR_RATES = {GCS_PROFILE: 0.5, API_PROFILE: 1.0}
#: SIM_STATE's rate [Hz] per profile when the vehicle is simulated (the truth, for analysis
#: tools on the API link; the ground station asks for it with SET_MESSAGE_INTERVAL).
SIM_STATE_RATES = {API_PROFILE: 10.0}
#: Highest rate a stream can have: one message per simulation tick.
MIN_INTERVAL_US = 1000
#: Grid of the profiles' default intervals (15 Hz is sent every 70 ms, 30 Hz every 30 ms).
PROFILE_GRID_US = 10_000
#: Longest interval MESSAGE_INTERVAL can report (int32 microseconds).
MAX_INTERVAL_US = 2**31 - 1


@dataclass
class Stream:
    msg_id: int
    interval_us: int
    next_us: int


class Telemetry(MessageBuilders):
    """The message streams of each link: what is due when, and the intervals tools set."""

    def __init__(self, commander: Commander, autopilot: Autopilot, links: list[Link],
                 load_permille: Callable[[], int], sysid: int, boot_epoch_us: int,
                 battery_cells: Callable[[], int], truth: GroundTruth | None = None) -> None:
        self.commander = commander  #: the flight modes' state
        self.autopilot = autopilot  #: the last step (reference, thrust), airframe, arms
        self.links = links  #: their receive counters go out in SYS_STATUS
        self.load_permille = load_permille  #: the host's loop load
        self.sysid = sysid
        self.boot_epoch_us = boot_epoch_us
        self.battery_cells = battery_cells  #: BAT1_N_CELLS
        self.truth = truth  #: the simulator's (SIM_STATE), None on a real vehicle
        self.streams: dict[int, list[Stream]] = {}
        #: when the first stream of each link is due (0: unknown, its streams just changed)
        self._first_due: dict[int, int] = {}
        self.snapshot_buffer = np.zeros(frames.W_LEN)
        self.builders = self._builders()

    # -- streams --------------------------------------------------------------------------------

    def add_link(self, link: Link, t_us: int = 0) -> None:
        self.streams[id(link)] = [
            Stream(mid, _interval(rate), _aligned(t_us, _interval(rate)))
            for mid, rate in self._rates(link.profile).items()
        ]
        self._first_due[id(link)] = 0

    def _rates(self, profile: str) -> dict[int, float]:
        """The default rates of ``profile`` on this vehicle."""
        rates = dict(PROFILES[profile])
        if self.autopilot.ekf is not None:
            rates[M.MAVLINK_MSG_ID_ESTIMATOR_STATUS] = ESTIMATOR_RATES[profile]
        if self.truth is not None and profile in SIM_STATE_RATES:
            rates[M.MAVLINK_MSG_ID_SIM_STATE] = SIM_STATE_RATES[profile]
        return rates

    def due(self, link: Link) -> int:
        return min((st.next_us for st in self.streams[id(link)]), default=2**62)

    def send_due(self, link: Link, t_us: int, view: View | None) -> tuple[int, View | None]:
        """Send the streams of ``link`` due at ``t_us``; returns when the next one is due and
        the snapshot used (shared with the other links)."""
        key = id(link)
        nxt = self._first_due.get(key, 0)
        if t_us < nxt:  # nothing due: the scan would send nothing and find the same time
            return nxt, view
        nxt = 2**62
        for st in self.streams[key]:
            n = st.next_us
            if n <= t_us:
                if view is None:
                    view = View(self.commander, self.snapshot_buffer, t_us)
                link.send(self.builders[st.msg_id](view))
                n += st.interval_us
                if n <= t_us:  # fell behind (a long tick): realign
                    n = _aligned(t_us + 1, st.interval_us)
                st.next_us = n
            if n < nxt:
                nxt = n
        self._first_due[key] = nxt
        return nxt, view

    def set_interval(self, link: Link, msg_id: int, interval_us: float, t_us: int) -> str | None:
        """SET_MESSAGE_INTERVAL: -1 stops, 0 restores the profile default; None if applied."""
        refusal = self._set_interval(link, msg_id, interval_us, t_us)
        if refusal is None:
            self._first_due[id(link)] = 0
        return refusal

    def _set_interval(self, link: Link, msg_id: int, interval_us: float, t_us: int
                      ) -> str | None:
        if msg_id not in self.builders or msg_id in (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 300):
            return f"Set message interval: message {msg_id} cannot be streamed"
        streams = self.streams[id(link)]
        current = [st for st in streams if st.msg_id == msg_id]
        if interval_us == -1:
            if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                return "Set message interval: the heartbeat cannot be stopped"
            for st in current:
                streams.remove(st)
            return None
        if interval_us == 0:
            rate = self._rates(link.profile).get(msg_id)
            if rate is None:
                for st in current:
                    streams.remove(st)
                return None
            interval = _interval(rate)
        elif interval_us < 0:
            return f"Set message interval: interval {interval_us:g} us is invalid"
        else:
            interval = max(MIN_INTERVAL_US, int(round(interval_us / MIN_INTERVAL_US)) *
                           MIN_INTERVAL_US)
        if interval > MAX_INTERVAL_US:
            return "Set message interval: interval longer than 35 minutes (int32 us)"
        if current:
            current[0].interval_us = interval
            current[0].next_us = _aligned(t_us + 1, interval)
        else:
            streams.append(Stream(msg_id, interval, _aligned(t_us + 1, interval)))
        return None

    def interval_of(self, link: Link, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: the interval, -1 if not streamed, 0 if unknown."""
        for st in self.streams.get(id(link), []):
            if st.msg_id == msg_id:
                return st.interval_us
        return -1 if msg_id in self.builders else 0

    def build(self, msg_id: int, t_us: int) -> mavlink.MAVLink_message | None:
        builder = self.builders.get(msg_id)
        if builder is None:
            return None
        return builder(View(self.commander, self.snapshot_buffer, t_us))


def _interval(rate_hz: float) -> int:
    """A profile rate as an interval, on a 10 ms grid from 10 ms up: streams then fall due
    together (one snapshot and one datagram for several messages)."""
    us = 1e6 / rate_hz
    grid = PROFILE_GRID_US if us >= PROFILE_GRID_US else MIN_INTERVAL_US
    return max(MIN_INTERVAL_US, int(round(us / grid)) * grid)


def _aligned(t_us: int, interval_us: int) -> int:
    """The first multiple of ``interval_us`` at or after ``t_us``."""
    return -(-t_us // interval_us) * interval_us
