"""Every guide page works as written.

- Each ```python block of every ``docs/guides/*.md`` runs, in a process of its own, against a
  vehicle of its own started for it at ``--speed max`` on fresh ports, and must exit 0 within
  ``SNIPPET_TIMEOUT_S``. A block says what it runs against in its first line:
  ``# run against: morphquad swarm --count 3`` (a swarm; default: ``morphquad sitl``), or opts
  out with ``# not run: REASON``.
- A block reads the ports of the vehicle from the environment, with the real defaults in its
  text, so that users run it as written: ``int(os.environ.get("MORPHQUAD_API_PORT", 14540))``.
  The test sets ``MORPHQUAD_API_PORT`` (API telemetry of the first vehicle; vehicle i: +i),
  ``MORPHQUAD_GCS_PORT`` (ground-station telemetry, shared) and ``MORPHQUAD_ZENOH_PORT`` (the
  first vehicle's Zenoh endpoint on 127.0.0.1; vehicle i: +i), nothing else: in particular not
  ``MAVLINK20``, which a pymavlink block must set itself, as users must.
- Every ``morphquad ...`` command line in a ```sh block is one that ``morphquad`` accepts
  (parsed, and for ``sitl`` and ``swarm`` checked, not run).
- The MAVProxy session of ``mavproxy.md`` (the ``MAV>`` lines of its ```text block) is replayed
  against a vehicle with the MAVProxy of the test extra (``MORPHQUAD_MAVPROXY`` = path of
  another ``mavproxy.py``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from _guides_spawn import swarm
from _mavproxy import Mavproxy
from _sitl_process import sitl

from gcs_scripts.cli import SUBCOMMANDS
from gcs_scripts.link.ports import free_port

ROOT = Path(__file__).resolve().parents[1]
GUIDES = sorted((ROOT / "docs" / "guides").glob("*.md"))
SNIPPET_TIMEOUT_S = 150.0
ENV_NAMES = ("MORPHQUAD_API_PORT", "MORPHQUAD_GCS_PORT", "MORPHQUAD_ZENOH_PORT")
_BLOCK = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```", re.M | re.S)


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  #: line of the opening fence
    language: str
    text: str

    @property
    def name(self) -> str:
        return f"{self.page.stem}:{self.line}"


def blocks(language: str) -> list[Block]:
    found = []
    for page in GUIDES:
        doc = page.read_text()
        for m in _BLOCK.finditer(doc):
            if m.group(1) == language:
                found.append(Block(page, doc.count("\n", 0, m.start()) + 1, language,
                                   m.group(2)))
    return found


def _directive(block: Block) -> tuple[str, str]:
    """('run', 'sitl ARGS' / 'swarm ARGS') or ('skip', reason), from the first line."""
    first = block.text.split("\n", 1)[0].strip()
    if first.startswith("# not run:"):
        return "skip", first.removeprefix("# not run:").strip()
    if first.startswith("# run against:"):
        command = first.removeprefix("# run against:").strip()
        assert command.startswith("morphquad "), f"{block.name}: {first!r}"
        return "run", command.removeprefix("morphquad ")
    return "run", "sitl"


PYTHON_BLOCKS = [b for b in blocks("python") if _directive(b)[0] == "run"]


def exercised(page: Path) -> list[str]:
    """What of a page the suite runs: its python blocks not opted out, and for mavproxy.md the
    ``MAV>`` lines of the session that ``test_mavproxy_session_of_the_guide`` replays."""
    doc = page.read_text()
    found = [f"python block of line {doc.count(chr(10), 0, m.start()) + 1}"
             for m in _BLOCK.finditer(doc)
             if m.group(1) == "python" and not m.group(2).startswith("# not run:")]
    if page.name == "mavproxy.md":
        found += [line for m in _BLOCK.finditer(doc) if m.group(1) == "text"
                  for line in m.group(2).splitlines() if line.startswith("MAV> ")]
    return found


def test_every_guide_page_has_something_tested(tmp_path: Path) -> None:
    assert GUIDES, "no guide pages"
    for b in blocks("python"):
        kind, what = _directive(b)
        if kind == "skip":
            assert what, f"{b.name}: '# not run:' needs a reason"
    assert [p.name for p in GUIDES if not exercised(p)] == []
    empty = tmp_path / "empty.md"
    empty.write_text("# A page\n\n```python\n# not run: a reason\nprint()\n```\n")
    assert exercised(empty) == []


@contextmanager
def _vehicles(setup: str) -> Iterator[tuple[dict[str, str], object]]:
    """Start what a block runs against; yield the environment it gets and the runner."""
    argv = shlex.split(setup)
    if argv[0] == "sitl":
        zport = free_port(tcp=True, count=1)
        with sitl(*argv[1:], "--zenoh-listen", f"tcp/127.0.0.1:{zport}", speed="max",
                  zenoh=True) as s:
            yield {"MORPHQUAD_API_PORT": str(s.api), "MORPHQUAD_GCS_PORT": str(s.gcs),
                   "MORPHQUAD_ZENOH_PORT": str(zport)}, s
    elif argv[0] == "swarm":
        parser = argparse.ArgumentParser()
        parser.add_argument("--count", type=int, required=True)
        known, rest = parser.parse_known_args(argv[1:])
        with swarm(known.count, *rest, zenoh=True) as run:
            yield {"MORPHQUAD_API_PORT": str(run.api), "MORPHQUAD_GCS_PORT": str(run.gcs),
                   "MORPHQUAD_ZENOH_PORT": str(run.zenoh)}, run.spawned
    else:
        raise AssertionError(f"a block cannot run against 'morphquad {setup}'")


def _clean_env(ports: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k != "MAVLINK20" and not k.startswith("MORPHQUAD_")}
    env.update(ports)
    return env


@pytest.mark.slow
@pytest.mark.parametrize("block", PYTHON_BLOCKS, ids=lambda b: b.name)
def test_python_snippet_runs_as_written(block: Block, tmp_path: Path) -> None:
    _, setup = _directive(block)
    script = tmp_path / "snippet.py"
    script.write_text(block.text)
    with _vehicles(setup) as (ports, vehicle):
        try:
            done = subprocess.run([sys.executable, str(script)], cwd=tmp_path,
                                  env=_clean_env(ports), capture_output=True, text=True,
                                  timeout=SNIPPET_TIMEOUT_S)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f"{block.name} did not finish in {SNIPPET_TIMEOUT_S} s:\n"
                        f"{exc.stdout}\n{exc.stderr}\nvehicle:\n{vehicle.output()}")
    assert done.returncode == 0, (f"{block.name} failed:\n{done.stdout}\n{done.stderr}\n"
                                  f"vehicle:\n{vehicle.output()}")


# --- the shell lines ---------------------------------------------------------------------------


def _command_lines() -> list[tuple[str, list[str]]]:
    """(where, argv after 'morphquad') of every morphquad command in the sh blocks."""
    found = []
    for b in blocks("sh"):
        text = b.text.replace("\\\n", " ")
        for n, line in enumerate(text.splitlines()):
            tokens = shlex.split(line.removeprefix("$ "), comments=True)
            command: list[str] = []
            for token in [*tokens, "&&"]:
                if token in ("&&", "||", ";", "|", "&"):
                    if command and command[0] == "morphquad":
                        found.append((f"{b.name}+{n + 1}", command[1:]))
                    command = []
                else:
                    command.append(token)
    return found


COMMAND_LINES = _command_lines()


@pytest.mark.parametrize(("where", "argv"), COMMAND_LINES,
                         ids=[f"{w} {' '.join(a[:1])}" for w, a in COMMAND_LINES])
def test_shell_command_is_one_morphquad_accepts(where: str, argv: list[str]) -> None:
    assert argv and argv[0] in SUBCOMMANDS, f"{where}: unknown command {argv[:1]}"
    module = importlib.import_module(SUBCOMMANDS[argv[0]][0])
    parser = argparse.ArgumentParser(prog=f"morphquad {argv[0]}", exit_on_error=False)
    module.add_arguments(parser)
    try:
        args = parser.parse_args(argv[1:])
    except (argparse.ArgumentError, SystemExit) as exc:
        pytest.fail(f"{where}: morphquad {' '.join(argv)}: {exc}")
    if argv[0] == "sitl":
        from sitl.process import _Options

        assert not _Options(args).error, f"{where}: {_Options(args).error}"
    elif argv[0] == "swarm":
        from gcs_scripts.fleet.swarm import plan

        assert len(plan(args)) == args.count


# --- the MAVProxy session --------------------------------------------------------------------


def _mavproxy_session() -> list[tuple[str, list[str]]]:
    """(command, lines expected in its answer) from the MAV> lines of mavproxy.md."""
    steps: list[tuple[str, list[str]]] = []
    for b in blocks("text"):
        if b.page.name != "mavproxy.md":
            continue
        for line in b.text.splitlines():
            if line.startswith("MAV> "):
                steps.append((line.removeprefix("MAV> ").split("  #")[0].strip(), []))
            elif line.strip() and steps and not line.startswith("#"):
                steps[-1][1].append(" ".join(line.split()))
    return steps


@pytest.mark.slow
def test_mavproxy_session_of_the_guide(tmp_path: Path) -> None:
    steps = _mavproxy_session()
    assert steps, "no MAV> lines in mavproxy.md"
    # at --speed 4, a user's second between commands is a quarter of one on the wall
    speed = 4
    with sitl(speed=str(speed)) as s:
        mp = Mavproxy(f"udpin:127.0.0.1:{s.gcs}", tmp_path)
        try:
            mp.connected()
            for command, expected in steps:
                mp.command(command, *expected)
                time.sleep(1.0 / speed)
        finally:
            mp.stop()


def test_mavproxy_mode_table_is_the_vehicles_modes() -> None:
    from autopilot.modes.base import mode_names

    text = (ROOT / "docs" / "guides" / "mavproxy.md").read_text()
    rows = re.findall(r"^\| (\w+) \| `long DO_SET_MODE 1 (\d+) (\d+)` \|", text, re.M)
    by_name = {name: key for key, name in mode_names().items()}
    assert {name for name, _, _ in rows} == set(by_name) - {"Orbit"}  # Orbit: DO_ORBIT only
    for name, main, sub in rows:
        assert by_name[name] == (int(main), int(sub)), name
