"""The implicit discretisation of the super-twisting's sign terms (ST_DISC = 1,
``autopilot.controllers.kernel.implicit_sign``): its closed form's properties, and the
nominal loop it closes landing on the sliding surface where explicit Euler chatters."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from autopilot.controllers.kernel import implicit_sign

H = 1e-3  #: the autopilot's step [s]


def _implicit_step(s: float, v: float, k1: float, k2: float) -> tuple[float, float, float]:
    """One step of the nominal loop s' = u, u = -k1 r xi + v - h k2 xi: (s, v, u) after it."""
    xi, r = implicit_sign(s, v, H, k1, k2)
    v_next = v - H * k2 * xi
    u = -k1 * r * xi + v_next
    return s + H * u, v_next, u


def _explicit_step(s: float, v: float, k1: float, k2: float) -> tuple[float, float, float]:
    sgn = math.copysign(1.0, s) if s != 0.0 else 0.0
    u = -k1 * math.sqrt(abs(s)) * sgn + v
    return s + H * u, v - H * k2 * sgn, u


@pytest.mark.parametrize("k1,k2", [(40.0, 0.01), (3.0, 0.2), (3.0, 0.0), (0.0, 5.0)])
def test_the_implicit_sign_is_bounded_and_is_sign_far_from_the_surface(k1: float,
                                                                       k2: float) -> None:
    rng = np.random.default_rng(0)
    for s, v in rng.normal(0.0, 1.0, (500, 2)) * np.logspace(-9, 1, 500)[:, None]:
        xi, r = implicit_sign(s, v, H, k1, k2)
        assert -1.0 <= xi <= 1.0 and r >= 0.0
        z = s + H * v
        if abs(z) > H * H * k2:
            assert xi == math.copysign(1.0, z)
            # r is |s_next|^(1/2): the step's end satisfies the implicit equation.
            s_next = math.copysign(r * r, z)
            assert s_next + H * k1 * r * xi + H * H * k2 * xi == pytest.approx(z, rel=1e-12,
                                                                               abs=1e-300)


def test_within_reach_the_step_lands_exactly_on_the_surface() -> None:
    """|s + h v| <= h^2 k2: the sign is the projection z / (h^2 k2) and s_next is 0."""
    k1, k2 = 40.0, 2.0
    for s in (1.5e-6, -1.0e-6, 3e-7, 0.0):
        v = 0.0
        xi, r = implicit_sign(s, v, H, k1, k2)
        assert r == 0.0 and xi == pytest.approx(s / (H * H * k2))
        s_next, _, u = _implicit_step(s, v, k1, k2)
        assert abs(s_next) <= 1e-21 and u == pytest.approx(-s / H)


def test_the_implicit_loop_reaches_the_surface_in_finite_steps_and_stays() -> None:
    """The yaw channel's gains of Table 4 (lambda1 40, lambda2 0.01) from rho2 = 0.1: the
    implicit loop reaches s = 0 (to rounding) and its control stops switching; explicit Euler
    keeps s switching sign every step with |s| near (h lambda1 / 2)^2 and u by ~h lambda1^2."""
    k1, k2 = 40.0, 0.01
    imp = exp = (0.1, 0.0)
    imp_s, exp_s, imp_u, exp_u = [], [], [], []
    for _ in range(2000):
        s, v, u = _implicit_step(*imp, k1, k2)
        imp, imp_s, imp_u = (s, v), [*imp_s, s], [*imp_u, u]
        s, v, u = _explicit_step(*exp, k1, k2)
        exp, exp_s, exp_u = (s, v), [*exp_s, s], [*exp_u, u]
    assert max(abs(s) for s in imp_s[-1000:]) < 1e-15
    assert np.abs(np.diff(imp_u[-1000:])).max() < 1e-12
    tail = np.array(exp_s[-1000:])
    assert np.all(np.sign(tail[1:]) != np.sign(tail[:-1]))  # switching every step
    assert np.abs(tail).max() == pytest.approx((H * k1 / 2) ** 2, rel=0.5)
    assert np.abs(np.diff(exp_u[-1000:])).mean() == pytest.approx(H * k1 * k1, rel=0.5)


