"""The MAVLink-side handlers of the parameter, mission and offboard (setpoint, manual control)
messages: each checks that a message is addressed to us and hands its decoded values to the
service that owns them (``ParamService``, ``MissionService``, the commander).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

from autopilot.mavlink import setpoints
from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link, addressed_to_us
from autopilot.mavlink.missions import (
    MissionService,
    item_from_float,
    item_from_int,
    item_position,
    item_yaw,
)
from autopilot.mavlink.params import ParamService

if TYPE_CHECKING:
    from autopilot.mavlink.telemetry import Telemetry
    from autopilot.modes.commander import Commander


class ServiceHandlers:
    """The parameter, mission and offboard handlers of ``MavlinkVehicle`` (in its dispatch)."""

    sysid: int
    commander: Commander
    params: ParamService
    missions: MissionService
    telemetry: Telemetry
    text: Callable[..., None]
    _throttled_text: Callable[[str, Link, str], None]

    def _targets_us(self, link: Link, msg, with_component: bool = True) -> bool:
        ok = addressed_to_us(msg.target_system,
                             msg.target_component if with_component else None, self.sysid)
        if not ok:
            link.stats.rx_ignored += 1
        return ok

    def _mission_changed(self, t_us: int, items: list) -> None:
        origin = self.commander.origin
        self.commander.set_mission(t_us, [
            replace(it, position=item_position(it, origin), yaw=item_yaw(it)) for it in items])

    def _param_request_list(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.params.request_list(link)

    def _param_request_read(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.params.request_read(link, msg)

    def _param_set(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.params.set(link, msg)

    def _mission_count(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.count(link, msg, t_us)

    def _mission_item_int(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.item(link, item_from_int(msg), msg.get_srcSystem(),
                               msg.get_srcComponent(), t_us)

    def _mission_item(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.item(link, item_from_float(msg), msg.get_srcSystem(),
                               msg.get_srcComponent(), t_us)

    def _mission_request_list(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.request_list(link, msg)

    def _mission_request_int(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.request_item(link, msg, legacy=False)

    def _mission_request(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.request_item(link, msg, legacy=True)

    def _mission_ack(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.ack(link, msg)

    def _mission_clear_all(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.missions.clear_all(link, msg, t_us)

    def _mission_set_current(self, link: Link, msg, t_us: int) -> None:
        if not self._targets_us(link, msg):
            return
        refusal = self.commander.mission_set_current(t_us, int(msg.seq))
        if refusal is not None:
            self.text(link, refusal.reason, mavlink.MAV_SEVERITY_WARNING)
        link.send(self.telemetry.build(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, t_us))

    def _mission_partial(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            link.send(mavlink.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), mavlink.MAV_MISSION_UNSUPPORTED,
                msg.mission_type))

    def _setpoint_local(self, link: Link, msg, t_us: int) -> None:
        self._setpoint(link, msg, t_us, setpoints.from_local_ned)

    def _setpoint_global(self, link: Link, msg, t_us: int) -> None:
        self._setpoint(link, msg, t_us, setpoints.from_global_int)

    def _setpoint(self, link: Link, msg, t_us: int, decode: Callable) -> None:
        if not self._targets_us(link, msg):
            return
        sp, why = decode(msg, self.commander, t_us)
        if sp is None:
            self._throttled_text("setpoint", link, why)
            return
        self.commander.offboard_setpoint(t_us, sp)

    def _attitude_target(self, link: Link, msg, t_us: int) -> None:
        self._setpoint(link, msg, t_us, setpoints.from_attitude_target)

    def _manual_control(self, link: Link, msg, t_us: int) -> None:
        if msg.target != self.sysid:
            link.stats.rx_ignored += 1
            return

        def norm(v: int) -> float:
            return max(-1.0, min(1.0, v / 1000.0))

        self.commander.manual_control(t_us, norm(msg.x), norm(msg.y),
                                      max(0.0, norm(msg.z)), norm(msg.r))
