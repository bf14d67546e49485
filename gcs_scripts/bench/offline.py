"""The offline section of ``morphquad bench``: the cost of one plant step, and per registered
controller of one autopilot step and a whole loop tick (without and with recording), and the
real-time factor of the paper's scenarios flown offline by each on the per-tick and the
compiled path (``sitl.flight_kernel``), side by side; the vehicle is the one the offline run
builds (``sitl.build``). Each loop is timed on a vehicle of its own flying the
circle from its start (one stepped ahead by the step benchmark would see a dt of -70 s on its
first tick, and a crashed plant stops stepping: a crash is reported in its row)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from autopilot.controllers.base import ROBUST_GAINS
from gcs_scripts.bench import Figures, Row


def _per_call_us(fn: Callable[[], object], calls: int, repeats: int) -> tuple[float, float]:
    """Median and minimum over ``repeats`` of the mean cost of ``fn`` in microseconds."""
    fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(samples), min(samples)


def offline_benchmarks(quick: bool = False, figures: Figures | None = None) -> list[Row]:
    """Plant, autopilot and loop costs per 1 ms tick, per registered controller, and the
    scenarios' real-time factors. The unsuffixed figures are the default controller's
    (CTL_TYPE 0); ``<figure>_<controller>`` is each controller's."""
    figures = {} if figures is None else figures
    from autopilot.controllers import controller_names
    from sitl.build import scenario_vehicle
    from sitl.offline import run_offline
    from sitl.scenarios import CIRCLE, SCENARIOS, SQUARE

    calls, repeats = (2000, 3) if quick else (10000, 7)
    names = controller_names()
    vehicle = scenario_vehicle(CIRCLE, names[0])
    plant, autopilot = vehicle.plant, vehicle.autopilot
    rows: list[Row] = []
    cmd = autopilot.step(0).copy()  # its sensor input: the plant's first state
    s0 = plant.state.copy()

    def plant_step() -> None:
        plant.state[:] = s0
        plant.step(0, 1000, cmd)

    med, low = _per_call_us(plant_step, calls, repeats)
    copy_us, _ = _per_call_us(lambda: plant.state.__setitem__(slice(None), s0), calls, repeats)
    figures["us_per_tick_plant"] = med - copy_us
    rows.append(("plant.step (RK4, 1 ms)", f"{med - copy_us:.2f} us",
                 f"min {low - copy_us:.2f}, state reset between calls subtracted"))
    rows += plant_part_rows(plant, cmd, s0, calls, repeats, copy_us, figures)
    rows += sensor_rows(names[0], calls, repeats, figures)
    for name in names:
        rows += _controller_rows(name, s0, calls, repeats, figures, default=name == names[0])
    rows += _estimator_rows(calls, repeats, figures)
    rows += realistic_world_rows(names[0], calls, repeats, figures)
    runs = 1 if quick else 3
    for scen in (SQUARE,) if quick else SCENARIOS.values():
        for controller in names:
            for path in ("per-tick", "auto"):
                results = [run_offline(scen, controller, sink=lambda _t, _d: None, path=path)
                           for _ in range(runs)]
                rows.append((f"offline {scen.name}/{controller}, recorded, "
                             f"{results[0].path.split(':')[0]}",
                             f"{statistics.median(r.real_time_factor for r in results):.0f}x "
                             "real time",
                             f"{scen.duration_s:.0f} s simulated, {len(results)} runs"))
    rows += compiled_rows(names[0], runs, figures)
    return rows


#: The realistic world's sensor models (sitl.sensors), all of them on.
SENSOR_MODELS = ("imu", "baro", "mag", "gps", "vision", "arms")


