"""Battery: malformed command lines of every ``etswarm`` command (analyze, simulate, run, watch,
report, plot and each of its figures, agent) end in one line ``etswarm: error: ...`` that names
the option or argument as typed and a fix, with exit code 2 (cases: ``battery_cases.py``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from battery_kit import FIX_WORDS, Places, make_run_dir, one_line_error, run_cli
from battery_lines import COMMANDS, command_lines

CASES = [(cmd, argv, field) for cmd in COMMANDS for argv, field in command_lines(cmd)]


@pytest.fixture(scope="module")
def places(tmp_path_factory: pytest.TempPathFactory) -> Places:
    tmp = tmp_path_factory.mktemp("places")
    (tmp / "a-file").write_text("not a directory\n")
    (tmp / "a-dir").mkdir()
    return Places(tmp / "a-file", tmp / "a-dir", make_run_dir(tmp / "run"))


def test_every_command_gets_at_least_50_malformed_lines() -> None:
    counts = {cmd: len(command_lines(cmd)) for cmd in COMMANDS}
    assert min(counts.values()) >= 50, counts


@pytest.mark.parametrize(("cmd", "argv", "field"), CASES,
                         ids=[f"{c}:{' '.join(a[1:])[:60]}" for c, a, _ in CASES])
def test_malformed_command_line_is_one_line(cmd: str, argv: list[str], field: str,
                                            places: Places) -> None:
    code, _, err = run_cli(places.fill(argv))
    line = one_line_error(code, err)
    assert places.fill([field])[0] in line, line
    assert any(w in line for w in FIX_WORDS), f"no fix in {line!r}"


@pytest.mark.parametrize("argv", [["run", "paper-example-3", "--h", "0.5", "--help"],
                                  ["run", "paper-example-3", "--mu", "3", "--help"]])
def test_no_abbreviation_is_read_as_another_option(argv: list[str]) -> None:
    """``--h`` is the sampling period, never ``--help``; ``--mu`` never ``--multicast``."""
    from etswarm.scenarios.commands.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(argv[:-1])
    assert args.h == 0.5 if "--h" in argv else args.mu == 3.0
    assert args.multicast is False


SUBPROCESS = [
    (["run", "paper-example-3", "--h", "-0.5"], "--h"),
    (["run", "paper-example-3", "--run-id", "a/b*"], "--run-id"),
    (["run", "paper-example-3", "--listen", "garbage"], "--listen"),
    (["run", "paper-example-3", "--lead", "-1"], "--lead"),
    (["run", "paper-example-3", "--rt-priority", "500"], "--rt-priority"),
    (["agent", "paper-example-3", "--id", "1", "--connect", "tcp/127.0.0.1:0"], "--connect"),
    (["watch", "--run-id", "x", "--connect", "tcp/127.0.0.1:99999"], "--connect"),
    (["analyze", "paper-example-3", "--sweep", "0.001:0.1:10000000"], "--sweep"),
    (["simulate", "paper-example-3", "--steps", "1e12"], "--steps"),
    (["plot", "map", "paper-example-3", "--h0", "nan"], "--h0"),
    (["report", "/nonexistent/run"], "/nonexistent/run"),
]


@pytest.mark.swarm
@pytest.mark.parametrize(("argv", "field"), SUBPROCESS, ids=[" ".join(a) for a, _ in SUBPROCESS])
def test_malformed_command_line_in_a_real_process(argv: list[str], field: str,
                                                  tmp_path: Path) -> None:
    """The console path (``python -m etswarm``: the forked worker of computing commands)."""
    r = subprocess.run([sys.executable, "-m", "etswarm", *argv], capture_output=True, text=True,
                       cwd=tmp_path, timeout=60)
    line = one_line_error(r.returncode, r.stderr)
    assert field in line and r.stdout == ""


@pytest.mark.swarm
@pytest.mark.parametrize("argv", [["watch", "--run-id", "x", "--connect", "tcp/127.0.0.1:1",
                                   "--json", "--timeout", "2"],
                                  ["agent", "paper-example-3", "--id", "1", "--ready-timeout",
                                   "2"]])
def test_a_listen_port_in_use_is_one_line(argv: list[str], tmp_path: Path) -> None:
    """Zenoh refuses the endpoint (the syntax was fine): one line, not its traceback."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        r = subprocess.run([sys.executable, "-m", "etswarm", *argv, "--listen", busy],
                           capture_output=True, text=True, cwd=tmp_path, timeout=60)
    line = one_line_error(r.returncode, r.stderr)
    assert "Address already in use" in line and "--listen" in line
