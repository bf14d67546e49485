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

from autopilot.controllers.base import ROBUST_GAINS

PAPER, REALISTIC = "paper", "realistic"

#: world name -> sections (and top-level keys), as in a --params file (sitl/default.toml
#: documents every key)
PRESETS: dict[str, dict[str, Any]] = {
    PAPER: {},
    REALISTIC: {
        # the rotors' actuator chain (realism-and-link §4): Gazebo's motor lag, 12.5 ms up and
        # 25 ms down; PX4's 400 Hz ESC update; DShot's 2000 throttle steps; and the top speed
        # falling with the battery's voltage as it drains
        "actuators": {"motor_tau": 0.0125, "motor_tau_down": 0.025, "esc_rate": 400.0,
                      "esc_steps": 2000, "voltage_limit": True},
        # a 3 m/s breeze with MIL-F-8785C's light turbulence (sigma_w 0.77 m/s at low
        # altitude); gusts are left to the user. The paper's drag coefficients make wind a weak
        # force (1.7 mN at 3 m/s), so the paper's d1/d2 stay, as the forces nobody modelled
        "wind": {"speed": 3.0, "turbulence": 0.77},
        # the terms the paper neglects that a morphing frame has (model-spec §3.6, §5.1): J
        # changes as the arms move, the arms' own momentum reacts on the body (only together
        # with J', which conserves the angular momentum), and so does the rotors' spin-up
        "fidelity": {"inertia_rate": True, "arm_momentum": True, "rotor_reaction": True},
        # no model is exact: a payload 5 % of the mass the autopilot does not know of, and an
        # inertia 10 % above the point-mass model's (wires, frame, propellers)
        "mismatch": {"mass": 0.05, "inertia": 0.1},
        # an outdoor vehicle's sensors at their datasheet/Gazebo values (sitl/default.toml);
        # motion capture (vision) is the indoor alternative to GPS, on request
        "sensors": {name: {"enabled": True} for name in ("imu", "baro", "mag", "gps", "arms")},
        # and the autopilot flies on its EKF's estimate of them, not on the exact state
        "estimator": "ekf",
        # with the gains derived for this world (docs/gains.md): the paper's crash in it (the
        # rotor lag); --gains or a file's gains key still chooses
        "gains": ROBUST_GAINS,
    },
}
WORLDS = tuple(PRESETS)
#: The compare commands' --world for every world, the paper's first
BOTH = "both"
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
