"""What a command handler is given and what it answers: the normalised ``Command``, its
``Ack`` (a MAV_RESULT, the reason a refusal gives, the progress of a running command), and the
number checks every handler uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link
from autopilot.modes.base import Refusal

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS


@dataclass
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float  #: COMMAND_INT: x as a float (degE7 / raw)
    p6: float
    p7: float
    frame: int | None  #: None for COMMAND_LONG
    x: int | None  #: COMMAND_INT raw x, y
    y: int | None
    src_system: int
    src_component: int
    confirmation: int
    link: Link
    t_us: int


@dataclass
class Ack:
    result: int
    reason: str | None = None
    progress: int = 0


def ok() -> Ack:
    return Ack(ACCEPTED)


def denied(reason: str) -> Ack:
    return Ack(DENIED, reason)


def from_refusal(refusal: Refusal | None) -> Ack:
    if refusal is None:
        return ok()
    return Ack(TEMPORARILY_REJECTED if refusal.temporary else DENIED, refusal.reason)


def finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


class _Acked(Ack):
    """Marker: the handler already sent its ACK (before the message it answers with)."""


ACKED = _Acked(ACCEPTED)
