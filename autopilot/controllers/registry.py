"""The registry of controllers: found, checked, numbered; CTL_TYPE is made from it.

Found in two places, once per process, the first time anyone asks: every module of this
package (a module registers its controller with ``@register`` when imported), and every
installed distribution that declares a ``Controller`` subclass under the entry-point group
``morphquad.controllers``, e.g. in its pyproject.toml::

    [project.entry-points."morphquad.controllers"]
    mine = "mine_package.module:MyController"

A plug-in that cannot be used (import error, bad parameter spec, name clash) is left out with
one line of warning naming it; the others still work.

Numbering (CTL_TYPE): the controllers of this package at the ``ctl_type`` they declare (0 st,
1 backstepping: saved parameter files and ground stations depend on it), then the others by
name.
"""

from __future__ import annotations

import importlib
import logging
import pkgutil
import re
from importlib.metadata import entry_points

import numpy as np

from autopilot.controllers.base import GAIN_PRESETS, PAPER_GAINS, Controller
from autopilot.params import MORPHING_SPECS, ParamSpec, ParamTable

ENTRY_POINT_GROUP = "morphquad.controllers"
_PACKAGE = __name__.rsplit(".", 1)[0]
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.-]{0,31}")
_RESERVED = {"CTL_TYPE", *(s.name for s in MORPHING_SPECS)}

log = logging.getLogger("morphquad.controllers")
_registered: dict[str, type[Controller]] = {}
_discovered = False


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator: add a controller to the registry; ValueError saying what is wrong
    with it (its name, its parameters, its CTL_TYPE). Registering the same class again is a
    no-op."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"{cls!r} is not a Controller subclass")
    if _registered.get(cls.name) is cls:
        return cls
    _check(cls)
    _registered[cls.name] = cls
    return cls


def _check(cls: type[Controller]) -> None:
    name = cls.name
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"controller name {name!r} must be a letter then up to 31 letters, "
                         "digits, '_', '-' or '.'")
    if name in _registered:
        other = _registered[name]
        raise ValueError(f"controller name {name!r} is taken by "
                         f"{other.__module__}.{other.__qualname__}")
    if cls.tick is not None and not callable(cls.tick):
        raise ValueError(f"controller {name!r}: tick must be a compiled function or None")
    if cls.ctl_type is not None:
        if not cls.__module__.startswith(_PACKAGE + "."):
            raise ValueError(f"controller {name!r}: ctl_type is for the controllers of "
                             f"{_PACKAGE} (plug-ins are numbered after them, by name)")
        taken = [c.name for c in _registered.values() if c.ctl_type == cls.ctl_type]
        if taken:
            raise ValueError(f"controller {name!r}: ctl_type {cls.ctl_type} is {taken[0]}'s")
    if not isinstance(cls.params, tuple | list):
        raise ValueError(f"controller {name!r}: params must be a tuple of ParamSpec")
    declared = {s.name: s for c in _registered.values() for s in c.params}
    seen: set[str] = set()
    for spec in cls.params:
        if not isinstance(spec, ParamSpec):
            raise ValueError(f"controller {name!r}: parameter {spec!r} is not a ParamSpec")
        if spec.name in seen:
            raise ValueError(f"controller {name!r}: parameter {spec.name} listed twice")
        seen.add(spec.name)
        if spec.name in _RESERVED:
            raise ValueError(f"controller {name!r}: parameter {spec.name} belongs to the "
                             "autopilot")
        if spec.name in declared and declared[spec.name] != spec:
            raise ValueError(f"controller {name!r}: parameter {spec.name} clashes with "
                             "another controller's")
    _check_presets(cls)


def _check_presets(cls: type[Controller]) -> None:
    """A preset names a known preset and sets only the controller's own parameters, within
    their ranges, to the values any other controller's same preset gives them (a parameter
    shared by two controllers, such as CTL_KAP_*, has one value per preset)."""
    name, own = cls.name, {s.name: s for s in cls.params}
    if not isinstance(cls.presets, dict):
        raise ValueError(f"controller {name!r}: presets must be a dict of preset -> values")
    for preset, values in cls.presets.items():
        if preset not in GAIN_PRESETS or preset == PAPER_GAINS:
            raise ValueError(f"controller {name!r}: preset {preset!r} is not one of "
                             f"{', '.join(p for p in GAIN_PRESETS if p != PAPER_GAINS)} "
                             "(paper is the parameters' defaults)")
        for param, value in values.items():
            if param not in own:
                raise ValueError(f"controller {name!r}: preset {preset} sets {param}, "
                                 "not one of its parameters")
            reason = own[param].check(value)
            if reason is not None:
                raise ValueError(f"controller {name!r}: preset {preset}: {reason}")
            for other in _registered.values():
                theirs = other.presets.get(preset, {}).get(param)
                if theirs is not None and theirs != value:
                    raise ValueError(f"controller {name!r}: preset {preset} sets {param} = "
                                     f"{value:g}, {other.name} sets it to {theirs:g}")


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    _discovered = True
    package = importlib.import_module(_PACKAGE)
    for module in sorted(m.name for m in pkgutil.iter_modules(package.__path__)):
        importlib.import_module(f"{_PACKAGE}.{module}")
    for point in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda p: p.name):
        _load_plugin(point)


