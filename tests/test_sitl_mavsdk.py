"""``morphquad sitl`` flown by MAVSDK 4.x from PyPI (``Mavsdk`` + ``add_any_connection`` +
``first_autopilot``): telemetry health and position, action arm / takeoff / land, offboard
position NED, mission_raw upload and start (with the fold item), param get / set. At
--speed max; every wait is bounded."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from _sitl_process import sitl

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402

from autopilot.frames import TangentPlane  # noqa: E402
from autopilot.wire import CONFIG_BY_NAME, DEFAULT_HOME, MAV_CMD_FOLD  # noqa: E402

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

TIMEOUT = 90.0
HOME = TangentPlane(*DEFAULT_HOME)


async def _first(gen, pred=lambda _x: True):
    async for x in gen:
        if pred(x):
            return x
    raise AssertionError("stream ended")


async def _connect(m: Mavsdk, port: int):
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    drone = await m.first_autopilot(timeout_s=30.0)
    assert drone is not None, "no autopilot found"
    return drone


def _run(coro) -> None:
    asyncio.run(asyncio.wait_for(coro, TIMEOUT))


def test_mavsdk_health_params_takeoff_offboard_land() -> None:
    async def flight(port: int) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            drone = await _connect(m, port)
            assert await drone.get_system_id() == 1
            tel, act = TelemetryAsync(drone), ActionAsync(drone)
            par, off = ParamAsync(drone), OffboardAsync(drone)
            # as MAVSDK's examples: wait until armable (the EKF converged: pre-arm checks pass)
            health = await _first(tel.subscribe_health(), lambda h: h.is_global_position_ok
                                  and h.is_home_position_ok and h.is_armable)
            assert health.is_gyrometer_calibration_ok
            assert health.is_local_position_ok
            home = await _first(tel.subscribe_home())
            assert home.latitude_deg == pytest.approx(47.397742, abs=1e-6)
            # params: the PX4 names MAVSDK reads, and ours
            assert await act.get_takeoff_altitude() == pytest.approx(2.5)
            await act.set_takeoff_altitude(3.0)
            assert await par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.0)
            assert await par.get_param_int("SYS_AUTOSTART") == 4001
            await par.set_param_float("CTL_KAP_X", 0.3)
            assert await par.get_param_float("CTL_KAP_X") == pytest.approx(0.3)
            with pytest.raises(mavsdk.asyncio.plugins.param.ParamError):
                await par.set_param_float("CTL_KAP_X", -1.0)
            assert await act.get_return_to_launch_altitude() == pytest.approx(5.0)
            # arm, take off
            await act.arm()
            await _first(tel.subscribe_armed(), bool)
            await act.takeoff()
            pos = await _first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.9)
            assert pos.latitude_deg == pytest.approx(47.397742, abs=1e-5)
            await _first(tel.subscribe_in_air(), bool)
            await _first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD)
            # offboard position NED, a square
            await off.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
            await off.start()
            assert await off.is_active()
            for n, e in ((2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)):
                await off.set_position_ned(PositionNedYaw(n, e, -3.0, 0.0))
                await _first(tel.subscribe_position_velocity_ned(), lambda pv, n=n, e=e: math.hypot(
                    pv.position.north_m - n, pv.position.east_m - e) < 0.15 and math.hypot(
                    pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.1)
            assert await tel.flight_mode() == FlightMode.OFFBOARD
            att = await _first(tel.subscribe_attitude_euler())
            assert abs(att.roll_deg) < 10 and abs(att.pitch_deg) < 10  # hovering (disturbed)
            assert abs(att.yaw_deg) < 3  # the setpoints' yaw: north
            await off.stop()
            await _first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD)
            # arms: MAVSDK's set_actuator is DO_SET_ACTUATOR (arm 2 to pi/2, then back)
            await act.set_actuator(2, 0.0)
            outputs = await _first(tel.subscribe_actuator_output_status(),
                                   lambda a: abs(a.actuator[5] - math.pi / 2) < 0.05)
            assert len(outputs.actuator) >= 8
            for _ in range(50):  # refused (temporarily) until the first move has settled
                try:
                    await act.set_actuator(2, -0.5)
                    break
                except mavsdk.plugins.action.ActionError:
                    await asyncio.sleep(0.05)
            await _first(tel.subscribe_actuator_output_status(),
                         lambda a: abs(a.actuator[5] - math.pi / 4) < 0.05)
            # land, disarmed by the vehicle itself
            await act.land()
            await _first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND)
            await _first(tel.subscribe_armed(), lambda a: not a)

    with sitl() as s:
        _run(flight(s.api))


def _item(seq: int, command: int, frame: int, p=(0.0, 0.0, 0.0, math.nan), enu=None) -> MissionItem:
    x = y = 0
    z = 0.0
    if enu is not None:
        lat, lon, _ = HOME.to_global(enu[0], enu[1], 0.0)
        x, y, z = round(lat * 1e7), round(lon * 1e7), enu[2]
    return MissionItem(seq, frame, command, 1 if seq == 0 else 0, 1, *p, x, y, z, 0)


def test_mavsdk_mission_raw_upload_and_start_with_a_fold() -> None:
    rel, mis = 6, 2  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_MISSION
    items = [
        _item(0, 22, rel, enu=(0.0, 0.0, 2.0)),  # takeoff
        _item(1, 16, rel, enu=(0.0, 2.0, 2.0)),  # waypoint 2 m north
        _item(2, MAV_CMD_FOLD, mis, p=(5.0, 0.0, 0.0, 0.0)),  # fold to T
        _item(3, 16, rel, enu=(2.0, 2.0, 2.0)),
        _item(4, MAV_CMD_FOLD, mis, p=(1.0, 0.0, 0.0, 0.0)),  # back to X
        _item(5, 21, rel, enu=(2.0, 0.0, 0.0)),  # land
    ]

    async def mission(port: int) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            drone = await _connect(m, port)
            tel, act, mr = TelemetryAsync(drone), ActionAsync(drone), MissionRawAsync(drone)
            await _first(tel.subscribe_health(), lambda h: h.is_global_position_ok
                         and h.is_home_position_ok and h.is_armable)
            await mr.upload_mission(items)
            back = await mr.download_mission()
            assert [(i.seq, i.command, i.frame, i.param1, i.x, i.y) for i in back] == [
                (i.seq, i.command, i.frame, i.param1, i.x, i.y) for i in items]
            arms: list[list[float]] = []  # the arm angles, actuator[4..7], as they are flown

            async def watch_arms() -> None:
                async for status in tel.subscribe_actuator_output_status():
                    if len(status.actuator) >= 8:
                        arms.append(list(status.actuator[4:8]))

            watcher = asyncio.create_task(watch_arms())
            await act.arm()
            await mr.start_mission()
            progress = await _first(mr.subscribe_mission_progress(),
                                    lambda p: p.current == len(items) - 1)
            assert progress.total == len(items)
            await _first(tel.subscribe_armed(), lambda a: not a)
            watcher.cancel()
            pv = await _first(tel.subscribe_position_velocity_ned())
            # landed 2 m east, within the estimate's walk with the GPS error (RMS about 1 m at
            # rest, README "On-board state estimation"; 0.9 m seen) and the wind's push
            assert math.hypot(pv.position.north_m, pv.position.east_m - 2.0) < 1.5
            # the fold items were flown: the arms went to T, then back to X
            t_sigma, x_sigma = CONFIG_BY_NAME["T"].sigma, CONFIG_BY_NAME["X"].sigma
            at_t = [i for i, a in enumerate(arms) if np.allclose(a, t_sigma, atol=0.03)]
            assert at_t, f"never in T: {arms[::20]}"
            assert np.allclose(arms[-1], x_sigma, atol=0.03), arms[-1]
            assert not np.allclose(arms[0], t_sigma, atol=0.03)

    with sitl() as s:
        _run(mission(s.api))
    out = s.output()
    assert "Traceback" not in out
