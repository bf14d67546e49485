"""A campaign's report: ``summary.txt``, ``summary.md``, ``summary.json`` and ``figures/``,
made from its table (``morphquad campaign`` at the end, ``morphquad report DIR`` again)."""

from __future__ import annotations

from pathlib import Path

from gcs_scripts.campaign.figures import write_figures
from gcs_scripts.campaign.store import FlightStore, read_campaign, table_schema
from gcs_scripts.campaign.summary import format_text, summarize
from gcs_scripts.runs.rundir import write_json_atomic


def write_summary(out: str | Path, figures: bool = True) -> str:
    """summary.txt, summary.md, summary.json (and figures/) of the campaign in ``out``, from
    its table; returns the text."""
    out = Path(out)
    _, spec = read_campaign(out)
    table = FlightStore(out, table_schema(spec)).table()
    frame = table.to_pandas()
    entries = summarize(frame)
    missing = spec.flights - len(frame)
    title = (f"campaign {spec.name}: {len(frame)} of {spec.flights} flights"
             + (f" ({missing} not flown yet: --resume)" if missing else "")
             + f", world {spec.world}, seed {spec.seed}")
    text = format_text(title, entries)
    (out / "summary.txt").write_text(text + "\n", encoding="utf-8")
    (out / "summary.md").write_text(format_text(title, entries, markdown=True) + "\n",
                                    encoding="utf-8")
    write_json_atomic(out / "summary.json", {"title": title, "entries": entries})
    if figures and len(frame):
        paths = write_figures(frame, spec, out / "figures")
        text += f"\n\nwrote {out / 'summary.txt'}, {len(paths)} figures in {out / 'figures'}"
    return text