def sensor_rows(controller: str, calls: int, repeats: int, figures: Figures) -> list[Row]:
    """The world's sensors per tick on a plant at rest (the paper world's exact ones, the IMU
    model, all six models), and the loop tick flying the circle with all six on."""
    from autopilot.io import SensorInput
    from sitl.build import scenario_vehicle
    from sitl.config import config_from_dict
    from sitl.plant import Plant
    from sitl.scenarios import CIRCLE
    from sitl.sensors import world_sensors

    rows: list[Row] = []
    sets = {"paper": {}, "imu": {"imu": {"enabled": True}},
            "all": {n: {"enabled": True} for n in SENSOR_MODELS}}
    labels = {"paper": "paper world (exact state, battery, magnetometer)",
              "imu": "paper world's + IMU model",
              "all": f"paper world's + {', '.join(SENSOR_MODELS)}"}
    for key, sensors in sets.items():
        world = world_sensors(Plant(config_from_dict({"sensors": sensors})), SensorInput())
        clock = [0]

        def sample(world=world, clock=clock) -> None:  # noqa: ANN001 (bound per set)
            clock[0] += 1000
            world.sample(clock[0])

        med, low = _per_call_us(sample, calls, repeats)
        figures[f"us_per_tick_sensors_{key}"] = med
        rows.append((f"world sensors: {labels[key]}", f"{med:.2f} us", f"min {low:.2f}"))
    config = config_from_dict({"sensors": sets["all"]})
    vehicle = scenario_vehicle(CIRCLE, controller, config=config)
    med, low = _per_call_us(vehicle.loop.tick, calls, repeats)
    figures["us_per_tick_realistic_sensors"] = med
    rows.append((f"loop tick, {controller}, all six sensor models on, no recording",
                 f"{med:.2f} us", f"{1e3 / med:.0f}x real time" + _crash_note(vehicle.plant)))
    return rows


def realistic_world_rows(controller: str, calls: int, repeats: int,
                         figures: Figures) -> list[Row]:
    """The loop tick of the realistic world (its whole preset: sensor models, EKF, rotor
    chain, wind, model error; the robust gains) flying the circle, beside the paper world's
    (``us_per_tick``, measured before it in the same run)."""
    from sitl.build import scenario_vehicle
    from sitl.config import load_config
    from sitl.scenarios import CIRCLE
    from sitl.worlds import REALISTIC

    config = replace(load_config(None, REALISTIC), gains=ROBUST_GAINS)
    vehicle = scenario_vehicle(CIRCLE, controller, config=config)
    med, low = _per_call_us(vehicle.loop.tick, calls, repeats)
    figures["us_per_tick_realistic_world"] = med
    paper = figures.get("us_per_tick")
    beside = f"; paper world {paper:.2f} us ({med / paper:.1f}x)" if paper else ""
    return [(f"loop tick, realistic world, {controller} ({ROBUST_GAINS} gains), no recording",
             f"{med:.2f} us", f"min {low:.2f}, {1e3 / med:.0f}x real time{beside}"
             + _crash_note(vehicle.plant))]


