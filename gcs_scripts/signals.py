"""Ctrl-C and SIGTERM in the long-running ground commands (capture, view, swarm): a request
to stop, so that each ends cleanly and keeps what it recorded."""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_signals(on_signal: Callable[[int], None]) -> Iterator[None]:
    """Call ``on_signal(signum)`` on SIGINT or SIGTERM while inside; the previous handlers
    come back on leaving, however it is left."""
    def handler(signum: int, _frame: object) -> None:
        on_signal(signum)

    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
