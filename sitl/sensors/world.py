"""The world's sensors as configured: the paper world's (``PaperSensors``) when no model is
on, which draws no random number; otherwise the paper world's battery monitor, the exact state
if the autopilot flies on it, and every model that is on, each with its own random stream of
the world seed."""

from __future__ import annotations

import numpy as np

from autopilot.io import SensorInput
from autopilot.wire import DEFAULT_HOME
from sitl.sensors.arms import ArmAngles
from sitl.sensors.baro import Barometer
from sitl.sensors.gnss import Gnss
from sitl.sensors.imu import Imu
from sitl.sensors.mag import Magnetometer
from sitl.sensors.paper import PaperSensors
from sitl.sensors.sampled import SampledSensor
from sitl.sensors.vision import Vision

#: Each model's random stream: numpy's Generator of the seed sequence (world seed, stream).
STREAMS = {"imu": 1, "baro": 2, "mag": 3, "gps": 4, "vision": 5, "arms": 6}


def sensor_rng(seed: int, name: str) -> np.random.Generator:
    """The random stream of the model ``name`` in the world of ``seed``."""
    return np.random.default_rng([seed, STREAMS[name]])


class RealisticSensors:
    """The paper world's battery (and exact state, if ``exact_state``: an estimator on board
    flies on the models otherwise, and the truth stays off board), and the models of
    ``plant.config.sensors`` that are on, into ``inputs``; ``home`` (lat, lon, alt AMSL) places
    the world on Earth."""

    def __init__(self, plant, inputs: SensorInput,  # noqa: ANN001 (sitl.plant.Plant)
                 home: tuple[float, float, float] = DEFAULT_HOME,
                 exact_state: bool = True) -> None:
        cfg, seed, s = plant.config.sensors, plant.config.seed, plant.state
        self.paper = PaperSensors(plant, inputs, battery=plant.battery,
                                  exact_mag=not cfg.mag.enabled, exact_state=exact_state)
        self.plant, self.inputs = plant, inputs
        self.models: dict[str, SampledSensor] = {}
        if cfg.imu.enabled:
            self.models["imu"] = Imu(cfg.imu, s, plant.config.airframe.g, inputs.imu,
                                     sensor_rng(seed, "imu"))
        if cfg.baro.enabled:
            self.models["baro"] = Barometer(cfg.baro, s, home[2], inputs.baro,
                                            sensor_rng(seed, "baro"))
        if cfg.mag.enabled:
            self.models["mag"] = Magnetometer(cfg.mag, s, home, inputs.mag,
                                              sensor_rng(seed, "mag"))
        if cfg.gps.enabled:
            self.models["gps"] = Gnss(cfg.gps, s, home, inputs.gps, sensor_rng(seed, "gps"))
        if cfg.vision.enabled:
            self.models["vision"] = Vision(cfg.vision, s, inputs.vision,
                                           sensor_rng(seed, "vision"))
        if cfg.arms.enabled:
            self.models["arms"] = ArmAngles(cfg.arms, s, inputs.arms, sensor_rng(seed, "arms"))
        self._models = list(self.models.values())

    @property
    def battery(self):  # noqa: ANN201 (sitl.battery.Battery)
        return self.paper.battery

    def sample(self, t_us: int) -> None:
        """The samples due at ``t_us``: the plant holds the state of that time."""
        self.paper.sample(t_us)
        for model in self._models:
            model.sample(t_us)


def world_sensors(plant, inputs: SensorInput,  # noqa: ANN001 (sitl.plant.Plant)
                  home: tuple[float, float, float] = DEFAULT_HOME,
                  exact_state: bool = True) -> PaperSensors | RealisticSensors:
    """The sensors of ``plant.config``: the paper world's unless a model is on;
    ``exact_state`` False (the autopilot flies on an estimator) leaves the exact state out."""
    if not plant.config.sensors.any_enabled:
        return PaperSensors(plant, inputs, battery=plant.battery, exact_state=exact_state)
    return RealisticSensors(plant, inputs, home, exact_state)