def compiled_rows(controller: str, runs: int, figures: Figures) -> list[Row]:
    """The 60 s square with ``controller`` on the compiled path beside the per-tick path:
    per tick and real-time factor with no records, with eq. (84) computed from the 1 kHz
    streams held in memory, with every metric of the report computed from the metric samples
    the flight writes as it goes (no streams: a campaign's flight), and ``morphquad sim
    square --no-figures`` end to end (its run directory, ULog and report; process start-up
    and kernel loading excluded)."""
    import tempfile
    from pathlib import Path

    from autopilot.wire import RECORDS
    from gcs_scripts.flights.memory import fly_samples
    from gcs_scripts.flights.sim import fly_to_directory
    from gcs_scripts.report.metrics import compute_metrics, sample_metrics
    from gcs_scripts.runs.rundir import Run
    from sitl.config import SimConfig
    from sitl.offline import run_offline
    from sitl.scenarios import SQUARE

    def with_metrics(path: str) -> float:
        streams: dict[str, list[bytes]] = {}
        t0 = time.perf_counter()
        result = run_offline(SQUARE, controller, path=path,
                             sink=lambda t, d: streams.setdefault(t, []).append(d))
        compute_metrics(Run.from_streams({t: np.frombuffer(b"".join(parts), RECORDS[t])
                                          for t, parts in streams.items()}))
        return (time.perf_counter() - t0) / result.ticks * 1e6

    def on_the_fly(path: str) -> float:
        t0 = time.perf_counter()
        result, manifest = fly_samples(SQUARE, SQUARE.name, controller, SimConfig(), {},
                                       path)
        sample_metrics(result.samples, manifest)
        return (time.perf_counter() - t0) / result.ticks * 1e6

    def bare(path: str) -> float:
        result = run_offline(SQUARE, controller, path=path)
        return result.wall_s / result.ticks * 1e6

    def sim_command() -> float:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result, _ = fly_to_directory("square", controller, Path(tmp) / "run", SimConfig(),
                                         {}, figures=False)
            return (time.perf_counter() - t0) / result.ticks * 1e6

    rows: list[Row] = []
    kinds = (("bare", "no records", bare), ("metrics", "eq. 84 from all 1 kHz streams",
                                              with_metrics),
             ("samples", "metrics on the fly (every report metric), streams skipped",
              on_the_fly))
    for kind, what, fly in kinds:
        for path in ("per-tick", "auto"):
            us = statistics.median(fly(path) for _ in range(runs))
            label = "compiled" if path == "auto" else path
            key = f"{kind}_{label.replace('-', '_')}"
            figures[f"square_us_per_tick_{key}"] = us
            rows.append((f"square/{controller} 60 s, {label} path, {what}", f"{us:.2f} us/tick",
                         f"{1e3 / us:.0f}x real time, median of {runs}"))
    us = statistics.median(sim_command() for _ in range(runs))
    figures["sim_square_realtime_factor"] = 1e3 / us
    rows.append((f"sim square --no-figures ({controller}), end to end", f"{1e3 / us:.0f}x "
                 "real time", f"{us:.2f} us/tick: run directory, ULog, report; start-up "
                 f"excluded, median of {runs}"))
    return rows


#: The plant's realism parts, each on its own (sitl/default.toml's realistic values), then all.
_PLANT_PARTS: dict[str, dict[str, dict]] = {
    "rotor lag 12.5/25 ms": {"actuators": {"motor_tau": 0.0125, "motor_tau_down": 0.025}},
    "ESC 400 Hz, 2000 steps": {"actuators": {"esc_rate": 400.0, "esc_steps": 2000}},
    "voltage-limited rotors": {"actuators": {"voltage_limit": True}},
    "wind 5 m/s + Dryden 1 m/s + gusts": {"wind": {"speed": 5.0, "turbulence": 1.0,
                                                   "gust": 2.0}},
    "J' + arm momentum": {"fidelity": {"inertia_rate": True, "arm_momentum": True}},
}


def plant_part_rows(plant, cmd: np.ndarray, s0: np.ndarray, calls: int,  # noqa: ANN001 (Plant)
                    repeats: int, copy_us: float, figures: Figures) -> list[Row]:
    """plant.step with each realism part on by itself, and with all of them, on the clock
    (the wind samples at its own rate: a step's figure is the mean over its ticks)."""
    from sitl.config import config_from_dict
    from sitl.plant import Plant

    parts = {**_PLANT_PARTS, "all of the above": {}}
    for sections in _PLANT_PARTS.values():
        for section, keys in sections.items():
            parts["all of the above"].setdefault(section, {}).update(keys)
    rows: list[Row] = []
    base = plant.config.to_dict()
    for label, sections in parts.items():
        data = {k: base[k] for k in ("airframe", "d1", "d2", "initial")}
        part = Plant(config_from_dict({**data, **sections}))
        clock = [0]

        def step(p=part, c=clock) -> None:  # noqa: ANN001
            p.state[:] = s0
            p.step(c[0], 1000, cmd)
            c[0] += 1000

        med, low = _per_call_us(step, calls, repeats)
        key = "us_per_tick_plant_" + "".join(ch if ch.isalnum() else "_" for ch in label)
        figures[key] = med - copy_us
        rows.append((f"plant.step, {label}", f"{med - copy_us:.2f} us",
                     f"min {low - copy_us:.2f}; paper world {figures['us_per_tick_plant']:.2f}"))
    return rows


