"""A controller from outside the repository: the README's example, packaged as a wheel with an
entry point in the group ``morphquad.controllers``, installed by pip into a directory of its
own (no index, no build backend: it works offline on a fresh machine), and flown with nothing
in the repository edited: offline by ``morphquad sim``, in a SITL driven by pymavlink (its
parameters in the PARAM list, settable; a takeoff), and over MAVLink by ``morphquad fly
--spawn``, whose result agrees with the offline run as the paper's controllers' do.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import os
import re
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from _sitl_process import sitl

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

ROOT = Path(__file__).resolve().parents[1]
M = mavutil.mavlink
WALL_TIMEOUT = 60.0
#: The same tolerance as the paper's controllers' SITL flights against their offline runs.
SITL_TOLERANCE = {"mse_position": 0.25, "msi": 0.01}


def readme_example() -> str:
    """The controller of the README's "Try your own controller", as printed there."""
    readme = (ROOT / "README.md").read_text()
    match = re.search(r"<!-- controller example -->\n```python\n(.*?)```", readme, re.S)
    assert match, "the README lost its controller example"
    return match.group(1)


def build_wheel(out: Path) -> Path:
    """mine_controller-0.1: the example as a package, its entry point ``mine``."""
    name, version = "mine_controller", "0.1"
    info = f"{name}-{version}.dist-info"
    files = {
        f"{name}/__init__.py": readme_example(),
        f"{info}/METADATA": f"Metadata-Version: 2.1\nName: mine-controller\nVersion: {version}\n",
        f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: test_plugin\nRoot-Is-Purelib: true\n"
                         "Tag: py3-none-any\n",
        f"{info}/entry_points.txt": f"[morphquad.controllers]\nmine = {name}:Mine\n",
    }
    record = []
    for path, text in files.items():
        data = text.encode()
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(data)}")
    files[f"{info}/RECORD"] = "\n".join([*record, f"{info}/RECORD,,"]) + "\n"
    wheel = out / f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for path, text in files.items():
            z.writestr(path, text)
    return wheel


def _tree_state() -> str | None:
    """What git sees of the working tree (None outside a git checkout)."""
    try:
        done = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
    except OSError:
        return None
    return done.stdout if done.returncode == 0 else None


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory):
    """The plug-in installed for real, its directory on PYTHONPATH for every subprocess."""
    tmp = tmp_path_factory.mktemp("plugin")
    site = tmp / "site"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-index", "--no-deps",
         "--disable-pip-version-check", "--target", str(site), str(build_wheel(tmp))],
        capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (site / "mine_controller" / "__init__.py").exists()
    before = _tree_state()
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(site)
    try:
        yield tmp
    finally:
        if old is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = old
    assert _tree_state() == before  # nothing in the repository was touched


def morphquad(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_scripts.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s)


def _metrics(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text())


@pytest.fixture(scope="module")
def offline_square(installed: Path) -> Path:
    out = installed / "sim-square-mine"
    done = morphquad("sim", "square", "--controller", "mine", "--out", str(out),
                     "--no-figures")
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def test_sim_flies_the_plugin_offline(offline_square: Path) -> None:
    manifest = json.loads((offline_square / "manifest.json").read_text())
    assert manifest["controller"] == "mine"
    assert manifest["parameters"]["MINE_POS_KP"] == 2.0  # its parameters in the table
    assert not manifest["result"]["crashed"]
    metrics = _metrics(offline_square)
    assert metrics["mse_position"] < 0.2  # 0.080 measured: a PD under d1's 0.5 m/s^2
    assert metrics["msi"] == pytest.approx((1.1 * 9.81) ** 2, rel=0.02)


def test_fly_spawns_a_sitl_flying_the_plugin(installed: Path, offline_square: Path) -> None:
    out = installed / "fly-square-mine"
    done = morphquad("fly", "square", "--spawn", "--speed", "20", "--controller", "mine",
                     "--out", str(out), "--no-figures")
    assert done.returncode == 0, done.stderr[-3000:]
    # The vehicle starts with CTL_TYPE 0 (st) and fly sets the plug-in's number; that it flew
    # the plug-in shows in the result: the plug-in's offline error (0.080), two hundred times
    # st's (4.5e-4), within the tolerance of a mission flight.
    flown, offline = _metrics(out), _metrics(offline_square)
    for key, tolerance in SITL_TOLERANCE.items():
        assert flown[key] == pytest.approx(offline[key], rel=tolerance), key


def test_a_pymavlink_client_sees_and_sets_its_parameters_and_flies_it(installed: Path) -> None:
    with sitl("--controller", "mine") as vehicle:
        assert "controller mine" in vehicle.output()
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{vehicle.gcs}", source_system=255,
                                          source_component=190, dialect="common")
        try:
            assert conn.wait_heartbeat(timeout=WALL_TIMEOUT) is not None
            sysid = conn.target_system
            conn.mav.param_request_list_send(sysid, 0)
            values: dict[str, float] = {}
            count, end = None, time.monotonic() + WALL_TIMEOUT
            while time.monotonic() < end and (count is None or len(values) < count):
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
                if m is not None:
                    values[m.param_id] = m.param_value
                    count = m.param_count
            assert count == len(values)
            for name, default in (("MINE_POS_KP", 2.0), ("MINE_POS_KD", 2.5),
                                  ("MINE_ATT_KP", 60.0), ("MINE_ATT_KD", 15.0)):
                assert values[name] == pytest.approx(default), name
            conn.mav.param_set_send(sysid, 1, b"MINE_POS_KD", 3.0, M.MAV_PARAM_TYPE_REAL32)
            echo = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=WALL_TIMEOUT,
                                   condition="PARAM_VALUE.param_id=='MINE_POS_KD'")
            assert echo is not None and echo.param_value == pytest.approx(3.0)
            # a takeoff to MIS_TAKEOFF_ALT flown by the plug-in, once armable (its EKF
            # converged: the pre-arm checks pass), as QGC waits
            ready = M.MAV_SYS_STATUS_PREARM_CHECK
            assert conn.recv_match(type="SYS_STATUS", blocking=True, timeout=WALL_TIMEOUT,
                                   condition=f"SYS_STATUS.onboard_control_sensors_health & "
                                             f"{ready}") is not None
            for command, params in ((M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan,
                                                             math.nan, math.nan)),
                                    (M.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))):
                conn.mav.command_long_send(sysid, 1, command, 0, *params)
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WALL_TIMEOUT,
                                      condition=f"COMMAND_ACK.command=={command}")
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, command
            target_mm = values["MIS_TAKEOFF_ALT"] * 1000
            up = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True,
                                 timeout=WALL_TIMEOUT,
                                 condition=f"GLOBAL_POSITION_INT.relative_alt>{target_mm - 200}")
            assert up is not None, "the plug-in did not climb to the takeoff altitude"
        finally:
            conn.close()
