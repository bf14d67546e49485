"""The rooms of the tree and what may import what (DESIGN.md): the import graph of the three
packages, computed from their source with ``ast`` (every ``import`` statement, at any depth:
module level, inside functions, under ``if TYPE_CHECKING``), has no circle and no upward edge
(``autopilot`` imports nothing of ``sitl`` or ``gcs_scripts``, ``sitl`` nothing of
``gcs_scripts``); the flight modes speak the wire contract, never the MAVLink dialect."""

from __future__ import annotations

import ast
from pathlib import Path

from pymavlink.dialects.v20 import development as dialect

from autopilot.wire import MissionCommand

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("autopilot", "sitl", "gcs_scripts")
#: A package may import the packages after it here, never those before.
LAYER = {"gcs_scripts": 0, "sitl": 1, "autopilot": 2}


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The project module ``name`` denotes: itself, or the package a name of it lives in."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported project module: line of the first import}."""
    modules = _modules()
    graph: dict[str, dict[str, int]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".")
                    anchor = anchor if is_package else anchor[:-1]
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                # "from package import module" imports the module
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                           for alias in node.names]
            for target in targets:
                resolved = _resolve(target, modules)
                if resolved is not None and resolved != name:
                    edges.setdefault(resolved, node.lineno)
        graph[name] = edges
    return graph


def _cycle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One import circle as a path of modules (first == last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_import_graph_sees_the_packages() -> None:
    graph = import_graph()
    assert "autopilot.vehicle" in graph and "sitl.loop" in graph and "gcs_scripts.cli" in graph
    assert "autopilot.vehicle" in graph["sitl.loop"]


def test_no_import_circles() -> None:
    graph = import_graph()
    cycle = _cycle(graph)
    if cycle is not None:
        pairs = zip(cycle, cycle[1:], strict=False)
        edges = ", ".join(f"{a} -> {b} (line {graph[a][b]})" for a, b in pairs)
        raise AssertionError(f"import circle: {edges}")


def _upward(graph: dict[str, dict[str, int]]) -> list[str]:
    return [f"{a} -> {b} (line {line})" for a, targets in graph.items()
            for b, line in targets.items() if LAYER[b.split(".")[0]] < LAYER[a.split(".")[0]]]


def test_no_upward_imports() -> None:
    upward = _upward(import_graph())
    assert not upward, "upward imports: " + ", ".join(upward)


def test_a_circle_and_an_upward_edge_are_found() -> None:
    """The checks can fail: a made-up graph with both."""
    graph = {"autopilot.a": {"autopilot.b": 1}, "autopilot.b": {"autopilot.a": 2, "sitl.x": 3},
             "sitl.x": {}}
    assert _cycle(graph) == ["autopilot.a", "autopilot.b", "autopilot.a"]
    assert _upward(graph) == ["autopilot.b -> sitl.x (line 3)"]


def _modes_on_mavlink(graph: dict[str, dict[str, int]]) -> list[str]:
    return [f"{a} -> {b} (line {line})" for a, targets in graph.items()
            if a.startswith("autopilot.modes") for b, line in targets.items()
            if b.startswith("autopilot.mavlink")]


def test_the_modes_do_not_import_mavlink() -> None:
    """The modes act on the wire contract; autopilot.mavlink translates at the boundary."""
    assert not _modes_on_mavlink(import_graph()), ", ".join(_modes_on_mavlink(import_graph()))
    made_up = {"autopilot.modes.x": {"autopilot.mavlink.dialect": 4, "autopilot.wire": 5}}
    assert _modes_on_mavlink(made_up) == ["autopilot.modes.x -> autopilot.mavlink.dialect (line 4)"]


def test_the_mission_commands_are_mavlink_numbers() -> None:
    """Each mission command of the wire contract is the dialect's MAV_CMD of the same name
    (the fold command is MAV_CMD_USER_1)."""
    names = {MissionCommand.FOLD: "USER_1"}
    for command in MissionCommand:
        assert command == getattr(dialect, f"MAV_CMD_{names.get(command, command.name)}"), command
