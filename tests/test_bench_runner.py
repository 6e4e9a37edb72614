"""``make bench`` (``python -m benchmarks``): a module that fails becomes one failed row with its
error, and the modules after it still run (issue 12: one swarm that never became ready cost the
whole bench)."""

from __future__ import annotations

import importlib
import pkgutil
import sys
import types
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # benchmarks/ of this checkout
bench_main = importlib.import_module("benchmarks.__main__")


def test_a_failing_module_is_a_failed_row_and_the_bench_goes_on(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    def broken() -> list[dict]:
        raise RuntimeError("joined but not ready: 3")

    mods = {"benchmarks.bench_a": types.SimpleNamespace(run=broken),
            "benchmarks.bench_b": types.SimpleNamespace(
                run=lambda: [{"name": "speed", "value": 2.0, "unit": "x", "ok": True}])}
    monkeypatch.setattr(pkgutil, "iter_modules", lambda path: [
        types.SimpleNamespace(name=n.split(".")[1]) for n in mods])
    monkeypatch.setattr(bench_main.importlib, "import_module", mods.__getitem__)
    assert bench_main.main([]) == 0
    out = capsys.readouterr().out.splitlines()
    failed = [line for line in out if "bench_a" in line and "FAIL" in line]
    assert len(failed) == 1 and "RuntimeError: joined but not ready: 3" in failed[0]
    assert any(line.startswith("PASS") and "bench_b" in line for line in out)
    assert out[-1] == "4 measures, 1 below target or failed"    # and the two speed probes
    assert sum("machine speed probe" in line for line in out) == 2


versus = importlib.import_module("benchmarks.versus")


def test_side_by_side_matches_rows_by_name_and_judges_by_unit() -> None:
    ref = [{"name": "cpu per step", "value": 40.0, "unit": "us"},
           {"name": "rate", "value": 100.0, "unit": "msg/s"},
           {"name": "gone", "value": 1.0, "unit": "s"},
           {"name": "agents", "value": 5, "unit": "procs"}]
    new = [{"name": "cpu per step", "value": 20.0, "unit": "us"},
           {"name": "rate", "value": 70.0, "unit": "msg/s"},
           {"name": "agents", "value": 10, "unit": "procs"},
           {"name": "fresh", "value": 3.0, "unit": "ms"}]
    lines = {ln["name"]: ln for ln in versus.compare("bench_x", ref, new)}
    assert list(lines) == ["cpu per step", "rate", "agents", "fresh", "gone"]
    assert lines["cpu per step"]["ratio"] == 0.5 and lines["cpu per step"]["verdict"] == "gain"
    assert lines["rate"]["verdict"] == "LOSS"              # a rate is better higher
    assert lines["agents"]["ratio"] == 2 and lines["agents"]["verdict"] == ""   # a count
    assert lines["fresh"]["ref"] is None and lines["fresh"]["ratio"] is None
    assert lines["gone"]["new"] is None and lines["gone"]["verdict"] == ""
    assert versus.verdict("s", 1.2) == "" and versus.verdict("s", 1.3) == "LOSS"
    diff = versus.compare("bench_x", [{"name": "d", "value": -0.1, "unit": "s"}],
                          [{"name": "d", "value": 0.2, "unit": "s"}])[0]
    assert diff["ratio"] == -2 and diff["verdict"] == ""      # a difference: no verdict