def _controller_rows(name: str, s0: np.ndarray, calls: int, repeats: int, figures: Figures,
                     default: bool) -> list[Row]:
    """One controller's autopilot step (at the state ``s0``) and loop tick (a vehicle of its
    own flying the circle from its start; ``default``: also recording)."""
    from sitl.build import scenario_vehicle
    from sitl.offline import Recorder
    from sitl.scenarios import CIRCLE

    rows: list[Row] = []
    autopilot = scenario_vehicle(CIRCLE, name).autopilot
    clock = [0]

    def autopilot_step() -> None:
        clock[0] += 1000
        autopilot.step(clock[0])  # its sensor input holds the first state, s0

    def figure(key: str, value: float) -> None:
        figures[f"{key}_{name}"] = value
        if default:
            figures[key] = value

    med, low = _per_call_us(autopilot_step, calls, repeats)
    figure("us_per_tick_autopilot", med)
    rows.append((f"autopilot.step, {name} (guidance+morphing+controller+mixer)",
                 f"{med:.2f} us", f"min {low:.2f}"))
    vehicle = scenario_vehicle(CIRCLE, name)
    med, low = _per_call_us(vehicle.loop.tick, calls, repeats)
    figure("us_per_tick", med)
    figure("realtime_factor", 1e3 / med)
    rows.append((f"loop tick (plant + autopilot), {name}, no recording", f"{med:.2f} us",
                 f"{1e3 / med:.0f}x real time" + _crash_note(vehicle.plant)))
    if default:
        vehicle = scenario_vehicle(CIRCLE, name)
        sink_bytes = [0]
        vehicle.loop.attachments.append(Recorder(
            vehicle.samples(),
            lambda _t, data: sink_bytes.__setitem__(0, sink_bytes[0] + len(data))))
        med, low = _per_call_us(vehicle.loop.tick, calls, repeats)
        rows.append((f"loop tick, {name}, recording 4 topics", f"{med:.2f} us",
                     f"{1e3 / med:.0f}x real time" + _crash_note(vehicle.plant)))
    return rows


def _estimator_rows(calls: int, repeats: int, figures: Figures) -> list[Row]:
    """The on-board EKF's cost per tick (autopilot.estimation.Ekf.update) on the samples of a
    vehicle at rest: a new IMU sample every tick, GNSS at 10 Hz, barometer and magnetometer at
    50 Hz, so the figure is the mean of prediction and fusion ticks."""
    from autopilot.estimation import EKF_SPECS, Ekf
    from autopilot.io import SensorInput
    from autopilot.params import ParamTable
    from autopilot.wire import DEFAULT_HOME

    inputs = SensorInput()
    inputs.imu.values[:] = (0.0, 0.0, 0.0, 0.0, 0.0, 9.81)
    inputs.mag.values[:] = (0.01, -0.21, -0.43)  # the field seen facing east, FLU [gauss]
    inputs.gps.values[:] = (*DEFAULT_HOME, 0.0, 0.0, 0.0, 0.5, 0.8, 3, 10)
    inputs.baro.values[:] = (95_600.0, 20.0)
    ekf = Ekf(ParamTable(EKF_SPECS), 9.81)
    omega = np.zeros(4)
    clock = [0]

    def update() -> None:
        t = clock[0] = clock[0] + 1000
        inputs.imu.t_us = t
        if t % 20_000 == 0:
            inputs.baro.t_us = inputs.mag.t_us = t
            if t % 100_000 == 0:
                inputs.gps.t_us = t
        ekf.update(t, inputs, omega)

    for _ in range(2000):  # past the start, into the fusing filter
        update()
    med, low = _per_call_us(update, calls, repeats)
    figures["us_per_tick_ekf"] = med
    return [("ekf update (IMU 1 kHz, GNSS 10 Hz, baro+mag 50 Hz)", f"{med:.2f} us",
             f"min {low:.2f}; " + ("fusing" if ekf.initialised else "NOT STARTED, invalid"))]


def _crash_note(plant) -> str:  # noqa: ANN001 (sitl.plant.Plant)
    """A crashed plant stops stepping, which would flatter the figure: say so."""
    return f" -- CRASHED ({plant.crash_reason}), figure invalid" if plant.crashed else ""
