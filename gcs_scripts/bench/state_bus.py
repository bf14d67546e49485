"""Benchmarks of the Zenoh state bus (the ``bus`` section of ``morphquad bench``).

A child process runs the SITL's loop (plant, autopilot, ``SampleBuilder``) with the bus
attached, paced at 1 kHz or unpaced; this process captures it with ``Capture``, as
``morphquad capture`` would. Figures:

- the bus's cost per tick inside the loop (``after_tick``: building the records and putting
  them), p50/p99/max, and the cost of one ``put``;
- end-to-end latency from the put in the loop to the capture's Zenoh callback, p50/p99/max
  (both sides read CLOCK_MONOTONIC, which is system-wide);
- samples lost over the run (gaps in the sequence numbers, and published minus captured);
- the same at ``--speed max``, where the bus coalesces ticks into fewer messages.

``python -m gcs_scripts.bench.state_bus --duration 600`` is the 10-minute sustained capture.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from autopilot import wire
from gcs_scripts.bench import Row
from gcs_scripts.link.ports import free_port


class SyntheticSamples:
    """A stand-in vehicle for tests and benchmarks (one flying on its EKF, as ``morphquad
    sitl`` by default): the five per-tick topics every tick, timing
    every 10 ticks, an event every 1000, each with its own sequence number from 0; the values
    are functions of ``t_us`` (``expected_pos``), so a reader can check what it decoded."""

    def __init__(self) -> None:
        self._rec = {t: np.zeros(1, wire.RECORDS[t]) for t in wire.TOPICS}
        self.seq = dict.fromkeys(wire.TOPICS, 0)
        self.ticks = 0

    @staticmethod
    def expected_pos(t_us: int | np.ndarray) -> np.ndarray:
        t = np.asarray(t_us, dtype=np.float64) * 1e-6
        return np.stack([np.sin(t), np.cos(t), 0.001 * t], axis=-1)

    def _one(self, topic: str, t_us: int) -> bytes:
        rec = self._rec[topic]
        rec["t_us"] = t_us
        rec["seq"] = self.seq[topic]
        self.seq[topic] = (self.seq[topic] + 1) % wire.SEQ_MODULUS
        if topic in ("state", "reference"):
            rec["pos"] = self.expected_pos(t_us)
        elif topic == "event":
            rec["kind"] = wire.EVENT_MODE
            rec["text"] = b"synthetic"
        return rec.tobytes()

    def initial(self, t_us: int) -> dict[str, bytes]:
        return {"state": self._one("state", t_us)}

    def records(self, t_us: int) -> dict[str, bytes]:
        out = {t: self._one(t, t_us) for t in ("state", "reference", "control", "estimate", "ekf")}
        self.ticks += 1
        if self.ticks % 10 == 0:
            out["timing"] = self._one("timing", t_us)
        if self.ticks % 1000 == 0:
            out["event"] = self._one("event", t_us)
        return out


def paced(period_s: float, duration_s: float, catch_up_s: float = 0.02) -> Iterator[int]:
    """Tick indices at absolute deadlines: sleep to 200 us before each, then spin. After a
    stall the missed ticks come back to back, up to ``catch_up_s``; beyond that the schedule
    restarts from now (the overrun is not made up)."""
    start = time.perf_counter()
    k, n = 0, round(duration_s / period_s)
    anchor, anchor_k = start, 0
    while k < n:
        deadline = anchor + (k - anchor_k) * period_s
        now = time.perf_counter()
        if now - deadline > catch_up_s:
            anchor, anchor_k = now, k
        elif deadline - now > 0.0002:
            time.sleep(deadline - now - 0.0002)
        while time.perf_counter() < deadline:
            pass
        yield k
        k += 1


# --- the child: a SITL loop with the bus ----------------------------------------------------------


WARM_UP_TICKS = 50


def bench_vehicle():  # noqa: ANN201 (sitl types imported lazily: `bench` must start fast)
    """The vehicle the bus benchmark flies: the circle scenario's vehicle (``sitl.build``),
    after ``WARM_UP_TICKS`` unrecorded ticks (JIT and caches warm). Returns (loop, builder).
    Deterministic: a test rebuilds it to compare a capture with the offline recorder."""
    from sitl.build import scenario_vehicle
    from sitl.loop import TICK_US
    from sitl.scenarios import CIRCLE

    vehicle = scenario_vehicle(CIRCLE)
    vehicle.loop.run_until(WARM_UP_TICKS * TICK_US)
    return vehicle.loop, vehicle.samples()


class _TimedSource:
    """Times the record building of a source (to tell it apart from the puts)."""

    def __init__(self, source: object, ticks: int) -> None:
        self.source = source
        self.cost = np.zeros(ticks + 1, np.int64)
        self.ticks = 0

    def initial(self, t_us: int) -> dict[str, bytes]:
        return self.source.initial(t_us)  # type: ignore[attr-defined]

    def records(self, t_us: int) -> dict[str, bytes]:
        t0 = time.perf_counter_ns()
        out = self.source.records(t_us)  # type: ignore[attr-defined]
        self.cost[min(self.ticks, self.cost.size - 1)] = time.perf_counter_ns() - t0
        self.ticks += 1
        return out


def _child(args: argparse.Namespace) -> int:
    """Run the loop with the bus for ``args.duration`` s of simulated time once a subscriber is
    there; print a JSON summary and write the per-tick figures to ``args.out`` (npz)."""
    from sitl.bus import BusOptions, StateBus, VehicleSamples
    from sitl.loop import TICK_US

    loop, builder = bench_vehicle()
    overruns = [0]
    lag_us = [0]
    ticks = round(args.duration / (TICK_US * 1e-6))
    bus = StateBus(BusOptions(listen=(f"tcp/127.0.0.1:{args.port}",)), sysid=1)
    source = _TimedSource(
        VehicleSamples(builder, timing=lambda: (lag_us[0], overruns[0], 0.0, 1.0, 0)), ticks
    )
    cost = np.zeros(ticks, np.int64)
    after = np.zeros(ticks, np.int64)
    flushed = np.zeros(ticks, bool)
    with bus:
        bus.wait_for_subscriber(30.0, settle_s=0.5)
        bus.attach(source, t_us=loop.t_us)  # the initial state, seq 0
        gc.collect()
        gc.freeze()
        period = TICK_US * 1e-6 / args.speed if args.speed > 0 else 0.0
        schedule = paced(period, ticks * period) if period else iter(range(ticks))
        t_wall0 = time.perf_counter()
        for k in schedule:
            loop.tick()  # no attachments: the bus is timed on its own below
            puts = bus.stats.puts
            sent = time.monotonic_ns()  # latency counts from the start of publishing
            t0 = time.perf_counter_ns()
            bus.after_tick(loop.t_us)
            t1 = time.perf_counter_ns()
            after[k] = sent
            cost[k] = t1 - t0
            flushed[k] = bus.stats.puts != puts
        wall = time.perf_counter() - t_wall0
        after[-1] = time.monotonic_ns()
        bus.flush()
        flushed[-1] = True
        stats = bus.stats
    np.savez(args.out, cost=cost, after=after, flushed=flushed, build=source.cost[:ticks])
    print(
        json.dumps(
            {
                "ticks": ticks,
                "wall_s": wall,
                "puts": stats.puts,
                "put_failures": stats.put_failures,
                "put_ns_mean": stats.flush_ns_total / max(stats.puts, 1),
                "state_records": stats.records["state"],
            }
        ),
        flush=True,
    )
    return 0


# --- the parent: capture the child ------------------------------------------------------------


def start_bench_vehicle(
    port: int, duration_s: float, speed: float, out: Path, **popen: object
) -> subprocess.Popen:
    """Start the child: ``bench_vehicle()`` with the bus on tcp/127.0.0.1:port, flying
    ``duration_s`` simulated seconds at ``speed`` (0: unpaced) once a subscriber is there; its
    JSON summary is the last line of its stdout, its per-tick figures go to ``out`` (npz)."""
    cmd = [sys.executable, "-m", "gcs_scripts.bench.state_bus", "--child", "--port", str(port)]
    cmd += ["--duration", str(duration_s), "--speed", str(speed), "--out", str(out)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, **popen)  # type: ignore[call-overload]


def _measure(duration_s: float, speed: float) -> dict:
    """One run: child loop at ``speed`` (0: unpaced) for ``duration_s`` simulated seconds,
    captured here. Returns the raw figures."""
    from gcs_scripts.link.zenoh_config import ClientOptions
    from gcs_scripts.runs.capture import Capture

    port = free_port(tcp=True)
    with tempfile.TemporaryDirectory(prefix="mq-bench-bus-") as tmp:
        npz = Path(tmp) / "child.npz"
        child = start_bench_vehicle(port, duration_s, speed, npz)
        try:
            cap = Capture(
                Path(tmp) / "run",
                zenoh_options=ClientOptions(connect=(f"tcp/127.0.0.1:{port}",)),
                schema_timeout_s=60.0,
                track_arrivals=("state",),
            )
            cpu0, wall0 = time.process_time(), time.monotonic()
            with cap:
                out, _ = child.communicate(timeout=duration_s * 5 + 120)
                time.sleep(0.3)  # the last messages in flight
            cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        if child.returncode != 0:
            raise RuntimeError(f"bench child failed ({child.returncode})")
        summary = json.loads(out.strip().splitlines()[-1])
        ticks = np.load(npz)
        seqs, times = cap.arrivals["state"]
        state_tally = cap.tallies["state"]
    # send time of state seq s (published after tick s-1): the first flush at or after it
    flushed_at = np.flatnonzero(ticks["flushed"])
    seq = np.frombuffer(seqs, np.int64)
    arrive = np.frombuffer(times, np.int64)
    keep = seq >= 1
    seq, arrive = seq[keep], arrive[keep]
    sent = ticks["after"][flushed_at[np.searchsorted(flushed_at, seq - 1)]]
    latency_us = (arrive - sent) / 1e3
    return {
        "summary": summary,
        "cost_us": ticks["cost"] / 1e3,
        "build_us": ticks["build"] / 1e3,
        "latency_us": latency_us,
        "gap_lost": sum(t.lost for t in cap.tallies.values()),
        "state_captured": state_tally.samples,
        "state_first_seq": state_tally.first_seq,
        "published": summary["ticks"] + 1,  # and the initial state
        "capture_cpu": cpu / wall if wall > 0 else math.nan,
    }


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if x.size else math.nan


def bus_benchmarks(
    quick: bool = False, figures: dict[str, float] | None = None, duration_s: float | None = None
) -> list[Row]:
    """The bus figures as (figure, value, note) rows: cost per tick in a paced 1 kHz loop,
    latency to the capture, samples lost, and the same unpaced. ``figures`` (for
    ``morphquad bench --json``) receives the numbers under ``bus_*`` keys."""
    figures = {} if figures is None else figures
    paced_s = duration_s or (3.0 if quick else 20.0)
    ff_s = 3.0 if quick else 20.0
    rows: list[Row] = []
    r = _measure(paced_s, 1.0)
    cost, lat, s = r["cost_us"], r["latency_us"], r["summary"]
    missing = r["published"] - r["state_captured"]
    rows.append(
        (
            "bus after_tick at 1 kHz (build + put)",
            f"{_pct(cost, 50):.1f} us",
            f"p99 {_pct(cost, 99):.1f} us, max {cost.max():.0f} us, {paced_s:g} s paced; "
            f"building the records p50 {_pct(r['build_us'], 50):.1f} us of it",
        )
    )
    rows.append(
        (
            "Zenoh put, mean",
            f"{s['put_ns_mean'] / 1e3:.1f} us",
            f"{s['puts']} puts, {s['put_failures']} failed",
        )
    )
    rows.append(
        (
            "latency loop -> capture, p50",
            f"{_pct(lat, 50):.0f} us",
            f"p99 {_pct(lat, 99):.0f} us, max {lat.max():.0f} us",
        )
    )
    rows.append(
        (
            "samples lost at 1 kHz",
            f"{r['gap_lost']}",
            f"state {r['state_captured']}/{r['published']} captured ({missing} not), "
            f"capture CPU {100 * r['capture_cpu']:.0f}% of a core",
        )
    )
    figures.update(
        bus_after_tick_us_p50=_pct(cost, 50),
        bus_after_tick_us_p99=_pct(cost, 99),
        bus_build_us_p50=_pct(r["build_us"], 50),
        bus_put_us_mean=s["put_ns_mean"] / 1e3,
        bus_latency_us_p50=_pct(lat, 50),
        bus_latency_us_p99=_pct(lat, 99),
        bus_lost_1khz=float(r["gap_lost"] + missing),
        bus_capture_cpu_fraction=r["capture_cpu"],
    )
    f = _measure(ff_s, 0.0)
    s = f["summary"]
    missing = f["published"] - f["state_captured"]
    rows.append(
        (
            "speed max: loop with bus",
            f"{s['ticks'] * 1e-3 / s['wall_s']:.0f}x real time",
            f"{s['ticks']} ticks in {s['puts']} puts, "
            f"after_tick p50 {_pct(f['cost_us'], 50):.1f} us",
        )
    )
    rows.append(
        (
            "samples lost at speed max",
            f"{f['gap_lost']}",
            f"state {f['state_captured']}/{f['published']} captured ({missing} not), "
            f"latency p50 {_pct(f['latency_us'], 50):.0f} us "
            f"p99 {_pct(f['latency_us'], 99):.0f} us",
        )
    )
    figures.update(
        bus_speed_max_realtime_factor=s["ticks"] * 1e-3 / s["wall_s"],
        bus_lost_speed_max=float(f["gap_lost"] + missing),
        bus_speed_max_latency_us_p50=_pct(f["latency_us"], 50),
    )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m gcs_scripts.bench.state_bus", description="Zenoh state bus benchmarks"
    )
    parser.add_argument("--duration", type=float, help="paced run length [s] (default 20)")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--speed", type=float, default=1.0, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return _child(args)
    rows = bus_benchmarks(quick=args.quick, duration_s=args.duration)
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    for figure, value, note in rows:
        print(f"{figure:<{widths[0]}}  {value:>{widths[1]}}  {note}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
