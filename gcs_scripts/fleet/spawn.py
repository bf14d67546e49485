"""Starting a SITL of one's own for a script (``--spawn``) and stopping it again, by its pid.

The vehicle gets an instance whose Zenoh port is free and sends its ground-station telemetry
to a free UDP port on loopback, where the script listens; its API link is off.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
from dataclasses import dataclass

from autopilot.wire import ZENOH_PORT_BASE, sysid_of_instance

#: Instances tried for a spawned vehicle (clear of the usual 0..9 of hand-started ones).
SPAWN_INSTANCES = range(40, 200)


def _free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class SpawnedSitl:
    process: subprocess.Popen
    instance: int
    gcs_port: int  #: where the vehicle sends its ground-station telemetry (we listen)

    @property
    def sysid(self) -> int:
        return sysid_of_instance(self.instance)

    @property
    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{ZENOH_PORT_BASE + self.instance}"

    @property
    def address(self) -> str:
        """The pymavlink connection string a script listens on."""
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT (a clean shutdown), then SIGKILL if it does not go; returns its exit code."""
        return stop_process(self.process, signal.SIGINT, timeout_s)


def stop_process(process: subprocess.Popen, sig: int = signal.SIGTERM,
                 timeout_s: float = 10.0) -> int:
    """Stop a process we started, by its pid: ``sig``, then SIGKILL after ``timeout_s``;
    returns its exit code."""
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)
    return process.returncode


def spawn_sitl(speed: str, controller: str | None = None,
               extra: list[str] | None = None) -> SpawnedSitl:
    """Start ``morphquad sitl`` on a free instance; its output goes to our stderr."""
    instance = next((n for n in SPAWN_INSTANCES
                     if _free(socket.SOCK_STREAM, ZENOH_PORT_BASE + n)), None)
    if instance is None:
        raise RuntimeError("no free Zenoh port for a spawned vehicle")
    gcs_port = free_udp_port()
    argv = [sys.executable, "-m", "gcs_scripts.cli", "sitl", "--instance", str(instance),
            "--speed", speed, "--gcs", f"127.0.0.1:{gcs_port}", "--gcs-local", "0",
            "--api", "off"]
    if controller is not None:
        argv += ["--controller", controller]
    process = subprocess.Popen([*argv, *(extra or [])], stdin=subprocess.DEVNULL,
                               stdout=sys.stderr, stderr=sys.stderr)
    return SpawnedSitl(process, instance, gcs_port)
