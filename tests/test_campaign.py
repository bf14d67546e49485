"""``morphquad campaign`` (issue 12): the spec, the draws, a flight as a row, the summary, and
small campaigns on Dask: an embedded LocalCluster of 1 and of 2 workers giving the same table,
an external ``dask scheduler`` with two ``dask worker`` processes (one killed mid-way), a
campaign killed with SIGKILL and resumed, a row replayed, the directory reopened by the report.

Flights are 2 s of each scenario, so a campaign of 16 flights is a few seconds of flying.
"""

from __future__ import annotations

import ast
import contextlib
import io
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from gcs_scripts import cli
from gcs_scripts.campaign.flight import fly
from gcs_scripts.campaign.sampling import draw_sample, parse_distribution
from gcs_scripts.campaign.spec import SpecError, load_spec, parse_spec
from gcs_scripts.campaign.summary import quantile_ci, wilson
from gcs_scripts.link.ports import free_port
from gcs_scripts.report.metrics import METRIC_KEYS

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
#: 4 samples x 2 scenarios x 2 controllers = 16 flights of 2 s. The draws include rotor
#: limits that cannot hold the vehicle up (the circle starts in the air: a crash) and a
#: disturbance frequency whose normal draws can be negative (refused: a flight that raises).
SPEC = """
name = "test"
seed = 9
samples = 4
scenarios = ["square", "circle"]
controllers = ["st", "backstepping"]
duration_s = 2.0

[parameters]
"airframe.m_body" = { dist = "uniform", low = 0.8, high = 1.2, relative = true }
"airframe.omega_max" = { dist = "choice", values = [150.0, 500.0] }
"d1.omega" = { dist = "normal", mean = 0.5, std = 1.0 }
"CTL_KAP_X" = { dist = "log-uniform", low = 0.5, high = 2.0, relative = true }

[success]
max_position_error = 1.0
"""


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


def _spec_file(tmp: Path, text: str = SPEC) -> Path:
    path = tmp / "spec.toml"
    path.write_text(text)
    return path


# --- the spec and the draws (fast) ----------------------------------------------------------


@pytest.mark.parametrize("text, words", [
    ("samples = 0", "samples"),
    ("scenarios = ['triangle']", "triangle"),
    ("controllers = ['nope']", "nope"),
    ("world = 'moon'", "world"),
    ("[parameters]\n'airframe.mass' = {dist = 'fixed', value = 1}", "airframe.mass"),
    ("[parameters]\n'airframe.m_body' = {dist = 'uniform', low = 0.1, high = 99}",
     "airframe.m_body = 99"),
    ("[parameters]\n'airframe.m_body' = {dist = 'gamma', shape = 2}", "dist"),
    ("[parameters]\n'CTL_KAP_X' = {dist = 'uniform', low = 2, high = 1}", "CTL_KAP_X"),
    ("[parameters]\n'CTL_KAP_X' = {dist = 'fixed', value = -5}", "CTL_KAP_X"),
    ("[parameters]\n'initial.yaw' = {dist = 'fixed', value = 1}", "initial.yaw"),
    ("[parameters]\n'CTL_TYPE' = {dist = 'fixed', value = 1}", "CTL_TYPE"),
    ("[parameters]\n'd1.kind' = {dist = 'choice', values = ['sine', 'storm']}", "storm"),
    ("[success]\nmse_position = 'small'", "success"),
    ("controllers = ['soft']\n[presets.soft]\ncontroller = 'st'\nCTL_KAP_X = -1",
     "presets.soft: CTL_KAP_X: -1 is outside"),
    ("controllers = ['st']\n[presets.soft]\ncontroller = 'st'", "soft"),
])
def test_a_bad_spec_is_one_line_naming_the_key(tmp_path: Path, text: str, words: str) -> None:
    with pytest.raises(SpecError) as caught:
        load_spec(_spec_file(tmp_path, text))
    message = str(caught.value)
    assert "\n" not in message and words in message, message