def test_st_disc_is_a_parameter_of_the_st_with_the_paper_s_default() -> None:
    from autopilot.params import parse_assignment
    from autopilot.vehicle import onboard_specs

    spec = {s.name: s for s in onboard_specs()}["ST_DISC"]
    assert spec.default == 0.0
    assert parse_assignment("ST_DISC=1", onboard_specs()) == ("ST_DISC", 1.0)
    for bad in ("ST_DISC=2", "ST_DISC=0.5", "ST_DISC=nan"):
        with pytest.raises(ValueError, match="ST_DISC"):
            parse_assignment(bad, onboard_specs())


# --- the square flown both ways: what `morphquad sim chattering` prints -------------------------


def _fly_square(params: dict[str, float],
                gains: str = "paper") -> tuple[dict[str, float], np.ndarray]:
    """The square flown by st (compiled, about 1 s) with a gain preset: its table row from the
    report's own metrics of the in-memory run, and the TV per second of each upsilon2."""
    from collections import defaultdict

    from autopilot.wire import RECORDS
    from gcs_scripts.flights.chattering import chattering_row
    from gcs_scripts.report.metrics import compute_metrics, total_variation_rate
    from gcs_scripts.runs.rundir import Run
    from sitl.config import SimConfig
    from sitl.offline import run_offline
    from sitl.scenarios import scenario

    streams: dict[str, bytearray] = defaultdict(bytearray)
    result = run_offline(scenario("square"), "st", SimConfig(gains=gains), params=params,
                         sink=lambda topic, data: streams[topic].extend(data))
    assert not result.crashed and result.path == "compiled"
    run = Run.from_streams({t: np.frombuffer(b, RECORDS[t]) for t, b in streams.items()})
    estimate = run.stream("estimate")
    return (chattering_row(compute_metrics(run)),
            total_variation_rate(estimate["correction"], estimate["t_us"] / 1e6))


@pytest.fixture(scope="module")
def square_pair() -> dict[str, tuple[dict[str, float], np.ndarray]]:
    """The square with ST_DISC 0 and 1: {"explicit": (row, tv), "implicit": (row, tv)}."""
    from gcs_scripts.flights.chattering import DISCRETISATIONS

    return {name: _fly_square({"ST_DISC": disc}) for disc, name in DISCRETISATIONS.items()}


@pytest.fixture(scope="module")
def square_rows(square_pair) -> dict[str, dict[str, float]]:
    return {name: row for name, (row, _) in square_pair.items()}


def test_the_implicit_st_chatters_ten_times_less_at_equal_tracking(square_rows) -> None:
    """The issue's bar: TV of U2..U4 (their sum) at least 10x lower, MSE_position at most 1.2x;
    measured 15.5x at 1.013x. U4 (the yaw channel, bang-bang at +-0.02 N m explicitly) and the
    rotor commands fall over 100x; U2 and U3 only ~1.4x, what stays in them being the
    translation channels' oscillation through the desired angles (README § Chattering)."""
    from gcs_scripts.flights.chattering import TV_SUM, ratios

    r = ratios(square_rows["explicit"], square_rows["implicit"])
    assert r[TV_SUM] >= 10.0
    assert r["mse_position"] <= 1.2
    assert r["tv_u4"] >= 100.0 and r["tv_rotor"] >= 100.0
    assert r["max_rotor_step"] >= 3.0
    assert 1.2 <= r["tv_u2"] < 10.0 and 1.2 <= r["tv_u3"] < 10.0
    # The explicit row is the baseline: U4 bang-bang, 28.6 N m/s.
    assert square_rows["explicit"]["tv_u4"] == pytest.approx(28.6, rel=0.01)


# --- the command ---------------------------------------------------------------------------------


def _sim(*args: str) -> int:
    from gcs_scripts.cli import main

    try:
        return main(["sim", *args])
    except SystemExit as exc:
        return int(exc.code)


