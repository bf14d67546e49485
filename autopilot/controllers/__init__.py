"""Controllers, one module each, found by the registry (``registry.py``) with any installed
plug-in of the entry-point group ``morphquad.controllers``; ``base.py`` says what a controller
declares, ``kernel.py`` is the backstepping structure the paper's two share."""

from autopilot.controllers.base import Controller
from autopilot.controllers.registry import (
    ENTRY_POINT_GROUP,
    controller_names,
    controller_specs,
    controllers,
    describe,
    make_controller,
    register,
)

__all__ = ["ENTRY_POINT_GROUP", "Controller", "controller_names", "controller_specs",
           "controllers", "describe", "make_controller", "register"]
