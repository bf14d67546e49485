"""``morphquad qgc-actions``: QGroundControl's custom actions for the six arm configurations.

QGroundControl shows the actions of a "MavlinkActions" JSON file as buttons in the Fly view's
action list (and can bind them to joystick buttons); each sends COMMAND_LONG MAV_CMD_USER_1
with param1 = the configuration id, the fold command of ``autopilot.wire``. The file is built
from the wire contract; ``docs/qgc/morphquad-fold.json`` is this command's output.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from autopilot.wire import CONFIGURATIONS, MAV_CMD_FOLD

#: Where QGroundControl looks for MavlinkActions files (its "MavlinkActions" folder).
QGC_ACTIONS_DIR = Path.home() / "Documents" / "QGroundControl" / "MavlinkActions"
FILE_NAME = "morphquad-fold.json"


def actions_document() -> dict:
    return {
        "version": 1,
        "fileType": "MavlinkActions",
        "actions": [
            {
                "label": f"Arms: {c.name}",
                "description": f"Fold the arms to the {c.name} configuration",
                "mavCmd": MAV_CMD_FOLD,
                "compId": 1,
                "param1": c.id,
            }
            for c in CONFIGURATIONS
        ],
    }


def actions_json() -> str:
    return json.dumps(actions_document(), indent=2) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--install", action="store_true",
                        help=f"write it into QGroundControl's folder ({QGC_ACTIONS_DIR})")
    parser.add_argument("--out", type=Path, help="write it to this file instead of stdout")


def run(args: argparse.Namespace) -> int:
    target = QGC_ACTIONS_DIR / FILE_NAME if args.install else args.out
    if target is None:
        sys.stdout.write(actions_json())
        return 0
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(actions_json())
    except OSError as exc:
        print(f"morphquad qgc-actions: cannot write {target}: {exc.strerror or exc}",
              file=sys.stderr)
        return 1
    print(f"wrote {target}; in QGroundControl pick it under Application Settings > "
          "Fly View > MAVLink Actions", file=sys.stderr)
    return 0
