"""The CLI: JSON contracts of analyze / simulate, exit code 2 with no traceback on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from etswarm.scenarios.commands.cli import main

ANALYZE_KEYS = {"h", "feasible", "conditions", "mu_interval", "mu_optimal", "rho_optimal",
                "rho_lower_bound", "rho_at_mu", "eig_H", "eig_S", "reasons"}
SIMULATE_KEYS = {"steps", "events", "total_events", "periodic_broadcasts", "gamma", "beta",
                 "s_star", "bound_violations", "min_inter_event_steps", "final_error"}


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_analyze_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys, ["analyze", "paper-example-1", "--json"])
    assert out.keys() >= ANALYZE_KEYS
    assert set(out["conditions"]) == {"phase", "magnitude", "nonzero_spectral_mapping",
                                      "gain_intersection"}
    assert out["feasible"] is True and out["mu_interval"][0] == 0.0
    assert round(out["mu_interval"][1], 4) == 50.2333
    assert all(len(z) == 2 for z in out["eig_H"] + out["eig_S"])
    assert out["rho_lower_bound"] <= out["rho_optimal"] < 1


def test_analyze_explains_a_pathological_h(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys, ["analyze", "paper-example-1", "--h", "0.05", "--json"])
    assert out["feasible"] is False and out["mu_interval"] is None
    assert out["conditions"]["phase"] is False
    assert any("phase condition (I) fails" in r and "100j" in r for r in out["reasons"])


def test_analyze_sweep_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png = tmp_path / "map.png"
    out = _json(capsys, ["analyze", "paper-example-2", "--sweep", "0.001:0.06:50", "--json",
                         "--plot", str(png)])
    assert len(out["h"]) == len(out["feasible"]) == 50
    assert len(out["intervals"]) == 1 and out["boundaries"][0]["enters"] is False
    assert 0.0375 < out["boundaries"][0]["h"] < 0.0376
    assert png.stat().st_size > 10_000


def test_simulate_json_contract(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = _json(capsys, ["simulate", "paper-example-3", "--steps", "3000", "--json",
                         "--out", str(tmp_path / "run")])
    assert out.keys() >= SIMULATE_KEYS
    assert out["steps"] == 3000 and out["periodic_broadcasts"] == 4 * 3000
    assert set(out["events"]) == {"1", "2", "3", "4"}
    assert out["total_events"] == sum(out["events"].values())
    assert out["bound_violations"] == 0
    assert (tmp_path / "run" / "result.npz").is_file()
    assert json.loads((tmp_path / "run" / "report.json").read_text())["steps"] == 3000


def test_simulate_periodic_trigger_has_no_bound(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys, ["simulate", "paper-example-1", "--steps", "50", "--json"])
    assert out["total_events"] == out["periodic_broadcasts"] == 150
    assert out["gamma"] is None and out["bound_violations"] == 0


BAD = {
    "non-square S": ('S = [[0.0, 1.0]]', "system.S"),
    "h <= 0": ("h = -0.1", "observer.h"),
    "unknown trigger": ('kind = "sometimes"', "trigger.kind"),
}


def _scenario_text() -> str:
    return (Path(__file__).resolve().parents[2] / "scenarios" / "library"
            / "paper-example-3.toml").read_text()


@pytest.mark.swarm
@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_exits_2_without_traceback(case: str, tmp_path: Path) -> None:
    replacement, field = BAD[case]
    text = _scenario_text()
    key = replacement.split(" = ")[0]
    lines = [replacement if ln.strip().startswith(f"{key} =") else ln
             for ln in text.splitlines()]
    p = tmp_path / "bad.toml"
    p.write_text("\n".join(lines))
    r = subprocess.run([sys.executable, "-m", "etswarm", "analyze", str(p), "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert str(p) in r.stderr and field in r.stderr


@pytest.mark.swarm
def test_unreachable_follower_is_named(tmp_path: Path) -> None:
    text = _scenario_text().replace("edges = [[0,1],[0,2],[4,1],[1,2],[4,3],[3,4],[3,2],[2,3],"
                                    "[2,4]]", "edges = [[0,1],[1,2],[4,3],[3,4]]")
    p = tmp_path / "cut.toml"
    p.write_text(text)
    r = subprocess.run([sys.executable, "-m", "etswarm", "simulate", str(p)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "follower(s) 3, 4" in r.stderr


@pytest.mark.swarm
def test_protocol_imports_no_transport() -> None:
    """protocol/ is pure: importing all of it pulls in no zenoh and no asyncio, and its own
    source imports no socket, subprocess, threading, zenoh, asyncio, rich, never prints and
    names no file of /proc (the commands read the machine: ``scenarios/results/limits.py``)."""
    import ast

    code = ("import sys, pkgutil, importlib\nimport etswarm.protocol as protocol\n"
            "for m in pkgutil.walk_packages(protocol.__path__, 'etswarm.protocol.'):\n"
            "    importlib.import_module(m.name)\n"
            "bad = [m for m in ('zenoh', 'asyncio', 'rich') if m in sys.modules]\n"
            "print(','.join(bad))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""
    forbidden = {"socket", "subprocess", "threading", "zenoh", "asyncio", "rich", "multiprocessing"}
    root = Path(__file__).resolve().parents[2] / "protocol"
    for f in sorted(root.rglob("*.py")):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = {node.module.split(".")[0]}
            else:
                names = set()
            assert not names & forbidden, f"{f.name} imports {names & forbidden}"
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id != "print", f"{f.name} prints"
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert not node.value.startswith("/proc"), f"{f.name} reads {node.value}"


def test_simulate_beta_steps_marks_a_capped_beta(capsys: pytest.CaptureFixture[str]) -> None:
    full = _json(capsys, ["simulate", "paper-example-3", "--steps", "200", "--json"])
    assert full["beta_certified"] is True
    capped = _json(capsys, ["simulate", "paper-example-3", "--steps", "200", "--json",
                            "--beta-steps", "16"])
    assert capped["beta_certified"] is False
    assert "CAP k_max = 16" in capped["bound"]["beta_method"]
    assert capped["beta"] <= full["beta"] + 1e-12   # a capped scan is a lower bound


@pytest.mark.parametrize("argv, flag", [(["analyze", "paper-example-3", "--h", "nan"], "--h"),
                                        (["simulate", "paper-example-3", "--mu", "-1"], "--mu"),
                                        (["run", "paper-example-3", "--time-scale", "0"],
                                         "--time-scale")])
def test_bad_numeric_flags_exit_2_naming_the_flag(argv: list[str], flag: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"etswarm: error: {flag}: must be a finite number > 0")
    assert len(err.splitlines()) == 1


_BLAS = """
import atexit, os, sys
atexit.register(lambda: print(os.environ.get("OPENBLAS_NUM_THREADS"),
                              os.environ.get("OMP_NUM_THREADS"), os.environ.get("MKL_NUM_THREADS")))
from etswarm.scenarios.commands.cli import entry
sys.argv = ["etswarm", "analyze", "paper-example-1", "--json"]
print("numpy before the command:", "numpy" in sys.modules)    # the counts act only before it
entry()
"""


@pytest.mark.parametrize("preset, expected", [(None, "1 1 1"), ("2", "2 1 1")],
                         ids=["unset", "the user's"])
def test_the_command_line_uses_one_blas_thread_unless_the_user_says(preset, expected):
    """One BLAS thread for the command (``BLAS_THREADS``: a second only spins on etswarm's
    small products), set before numpy is imported; a count the user set is kept."""
    import os
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    out = subprocess.run([sys.executable, "-c", _BLAS], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "numpy before the command: False"
    assert lines[-1] == expected
