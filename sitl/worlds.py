"""The two worlds: named presets of the simulated world's parts, chosen by ``--world`` or the
``world`` key of a --params file.

- ``paper``: every realism part off, the defaults of ``sitl/default.toml``: the paper's world,
  Tables 5 and 6 bit for bit.
- ``realistic``: the parts a real vehicle of this size meets, each for the reason given below.

A preset is a --params file in dict form; the user's file is laid over it section by section
and key by key, so every part stays selectable on its own and the file always wins.
"""

from __future__ import annotations

from typing import Any

PAPER, REALISTIC = "paper", "realistic"

#: world name -> sections, as in a --params file (sitl/default.toml documents every key)
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    PAPER: {},
    REALISTIC: {
        # rotors spin up with a lag: model-spec §6's 30 ms, between Gazebo's 12.5/25 ms and
        # PX4 SIH's 50 ms (realism-and-link §4); the paper's rotors are algebraic
        "actuators": {"motor_tau": 0.03},
        # the terms the paper neglects that a morphing frame has (model-spec §3.6, §5.1): J
        # changes as the arms move, the arms' own momentum reacts on the body (only together
        # with J', which conserves the angular momentum), and so does the rotors' spin-up
        "fidelity": {"inertia_rate": True, "arm_momentum": True, "rotor_reaction": True},
        # no model is exact: a payload 5 % of the mass the autopilot does not know of, and an
        # inertia 10 % above the point-mass model's (wires, frame, propellers)
        "mismatch": {"mass": 0.05, "inertia": 0.1},
    },
}
WORLDS = tuple(PRESETS)
#: Sections that are alternatives: a file giving one replaces the preset's other.
_ALTERNATIVES = {"believed": "mismatch", "mismatch": "believed"}


def check_world(name: object) -> str:
    """``name`` if it is a world; ValueError listing the worlds otherwise."""
    if name not in PRESETS:
        raise ValueError(f"world {name!r} unknown (choose from {', '.join(WORLDS)})")
    return str(name)


def with_preset(world: str, data: dict[str, Any]) -> dict[str, Any]:
    """The --params sections ``data`` laid over the preset of ``world``: the file's keys win
    (in nested sections such as ``[sensors.imu]`` too), the preset's other keys stay."""
    preset = {name: keys for name, keys in PRESETS[check_world(world)].items()
              if _ALTERNATIVES.get(name) not in data}
    return _laid_over(preset, data)


def _laid_over(under: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    merged = dict(under)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _laid_over(merged[key], value)
        else:
            merged[key] = value
    return merged
