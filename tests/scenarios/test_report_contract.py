"""The swarm report's ``--json`` contract (issue 12): every key of the reports written by the code
of commit 00966ae (``tests/scenarios/golden/``, see ``tests/kits/report_golden.py``) is still
there, and in the deterministic runs (in process, virtual time) every value is the same."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from report_golden import CASES, DETERMINISTIC, GOLDEN, changed_values, missing_keys


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("contract")


@pytest.mark.parametrize("case", list(CASES))
def test_the_report_keeps_every_key_and_value(case, workdir):
    golden = json.loads((GOLDEN / f"report-{case}.json").read_text())
    new = CASES[case](workdir)
    deterministic = case in DETERMINISTIC
    assert missing_keys(golden, new, measured=not deterministic) == []
    if deterministic:
        assert changed_values(golden, new) == []


def test_the_comparison_sees_a_dropped_key_and_a_changed_value():
    golden = json.loads((GOLDEN / "report-inprocess-faults.json").read_text())
    new = json.loads(json.dumps(golden))
    del new["broadcasts"]["saving"]
    new["faults"][0]["effect"].pop("dropped")
    new["events"]["1"] += 1
    assert sorted(missing_keys(golden, new)) == ["broadcasts.saving", "faults.0.effect.dropped"]
    changed = changed_values(golden, new)
    assert f"events.1: {golden['events']['1']} -> {golden['events']['1'] + 1}" in changed
    # a deliberate change (CHANGED) is expected: the old per_follower count is now a difference
    old = golden["per_follower"][0]["events"]
    assert f"per_follower.0.events: {old - 1} -> {old}" in changed
    assert missing_keys(golden, {**golden, "first_difference": None}, measured=True) == []
