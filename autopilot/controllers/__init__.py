"""Controllers, one module each, found by the registry (``registry.py``) with any installed
plug-in of the entry-point group ``morphquad.controllers``; ``base.py`` says what a controller
declares, ``kernel.py`` is the backstepping structure the paper's two share."""

from autopilot.controllers.base import GAIN_PRESETS, Controller
from autopilot.controllers.registry import (
    ENTRY_POINT_GROUP,
    check_gains,
    controller_names,
    controller_specs,
    controllers,
    describe,
    gain_preset,
    make_controller,
    register,
)

__all__ = ["ENTRY_POINT_GROUP", "GAIN_PRESETS", "Controller", "check_gains", "controller_names",
           "controller_specs", "controllers", "describe", "gain_preset", "make_controller",
           "register"]
