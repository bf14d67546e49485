"""Starting ``morphquad`` commands as child processes and stopping them again, by their pid:
the one SITL spawner of the ground side (``morphquad fly --spawn``, ``morphquad swarm``, the
SITL bench and the tests).

A SITL is started with ``--status-file``: it writes one JSON object there when its loop runs
(pid, system id, the MAVLink sockets and the Zenoh endpoints it bound; see ``sitl.process``)
and again when it stops (with the run's summary). The spawner waits for that file, never for
printed lines. What a child prints (stdout and stderr together) is read line by line on a
thread, kept, and handed to ``on_line``, each line marked if it is one of the start-up lines
the SITL lists in its status (``banner``); a SITL that ends before it is up is reported with
its last lines.
"""

from __future__ import annotations

import collections
import ctypes
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from autopilot.wire import ZENOH_PORT_BASE
from gcs_scripts.link.ports import free_port, port_is_free

#: How a ``morphquad`` command is run as a child: the same interpreter, the cli module.
MORPHQUAD = (sys.executable, "-m", "gcs_scripts.cli")
#: Instances tried for a vehicle of ``spawn_sitl`` (clear of the usual 0..9 of hand-started
#: ones).
SPAWN_INSTANCES = range(40, 200)
#: Instances tried when others take their Zenoh port as they start.
SPAWN_ATTEMPTS = 5
#: ``on_line(line, banner)``: a line the child printed; ``banner`` for a SITL's start-up lines
#: (where to connect), which its status lists.
LineSink = Callable[[str, bool], None]


