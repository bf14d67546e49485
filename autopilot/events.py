"""What the vehicle tells the outside: mode changes, arming, arm transitions, failsafes,
mission progress, messages for the operator, one event per transition, worded once.

The autopilot owns the one ``EventHub``; whoever produces a transition (the morphing manager,
the autopilot's arming, the commander) emits it there, and whoever cares subscribes: the MAVLink
vehicle turns events into STATUSTEXT and immediate heartbeats, the commander reacts to a failed
arm transition, the state bus and the offline recorder publish them as the ``event`` topic
(``autopilot.wire`` kinds).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

# Severities, numbered as MAVLink's MAV_SEVERITY (the operator's view of urgency).
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)


class Event(NamedTuple):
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
