"""Battery: malformed command lines of every ``etswarm`` command (analyze, simulate, run, watch,
report, plot and each of its figures, agent) end in one line ``etswarm: error: ...`` that names
the option or argument as typed and a fix, with exit code 2 (cases: ``battery_cases.py``)."""

from __future__ import annotations

import pytest
from battery_cases import COMMANDS, command_lines
from battery_kit import FIX_WORDS, Places, make_run_dir, one_line_error, run_cli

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
    from etswarm.scenarios.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(argv[:-1])
    assert args.h == 0.5 if "--h" in argv else args.mu == 3.0
    assert args.multicast is False
