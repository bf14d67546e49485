"""No traceback a user can reach (issue 13): every ``morphquad`` sub-command, found by
introspecting its argparse parser (a new command or option is covered without editing this
file), is given hostile arguments and hostile files, and must answer with one clear line on
stderr naming itself, no traceback, and a non-zero exit.

Each case changes one option of a baseline command line that cannot start anything lasting
(no vehicle answers on the ports and endpoints it names, its timeouts are short), so an
option whose hostile value were silently accepted ends fast too (and, where the baseline
fails, fails). The cases run in process
through ``gcs_scripts.cli.main`` under a wall-clock alarm.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import signal
from pathlib import Path

import pytest

from gcs_scripts import cli
from gcs_scripts.link.ports import free_port

#: A case must end within this many wall seconds.
CASE_TIMEOUT_S = 20
#: Options that only start something (a flag), or print help: nothing hostile to give them.
_PLAIN = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._HelpAction,
          argparse._CountAction, argparse._StoreConstAction)


def hostile_files(root: Path) -> dict[str, Path]:
    """Files that are not what a command expects (made once per test)."""
    root.mkdir(parents=True, exist_ok=True)
    files = {
        "non-utf8": root / "latin1.toml",
        "truncated": root / "truncated.json",
        "wrong-types": root / "types.toml",
        "binary": root / "binary.bin",
        "huge": root / "huge.toml",
        "missing": root / "no-such-file",
        "a-directory": root / "a-dir",
    }
    files["non-utf8"].write_bytes(b"[plant]\nmass = 1.0 # \xe9\xff\xfe\n")
    files["truncated"].write_text('{"kind": "sim", "scenario": "squa')
    files["wrong-types"].write_text('plant = 3\nmass = "heavy"\n[[x]]\n')
    files["binary"].write_bytes(bytes(range(256)) * 64)
    with open(files["huge"], "wb") as f:  # sparse: 64 MB of zero bytes, on no disk
        f.truncate(64 << 20)
    files["a-directory"].mkdir(exist_ok=True)
    return files


def hostile_run_dirs(root: Path) -> dict[str, Path]:
    """Run directories that are not: a non-UTF-8, a truncated and a wrong-typed manifest."""
    out = {}
    for name, manifest in (("run-non-utf8", b'{"kind": "\xff\xfe"}'),
                           ("run-truncated", b'{"kind": "capture", "capt'),
                           ("run-wrong-types", b'[1, 2, 3]'),
                           ("run-no-schema", b'{"kind": "sim"}')):
        d = root / name
        (d / "streams").mkdir(parents=True, exist_ok=True)
        (d / "manifest.json").write_bytes(manifest)
        if name != "run-no-schema":
            (d / "schema.json").write_text('{"version": 1, "topics": {"state": 5}}')
        out[name] = d
    return out


def _is_path(action: argparse.Action) -> bool:
    words = f"{action.metavar or ''} {action.dest}".upper()
    return action.type is Path or any(w in words for w in ("FILE", "PATH", "DIR", "OTHER"))


def _is_output(action: argparse.Action) -> bool:
    text = (action.help or "").lower()
    return action.dest in ("out", "status_file") or "to create" in text or \
        text.startswith("write")


def _baseline(name: str, tmp: Path) -> list[str]:
    """A command line of ``name`` that is accepted but ends fast and fails (nothing answers);
    the required arguments filled in."""
    zenoh = f"tcp/127.0.0.1:{free_port(tcp=True)}"
    udp = f"udpin:127.0.0.1:{free_port()}"
    return {
        "sim": ["square", "--out", str(tmp / "sim-out"), "--params", str(tmp / "no-such")],
        "sitl": ["--params", str(tmp / "no-such"), "--no-zenoh", "--gcs", "off", "--api", "off"],
        "report": [str(tmp / "no-such-run")],
        "capture": ["--out", str(tmp / "cap-out"), "--schema-timeout", "0.3", "--zenoh-connect",
                    zenoh, "--zenoh-mode", "client"],
        "fly": ["square", "--out", str(tmp / "fly-out"), "--connect", udp, "--timeout", "0.3"],
        "bench": ["--only", "no-such-section"],
        "router": ["--listen", "no-such-endpoint"],
        "qgc-actions": ["--out", str(tmp)],  # a directory: cannot be written
        "swarm": ["--count", "0"],
        "view": ["--sysid", "1", "--no-spawn-viewer", "--save", str(tmp / "view.rrd"),
                 "--zenoh-connect", zenoh,
                 "--schema-timeout", "0.3", "--duration", "0.5", "--quiet"],
        "export": [str(tmp / "no-such-run"), "--out", str(tmp / "export-out")],
        "campaign": [str(tmp / "no-such-spec.toml"), "--out", str(tmp / "campaign-out")],
    }.get(name, [])


def _replace(argv: list[str], action: argparse.Action, value: str) -> list[str]:
    """``argv`` with ``action`` given ``value`` (instead of what the baseline gave it)."""
    if not action.option_strings:  # a positional: the baseline's first free word
        out, done = [], False
        skip = False
        for word in argv:
            if skip:
                out.append(word)
                skip = False
            elif word.startswith("-"):
                out.append(word)
                skip = True
            elif not done and (action.choices is None or word in action.choices
                               or _is_path(action)):
                out.append(value)
                done = True
            else:
                out.append(word)
        return out if done else [value, *argv]
    out, i = [], 0
    while i < len(argv):
        if argv[i] in action.option_strings:
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return [*out, action.option_strings[-1], value]


def _values(action: argparse.Action, files: dict[str, Path], runs: dict[str, Path]
            ) -> list[tuple[str, str]]:
    """(label, hostile value) pairs for one argument."""
    if action.choices is not None:
        return [("unknown choice", "no-such-choice"), ("empty", "")]
    if action.type in (int, float):
        return [("not a number", "abc"), ("NaN", "nan"), ("infinite", "inf"),
                ("negative", "-1"), ("huge", "1e999" if action.type is float else "9" * 40)]
    if _is_output(action):  # a place to write: one that cannot be written
        blocked = files["binary"] / "under-a-file"
        if "DIR" in f"{action.metavar or ''}".upper() or action.type is Path and \
                action.dest == "out" and action.required:
            return [("a file where a directory is expected", str(files["binary"])),
                    ("under a file", str(blocked))]
        return [("a directory where a file is expected", str(files["a-directory"])),
                ("under a file", str(blocked))]
    if _is_path(action):
        chosen = dict(files)
        if "DIR" in f"{action.metavar or ''}".upper() or action.dest in ("dir", "compare"):
            chosen.update(runs)
        return [(label, str(p)) for label, p in chosen.items()]
    return [("garbage", "::\x01::"), ("empty", ""), ("not a number", "abc:xyz"),
            ("huge", "x" * 5000)]


def _cases(tmp: Path) -> list[tuple[str, str, str, list[str]]]:
    files = hostile_files(tmp / "files")
    runs = hostile_run_dirs(tmp / "runs")
    out = []
    for name in cli.SUBCOMMANDS:
        parser, _module = cli.subcommand_parser(name)
        base = _baseline(name, tmp)
        out.append((name, "baseline", "", base))
        for action in parser._actions:
            if isinstance(action, _PLAIN):
                continue
            for label, value in _values(action, files, runs):
                what = "/".join(action.option_strings) or action.dest
                out.append((name, what, label, _replace(base, action, value)))
    return out


class _Alarm(BaseException):
    """Not an Exception: a loop that keeps going on errors must not swallow it."""


def _run(argv: list[str]) -> tuple[int, str]:
    """``morphquad ARGV`` in process: its exit status and what it wrote on stderr."""
    err = io.StringIO()

    def ring(_signum: int, _frame: object) -> None:
        raise _Alarm(f"still running after {CASE_TIMEOUT_S} s")

    previous = signal.signal(signal.SIGALRM, ring)
    signal.alarm(CASE_TIMEOUT_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = cli.main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return code, err.getvalue()


@pytest.mark.slow
def test_every_command_answers_hostile_input_with_one_clear_line(tmp_path: Path) -> None:
    cwd = os.getcwd()
    os.chdir(tmp_path)  # nothing a case writes lands in the tree
    failures = []
    try:
        cases = _cases(tmp_path)
        assert {c[0] for c in cases} == set(cli.SUBCOMMANDS)
        for name, what, label, argv in cases:
            try:
                code, err = _run([name, *argv])
            except Exception as exc:  # noqa: BLE001 - the case's failure, reported below
                failures.append(f"{name} {what} ({label}): raised {type(exc).__name__}: {exc}")
                continue
            lines = [ln for ln in err.splitlines() if ln.strip()]
            if what == "baseline":  # may succeed (a view with nobody to view): no traceback
                if "Traceback" in err:
                    failures.append(f"{name} baseline: {lines[-3:]!r}")
                continue
            # one clear line: the last, naming the command (progress may come before it)
            if "Traceback" in err or code == 0 or not lines \
                    or not lines[-1].lstrip().startswith(f"morphquad {name}"):
                failures.append(f"{name} {what} ({label}): exit {code}, stderr {lines[-3:]!r}"
                                f"  [argv {argv!r}]"[:600])
    finally:
        os.chdir(cwd)
    assert not failures, f"{len(failures)} of {len(cases)} cases:\n" + "\n".join(failures)


# --- the three tracebacks of issue 13, and the half-made run directory -------------------------


def test_fly_with_a_port_that_is_not_a_number_is_one_line(tmp_path: Path) -> None:
    code, err = _run(["fly", "square", "--out", str(tmp_path / "o"), "--connect",
                      "udpin:127.0.0.1:abc", "--timeout", "1"])
    assert code == 1 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(
        "morphquad fly: cannot open MAVLink connection 'udpin:127.0.0.1:abc': not a valid")


def test_fly_while_another_program_holds_the_port_is_one_line(tmp_path: Path) -> None:
    import socket

    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", 0))
    try:
        port = held.getsockname()[1]
        code, err = _run(["fly", "square", "--out", str(tmp_path / "o"), "--connect",
                          f"udpin:127.0.0.1:{port}", "--timeout", "1"])
    finally:
        held.close()
    assert code == 1 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("morphquad fly: cannot open MAVLink connection") and \
        "Address already in use" in last and "holds that port" in last


def test_report_of_a_non_utf8_manifest_is_one_line(tmp_path: Path) -> None:
    run = hostile_run_dirs(tmp_path)["run-non-utf8"]
    code, err = _run(["report", str(run)])
    assert code == 1 and "Traceback" not in err
    assert err.strip() == f"morphquad report: error: {run / 'manifest.json'}: manifest is not " \
                          "UTF-8 text (byte 10)"


@pytest.mark.slow
def test_a_capture_whose_mavlink_fails_leaves_no_run_directory(tmp_path: Path) -> None:
    """The run directory is made once the vehicle's schema is there; a --mavlink that then
    fails to open removes it again, so the same --out works at once."""
    import socket

    from _bus_helpers import SyntheticSamples, vehicle_bus

    port = free_port(tcp=True)
    out = tmp_path / "deep" / "run"
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", 0))
    with vehicle_bus(port, source=SyntheticSamples()):
        try:
            common = ["capture", "--out", str(out), "--zenoh-connect",
                      f"tcp/127.0.0.1:{port}", "--schema-timeout", "10", "--quiet"]
            code, err = _run([*common, "--mavlink", f"udpin:127.0.0.1:{held.getsockname()[1]}"])
        finally:
            held.close()
        assert code == 1 and "Traceback" not in err
        assert "Address already in use" in err.strip().splitlines()[-1]
        assert not (tmp_path / "deep").exists()
        code, err = _run([*common, "--duration", "0.3"])
        assert code == 0, err
        assert (out / "manifest.json").is_file()
