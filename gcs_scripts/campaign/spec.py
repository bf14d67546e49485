"""A campaign spec (docs/campaigns.md): which flights, under which drawn parameters.

A spec is a TOML file; ``load_spec`` reads it into a plain, self-contained dict (the base world
file inlined) and ``parse_spec`` checks that dict into a ``CampaignSpec``. The dict is what the
Dask workers receive and what ``DIR/campaign.json`` keeps, so a campaign can be resumed or one
of its flights replayed without the original files. Every error is one line naming the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from autopilot.controllers import controller_names, gain_preset
from autopilot.params import ParamSpec
from autopilot.vehicle import onboard_specs
from gcs_scripts.campaign.sampling import Distribution, parse_distribution
from sitl.config import SimConfig, config_from_dict, load_config
from sitl.scenarios import SCENARIOS
from sitl.worlds import WORLDS

#: The keys of a spec's top level (``[parameters]``, ``[presets]``, ``[success]`` are tables).
TOP_KEYS = ("name", "seed", "samples", "scenarios", "controllers", "world", "params",
            "duration_s", "parameters", "presets", "success", "base_world", "gains")
#: World sections the scenario sets itself (the offline run starts where the scenario does).
SCENARIO_SECTIONS = ("initial",)
MAX_SAMPLES = 10_000_000
#: An optional world section (None when unset) and the property that stands for it then.
UNSET_SECTIONS = {"believed": "believed_airframe"}


class SpecError(ValueError):
    """A spec that cannot be flown; the message is one line naming the key."""


def _keyed(table: str, key: str, message: str) -> SpecError:
    """``table.key: message``, without naming the key twice when the message does."""
    return SpecError(f"{table}: {message}" if key in message else f"{table}.{key}: {message}")


@dataclass(frozen=True)
class Case:
    """A flown controller: a registered controller with on-board parameter overrides (a gain
    preset), under the label that names it in the table."""

    label: str
    controller: str
    params: dict[str, float]


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    seed: int
    samples: int  #: parameter draws; every draw is flown by each scenario x case
    scenarios: tuple[str, ...]
    cases: tuple[Case, ...]
    world: str
    base: SimConfig  #: the world the distributions start from
    duration_s: float | None  #: fly only the first seconds of each scenario
    parameters: dict[str, Distribution]
    success: dict[str, float]  #: metric -> upper bound a successful flight stays within
    source: dict  #: the self-contained dict this spec was parsed from

    @property
    def flights(self) -> int:
        return self.samples * len(self.scenarios) * len(self.cases)

    def row(self, row: int) -> tuple[int, str, Case]:
        """(sample, scenario, case) of a row: rows run through the cases, then the scenarios,
        then the samples, so that every case flies the same draws (a paired comparison)."""
        sample, rest = divmod(row, len(self.scenarios) * len(self.cases))
        scen, case = divmod(rest, len(self.cases))
        return sample, self.scenarios[scen], self.cases[case]


def _unreadable(exc: Exception) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text (byte {exc.start})"
    if isinstance(exc, tomllib.TOMLDecodeError):
        return f"not valid TOML: {exc}"
    return str(getattr(exc, "strerror", None) or exc)


def load_spec(path: str | Path) -> dict:
    """The spec file at ``path`` as a self-contained dict (its ``params`` world file read and
    inlined as ``base_world``); SpecError with one line for a file that cannot be read."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SpecError(f"campaign spec {path}: {_unreadable(exc)}") from None
    if "base_world" in data:
        raise SpecError(f"{path}: base_world is written by morphquad; give a file as params")
    world_file = data.pop("params", None)
    if world_file is not None:
        if not isinstance(world_file, str):
            raise SpecError(f"{path}: params must be the path of a world TOML file")
        try:
            data["base_world"] = load_config(path.parent / world_file).to_dict()
        except ValueError as exc:
            raise SpecError(f"{path}: params: {exc}") from None
    try:
        parse_spec(data)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None
    return data


