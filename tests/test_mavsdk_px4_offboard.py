"""PX4's offboard in full, flown by MAVSDK 4.x from PyPI against ``morphquad sitl`` on loopback:
attitude and attitude-rate setpoints (the calls of MAVSDK-Python's offboard attitude example
and its rate variant: ``set_attitude`` / ``set_attitude_rate``, ``start``, timed phases,
``stop``, ``land``), a velocity stop, and parameter sets that are refused as refusals.

The thrusts are this airframe's (it hovers at 36 % of its largest thrust, PX4's x500 nearer
60 %); the client code is otherwise the examples'. The examples time their phases with
asyncio.sleep on the wall clock; here each phase lasts the same time on the vehicle's clock
(its telemetry's timestamps), so that the flight runs at --speed 4 and means what it means at
real time."""

from __future__ import annotations

import asyncio

import pytest
from _sitl_process import sitl

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import Attitude, AttitudeRate, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.param import ParamError, ParamResult  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402
from test_sitl_mavsdk import _connect, _first  # noqa: E402

TIMEOUT = 150.0
pytestmark = pytest.mark.slow  # a vehicle process each


def _mavsdk() -> Mavsdk:
    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


class _Recorder:
    """Attitude and position samples, stamped with the vehicle's clock, in background tasks."""

    def __init__(self, tel: TelemetryAsync) -> None:
        #: the vehicle's time of the sample [s], roll, pitch, yaw [deg]
        self.attitude: list[tuple[float, float, float, float]] = []
        #: the vehicle's time of the latest attitude [s], down m, down speed m/s
        self.position: list[tuple[float, float, float]] = []
        self._tasks = [asyncio.ensure_future(self._att(tel)),
                       asyncio.ensure_future(self._pos(tel))]

    async def _att(self, tel: TelemetryAsync) -> None:
        async for a in tel.subscribe_attitude_euler():
            self.attitude.append((a.timestamp_us * 1e-6, a.roll_deg, a.pitch_deg, a.yaw_deg))

    async def _pos(self, tel: TelemetryAsync) -> None:
        async for pv in tel.subscribe_position_velocity_ned():
            self.position.append((self.now(), pv.position.down_m, pv.velocity.down_m_s))

    def now(self) -> float:
        """The vehicle's time [s] of the newest sample (0 before the first)."""
        return self.attitude[-1][0] if self.attitude else 0.0

    async def sleep(self, seconds: float) -> None:
        """Until ``seconds`` have gone by on the vehicle's clock (the examples' asyncio.sleep
        at real time)."""
        until = self.now() + seconds
        while self.now() < until:
            await asyncio.sleep(0.01)

    def attitude_between(self, t0: float, t1: float) -> list[tuple]:
        return [a for a in self.attitude if t0 <= a[0] <= t1]

    def rate(self, k: int, t0: float, t1: float) -> float:
        """Least-squares slope of angle ``k`` over the vehicle's clock between t0 and t1
        [deg/s]."""
        pts = [(a[0], a[k]) for a in self.attitude_between(t0, t1)]
        assert len(pts) > 5
        mt = sum(p[0] for p in pts) / len(pts)
        ma = sum(p[1] for p in pts) / len(pts)
        return (sum((p[0] - mt) * (p[1] - ma) for p in pts)
                / sum((p[0] - mt) ** 2 for p in pts))

    def stop(self) -> None:
        for task in self._tasks:
            task.cancel()


def test_mavsdk_refused_parameter_sets_are_refusals_not_timeouts() -> None:
    async def session(port: int) -> None:
        async with _mavsdk() as m:
            par = ParamAsync(await _connect(m, port))
            before = await par.get_param_float("CTL_KAP_X")
            for name, value, result in (("CTL_KAP_X", -1.0, ParamResult.VALUE_OUT_OF_RANGE),
                                        ("MPC_XY_VEL_MAX", 1e6, ParamResult.VALUE_OUT_OF_RANGE),
                                        ("BAT1_CAPACITY", 1.0, ParamResult.READ_ONLY),
                                        ("NO_SUCH_PARAM", 1.0, ParamResult.DOES_NOT_EXIST)):
                with pytest.raises(ParamError) as err:
                    await par.set_param_float(name, value)
                assert err.value.result == result, (name, err.value.result)
            with pytest.raises(ParamError) as err:
                await par.set_param_int("SYS_AUTOSTART", 10016)
            assert err.value.result == ParamResult.READ_ONLY
            assert await par.get_param_float("CTL_KAP_X") == before  # the old value kept
            await par.set_param_float("CTL_KAP_X", 0.3)  # and a good one still accepted
            assert await par.get_param_float("CTL_KAP_X") == pytest.approx(0.3)

    with sitl() as s:
        asyncio.run(asyncio.wait_for(session(s.api), TIMEOUT))


