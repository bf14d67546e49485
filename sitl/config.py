"""Every parameter of the simulated world in one typed, documented place, loadable from TOML.

The defaults are Table 2 of the paper and the assumptions of model-spec §3, §6-§8 (the file
``sitl/default.toml`` shows them all with their sources). A TOML file overrides any subset;
unknown keys and invalid values are refused with a message naming the field; every number has
a physical range (``AIRFRAME_RANGES`` and the ``*_RANGES`` below), and a value outside it is
refused with the field, the value and the range.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from autopilot.airframe import Airframe
from autopilot.controllers import check_gains
from autopilot.controllers.base import PAPER_GAINS
from autopilot.ranges import Range, check_fields, check_number
from autopilot.vehicle import ESTIMATORS
from autopilot.wire import CONFIG_BY_NAME
from sitl.mismatch import Mismatch
from sitl.worlds import PAPER, check_world, with_preset

DISTURBANCE_KINDS = ("off", "constant", "sine", "random")
#: Every field at its default, with units and sources: the template of a --params file.
DEFAULT_TOML = Path(__file__).with_name("default.toml")


#: Physical ranges of the world's sections (the airframe's are ``AIRFRAME_RANGES``).
#: A rotor lag below 1 ms would be stiffer than the 1 ms RK4 step can integrate.
ACTUATOR_RANGES = {
    "motor_tau": Range(0.0, 1.0, "s"),
    "servo_gain": Range(0.01, 100.0, "rad/(V s)"),
    "servo_tau": Range(0.001, 1.0, "s"),
    "servo_v_max": Range(0.01, 48.0, "V"),  # down to a failing amplifier
    "motor_tau_down": Range(0.0, 1.0, "s"),
    "esc_rate": Range(0.0, 1000.0, "Hz"),  # at 1 kHz or more the ESC follows every tick
    "esc_steps": Range(0, 65535, "steps"),
}
MOTOR_TAU_MIN = 0.001  #: smallest rotor lag other than 0 (algebraic) [s]
ESC_RATE_MIN, ESC_STEPS_MIN = 10.0, 2  #: slowest ESC update other than 0, coarsest resolution
DISTURBANCE_RANGES = {
    "amplitude": Range(-50.0, 50.0, "m/s^2 (d1) or rad/s^2 (d2)"),
    "omega": Range(0.0, 100.0, "rad/s"),
    "omega_max": Range(0.05, 100.0, "rad/s"),
}
INITIAL_RANGES = {
    "velocity": Range(-50.0, 50.0, "m/s"),
    "yaw": Range(-2.0 * math.pi, 2.0 * math.pi, "rad"),
}
#: Horizontal start within this distance of the origin, height up to INITIAL_Z_MAX [m].
INITIAL_XY_MAX, INITIAL_Z_MAX = 10_000.0, 1_000.0


@dataclass(frozen=True)
class Actuators:
    motor_tau: float = 0.0  #: rotor first-order lag [s]; 0: algebraic, as the paper
    servo_gain: float = 1.0  #: servo plant K_s in sigma/U = K_s / (s (tau_s s + 1)) [rad/(V s)]
    servo_tau: float = 0.0222  #: servo plant time constant tau_s [s]
    servo_v_max: float = 6.0  #: drive voltage limit of the servo amplifier [V]
    motor_tau_down: float = 0.0  #: rotor lag when slowing down [s]; 0: motor_tau both ways
    esc_rate: float = 0.0  #: ESC command update rate [Hz], held between; 0: every tick
    esc_steps: int = 0  #: ESC command resolution over [0, omega_max]; 0: continuous
    voltage_limit: bool = False  #: the reachable rotor speed falls with the battery voltage

    def __post_init__(self) -> None:
        check_fields("actuators", self, ACTUATOR_RANGES)
        for name in ("motor_tau", "motor_tau_down"):
            if 0.0 < getattr(self, name) < MOTOR_TAU_MIN:
                raise ValueError(f"actuators.{name} = {getattr(self, name):g} is outside its "
                                 f"physical range: 0 (algebraic) or [{MOTOR_TAU_MIN:g}, 1] s")
        if self.motor_tau_down > 0.0 and self.motor_tau == 0.0:
            raise ValueError("actuators.motor_tau_down needs a rotor lag: set motor_tau "
                             "(the spin-up time constant) too")
        if 0.0 < self.esc_rate < ESC_RATE_MIN:
            raise ValueError(f"actuators.esc_rate = {self.esc_rate:g} is outside its physical "
                             f"range: 0 (every tick) or [{ESC_RATE_MIN:g}, 1000] Hz")
        if (isinstance(self.esc_steps, bool) or not isinstance(self.esc_steps, int)
                or 0 < self.esc_steps < ESC_STEPS_MIN):
            raise ValueError(f"actuators.esc_steps must be 0 (continuous) or an integer in "
                             f"[{ESC_STEPS_MIN}, 65535], got {self.esc_steps!r}")
        if not isinstance(self.voltage_limit, bool):
            raise ValueError("actuators.voltage_limit must be true or false")


@dataclass(frozen=True)
class Disturbance:
    """One disturbance vector d(t) (three components)."""

    kind: str = "sine"  #: off | constant | sine | random
    amplitude: tuple[float, float, float] = (0.5, 0.5, 0.5)  #: per axis
    omega: float = 0.5  #: angular frequency of "sine" [rad/s]
    components: int = 5  #: number of random sinusoids of "random"
    omega_max: float = 1.0  #: highest angular frequency of "random" [rad/s]

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCE_KINDS:
            raise ValueError(
                f"disturbance kind {self.kind!r} unknown "
                f"(choose from {', '.join(DISTURBANCE_KINDS)})"
            )
        if len(self.amplitude) != 3:
            raise ValueError("disturbance amplitude must have three components")
        check_fields("disturbance", self, DISTURBANCE_RANGES)
        if not isinstance(self.components, int) or not 1 <= self.components <= 50:
            raise ValueError("disturbance components must be an integer in [1, 50]")


@dataclass(frozen=True)
class Fidelity:
    """Terms the paper neglects (model-spec §3.6, §5.1); all off reproduces the paper."""

    inertia_rate: bool = False  #: -J'(sigma) Omega
    #: reaction of the arms' angular momentum (about their servo axes and the c_i x p_arm of
    #: their motion about the CoG); needs inertia_rate
    arm_momentum: bool = False
    rotor_reaction: bool = False  #: rotor spin-up reaction torque
    quadratic_friction: bool = False  #: paper-literal K_af Omega^2 instead of Omega |Omega|

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), bool):
                raise ValueError(f"fidelity.{f.name} must be true or false")
        if self.arm_momentum and not self.inertia_rate:
            # The arms' momentum moves mass: without J'(sigma) Omega the body's share of the
            # angular momentum is wrong (free-space T->O ended spinning at +2.59 rad/s).
            raise ValueError("fidelity.arm_momentum needs fidelity.inertia_rate = true: "
                             "without -J'(sigma) Omega the angular momentum is not conserved")


#: Physical ranges of the wind (sitl.wind); the turbulence height spans MIL-F-8785C's low
#: altitude band (below 1000 ft).
WIND_RANGES = {
    "speed": Range(0.0, 50.0, "m/s"),
    "direction": Range(-360.0, 360.0, "deg"),
    "direction_z": Range(-90.0, 90.0, "deg"),
    "turbulence": Range(0.0, 20.0, "m/s"),
    "turbulence_height": Range(1.0, 300.0, "m"),
    "gust": Range(0.0, 30.0, "m/s"),
    "gust_duration": Range(0.1, 60.0, "s"),
    "gust_interval": Range(0.5, 3600.0, "s"),
}


@dataclass(frozen=True)
class Wind:
    """Mean wind, Dryden turbulence and discrete 1-cosine gusts (sitl.wind); all 0 is still
    air, the paper's world. The names of the live parameters are ArduPilot SITL's."""

    speed: float = 0.0  #: mean wind [m/s] (SIM_WIND_SPD)
    direction: float = 180.0  #: where it comes from, 0 north, 90 east [deg] (SIM_WIND_DIR)
    direction_z: float = 0.0  #: its climb, 90 a pure updraft [deg] (SIM_WIND_DIR_Z)
    turbulence: float = 0.0  #: Dryden vertical intensity sigma_w [m/s] (SIM_WIND_TURB)
    turbulence_height: float = 10.0  #: height of the scale lengths, intensities [m]
    gust: float = 0.0  #: peak of a 1-cosine gust along the mean wind [m/s] (SIM_WIND_GUST)
    gust_duration: float = 2.0  #: length of one gust [s] (SIM_WIND_GUST_T)
    gust_interval: float = 20.0  #: mean time between gusts, seeded [s] (SIM_WIND_GUST_P)

    def __post_init__(self) -> None:
        check_fields("wind", self, WIND_RANGES)


@dataclass(frozen=True)
class Initial:
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: CoG, world ENU [m]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: [m/s]
    yaw: float = 0.0  #: [rad]
    configuration: str = "X"

    def __post_init__(self) -> None:
        for name in ("position", "velocity"):
            vec = getattr(self, name)
            if len(vec) != 3:
                raise ValueError(f"initial.{name} must have three components")
            for v in vec:
                check_number("initial", name, v)
        check_fields("initial", self, INITIAL_RANGES)
        if self.configuration not in CONFIG_BY_NAME:
            raise ValueError(
                f"initial.configuration {self.configuration!r} unknown "
                f"(choose from {', '.join(CONFIG_BY_NAME)})"
            )
        if self.position[2] < 0:
            raise ValueError("initial.position z must not be below the ground (z >= 0)")
        x, y, z = self.position
        if math.hypot(x, y) > INITIAL_XY_MAX or z > INITIAL_Z_MAX:
            raise ValueError(f"initial.position {list(self.position)} is outside its physical "
                             f"range (within {INITIAL_XY_MAX:g} m of the origin, z up to "
                             f"{INITIAL_Z_MAX:g} m)")


#: Ranges of the realistic world's sensor models (``sitl.sensors``; sources in default.toml).
SENSOR_RATE = Range(1.0, 1000.0, "Hz")  #: a whole number of 1 ms ticks per sample
SENSOR_LATENCY = Range(0.0, 1.0, "s")  #: rounded to the 1 ms tick
IMU_RANGES = {
    "gyro_noise_density": Range(0.0, 0.1, "rad/s/sqrt(Hz)"),
    "gyro_bias_instability": Range(0.0, 1.0, "rad/s"),
    "gyro_bias_tau": Range(0.01, 1e5, "s"),
    "gyro_turn_on_bias": Range(0.0, 1.0, "rad/s"),
    "gyro_resolution": Range(0.0, 0.1, "rad/s"),
    "gyro_range": Range(1.0, 100.0, "rad/s"),
    "accel_noise_density": Range(0.0, 1.0, "m/s^2/sqrt(Hz)"),
    "accel_bias_instability": Range(0.0, 5.0, "m/s^2"),
    "accel_bias_tau": Range(0.01, 1e5, "s"),
    "accel_turn_on_bias": Range(0.0, 5.0, "m/s^2"),
    "accel_resolution": Range(0.0, 1.0, "m/s^2"),
    "accel_range": Range(10.0, 2000.0, "m/s^2"),
}
BARO_RANGES = {
    "noise": Range(0.0, 1000.0, "Pa"),
    "offset": Range(-5000.0, 5000.0, "Pa"), "drift_rate": Range(-100.0, 100.0, "Pa/s"),
    "resolution": Range(0.0, 100.0, "Pa"), "temperature_offset": Range(-50.0, 50.0, "degC"),
}
MAG_RANGES = {
    "noise_density": Range(0.0, 0.1, "gauss/sqrt(Hz)"),
    "bias_instability": Range(0.0, 1.0, "gauss"), "bias_tau": Range(0.01, 1e5, "s"),
    "offset": Range(-2.0, 2.0, "gauss"), "resolution": Range(0.0, 0.1, "gauss"),
    "wmm_year": Range(2025.0, 2030.0, "year"),
}
GPS_RANGES = {
    "position_sigma_h": Range(0.0, 100.0, "m"), "position_sigma_v": Range(0.0, 100.0, "m"),
    "position_tau": Range(0.01, 1e5, "s"),
    "velocity_sigma_h": Range(0.0, 10.0, "m/s"), "velocity_sigma_v": Range(0.0, 10.0, "m/s"),
    "velocity_tau": Range(0.01, 1e5, "s"),
    "eph": Range(0.0, 1000.0, "m"), "epv": Range(0.0, 1000.0, "m"),
    "satellites": Range(0.0, 64.0, ""),
}
VISION_RANGES = {
    "position_sigma": Range(0.0, 1.0, "m"), "attitude_sigma": Range(0.0, 0.5, "rad"),
}
ARMS_RANGES = {
    "noise": Range(0.0, 0.5, "rad"),
    "resolution": Range(0.0, 0.5, "rad"),
}


@dataclass(frozen=True)
class SampledSensorConfig:
    """What every sensor model has: on or off, its rate and its latency; a subclass names its
    section and ranges and sets its own defaults."""

    section: ClassVar[str] = "sensors"
    ranges: ClassVar[dict[str, Range]] = {}
    enabled: bool = False
    rate: float = 1000.0  #: [Hz], every tick unless set
    latency: float = 0.0  #: [s]

    def __post_init__(self) -> None:
        """``enabled`` a bool, every number in range, the rate a whole number of ticks."""
        if not isinstance(self.enabled, bool):
            raise ValueError(f"{self.section}.enabled must be true or false")
        check_fields(self.section, self, {"rate": SENSOR_RATE, "latency": SENSOR_LATENCY,
                                          **self.ranges})
        period_us = 1e6 / self.rate
        if abs(period_us - 1000.0 * round(period_us / 1000.0)) > 1e-6:
            raise ValueError(f"{self.section}.rate = {self.rate:g} Hz is not a whole number of "
                             "1 ms ticks per sample (1000 Hz divided by an integer: 1000, 500, "
                             "250, 200, ...)")


@dataclass(frozen=True)
class ImuSensor(SampledSensorConfig):
    """Gyro and accelerometer: white noise, turn-on bias, Gauss-Markov in-run bias."""

    section: ClassVar[str] = "sensors.imu"
    ranges: ClassVar[dict[str, Range]] = IMU_RANGES
    gyro_noise_density: float = 3.394e-4  #: [rad/s/sqrt(Hz)]
    gyro_bias_instability: float = 8.67e-4  #: stationary sigma of the in-run bias [rad/s]
    gyro_bias_tau: float = 1000.0  #: correlation time of the in-run bias [s]
    gyro_turn_on_bias: float = 8.73e-3  #: sigma of the per-run constant bias [rad/s]
    gyro_resolution: float = 1.065e-3  #: one LSB [rad/s]; 0: not quantised
    gyro_range: float = 34.9  #: full scale, +- [rad/s]
    accel_noise_density: float = 4.0e-3  #: [m/s^2/sqrt(Hz)]
    accel_bias_instability: float = 0.0735  #: [m/s^2]
    accel_bias_tau: float = 300.0  #: [s]
    accel_turn_on_bias: float = 0.196  #: [m/s^2]
    accel_resolution: float = 4.79e-3  #: [m/s^2]
    accel_range: float = 156.9  #: [m/s^2]


@dataclass(frozen=True)
class BaroSensor(SampledSensorConfig):
    """Static pressure of the ISA troposphere at the vehicle's altitude, with noise, a constant
    offset and a drift."""

    section: ClassVar[str] = "sensors.baro"
    ranges: ClassVar[dict[str, Range]] = BARO_RANGES
    rate: float = 50.0  #: [Hz]
    noise: float = 3.0  #: sigma per sample [Pa]
    offset: float = 0.0  #: [Pa]
    drift_rate: float = 0.0  #: [Pa/s]
    resolution: float = 0.016  #: [Pa]
    temperature_offset: float = 0.0  #: [degC]


@dataclass(frozen=True)
class MagSensor(SampledSensorConfig):
    """Earth's field at home (WMM) in the body frame, with offset, noise and a drifting bias."""

    section: ClassVar[str] = "sensors.mag"
    ranges: ClassVar[dict[str, Range]] = MAG_RANGES
    rate: float = 100.0  #: [Hz]
    noise_density: float = 4.0e-4  #: [gauss/sqrt(Hz)]
    bias_instability: float = 1.1e-4  #: [gauss]
    bias_tau: float = 600.0  #: [s]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: hard iron, body FLU [gauss]
    resolution: float = 0.0015  #: [gauss]
    wmm_year: float = 2026.0  #: the date of the World Magnetic Model field [decimal year]

    def __post_init__(self) -> None:
        if len(self.offset) != 3:
            raise ValueError("sensors.mag.offset must have three components")
        super().__post_init__()