class SitlStartError(RuntimeError):
    """A SITL ended (or stayed silent) before it was up; the message holds its last lines."""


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


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when its parent dies, however it dies (Linux), so
    that a launcher killed outright leaves no vehicle behind."""
    try:
        libc = ctypes.CDLL(None)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class Child:
    """A ``morphquad`` command run as a child process; its output read on a thread.

    ``own_group`` puts it in a process group of its own (a Ctrl-C in the terminal does not
    reach it: the launcher stops it); ``die_with_parent`` has the kernel send it SIGTERM when
    the launcher dies. With ``die_with_parent``, start every child with ``read=False`` and call
    ``start_reading()`` after the last one is forked (``preexec_fn`` is not safe while other
    threads run).
    """

    def __init__(self, args: Sequence[str], *, on_line: LineSink | None = None,
                 keep_lines: int | None = None, cwd: str | os.PathLike | None = None,
                 env: dict[str, str] | None = None, own_group: bool = False,
                 die_with_parent: bool = False, read: bool = True) -> None:
        self.args = list(args)
        self.lines: collections.deque[str] = collections.deque(maxlen=keep_lines)
        self.changed = threading.Condition()  #: notified at every line and at the end
        self.ended = threading.Event()
        self._on_line = on_line
        self._pending = b""
        self.process = subprocess.Popen(
            [*MORPHQUAD, *self.args], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, cwd=cwd, env=env,
            process_group=0 if own_group else None,
            preexec_fn=_die_with_parent if die_with_parent and sys.platform == "linux" else None)
        self._reader = threading.Thread(target=self._read, daemon=True,
                                        name=f"morphquad-{self.args[0]}-{self.pid}")
        if read:
            self.start_reading()

    @property
    def pid(self) -> int:
        return self.process.pid

    def start_reading(self) -> None:
        self._reader.start()

    # --- the reader thread ----------------------------------------------------------------------

    def _read(self) -> None:
        assert self.process.stdout is not None
        fd = self.process.stdout.fileno()
        while True:
            self._check_ready(fd)
            if select.select([fd], [], [], 0.05)[0]:
                data = os.read(fd, 65536)
                if not data:
                    break
                self._take(data)
        self._take(b"\n" if self._pending else b"")
        self.process.wait()
        self._ended(fd)
        with self.changed:
            self.ended.set()
            self.changed.notify_all()

    def _take(self, data: bytes) -> None:
        *whole, self._pending = (self._pending + data).split(b"\n")
        for raw in whole:
            line = raw.decode("utf-8", "replace").rstrip("\r")
            with self.changed:
                self.lines.append(line)
                self.changed.notify_all()
            self._deliver(line)

    def _deliver(self, line: str) -> None:
        if self._on_line is not None:
            self._on_line(line, False)

    def _check_ready(self, fd: int) -> None:
        """Hook of ``Sitl``: readiness is its status file."""

    def _ended(self, fd: int) -> None:
        """Hook of ``Sitl``: the child has ended and its output is read."""

    # --- waiting, stopping, reporting -------------------------------------------------------------

    def wait_line(self, match: Callable[[str], bool] | str, timeout_s: float = 120.0) -> str:
        """The first line for which ``match`` is true (or that starts with it); AssertionError
        with the whole output if none comes within ``timeout_s`` or the child ends."""
        test = match if callable(match) else (lambda line: line.startswith(match))
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while True:
                for line in self.lines:
                    if test(line):
                        return line
                left = deadline - time.monotonic()
                if self.ended.is_set() or left <= 0:
                    raise AssertionError(f"no line {match!r} (exit {self.process.poll()}):\n"
                                         + self.output())
                self.changed.wait(min(left, 0.5))

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """``sig``, then SIGKILL after ``timeout_s``; waits until its last lines are read."""
        code = stop_process(self.process, sig, timeout_s)
        if self._reader.is_alive():
            self.ended.wait(5.0)
        return code

    def why_ended(self) -> str:
        code = self.process.poll()
        if code is None:
            return "still running"
        if code < 0:
            try:
                return f"killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"killed by signal {-code}"
        return f"exited with code {code}"

    def output(self) -> str:
        """What it printed so far (after ``stop``: all of it, or the last ``keep_lines``)."""
        with self.changed:
            return "\n".join(self.lines)


class Sitl(Child):
    """``morphquad sitl ARGS`` with a status file of its own (in a temporary directory that
    goes when the process has ended). ``status`` is the latest object it wrote: None until it
    is up, then ``"state": "running"``, and ``"stopped"`` with its ``summary`` at the end."""

    def __init__(self, args: Sequence[str], **kwargs: object) -> None:
        self._dir = Path(tempfile.mkdtemp(prefix="morphquad-sitl-"))
        self.status_path = self._dir / "status.json"
        self.status: dict | None = None
        self.ready = threading.Event()
        self._held: list[str] = []  #: lines read before the status says which are its banner
        super().__init__(["sitl", *args, "--status-file", str(self.status_path)],
                         **kwargs)  # type: ignore[arg-type]

    def _load_status(self) -> bool:
        try:
            self.status = json.loads(self.status_path.read_text())
        except FileNotFoundError:
            return False
        return True

    def _deliver(self, line: str) -> None:
        if self.status is None:
            self._held.append(line)
        elif self._on_line is not None:
            self._on_line(line, line in self.status.get("banner", ()))

    def _release(self) -> None:
        held, self._held = self._held, []
        for line in held:
            self._deliver(line)

    def _check_ready(self, fd: int) -> None:
        if not self.ready.is_set() and self._load_status():
            with self.changed:
                self.ready.set()
                self.changed.notify_all()
            self._release()

    def _ended(self, fd: int) -> None:
        if self._load_status():  # the final one (or the first: up and done before we looked)
            self.ready.set()
        else:
            self.status = {}  # never up: every line is delivered as it is
        self._release()
        shutil.rmtree(self._dir, ignore_errors=True)

    def wait_ready(self, timeout_s: float = 120.0) -> dict:
        """Its status once it is up; ``SitlStartError`` with its last lines if it ends first
        or is not up after ``timeout_s`` (it is then stopped)."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while not self.ready.is_set() and not self.ended.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.changed.wait(min(left, 0.5))
        if self.ready.is_set():
            assert self.status is not None
            return self.status
        if self.ended.is_set():
            why = f"morphquad sitl did not start ({self.why_ended()})"
        else:
            self.stop()
            why = f"morphquad sitl not up after {timeout_s:g} s"
        tail = list(self.lines)[-12:]
        raise SitlStartError(why + (": its last lines:\n" + "\n".join(tail) if tail else ""))

    # --- what the status says -------------------------------------------------------------------

    def _running(self) -> dict:
        if not self.status:
            raise RuntimeError("the vehicle is not up (wait_ready first)")
        return self.status

    @property
    def sysid(self) -> int:
        return int(self._running()["sysid"])

    def local_port(self, link: str) -> int | None:
        """The UDP port the vehicle's ``gcs`` or ``api`` link listens on (None: no such link)."""
        entry = self._running()["mavlink"].get(link)
        return None if entry is None else int(entry["local"][1])

    def remote(self, link: str) -> tuple[str, int] | None:
        """Where the vehicle's ``gcs`` or ``api`` link sends its telemetry."""
        entry = self._running()["mavlink"].get(link)
        if entry is None or entry["remote"] is None:
            return None
        host, port = entry["remote"]
        return str(host), int(port)

    @property
    def zenoh_endpoints(self) -> list[str]:
        """The endpoints its Zenoh session listens on (none without a bus, or as a client)."""
        zenoh = self._running()["zenoh"]
        return [] if zenoh is None else list(zenoh["listen"])


def spawn_sitl(speed: str, controller: str | None = None, extra: Sequence[str] = (),
               timeout_s: float = 120.0) -> Sitl:
    """A vehicle for one script: ``morphquad sitl`` on a free instance (its Zenoh port free),
    its ground-station telemetry to a free UDP port on loopback (where the script listens), no
    API link, what it prints forwarded to our stderr. Returns once it is up. An instance whose
    Zenoh port another process took between the check and the bind is left for the next."""
    taken: set[int] = set()
    for _ in range(SPAWN_ATTEMPTS):
        instance = next((n for n in SPAWN_INSTANCES
                         if n not in taken and port_is_free(ZENOH_PORT_BASE + n, tcp=True)), None)
        if instance is None:
            raise SitlStartError("no free Zenoh port for a spawned vehicle")
        args = ["--instance", str(instance), "--speed", speed, "--gcs",
                f"127.0.0.1:{free_port()}", "--gcs-local", "0", "--api", "off"]
        if controller is not None:
            args += ["--controller", controller]
        sitl = Sitl([*args, *extra],
                    on_line=lambda line, _before: print(line, file=sys.stderr, flush=True))
        try:
            sitl.wait_ready(timeout_s)
        except SitlStartError as exc:
            if "Address already in use" not in str(exc):
                raise
            taken.add(instance)
            continue
        return sitl
    raise SitlStartError(f"instances {sorted(taken)}: their Zenoh ports were taken as they "
                         "started")
