"""The rotors' actuator chain (sitl.plant): asymmetric first-order lag, the ESC's update rate
and command resolution, and the speed ceiling of the battery voltage; each on its own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.config import Actuators, Disturbance, Initial, SimConfig, config_from_dict
from sitl.plant import Plant

OFF = Disturbance(kind="off")
HIGH = Initial(position=(0.0, 0.0, 1000.0))  # room to fall or climb for a second
DT_US = 1000


def _plant(**actuators: float) -> Plant:
    return Plant(SimConfig(d1=OFF, d2=OFF, initial=HIGH, actuators=Actuators(**actuators)))


def _rotors(plant: Plant, commands: list[np.ndarray]) -> np.ndarray:
    """The rotor speeds after each step under each command."""
    out = []
    for k, cmd in enumerate(commands):
        plant.step(k * DT_US, DT_US, cmd)
        out.append(plant.state[12:16].copy())
    return np.array(out)


def _cmd(w: float) -> np.ndarray:
    return np.array([w, w, w, w, 0.0, 0.0, 0.0, 0.0])


def test_motor_lag_step_response_has_the_configured_time_constants() -> None:
    """Gazebo's motor model (12.5 ms up, 25 ms down): a step from hover to 400 rad/s and
    back to 200; the time constant recovered from the response, -t / ln(remaining share), is
    the configured one within 0.5 % at every sample of the first 60 ms."""
    plant = _plant(motor_tau=0.0125, motor_tau_down=0.025)
    w0 = plant.state[12]
    up = _rotors(plant, [_cmd(400.0)] * 200)[:, 0]
    t = np.arange(1, 61) * 1e-3
    tau_up = -t / np.log((400.0 - up[:60]) / (400.0 - w0))
    assert tau_up == pytest.approx(np.full(60, 0.0125), rel=5e-3)
    w1 = plant.state[12]
    down = _rotors(plant, [_cmd(200.0)] * 60)[:, 0]
    tau_down = -t / np.log((down - 200.0) / (w1 - 200.0))
    assert tau_down == pytest.approx(np.full(60, 0.025), rel=5e-3)


def test_symmetric_lag_when_no_spin_down_constant_is_set() -> None:
    plant = _plant(motor_tau=0.03)
    w0 = plant.state[12]
    down = _rotors(plant, [_cmd(200.0)] * 30)[:, 0]
    assert -0.03 / math.log((down[29] - 200.0) / (w0 - 200.0)) == pytest.approx(0.03, rel=5e-3)


def test_esc_update_rate_holds_the_command_between_updates() -> None:
    """A 400 Hz ESC under a command that changes every 1 ms tick: the rotors (algebraic)
    change 40 times in 100 ms, at 2.5 ms on average, and hold the sampled command between."""
    plant = _plant(esc_rate=400.0)
    commands = [_cmd(250.0 + k) for k in range(100)]
    w = _rotors(plant, commands)[:, 0]
    changes = np.flatnonzero(np.diff(w)) + 1
    assert len(changes) + 1 == 40  # the first update at tick 0
    assert set(np.diff(changes)) == {2, 3}
    for k in changes:
        assert w[k] == 250.0 + k  # the command of the tick it updated at


def test_esc_quantisation_is_visible_in_the_rotor_speed() -> None:
    """DShot's 2000 throttle steps over [0, omega_max = 500]: every rotor speed is a multiple
    of 0.25 rad/s, the nearest one to the command."""
    plant = _plant(esc_steps=2000)
    commands = [_cmd(300.0 + 0.01 * k) for k in range(40)]
    w = _rotors(plant, commands)[:, 0]
    assert np.all(np.remainder(w, 0.25) == 0.0)
    assert np.abs(w - (300.0 + 0.01 * np.arange(40))).max() <= 0.125
    assert sorted(set(w)) == [300.0, 300.25, 300.5]  # commands 300.00..300.39
    assert np.array_equal(_rotors(_plant(), commands)[:, 0], 300.0 + 0.01 * np.arange(40))


def test_thrust_ceiling_falls_with_the_battery_voltage() -> None:
    """Full throttle reaches omega_max x V / V_full: the emptier the pack, the lower the top
    speed and the thrust ceiling (b w^2, falling as V^2); without the limit, omega_max."""
    b = SimConfig().airframe.b
    ceilings = []
    for consumed_mah in (0.0, 2500.0, 4500.0):
        plant = _plant(voltage_limit=True)
        plant.battery.consumed_mah = consumed_mah
        plant.battery_changed()  # as the battery monitor's drain tells it
        w = _rotors(plant, [_cmd(1000.0)] * 5)[-1]
        share = plant.battery.voltage / plant.battery.full_voltage
        assert w == pytest.approx(np.full(4, 500.0 * share), rel=1e-12)
        ceilings.append(b * float(np.sum(w * w)))
        free = _plant()
        free.battery.consumed_mah = consumed_mah
        assert np.all(_rotors(free, [_cmd(1000.0)] * 5)[-1] == 500.0)
    assert ceilings[0] > ceilings[1] > ceilings[2]
    assert ceilings[2] < 0.75 * 4 * b * 500.0**2  # 4S at 10 %: 14.3 V of 16.8, thrust x 0.72


@pytest.mark.parametrize(("values", "words"), [
    ({"motor_tau_down": 0.025}, ["motor_tau_down", "motor_tau"]),
    ({"motor_tau": 0.01, "motor_tau_down": 0.0001}, ["motor_tau_down", "0.0001"]),
    ({"esc_rate": 5.0}, ["esc_rate", "5"]),
    ({"esc_rate": 2000.0}, ["esc_rate", "2000"]),
    ({"esc_steps": 1}, ["esc_steps", "1"]),
    ({"esc_steps": 20.5}, ["esc_steps", "20.5"]),
    ({"esc_steps": True}, ["esc_steps"]),
    ({"voltage_limit": 1}, ["voltage_limit", "true or false"]),
])
def test_bad_actuator_values_are_refused_with_the_key(values: dict, words: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        config_from_dict({"actuators": values})
    assert all(w in str(info.value) for w in words), str(info.value)