@dataclass(frozen=True)
class GpsSensor(SampledSensorConfig):
    """GNSS receiver: Gauss-Markov position and velocity errors, a latency, fix and
    satellites."""

    section: ClassVar[str] = "sensors.gps"
    ranges: ClassVar[dict[str, Range]] = GPS_RANGES
    rate: float = 5.0  #: [Hz]
    latency: float = 0.12  #: [s]
    position_sigma_h: float = 1.0  #: stationary sigma per horizontal axis [m]
    position_sigma_v: float = 2.0  #: [m]
    position_tau: float = 12.0  #: [s]
    velocity_sigma_h: float = 0.024  #: [m/s]
    velocity_sigma_v: float = 0.029  #: [m/s]
    velocity_tau: float = 0.2  #: [s]
    eph: float = 0.9  #: reported horizontal accuracy [m]
    epv: float = 1.78  #: reported vertical accuracy [m]
    satellites: int = 10  #: used; below 4 there is no fix

    def __post_init__(self) -> None:
        if isinstance(self.satellites, bool) or not isinstance(self.satellites, int):
            raise ValueError("sensors.gps.satellites must be an integer")
        super().__post_init__()


@dataclass(frozen=True)
class VisionSensor(SampledSensorConfig):
    """Motion capture: CoG position and attitude with white noise and a latency."""

    section: ClassVar[str] = "sensors.vision"
    ranges: ClassVar[dict[str, Range]] = VISION_RANGES
    rate: float = 100.0  #: [Hz]
    latency: float = 0.01  #: [s]
    position_sigma: float = 0.001  #: per axis [m]
    attitude_sigma: float = 0.002  #: per Euler angle [rad]


