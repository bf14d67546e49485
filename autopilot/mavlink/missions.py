"""The mission protocol and the storage of the three plans (mission, geofence, rally points),
each stored independently.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT per item (re-requested on silence or out of
order) -> MISSION_ITEM_INT (or legacy MISSION_ITEM) -> MISSION_ACK. One upload at a time: a
second client's MISSION_COUNT during a transfer is DENIED. A plan replaces the stored one only
when complete and valid; count 0 clears. Download: MISSION_REQUEST_LIST -> MISSION_COUNT,
then each MISSION_REQUEST_INT (or legacy MISSION_REQUEST) is answered statelessly. Fence and
rally plans are stored and returned but not enforced.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.frames import Position, TangentPlane, yaw_ned_to_enu
from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link
from autopilot.mavlink.positions import GLOBAL_FRAMES, LOCAL_FRAMES, global_position, local_position
from autopilot.modes.mission_runner import MissionItem
from autopilot.wire import CONFIG_BY_ID, MAV_CMD_FOLD

MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
PLAN_TYPES = (MISSION, FENCE, RALLY)
ALL_TYPES = mavlink.MAV_MISSION_TYPE_ALL
MAX_ITEMS = 2000
#: An upload waiting for an item re-requests it after this long (x the link time scale) ...
RETRY_S = 0.25
#: ... this many times, then gives up.
RETRIES = 8

GLOBAL_INT_SCALED = {
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


#: Frames a stored item may use.
SUPPORTED_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES | {mavlink.MAV_FRAME_MISSION}


def validate_item(item: MissionItem) -> tuple[int, str] | None:
    """None if the item can be stored, else (MAV_MISSION_RESULT, reason)."""
    if item.frame not in SUPPORTED_FRAMES:
        return (mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                f"item {item.seq}: frame {item.frame} unsupported")
    if item.frame in GLOBAL_FRAMES:
        if not -900_000_000 <= item.x <= 900_000_000:
            return mavlink.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude out of range"
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude out of range"
    if math.isinf(item.z):
        return mavlink.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude is infinite"
    for k, p in enumerate((item.param1, item.param2, item.param3, item.param4), start=1):
        if math.isinf(p):
            return (getattr(mavlink, f"MAV_MISSION_INVALID_PARAM{k}"),
                    f"item {item.seq}: param{k} inf")
    if item.command == MAV_CMD_FOLD:
        cfg = item.param1
        if not math.isfinite(cfg) or cfg != int(cfg) or int(cfg) not in CONFIG_BY_ID:
            return mavlink.MAV_MISSION_INVALID_PARAM1, (
                f"item {item.seq}: fold configuration {cfg!r} invalid (1..{len(CONFIG_BY_ID)})")
    return None



def item_yaw(item: MissionItem) -> float | None:
    """Heading (ENU yaw) an item asks for (param4 of the items that have one), None to keep
    the current one."""
    if item.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
                        mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND) \
            and math.isfinite(item.param4):
        return yaw_ned_to_enu(math.radians(item.param4))
    return None


def item_position(item: MissionItem, origin: TangentPlane) -> Position | None:
    """Where an item flies to, decoded from its frame (lat/lon 0/0 and a NaN altitude: not
    given); None for an item without a position."""
    if item.frame in GLOBAL_FRAMES:
        latlon = (math.nan, math.nan) if item.x == 0 and item.y == 0 else \
            (item.x * 1e-7, item.y * 1e-7)
        position, _ = global_position(item.frame, *latlon, item.z, origin, max_distance=None)
        return position
    return local_position(item.frame, item.x * 1e-4, item.y * 1e-4, item.z)


@dataclass
class _Upload:
    link: Link
    sysid: int
    compid: int
    mission_type: int
    count: int
    items: list[MissionItem]
    requested_us: int
    retries: int = 0


def item_from_int(m: mavlink.MAVLink_mission_item_int_message) -> MissionItem:
    return MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1,
                       m.param2, m.param3, m.param4, int(m.x), int(m.y), float(m.z),
                       m.mission_type)


def item_from_float(m: mavlink.MAVLink_mission_item_message) -> MissionItem:
    """Legacy MISSION_ITEM: float lat/lon (degrees) or local metres, stored as INT."""
    scale = 1e7 if m.frame in GLOBAL_INT_SCALED else 1e4

    def to_int(v: float) -> int:
        if not math.isfinite(v):
            return 0
        return int(round(max(min(v * scale, 2**31 - 1), -(2**31))))

    return MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1,
                       m.param2, m.param3, m.param4, to_int(m.x), to_int(m.y), float(m.z),
                       m.mission_type)


class MissionService:
    def __init__(
        self,
        on_mission: Callable[[int, list[MissionItem]], None],
        text: Callable[[Link | None, str, int], None],
        time_scale: Callable[[], float],
    ) -> None:
        self.plans: dict[int, list[MissionItem]] = {t: [] for t in PLAN_TYPES}
        self.on_mission = on_mission  #: called with (t_us, items) when the mission changes
        self.text = text
        self.time_scale = time_scale
        self.upload: _Upload | None = None
        self.uploads_accepted = 0

    # -- upload ----------------------------------------------------------------------------

    def count(self, link: Link, m: mavlink.MAVLink_mission_count_message, t_us: int) -> None:
        sysid, compid, mtype = m.get_srcSystem(), m.get_srcComponent(), m.mission_type
        if mtype not in PLAN_TYPES:
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        up = self.upload
        if up is not None and not self._same_client(up, link, sysid, compid):
            self.text(link, "Mission upload denied: another upload is in progress",
                      mavlink.MAV_SEVERITY_WARNING)
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_DENIED)
            return
        if m.count > MAX_ITEMS:
            self.text(link, f"Mission upload: {m.count} items, at most {MAX_ITEMS}",
                      mavlink.MAV_SEVERITY_WARNING)
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_NO_SPACE)
            self.upload = None
            return
        if m.count == 0:
            self.upload = None
            self._store(mtype, [], t_us)
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_ACCEPTED)
            return
        self.upload = _Upload(link, sysid, compid, mtype, m.count, [], t_us)
        self._request(self.upload, t_us)

    def item(self, link: Link, item: MissionItem, sysid: int, compid: int, t_us: int) -> None:
        up = self.upload
        if up is None or not self._same_client(up, link, sysid, compid):
            return  # a late retransmission, or not part of a transfer: ignored (devguide)
        if item.mission_type != up.mission_type:
            self._ack(link, sysid, compid, item.mission_type, mavlink.MAV_MISSION_ERROR)
            return
        expected = len(up.items)
        if item.seq != expected:
            self._request(up, t_us)  # out of sequence: ask again for the one we need
            return
        problem = validate_item(item)
        if problem is not None:
            result, reason = problem
            self.text(link, f"Mission upload refused: {reason}", mavlink.MAV_SEVERITY_WARNING)
            self._ack(link, sysid, compid, up.mission_type, result)
            self.upload = None
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, t_us)
            return
        self.upload = None
        self._store(up.mission_type, up.items, t_us)
        self.uploads_accepted += 1
        self._ack(link, sysid, compid, up.mission_type, mavlink.MAV_MISSION_ACCEPTED)

    def ack(self, link: Link, m: mavlink.MAVLink_mission_ack_message) -> None:
        """A MISSION_ACK from a client: ends its upload if it cancels one."""
        up = self.upload
        if up is not None and self._same_client(up, link, m.get_srcSystem(),
                                                m.get_srcComponent()):
            self.upload = None

    def service(self, t_us: int) -> None:
        up = self.upload
        if up is None:
            return
        if (t_us - up.requested_us) * 1e-6 < RETRY_S * self.time_scale():
            return
        if up.retries >= RETRIES:
            self.text(up.link, "Mission upload timed out", mavlink.MAV_SEVERITY_WARNING)
            self._ack(up.link, up.sysid, up.compid, up.mission_type,
                      mavlink.MAV_MISSION_OPERATION_CANCELLED)
            self.upload = None
            return
        up.retries += 1
        self._request(up, t_us)

    # -- download and clear ----------------------------------------------------------------

    def request_list(self, link: Link, m: mavlink.MAVLink_mission_request_list_message) -> None:
        mtype = m.mission_type
        sysid, compid = m.get_srcSystem(), m.get_srcComponent()
        if mtype not in PLAN_TYPES:
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        link.send(mavlink.MAVLink_mission_count_message(sysid, compid, len(self.plans[mtype]),
                                                        mtype))

    def request_item(self, link: Link, m, legacy: bool) -> None:
        mtype, seq = m.mission_type, m.seq
        sysid, compid = m.get_srcSystem(), m.get_srcComponent()
        plan = self.plans.get(mtype)
        if plan is None:
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        if not 0 <= seq < len(plan):
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = plan[seq]
        if legacy:
            scale = 1e-7 if it.frame in GLOBAL_INT_SCALED else 1e-4
            link.send(mavlink.MAVLink_mission_item_message(
                sysid, compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x * scale, it.y * scale, it.z,
                mtype))
        else:
            link.send(mavlink.MAVLink_mission_item_int_message(
                sysid, compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype))

    def clear_all(self, link: Link, m: mavlink.MAVLink_mission_clear_all_message, t_us: int
                  ) -> None:
        mtype = m.mission_type
        sysid, compid = m.get_srcSystem(), m.get_srcComponent()
        if mtype == ALL_TYPES:
            for t in PLAN_TYPES:
                self._store(t, [], t_us)
        elif mtype in PLAN_TYPES:
            self._store(mtype, [], t_us)
        else:
            self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        self._ack(link, sysid, compid, mtype, mavlink.MAV_MISSION_ACCEPTED)

    # -- internals -------------------------------------------------------------------------

    @staticmethod
    def _same_client(up: _Upload, link: Link, sysid: int, compid: int) -> bool:
        return up.link is link and up.sysid == sysid and up.compid == compid

    def _request(self, up: _Upload, t_us: int) -> None:
        up.requested_us = t_us
        up.link.send(mavlink.MAVLink_mission_request_int_message(
            up.sysid, up.compid, len(up.items), up.mission_type))

    @staticmethod
    def _ack(link: Link, sysid: int, compid: int, mtype: int, result: int) -> None:
        link.send(mavlink.MAVLink_mission_ack_message(sysid, compid, result, mtype & 0xFF))

    def _store(self, mtype: int, items: list[MissionItem], t_us: int) -> None:
        self.plans[mtype] = list(items)
        if mtype == MISSION:
            self.on_mission(t_us, self.plans[MISSION])