def _integer(data: dict, key: str, default: int, lo: int, hi: int) -> int:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise SpecError(f"{key} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def _names(data: dict, key: str, default: list[str]) -> list[str]:
    value = data.get(key, default)
    if not isinstance(value, list) or not value or \
            not all(isinstance(v, str) for v in value):
        raise SpecError(f"{key} must be a non-empty list of names, got {value!r}")
    if len(set(value)) != len(value):
        raise SpecError(f"{key} names one entry twice: {value!r}")
    return value


def _base_world(data: dict) -> SimConfig:
    world = data.get("world", "paper")
    if world not in WORLDS:
        raise SpecError(f"world must be one of {', '.join(WORLDS)}, got {world!r}")
    base = dict(data.get("base_world") or {})
    if not isinstance(data.get("base_world", {}), dict):
        raise SpecError("base_world must be a table")
    if world != "paper":
        base["world"] = world
    try:
        return config_from_dict(base)
    except ValueError as exc:
        raise SpecError(f"base world: {exc}") from None


def _cases(data: dict, specs: dict[str, ParamSpec]) -> tuple[Case, ...]:
    known = controller_names()
    presets = data.get("presets", {})
    if not isinstance(presets, dict):
        raise SpecError("presets must be a table of [presets.NAME] tables")
    cases = []
    gains = _gains(data.get("gains"), "gains")
    for label in _names(data, "controllers", known[:1]):
        if label in presets:
            preset = dict(presets[label]) if isinstance(presets[label], dict) else None
            if preset is None:
                raise SpecError(f"presets.{label} must be a table")
            controller = preset.pop("controller", None)
            if controller not in known:
                raise SpecError(f"presets.{label}.controller must be one of "
                                f"{', '.join(known)}, got {controller!r}")
            params = _gains(preset.pop("gains", None), f"presets.{label}.gains") or dict(gains)
            for name, value in preset.items():
                spec = specs.get(name)
                if spec is None or name == "CTL_TYPE":
                    raise SpecError(f"presets.{label}: unknown on-board parameter {name!r}")
                reason = spec.check(value) if not isinstance(value, bool) else "not a number"
                if reason:
                    raise _keyed(f"presets.{label}", name, reason)
                params[name] = float(value)
            cases.append(Case(label, controller, params))
        elif label in known:
            cases.append(Case(label, label, dict(gains)))
        else:
            raise SpecError(f"controllers: {label!r} is neither a controller "
                            f"({', '.join(known)}) nor a [presets.{label}] table")
    unused = set(presets) - {c.label for c in cases}
    if unused:
        raise SpecError(f"presets {', '.join(sorted(unused))} are not named in controllers")
    return tuple(cases)


def _gains(name: object, key: str) -> dict[str, float]:
    """The on-board values of the gain preset ``name`` (none given: {}, the world's)."""
    if name is None:
        return {}
    try:
        return gain_preset(name)  # type: ignore[arg-type]
    except ValueError as exc:
        raise SpecError(f"{key}: {exc}") from None


def world_field(base: SimConfig, key: str) -> tuple[str, str, Any] | None:
    """(section, field, base value) of a world key ``section.field``, None if it is not one."""
    section, dot, name = key.partition(".")
    if not dot or section not in {f.name for f in fields(base)}:
        return None
    part = getattr(base, section)
    if part is None and section in UNSET_SECTIONS:
        part = getattr(base, UNSET_SECTIONS[section])
    if not is_dataclass(part) or name not in {f.name for f in fields(part)}:
        return None
    return section, name, getattr(part, name)


def apply_world(base: SimConfig, values: dict[str, Any]) -> SimConfig:
    """``base`` with world keys set: {"airframe.m_body": 0.6, ...}; a number given to a
    vector field sets every component. ValueError naming the field for a refused value."""
    data: dict[str, dict] = {}
    for key, value in values.items():
        section, name, current = world_field(base, key)  # type: ignore[misc]
        if isinstance(current, tuple) and not isinstance(value, list | tuple):
            value = (value,) * len(current)
        data.setdefault(section, {})[name] = value
    return config_from_dict(data, base)


def draw_value(dist: Distribution, value: Any, base: Any) -> Any:
    """What a draw ``value`` of ``dist`` sets, given the base value: the value itself, or
    for a relative distribution the base times it (every component of a vector)."""
    if not dist.relative:
        return value
    if isinstance(base, tuple):
        return tuple(b * value for b in base)
    return base * value


def _check_world_key(key: str, dist: Distribution, base: SimConfig) -> None:
    section, name, current = world_field(base, key)  # type: ignore[misc]
    if section in SCENARIO_SECTIONS:
        raise SpecError(f"parameters.{key}: the scenario sets [{section}] itself")
    numeric = isinstance(current, int | float | tuple) and not isinstance(current, bool)
    if dist.relative and not numeric:
        raise SpecError(f"parameters.{key}: relative needs a numeric field, "
                        f"{key} is {current!r}")
    for value in dist.extremes():
        try:
            apply_world(base, {key: draw_value(dist, value, current)})
        except (ValueError, TypeError) as exc:
            raise _keyed("parameters", key, str(exc)) from None


def _check_together(base: SimConfig, parameters: dict[str, Distribution]) -> None:
    """The world keys set at once (each at its first value): rules between sections hold."""
    values = {}
    for key, dist in parameters.items():
        field = world_field(base, key)
        if field is not None:
            values[key] = draw_value(dist, dist.extremes()[0], field[2])
    try:
        apply_world(base, values)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"parameters {', '.join(values)} together: {exc}") from None