@dataclass(frozen=True)
class ArmSensors(SampledSensorConfig):
    """The servo potentiometers: arm angles with white noise and ADC quantisation."""

    section: ClassVar[str] = "sensors.arms"
    ranges: ClassVar[dict[str, Range]] = ARMS_RANGES
    noise: float = 0.0035  #: sigma per sample [rad]
    resolution: float = 0.00115  #: one ADC step [rad]


@dataclass(frozen=True)
class Sensors:
    """The realistic world's sensor models, each on or off by itself; all off is the paper
    world (its exact state, battery monitor and exact magnetometer only)."""

    imu: ImuSensor = field(default_factory=ImuSensor)
    baro: BaroSensor = field(default_factory=BaroSensor)
    mag: MagSensor = field(default_factory=MagSensor)
    gps: GpsSensor = field(default_factory=GpsSensor)
    vision: VisionSensor = field(default_factory=VisionSensor)
    arms: ArmSensors = field(default_factory=ArmSensors)

    @property
    def any_enabled(self) -> bool:
        return any(getattr(self, f.name).enabled for f in fields(self))


@dataclass(frozen=True)
class SimConfig:
    airframe: Airframe = field(default_factory=Airframe)  #: the plant's: the true vehicle
    #: the airframe the autopilot is told; None: the true one (no model error)
    believed: Airframe | None = None
    #: the relative errors that made ``airframe`` from ``believed`` (a record; zero: none)
    mismatch: Mismatch = field(default_factory=Mismatch)
    actuators: Actuators = field(default_factory=Actuators)
    d1: Disturbance = field(default_factory=Disturbance)  #: translation [m/s^2]
    d2: Disturbance = field(
        default_factory=lambda: Disturbance(amplitude=(0.01, 0.01, 0.01))
    )  #: rotation [rad/s^2]
    fidelity: Fidelity = field(default_factory=Fidelity)
    initial: Initial = field(default_factory=Initial)
    sensors: Sensors = field(default_factory=Sensors)
    wind: Wind = field(default_factory=Wind)
    #: seed of the random disturbance, the sensors' noise, the turbulence and the gusts
    seed: int = 0
    world: str = PAPER  #: the preset the sections were laid over (sitl.worlds)
    #: what the autopilot flies on (autopilot.vehicle.ESTIMATORS): the exact state, or the
    #: on-board EKF on the sensor models
    estimator: str = "exact"
    #: the controllers' gain preset (autopilot.controllers GAIN_PRESETS): paper (Table 4, the
    #: parameters' defaults) or robust (docs/gains.md); --set and PARAM_SET change single gains
    gains: str = PAPER_GAINS

    @property
    def believed_airframe(self) -> Airframe:
        """What the autopilot believes of the vehicle."""
        return self.believed if self.believed is not None else self.airframe

    @property
    def specified_airframe(self) -> Airframe:
        """The vehicle as ``[airframe]`` specifies it, before any ``[mismatch]``."""
        return self.airframe if self.mismatch.exact else self.believed_airframe

    def to_dict(self) -> dict:
        """The nested sections as plain dicts (``asdict``'s result without its deep copies of
        the numbers: every leaf is immutable; ~4 ms less per campaign flight)."""
        return _plain(self)


