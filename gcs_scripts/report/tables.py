"""The paper's Tables 5 and 6 as data, and comparison tables of measured metrics beside them.

Measured results come as *sources*: ``{source: {scenario: {controller: metrics}}}``, e.g.
``{"offline": {"square": {"st": {...}, "backstepping": {...}, "pid": {...}}}}``; any number of
sources (later "SITL flight" beside "offline") and the paper's numbers, as source ``"paper"``,
make the rows of one table per scenario: every controller measured is a row, the paper's two
first, the others by name. Each row gets its MSE_position over that of the paper's proposed
controller in the same source (the paper: classical 29x for the square, 10x for the circle).

Under each scenario's table, a second one holds the measured rows' metrics beyond eq. (84)
(``EXTRA_METRICS``: attitude error against the raw and the filtered desired angles, peak
errors, chattering, saturation, the applied controls' MSI); it is left out when no row has
them (e.g. numbers typed by hand).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from autopilot.controllers.base import PAPER_GAINS
from sitl.worlds import PAPER as PAPER_WORLD

#: metric key -> column heading
METRICS: dict[str, str] = {
    "mse_position": "MSE_position",
    "mse_attitude": "MSE_attitude",
    "msi": "MSI",
}
#: metrics beyond eq. (84) (gcs_scripts.report.metrics) -> column heading of the second table
EXTRA_METRICS: dict[str, str] = {
    "mse_attitude_raw": "MSE_att_raw",
    "mse_attitude_filtered": "MSE_att_filt",
    "max_position_error": "peak_pos_err",
    "max_attitude_error_raw": "peak_att_err_raw",
    "tv_u2": "TV_U2",
    "tv_u3": "TV_U3",
    "tv_u4": "TV_U4",
    "tv_rotor": "TV_rotor",
    "hf_share_u4": "U4>10Hz",
    "saturation_share": "saturated",
    "msi_applied": "MSI_applied",
}
#: shares, printed as percentages
_PERCENT = {"hf_share_u4", "saturation_share"}
#: The paper's proposed controller (super-twisting backstepping): the ratios' reference.
REFERENCE = "st"
PAPER_SOURCE = "paper"
RATIO_KEY = "mse_position_ratio"  #: a row's MSE_position over REFERENCE's, same source
#: Metrics key of a flight that crashed: when and why ("at 26.3 s: hit the ground ..."); its
#: row says so instead of metrics of a partial flight
CRASH_KEY = "crashed"

#: The paper's Table 5 (scenario 1, square) and Table 6 (scenario 2, circle).
PAPER: dict[str, dict[str, dict[str, float]]] = {
    "square": {
        REFERENCE: {"mse_position": 0.0014, "mse_attitude": 0.0048, "msi": 115.5037},
        "backstepping": {"mse_position": 0.0409, "mse_attitude": 0.0210, "msi": 115.6780},
    },
    "circle": {
        REFERENCE: {"mse_position": 0.0210, "mse_attitude": 0.0051, "msi": 130.3683},
        "backstepping": {"mse_position": 0.2109, "mse_attitude": 0.0101, "msi": 143.0445},
    },
}
PAPER_TABLE = {"square": "Table 5", "circle": "Table 6"}
#: The paper's controllers, in its order: the first rows of every table.
PAPER_CONTROLLERS = tuple(PAPER["square"])

Metrics = Mapping[str, float | int | None]
Results = Mapping[str, Mapping[str, Metrics]]  #: scenario -> controller -> metrics
Sources = Mapping[str, Results]  #: source -> results


def _number(value: object) -> float | None:
    """A finite float, or None for missing/NaN/inf (a crashed run, a metric not measured)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def crash_text(metrics: Metrics) -> str | None:
    """When and why a flight crashed ("at 26.3 s: ..."), None if it did not: ``crashed`` as
    that text, or True beside ``crash_time_s`` and ``crash_reason`` (metrics.json)."""
    crash = metrics.get(CRASH_KEY)
    if crash is True:
        when = _number(metrics.get("crash_time_s"))
        return (f"at {when:.1f} s: " if when is not None else "") + str(
            metrics.get("crash_reason") or "crashed")
    return str(crash) if crash else None


def mse_ratio(results_of_scenario: Mapping[str, Metrics], controller: str) -> float | None:
    """MSE_position of ``controller`` over that of the paper's proposed one (None for that one
    itself, or when either is missing)."""
    if controller == REFERENCE:
        return None
    ref = _number(results_of_scenario.get(REFERENCE, {}).get("mse_position"))
    mse = _number(results_of_scenario.get(controller, {}).get("mse_position"))
    if ref is None or mse is None or ref == 0.0:
        return None
    return mse / ref


def _ordered(keys: list[str], first: tuple[str, ...]) -> list[str]:
    return [k for k in first if k in keys] + sorted(k for k in keys if k not in first)


