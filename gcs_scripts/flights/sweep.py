"""``morphquad sim baseline-sweep``: how much of Table 5's st/classical ratio is the baseline's
tuning.

The rule, applied the same way to both controllers: the translational channels' gain of the
rho2 loop (st's lambda1, classical backstepping's c; equal in Table 4) takes each value of the
grid on x, y and z together, every other gain stays as set (kappa shared by both). Each
scenario prints MSE_position of both controllers at every value, then the classical/st ratio
at the paper's tuning beside the ratios at the baseline's best tuning (against st at the
paper's and at st's own best).
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor

from sitl.config import SimConfig

#: Values of lambda1 = c swept on x, y, z; None is Table 4's (3, 3, 2).
GRID: tuple[float | None, ...] = (None, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 40.0)
#: The ratio's numerator and denominator: classical backstepping over the paper's st.
BASELINE, PROPOSED = "backstepping", "st"
_GAIN = {PROPOSED: "ST_LAM1", BASELINE: "BS_C"}


def _mse(job: tuple[str, str, float | None, SimConfig, dict[str, float]]) -> float | None:
    """MSE_position of one offline flight in memory (None if it crashed)."""
    from gcs_scripts.flights.memory import fly_in_memory
    from gcs_scripts.report.metrics import compute_metrics
    from sitl.offline import compile_kernels
    from sitl.scenarios import scenario

    scen, ctl, value, config, params = job
    compile_kernels()
    if value is not None:
        params = {**params, **{f"{_GAIN[ctl]}_{ch}": value for ch in ("X", "Y", "Z")}}
    result, run = fly_in_memory(scenario(scen), scen, ctl, config, params)
    if result.crashed:
        return None
    return float(compute_metrics(run)["mse_position"])


def _fmt(x: float | None) -> str:
    return "crashed" if x is None else f"{x:.3e}"


def _ratio(num: float | None, den: float | None) -> str:
    return "—" if num is None or den is None or den == 0.0 else f"{num / den:.2g}x"


def baseline_sweep(scenarios: list[str], config: SimConfig, params: dict[str, float],
                   jobs: int = 2) -> str:
    """The sweep's tables as text, one per scenario."""
    grid = [(s, c, v) for s in scenarios for c in (PROPOSED, BASELINE) for v in GRID]
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        values = list(pool.map(_mse, [(s, c, v, config, params) for s, c, v in grid]))
    mse = dict(zip(grid, values, strict=True))
    lines = []
    for s in scenarios:
        lines += [f"{s}: MSE_position with lambda1 = c on x, y, z (kappa and the rest as set)",
                  f"{'lambda1 = c':>12}  {PROPOSED:>10}  {BASELINE:>12}  classical/st",
                  f"{'-' * 12}  {'-' * 10}  {'-' * 12}  {'-' * 12}"]
        for v in GRID:
            a, b = mse[(s, PROPOSED, v)], mse[(s, BASELINE, v)]
            label = "Table 4" if v is None else f"{v:g}"
            lines.append(f"{label:>12}  {_fmt(a):>10}  {_fmt(b):>12}  {_ratio(b, a):>12}")

        def best(ctl: str, s: str = s) -> tuple[str, float | None]:
            flown = [(m, v) for v in GRID if (m := mse[(s, ctl, v)]) is not None]
            if not flown:
                return "none", None
            m, v = min(flown, key=lambda mv: mv[0])
            return ("Table 4" if v is None else f"{v:g}"), m

        paper_st, paper_bs = mse[(s, PROPOSED, None)], mse[(s, BASELINE, None)]
        (bs_at, bs_best), (st_at, st_best) = best(BASELINE), best(PROPOSED)
        lines += [f"  classical/st at the paper's tuning: {_ratio(paper_bs, paper_st)}",
                  f"  at the baseline's best (c = {bs_at}): {_ratio(bs_best, paper_st)} over "
                  f"st at Table 4, {_ratio(bs_best, st_best)} over st at its best "
                  f"(lambda1 = {st_at})", ""]
    return "\n".join(lines)


def run(config: SimConfig, params: dict[str, float], scenarios: list[str], jobs: int) -> int:
    """The command: print the sweep of every scenario in ``scenarios``."""
    print(f"flying {len(scenarios) * 2 * len(GRID)} offline runs ...", file=sys.stderr)
    print(baseline_sweep(scenarios, config, params, jobs))
    return 0
