"""The contracts other tools parse stay as ``main`` recorded them: every key of the ``--json``
outputs of ``analyze`` (plain and ``--sweep``), ``simulate`` and ``plot``, and every name a
scenario file may use, is still there (a key may be added, never removed or renamed); every
shipped scenario still parses. The recordings, ``tests/scenarios/contracts/*.json``, name the
commit they come from (``tests/kits/contractkit.py`` says how they were made); ``run --json`` and
``report --json`` have their own contract test."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from battery_kit import make_run_dir
from contractkit import (
    CASES,
    JSON_OUTPUTS,
    SCENARIO_KEYS,
    fill,
    json_of,
    missing,
    scenario_files,
    scenario_keys,
    shape,
)

from etswarm.protocol.spec.scenario import load_scenario

RECORDED = json.loads(JSON_OUTPUTS.read_text())["cases"]


@pytest.fixture(scope="module")
def places(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A folder for the figures and a finished run directory (in process, virtual time)."""
    tmp = tmp_path_factory.mktemp("contracts")
    return tmp, make_run_dir(tmp / "run")


def test_every_case_is_recorded() -> None:
    assert sorted(RECORDED) == sorted(CASES)
    assert all(RECORDED[c]["argv"] == argv for c, argv in CASES.items())


@pytest.mark.parametrize("case", sorted(CASES))
def test_json_output_keeps_every_recorded_key(case: str, places: tuple[Path, Path]) -> None:
    tmp, run = places
    now = shape(json_of(fill(CASES[case], tmp / case, run)))
    assert missing(RECORDED[case]["shape"], now) == []


def test_the_comparison_fails_on_a_removed_renamed_or_retyped_key() -> None:
    """The check itself: a key removed, renamed, nested deeper or of another kind is named; one
    added, or a value absent (null) in one case, is not."""
    was = shape({"a": 1, "b": {"c": "x", "d": [{"e": True}]}, "f": None})
    assert missing(was, shape({"a": 1, "b": {"c": "x", "d": [{"e": False, "new": 1}]},
                               "f": 2.5, "g": 0})) == []
    assert missing(was, shape({"a": 1, "b": {"c": "x", "d": [{"E": True}]}})) == [
        "b.d[].e: removed (or renamed)", "f: removed (or renamed)"]
    assert missing(was, shape({"a": "1", "b": {"c": "x", "d": []}, "f": None})) == [
        "a: was number, now string"]
    assert missing(was, shape({"a": 1, "b": "flat", "f": None})) == [
        "b: was an object, now string"]
    assert missing(shape([{"k": 1}, {"j": 2}]), shape([{"k": 1}])) == ["[].j: removed (or renamed)"]


def test_scenario_keys_only_grow() -> None:
    recorded = json.loads(SCENARIO_KEYS.read_text())["keys"]
    now = scenario_keys()
    assert sorted(set(recorded) - set(now)) == []
    assert {"graph.edges", "trigger.agents[].sigma", "faults.links[].from"} <= set(now)


@pytest.mark.parametrize("path", scenario_files(), ids=lambda p: p.name)
def test_every_shipped_scenario_parses(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.name and sc.run.steps >= 1
