"""The realistic world's sensor models (sitl.sensors): readings at their rates and latencies,
noise, bias and quantisation as configured, reproducible by seed, and the paper world
untouched (no model, no random number)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import io as layout
from autopilot.atmosphere import isa_pressure
from autopilot.frames import TangentPlane
from autopilot.geomag import wmm_field_ned
from autopilot.io import IMU_ACCEL, IMU_GYRO, SensorInput
from autopilot.wire import DEFAULT_HOME
from sitl.config import SimConfig, config_from_dict
from sitl.plant import Plant
from sitl.sensors import PaperSensors, RealisticSensors, world_sensors

ALL = ("imu", "baro", "mag", "gps", "vision", "arms")
NEW = ("imu", "baro", "gps", "vision", "arms")  #: readings the paper world leaves alone
G = 9.81


def _world(sensors: dict, seed: int = 0, initial: dict | None = None,
           ) -> tuple[Plant, SensorInput, RealisticSensors]:
    cfg = config_from_dict({"seed": seed, "sensors": sensors, "initial": initial or {}})
    plant, inputs = Plant(cfg), SensorInput()
    world = world_sensors(plant, inputs)
    assert isinstance(world, RealisticSensors)
    return plant, inputs, world


def _record(world: RealisticSensors, inputs: SensorInput, name: str, t_end_us: int,
            t0_us: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Every new sample of the reading ``name`` from ``t0_us`` to ``t_end_us``: (t_us, values)."""
    reading = getattr(inputs, name)
    times, values = [], []
    last = -1
    for t in range(t0_us, t_end_us + 1, 1000):
        world.sample(t)
        if reading.t_us != last:
            last = reading.t_us
            times.append(last)
            values.append(reading.values.copy())
    return np.array(times), np.array(values)


def test_the_paper_world_builds_no_model_and_leaves_the_new_readings_unwritten() -> None:
    plant, inputs = Plant(SimConfig()), SensorInput()
    world = world_sensors(plant, inputs)
    assert type(world) is PaperSensors  # holds no random generator at all
    for t in range(0, 200_001, 1000):
        world.sample(t)
    for name in NEW:
        assert getattr(inputs, name).t_us == -1
    assert inputs.mag.t_us == 200_000 and inputs.state.t_us == 200_000


def test_each_model_is_switched_on_by_itself() -> None:
    for name in ALL:
        _, inputs, world = _world({name: {"enabled": True}})
        world.sample(0)
        written = {n for n in NEW if getattr(inputs, n).t_us >= 0}
        assert written == ({name} & {"imu", "baro", "vision", "arms"}) - {"vision"}
        # (gps: 120 ms latency, vision: 10 ms; mag: both worlds write it)
        assert list(world.models) == [name]
        assert world.paper.exact_mag == (name != "mag")


def test_rates_and_latencies_are_as_configured() -> None:
    sensors = {
        "imu": {"enabled": True, "rate": 500.0, "latency": 0.003},
        "baro": {"enabled": True, "rate": 20.0, "latency": 0.0},
        "gps": {"enabled": True, "rate": 8.0, "latency": 0.11},
        "vision": {"enabled": True, "rate": 100.0, "latency": 0.02},
    }
    _, inputs, world = _world(sensors)
    seen: dict[str, list[tuple[int, int]]] = {n: [] for n in sensors}
    for t in range(0, 2_000_001, 1000):
        world.sample(t)
        for n in sensors:
            r = getattr(inputs, n)
            if r.t_us >= 0 and (not seen[n] or seen[n][-1][0] != r.t_us):
                seen[n].append((r.t_us, t))  # (measured, delivered)
    for n, s in sensors.items():
        measured = np.array([m for m, _ in seen[n]])
        delivered = np.array([d for _, d in seen[n]])
        assert np.all(np.diff(measured) == round(1e6 / s["rate"])), n
        assert np.all(delivered - measured == round(s["latency"] * 1e6)), n


def test_imu_at_rest_reads_gravity_and_its_biases_with_the_configured_noise() -> None:
    _, inputs, world = _world({"imu": {"enabled": True}})
    errors = world.models["imu"].errors
    # the run's constant and the in-run bias, which moves by ~sigma_b sqrt(2 t / tau) only
    bias = errors.turn_on + errors.bias
    _, x = _record(world, inputs, "imu", 20_000_000)
    gyro, accel = x[:, IMU_GYRO], x[:, IMU_ACCEL]
    assert gyro.mean(axis=0) == pytest.approx(bias[0:3], abs=2e-3)
    assert accel.mean(axis=0) == pytest.approx(bias[3:6] + [0.0, 0.0, G], abs=0.06)
    n_g, n_a = 3.394e-4, 4.0e-3  # default densities, 1 kHz: sigma = N sqrt(1000)
    assert gyro.std(axis=0) == pytest.approx(np.full(3, n_g * math.sqrt(1000.0)), rel=0.05)
    assert accel.std(axis=0) == pytest.approx(np.full(3, n_a * math.sqrt(1000.0)), rel=0.05)


