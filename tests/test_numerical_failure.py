"""Numbers stay numbers: a non-finite or diverging state is a reported numerical failure, the
vehicle a finite wreck afterwards, and no NaN or inf leaves on MAVLink or Zenoh.

The blow-up is forced through a public seam (the plant's state array, as a bug in a world
model would leave it) on a real vehicle: the loop, the commander, the MAVLink component on a
real UDP socket read by pymavlink, and the Zenoh state bus read by a real session.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
import zenoh
from pymavlink import mavutil

from autopilot import wire
from autopilot.controllers import Controller
from autopilot.mavlink.link import API_PROFILE
from gcs_scripts.link.ports import free_port
from gcs_scripts.link.zenoh_config import open_session
from sitl.build import mavlink_vehicle
from sitl.config import Initial, SimConfig
from sitl.plant import RATE_LIMIT, SPEED_LIMIT, STATUS_CRASHED, Plant
from sitl.udp import MavlinkEndpoint, UdpPort
from tests._bus_helpers import client_of, vehicle_bus, wait_for

M = mavutil.mavlink
NAN, INF = math.nan, math.inf


def _floats(msg) -> list[tuple[str, float]]:  # noqa: ANN001 (a pymavlink message)
    out = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        for v in value if isinstance(value, list | tuple) else (value,):
            if isinstance(v, float):
                out.append((name, v))
    return out


def _finite_record(topic: str, payload: bytes) -> bool:
    records = np.frombuffer(payload, dtype=wire.RECORDS[topic])
    for name in records.dtype.names:
        column = records[name]
        if column.dtype.kind == "f" and not np.all(np.isfinite(column)):
            return False
    return True


class _Flight:
    """One vehicle on the loop with a UDP link to a pymavlink client and a Zenoh bus."""

    def __init__(self) -> None:
        self.sim = mavlink_vehicle(SimConfig())
        port = free_port()
        self.client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245)
        self.endpoint = MavlinkEndpoint(self.sim.mavlink)
        self.endpoint.add("api", API_PROFILE, UdpPort(("127.0.0.1", 0), ("127.0.0.1", port)))
        self.sim.loop.attachments.append(self.endpoint)
        self.messages: list = []

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * 1000)):
            self.sim.loop.tick()
            if self.sim.loop.t_us % 10_000 == 0:
                self.drain()

    def drain(self) -> None:
        while (msg := self.client.recv_match(blocking=False)) is not None:
            self.messages.append(msg)

    def command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.client.mav.command_long_send(1, 1, command, 0, *p)

    def close(self) -> None:
        self.endpoint.close()
        self.client.close()


@pytest.mark.slow  # a flight, a Zenoh session
def test_a_blow_up_in_flight_is_a_numerical_failure_and_nothing_non_finite_leaves() -> None:
    zport = free_port(tcp=True)
    flight = _Flight()
    received: list[tuple[str, bytes]] = []
    try:
        with vehicle_bus(zport) as bus, open_session(client_of(zport)) as tool:
            sub = tool.declare_subscriber("morphquad/1/*", zenoh.handlers.FifoChannel(1 << 20))
            flight.sim.publish_on(bus)
            wait_for(lambda: bus.subscribed, what="the subscription to reach the vehicle")
            flight.run(0.5)  # the client is heard, telemetry flows
            flight.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 3.0)
            flight.run(0.2)
            flight.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            flight.run(6.0)
            plant = flight.sim.plant
            assert plant.state[2] > 2.0, "the vehicle did not take off"
            flight.messages.clear()
            plant.state[10] = INF  # pitch rate: what a broken world model would leave
            flight.run(3.0)
            bus.flush()
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                sample = sub.handler.try_recv()
                if sample is None:
                    if received and time.monotonic() > deadline - 8:
                        break
                    time.sleep(0.05)
                    continue
                topic = str(sample.key_expr).rsplit("/", 1)[-1]
                if topic in wire.RECORDS:
                    received.append((topic, sample.payload.to_bytes()))
            sub.undeclare()
        flight.drain()
    finally:
        flight.close()

    # the failure: reported with its cause, the vehicle disarmed, a finite wreck at rest
    assert plant.status == STATUS_CRASHED
    assert plant.failure.startswith("Numerical failure t=")
    assert "q = inf rad/s" in plant.failure
    assert not flight.sim.commander.armed and flight.sim.commander.crashed
    assert np.all(np.isfinite(plant.state))
    np.testing.assert_array_equal(plant.state[3:6], 0.0)
    np.testing.assert_array_equal(plant.state[9:12], 0.0)
    texts = [m.text for m in flight.messages if m.get_type() == "STATUSTEXT"]
    assert any("Numerical failure" in t and "q = inf" in t for t in texts), texts
    assert not any("Flip detected" in t for t in texts), texts

    # nothing non-finite on MAVLink, across the blow-up and after it
    assert len(flight.messages) > 500
    for msg in flight.messages:
        bad = [(n, v) for n, v in _floats(msg) if not math.isfinite(v)
               and not (msg.get_type() in _NAN_MEANS_UNKNOWN
                        and n in _NAN_MEANS_UNKNOWN[msg.get_type()])]
        assert not bad, (msg.get_type(), bad)
    # the wreck on the wire: at rest (no frozen impact speed), on the ground, crashed
    last_pos = [m for m in flight.messages if m.get_type() == "LOCAL_POSITION_NED"][-1]
    assert (last_pos.vx, last_pos.vy, last_pos.vz) == (0.0, 0.0, 0.0)
    last_ext = [m for m in flight.messages if m.get_type() == "EXTENDED_SYS_STATE"][-1]
    assert last_ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    last_hb = [m for m in flight.messages if m.get_type() == "HEARTBEAT"][-1]
    assert last_hb.system_status == M.MAV_STATE_EMERGENCY

    # nothing non-finite on Zenoh, and the event with its cause
    topics = {t for t, _ in received}
    assert {"state", "control", "estimate", "reference", "event"} <= topics, topics
    for topic, payload in received:
        assert _finite_record(topic, payload), topic
    events = np.concatenate([np.frombuffer(p, wire.RECORDS["event"]) for t, p in received
                             if t == "event"])
    assert wire.EVENT_NUMERICAL == 11  # as the README documents it
    numerical = events[events["kind"] == wire.EVENT_NUMERICAL]
    assert len(numerical) == 1 and numerical["value"][0] == wire.NUMERICAL_PLANT
    assert b"q = inf rad/s" in numerical["text"][0]


#: Fields where MAVLink itself defines NaN as "not known" (none of the messages the vehicle
#: sends uses that today; listed so that a future one is a decision, not an accident).
_NAN_MEANS_UNKNOWN: dict[str, set[str]] = {}


@pytest.mark.parametrize(
    ("index", "value", "words"),
    [
        (3, NAN, r"vx = nan m/s"),
        (11, -INF, r"r = -inf rad/s"),
        (5, -2.0 * SPEED_LIMIT, rf"\|v\| = 2\d\d > {SPEED_LIMIT:g} m/s"),  # minus 1 ms of drag
        (9, 1.5 * RATE_LIMIT, rf"\|omega\| = 2\d\d > {RATE_LIMIT:g} rad/s"),
    ],
)
def test_the_plant_names_the_quantity_its_value_and_the_time(index: int, value: float,
                                                             words: str) -> None:
    plant = Plant(SimConfig(initial=Initial(position=(1.0, 2.0, 5.0), yaw=0.3)))
    before = plant.state.copy()
    plant.state[index] = value
    assert plant.step(250_000, 1000, np.zeros(8)) == STATUS_CRASHED
    assert re.fullmatch(f"Numerical failure t=0.251 s: {words}", plant.failure), plant.failure
    assert plant.crash_reason == plant.failure
    s = plant.state
    assert np.all(np.isfinite(s))
    np.testing.assert_array_equal(s[3:6], 0.0)  # at rest
    np.testing.assert_array_equal(s[9:16], 0.0)  # no rates, rotors stopped
    assert tuple(s[0:3]) == (1.0, 2.0, 0.0)  # where it was, on the ground
    assert s[8] == pytest.approx(0.3)
    np.testing.assert_array_equal(s[16:20], before[16:20])
    assert plant.step(251_000, 1000, np.zeros(8)) == STATUS_CRASHED  # and it stays put


def test_a_ground_crash_leaves_no_impact_speed_in_the_state() -> None:
    plant = Plant(SimConfig(initial=Initial(position=(0.0, 0.0, 0.02), velocity=(0, 0, -7.0))))
    status = plant.step(0, 1000, np.zeros(8))
    for k in range(1, 100):
        if status == STATUS_CRASHED:
            break
        status = plant.step(k * 1000, 1000, np.zeros(8))
    assert status == STATUS_CRASHED and "hit the ground at 7" in plant.crash_reason
    assert plant.failure == ""
    np.testing.assert_array_equal(plant.state[3:6], 0.0)
    assert plant.state[2] == 0.0


class _Diverging(Controller):
    """A research controller whose law divides by zero after 10 ms."""

    name = "diverging"

    def reset(self) -> None:
        self.diag[:] = 0.0

    def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:  # noqa: ANN001
        k = 0.0 if self.diag[0] < 0.01 else math.inf
        self.diag[0] += dt
        u[:] = (10.8 + k, k - k, 0.0, 0.0)
        self.diag[5:] = u[1]


def test_a_controller_that_outputs_nan_turns_the_motors_off_and_says_so(
        scratch_registry) -> None:  # noqa: ANN001
    """A controller's non-finite output never reaches the motors or the records."""
    scratch_registry.register(_Diverging)
    sim = mavlink_vehicle(SimConfig(), controller="diverging")
    ap = sim.autopilot
    ap.arm(0)
    ap.drain_events()
    samples = sim.samples()
    for _ in range(50):
        sim.loop.tick()
        assert np.all(np.isfinite(ap.last.u)) and np.all(np.isfinite(ap.last.omega_cmd))
        for topic in ("state", "control", "estimate", "reference"):
            assert _finite_record(topic, getattr(samples, topic)(*(
                (sim.loop.t_us,) if topic == "state" else ()))), topic
    assert not ap.armed
    events = [e for e in ap.drain_events() if e.kind == wire.EVENT_NUMERICAL]
    assert len(events) == 1 and events[0].value == wire.NUMERICAL_CONTROLLER
    assert events[0].text.startswith("Numerical failure t=0.01")
    assert "diverging U1 not finite" in events[0].text
