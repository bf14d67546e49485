"""``morphquad sim chattering``: the super-twisting's chattering, its sign terms discretised
explicitly (ST_DISC = 0, the paper's) against implicitly (ST_DISC = 1).

The square and the circle flown with the st controller both ways (``jobs``, flown by ``sim``
into DIR/<scenario>-st-<explicit|implicit>), and their table (``tabulate``): per scenario, the total
variation per second of U2, U3, U4 and of their sum, of the rotor speed commands, the largest
rotor command step of one tick and MSE_position, each from the report's metrics, with the
explicit one over the implicit one (MSE_position: implicit over explicit) below them. A flight
that crashes is a row saying when and why.
"""

from __future__ import annotations

import json
from pathlib import Path

from gcs_scripts.report.metrics import TORQUES
from gcs_scripts.report.tables import CRASH_KEY
from sitl.config import SimConfig
from sitl.scenarios import SCENARIOS

CONTROLLER = "st"
#: ST_DISC value -> the name of its rows and run directories.
DISCRETISATIONS = {0: "explicit", 1: "implicit"}
TV_TORQUES = tuple(f"tv_{u}" for u in TORQUES)  #: the report's keys of U2..U4
TV_SUM = "tv_u2_u4"  #: TV of U2 + TV of U3 + TV of U4: the torque vector's, in its 1-norm
#: key -> heading, in the table's order; the first ones are reductions (explicit / implicit).
COLUMNS = {"tv_u2": "TV_U2", "tv_u3": "TV_U3", "tv_u4": "TV_U4", TV_SUM: "TV_U2..U4",
           "tv_rotor": "TV_rotor", "max_rotor_step": "max rotor step",
           "mse_position": "MSE_position"}
UNITS = "TV: per second (N·m/s; rotors: rad/s², the mean of the four); rotor step: rad/s"


def chattering_row(metrics: dict) -> dict[str, float]:
    """The table's numbers of one flight, from its metrics (``report.metrics``)."""
    row = {k: float(metrics[k]) for k in COLUMNS if k != TV_SUM}
    row[TV_SUM] = sum(row[k] for k in TV_TORQUES)
    return {k: row[k] for k in COLUMNS}


def ratios(explicit: dict[str, float], implicit: dict[str, float]) -> dict[str, float]:
    """Explicit over implicit for every column (how many times less the implicit one
    chatters), but MSE_position: implicit over explicit (what its tracking costs)."""
    out = {k: explicit[k] / implicit[k] if implicit[k] else float("inf")
           for k in COLUMNS if k != "mse_position"}
    out["mse_position"] = implicit["mse_position"] / explicit["mse_position"]
    return out


def format_table(rows: dict[str, dict[str, dict]], world: str) -> str:
    """One markdown table: per scenario its explicit and implicit rows and their ratios; a
    flight that crashed is a row saying when and why (and its scenario has no ratios)."""
    head = ["scenario", "sign terms", *COLUMNS.values()]
    lines = [f"Super-twisting chattering, explicit (ST_DISC=0, the paper's) vs implicit "
             f"(ST_DISC=1), {world} world; {UNITS}",
             "| " + " | ".join(head) + " |", "|---|---|" + "---:|" * len(COLUMNS)]
    for scen, by_disc in rows.items():
        for name in DISCRETISATIONS.values():
            row = by_disc[name]
            crash = str(row.get(CRASH_KEY, "")).replace("|", "\\|")  # a cell of its own
            cells = ([f"CRASHED {crash}", *[""] * (len(COLUMNS) - 1)]
                     if CRASH_KEY in row else [f"{row[k]:.4g}" for k in COLUMNS])
            lines.append(f"| {scen} | {name} | " + " | ".join(cells) + " |")
        if not any(CRASH_KEY in row for row in by_disc.values()):
            r = ratios(by_disc["explicit"], by_disc["implicit"])
            cells = [f"{r[k]:.3g}x" for k in COLUMNS if k != "mse_position"]
            lines.append(f"| {scen} | explicit / implicit | " + " | ".join(cells)
                         + f" | implicit / explicit {r['mse_position']:.3f} |")
    return "\n".join(lines)


def refusal(params: dict[str, float]) -> str | None:
    """Why these ``--set`` parameters cannot fly the comparison (None: they can)."""
    if "ST_DISC" in params:
        return "chattering flies ST_DISC=0 and ST_DISC=1 itself; leave ST_DISC out of --set"
    return None


def jobs(out: Path, config: SimConfig, params: dict[str, float], figures: bool,
         ulog: bool) -> list[tuple]:
    """The four flights as ``sim``'s pool jobs (``params`` passed ``refusal``)."""
    return [(s, CONTROLLER, out / f"{s}-{CONTROLLER}-{name}", config, {**params, "ST_DISC": d},
             figures, ulog)
            for s in SCENARIOS for d, name in DISCRETISATIONS.items()]


def tabulate(flown: list[tuple[tuple, str | None, dict]], out: Path, world: str) -> str:
    """The table of the flights, written to chattering.md and chattering.json: ``flown`` is
    (job, when and why it crashed or None, metrics) of each of ``jobs``."""
    rows: dict[str, dict[str, dict]] = {}
    for job, crash, metrics in flown:
        name = DISCRETISATIONS[int(job[4]["ST_DISC"])]
        rows.setdefault(job[0], {})[name] = ({CRASH_KEY: crash} if crash is not None
                                             else chattering_row(metrics))
    text = format_table(rows, world)
    (out / "chattering.md").write_text(text + "\n")
    (out / "chattering.json").write_text(json.dumps(
        {s: {**r, "ratios": None if any(CRASH_KEY in v for v in r.values())
             else ratios(r["explicit"], r["implicit"])} for s, r in rows.items()}, indent=1))
    return text
