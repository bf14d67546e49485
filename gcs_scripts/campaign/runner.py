"""Flying a campaign on Dask distributed: batches of flights as tasks, rows stored as they come.

By default an embedded ``LocalCluster`` (one single-threaded worker process per core, on
loopback, no dashboard); with ``scheduler`` an existing cluster started by Dask's own
``dask scheduler`` / ``dask worker`` commands, whose workers have morphquad installed.

A worker that dies costs its batch only: Dask gives the batch to another worker (up to its
``distributed.scheduler.allowed-failures`` times). A batch that still kills its workers is
split and its flights sent one by one, and a flight that kills every worker it meets becomes
a row with that error, so that one bad flight never loses a campaign.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TextIO

from gcs_scripts.campaign.flight import error_row, flight_inputs, fly_batch
from gcs_scripts.campaign.spec import CampaignSpec
from gcs_scripts.campaign.store import FlightStore

#: Aim for this many tasks per worker: enough to balance, few enough that scheduling is cheap.
TASKS_PER_WORKER = 8
MAX_BATCH = 100


def batch_sizes(flights: int, workers: int) -> list[int]:
    """Flights per task, in the order sent: each about 1/(workers x TASKS_PER_WORKER) of the
    flights still to send (at most MAX_BATCH), so the tasks shrink towards the end and the
    workers finish together (with equal batches the worker that takes the last one flies it
    alone: half a batch of idle core on average, ~8 s of 1000 flights on 2 cores)."""
    sizes, left = [], flights
    while left > 0:
        size = max(1, min(MAX_BATCH, left, math.ceil(left / (max(1, workers) * TASKS_PER_WORKER))))
        sizes.append(size)
        left -= size
    return sizes


def batches(rows: list[int], size: int | None, workers: int) -> list[list[int]]:
    """``rows`` cut into consecutive tasks: of ``size`` flights each, or of ``batch_sizes``."""
    if size is not None:
        return [rows[i:i + size] for i in range(0, len(rows), size)]
    starts = [0, *itertools.accumulate(batch_sizes(len(rows), workers))]
    return [rows[a:b] for a, b in itertools.pairwise(starts)]


class Progress:
    """Flights done, failures and the rate, on one line of ``stream`` (off when it is not a
    terminal or ``enabled`` is False)."""

    def __init__(self, total: int, done: int, enabled: bool, stream: TextIO = sys.stderr):
        self.total, self.done, self.failed, self.new = total, done, 0, 0
        self.stream = stream
        self.enabled = enabled and stream.isatty()
        self.t0 = time.perf_counter()

    def update(self, rows: list[dict[str, Any]]) -> None:
        self.done += len(rows)
        self.new += len(rows)
        self.failed += sum(not r["success"] for r in rows)
        if self.enabled:
            self.stream.write("\r" + self.line() + "\033[K")
            self.stream.flush()

    @property
    def rate(self) -> float:
        elapsed = time.perf_counter() - self.t0
        return self.new / elapsed if elapsed > 0 else 0.0

    def line(self) -> str:
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        rate = self.rate
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        return (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} flights, "
                f"{self.failed} failed, {rate:.1f} flights/s"
                + (f", {eta:.0f} s to go" if math.isfinite(eta) else ""))

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


#: Dask's settings for the embedded cluster (its workers' config is ours), each a background
#: chore that takes the flying threads' cores and GIL for what nobody looks at here: the
#: statistical profiler (samples the flying thread 100 times a second, ~3 % of a core per
#: worker, for a dashboard there is none of), the event loops' 20 ms tick (it only warns of a
#: blocked loop), the system monitor's 0.5 s samples (dashboard plots) and the nannies' memory
#: checks every 0.1 s (now each second: a runaway worker is still stopped). Measured: an idle
#: cluster of 2 workers took 1.36 s of CPU in 20 s with Dask's defaults, 0.29 s with these.
#: And one malloc arena in the workers (glibc): a task flies in a thread of the worker's pool,
#: whose own arena gives a flight's freed records back to the kernel whatever
#: ``reuse_freed_memory`` says (~7000 page faults, 15 ms of system time and ~20 ms more of
#: user time a 60 s flight, measured); in the main arena they are kept for the next flight.
EMBEDDED_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_ARENA_MAX": "1",
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "10s",
    "distributed.worker.memory.monitor-interval": "1s",
}


@contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler`` (tcp://HOST:PORT), or of an embedded
    LocalCluster of ``workers`` processes (default: one per core) on 127.0.0.1, no dashboard."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = Client(scheduler, timeout=10)
        try:
            yield client
        finally:
            client.close()
        return
    # No dashboard; the scheduler's HTTP endpoints (health, metrics) on a free loopback port.
    with dask.config.set(EMBEDDED_CONFIG):
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, host="127.0.0.1", dashboard_address=None,
                               worker_dashboard_address=None, silence_logs=logging.ERROR,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def worker_count(client: Any) -> int:
    return max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))


def _died(spec: CampaignSpec, row: int, exc: BaseException) -> dict[str, Any]:
    """The row of a flight that killed every worker that flew it."""
    return error_row(spec, flight_inputs(spec, row),
                         f"worker died flying it ({type(exc).__name__}: {exc})")


@dataclass
class Outcome:
    flown: int  #: flights flown by this call
    total: int  #: flights of the campaign
    failed: int  #: flights of this call that did not succeed
    wall_s: float
    workers: int
    batch: int  #: flights of the largest task (the first)


def fly_rows(spec: CampaignSpec, store: FlightStore, rows: list[int], client: Any,
             batch: int | None = None,
             on_rows: Callable[[list[dict[str, Any]]], None] | None = None) -> Outcome:
    """Fly ``rows`` on ``client``'s cluster in batches, each stored as it comes back."""
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    t0 = time.perf_counter()
    workers = worker_count(client)
    tasks = batches(rows, batch, workers)
    source = spec.source  # a few kB: sent with each task, so no worker holds what others need
    rows_of: dict[str, list[int]] = {}

    def submit(task_rows: list[int]) -> Any:
        future = client.submit(fly_batch, source, task_rows, pure=False, retries=1)
        rows_of[future.key] = task_rows
        return future

    pending = as_completed([submit(b) for b in tasks])
    flown = failed = 0
    for future in pending:
        task_rows = rows_of.pop(future.key)
        try:
            result = future.result()
        except KilledWorker as exc:
            if len(task_rows) > 1:  # find the flight that kills: fly them one by one
                for row in task_rows:
                    pending.add(submit([row]))
                continue
            result = [_died(spec, task_rows[0], exc)]
        store.append(result)
        flown += len(result)
        failed += sum(not r["success"] for r in result)
        if on_rows is not None:
            on_rows(result)
    return Outcome(flown, spec.flights, failed, time.perf_counter() - t0, workers,
                   max(map(len, tasks), default=0))
