"""One flight of a campaign: its inputs from the spec and its row, flown offline, one row out.

A flight is ``sitl.offline.run_offline`` as ``morphquad sim`` flies it; its metrics are the
report's (``gcs_scripts.report.metrics``), computed from the metric samples the flight writes
as it goes (no stream is kept: ``campaign replay`` re-flies a row with all of them). A flight
that crashes is a row that says when and why; one that raises is a row with the error.
"""

from __future__ import annotations

import ctypes
import json
import math
from dataclasses import dataclass, replace
from typing import Any

from autopilot.vehicle import onboard_specs
from gcs_scripts.campaign.sampling import draw_sample, flight_seed
from gcs_scripts.campaign.spec import (
    CampaignSpec,
    apply_world,
    draw_value,
    parse_spec,
    world_field,
)
from gcs_scripts.flights.memory import fly_samples
from gcs_scripts.report.metrics import METRIC_KEYS, sample_metrics
from sitl.config import SimConfig
from sitl.scenarios import Scenario, WaypointScenario, scenario

#: The columns of every row besides the parameters and the metrics, in table order.
KEY_COLUMNS = ("row", "sample", "scenario", "controller", "seed")
RESULT_COLUMNS = ("success", "crashed", "crash_time_s", "crash_reason", "refused_folds",
                  "error", "sim_s")


@dataclass(frozen=True)
class TruncatedWaypoints(WaypointScenario):
    """A waypoint scenario flown only for its first ``stop_s`` seconds (a spec's duration_s)."""

    stop_s: float = math.inf

    @property
    def duration_s(self) -> float:
        return min(self.stop_s, super().duration_s)


def flown_scenario(name: str, duration_s: float | None) -> Scenario:
    """The scenario ``name``, cut to its first ``duration_s`` seconds if given."""
    scen = scenario(name)
    if duration_s is None or duration_s >= scen.duration_s:
        return scen
    if isinstance(scen, WaypointScenario):
        return TruncatedWaypoints(scen.name, scen.start, scen.segments, scen.description,
                                  stop_s=duration_s)
    return replace(scen, duration_s=duration_s)


@dataclass(frozen=True)
class FlightInputs:
    row: int
    sample: int
    scenario: str
    label: str  #: the controller or gain preset named in the spec
    controller: str
    seed: int
    drawn: dict[str, Any]  #: the drawn value of each parameter (a factor if relative)

    def key(self) -> dict[str, Any]:
        return {"row": self.row, "sample": self.sample, "scenario": self.scenario,
                "controller": self.label, "seed": self.seed}


def flight_inputs(spec: CampaignSpec, row: int) -> FlightInputs:
    """What the flight of ``row`` flies: a function of the spec and the row only."""
    if not 0 <= row < spec.flights:
        raise ValueError(f"row {row} is not in the campaign (rows 0..{spec.flights - 1})")
    sample, scen, case = spec.row(row)
    return FlightInputs(row, sample, scen, case.label, case.controller,
                        flight_seed(spec.seed, sample),
                        draw_sample(spec.seed, sample, spec.parameters))


def flight_setup(spec: CampaignSpec, inputs: FlightInputs) -> tuple[SimConfig, dict[str, float]]:
    """The world and the on-board parameters of a flight; ValueError for a drawn value
    outside its range (the flight is then a row with that error)."""
    case = next(c for c in spec.cases if c.label == inputs.label)
    world: dict[str, Any] = {}
    params = dict(case.params)
    for key, value in inputs.drawn.items():
        dist = spec.parameters[key]
        field = world_field(spec.base, key)
        if field is not None:
            world[key] = draw_value(dist, value, field[2])
        else:
            pspec = next(s for s in onboard_specs() if s.name == key)
            number = draw_value(dist, value, params.get(key, pspec.default))
            params[key] = float(round(number)) if pspec.integer else float(number)
    config = apply_world(replace(spec.base, seed=inputs.seed), world)
    return config, params


def _row(spec: CampaignSpec, inputs: FlightInputs, result: dict[str, Any],
         metrics: dict[str, Any]) -> dict[str, Any]:
    result = {"success": False, "crashed": False, "crash_time_s": None, "crash_reason": "",
              "refused_folds": "", "error": "", "sim_s": None, **result}
    metrics = {**dict.fromkeys(METRIC_KEYS), **metrics}
    result["success"] = succeeded(spec, result, metrics)
    return {**inputs.key(), **inputs.drawn, **result, **metrics}


def error_row(spec: CampaignSpec, inputs: FlightInputs, error: str) -> dict[str, Any]:
    """The row of a flight that did not fly to a result: its inputs and the error."""
    return _row(spec, inputs, {"error": error}, {})


def fly(spec: CampaignSpec, row: int) -> dict[str, Any]:
    """The table row of flight ``row``: inputs, the report's metrics, success or crash (time
    and cause) or the error it raised."""
    inputs = flight_inputs(spec, row)
    try:
        config, params = flight_setup(spec, inputs)
        flown, manifest = fly_samples(flown_scenario(inputs.scenario, spec.duration_s),
                                      inputs.scenario, inputs.controller, config, params)
        result = {"crashed": flown.crashed, "crash_reason": flown.crash_reason,
                  "crash_time_s": flown.sim_s if flown.crashed else None,
                  "refused_folds": "; ".join(flown.refused_folds), "sim_s": flown.sim_s}
        try:
            metrics = sample_metrics(flown.samples, manifest)
        except Exception:  # noqa: BLE001 - a flight crashed before its first sample
            if not flown.crashed:
                raise
            metrics = {}
    except Exception as exc:  # noqa: BLE001 - a flight that raises is a row, not a lost campaign
        return error_row(spec, inputs, f"{type(exc).__name__}: {exc}")
    return _row(spec, inputs, result, metrics)


def succeeded(spec: CampaignSpec, result: dict[str, Any], metrics: dict[str, Any]) -> bool:
    """Flown to the end without a crash, an error or a refused fold, every metric of the
    spec's [success] table within its bound."""
    if result["crashed"] or result["error"] or result["refused_folds"]:
        return False
    return all(metrics[k] is not None and metrics[k] <= bound
               for k, bound in spec.success.items())


#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def reuse_freed_memory() -> bool:
    """Have glibc's malloc keep freed memory for the next flight rather than give it back to
    the kernel: else a 60 s flight's ~35 MB of records are fresh pages every time (~8700 page
    faults, ~18 ms of system time a flight). Blocks up to 32 MB (glibc's limit for this) come
    from the heap, which is trimmed only past 1 GB free. False (nothing done) without glibc."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, 32 << 20) and mallopt(_M_TRIM_THRESHOLD, 1 << 30))


_parsed: dict[str, CampaignSpec] = {}


def fly_batch(source: dict, rows: list[int]) -> list[dict[str, Any]]:
    """The rows of a batch (a Dask task); the spec travels as its plain dict, parsed once per
    worker process (which then keeps its freed memory: ``reuse_freed_memory``)."""
    text = json.dumps(source, sort_keys=True)
    if text not in _parsed:
        if not _parsed:
            reuse_freed_memory()
        _parsed.clear()
        _parsed[text] = parse_spec(source)
    return [fly(_parsed[text], row) for row in rows]
