"""The world's sensors (sitl.sensors) and the autopilot's sensor input (autopilot.io): the
autopilot reads its own copy of what the sensors measured, never the plant's state; the
battery and Earth's magnetic field are the world's and reach the autopilot as readings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _mav_harness import Harness

from autopilot.frames import ENU_TO_NED, flu_to_frd, rot_zyx
from autopilot.io import BAT_CONSUMED, BAT_CURRENT, BAT_REMAINING, BAT_VOLTAGE
from autopilot.mavlink.params import identity_specs
from autopilot.vehicle import Autopilot
from sitl.battery import Battery
from sitl.config import Initial, SimConfig
from sitl.loop import SimLoop
from sitl.plant import Plant
from sitl.sensors import BATTERY_PERIOD_US, EARTH_FIELD_NED, MAG_PERIOD_US


def _loop(initial: Initial | None = None) -> SimLoop:
    plant = Plant(SimConfig(initial=initial or Initial()))
    return SimLoop(plant, Autopilot(sigma0=plant.state[16:20].copy()))


def test_the_autopilot_flies_on_its_own_copy_of_the_state() -> None:
    loop = _loop(Initial(position=(0.0, 0.0, 2.0)))
    ap, plant = loop.autopilot, loop.plant
    assert ap.state is not plant.state and not np.shares_memory(ap.state, plant.state)
    loop.run_until(50_000)
    assert np.array_equal(ap.state, plant.state)  # sampled after the plant's step
    assert ap.sensors.state.t_us == loop.t_us
    before = ap.state[0]
    plant.state[0] += 1.0  # the world changes; the autopilot sees it at the next sample only
    assert ap.state[0] == before


def test_the_commander_state_is_not_the_plants_array() -> None:
    h = Harness()
    h.run(0.1)
    assert h.commander.sensors is h.autopilot.state
    assert not np.shares_memory(h.commander.sensors, h.plant.state)


def test_magnetometer_reads_earths_field_in_the_body_frame_at_its_rate() -> None:
    loop = _loop(Initial(position=(0.0, 0.0, 2.0), yaw=0.7))
    loop.run_until(3 * MAG_PERIOD_US + 5000)
    mag = loop.autopilot.sensors.mag
    assert mag.t_us == 3 * MAG_PERIOD_US
    s = loop.plant.state
    # FRD reading = R_frd->ned^T m_ned, built from the ENU/FLU rotation
    r_ned_frd = ENU_TO_NED @ rot_zyx(*s[6:9]) @ np.diag([1.0, -1.0, -1.0])
    want = r_ned_frd.T @ np.array(EARTH_FIELD_NED)
    assert flu_to_frd(mag.values) == pytest.approx(want, abs=2e-3)  # 5 ms of attitude change
    assert np.linalg.norm(mag.values) == pytest.approx(np.linalg.norm(EARTH_FIELD_NED))


def test_battery_drains_with_the_rotors_thrust_and_matches_the_vehicles_parameters() -> None:
    specs = {s.name: s.default for s in identity_specs(1)}
    bat = Battery()
    assert (bat.cells, bat.capacity_mah) == (specs["BAT1_N_CELLS"], specs["BAT1_CAPACITY"])
    loop = _loop(Initial(position=(0.0, 0.0, 2.0)))  # rotors at hover speed
    loop.autopilot.arm()
    loop.run_until(10 * BATTERY_PERIOD_US + 1000)
    reading = loop.autopilot.sensors.battery
    assert reading.t_us == 10 * BATTERY_PERIOD_US
    v = reading.values
    assert v[BAT_CURRENT] == pytest.approx(bat.idle_a + bat.hover_a, rel=0.2)  # ~ hover
    assert v[BAT_CONSUMED] == pytest.approx(v[BAT_CURRENT] * 1.0 / 3.6, rel=0.2)  # 1 s
    assert 0.99 < v[BAT_REMAINING] < 1.0
    assert v[BAT_VOLTAGE] == pytest.approx(16.8, abs=0.2)
    still = _loop()  # on the ground, rotors off: the electronics only
    still.run_until(BATTERY_PERIOD_US * 3)
    assert still.autopilot.sensors.battery.values[BAT_CURRENT] == pytest.approx(bat.idle_a)


def test_telemetry_reports_the_battery_and_magnetometer_readings() -> None:
    h = Harness(profile="api")
    h.run(1.0)
    imu = h.wait_for("HIGHRES_IMU", timeout=1.0)
    bat = h.wait_for("BATTERY_STATUS", timeout=3.0)
    field = math.hypot(imu.xmag, imu.ymag, imu.zmag)
    assert field == pytest.approx(np.linalg.norm(EARTH_FIELD_NED), abs=1e-3)
    reading = h.autopilot.sensors.battery.values
    assert bat.current_battery == int(reading[BAT_CURRENT] * 100)
    assert bat.voltages[:4] == [int(reading[BAT_VOLTAGE] / 4 * 1000)] * 4


def test_a_compiled_stretchs_periodic_samples_leave_the_inputs_the_per_tick_way() -> None:
    """sample_periodic_many (a compiled stretch's states at the periodic grid, afterwards)
    leaves the battery and magnetometer readings, their times and the pack's charge bit for
    bit where sample_periodic called at each of those times leaves them."""
    from autopilot.io import SensorInput
    from sitl.sensors.paper import PERIODIC_GRID_US, PaperSensors

    rng = np.random.default_rng(3)
    times = np.arange(1, 400) * PERIODIC_GRID_US + 7_000  # off the grid's phase at the start
    states = rng.normal(size=(times.size, 24))
    states[:, 12:16] = rng.uniform(200.0, 400.0, size=(times.size, 4))
    one, many = (PaperSensors(Plant(SimConfig()), SensorInput()) for _ in range(2))
    for t, s in zip(times[:150], states[:150], strict=True):
        one.sample_periodic(int(t), s)
    many.sample_periodic_many(times[:150], states[:150])
    for t, s in zip(times[150:], states[150:], strict=True):  # and on from there
        one.sample_periodic(int(t), s)
    many.sample_periodic_many(times[150:], states[150:])
    for a, b in ((one.inputs.mag, many.inputs.mag), (one.inputs.battery, many.inputs.battery)):
        assert a.t_us == b.t_us > 0
        assert a.values.tobytes() == b.values.tobytes()
    assert one.battery.consumed_mah == many.battery.consumed_mah > 0
