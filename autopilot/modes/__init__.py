"""The flight modes (PX4's Takeoff, Hold, Position, Offboard, Mission, Return, Land, Orbit) as
the autopilot's Guidance: see ``commander``."""

from autopilot.modes.base import Refusal
from autopilot.modes.commander import Commander
from autopilot.modes.offboard import Setpoint

__all__ = ["Commander", "Refusal", "Setpoint"]
