"""Shared pieces of the Zenoh bus and capture tests: loopback options, a publisher thread and a
wait helper. Every session a test opens is closed by the test."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from gcs_scripts.bench.state_bus import SyntheticSamples, paced
from gcs_scripts.link.zenoh_config import ClientOptions
from sitl.bus import BusOptions, StateBus

__all__ = ["SyntheticSamples", "vehicle_bus", "client_of"]


def vehicle_bus(port: int, sysid: int = 1, **kwargs: object) -> StateBus:
    """A vehicle-side bus listening on tcp/127.0.0.1:port (not yet open)."""
    return StateBus(BusOptions(listen=(f"tcp/127.0.0.1:{port}",)), sysid, **kwargs)  # type: ignore[arg-type]


def client_of(port: int) -> ClientOptions:
    return ClientOptions(connect=(f"tcp/127.0.0.1:{port}",))


def wait_for(predicate: Callable[[], bool], timeout_s: float = 20.0, what: str = "") -> None:
    """Poll ``predicate`` until true; fail the test with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what or predicate}")
        time.sleep(0.01)


class PacedPublisher(threading.Thread):
    """Publishes ``source``'s records on ``bus`` at ``rate_hz`` for ``seconds`` (simulation time
    advances 1 ms per tick), in a thread, as the SITL loop would."""

    def __init__(self, bus: StateBus, source: SyntheticSamples, seconds: float, rate_hz: float):
        super().__init__(name="paced-publisher", daemon=True)
        self.bus, self.source = bus, source
        self.seconds, self.rate_hz = seconds, rate_hz
        self.ticks = 0

    def run(self) -> None:
        for k in paced(1.0 / self.rate_hz, self.seconds):
            self.bus.publish(self.source.records((k + 1) * 1000))
            self.ticks += 1
        self.bus.flush()
