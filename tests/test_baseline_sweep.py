"""``morphquad sim baseline-sweep`` (gcs_scripts.flights.sweep): both controllers at each value
of the grid, the ratio at the paper's tuning beside the ratio at the baseline's best."""

from __future__ import annotations

import pytest

from gcs_scripts.flights import sweep
from sitl.config import SimConfig


@pytest.mark.slow
def test_the_sweep_prints_both_ratios_and_a_stiffer_baseline_closes_the_gap(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Four compiled paper-world flights (~2 s of CPU): Table 4 and c = lambda1 = 10."""
    monkeypatch.setattr(sweep, "GRID", (None, 10.0))
    text = sweep.baseline_sweep(["square"], SimConfig(), {}, jobs=1)
    rows = {line.split()[0] + (line.split()[1] if line.split()[0] == "Table" else ""): line
            for line in text.splitlines()[3:5]}
    table4, stiff = rows["Table4"].split(), rows["10"].split()
    st4, bs4, bs10 = float(table4[2]), float(table4[3]), float(stiff[2])
    assert bs4 / st4 > 100  # Table 5's headline ratio at the paper's tuning
    assert bs10 < bs4 / 5  # the baseline's error is d / (1 + c kappa): c = 10 cuts it
    assert f"classical/st at the paper's tuning: {bs4 / st4:.2g}x" in text
    assert f"at the baseline's best (c = 10): {bs10 / st4:.2g}x over st at Table 4" in text