def test_mavsdk_velocity_stop_then_attitude_and_attitude_rate_examples() -> None:
    measured: dict[str, float] = {}

    async def flight(port: int) -> None:
        async with _mavsdk() as m:
            drone = await _connect(m, port)
            tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
            await _first(tel.subscribe_health(), lambda h: h.is_global_position_ok
                         and h.is_home_position_ok and h.is_armable)
            rec = _Recorder(tel)
            await act.arm()
            await act.takeoff()
            await _first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD)

            # offboard velocity: climb at 1.5 m/s, then vz = 0 (PX4's velocity control stops)
            await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await off.start()
            await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.5, 0.0))
            await _first(tel.subscribe_position_velocity_ned(),
                         lambda pv: pv.velocity.down_m_s < -1.45)
            await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            t_sent = rec.now()
            await _first(tel.subscribe_position_velocity_ned(),
                         lambda pv: pv.velocity.down_m_s > -1.0)
            # braking starts where the vehicle took the stop in: the last sample still at the
            # climb speed (at --speed 4, the script's answer takes 4x its wall time to arrive)
            t_stop, down_at_stop, _ = [p for p in rec.position if p[2] < -1.45][-1]
            await rec.sleep(t_stop + 3.0 - rec.now())
            after = [p for p in rec.position if p[0] > t_stop]
            measured["stop_after_s"] = t_stop - t_sent
            measured["overshoot_m"] = down_at_stop - min(p[1] for p in after)
            settled = [p for p in after if p[0] > t_stop + 1.5]
            assert measured["overshoot_m"] <= 0.5, measured
            assert all(abs(p[2]) < 0.1 for p in settled), "not at rest 1.5 s after the stop"

            # MAVSDK-Python's offboard attitude example (this airframe's thrusts)
            phases = []
            for what, attitude in (("up", Attitude(0.0, 0.0, 0.0, 0.40)),
                                   ("roll +30", Attitude(30.0, 0.0, 0.0, 0.40)),
                                   ("roll -30", Attitude(-30.0, 0.0, 0.0, 0.40)),
                                   ("hover", Attitude(0.0, 0.0, 0.0, 0.37))):
                await off.set_attitude(attitude)
                t0 = rec.now()
                await rec.sleep(2)
                phases.append((what, t0, rec.now()))
            # its rate variant: roll over and back, then turn
            for what, rate in (("roll rate +30", AttitudeRate(30.0, 0.0, 0.0, 0.38)),
                               ("roll rate -30", AttitudeRate(-30.0, 0.0, 0.0, 0.38)),
                               ("roll rate +30 back", AttitudeRate(30.0, 0.0, 0.0, 0.38)),
                               ("yaw rate 45", AttitudeRate(0.0, 0.0, 45.0, 0.37))):
                await off.set_attitude_rate(rate)
                t0 = rec.now()
                await rec.sleep(2 if what.startswith(("roll rate -", "yaw")) else 1)
                phases.append((what, t0, rec.now()))
            assert await tel.flight_mode() == FlightMode.OFFBOARD
            assert await tel.armed()
            await off.stop()
            await act.land()
            await _first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND)
            rec.stop()

        def att(what: str, k: int, tail: float = 0.5) -> float:
            _, t0, t1 = next(p for p in phases if p[0] == what)
            samples = rec.attitude_between(t1 - tail, t1)
            assert samples, what
            return sum(a[k] for a in samples) / len(samples)

        _, up0, up1 = phases[0]
        down = [p[1] for p in rec.position if up0 <= p[0] <= up1]
        measured["climb_m"] = down[0] - down[-1]
        assert measured["climb_m"] > 0.5  # 40 % thrust climbs (hover: 36 %)
        assert att("roll +30", 1) == pytest.approx(30.0, abs=3.0)
        assert att("roll -30", 1) == pytest.approx(-30.0, abs=3.0)
        assert abs(att("hover", 1)) < 3.0 and abs(att("hover", 2)) < 3.0
        def rate(what: str, k: int) -> float:  # the middle of the phase, past the lags
            _, t0, t1 = next(p for p in phases if p[0] == what)
            return rec.rate(k, t0 + 0.3, t1 - 0.1)

        measured["roll_rates_deg_s"] = [rate(w, 1) for w in ("roll rate +30", "roll rate -30",
                                                             "roll rate +30 back")]
        measured["yaw_rate_deg_s"] = rate("yaw rate 45", 3)
        for got, want in zip(measured["roll_rates_deg_s"], (30.0, -30.0, 30.0), strict=True):
            assert got == pytest.approx(want, abs=4.0)
        assert measured["yaw_rate_deg_s"] == pytest.approx(45.0, abs=5.0)

    with sitl(speed="4") as s:
        asyncio.run(asyncio.wait_for(flight(s.api), TIMEOUT))
        out = s.output()
    assert "not supported" not in out and "does not fly" not in out
    print(f"measured over MAVSDK: {measured}")
