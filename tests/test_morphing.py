"""The morphing manager (autopilot.morphing): which requests it refuses, how a transition
progresses to done, ramps, cancel, single arms, and the events the autopilot emits; the servos
are the plant's, driven through the autopilot's step (disarmed: rotors off, on the ground)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.airframe import Airframe
from autopilot.morphing import SETTLE_RATE, FoldState, MorphingManager, config_of
from autopilot.params import MORPHING_SPECS, ParamTable
from autopilot.vehicle import Autopilot, onboard_specs
from autopilot.wire import (
    CONFIG_BY_NAME,
    CONFIG_NONE,
    CONFIGURATIONS,
    EVENT_FOLD_DONE,
    EVENT_FOLD_FAILED,
    EVENT_FOLD_START,
)
from sitl.config import Actuators, SimConfig, load_config
from sitl.plant import Plant
from sitl.sensors import world_sensors
from sitl.worlds import REALISTIC

X = np.array(CONFIG_BY_NAME["X"].sigma)


class Bench:
    """A plant on the ground and a disarmed autopilot whose morphing manager drives its arms."""

    def __init__(self, config: SimConfig | None = None, params: ParamTable | None = None,
                 estimator: str = "exact"):
        self.plant = Plant(config)
        self.autopilot = Autopilot(params=params, sigma0=self.plant.state[16:20].copy(),
                                   estimator=estimator)
        self.manager = self.autopilot.morphing
        self.sensors = world_sensors(self.plant, self.autopilot.sensors,
                                     exact_state=estimator == "exact")
        self.t_us = 0

    def run(self, seconds: float, each=None) -> None:
        for _ in range(round(seconds * 1000)):
            self.sensors.sample(self.t_us)
            cmd = self.autopilot.step(self.t_us)
            self.plant.step(self.t_us, 1000, cmd)
            self.t_us += 1000
            if each is not None:
                each(self)

    @property
    def sigma(self) -> np.ndarray:
        return self.plant.state[16:20]


def manager() -> MorphingManager:
    return MorphingManager(Airframe(), ParamTable(MORPHING_SPECS), X.copy())


def test_starts_idle_in_its_configuration() -> None:
    m = manager()
    assert m.state is FoldState.IDLE and m.progress == 1.0
    assert m.current_config == m.target_config == CONFIG_BY_NAME["X"].id
    off_by_a_little = MorphingManager(Airframe(), ParamTable(MORPHING_SPECS), X + 0.1)
    assert off_by_a_little.current_config == CONFIG_NONE


def test_config_of_names_each_configuration_and_nothing_between() -> None:
    for c in CONFIGURATIONS:
        assert config_of(np.array(c.sigma)) == c.id
        assert config_of(np.array(c.sigma) + 0.019) == c.id  # within SETTLE_ANGLE
    assert config_of(X + np.array([0.03, 0, 0, 0])) == CONFIG_NONE


@pytest.mark.parametrize("bad", [0, 7, -1, 255, float("nan"), float("inf"), 2.5])
def test_invalid_configuration_id_is_refused_and_nothing_moves(bad) -> None:
    m = manager()
    reason = m.request(0, bad)
    assert reason is not None and "invalid configuration id" in reason
    assert m.state is FoldState.IDLE
    assert np.array_equal(m.sigma_setpoint, X)


def test_the_refusal_lists_the_valid_ids() -> None:
    reason = manager().request(0, 9)
    for c in CONFIGURATIONS:
        assert f"{c.id} {c.name}" in reason


def test_an_integral_float_id_is_accepted() -> None:
    m = manager()
    assert m.request(0, 4.0) is None
    assert m.state is FoldState.MOVING and m.target_config == 4


@pytest.mark.parametrize("duration", [-1.0, 30.5, 1e9])
def test_transition_time_out_of_range_is_refused(duration: float) -> None:
    m = manager()
    reason = m.request(0, 2, duration)
    assert reason is not None and "transition time" in reason
    assert m.state is FoldState.IDLE


def test_a_transition_while_one_runs_is_refused() -> None:
    m = manager()
    assert m.request(0, CONFIG_BY_NAME["H"].id) is None
    goal_before = m.target_config
    for request in (lambda: m.request(10, CONFIG_BY_NAME["Y"].id),
                    lambda: m.request_arm(10, 0, 1.0)):
        reason = request()
        assert reason is not None and "already running" in reason
    assert m.target_config == goal_before and m.state is FoldState.MOVING


def test_a_target_the_allocation_cannot_hover_is_refused_before_anything_moves() -> None:
    """From X, arm 1 at pi puts the CoG outside the rotors' support: the check finds it on the
    way (15 of 16 points, 94 %); 2.88 rad fails only at the target."""
    m = manager()
    reason = m.request_arm(0, 0, math.pi)
    assert reason is not None and "cannot hover at 94% of the way" in reason
    reason = m.request_arm(0, 0, 2.88)
    assert reason is not None and "cannot hover at the target" in reason
    assert "stop or reverse" in reason
    assert m.state is FoldState.IDLE and np.array_equal(m.sigma_setpoint, X)


def test_the_hover_margin_parameter_refuses_configurations_too_close_to_omega_max() -> None:
    """T hovers its front rotors at 74 % of w_max (model-spec §4)."""
    params = ParamTable(MORPHING_SPECS)
    m = MorphingManager(Airframe(), params, X.copy())
    assert params.set("MORPH_HOV_MRG", 0.7) is None
    reason = m.request(0, CONFIG_BY_NAME["T"].id)
    assert reason is not None and "omega_max" in reason
    assert params.set("MORPH_HOV_MRG", 0.8) is None
    assert m.request(0, CONFIG_BY_NAME["T"].id) is None


@pytest.mark.parametrize("target", ["Y", "YI", "H", "T", "O"])
def test_transition_progresses_to_done_in_the_target_configuration(target: str) -> None:
    bench = Bench()
    m = bench.manager
    assert m.request(0, CONFIG_BY_NAME[target].id, 0.0) is None
    assert m.state is FoldState.MOVING and m.progress == 0.0
    assert m.current_config == CONFIG_NONE  # between configurations while moving
    trace: list[tuple[str, float, int]] = []
    bench.run(2.0, lambda b: trace.append((b.manager.state, b.manager.progress,
                                           b.manager.current_config)))
    statuses = [s for s, _, _ in trace]
    progress = np.array([p for _, p, _ in trace])
    done_at = statuses.index(FoldState.DONE)
    assert set(statuses[:done_at]) == {FoldState.MOVING}
    assert set(statuses[done_at:]) == {FoldState.DONE}
    assert np.all(np.diff(progress[: done_at + 1]) >= 0.0)  # monotone 0 -> 1
    assert progress[: done_at].max() < 1.0 and progress[done_at] == 1.0
    assert all(c == CONFIG_NONE for _, _, c in trace[:done_at])
    assert m.current_config == m.target_config == CONFIG_BY_NAME[target].id
    assert bench.sigma == pytest.approx(CONFIG_BY_NAME[target].sigma, abs=0.02)


@pytest.mark.parametrize("target", ["H", "O"])
def test_a_fold_on_the_noisy_potentiometers_of_the_realistic_world_completes(target: str) -> None:
    """Arm rates differentiated from the potentiometers stay above SETTLE_RATE from noise
    alone; the fold still finishes once the angles have held within SETTLE_ANGLE."""
    bench = Bench(load_config(None, REALISTIC), estimator="ekf")
    m = bench.manager
    assert m.request(0, CONFIG_BY_NAME[target].id, 0.0) is None
    rates: list[float] = []
    bench.run(2.5, lambda b: rates.append(np.abs(b.autopilot.state[20:24]).max()))
    assert m.state is FoldState.DONE, m.reason
    assert m.current_config == CONFIG_BY_NAME[target].id
    assert bench.sigma == pytest.approx(CONFIG_BY_NAME[target].sigma, abs=0.02)
    assert np.median(rates[-500:]) > SETTLE_RATE  # the rates alone would never settle


def test_ramped_transition_moves_the_set_points_linearly() -> None:
    bench = Bench()
    h = np.array(CONFIG_BY_NAME["H"].sigma)
    assert bench.manager.request(0, CONFIG_BY_NAME["H"].id, 2.0) is None
    bench.run(1.0)
    # the autopilot's step at t = 0.999 s set the set point (t from the request at 0)
    assert bench.manager.sigma_setpoint == pytest.approx(X + (h - X) * 0.999 / 2.0, abs=1e-12)
    assert bench.manager.state is FoldState.MOVING
    bench.run(1.5)
    assert bench.manager.state is FoldState.DONE
    assert np.array_equal(bench.manager.sigma_setpoint, h)


def test_default_transition_time_comes_from_morph_time() -> None:
    params = ParamTable(onboard_specs())
    assert params.set("MORPH_TIME", 4.0) is None
    bench = Bench(params=params)
    h = np.array(CONFIG_BY_NAME["H"].sigma)
    assert bench.manager.request(0, CONFIG_BY_NAME["H"].id, float("nan")) is None
    bench.run(2.0)
    assert bench.manager.sigma_setpoint == pytest.approx(X + (h - X) * 1.999 / 4.0, abs=1e-12)


def test_cancel_stops_where_the_set_points_are() -> None:
    bench = Bench()
    m = bench.manager
    assert m.cancel(0) is False  # nothing to cancel
    assert m.request(0, CONFIG_BY_NAME["H"].id, 2.0) is None
    bench.run(1.0)
    assert m.cancel(bench.t_us) is True
    assert m.state is FoldState.FAILED and m.reason == "cancelled"
    frozen = m.sigma_setpoint.copy()
    bench.run(1.0)
    assert np.array_equal(m.sigma_setpoint, frozen)
    assert bench.sigma == pytest.approx(frozen, abs=0.02)  # the arms settled there
    assert m.cancel(bench.t_us) is False
    assert m.request(bench.t_us, CONFIG_BY_NAME["X"].id) is None  # a new one is accepted


def test_a_transition_the_servos_cannot_finish_fails_after_the_timeout() -> None:
    """Servo amplifier limited to 0.02 V: the arms crawl at 0.02 rad/s and miss the 3 s
    settling timeout after the ramp."""
    bench = Bench(SimConfig(actuators=Actuators(servo_v_max=0.02)))
    m = bench.manager
    assert m.request(0, CONFIG_BY_NAME["H"].id, 0.0) is None
    bench.run(3.5)
    assert m.state is FoldState.FAILED and "did not reach" in m.reason
    kinds = [ev.kind for ev in bench.autopilot.drain_events()]
    assert kinds == [EVENT_FOLD_START, EVENT_FOLD_FAILED]


@pytest.mark.parametrize(
    ("arm", "angle"),
    [(-1, 1.0), (4, 1.0), (1.0, 1.0), ("0", 1.0), (0, -0.01), (0, math.pi + 0.01),
     (0, float("nan")), (0, float("inf"))],
)
def test_single_arm_request_out_of_bounds_is_refused(arm, angle: float) -> None:
    m = manager()
    reason = m.request_arm(0, arm, angle)
    assert reason is not None
    assert ("invalid arm" in reason) if not (isinstance(arm, int) and 0 <= arm <= 3) \
        else ("outside" in reason)
    assert m.state is FoldState.IDLE and np.array_equal(m.sigma_setpoint, X)


def test_single_arm_request_moves_that_arm_only() -> None:
    bench = Bench()
    m = bench.manager
    assert m.request_arm(0, 2, 1.2) is None
    assert m.target_config == CONFIG_NONE  # not one of Table 1's
    bench.run(1.0)
    assert m.state is FoldState.DONE
    assert bench.sigma == pytest.approx([X[0], X[1], 1.2, X[3]], abs=0.02)
    assert bench.sigma[[0, 1, 3]] == pytest.approx(X[[0, 1, 3]], abs=1e-12)
    assert m.current_config == CONFIG_NONE
    # the limits themselves are accepted
    assert m.request_arm(bench.t_us, 2, math.pi / 2) is None


def test_autopilot_emits_start_and_done_events_with_the_configuration() -> None:
    bench = Bench()
    bench.autopilot.drain_events()
    assert bench.manager.request(0, CONFIG_BY_NAME["YI"].id, 0.0) is None
    bench.run(1.0)
    events = bench.autopilot.drain_events()
    assert [(ev.kind, ev.value) for ev in events] == [
        (EVENT_FOLD_START, CONFIG_BY_NAME["YI"].id), (EVENT_FOLD_DONE, CONFIG_BY_NAME["YI"].id)]
    assert [ev.text for ev in events] == ["fold to YI started", "fold to YI done"]
    assert events[0].t_us < events[1].t_us  # stamped with the step times


def test_servo_gains_are_live_parameters() -> None:
    """SRV_V_MAX = 1 V caps the arm rate at 1 rad/s: pi/4 takes at least 0.78 s."""
    params = ParamTable(onboard_specs())
    bench = Bench(params=params)
    assert params.set("SRV_V_MAX", 1.0) is None
    assert bench.manager.request(0, CONFIG_BY_NAME["H"].id, 0.0) is None
    peak = []
    bench.run(0.7, lambda b: peak.append(np.abs(b.plant.state[20:24]).max()))
    assert max(peak) <= 1.0 + 1e-9
    assert bench.manager.state is FoldState.MOVING
    bench.run(1.5)
    assert bench.manager.state is FoldState.DONE
