"""docs/architecture.md stays true: every file or folder of the tree it names exists, and every
name it says a module holds is defined there."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "architecture.md"
#: A path of the tree in backquotes: starts with one of its top-level folders.
PATH = re.compile(r"`((?:autopilot|sitl|gcs_scripts|tests|docs|docker)/[\w./-]*)`")
#: "`Name` ... (`path.py`)" claims are too loose to parse; these are the names the page says a
#: module defines, checked one by one.
DEFINED = {
    "sitl/loop.py": ["SimLoop"],
    "sitl/udp.py": ["MavlinkEndpoint"],
    "autopilot/mavlink/vehicle.py": ["MavlinkVehicle"],
    "autopilot/mavlink/link.py": ["Link"],
    "autopilot/mavlink/commands.py": ["CommandService", "Command", "Ack"],
    "autopilot/mavlink/telemetry.py": ["PROFILES"],
    "autopilot/morphing.py": ["MorphingManager", "FoldState", "servo_pid"],
    "autopilot/allocation.py": ["hover_feasible"],
    "autopilot/events.py": ["EventHub"],
    "autopilot/vehicle.py": ["Autopilot"],
    "autopilot/modes/base.py": ["FlightMode", "register"],
    "autopilot/modes/navigator.py": ["Navigator"],
    "autopilot/controllers/base.py": ["Controller"],
    "autopilot/wire.py": ["RECORDS"],
}


def _top_level_names(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.FunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                for elt in ast.walk(target):
                    if isinstance(elt, ast.Name):
                        names.add(elt.id)
        elif isinstance(node, ast.ImportFrom):
            names.update(alias.asname or alias.name for alias in node.names)
    return names


def test_every_path_named_exists() -> None:
    named = sorted(set(PATH.findall(PAGE.read_text(encoding="utf-8"))))
    assert len(named) > 30, "the page names the rooms it describes"
    missing = [p for p in named if not (ROOT / p.rstrip("/")).exists()]
    assert not missing, f"docs/architecture.md names paths that do not exist: {missing}"


def test_every_name_it_places_is_defined_there() -> None:
    text = PAGE.read_text(encoding="utf-8")
    for path, names in DEFINED.items():
        assert f"`{path}`" in text, f"{path} is no longer named by the page: update DEFINED"
        defined = _top_level_names(ROOT / path)
        for name in names:
            assert name in text, f"{name} is no longer named by the page: update DEFINED"
            assert name in defined, f"docs/architecture.md places {name} in {path}; it is not"
