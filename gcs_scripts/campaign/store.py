"""A campaign directory: ``campaign.json`` (the spec it flies) and its table, one Parquet part
per finished batch, then ``flights.parquet``.

Each batch's rows go into ``DIR/parts/`` as soon as the batch is back, written to a temporary
name and renamed, so a campaign killed at any moment keeps every finished flight whole and
``--resume`` knows what is missing. At the end the parts become ``DIR/flights.parquet``, one
row per flight sorted by row number, with a column type fixed by the spec (never by which rows
happened to share a batch): the same spec gives the same table.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from gcs_scripts.campaign.flight import KEY_COLUMNS, RESULT_COLUMNS
from gcs_scripts.campaign.spec import CampaignSpec, SpecError, parse_spec
from gcs_scripts.report.metrics import METRIC_KEYS
from gcs_scripts.runs.rundir import RunDirError

CAMPAIGN_NAME = "campaign.json"
TABLE_NAME = "flights.parquet"
PARTS_DIR = "parts"
_TYPES = {"row": pa.int64(), "sample": pa.int64(), "seed": pa.int64(), "scenario": pa.string(),
          "controller": pa.string(), "success": pa.bool_(), "crashed": pa.bool_(),
          "crash_time_s": pa.float64(), "crash_reason": pa.string(),
          "refused_folds": pa.string(), "error": pa.string(), "sim_s": pa.float64(),
          "n_samples": pa.int64()}


def table_schema(spec: CampaignSpec) -> pa.Schema:
    """The columns of a campaign's table: the flight's key, the drawn parameters, the result,
    the report's metrics."""
    columns = [pa.field(c, _TYPES[c]) for c in KEY_COLUMNS]
    for key, dist in spec.parameters.items():
        sample = dist.extremes()[0]
        kind = (pa.bool_() if isinstance(sample, bool) else
                pa.string() if isinstance(sample, str) else pa.float64())
        columns.append(pa.field(key, kind))
    columns += [pa.field(c, _TYPES[c]) for c in RESULT_COLUMNS]
    columns += [pa.field(k, _TYPES.get(k, pa.float64())) for k in METRIC_KEYS]
    return pa.schema(columns)


def is_campaign_dir(path: str | Path) -> bool:
    return (Path(path) / CAMPAIGN_NAME).is_file()


def read_campaign(out: str | Path) -> tuple[dict, CampaignSpec]:
    """``DIR/campaign.json`` and the spec it holds; RunDirError naming what is wrong."""
    path = Path(out) / CAMPAIGN_NAME
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunDirError(f"{out}: not a campaign directory (no {CAMPAIGN_NAME})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunDirError(f"{path}: cannot be read: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("spec"), dict):
        raise RunDirError(f"{path}: holds no campaign spec")
    try:
        return doc, parse_spec(doc["spec"])
    except SpecError as exc:
        raise RunDirError(f"{path}: {exc}") from None


def _write_atomic(table: pa.Table, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def _read(path: Path, schema: pa.Schema) -> pa.Table:
    try:
        return pq.read_table(path, schema=schema)
    except (pa.ArrowException, OSError) as exc:
        raise RunDirError(f"{path}: not a table of this campaign: {exc}") from None


class FlightStore:
    """The table of one campaign directory."""

    def __init__(self, out: str | os.PathLike, schema: pa.Schema) -> None:
        self.out = Path(out)
        self.parts = self.out / PARTS_DIR
        self.schema = schema

    def append(self, rows: list[dict[str, Any]]) -> Path:
        """Write one finished batch as a part of the table (whole, or not at all)."""
        self.parts.mkdir(parents=True, exist_ok=True)
        first, last = rows[0]["row"], rows[-1]["row"]
        table = pa.Table.from_pylist(rows, schema=self.schema)
        return _write_atomic(table, self.parts / f"rows-{first:08d}-{last:08d}.parquet")

    def table(self) -> pa.Table:
        """Every finished row, each once, sorted by row number (parts, or the final table if
        the parts are gone)."""
        paths = sorted(self.parts.glob("rows-*.parquet")) if self.parts.is_dir() else []
        if not paths:
            final = self.out / TABLE_NAME
            return _read(final, self.schema) if final.is_file() else self.schema.empty_table()
        table = pa.concat_tables([_read(p, self.schema) for p in paths])
        table = table.sort_by("row")
        rows = table.column("row").to_numpy()
        if rows.size > 1 and (rows[1:] == rows[:-1]).any():  # a batch that ran twice
            keep = [0, *(i for i in range(1, rows.size) if rows[i] != rows[i - 1])]
            table = table.take(keep)
        return table

    def done_rows(self) -> set[int]:
        return set(self.table().column("row").to_pylist())

    def finish(self) -> Path:
        """``DIR/flights.parquet`` from the parts (atomically); the parts are then removed."""
        path = _write_atomic(self.table(), self.out / TABLE_NAME)
        for part in sorted(self.parts.glob("*.parquet")) if self.parts.is_dir() else []:
            part.unlink()
        if self.parts.is_dir() and not any(self.parts.iterdir()):
            self.parts.rmdir()
        return path
