"""A real MAVProxy (from the test extra) driven over its console: headless (``--non-interactive``
is not used: commands go to its stdin as a user types them), its HOME a temporary directory so
that no ``~/.mavproxy`` of the user's is read or written, stopped by pid."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path


def mavproxy_path() -> str:
    """``mavproxy.py`` of this interpreter's environment (or $MORPHQUAD_MAVPROXY)."""
    found = os.environ.get("MORPHQUAD_MAVPROXY") or shutil.which(
        "mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which("mavproxy.py")
    assert found, "MAVProxy is not installed: it is part of the test extra"
    return found


def _squash(text: str) -> str:
    return " ".join(text.split())


class Mavproxy:
    """``mavproxy.py --master=MASTER`` in ``home``; ``out`` holds every line it printed."""

    def __init__(self, master: str, home: Path) -> None:
        env = {k: v for k, v in os.environ.items()
               if k != "MAVLINK20" and not k.startswith("MORPHQUAD_")}
        env["HOME"] = str(home)
        self.proc = subprocess.Popen([mavproxy_path(), f"--master={master}"], cwd=home,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env)
        self.out: list[str] = []
        threading.Thread(target=lambda: self.out.extend(self.proc.stdout), daemon=True).start()

    def wait_for(self, match, start: int = 0, timeout_s: float = 30.0) -> None:  # noqa: ANN001
        """Until a line from ``start`` on satisfies ``match`` (a callable or a substring,
        compared with runs of blanks squashed); AssertionError with what it printed."""
        test = match if callable(match) else (lambda x: _squash(match) in _squash(x))
        end = time.monotonic() + timeout_s
        while not any(test(x) for x in self.out[start:]):
            assert time.monotonic() < end, f"expected {match!r}, got:\n" + "".join(
                self.out[start:])
            time.sleep(0.2)

    def connected(self, timeout_s: float = 60.0) -> None:
        """Until it has the vehicle's parameter list."""
        self.wait_for(lambda x: "Received" in x and "parameters" in x, 0, timeout_s)

    def command(self, line: str, *expected: str, timeout_s: float = 30.0) -> int:
        """Type ``line``; wait for every ``expected`` text after it. Returns where its answer
        starts in ``out``."""
        start = len(self.out)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        for e in expected:
            self.wait_for(e, start, timeout_s)
        return start

    def since(self, start: int) -> str:
        return "".join(self.out[start:])

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)