def test_chattering_refuses_an_st_disc_of_its_own(tmp_path, capsys) -> None:
    out = tmp_path / "chat"
    assert _sim("chattering", "--set", "ST_DISC=1", "--out", str(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("morphquad sim: chattering flies ST_DISC=0 and ST_DISC=1 itself; leave "
                       "ST_DISC out of --set")
    assert not out.exists()


@pytest.mark.slow
def test_sim_chattering_prints_and_writes_the_table_of_both_scenarios(tmp_path, capsys) -> None:
    """Four compiled flights and their reports (about 6 s of CPU): the table's rows, the
    ratios of the issue's bar in chattering.json, the run directories."""
    out = tmp_path / "chat"
    assert _sim("chattering", "--out", str(out), "--no-figures", "--no-ulog", "--jobs",
                "1") == 0
    printed = capsys.readouterr().out
    assert printed.strip() == (out / "chattering.md").read_text().strip()
    for scen in ("square", "circle"):
        for name in ("explicit", "implicit", "explicit / implicit"):
            assert f"| {scen} | {name} |" in printed
        assert (out / f"{scen}-st-implicit" / "metrics.json").is_file()
    data = json.loads((out / "chattering.json").read_text())
    for scen in ("square", "circle"):
        assert data[scen]["ratios"]["tv_u2_u4"] >= 10.0
        assert data[scen]["ratios"]["mse_position"] <= 1.2
        manifest = json.loads((out / f"{scen}-st-implicit" / "manifest.json").read_text())
        assert manifest["parameters"]["ST_DISC"] == 1


def test_what_stays_in_u2_u3_is_the_translation_channels_not_the_discretisations(
        square_pair) -> None:
    """Roll's and pitch's own upsilon2 chatter over 100x less implicitly; x's and y's move as
    much in both discretisations (within 25 %): that is what U2 and U3 keep, through the
    desired roll and pitch."""
    explicit, implicit = square_pair["explicit"][1], square_pair["implicit"][1]
    assert np.all(explicit[3:5] / implicit[3:5] > 100.0)
    assert np.all(np.abs(explicit[:2] / implicit[:2] - 1.0) < 0.25)


def test_a_smaller_translation_lambda1_takes_u2_u3_further_down(square_rows) -> None:
    """ST_LAM1_X/Y = 1.5 with the implicit sign: TV_U2 and TV_U3 about 5x below the explicit
    st at Table 4's gains (measured 5.1x, 4.9x), at 1.027x its MSE_position."""
    row, _ = _fly_square({"ST_DISC": 1, "ST_LAM1_X": 1.5, "ST_LAM1_Y": 1.5})
    explicit = square_rows["explicit"]
    assert explicit["tv_u2"] / row["tv_u2"] > 4.5 and explicit["tv_u3"] / row["tv_u3"] > 4.5
    assert row["mse_position"] / explicit["mse_position"] < 1.05


def test_a_crashed_flight_is_a_row_with_its_time_and_cause_and_no_ratios(square_rows) -> None:
    from gcs_scripts.flights.chattering import format_table

    rows = {"square": square_rows,
            "circle": {"explicit": square_rows["explicit"],
                       "implicit": {"crashed": "at 19.0 s: |v| = 100 > 100 m/s"}}}
    lines = format_table(rows, "realistic").splitlines()
    assert "realistic world" in lines[0]
    assert sum(line.startswith("| square | explicit / implicit |") for line in lines) == 1
    assert not any(line.startswith("| circle | explicit / implicit |") for line in lines)
    assert "| circle | implicit | CRASHED at 19.0 s: \\|v\\| = 100 > 100 m/s |" in "\n".join(lines)


def test_with_the_robust_gains_there_is_little_left_for_the_implicit_sign(square_rows) -> None:
    """--gains robust: the explicit st's TV_U4 is already below 1 N m/s (28.6 with Table 4's
    gains) and the implicit sign lowers TV(U2..U4) about 1.8x, not 10x (measured 1.82x)."""
    from gcs_scripts.flights.chattering import TV_SUM, ratios

    explicit, _ = _fly_square({"ST_DISC": 0}, gains="robust")
    implicit, _ = _fly_square({"ST_DISC": 1}, gains="robust")
    assert explicit["tv_u4"] < 1.0 < square_rows["explicit"]["tv_u4"]
    r = ratios(explicit, implicit)
    assert 1.3 < r[TV_SUM] < 3.0 and r["mse_position"] < 1.2
