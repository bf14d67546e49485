"""``morphquad export DIR --format parquet|csv [--out OUTDIR]``: a run directory's topics as
tables, one file per topic (``<topic>.parquet`` or ``<topic>.csv``), the columns of
``gcs_scripts.analysis.open_run`` (docs/analysis.md).

The files are first written into a temporary directory beside OUTDIR and moved in only when
all of them are complete: a bad run directory or a failed write leaves nothing behind.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

from gcs_scripts.analysis.dataframes import RunFrames, open_run
from gcs_scripts.runs.rundir import RunDirError

FORMATS = ("parquet", "csv")
DEFAULT_OUT = "tables"  #: inside the run directory


def write_tables(run: RunFrames, out: str | os.PathLike, fmt: str = "parquet") -> list[Path]:
    """Write every topic of ``run`` into ``out`` as ``<topic>.<fmt>``; returns the files.
    CSV floats are written in full: ``pandas.read_csv`` reads them back to the same bits."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    frames = run.frames()  # decode everything before writing anything
    out = Path(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".export-", dir=out))
    try:
        for topic, frame in frames.items():
            path = staging / f"{topic}.{fmt}"
            if fmt == "parquet":
                frame.to_parquet(path)
            else:
                frame.to_csv(path)
        written = []
        for topic in frames:
            target = out / f"{topic}.{fmt}"
            os.replace(staging / target.name, target)
            written.append(target)
        return written
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="run directory (offline run or capture)")
    parser.add_argument("--format", choices=FORMATS, default="parquet",
                        help="file format (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=None, metavar="OUTDIR",
                        help=f"where the files go (default: DIR/{DEFAULT_OUT})")


def run(args: argparse.Namespace) -> int:
    try:
        frames = open_run(args.dir)
        out = args.out or frames.path / DEFAULT_OUT
        written = write_tables(frames, out, args.format)
    except RunDirError as exc:
        print(f"morphquad export: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"morphquad export: cannot write {exc.filename or ''}: {exc.strerror or exc}",
              file=sys.stderr)
        return 1
    rows = sum(len(frames[p.stem]) for p in written)
    print(f"wrote {len(written)} tables ({rows} rows) in {out}")
    return 0