def _plain(value: Any) -> Any:
    if is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (tuple, list)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


#: Sections built by ``_airframes`` (the truth and the autopilot's belief), not one by one.
_MODEL_SECTIONS = ("airframe", "believed", "mismatch")
_SECTIONS = {
    "airframe": Airframe, "actuators": Actuators, "d1": Disturbance, "d2": Disturbance,
    "fidelity": Fidelity, "initial": Initial, "sensors": Sensors, "wind": Wind,
}


def _build(cls: type, section: str, values: Any, base: Any) -> Any:
    """``base`` with ``values`` (a TOML table) over it; a sub-table builds its own section."""
    if not isinstance(values, dict):
        raise ValueError(f"[{section}] must be a table of keys, got {values!r}")
    known = {f.name for f in fields(cls)}
    unknown = set(values) - known
    if unknown:
        raise ValueError(
            f"unknown key(s) {', '.join(sorted(unknown))} in [{section}] "
            f"(valid: {', '.join(sorted(known))})"
        )
    merged = {f.name: getattr(base, f.name) for f in fields(cls)}
    for key, value in values.items():
        current = merged[key]
        if is_dataclass(current):
            merged[key] = _build(type(current), f"{section}.{key}", value, current)
        else:
            merged[key] = tuple(value) if isinstance(value, list) else value
    try:
        return cls(**merged)
    except ValueError as exc:
        message = str(exc)
        raise ValueError(
            message if message.startswith(section) else f"[{section}] {message}"
        ) from None


