"""The wind tuned live over the MAVLink parameter protocol (SIM_WIND_*, ArduPilot SITL's
names): a change acts from the tick it arrives at, a refused value keeps the old wind."""

from __future__ import annotations

import math

import pytest
from _mav_harness import Harness
from pymavlink.dialects.v20 import development as mavlink

from sitl.config import SimConfig, Wind
from sitl.plant import EXT_WIND


def _set(h: Harness, name: str, value: float) -> list:
    h.new()
    h.send(mavlink.MAVLink_param_set_message(h.sysid, 1, name.encode(), value,
                                             mavlink.MAV_PARAM_TYPE_REAL32))
    return h.new("PARAM_ERROR", "PARAM_VALUE", "STATUSTEXT")


def _wind(h: Harness) -> list[float]:
    return h.plant.ext[EXT_WIND:EXT_WIND + 3].tolist()


def test_sim_wind_set_over_mavlink_changes_the_wind_at_that_time() -> None:
    """The --params file's [wind] (3 m/s from the south) is the parameters' value; SIM_WIND_SPD
    and SIM_WIND_DIR set at t change the wind the plant feels over the tick from t on."""
    h = Harness(config=SimConfig(wind=Wind(speed=3.0, direction=180.0)))
    h.send(mavlink.MAVLink_param_request_read_message(h.sysid, 1, b"SIM_WIND_SPD", -1))
    (m,) = h.new("PARAM_VALUE")
    assert m.param_id == "SIM_WIND_SPD" and m.param_value == pytest.approx(3.0)
    h.run(0.5)
    assert _wind(h) == pytest.approx([0.0, 3.0, 0.0], abs=1e-12)
    t_set = h.loop.t_us
    (m,) = [m for m in _set(h, "SIM_WIND_SPD", 8.0) if m.get_type() == "PARAM_VALUE"]
    assert m.param_value == pytest.approx(8.0)
    assert _wind(h) == pytest.approx([0.0, 3.0, 0.0], abs=1e-12)  # not before its tick
    h.loop.tick()
    assert h.loop.t_us == t_set + 1000
    assert _wind(h) == pytest.approx([0.0, 8.0, 0.0], abs=1e-12)
    _set(h, "SIM_WIND_DIR", 90.0)  # from the east
    h.loop.tick()
    assert _wind(h) == pytest.approx([-8.0, 0.0, 0.0], abs=1e-6)
    _set(h, "SIM_WIND_TURB", 1.0)
    h.run(0.2)
    assert _wind(h) != pytest.approx([-8.0, 0.0, 0.0], abs=1e-3)  # turbulent now
    _set(h, "SIM_WIND_TURB", 0.0)
    _set(h, "SIM_WIND_SPD", 0.0)
    h.loop.tick()
    assert _wind(h) == [0.0, 0.0, 0.0]  # still air again


@pytest.mark.parametrize("value", [80.0, -1.0, math.nan, math.inf])
def test_a_refused_sim_wind_value_keeps_the_old_wind(value: float) -> None:
    h = Harness(config=SimConfig(wind=Wind(speed=5.0, direction=0.0)))
    h.run(0.1)
    msgs = _set(h, "SIM_WIND_SPD", value)
    kinds = [m.get_type() for m in msgs if m.get_type() != "STATUSTEXT"]
    assert kinds == ["PARAM_ERROR", "PARAM_VALUE"]
    (answer,) = [m for m in msgs if m.get_type() == "PARAM_VALUE"]
    assert answer.param_id == "SIM_WIND_SPD" and answer.param_value == pytest.approx(5.0)
    assert any("SIM_WIND_SPD" in m.text for m in msgs if m.get_type() == "STATUSTEXT")
    h.run(0.1)
    assert h.plant.wind.wind.speed == 5.0
    assert _wind(h) == pytest.approx([0.0, -5.0, 0.0], abs=1e-12)


def test_the_sitl_vehicle_serves_the_wind_parameters() -> None:
    """``morphquad sitl``'s vehicle (sitl.build) serves every SIM_WIND_* among its
    parameters, at the --params file's values, bound to its plant's wind."""
    from sitl.build import mavlink_vehicle
    from sitl.wind import WIND_PARAMS

    sim = mavlink_vehicle(SimConfig(wind=Wind(speed=2.0, gust=1.0)))
    service = sim.mavlink.params
    assert all(name in service.index for name, _, _ in WIND_PARAMS)
    table, _ = service.entries[service.index["SIM_WIND_SPD"]]
    assert table["SIM_WIND_SPD"] == 2.0 and table["SIM_WIND_GUST"] == 1.0
    assert table.set("SIM_WIND_SPD", 6.0) is None
    assert sim.plant.wind.wind.speed == 6.0
    assert table.set("SIM_WIND_GUST_T", 0.0) is not None  # below its range: refused
    assert sim.plant.wind.wind.gust_duration == 2.0


def test_sitl_set_takes_a_wind_parameter_and_refuses_one_out_of_range() -> None:
    import argparse

    from sitl import process

    parser = argparse.ArgumentParser()
    process.add_arguments(parser)
    opts = process._Options(parser.parse_args(["--set", "SIM_WIND_SPD=4", "--set",
                                               "SIM_WIND_DIR=270"]))
    assert not opts.error and opts.settings == [("SIM_WIND_SPD", 4.0), ("SIM_WIND_DIR", 270.0)]
    bad = process._Options(parser.parse_args(["--set", "SIM_WIND_SPD=99"]))
    assert "SIM_WIND_SPD" in bad.error and "50" in bad.error


@pytest.mark.slow
def test_a_spawned_sitl_serves_the_wind_set_at_boot() -> None:
    """``morphquad sitl --set SIM_WIND_SPD=3``: a pymavlink client reads 3 back."""
    from _sitl_process import sitl
    from pymavlink import mavutil

    with sitl("--set", "SIM_WIND_SPD=3") as vehicle:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{vehicle.gcs}",
                                          source_system=255)
        try:
            assert conn.wait_heartbeat(timeout=60) is not None
            value = None
            for _ in range(20):  # bounded: 20 requests of 1 s
                conn.mav.param_request_read_send(vehicle.sysid, 1, b"SIM_WIND_SPD", -1)
                msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
                if msg is not None and msg.param_id == "SIM_WIND_SPD":
                    value = msg.param_value
                    break
            assert value == pytest.approx(3.0)
        finally:
            conn.close()