def _allan_deviation(y: np.ndarray, dt: float, m: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation of the rate samples ``y`` (columns: axes) at the averaging
    times ``m * dt`` (IEEE Std 952 form, from the integrated signal)."""
    x = np.vstack([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0) * dt])
    out = []
    for k in m:
        d = x[2 * k:] - 2.0 * x[k:-k] + x[:-2 * k]
        out.append(np.sqrt(np.mean(d * d, axis=0) / (2.0 * (k * dt) ** 2)))
    return np.array(out)


def _gauss_markov_allan_variance(u: np.ndarray) -> np.ndarray:
    """The Allan variance of a first-order Gauss-Markov process of unit sigma at tau = u T:
    2 / u (1 - (3 - 4 e^-u + e^-2u) / (2 u)) (IEEE Std 952, annex C)."""
    return 2.0 / u * (1.0 - (3.0 - 4.0 * np.exp(-u) + np.exp(-2.0 * u)) / (2.0 * u))


@pytest.mark.slow  # 10^6 samples
def test_allan_deviation_of_the_imu_at_rest_recovers_noise_density_and_bias_instability(
) -> None:
    """Gyro and accelerometer on a vehicle at rest for 1000 s at 1 kHz: the -1/2 slope of the
    Allan deviation gives the noise density, the hump of the Gauss-Markov bias (white part
    taken out, the analytic curve fitted by least squares) its instability, each within 10 %
    of the configured value."""
    tau_b = 0.5  # short correlation times, so that 1000 s hold 2000 of them
    cfg = {"enabled": True, "gyro_bias_instability": 0.005, "gyro_bias_tau": tau_b,
           "accel_bias_instability": 0.05, "accel_bias_tau": tau_b}
    _, inputs, world = _world({"imu": cfg})
    n = 1_000_000
    y = np.empty((n, 6))
    values = inputs.imu.values
    for i in range(n):
        world.sample(i * 1000)
        y[i] = values
    dt = 1e-3
    short = np.array([1, 2, 4, 8])
    density = np.sqrt(np.mean((_allan_deviation(y, dt, short) ** 2) * (short * dt)[:, None],
                              axis=0))
    want_n = np.repeat([3.394e-4, 4.0e-3], 3)
    assert density == pytest.approx(want_n, rel=0.1)
    m = np.unique(np.geomspace(0.3 * tau_b / dt, 5.0 * tau_b / dt, 25).astype(int))
    adev = _allan_deviation(y, dt, m)
    markov = adev**2 - density**2 / (m * dt)[:, None]
    shape = _gauss_markov_allan_variance(m * dt / tau_b)[:, None]
    instability = np.sqrt(np.sum(markov * shape, axis=0) / np.sum(shape * shape, axis=0))
    assert instability == pytest.approx(np.repeat([0.005, 0.05], 3), rel=0.1)


def test_quantisation_is_visible_and_the_range_clips() -> None:
    lsb, fs = 0.01, 2.0
    _, inputs, world = _world({"imu": {"enabled": True, "gyro_resolution": lsb,
                                       "gyro_range": fs, "accel_resolution": 0.5,
                                       "accel_range": 10.0}},
                              initial={"velocity": [0.0, 0.0, 0.0]})
    _, x = _record(world, inputs, "imu", 200_000)
    steps = x[:, IMU_GYRO] / lsb
    assert np.allclose(steps, np.round(steps), atol=1e-9)
    assert np.allclose(x[:, IMU_ACCEL] / 0.5, np.round(x[:, IMU_ACCEL] / 0.5), atol=1e-9)
    assert len(np.unique(x[:, 3])) <= 5  # few levels of 0.5 m/s^2 at sigma 0.13
    assert np.all(x[:, 5] <= 10.0) and np.isclose(x[:, 5].max(), 10.0)  # g is clipped to 10
    plant, inputs, world = _world({"imu": {"enabled": True, "gyro_range": fs}})
    plant.state[9] = 5.0  # rolling faster than full scale
    world.sample(0)
    assert inputs.imu.values[0] == fs


def test_barometer_reads_isa_at_home_altitude_with_its_noise_offset_and_drift() -> None:
    cfg = {"enabled": True, "noise": 2.0, "offset": 30.0, "drift_rate": 0.5}
    _, inputs, world = _world({"baro": cfg}, initial={"position": [0.0, 0.0, 10.0]})
    t, x = _record(world, inputs, "baro", 60_000_000)
    truth = isa_pressure(DEFAULT_HOME[2] + 10.0)  # the plant rests at 10 m (no steps here)
    error = x[:, layout.BARO_PRESSURE] - truth - 30.0 - 0.5 * t * 1e-6
    assert abs(error.mean()) < 0.2 and error.std() == pytest.approx(2.0, rel=0.05)
    assert len(t) == 60 * 50 + 1


def test_magnetometer_reads_the_wmm_field_of_home_with_its_noise() -> None:
    cfg = {"enabled": True, "offset": [0.01, -0.02, 0.03], "bias_instability": 0.0}
    _, inputs, world = _world({"mag": cfg})
    _, x = _record(world, inputs, "mag", 20_000_000)
    field = wmm_field_ned(*DEFAULT_HOME, 2026.0)
    assert field == pytest.approx([0.21, 0.01, 0.43], abs=0.01)  # WMM at Zurich
    want_flu = np.array([field[1], field[0], -field[2]])  # level, yaw 0 faces east: FLU
    assert x.mean(axis=0) == pytest.approx(want_flu + [0.01, -0.02, 0.03], abs=5e-4)
    assert x.std(axis=0) == pytest.approx(np.full(3, 4.0e-4 * math.sqrt(100.0)), rel=0.06)


def test_gps_reports_lat_lon_on_the_tangent_plane_with_its_errors() -> None:
    cfg = {"enabled": True, "position_tau": 0.5, "velocity_tau": 0.5, "latency": 0.0}
    _, inputs, world = _world({"gps": cfg})
    _, x = _record(world, inputs, "gps", 400_000_000)
    plane = TangentPlane(*DEFAULT_HOME)
    lla = x[:, [layout.GPS_LAT, layout.GPS_LON, layout.GPS_ALT]]
    enu = np.array([plane.to_local(*row) for row in lla])
    # errors of the truth (at rest at the origin): stationary sigma and the AR(1) correlation
    # 2000 fixes of an AR(1) of lag-one correlation rho = e^-0.4 = 0.67: the sample variance
    # has a relative SD of sqrt(2 / N (1 + rho^2) / (1 - rho^2)) = 5.1 %, the SD half that,
    # 2.6 %: 4 sigma is 10 %; the mean's SD is sigma sqrt((1 + rho) / (N (1 - rho))), 0.05 m
    # for 1 m: 4 sigma 0.2 m (0.4 m vertical)
    assert enu.std(axis=0) == pytest.approx([1.0, 1.0, 2.0], rel=0.1)
    assert np.all(np.abs(enu.mean(axis=0)) < [0.2, 0.2, 0.4])
    lag1 = np.mean([np.corrcoef(enu[:-1, i], enu[1:, i])[0, 1] for i in range(3)])
    assert lag1 == pytest.approx(math.exp(-0.2 / 0.5), abs=0.03)
    vel = x[:, layout.GPS_VEL_NED]
    assert vel.std(axis=0) == pytest.approx([0.024, 0.024, 0.029], rel=0.1)
    assert np.all(x[:, layout.GPS_FIX] == 3) and np.all(x[:, layout.GPS_SATS] == 10)
    steps = x[:, layout.GPS_LAT] / 1e-7
    assert np.allclose(steps, np.round(steps), atol=1e-3)  # the receiver's 1e-7 deg


def test_gps_has_no_fix_below_four_satellites() -> None:
    _, inputs, world = _world({"gps": {"enabled": True, "satellites": 3, "latency": 0.0}})
    world.sample(0)
    assert inputs.gps.values[layout.GPS_FIX] == 1  # GPS_FIX_TYPE_NO_FIX


def test_vision_and_arm_angles_carry_their_noise_and_steps() -> None:
    _, inputs, world = _world({"vision": {"enabled": True, "latency": 0.0},
                               "arms": {"enabled": True}})
    _, v = _record(world, inputs, "vision", 20_000_000)
    assert v[:, 0:3].std(axis=0) == pytest.approx(np.full(3, 0.001), rel=0.06)
    assert v[:, 3:6].std(axis=0) == pytest.approx(np.full(3, 0.002), rel=0.06)
    arms = world.models["arms"]
    _, a = _record(world, inputs, "arms", 22_000_000, 20_001_000)
    assert a.std(axis=0) == pytest.approx(np.full(4, 0.0035), rel=0.06)
    assert np.allclose(a / 0.00115, np.round(a / 0.00115), atol=1e-9)
    assert arms.period_us == 1000
    plant, inputs, world = _world({"vision": {"enabled": True, "latency": 0.0}})
    plant.state[8] = math.pi - 1e-9  # facing west: noise must not push the yaw past pi
    yaws = []
    for t in range(0, 1_000_000, 10_000):
        world.sample(t)
        yaws.append(inputs.vision.values[5])
    assert max(yaws) <= math.pi and min(yaws) < 0.0  # wrapped to (-pi, pi]


def test_the_same_seed_reproduces_every_reading_and_another_seed_does_not() -> None:
    runs = []
    for seed in (4, 4, 5):
        _, inputs, world = _world({n: {"enabled": True} for n in ALL}, seed=seed)
        runs.append(np.concatenate([_record(world, inputs, n, 1_000_000)[1].ravel()
                                    for n in ("imu",)]
                                   + [getattr(inputs, n).values for n in ALL]))
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])


@pytest.mark.parametrize("bad, message", [
    ({"gps": {"rate": 3.0}}, "sensors.gps.rate = 3 Hz is not a whole number"),
    ({"imu": {"enabled": "yes"}}, "sensors.imu.enabled must be true or false"),
    ({"imu": {"gyro_noise_density": -1.0}}, "sensors.imu.gyro_noise_density = -1"),
    ({"baro": {"latency": 2.0}}, "sensors.baro.latency = 2 is outside"),
    ({"mag": {"offset": [0.0, 1.0]}}, "sensors.mag.offset must have three components"),
    ({"gps": {"satellites": 4.5}}, "sensors.gps.satellites must be an integer"),
    ({"vision": {"speed": 1.0}}, "unknown key(s) speed in [sensors.vision]"),
    ({"arms": 1}, "[sensors.arms] must be a table"),
])
def test_bad_sensor_settings_are_refused_with_the_field(bad: dict, message: str) -> None:
    with pytest.raises(ValueError) as err:
        config_from_dict({"sensors": bad})
    assert message in str(err.value)


def test_in_flight_the_imu_reads_the_plants_rates_and_thrust_through_the_loop() -> None:
    """The offline loop with the IMU on: each tick's gyro is the plant's body rates plus the
    model's error, the accelerometer's z the rotors' thrust over the mass (hovering near the
    square's start; the paper's d1 is a force too and would be read: off here)."""
    from sitl.build import scenario_vehicle
    from sitl.scenarios import SQUARE

    cfg = config_from_dict({"sensors": {"imu": {"enabled": True}}, "d1": {"kind": "off"}})
    vehicle = scenario_vehicle(SQUARE, config=cfg)
    loop, plant = vehicle.loop, vehicle.plant
    imu = loop.sensors.models["imu"]
    bias = imu.errors.turn_on + imu.errors.bias
    gyro_err, accel_z, thrust = [], [], []
    af = plant.config.airframe
    for _ in range(2000):
        loop.tick()
        reading = vehicle.autopilot.sensors.imu
        assert reading.t_us == loop.t_us
        gyro_err.append(reading.values[IMU_GYRO] - plant.state[9:12])
        accel_z.append(reading.values[5] - bias[5])
        thrust.append(af.b * float(np.sum(plant.state[12:16] ** 2)) / af.mass)
    gyro_err = np.array(gyro_err)
    assert gyro_err.mean(axis=0) == pytest.approx(bias[0:3], abs=2e-3)
    assert gyro_err.std(axis=0) == pytest.approx(np.full(3, 3.394e-4 * math.sqrt(1e3)),
                                                 rel=0.1)
    assert np.mean(accel_z) == pytest.approx(np.mean(thrust), abs=0.02)


def _last_of_each(msgs: list) -> dict:
    return {m.get_type(): m for m in msgs}


def test_telemetry_carries_the_sensor_models_readings() -> None:
    """HIGHRES_IMU, SCALED_IMU, SCALED_PRESSURE and GPS_RAW_INT from the readings (FRD, the
    wire's units) when the world has the models."""
    from _mav_harness import Harness
    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.atmosphere import isa_altitude
    from autopilot.frames import flu_to_frd

    cfg = config_from_dict({"sensors": {n: {"enabled": True} for n in ("imu", "baro", "mag",
                                                                       "gps")}})
    h = Harness(profile="api", config=cfg)
    for msg_id in (mavlink.MAVLINK_MSG_ID_SCALED_IMU, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE):
        h.send(mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 20_000, 0, 0, 0, 0, 0))
    h.run(1.0)
    s = h.autopilot.sensors
    msgs = _last_of_each(h.new())
    imu = msgs["HIGHRES_IMU"]
    assert imu.time_usec == h.loop.t_us - h.loop.t_us % 20_000  # sent on its 50 Hz grid
    gyro, accel = flu_to_frd(s.imu.values[IMU_GYRO]), flu_to_frd(s.imu.values[IMU_ACCEL])
    assert [imu.xacc, imu.yacc, imu.zacc] == pytest.approx(accel, abs=1e-5)
    assert [imu.xgyro, imu.ygyro, imu.zgyro] == pytest.approx(gyro, abs=1e-6)
    # at rest, FRD: the ground pushes up; one sample's error: noise 0.126 m/s^2 (4e-3 x
    # sqrt(1 kHz)), turn-on bias 0.196 and in-run bias 0.0735: sigma 0.244, 4 sigma 1.0
    assert imu.zacc == pytest.approx(-G, abs=1.0)
    pressure = s.baro.values[layout.BARO_PRESSURE]
    assert imu.abs_pressure == pytest.approx(pressure / 100.0, rel=1e-6)
    assert imu.pressure_alt == pytest.approx(isa_altitude(pressure), abs=0.01)
    assert imu.pressure_alt == pytest.approx(DEFAULT_HOME[2], abs=1.0)  # 3 Pa ~ 0.25 m
    scaled = msgs["SCALED_IMU"]
    assert scaled.zacc == pytest.approx(accel[2] / 9.80665 * 1000.0, abs=1.0)  # milli-g
    assert scaled.xgyro == pytest.approx(gyro[0] * 1000.0, abs=1.0)  # mrad/s
    assert msgs["SCALED_PRESSURE"].press_abs == pytest.approx(pressure / 100.0, rel=1e-6)
    gps = msgs["GPS_RAW_INT"]
    g = s.gps.values
    assert gps.time_usec == s.gps.t_us  # the time the receiver measured
    assert (gps.lat, gps.lon) == (round(g[layout.GPS_LAT] * 1e7), round(g[layout.GPS_LON] * 1e7))
    assert gps.alt == round(g[layout.GPS_ALT] * 1000) and gps.satellites_visible == 10
    assert (gps.h_acc, gps.v_acc) == (900, 1780) and gps.fix_type == 3


