"""``--speed max`` on the compiled kernels: the SITL's ticks in compiled stretches between the
moments something outside the kernels has to happen.

Between two such moments nothing reaches the vehicle from outside and nothing leaves it but
its 1 kHz records, so the plant and the autopilot's per-tick path run as one compiled call
(``sitl.flight_kernel``, the offline path's driver, with the flight mode's trajectory segment
as the reference). A tick is left to the per-tick path (``SimLoop.tick``, Python) when
attitude setpoints write the reference, the controller has no compiled tick, the plant has
crashed, or the disturbance clock starts.

The start of a tick is Python's when the MAVLink endpoint polls its sockets or checks the
wall-clock heartbeat (``MavlinkEndpoint.next_poll_us``: fixed simulated times, the same on both
paths) or the commander decides (``Commander.next_decision_us``, every 20 ms): those run first
(``SimLoop.begin_tick``, ``Commander.decide``), and the tick's steps are then compiled unless
what they did makes them Python's. A stretch ends before the next such start and where
telemetry is due (``MavlinkVehicle.next_due_us``), so every message is handled and sent at
the simulated time the per-tick loop would handle and send it. After each stretch the Zenoh
bus publishes the records the kernel built (only while someone subscribes, as per tick), so
subscribers get every sample, with the same bytes, the per-tick loop would give them
(``tests/test_batched_sitl.py``).
"""

from __future__ import annotations

import numpy as np

from sitl.build import SimVehicle
from sitl.bus import StateBus
from sitl.flight_kernel import CompiledFlight, Guide
from sitl.loop import TICK_US
from sitl.scenarios import GUIDE_SEGMENT
from sitl.udp import MavlinkEndpoint

_NO_LEGS = np.zeros((1, 8))


class BatchedSitl:
    """Drives a SITL vehicle's loop (its MAVLink ``endpoint`` and, if any, its Zenoh ``bus``
    attached) in compiled stretches; ``why_not`` says when it cannot."""

    def __init__(self, vehicle: SimVehicle, endpoint: MavlinkEndpoint,
                 bus: StateBus | None = None) -> None:
        assert vehicle.commander is not None and vehicle.mavlink is not None
        self.vehicle, self.endpoint, self.bus = vehicle, endpoint, bus
        builder = getattr(bus.source, "builder", None) if bus is not None else None
        self._rows: dict[str, np.ndarray] = {}
        # the bus copies a stretch's records as it publishes them: the arrays are reused
        self.flight = CompiledFlight(vehicle, builder, self._rows.__setitem__ if builder else None,
                                     guide=self._guide, reuse_rows=True)
        self.flight.on_stretch = self._after_stretch
        self.stretches = 0  #: compiled calls made
        self.compiled_ticks = 0  #: ticks run in them (the rest ran per tick)

    @staticmethod
    def why_not(vehicle: SimVehicle) -> str | None:
        """Why ``vehicle`` cannot fly in compiled stretches (None: it can)."""
        if vehicle.commander is None or vehicle.autopilot.guidance is not vehicle.commander:
            return "the vehicle is not flown by its flight modes"
        if vehicle.autopilot.ekf is not None:
            return "the autopilot flies on its EKF"
        return CompiledFlight.why_not(vehicle, (MavlinkEndpoint, StateBus), guided=True)

    def _guide(self) -> Guide:
        segment = self.vehicle.commander.plain_segment()
        assert segment is not None
        return GUIDE_SEGMENT, _NO_LEGS, segment

    def _steps_in_python(self) -> bool:
        """Whether the autopilot's and the plant's steps of the next tick are Python's."""
        v = self.vehicle
        return (v.commander.plain_segment() is None
                or v.autopilot.compiled_tick() is None
                or v.plant.crashed
                or (v.autopilot.armed and not v.plant.disturbance_restarted))

    def run_to(self, stop_us: int) -> None:
        """Advance the loop to ``stop_us``."""
        v = self.vehicle
        loop, commander, mav, endpoint = v.loop, v.commander, v.mavlink, self.endpoint
        while loop.t_us < stop_us:
            t = loop.t_us
            if endpoint.next_poll_us(t) <= t or commander.next_decision_us <= t:
                # the start of the tick is Python's: the polls, then the decision (the
                # autopilot's step would take it first); its steps are compiled if they can be
                loop.begin_tick(t)
                commander.decide(t, v.autopilot.state)
                if self._steps_in_python():
                    loop.finish_tick(t)
                    continue
            elif self._steps_in_python():
                loop.tick()
                continue
            stop = min(stop_us, endpoint.next_poll_us(t + TICK_US), commander.next_decision_us,
                       max(mav.next_due_us, t + TICK_US))
            self.flight.record = self.bus is not None and self.bus.wants_records
            self.flight.advance(stop)

    def _after_stretch(self, ticks: int) -> None:
        """What the attachments do after each tick, for the ``ticks`` of a compiled stretch, in
        their order: the bus publishes the stretch's records, the endpoint sends what is due
        at its end (nothing was due before it)."""
        t = self.vehicle.loop.t_us
        self.stretches += 1
        self.compiled_ticks += ticks
        for a in self.vehicle.loop.attachments:
            if a is self.bus:
                self.bus.after_ticks(t, ticks, dict(self._rows) if self.flight.record else None)
                self._rows.clear()
            else:
                a.after_tick(t)
