"""Honest captures (issue 13): a capture notices a vehicle that fell silent and ends (or
warns) as its options say, instead of printing "lost 0" for ever; a run directory whose
capture was killed outright is reported as incomplete, with what is known. Real parts: a
``morphquad sitl`` process with its Zenoh bus, ``morphquad capture`` processes, SIGKILL."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _bus_helpers import PacedPublisher, SyntheticSamples, client_of, vehicle_bus, wait_for
from _sitl_process import ROOT, sitl

from gcs_scripts.link.ports import free_port
from gcs_scripts.runs.capture import Capture
from gcs_scripts.runs.rundir import open_run


def _capture(out: Path, zport: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs_scripts.cli", "capture", "--out", str(out),
         "--zenoh-connect", f"tcp/127.0.0.1:{zport}", "--schema-timeout", "60", *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.kill()
        p.wait(timeout=10)


@pytest.mark.slow
def test_a_silent_vehicle_ends_the_capture_and_a_killed_capture_is_reported_incomplete(
        tmp_path: Path) -> None:
    zport = free_port(tcp=True)
    silent_out, killed_out = tmp_path / "silent", tmp_path / "killed"
    with sitl("--zenoh-listen", f"tcp/127.0.0.1:{zport}", speed="1", zenoh=True) as v:
        silent = _capture(silent_out, zport, "--silence", "1.5")
        killed = _capture(killed_out, zport)
        try:
            wait_for(lambda: all((d / "manifest.json").is_file()
                                 for d in (silent_out, killed_out)), 60, "both captures")
            time.sleep(1.5)
            killed.send_signal(signal.SIGKILL)  # dies without a word: status stays running
            killed.wait(timeout=10)
            v.process.send_signal(signal.SIGKILL)  # the vehicle dies under the other capture
            v.process.wait(timeout=10)
            t_killed = time.monotonic()
            out, _ = silent.communicate(timeout=30)
            ended_after = time.monotonic() - t_killed
        finally:
            _stop(silent)
            _stop(killed)
    # the silent vehicle: the capture ended by itself, said why, and kept the run
    assert silent.returncode == 1, out
    assert 1.0 < ended_after < 15.0, (ended_after, out)  # 1.5 s of silence, then it ends
    assert "WARNING vehicle 1 silent for 1.5 s" in out and "fell silent" in out.splitlines()[-1]
    manifest = json.loads((silent_out / "manifest.json").read_text())
    assert manifest["complete"] is True and manifest["capture"]["status"] == "vehicle silent"
    assert len(manifest["capture"]["silences"]) == 1
    assert manifest["samples"]["state"] > 1000
    # the killed capture: report says incomplete, in a warning line and in the report
    done = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "report", str(killed_out),
                           "--no-figures"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    warning = [ln for ln in done.stderr.splitlines() if "incomplete run" in ln]
    assert len(warning) == 1 and warning[0].startswith("morphquad report: warning:")
    assert "status 'running'" in warning[0] and "state " in warning[0]
    assert "INCOMPLETE incomplete run" in done.stdout
    metrics = json.loads((killed_out / "metrics.json").read_text())
    assert metrics["incomplete"].startswith("incomplete run (status 'running'")
    assert open_run(killed_out).incomplete  # and a finished run is not
    assert not open_run(silent_out).incomplete


@pytest.mark.slow
def test_warn_keeps_recording_through_a_silence_and_lists_it(tmp_path: Path) -> None:
    port = free_port(tcp=True)
    progress = io.StringIO()
    with vehicle_bus(port, source=SyntheticSamples()) as bus:
        cap = Capture(tmp_path / "run", zenoh_options=client_of(port), progress=progress,
                      silence_s=0.5, on_silence="warn")
        with cap:
            source = SyntheticSamples()
            for _ in range(2):  # samples, then 1.2 s of nothing: a silence, then samples
                burst = PacedPublisher(bus, source, 0.3, 1000.0)
                burst.start()
                burst.join()
                wait_for(lambda b=burst: cap.samples.get("state", 0) >= b.ticks, what="samples")
                time.sleep(1.2)
            assert not cap.silent
    manifest = cap.manifest
    assert manifest is not None and manifest["capture"]["status"] == "stopped"
    silences = manifest["capture"]["silences"]
    assert len(silences) == 2 and all(s["for_s"] >= 0.5 for s in silences)
    assert "WARNING vehicle 1 silent for 0.5 s (no sample, no MAVLink); still recording" \
        in progress.getvalue()
