"""Controllers, selected by name: ``make_controller("st" | "backstepping", ...)``."""

from autopilot.controllers import structured  # noqa: F401  (registers "st" and "backstepping")
from autopilot.controllers.base import Controller, controller_names, make_controller, register

__all__ = ["Controller", "controller_names", "make_controller", "register"]
