"""The structure holds: layers, no import circle (type-checking imports counted), no private names
across modules, no folder of more than 15 modules, one installed top-level name, and the small
public API (the graph: importgraph.py)."""

from __future__ import annotations

import doctest
import subprocess
import sys
from pathlib import Path

import pytest
from importgraph import (
    MAX_MODULES_PER_FOLDER,
    MODULES,
    circles,
    edges,
    folders,
    imports,
    layer,
)


def test_no_upward_import_and_no_bare_package_names() -> None:
    bad = []
    for m in MODULES:
        for mod, _, line in imports(m):
            top = mod.split(".")[0]
            if top in ("protocol", "agents", "scenarios"):
                bad.append(f"{m}:{line} imports the bare name {mod!r}; use etswarm.{mod}")
            if top == "etswarm" and mod != "etswarm" and layer(mod) > layer(m):
                bad.append(f"{m}:{line} imports {mod} from a layer above it")
    assert bad == []


def test_no_import_circle() -> None:
    assert circles(edges()) == []


def test_no_private_name_taken_from_another_module() -> None:
    bad = [f"{m}:{line} takes {names} from {mod}"
           for m in MODULES for mod, names, line in imports(m)
           if mod.startswith("etswarm") and any(n.startswith("_") for n in names)]
    assert bad == []


def test_no_folder_is_one_big_room() -> None:
    # a folder of more than MAX_MODULES_PER_FOLDER modules wants wings (fold by topic)
    assert {f: n for f, n in folders().items() if n > MAX_MODULES_PER_FOLDER} == {}


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


@pytest.mark.swarm
def test_one_top_level_name_is_installed(tmp_path: Path) -> None:
    r = _python("import etswarm; print(etswarm.simulate(etswarm.load('paper-example-3'))"
                ".total_events)", tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "64"
    for bare in ("protocol", "agents", "scenarios"):
        r = _python(f"import {bare}", tmp_path)
        assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr, bare


@pytest.mark.swarm
def test_importing_an_agent_does_not_import_the_face(tmp_path: Path) -> None:
    r = _python("import sys, etswarm.agents.cli\n"
                "print([m for m in sys.modules if m.startswith('etswarm.scenarios')])", tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


@pytest.mark.parametrize("module", ["etswarm.scenarios.api", "etswarm.protocol.spec.scenario",
                                    "etswarm.protocol.wire.keys"])
def test_documented_examples_run(module: str) -> None:
    import importlib

    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted > 0 and result.failed == 0
