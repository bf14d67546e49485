"""The QGroundControl custom actions: one button per configuration, built from the wire
contract, and the shipped file is exactly what ``morphquad qgc-actions`` writes."""

import json
from pathlib import Path

from autopilot.wire import CONFIGURATIONS, MAV_CMD_FOLD
from gcs_scripts.cli import main
from gcs_scripts.flights.qgc_actions import actions_json

SHIPPED = Path(__file__).resolve().parents[1] / "docs" / "qgc" / "morphquad-fold.json"


def test_one_action_per_configuration_sending_the_fold_command() -> None:
    doc = json.loads(actions_json())
    assert doc["fileType"] == "MavlinkActions" and doc["version"] == 1
    assert [(a["mavCmd"], a["compId"], a["param1"]) for a in doc["actions"]] == [
        (MAV_CMD_FOLD, 1, c.id) for c in CONFIGURATIONS]
    assert [a["label"] for a in doc["actions"]] == [f"Arms: {c.name}" for c in CONFIGURATIONS]


def test_shipped_file_is_the_generated_one() -> None:
    assert SHIPPED.read_text() == actions_json()


def test_command_writes_the_file(tmp_path: Path) -> None:
    out = tmp_path / "a" / "fold.json"
    assert main(["qgc-actions", "--out", str(out)]) == 0
    assert out.read_text() == actions_json()
