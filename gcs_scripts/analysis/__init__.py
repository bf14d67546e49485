"""Flights read with the field's own tools: pandas DataFrames of a run directory
(``open_run``, ``open_runs``), their Parquet/CSV export (``morphquad export``) and PX4 ULog
logs (``flight.ulg``, ``flight_log``), and Rerun recordings (``rerun_log``: the live view
``morphquad view`` and ``flight.rrd``). All of it reads run directories or the Zenoh bus, as an
outside tool would; nothing here is imported by the loop.

pandas is imported on first use of the DataFrame API, so writing a ULog (``morphquad sim``)
does not pay for it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["RunFrames", "open_run", "open_runs"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from gcs_scripts.analysis import dataframes

        return getattr(dataframes, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
