"""What the flight modes share: the base of a mode, the registry, and how a request is refused.

A flight mode is one class in one module of this package, decorated with ``@register``: its
PX4 (main, sub) mode number and name, a few flags that tell the commander how it behaves
(may it be armed in, does it end a takeoff itself, ...) and the hooks the commander calls:
``enter`` when the mode is switched to, ``update`` at every decision step while it runs,
``exit`` when another mode takes over. Modes plan their moves through the commander's
``Navigator`` and reach the rest of the vehicle through the narrow ``ModeHost``. Adding a mode
is adding a module: the commander finds every registered mode of the package.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from autopilot.events import INFO
from autopilot.modes.navigator import FlightState, Navigator
from autopilot.morphing import FoldState
from autopilot.params import ParamTable

ModeKey = tuple[int, int]  #: PX4 (main mode, sub mode), autopilot.wire PX4_*


@dataclass(frozen=True)
class Refusal:
    """Why a request was not carried out; ``temporary`` when retrying later may work."""

    reason: str
    temporary: bool = False


class ModeHost(Protocol):
    """What a mode may use of the commander besides its navigator."""

    p: ParamTable  #: the flight-mode parameters
    nav: Navigator
    flight: FlightState
    home: np.ndarray  #: world ENU [m]
    sensors: np.ndarray | None  #: the vehicle state (None before the first update)
    link_time_scale: float
    attitude_target: object | None  #: offboard attitude setpoints being flown (Offboard's)

    def attitude_envelope(self) -> tuple[float, float]: ...

    @property
    def armed(self) -> bool: ...

    @property
    def flying(self) -> bool: ...

    def switch(self, t_us: int, key: ModeKey, quiet: bool = False, quiet_enter: bool = False,
               force_enter: bool = False) -> None: ...

    def text(self, t_us: int, text: str, severity: int = INFO) -> None: ...

    def emit(self, t_us: int, kind: int, value: float, text: str, severity: int) -> None: ...

    def fold(self, t_us: int, config_id: int, duration_s: float | None) -> Refusal | None: ...

    def set_arm_angle(self, t_us: int, arm: int, angle: float) -> Refusal | None: ...

    def fold_state(self) -> tuple[FoldState, str]: ...


class FlightMode:
    """Base of every flight mode; the defaults are those of a plain positional mode."""

    key: ClassVar[ModeKey]
    name: ClassVar[str]
    #: Why the mode cannot be selected by a mode change (it has a command of its own).
    not_selectable: ClassVar[str | None] = None
    requires_armed: ClassVar[bool] = False  #: entering it is refused while disarmed
    armable: ClassVar[bool] = True  #: arming is allowed while in it
    kept_on_disarm: ClassVar[bool] = False  #: else a disarm falls back to Hold
    keeps_landing: ClassVar[bool] = False  #: a landing in progress goes on in it
    ends_takeoff_itself: ClassVar[bool] = False  #: it says when a takeoff is over
    link_loss_failsafe: ClassVar[bool] = True  #: a lost ground station triggers the failsafe
    handles_fold_failure: ClassVar[bool] = False  #: a failed arm transition is its business

    def __init__(self, host: ModeHost) -> None:
        self.host = host
        self.nav = host.nav

    def can_enter(self, t_us: int) -> Refusal | None:
        """Why switching to the mode is refused now (None: it is not)."""
        return None

    def arm_problem(self, t_us: int) -> str | None:
        """Why arming in this mode is refused now (None: it is not)."""
        return None

    def enter(self, t_us: int) -> None:
        """The mode was switched to: start its behaviour."""

    def on_armed(self, t_us: int) -> None:
        """The vehicle was armed while in the mode."""

    def update(self, t_us: int, s: np.ndarray) -> None:
        """One decision step while the mode runs (armed, not crashed)."""

    def exit(self, t_us: int) -> None:
        """Another mode takes over."""

    def on_disarmed(self, t_us: int) -> None:
        """The vehicle was disarmed while in the mode."""

    def input_lost(self, t_us: int) -> str | None:
        """Why the input the mode flies on is lost (a failsafe follows), or None."""
        return None

    def delays_auto_disarm(self) -> bool:
        """Whether an armed vehicle waiting on the ground is waiting for this mode."""
        return False


class EndOfFlight(FlightMode):
    """Base of the modes that bring the vehicle down (Return, Land): entered only when armed,
    never armed in, a landing goes on through them, a link loss does not interrupt them."""

    requires_armed = True
    armable = False
    keeps_landing = True
    link_loss_failsafe = False


_REGISTRY: dict[ModeKey, type[FlightMode]] = {}


def register(cls: type[FlightMode]) -> type[FlightMode]:
    """Class decorator: make ``cls`` a flight mode of the vehicle."""
    if cls.key in _REGISTRY and _REGISTRY[cls.key] is not cls:
        raise ValueError(f"two flight modes for {cls.key}: {_REGISTRY[cls.key].name}, {cls.name}")
    _REGISTRY[cls.key] = cls
    return cls


def registered_modes() -> dict[ModeKey, type[FlightMode]]:
    """Every flight mode of this package (its modules are imported to find them)."""
    package = importlib.import_module(__package__)
    for info in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{__package__}.{info.name}")
    return dict(_REGISTRY)


def mode_names() -> dict[ModeKey, str]:
    return {key: cls.name for key, cls in registered_modes().items()}
