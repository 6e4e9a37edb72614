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
    assert out[-1] == "2 measures, 1 below target or failed"
