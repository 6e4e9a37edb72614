"""Battery: damaged or wrong run directories given to ``report``, ``watch RUN_DIR`` and ``plot
broadcasts|latency`` end in one line naming the directory and a fix, exit code 2; a damaged
follower trace gives ``report`` a partial report without that follower (exit 1), the file
named in one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from battery_kit import FIX_WORDS, make_run_dir, one_line_error, run_cli
from battery_lines import DAMAGED_TRACE_CASES, RUN_DIR_CASES, RUN_DIR_COMMANDS

CASES = [(name, argv) for name, (_, cmds, _) in RUN_DIR_CASES.items() for c in cmds
         for argv in RUN_DIR_COMMANDS[c]]


@pytest.fixture(scope="module")
def good_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run_dir(tmp_path_factory.mktemp("runs") / "good")


@pytest.mark.parametrize(("name", "argv"), CASES, ids=[f"{' '.join(a)}:{n}" for n, a in CASES])
def test_damaged_run_directory_is_one_line(name: str, argv: list[str], good_run: Path,
                                           tmp_path: Path) -> None:
    make, _, says = RUN_DIR_CASES[name]
    path = make(good_run, tmp_path)
    line = one_line_error(*run_cli([*argv, path])[::2])
    assert path in line and says in line, line
    assert any(w in line for w in FIX_WORDS), f"no fix in {line!r}"


def test_the_good_run_directory_is_read(good_run: Path) -> None:
    assert run_cli(["report", str(good_run), "--json"])[0] == 0


@pytest.mark.parametrize("name", list(DAMAGED_TRACE_CASES))
def test_a_damaged_trace_leaves_its_follower_out_of_a_partial_report(name: str, good_run: Path,
                                                                     tmp_path: Path) -> None:
    make, follower, says = DAMAGED_TRACE_CASES[name]
    path = make(good_run, tmp_path)
    code, out, err = run_cli(["report", path, "--json"])
    assert code == 1, err
    report = json.loads(out)
    assert list(report["left_out"]) == [str(follower)]
    assert report["matches_reference"] is None and report["verdict"] == "not checked"
    assert report["partial"] and str(follower) in report["partial"]
    named = [line for line in err.splitlines() if f"agent-{follower}.npz" in line]
    assert len(named) == 1 and says in named[0], err
