"""The offline section of ``morphquad bench``: the cost of one plant step, one autopilot step
and a whole loop tick (without and with recording), and the real-time factor of the paper's
scenarios flown offline; the vehicle is the one the offline run builds (``sitl.build``)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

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
    """Plant, autopilot and loop costs per 1 ms tick, and the scenarios' real-time factors."""
    figures = {} if figures is None else figures
    from sitl.build import scenario_vehicle
    from sitl.loop import SimLoop
    from sitl.offline import Recorder, run_offline
    from sitl.samples import SampleBuilder
    from sitl.scenarios import CIRCLE, SCENARIOS, SQUARE

    calls, repeats = (2000, 3) if quick else (10000, 7)
    vehicle = scenario_vehicle(CIRCLE)
    plant, autopilot = vehicle.plant, vehicle.autopilot
    rows: list[Row] = []
    cmd = autopilot.step(0, plant.state).copy()
    s0 = plant.state.copy()

    def plant_step() -> None:
        plant.state[:] = s0
        plant.step(0, 1000, cmd)

    med, low = _per_call_us(plant_step, calls, repeats)
    copy_us, _ = _per_call_us(lambda: plant.state.__setitem__(slice(None), s0), calls, repeats)
    figures["us_per_tick_plant"] = med - copy_us
    rows.append(("plant.step (RK4, 1 ms)", f"{med - copy_us:.2f} us",
                 f"min {low - copy_us:.2f}, state reset between calls subtracted"))
    clock = [0]

    def autopilot_step() -> None:
        clock[0] += 1000
        autopilot.step(clock[0], s0)

    med, low = _per_call_us(autopilot_step, calls, repeats)
    figures["us_per_tick_autopilot"] = med
    rows.append(("autopilot.step (guidance+morphing+controller+mixer)", f"{med:.2f} us",
                 f"min {low:.2f}"))
    plant.reset()
    loop = SimLoop(plant, autopilot)
    med, low = _per_call_us(loop.tick, calls, repeats)
    figures["us_per_tick"] = med
    figures["realtime_factor"] = 1e3 / med
    rows.append(("loop tick (plant + autopilot), no recording", f"{med:.2f} us",
                 f"{1e3 / med:.0f}x real time"))
    sink_bytes = [0]
    recorder = Recorder(SampleBuilder(plant, autopilot),
                        lambda _t, data: sink_bytes.__setitem__(0, sink_bytes[0] + len(data)))
    loop.attachments.append(recorder)
    med, low = _per_call_us(loop.tick, calls, repeats)
    rows.append(("loop tick, recording 4 topics", f"{med:.2f} us", f"{1e3 / med:.0f}x real time"))
    for scen in (SQUARE,) if quick else SCENARIOS.values():
        for controller in ("st", "backstepping"):
            factors = [run_offline(scen, controller, sink=lambda _t, _d: None).real_time_factor
                       for _ in range(1 if quick else 3)]
            rows.append((f"offline {scen.name}/{controller}, recorded",
                         f"{statistics.median(factors):.0f}x real time",
                         f"{scen.duration_s:.0f} s simulated, {len(factors)} runs"))
    return rows