def test_a_bad_spec_on_the_command_line_changes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, _, err = _main(["campaign", str(_spec_file(tmp_path, "samples = -3")),
                          "--out", str(out)])
    assert code == 2 and err.strip().startswith("morphquad campaign: ") and "samples" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_draws_depend_on_the_seed_the_sample_and_the_name_only() -> None:
    a = {"x": parse_distribution({"dist": "uniform", "low": 2.0, "high": 3.0})}
    ab = {**a, "y": parse_distribution({"dist": "normal", "mean": 0.0, "std": 1.0})}
    assert draw_sample(5, 3, a)["x"] == draw_sample(5, 3, ab)["x"]  # a new key moves nothing
    assert draw_sample(5, 3, a) != draw_sample(5, 4, a) != draw_sample(6, 3, a)
    values = {k: [] for k in ("u", "l", "c")}
    dists = {"u": parse_distribution({"dist": "uniform", "low": 2.0, "high": 3.0}),
             "l": parse_distribution({"dist": "log-uniform", "low": 0.01, "high": 100.0}),
             "c": parse_distribution({"dist": "choice", "values": ["X", "H"]})}
    for sample in range(400):
        for k, v in draw_sample(1, sample, dists).items():
            values[k].append(v)
    assert 2.0 <= min(values["u"]) and max(values["u"]) <= 3.0
    logs = np.log10(values["l"])
    assert -2 <= logs.min() and logs.max() <= 2 and abs(np.median(logs)) < 0.3
    assert set(values["c"]) == {"X", "H"}


def test_rows_fly_every_case_on_the_same_draws() -> None:
    spec = parse_spec({"samples": 3, "scenarios": ["square", "circle"],
                       "controllers": ["st", "soft"],
                       "presets": {"soft": {"controller": "st", "CTL_KAP_X": 0.5}}})
    assert spec.flights == 12
    assert [spec.row(r)[:2] for r in range(4)] == [(0, "square"), (0, "square"),
                                                  (0, "circle"), (0, "circle")]
    assert spec.row(5)[2].label == "soft" and spec.row(5)[2].params == {"CTL_KAP_X": 0.5}


def test_confidence_intervals() -> None:
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert wilson(10, 10)[1] == 1.0 and wilson(0, 10)[0] == 0.0
    x = np.arange(1.0, 101.0)  # median CI of n = 100: order statistics 40 and 61
    value, low, high = quantile_ci(x, 0.5)
    assert (value, low, high) == (50.5, 40.0, 61.0)
    assert math.isnan(quantile_ci(x[:5], 0.95)[2])  # 5 flights say nothing of a p95's top


@pytest.mark.parametrize("flights, workers", [(1000, 2), (16, 2), (5000, 2), (7, 3), (1, 1)])
def test_tasks_shrink_towards_the_end_and_cover_every_row_once(flights: int,
                                                               workers: int) -> None:
    from gcs_scripts.campaign.runner import MAX_BATCH, batch_sizes, batches

    sizes = batch_sizes(flights, workers)
    assert sum(sizes) == flights and all(1 <= s <= MAX_BATCH for s in sizes)
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1
    rows = [r * 3 for r in range(flights)]  # e.g. the rows a --resume still has to fly
    assert [r for task in batches(rows, None, workers) for r in task] == rows
    assert [len(t) for t in batches(rows, 4, workers)] == [4] * (flights // 4) + (
        [flights % 4] if flights % 4 else [])


