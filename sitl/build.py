"""The one place that puts a simulated vehicle together: the plant, its autopilot on the 1 ms
loop and, for a vehicle flown over MAVLink, its commander (the flight modes, as the
autopilot's guidance) and its MAVLink component; the Zenoh state bus rides on the loop.

The SITL process, the offline run and the benches all build their vehicle here, so a bench
measures the vehicle that flies. The plant flies the configuration's true airframe, the
autopilot the one it is told (``SimConfig.believed_airframe``: the same unless the parameters
give it a model error).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from autopilot.controllers import gain_preset
from autopilot.frames import TangentPlane
from autopilot.io import GroundTruth
from autopilot.mavlink.vehicle import MavlinkVehicle
from autopilot.modes import Commander
from autopilot.modes.settings import nav_params
from autopilot.params import ParamTable
from autopilot.vehicle import Autopilot, onboard_specs
from autopilot.wire import DEFAULT_HOME, PX4_AUTO_MISSION, PX4_MAIN_AUTO
from sitl.bus import StateBus, TimingProbe, VehicleSamples
from sitl.config import SimConfig
from sitl.loop import SimLoop
from sitl.plant import Plant
from sitl.samples import SampleBuilder
from sitl.scenarios import Scenario
from sitl.sensors import world_sensors
from sitl.wind import wind_params


class ScenarioGuidance:
    """The scenario's trajectory as the autopilot's reference."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario

    def update(self, t_us: int, state, ref) -> None:  # noqa: ANN001 (Guidance protocol)
        self.scenario.reference(t_us * 1e-6, ref)


@dataclass
class SimVehicle:
    """One simulated vehicle on its loop (no attachments yet)."""

    plant: Plant
    autopilot: Autopilot
    loop: SimLoop
    commander: Commander | None = None  #: flown over MAVLink: its flight modes
    mavlink: MavlinkVehicle | None = None  #: flown over MAVLink: its MAVLink component

    def samples(self) -> SampleBuilder:
        """A builder of this vehicle's records (state, reference, control, ...)."""
        return SampleBuilder(self.plant, self.autopilot)

    def publish_on(self, bus: StateBus, timing: TimingProbe | None = None) -> None:
        """Put the vehicle on the Zenoh state bus: its state now, its records after every tick
        (and the pacer's ``timing`` every 10 ticks, if given)."""
        bus.attach(VehicleSamples(self.samples(), timing=timing, timing_every=10),
                   t_us=self.loop.t_us)
        self.loop.attachments.append(bus)


def ground_truth(plant: Plant) -> GroundTruth:
    """The plant's truth for the vehicle's SIM_STATE."""
    return GroundTruth(plant.state, plant.config.airframe.g)


def world_params(plant: Plant) -> list[ParamTable]:
    """The simulated world's live parameters, served by the vehicle as ArduPilot SITL serves
    its SIM_*: the wind's (SIM_WIND_*)."""
    return [wind_params(plant.wind)]


def mavlink_vehicle(config: SimConfig | None = None, *, controller: str | None = None,
                    params: ParamTable | None = None, nav: ParamTable | None = None,
                    home: tuple[float, float, float] = DEFAULT_HOME,
                    sysid: int = 1, estimator: str | None = None) -> SimVehicle:
    """A vehicle flown over MAVLink (``morphquad sitl``): on the ground, disarmed, its
    commander as the autopilot's guidance, home (the origin of its local frame) at ``home``.
    ``params`` (on-board: the config's gain preset is set in it) and ``nav`` (flight-mode)
    parameter tables default to fresh ones;
    ``estimator`` (autopilot.vehicle.ESTIMATORS; default: the config's) fills the state the
    controllers fly on."""
    config = config or SimConfig()
    plant = Plant(config)
    params = params if params is not None else ParamTable(onboard_specs())
    params.update(gain_preset(config.gains))
    autopilot = Autopilot(params=params,
                          controller=controller, airframe=config.believed_airframe,
                          sigma0=plant.state[16:20].copy(),
                          estimator=estimator or config.estimator)
    commander = Commander(autopilot, nav if nav is not None else nav_params(),
                          TangentPlane(*home))
    autopilot.guidance = commander  # the flight modes produce the reference
    mavlink = MavlinkVehicle(autopilot, commander, sysid, world_params=world_params(plant),
                             truth=ground_truth(plant))

    def crashed(t_us: int, p: Plant) -> None:
        commander.report_crash(t_us, p.crash_reason, numerical=bool(p.failure))

    sensors = world_sensors(plant, autopilot.sensors, home, exact_state=autopilot.ekf is None)
    return SimVehicle(plant, autopilot, SimLoop(plant, autopilot, sensors=sensors,
                                                on_crash=crashed), commander, mavlink)


def scenario_vehicle(scenario: Scenario, controller: str | None = None,
                     config: SimConfig | None = None,
                     params: dict[str, float] | None = None,
                     estimator: str | None = None) -> SimVehicle:
    """A vehicle that flies ``scenario`` by itself (the offline run): the plant at the
    scenario's start, its trajectory as the guidance (mode Mission), armed. ``params``
    override on-board parameters by name, over the config's gain preset (ValueError naming a
    refused one); ``estimator`` as for ``mavlink_vehicle``."""
    config = replace(config or SimConfig(), initial=scenario.initial)
    plant = Plant(config)
    table = ParamTable(onboard_specs())
    table.update(gain_preset(config.gains))
    table.update(params or {})
    autopilot = Autopilot(params=table, controller=controller, airframe=config.believed_airframe,
                          sigma0=plant.state[16:20].copy(),
                          estimator=estimator or config.estimator)
    autopilot.guidance = ScenarioGuidance(scenario)
    autopilot.mode = (PX4_MAIN_AUTO, PX4_AUTO_MISSION)
    autopilot.arm()
    return SimVehicle(plant, autopilot, SimLoop(plant, autopilot))