def _check_param_key(key: str, dist: Distribution, spec: ParamSpec,
                     cases: tuple[Case, ...]) -> None:
    if key == "CTL_TYPE":
        raise SpecError("parameters.CTL_TYPE: the controllers list chooses the controller")
    for case in cases:
        base = case.params.get(key, spec.default)
        for value in dist.extremes():
            number = draw_value(dist, value, base)
            if isinstance(number, bool) or not isinstance(number, int | float):
                raise SpecError(f"parameters.{key}: {number!r} is not a number")
            reason = spec.check(round(number) if spec.integer else number)
            if reason:
                raise _keyed("parameters", key, reason + (
                    f" (relative to {base:g} of {case.label})" if dist.relative else ""))


def parse_spec(data: dict) -> CampaignSpec:
    """Check a spec dict (``load_spec``'s) into a CampaignSpec; SpecError naming the key."""
    if not isinstance(data, dict):
        raise SpecError("a campaign spec must be a table")
    unknown = set(data) - set(TOP_KEYS)
    if unknown:
        raise SpecError(f"unknown key(s) {', '.join(sorted(unknown))} "
                        f"(valid: {', '.join(TOP_KEYS)})")
    name = data.get("name", "campaign")
    if not isinstance(name, str):
        raise SpecError(f"name must be a string, got {name!r}")
    seed = _integer(data, "seed", 0, 0, 2**63 - 1)
    samples = _integer(data, "samples", 1, 1, MAX_SAMPLES)
    scenarios = _names(data, "scenarios", list(SCENARIOS))
    for s in scenarios:
        if s not in SCENARIOS:
            raise SpecError(f"scenarios: unknown scenario {s!r} "
                            f"(choose from {', '.join(SCENARIOS)})")
    duration = data.get("duration_s")
    if duration is not None and (isinstance(duration, bool)
                                 or not isinstance(duration, int | float)
                                 or not math.isfinite(duration) or duration <= 0):
        raise SpecError(f"duration_s must be a positive number of seconds, got {duration!r}")
    base = _base_world(data)
    specs = {s.name: s for s in onboard_specs()}
    cases = _cases(data, specs)
    table = data.get("parameters", {})
    if not isinstance(table, dict):
        raise SpecError("parameters must be a table of KEY = {dist = ...}")
    parameters = {}
    for key, entry in table.items():
        try:
            dist = parse_distribution(entry)
        except ValueError as exc:
            raise SpecError(f"parameters.{key}: {exc}") from None
        if world_field(base, key) is not None:
            _check_world_key(key, dist, base)
        elif key in specs:
            _check_param_key(key, dist, specs[key], cases)
        else:
            raise SpecError(f"parameters: unknown key {key!r} (a world field SECTION.NAME "
                            "as in sitl/default.toml, e.g. airframe.m_body, or an on-board "
                            "parameter, e.g. CTL_KAP_X)")
        parameters[key] = dist
    _check_together(base, parameters)
    success = data.get("success", {})
    if not isinstance(success, dict) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and not math.isnan(v)
            for v in success.values()):
        raise SpecError("success must be a table of METRIC = upper bound (a number)")
    return CampaignSpec(name, seed, samples, tuple(scenarios), cases,
                        str(data.get("world", "paper")), base,
                        float(duration) if duration is not None else None, parameters,
                        {k: float(v) for k, v in success.items()}, data)
