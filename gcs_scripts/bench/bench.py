"""``morphquad bench``: the speed figures, measured on the real code paths and printed as tables.

Sections: ``offline`` (cost of one plant step, one autopilot step, a whole recorded tick, and
the real-time factor of the paper's scenarios), ``sitl`` (pacing lag, overruns, CPU share and
the real-time factor with MAVLink on) and ``bus`` (Zenoh publish cost, latency, losses).
Each figure is the median of several repeats in one run; the machine is shared and noisy, so
compare ratios measured together rather than numbers from different runs.
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import time
from collections.abc import Callable

import numpy as np

Row = tuple[str, str, str]  #: (figure, value, note)
#: Figures that --json reports as numbers, filled by the sections as they measure.
Figures = dict[str, float]

SECTIONS = {
    "offline": None,  # here
    "sitl": ("gcs_scripts.bench.sitl_process", "sitl_benchmarks"),
    "bus": ("gcs_scripts.bench.state_bus", "bus_benchmarks"),
}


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
    from autopilot.vehicle import Autopilot
    from sitl.config import SimConfig
    from sitl.loop import SimLoop
    from sitl.offline import Recorder, ScenarioGuidance, run_offline
    from sitl.plant import Plant
    from sitl.samples import SampleBuilder
    from sitl.scenarios import CIRCLE, SCENARIOS, SQUARE

    calls, repeats = (2000, 3) if quick else (10000, 7)
    plant = Plant(SimConfig(initial=CIRCLE.initial))
    autopilot = Autopilot(sigma0=plant.state[16:20].copy())
    autopilot.guidance = ScenarioGuidance(CIRCLE)
    autopilot.arm()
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help="comma-separated sections to run (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    parser.add_argument("--json", action="store_true",
                        help="print the figures as one JSON object instead of tables")


def _print(section: str, rows: list[Row]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    print(f"\n== {section} ==")
    for figure, value, note in rows:
        print(f"{figure:<{widths[0]}}  {value:>{widths[1]}}  {note}")


def run(args: argparse.Namespace) -> int:
    wanted = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown:
        print(f"morphquad bench: unknown section(s) {', '.join(unknown)} "
              f"(choose from {', '.join(SECTIONS)})")
        return 2
    np.seterr(all="ignore")
    figures: Figures = {}
    for section in wanted:
        if SECTIONS[section] is None:
            rows = offline_benchmarks(args.quick, figures)
        else:
            module_name, function = SECTIONS[section]
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError:
                if not args.json:
                    print(f"\n== {section} ==\nnot available in this build")
                continue
            rows = getattr(module, function)(quick=args.quick, figures=figures)
        if not args.json:
            _print(section, rows)
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in figures.items()}, indent=1))
    return 0
