"""What the flight modes tell the outside: mode changes, arming, failsafes, mission progress,
messages for the operator. The MAVLink link turns them into STATUSTEXT and immediate
heartbeats; the state bus can publish them as its ``event`` topic (``autopilot.wire`` kinds).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

# STATUSTEXT severities (MAV_SEVERITY numbering, the operator's view of urgency).
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)


@dataclass(frozen=True)
class Event:
    t_us: int  #: simulation time
    kind: int  #: autopilot.wire EVENT_*
    value: float  #: kind-specific number (mode, configuration id, item seq, ...)
    text: str  #: for the operator
    severity: int = INFO


Listener = Callable[[Event], None]


class EventHub:
    """Fan-out of events to every subscriber, called synchronously when they happen."""

    def __init__(self) -> None:
        self._listeners: list[Listener] = []

    def subscribe(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def emit(self, event: Event) -> None:
        for listener in self._listeners:
            listener(event)