def _load_plugin(point) -> None:  # noqa: ANN001 (importlib.metadata.EntryPoint)
    what = f"controller plug-in {point.name!r} ({point.value})"
    try:
        cls = point.load()
    except Exception as exc:  # noqa: BLE001 - a broken plug-in must not stop the others
        return _warn(f"{what} not loaded: {type(exc).__name__}: {exc}")
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        return _warn(f"{what} not loaded: {cls!r} is not a Controller subclass")
    if _registered.get(cls.name) is cls:  # its module registered it with @register
        return None
    if not cls.name:
        cls.name = point.name
    elif cls.name != point.name:
        return _warn(f"{what} not loaded: the class calls itself {cls.name!r}")
    try:
        register(cls)
    except ValueError as exc:
        _warn(f"{what} not loaded: {exc}")


def _warn(text: str) -> None:
    log.warning("morphquad: %s", " ".join(text.split()))


def controllers() -> list[type[Controller]]:
    """Every registered controller, in CTL_TYPE order."""
    _discover()
    numbered = sorted((c for c in _registered.values() if c.ctl_type is not None),
                      key=lambda c: c.ctl_type)
    others = sorted((c for c in _registered.values() if c.ctl_type is None),
                    key=lambda c: c.name)
    return numbered + others


def controller_names() -> list[str]:
    """The names, in CTL_TYPE order: ``controller_names()[CTL_TYPE]``."""
    return [c.name for c in controllers()]


def describe() -> str:
    """The registered controllers with the first line of their doc, for a command line's help:
    ``"st: ..., backstepping: ..."``."""
    lines = []
    for cls in controllers():
        doc = (cls.__doc__ or "").strip().splitlines()
        lines.append(f"{cls.name}: {doc[0].rstrip('.')}" if doc else cls.name)
    return "; ".join(lines)


def make_controller(name: str, params: ParamTable, airframe_packed: np.ndarray) -> Controller:
    """The controller registered under ``name``; ValueError listing the valid names."""
    by_name = {c.name: c for c in controllers()}
    if name not in by_name:
        raise ValueError(f"unknown controller {name!r} (choose from {', '.join(by_name)})")
    cls = by_name[name]
    missing = [s.name for s in cls.params if s.name not in params]
    if missing:
        raise ValueError(f"controller {name!r}: the parameter table lacks {', '.join(missing)}")
    return cls(params, airframe_packed)


def check_gains(name: object) -> str:
    """``name`` if it is a gain preset; ValueError listing them otherwise."""
    if name not in GAIN_PRESETS:
        raise ValueError(f"gains {name!r} unknown (choose from {', '.join(GAIN_PRESETS)})")
    return str(name)


def gain_preset(name: str) -> dict[str, float]:
    """The on-board parameter values of the gain preset ``name``: every parameter that any
    preset of any registered controller sets, at this preset's value or else its default
    (``paper``: all defaults), so that setting a preset on a vehicle flying another one
    leaves nothing of the other; ValueError for an unknown preset."""
    check_gains(name)
    values: dict[str, float] = {}
    for cls in controllers():
        defaults = {s.name: s.default for s in cls.params}
        for preset in cls.presets.values():
            values.update({p: defaults[p] for p in preset})
    for cls in controllers():
        values.update(cls.presets.get(name, {}))
    return values


def controller_specs() -> tuple[ParamSpec, ...]:
    """CTL_TYPE, then every controller's parameters in CTL_TYPE order (each name once)."""
    ordered = controllers()
    meaning = ", ".join(f"{i} {c.name}" for i, c in enumerate(ordered))
    specs = [ParamSpec("CTL_TYPE", 0, 0, max(len(ordered) - 1, 0), "",
                       f"controller: {meaning}", integer=True)]
    seen = {"CTL_TYPE"}
    for cls in ordered:
        for spec in cls.params:
            if spec.name not in seen:
                seen.add(spec.name)
                specs.append(spec)
    return tuple(specs)
