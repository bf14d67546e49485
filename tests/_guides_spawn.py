"""``morphquad`` subprocesses for the multi-vehicle, router and guide tests: runs of free ports,
a command whose lines are read in a thread, and a stop that always happens (by pid: SIGTERM,
wait, SIGKILL). ``swarm()`` starts ``morphquad swarm`` on fresh ports and knows its vehicles'
pids, so a test can check that none is left afterwards."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from _sitl_process import _PORT_LOCK, _USED

from gcs_scripts.fleet.spawn import stop_process

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_VEHICLE_LINE = re.compile(r"^vehicle (\d+): system id (\d+), pid (\d+)")


def _free(port: int, kind: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_port_run(count: int, tcp: bool = False) -> int:
    """The first of ``count`` consecutive ports free right now on 127.0.0.1 (UDP, or TCP with
    ``tcp``) and not handed out before in this test session."""
    kind = socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM
    with _PORT_LOCK:
        for _ in range(200):
            probe = socket.socket(socket.AF_INET, kind)
            probe.bind(("127.0.0.1", 0))
            base = probe.getsockname()[1]
            probe.close()
            ports = range(base, base + count)
            if base + count <= 65535 and not _USED.intersection(ports) and all(
                    _free(p, kind) for p in ports):
                _USED.update(ports)
                return base
    raise RuntimeError(f"no run of {count} free ports")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` still exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"


def wait_gone(pids: list[int], timeout_s: float = 30.0) -> list[int]:
    """Wait until none of ``pids`` is alive; the ones still alive after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if pid_alive(p)]
        if not alive:
            return []
        time.sleep(0.05)
    return [p for p in pids if pid_alive(p)]


@dataclass
class Spawned:
    """A running ``morphquad`` command and everything it printed (stdout and stderr)."""

    proc: subprocess.Popen
    lines: list[str] = field(default_factory=list)
    changed: threading.Condition = field(default_factory=threading.Condition)
    ended: bool = False

    @property
    def pid(self) -> int:
        return self.proc.pid

    def wait_line(self, match: Callable[[str], bool] | str, timeout_s: float = 120.0) -> str:
        """The first line for which ``match`` is true (or that starts with it)."""
        test = match if callable(match) else (lambda line: line.startswith(match))
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while True:
                for line in self.lines:
                    if test(line):
                        return line
                left = deadline - time.monotonic()
                if self.ended or left <= 0:
                    raise AssertionError(f"no line {match!r} (exit {self.proc.poll()}):\n"
                                         + self.output())
                self.changed.wait(min(left, 0.5))

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 60.0) -> int:
        return stop_process(self.proc, sig, timeout_s)

    def output(self) -> str:
        return "\n".join(self.lines)


def _read(s: Spawned) -> None:
    assert s.proc.stdout is not None
    for raw in s.proc.stdout:
        with s.changed:
            s.lines.append(raw.rstrip("\n"))
            s.changed.notify_all()
    with s.changed:
        s.ended = True
        s.changed.notify_all()


def start(*args: str, env: dict[str, str] | None = None) -> Spawned:
    """Start ``morphquad ARGS`` (as ``python -m gcs_scripts.cli``) and read its lines."""
    proc = subprocess.Popen([sys.executable, "-m", "gcs_scripts.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=ROOT, env=env, stdin=subprocess.DEVNULL)
    s = Spawned(proc)
    threading.Thread(target=_read, args=(s,), daemon=True).start()
    return s


@contextmanager
def spawned(*args: str, ready: str | None = None, timeout_s: float = 120.0
            ) -> Iterator[Spawned]:
    """``start`` as a context: waits for a line starting with ``ready``, stops it on exit."""
    s = start(*args)
    try:
        if ready is not None:
            s.wait_line(ready, timeout_s)
        yield s
    finally:
        s.stop()
        time.sleep(0.05)  # the reader takes the last lines


@dataclass
class SwarmRun:
    """A ``morphquad swarm`` under test: its process, ports and its vehicles' pids."""

    spawned: Spawned
    count: int
    gcs: int  #: the one ground-station port every vehicle sends to
    api: int  #: API port of the first vehicle (vehicle i: api + i)
    zenoh: int | None  #: Zenoh port of the first vehicle (vehicle i: zenoh + i)
    pids: dict[int, int] = field(default_factory=dict)  #: system id -> pid

    def output(self) -> str:
        return self.spawned.output()


@contextmanager
def swarm(count: int, *extra: str, speed: str = "max", zenoh: bool = False,
          timeout_s: float = 180.0) -> Iterator[SwarmRun]:
    """``morphquad swarm --count COUNT`` on fresh ports (any local ports), until every vehicle
    is up; on exit the swarm is stopped and any vehicle still alive is killed by its pid."""
    gcs, api = free_port_run(1), free_port_run(count)
    args = ["swarm", "--count", str(count), "--speed", speed, "--local-ports", "any",
            "--gcs", f"127.0.0.1:{gcs}", "--api", f"127.0.0.1:{api}"]
    z = None
    if zenoh:
        z = free_port_run(count, tcp=True)
        args += ["--zenoh-port", str(z)]
    else:
        args.append("--no-zenoh")
    s = start(*args, *extra)
    run = SwarmRun(s, count, gcs, api, z)
    try:
        deadline = time.monotonic() + timeout_s
        while len(run.pids) < count:
            line = s.wait_line(lambda ln: (m := _VEHICLE_LINE.match(ln)) is not None
                               and int(m.group(2)) not in run.pids,
                               max(1.0, deadline - time.monotonic()))
            m = _VEHICLE_LINE.match(line)
            run.pids[int(m.group(2))] = int(m.group(3))
        yield run
    finally:
        s.stop()
        for pid in wait_gone(list(run.pids.values()), 5.0):
            os.kill(pid, signal.SIGKILL)  # only if the swarm failed to: the test then fails
        time.sleep(0.05)
