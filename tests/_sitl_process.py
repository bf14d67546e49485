"""``morphquad sitl`` as a subprocess for the integration tests: unique ports, the lines it
prints, and a stop that always happens (terminate, wait, kill)."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from gcs_scripts.fleet.spawn import stop_process

os.environ.setdefault("MAVLINK20", "1")

_PORT_LOCK = threading.Lock()
_USED: set[int] = set()


def free_udp_port() -> int:
    """A UDP port free right now on 127.0.0.1 (and not handed out before in this session)."""
    with _PORT_LOCK:
        for _ in range(100):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
            s.close()
            if port not in _USED:
                _USED.add(port)
                return port
    raise RuntimeError("no free UDP port")


@dataclass
class Sitl:
    proc: subprocess.Popen
    gcs: int  #: where its ground-station telemetry goes (the test listens there)
    api: int  #: where its API telemetry goes
    gcs_local: int = 0  #: the vehicle's own ports
    api_local: int = 0
    sysid: int = 1
    lines: list[str] = field(default_factory=list)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> int:
        return stop_process(self.proc, sig, timeout)

    def output(self) -> str:
        """Everything printed so far (after stop: all of it)."""
        return "\n".join(self.lines)


def _reader(proc: subprocess.Popen, lines: list[str], ready: threading.Event, marker: str
            ) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line.rstrip("\n"))
        if line.startswith(marker):
            ready.set()
    ready.set()  # it ended: the caller looks at the return code


@contextmanager
def sitl(*extra: str, speed: str = "max", instance: int = 0, zenoh: bool = False,
         timeout: float = 120.0) -> Iterator[Sitl]:
    """Start ``morphquad sitl`` on fresh ports; stop it on the way out, whatever happens."""
    gcs, api = free_udp_port(), free_udp_port()
    args = [sys.executable, "-m", "gcs_scripts.cli", "sitl", "--instance", str(instance),
            "--speed", speed, "--gcs", f"127.0.0.1:{gcs}", "--api", f"127.0.0.1:{api}",
            "--gcs-local", "0", "--api-local", "0", *extra]
    if not zenoh:
        args.append("--no-zenoh")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    lines: list[str] = []
    ready = threading.Event()
    api_off = any(a == "--api" and b == "off" for a, b in zip(extra, extra[1:], strict=False))
    marker = "MAVLink gcs link" if api_off else "MAVLink api link"
    threading.Thread(target=_reader, args=(proc, lines, ready, marker), daemon=True).start()
    s = Sitl(proc, gcs, api, sysid=instance + 1, lines=lines)
    try:
        if not ready.wait(timeout) or proc.poll() is not None:
            raise RuntimeError("sitl did not start:\n" + "\n".join(lines))
        for line in lines:
            m = re.search(r"MAVLink (gcs|api) link: .* listening on udp [\d.]+:(\d+)", line)
            if m:
                setattr(s, f"{m.group(1)}_local", int(m.group(2)))
        yield s
    finally:
        s.stop()
        time.sleep(0.05)  # let the reader thread take the last lines