def test_sitl_and_autopilot_never_import_dask() -> None:
    for package in ("sitl", "autopilot"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                assert not any(n.split(".")[0] in ("dask", "distributed") for n in names), path


# --- flights (slow: each loads the kernels and flies) -----------------------------------------


@pytest.mark.slow
def test_a_crashing_and_a_raising_flight_are_rows() -> None:
    spec = parse_spec({"seed": 1, "samples": 2, "scenarios": ["circle"], "controllers": ["st"],
                       "duration_s": 2.0, "parameters": {
                           "airframe.omega_max": {"dist": "fixed", "value": 150.0},
                           "airframe.m_body": {"dist": "normal", "mean": 1.0, "std": 2.0,
                                               "relative": True}}})
    rows = [fly(spec, r) for r in range(2)]
    raised = [r for r in rows if r["error"]]
    crashed = [r for r in rows if r["crashed"]]
    assert len(raised) == 1 and len(crashed) == 1
    assert "airframe.m_body" in raised[0]["error"] and "physical range" in raised[0]["error"]
    assert all(raised[0][k] is None for k in METRIC_KEYS) and not raised[0]["success"]
    c = crashed[0]
    assert "hit the ground" in c["crash_reason"] and 0 < c["crash_time_s"] < 2.0
    assert not c["success"] and c["n_samples"] == round(c["crash_time_s"] * 1000)
    assert set(METRIC_KEYS) <= set(c)


@pytest.mark.slow
def test_the_example_spec_is_valid_and_flies() -> None:
    source = load_spec(ROOT / "docs" / "campaign-example.toml")
    spec = parse_spec(source)
    assert spec.flights == 200 and [c.label for c in spec.cases] == ["st", "backstepping"]
    assert spec.scenarios == ("square", "circle") and spec.success == {"max_position_error": 1.0}
    short = parse_spec({**source, "duration_s": 1.0, "samples": 1})
    row = fly(short, 1)
    assert row["controller"] == "backstepping" and row["error"] == "" and row["n_samples"] == 1000
    assert -0.2 <= row["mismatch.mass"] <= 0.2 and 0.5 <= row["d1.amplitude"] <= 4.0


# --- campaigns on Dask (slow) -------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test campaign flown on an embedded cluster of one worker, figures included."""
    root = tmp_path_factory.mktemp("campaign")
    out = root / "one"
    code, text, err = _main(["campaign", str(_spec_file(root)), "--out", str(out),
                             "--workers", "1", "--quiet"])
    assert code == 0, err
    assert "campaign test: 16 of 16 flights" in text
    return out


def _table(out: Path):
    return pq.read_table(out / "flights.parquet")


@pytest.mark.slow
def test_sixteen_flights_on_two_local_workers_give_the_one_worker_table(
        reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "two"
    code, text, err = _main(["campaign", str(_spec_file(tmp_path)), "--out", str(out),
                             "--workers", "2", "--batch", "3", "--quiet", "--no-figures"])
    assert code == 0, err
    assert "on 2 workers" in err and "3 per task" in err
    table = _table(out)
    assert table.num_rows == 16 and table.column("row").to_pylist() == list(range(16))
    assert table.equals(_table(reference))
    rows = table.to_pylist()
    assert any(r["crashed"] for r in rows) and any(r["error"] for r in rows)
    assert any(r["success"] for r in rows)
    assert {p.name for p in (reference / "figures").iterdir()} == {"metrics.png", "success.png"}
    assert not (out / "parts").exists()


@pytest.mark.slow
def test_report_reopens_a_campaign_and_replay_reflies_a_row(reference: Path,
                                                            tmp_path: Path) -> None:
    code, text, _ = _main(["report", str(reference), "--no-figures"])
    assert code == 0 and text.startswith("campaign test: 16 of 16 flights")
    assert text.rstrip("\n") == (reference / "summary.txt").read_text().rstrip("\n")
    row = next(r["row"] for r in _table(reference).to_pylist() if r["success"])
    code, text, err = _main(["campaign", "replay", str(reference), str(row),
                             "--out", str(tmp_path / "run"), "--no-figures"])
    assert code == 0, err
    assert "metrics match the campaign's row" in text
    assert (tmp_path / "run" / "streams" / "estimate.bin").stat().st_size > 0


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not seen within {timeout_s} s")
        time.sleep(0.05)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, cwd=ROOT)


@pytest.mark.slow
def test_killed_with_sigkill_and_resumed_gives_the_same_table(reference: Path,
                                                               tmp_path: Path) -> None:
    out = tmp_path / "killed"
    argv = [str(BIN / "morphquad"), "campaign", str(_spec_file(tmp_path)), "--out", str(out),
            "--workers", "1", "--batch", "1", "--quiet", "--no-figures"]
    proc = _start(argv)
    try:
        _wait_for(lambda: len(list((out / "parts").glob("rows-*.parquet"))) >= 3
                  or proc.poll() is not None, 120, "three finished flights")
        assert proc.poll() is None, "the campaign ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its cluster's processes
        proc.wait(10)
    finally:
        _stop(proc)
    kept = len(list((out / "parts").glob("rows-*.parquet")))
    assert 3 <= kept < 16 and not (out / "flights.parquet").exists()
    code, _, err = _main(["campaign", str(_spec_file(tmp_path)), "--out", str(out),
                          "--workers", "1", "--quiet", "--no-figures"])
    assert code == 2 and "--resume" in err  # never flown over by accident
    code, _, err = _main(["campaign", str(_spec_file(tmp_path)), "--out", str(out),
                          "--workers", "1", "--resume", "--quiet", "--no-figures"])
    assert code == 0, err
    assert f"{kept} already flown, {16 - kept} to fly" in err
    assert _table(out).equals(_table(reference))


@pytest.mark.slow
def test_an_external_cluster_with_a_worker_killed_mid_way(reference: Path,
                                                          tmp_path: Path) -> None:
    from distributed import Client

    port = free_port(tcp=True)
    address = f"tcp://127.0.0.1:{port}"
    scheduler = _start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                        str(port), "--no-dashboard"])
    workers = [_start([str(BIN / "dask"), "worker", address, "--host", "127.0.0.1",
                       "--nthreads", "1", "--no-nanny", "--no-dashboard",
                       "--name", f"w{i}"]) for i in range(2)]
    campaign = None
    try:
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            pids = client.run(os.getpid)  # {worker address: its process id}
            out = tmp_path / "external"
            campaign = _start([str(BIN / "morphquad"), "campaign", str(_spec_file(tmp_path)),
                               "--out", str(out), "--scheduler", address, "--batch", "2",
                               "--quiet", "--no-figures"])
            busy: dict = {}

            def a_worker_is_flying() -> bool:
                busy.update({a: k for a, k in client.processing().items() if k})
                return bool(busy) or campaign.poll() is not None

            _wait_for(a_worker_is_flying, 120, "a batch on a worker")
            assert campaign.poll() is None, "the campaign ended before a worker was killed"
            victim = next(iter(busy))
            os.kill(pids[victim], signal.SIGKILL)  # its first batch dies with it
            assert campaign.wait(180) == 0, campaign.stdout.read().decode()[-2000:]
        assert _table(out).equals(_table(reference))
        assert next(w for w in workers if w.pid == pids[victim]).wait(10) == -signal.SIGKILL
    finally:
        for proc in ([campaign] if campaign else []) + workers + [scheduler]:
            _stop(proc)


def test_a_worker_keeps_freed_memory_for_its_next_flight() -> None:
    """After ``reuse_freed_memory`` the blocks a flight frees come back to the next without
    fresh pages (by default glibc returns them: ~2000 page faults for these 40 MB each time,
    ~8700 for a 60 s flight's records)."""
    import resource

    from gcs_scripts.campaign.flight import reuse_freed_memory

    if not reuse_freed_memory():
        pytest.skip("not glibc's malloc")

    def faults_of_a_flights_blocks() -> int:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        blocks = [np.ones(10 << 17) for _ in range(4)]  # four streams of 10 MB, written
        del blocks
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    faults_of_a_flights_blocks()
    assert faults_of_a_flights_blocks() < 100