def comparison_data(sources: Sources, paper: bool = True, world: str | None = None,
                    gains: str | None = None) -> dict:
    """The comparison as JSON-able data: one block per scenario, one row per (source,
    controller), the paper first. Each row has the three metrics and its MSE_position over the
    paper's proposed controller's (None on that one's row), or (``crashed``) when and why the
    flight crashed, its metrics None. Missing values are None. ``world``: the simulated world
    the measured flights flew in (None: the paper's, unnamed); ``gains``: the controllers' gain
    preset (None: the paper's, unnamed)."""
    all_sources: dict[str, Results] = {}
    if paper:
        all_sources[PAPER_SOURCE] = PAPER
    all_sources.update(sources)
    scenario_names = _ordered(
        list({s for results in all_sources.values() for s in results}), tuple(PAPER)
    )
    scenarios = []
    for scenario in scenario_names:
        rows = []
        for source, results in all_sources.items():
            by_controller = results.get(scenario)
            if not by_controller:
                continue
            flown = {c: m for c, m in by_controller.items() if not crash_text(m)}
            for controller in _ordered(list(by_controller), PAPER_CONTROLLERS):
                row: dict = {"source": source, "controller": controller}
                crash = crash_text(by_controller[controller])
                row.update({k: None if crash else _number(by_controller[controller].get(k))
                            for k in (*METRICS, *EXTRA_METRICS)})
                row[RATIO_KEY] = None if crash else mse_ratio(flown, controller)
                row[CRASH_KEY] = crash
                rows.append(row)
        scenarios.append({"scenario": scenario, "paper_table": PAPER_TABLE.get(scenario),
                          "rows": rows})
    return {"columns": ["source", "controller", *METRICS, RATIO_KEY, CRASH_KEY, *EXTRA_METRICS],
            "world": world, "gains": gains, "scenarios": scenarios}


def _fmt(value: float | None, percent: bool = False) -> str:
    if value is None:
        return "—"
    if percent:
        return f"{100.0 * value:.2f} %"
    if value != 0.0 and abs(value) < 1e-3:
        return f"{value:.3e}"
    return f"{value:.4f}"


#: Columns of text (left-aligned); the others are numbers (right-aligned).
_TEXT_COLUMNS = ("source", "controller", "flight")


def _heading(data: dict, block: dict) -> str:
    gains = f", {data['gains']} gains" if data.get("gains") else ""
    if data.get("world"):
        return f"{block['scenario']}, {data['world']} world{gains}"
    return block["scenario"] + (f" (paper {block['paper_table']})" if block["paper_table"]
                                else "") + gains


def _cells(data: dict) -> list[tuple[str, list[str], list[list[str]]]]:
    """(heading, header cells, body cells) of each table: per scenario the eq. (84) one (a
    column "flight" where a flight crashed), then the one beyond eq. (84) if any row has its
    metrics."""
    blocks = []
    for block in data["scenarios"]:
        heading = _heading(data, block)
        crashes = any(row[CRASH_KEY] for row in block["rows"])
        header = ["source", "controller", *METRICS.values(), f"MSE_pos / {REFERENCE}"]
        body = []
        for row in block["rows"]:
            ratio = row[RATIO_KEY]
            body.append([row["source"], row["controller"], *(_fmt(row[k]) for k in METRICS),
                         f"{ratio:.1f}x" if ratio is not None else ""])
            if crashes:
                crash = row[CRASH_KEY]
                body[-1].append(f"CRASHED {crash}" if crash else "flown to the end")
        blocks.append((heading, header + ["flight"] * crashes, body))
        measured = [row for row in block["rows"] if row["source"] != PAPER_SOURCE]
        if any(row.get(k) is not None for row in measured for k in EXTRA_METRICS):
            blocks.append((f"{heading}, beyond eq. (84)",
                           ["source", "controller", *EXTRA_METRICS.values()],
                           [[row["source"], row["controller"],
                             *(_fmt(row.get(k), k in _PERCENT) for k in EXTRA_METRICS)]
                            for row in measured]))
    return blocks


def format_text(sources: Sources, paper: bool = True, world: str | None = None,
                gains: str | None = None) -> str:
    """Aligned plain-text tables, one or two per scenario, for a terminal."""
    out = []
    for heading, header, body in _cells(comparison_data(sources, paper, world, gains)):
        widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]

        def line(cells: list[str], widths: list[int] = widths, header: list[str] = header) -> str:
            text = [c.ljust(w) if h in _TEXT_COLUMNS else c.rjust(w)
                    for c, w, h in zip(cells, widths, header, strict=True)]
            return "  ".join(text).rstrip()

        out += [heading, line(header), "  ".join("-" * w for w in widths)]
        out += [line(r) for r in body]
        out.append("")
    return "\n".join(out)


def format_markdown(sources: Sources, paper: bool = True, world: str | None = None,
                    gains: str | None = None) -> str:
    """The same tables in Markdown, for the README."""
    out = []
    for heading, header, body in _cells(comparison_data(sources, paper, world, gains)):
        align = ["---" if h in _TEXT_COLUMNS else "---:" for h in header]
        out += [f"**{heading}**", "", "| " + " | ".join(header) + " |",
                "|" + "|".join(align) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in body]
        out.append("")
    return "\n".join(out)


def write_comparisons(out: Path, worlds: Sequence[tuple[str, str, Sources]]) -> str:
    """The tables of each ``(world, gains, sources)``, one world after the other, into
    ``out/comparison.txt`` and ``.md``, each world's data into ``comparison.json`` (the first)
    or ``comparison-<world>.json``; returns the text. The paper world's tables carry the
    paper's numbers and go unnamed, as do the paper's gains."""
    texts, markdown = [], []
    for i, (world, gains, sources) in enumerate(worlds):
        paper = world == PAPER_WORLD
        named_world = None if paper else world
        named_gains = None if gains == PAPER_GAINS else gains
        texts.append(format_text(sources, paper, named_world, named_gains))
        markdown.append(format_markdown(sources, paper, named_world, named_gains))
        name = "comparison.json" if i == 0 else f"comparison-{world}.json"
        (out / name).write_text(json.dumps(
            comparison_data(sources, paper, named_world, named_gains), indent=1))
    text = "\n".join(texts)
    (out / "comparison.txt").write_text(text + "\n")
    (out / "comparison.md").write_text("\n".join(markdown) + "\n")
    return text
