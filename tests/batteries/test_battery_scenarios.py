"""Battery: malformed scenario files fed to every command that takes a scenario (analyze,
simulate, run, agent, plot map|rho|errors|steps) end in one line ``etswarm: error: ...`` naming
the file, the field as written in it and a fix, with exit code 2 (cases: ``battery_cases.py``)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from battery_cases import SCENARIO_CASES, SCENARIO_COMMANDS, FileCase
from battery_kit import FIX_WORDS, one_line_error, run_cli

CASES = [(case, cmd) for case in SCENARIO_CASES for cmd in SCENARIO_COMMANDS
         if case.commands is None or cmd in case.commands]


def test_at_least_50_malformed_scenarios_per_command() -> None:
    per = {cmd: sum(1 for _, c in CASES if c == cmd) for cmd in SCENARIO_COMMANDS}
    assert min(per.values()) >= 50, per


@pytest.mark.parametrize(("case", "cmd"), CASES,
                         ids=[f"{cmd}:{case.name}" for case, cmd in CASES])
def test_malformed_scenario_is_one_line(case: FileCase, cmd: str, tmp_path: Path) -> None:
    if case.name == "an unreadable file" and os.geteuid() == 0:
        pytest.skip("root reads a file of mode 000")
    arg = case.make(tmp_path)
    code, out, err = run_cli([*SCENARIO_COMMANDS[cmd], arg])
    line = one_line_error(code, err)
    assert out == ""
    if arg:
        assert f"error: {arg}: " in line, line           # the file, as the user wrote it
    if case.field is not None:
        assert f": {case.field}: " in line, line          # the field, as written in the file
    assert case.says in line, line
    assert any(w in line for w in FIX_WORDS), f"no fix in {line!r}"
