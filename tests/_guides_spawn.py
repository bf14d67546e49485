"""``morphquad`` subprocesses for the multi-vehicle, router and guide tests, through the
product's ``gcs_scripts.fleet.spawn.Child`` (lines read in a thread, a stop by pid: SIGTERM,
wait, SIGKILL). ``swarm()`` starts ``morphquad swarm`` on fresh ports and knows its vehicles'
pids, so a test can check that none is left afterwards."""

from __future__ import annotations

import os
import re
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from _sitl_process import ROOT

from gcs_scripts.fleet.spawn import Child
from gcs_scripts.link.ports import free_port

_VEHICLE_LINE = re.compile(r"^vehicle (\d+): system id (\d+), pid (\d+)")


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


def start(*args: str, env: dict[str, str] | None = None) -> Child:
    """Start ``morphquad ARGS`` (as ``python -m gcs_scripts.cli``) and read its lines."""
    return Child(args, cwd=ROOT, env=env)


@contextmanager
def spawned(*args: str, ready: str | None = None, timeout_s: float = 120.0
            ) -> Iterator[Child]:
    """``start`` as a context: waits for a line starting with ``ready``, stops it on exit."""
    s = start(*args)
    try:
        if ready is not None:
            s.wait_line(ready, timeout_s)
        yield s
    finally:
        s.stop(signal.SIGTERM, 60.0)


@dataclass
class SwarmRun:
    """A ``morphquad swarm`` under test: its process, ports and its vehicles' pids."""

    spawned: Child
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
    gcs, api = free_port(), free_port(count=count)
    args = ["swarm", "--count", str(count), "--speed", speed, "--local-ports", "any",
            "--gcs", f"127.0.0.1:{gcs}", "--api", f"127.0.0.1:{api}"]
    z = None
    if zenoh:
        z = free_port(tcp=True, count=count)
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
        s.stop(signal.SIGTERM, 60.0)
        for pid in wait_gone(list(run.pids.values()), 5.0):
            os.kill(pid, signal.SIGKILL)  # only if the swarm failed to: the test then fails