def test_paper_world_telemetry_is_built_from_the_exact_state() -> None:
    from _mav_harness import Harness

    from autopilot.atmosphere import isa_pressure

    h = Harness(profile="api")
    h.run(0.5)
    msgs = _last_of_each(h.new())
    imu = msgs["HIGHRES_IMU"]
    assert [imu.xgyro, imu.ygyro, imu.zgyro] == [0.0, 0.0, 0.0]  # exact: at rest
    assert imu.zacc == pytest.approx(-G)
    assert imu.abs_pressure == pytest.approx(isa_pressure(DEFAULT_HOME[2]) / 100.0)
    gps = msgs["GPS_RAW_INT"]
    assert (gps.h_acc, gps.v_acc, gps.satellites_visible) == (500, 800, 12)


def test_the_benchs_sensor_file_turns_every_model_on() -> None:
    """``morphquad bench``'s SITL run with the sensors flies the world this file makes."""
    from gcs_scripts.bench.sitl_process import sensors_params_file
    from sitl.config import load_config

    sensors = load_config(sensors_params_file()).sensors
    assert all(getattr(sensors, n).enabled for n in ALL)


def test_the_bench_measures_the_sensors_of_the_loop() -> None:
    """``morphquad bench``'s sensor rows time the worlds that the loop builds (how fast is for
    the bench to say)."""
    from autopilot.controllers import controller_names
    from gcs_scripts.bench.offline import sensor_rows

    figures: dict[str, float] = {}
    rows = sensor_rows(controller_names()[0], 50, 1, figures)
    assert len(rows) == 4 and "crash" not in rows[-1][2]
    for key in ("paper", "imu", "all"):
        assert math.isfinite(figures[f"us_per_tick_sensors_{key}"])
    assert figures["us_per_tick_realistic_sensors"] > 0
