"""``morphquad sitl`` as a subprocess for the integration tests, through the product's spawner
(``gcs_scripts.fleet.spawn.Sitl``): fresh ports, the lines it prints, the ports it bound (from
its status file), and a stop that always happens (by pid: signal, wait, kill)."""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from pymavlink import mavutil

from gcs_scripts.fleet.spawn import Sitl
from gcs_scripts.link.ports import free_port

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class TestSitl:
    """A running vehicle and the ports of the test."""

    vehicle: Sitl
    gcs: int  #: where its ground-station telemetry goes (the test listens there)
    api: int  #: where its API telemetry goes
    gcs_local: int | None  #: the vehicle's own ports (None: that link is off)
    api_local: int | None
    sysid: int

    @property
    def process(self) -> subprocess.Popen:
        return self.vehicle.process

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> int:
        return self.vehicle.stop(sig, timeout)

    def output(self) -> str:
        """Everything printed so far (after stop: all of it)."""
        return self.vehicle.output()


@contextmanager
def sitl(*extra: str, speed: str = "max", instance: int = 0, zenoh: bool = False,
         timeout: float = 120.0) -> Iterator[TestSitl]:
    """Start ``morphquad sitl`` on fresh ports (``extra`` given later wins); stop it on the
    way out, whatever happens."""
    gcs, api = free_port(), free_port()
    args = ["--instance", str(instance), "--speed", speed, "--gcs", f"127.0.0.1:{gcs}",
            "--api", f"127.0.0.1:{api}", "--gcs-local", "0", "--api-local", "0", *extra]
    if not zenoh:
        args.append("--no-zenoh")
    with tempfile.TemporaryDirectory(prefix="morphquad-state-") as state:
        if "--state-dir" not in extra:  # a signing key one test sets never reaches another
            args += ["--state-dir", state]
        vehicle = Sitl(args, cwd=ROOT)
        try:
            vehicle.wait_ready(timeout)
            yield TestSitl(vehicle, gcs, api, vehicle.local_port("gcs"),
                           vehicle.local_port("api"), vehicle.sysid)
        finally:
            vehicle.stop(signal.SIGTERM, 20.0)


def heartbeat_on(port: int, timeout_s: float = 60.0):  # noqa: ANN201 (a HEARTBEAT or None)
    """The first heartbeat that arrives on UDP ``port`` of 127.0.0.1, listening there as a
    ground station does."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    try:
        return conn.wait_heartbeat(timeout=timeout_s)
    finally:
        conn.close()
