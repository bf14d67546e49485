"""Vehicles on several machines share one Zenoh bus through a router, here on loopback: a
``morphquad router`` process, two ``morphquad sitl`` processes joined to it (one a peer with an
endpoint of its own, one a client of the router only), and ground tools that know only the
router's endpoint: a plain subscriber on ``morphquad/**`` sees both vehicles' keys, a schema
query is answered by both, and one ``morphquad capture`` per vehicle records its samples."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from _guides_spawn import ROOT, spawned
from _sitl_process import sitl

from autopilot import wire
from gcs_scripts.link.ports import free_port
from gcs_scripts.link.zenoh_config import ClientOptions, open_session

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

WALL = 60.0


def _wait(predicate, what: str, timeout: float = WALL) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_two_vehicles_one_router_one_bus(tmp_path: Path) -> None:
    router_port = free_port(tcp=True, count=1)
    own_port = free_port(tcp=True, count=1)
    router = f"tcp/127.0.0.1:{router_port}"
    with spawned("router", "--listen", router, ready="morphquad router: listening") as rt, \
            sitl("--zenoh-listen", f"tcp/127.0.0.1:{own_port}", "--zenoh-connect", router,
                 speed="5", instance=0, zenoh=True) as v1, \
            sitl("--zenoh-mode", "client", "--zenoh-connect", router,
                 speed="5", instance=1, zenoh=True) as v2:
        keys: set[str] = set()
        lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            with lock:
                keys.add(str(sample.key_expr))

        tool = ClientOptions(mode="client", connect=(router,))
        session = open_session(tool)
        try:
            with session.declare_subscriber("morphquad/**", on_sample):
                _wait(lambda: {"morphquad/1/state", "morphquad/2/state"} <= keys,
                      "both vehicles' state through the router")
                _wait(lambda: {f"morphquad/{s}/{t}" for s in (1, 2)
                               for t in ("reference", "control", "estimate", "timing")} <= keys,
                      "every periodic topic of both vehicles")
            replies = list(session.get("morphquad/*/schema", timeout=10.0))
            schemas = {str(r.ok.key_expr): json.loads(r.ok.payload.to_bytes())
                       for r in replies if r.ok is not None}
            assert set(schemas) == {"morphquad/1/schema", "morphquad/2/schema"}
            assert all(s["version"] == wire.RECORD_VERSION for s in schemas.values())
        finally:
            session.close()

        # one capture per vehicle, each knowing only the router
        captures = [subprocess.Popen(
            [sys.executable, "-m", "gcs_scripts.cli", "capture", "--out",
             str(tmp_path / f"v{sysid}"), "--sysid", str(sysid), "--zenoh-mode", "client",
             "--zenoh-connect", router, "--duration", "3", "--quiet"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for sysid in (1, 2)]
        outputs = []
        try:
            for cap in captures:
                out, _ = cap.communicate(timeout=WALL)
                outputs.append(out)
        finally:
            for cap in captures:
                if cap.poll() is None:
                    cap.kill()
                    cap.wait()
        for sysid, cap, out in zip((1, 2), captures, outputs, strict=True):
            assert cap.returncode == 0, out
            manifest = json.loads((tmp_path / f"v{sysid}" / "manifest.json").read_text())
            assert manifest["sysid"] == sysid
            state = np.fromfile(tmp_path / f"v{sysid}" / "streams" / "state.bin",
                                dtype=wire.RECORDS["state"])
            # seconds of 1 kHz samples in order, every one of their span there or counted
            # lost, and none lost
            seq = state["seq"].astype(np.int64)
            assert len(state) > 1000
            assert np.all(np.diff(state["t_us"].astype(np.int64)) > 0)
            gaps = int((np.diff(seq) - 1).sum())
            assert manifest["lost_samples"]["state"] == gaps
            assert len(state) + gaps == seq[-1] - seq[0] + 1
            assert manifest["lost_total"] == 0, manifest["lost_samples"]
        for s in (v1, v2, rt):
            assert s.process.poll() is None, s.output()
    assert "Zenoh state bus: client on " + router in v2.output()
    assert "morphquad router: stopped" in rt.output()
