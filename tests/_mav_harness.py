"""An in-process vehicle for the MAVLink and commander tests: the real plant, autopilot,
commander and MAVLink component on the real loop, with a link whose datagrams go to a list,
and a pymavlink encoder/decoder playing the ground station (real frames both ways, no mocks).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import development as mavlink

from autopilot.frames import TangentPlane
from autopilot.mavlink.vehicle import MavlinkVehicle
from autopilot.modes import Commander
from autopilot.modes.settings import nav_params
from autopilot.vehicle import Autopilot
from autopilot.wire import DEFAULT_HOME
from sitl.config import SimConfig
from sitl.loop import SimLoop
from sitl.plant import Plant

NAN = math.nan
HOME = DEFAULT_HOME


class _Sink:
    def write(self, data: bytes) -> None:  # pymavlink wants a file; frames are taken by pack
        pass


class _Attach:
    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self.vehicle = vehicle

    def poll(self, t_us: int) -> None:
        pass

    def after_tick(self, t_us: int) -> None:
        self.vehicle.tick(t_us)


class Harness:
    """One vehicle on one link (``profile`` gcs or api), and a client with sysid 255/190."""

    def __init__(self, profile: str = "gcs", sysid: int = 1, config: SimConfig | None = None,
                 nav: dict[str, float] | None = None, wall_clock=None) -> None:
        self.plant = Plant(config or SimConfig())
        self.autopilot = Autopilot(sigma0=self.plant.state[16:20].copy())
        table = nav_params()
        table.update(nav or {})
        self.commander = Commander(self.autopilot, table, TangentPlane(*HOME))
        self.autopilot.guidance = self.commander
        kwargs = {} if wall_clock is None else {"wall_clock": wall_clock}
        self.vehicle = MavlinkVehicle(self.autopilot, self.commander, sysid, **kwargs)
        self.sysid = sysid
        self.out: list[bytes] = []
        self.link = self.vehicle.add_link("test", profile, self.out.append)
        self.loop = SimLoop(self.plant, self.autopilot, [_Attach(self.vehicle)])
        self.client = mavlink.MAVLink(_Sink(), 255, 190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list = []
        self._cursor = 0

    # -- sending ------------------------------------------------------------------------------

    def frame(self, msg) -> bytes:
        data = msg.pack(self.client)
        self.client.seq = (self.client.seq + 1) % 256
        return data

    def send(self, msg) -> None:
        self.send_bytes(self.frame(msg))

    def send_bytes(self, data: bytes) -> None:
        self.vehicle.receive(self.link, data, self.loop.t_us)

    def command(self, command: int, *params: float, target_component: int = 1) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(self.sysid, target_component, command, 0,
                                                       *p))

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0,
                    z=0.0) -> None:
        self.send(mavlink.MAVLink_command_int_message(self.sysid, 1, frame, command, 0, 0, p1,
                                                      p2, p3, p4, x, y, z))

    # -- time and receiving -------------------------------------------------------------------

    def run(self, seconds: float) -> None:
        self.loop.run_until(self.loop.t_us + int(round(seconds * 1e6)))

    def _drain(self) -> None:
        for data in self.out:
            msgs = self.parser.parse_buffer(data) or []
            self.received.extend(m for m in msgs if m.get_type() != "BAD_DATA")
            assert all(m.get_type() != "BAD_DATA" for m in msgs), "vehicle sent bad frames"
        self.out.clear()

    def new(self, *types: str) -> list:
        """Messages received since the last call (of the given types, if any)."""
        self._drain()
        msgs = self.received[self._cursor:]
        self._cursor = len(self.received)
        return [m for m in msgs if not types or m.get_type() in types]

    def wait_for(self, types: str | tuple[str, ...], pred=lambda m: True, timeout: float = 10.0,
                 step: float = 0.01):
        """Run until a message of ``types`` satisfying ``pred`` arrives; None on timeout
        (simulated seconds)."""
        types = (types,) if isinstance(types, str) else types
        end = self.loop.t_us + int(timeout * 1e6)
        while True:
            for m in self.new():
                if m.get_type() in types and pred(m):
                    return m
            if self.loop.t_us >= end:
                return None
            self.run(step)

    def acks(self, command: int) -> list:
        return [m for m in self.new("COMMAND_ACK") if m.command == command]

    def ack(self, command: int, *params: float, **kw):
        """Send a COMMAND_LONG and return its first ACK (sent at once)."""
        self.new()
        self.command(command, *params, **kw)
        found = [m for m in self.new("COMMAND_ACK") if m.command == command]
        assert found, f"no COMMAND_ACK for {command}"
        return found[0]

    def texts(self) -> list[str]:
        self._drain()
        return [m.text for m in self.received if m.get_type() == "STATUSTEXT"]

    # -- flight helpers -----------------------------------------------------------------------

    @property
    def pos(self) -> np.ndarray:
        return self.plant.state[0:3].copy()

    def take_off(self, alt: float = 2.5, settle: float = 1.0) -> None:
        self.run(0.1)
        ack = self.ack(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, alt)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, self.texts()
        ack = self.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, self.texts()
        t = 0.0
        while self.commander.mode_name == "Takeoff" and t < 30:
            self.run(0.1)
            t += 0.1
        assert self.commander.mode_name == "Hold", self.texts()
        self.run(settle)

    def set_mode(self, main: int, sub: int = 0):
        return self.ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        main, sub)