def config_from_dict(data: dict, base: SimConfig | None = None,
                     world: str | None = None) -> SimConfig:
    """A SimConfig from nested dicts (the TOML layout) laid over the preset of ``world`` (the
    argument, else the data's ``world`` key; none: no preset, the ``base``'s world);
    ValueError naming a bad field."""
    base = base or SimConfig()
    data = dict(data)
    named = data.pop("world", None)
    if world is None:
        world = named
    if world is not None:
        data = with_preset(check_world(world), data)
    valid = [*_SECTIONS, *_MODEL_SECTIONS[1:], "seed", "world", "estimator", "gains"]
    unknown = set(data) - set(valid)
    if unknown:
        raise ValueError(
            f"unknown section(s) {', '.join(sorted(unknown))} (valid: {', '.join(valid)})"
        )
    parts: dict[str, Any] = dict(zip(_MODEL_SECTIONS, _airframes(data, base), strict=True))
    for section, cls in _SECTIONS.items():
        if section not in parts:
            parts[section] = _build(cls, section, data.get(section, {}), getattr(base, section))
    seed = data.get("seed", base.seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    estimator = data.get("estimator", base.estimator)
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator {estimator!r} unknown (choose from {', '.join(ESTIMATORS)})")
    sensors = parts["sensors"]
    if estimator == "ekf" and not (sensors.imu.enabled
                                   and (sensors.gps.enabled or sensors.vision.enabled)):
        raise ValueError("estimator = \"ekf\" needs [sensors.imu] and [sensors.gps] or "
                         "[sensors.vision] enabled")
    gains = check_gains(data.get("gains", base.gains))
    return SimConfig(**parts, seed=seed, world=base.world if world is None else world,
                     estimator=estimator, gains=gains)


def _airframes(data: dict, base: SimConfig) -> tuple[Airframe, Airframe | None, Mismatch]:
    """The plant's airframe, the autopilot's and the mismatch between them: ``[airframe]`` is
    the vehicle; ``[mismatch]`` makes the plant's differ from it (the autopilot keeps it),
    ``[believed]`` makes the autopilot's differ (the plant keeps it); not both."""
    if "believed" in data and "mismatch" in data:
        raise ValueError("[believed] and [mismatch] both give the autopilot a wrong model: use "
                         "one of them")
    spec = _build(Airframe, "airframe", data.get("airframe", {}), base.specified_airframe)
    if "believed" in data:
        return spec, _build(Airframe, "believed", data["believed"], spec), Mismatch()
    mismatch = base.mismatch
    if "mismatch" in data:
        mismatch = _build(Mismatch, "mismatch", data["mismatch"], base.mismatch)
    if not mismatch.exact:
        return mismatch.true_airframe(spec), spec, mismatch
    if base.believed is not None:  # the base's [believed] keeps its difference
        return spec, _build(Airframe, "believed", data.get("airframe", {}), base.believed), mismatch
    return spec, None, mismatch


def load_config(path: str | Path | None = None, world: str | None = None,
                default_world: str = PAPER) -> SimConfig:
    """The preset of ``world`` (else the file's ``world`` key, else ``default_world``; paper:
    the embedded defaults), overridden by the TOML file at ``path`` if given."""
    if path is None:
        return config_from_dict({}, world=world or default_world)
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"parameter file {path} does not exist") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"parameter file {path} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ValueError(f"parameter file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"parameter file {path} is not valid TOML: {exc}") from None
    try:
        return config_from_dict(data, world=world or data.get("world", default_world))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def disturbance_terms(d: Disturbance, rng: np.random.Generator) -> np.ndarray:
    """d(t) as sinusoids for the plant kernel: an array (3, 3, K) of the amplitude, angular
    frequency and phase of K terms per axis, d_k(t) = sum_j a_kj sin(w_kj t + phase_kj); a
    constant is the term w = 0, phase = pi/2. "random" draws frequencies and phases from
    ``rng``."""
    amp = np.asarray(d.amplitude, dtype=np.float64)
    k = d.components if d.kind == "random" else 1
    terms = np.zeros((3, 3, k))
    a, w, ph = terms[0], terms[1], terms[2]
    if d.kind == "constant":
        a[:, 0], ph[:, 0] = amp, 0.5 * math.pi
    elif d.kind == "sine":
        a[:, 0], w[:, 0] = amp, d.omega
    elif d.kind == "random":
        weights = rng.uniform(0.5, 1.0, size=(3, k))
        a[:] = amp[:, None] * weights / weights.sum(axis=1, keepdims=True)
        w[:] = rng.uniform(0.05, d.omega_max, size=(3, k))
        ph[:] = rng.uniform(0.0, 2.0 * math.pi, size=(3, k))
    return terms
