"""``morphquad campaign replay DIR ROW --out RUN``: one flight of a campaign flown again with
full streams into a run directory, as ``morphquad sim`` writes one, and its metrics checked
against the campaign's row."""

from __future__ import annotations

import math
from pathlib import Path

import pyarrow.compute as pc

from gcs_scripts.campaign.flight import flight_inputs, flight_setup, flown_scenario
from gcs_scripts.campaign.store import FlightStore, read_campaign, table_schema
from gcs_scripts.report.metrics import METRIC_KEYS


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def replay(directory: Path, row: int, out: Path, figures: bool = True) -> tuple[str, int]:
    """Re-fly ``row`` of the campaign in ``directory`` into the run directory ``out``;
    returns the lines to print and the exit status (1 if the flight crashed or its metrics
    differ from the row's)."""
    _, spec = read_campaign(directory)
    inputs = flight_inputs(spec, row)
    try:
        config, params = flight_setup(spec, inputs)
    except ValueError as exc:
        raise ValueError(f"row {row} cannot be flown: {exc}") from None
    from gcs_scripts.flights.sim import fly_to_directory

    result, metrics = fly_to_directory(flown_scenario(inputs.scenario, spec.duration_s),
                                       inputs.controller, out, config, params, figures)
    table = FlightStore(directory, table_schema(spec)).table()
    found = table.filter(pc.equal(table["row"], row)).to_pylist()
    lines = [f"row {row}: {inputs.scenario}/{inputs.label} sample {inputs.sample}, "
             f"{result.sim_s:.3f} s flown"
             + (f", CRASHED: {result.crash_reason}" if result.crashed else "") + f" -> {out}"]
    status = 1 if result.crashed else 0
    if not found:
        lines.append("the campaign has no result for this row yet")
        return "\n".join(lines), status
    differ = [k for k in METRIC_KEYS if found[0][k] is not None
              and not _same(float(found[0][k]), float(metrics[k]))]
    if differ:
        lines.append("metrics DIFFER from the campaign's row: " + ", ".join(
            f"{k} {found[0][k]!r} != {metrics[k]!r}" for k in differ))
        status = 1
    else:
        lines.append(f"metrics match the campaign's row (MSE_position "
                     f"{metrics['mse_position']:.6g}, MSE_attitude "
                     f"{metrics['mse_attitude']:.6g}, MSI {metrics['msi']:.6g})")
    return "\n".join(lines), status
