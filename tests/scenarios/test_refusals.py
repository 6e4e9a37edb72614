"""Misleading verdicts: ``simulate`` and ``run`` refuse a pathological h (one line per failing
condition of Theorem 1, the nearest feasible h on either side from the sweep's exact interval
ends) and a mu outside the feasible interval (the interval and mu*); ``--force`` runs anyway
and the report says so; the reference match is relative, so a correct divergent swarm matches.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from battery_kit import run_cli

import etswarm
from etswarm.protocol.theory.sweep import sweep_periods
from etswarm.scenarios.report.build import build_report, close, write_run_files
from etswarm.scenarios.results.verdict import RefusalError, theorem1_verdict

ROOT = Path(__file__).resolve().parents[2]


def _refusal(argv: list[str]) -> tuple[str, list[str]]:
    code, out, err = run_cli(argv)
    assert code == 2 and out == "" and "Traceback" not in err, err
    first, *rest = err.splitlines()
    assert first.startswith("etswarm: error: ")
    assert all(line.startswith("  ") for line in rest)
    return first, [line.strip() for line in rest]


@pytest.mark.parametrize("command", [["simulate"], ["run", "--json"]])
def test_a_pathological_h_is_refused_with_its_conditions_and_the_nearest_feasible_h(
        command: list[str]) -> None:
    first, details = _refusal([command[0], "paper-example-2-pathological", *command[1:]])
    assert "paper-example-2-pathological: observer.h: h = 0.04 is pathological" in first
    # the nearest feasible h: the exact end of the feasible interval below 0.04 (the sweep's)
    p = etswarm.load("paper-example-2-pathological")
    ends = sweep_periods(p.spectra, 0.02, 0.08, 2).intervals
    below = max(b for a, b in ends if b <= 0.04)
    assert f"just below {below:.10g}" in first and "none in [h, " in first
    assert "--force" in first and "--h H" in first
    a = etswarm.analyze(p)
    assert details == a.reasons and len(details) >= 1         # one line per failing condition


def test_an_option_that_makes_h_pathological_is_named_as_typed() -> None:
    first, details = _refusal(["run", "paper-example-1", "--h", "0.05", "--json"])
    assert "paper-example-1: --h: h = 0.05 is pathological" in first
    assert "just below 0.0265056" in first and "just above 0.0628318" in first
    assert len(details) == 3 and all("phase condition (I) fails" in d for d in details)


def test_condition_iii_at_a_band_start_names_the_band() -> None:
    """h = 2 pi / 100 (Example 1): e^(lambda_q h) = 1, the eigenvalue 1 of F cannot move; the
    next feasible band starts right there."""
    h = 2 * np.pi / 100
    v = theorem1_verdict(etswarm.load("paper-example-1", h=h))
    assert not v.feasible and not v.isolated
    assert v.above == pytest.approx(h, rel=1e-12) and v.below == pytest.approx(0.0265056, 1e-6)
    assert all("non-zero spectral mapping (III) fails" in r for r in v.reasons)


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_a_gain_outside_the_interval_is_refused_with_the_interval_and_mu_star(
        command: str) -> None:
    first, details = _refusal([command, "paper-example-1-pathological"])
    assert "observer.mu: mu = 25 is outside the feasible interval (0, 0.01161399631)" in first
    assert "mu* = 0.005806998155" in first and "--mu 0.005807" in first and details == []
    first, _ = _refusal([command, "paper-example-3", "--mu", "1000"])
    assert "--mu: mu = 1000 is outside the feasible interval (0, 666.666" in first


def test_force_runs_and_every_report_says_it_was_forced(tmp_path: Path) -> None:
    code, out, err = run_cli(["simulate", "paper-example-2-pathological", "--force", "--json",
                              "--out", str(tmp_path / "sim")])
    assert code == 0, err
    rep = json.loads(out)
    assert rep["forced"] is True and rep["forced_reasons"][0].startswith("observer.h: h = 0.04")
    assert rep["final_error"] > 1e20                           # it diverges, as Fig. 7 (a)
    saved = json.loads((tmp_path / "sim" / "report.json").read_text())
    assert saved["forced"] is True and saved["forced_reasons"] == rep["forced_reasons"]
    code, out, _ = run_cli(["simulate", "paper-example-3", "--steps", "100", "--json"])
    assert code == 0 and json.loads(out)["forced"] is False
    code, out, _ = run_cli(["simulate", "paper-example-1-pathological", "--force"])
    assert code == 0 and "forced (--force): observer.mu: mu = 25 is outside" in out


def test_the_python_api_refuses_unless_forced(tmp_path: Path) -> None:
    p = etswarm.load("paper-example-2-pathological")
    with pytest.raises(ValueError, match=r"h: h = 0\.04 is pathological.*force=True") as info:
        etswarm.simulate(p)
    assert isinstance(info.value, RefusalError) and info.value.details
    assert etswarm.simulate(p, force=True).final_error > 1e20
    with pytest.raises(RefusalError, match=r"mu = 25 is outside"):
        etswarm.run(etswarm.load("paper-example-1-pathological"), out=tmp_path / "r",
                    in_process=True)
    assert not (tmp_path / "r").exists()


def test_a_divergent_swarm_matches_the_reference_relatively(tmp_path: Path) -> None:
    """Values of ~1e24: an absolute 1e-9 would call this correct run a mismatch."""
    p = etswarm.load("paper-example-2-pathological")
    run = etswarm.run(p, out=tmp_path / "run", in_process=True, force=True)
    rep, bound = build_report(run)
    report = rep.to_json()
    assert report["final_error"] > 1e20 and report["deadline_misses"] == 0
    assert report["matches_reference"] is True, report["first_difference"]
    write_run_files(run, rep, bound)
    # the tolerance is relative: a true difference is still found
    ref = etswarm.simulate(p, force=True)
    assert close(ref.error, ref.error * (1 + 1e-10)).all()
    assert not close(ref.error[-1], ref.error[-1] * (1 + 1e-6)).any()


@pytest.mark.swarm
def test_run_force_over_zenoh_reports_forced_and_matches(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "etswarm", "run", "paper-example-2-pathological", "--force",
         "--json", "--time-scale", "0.5", "--out", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads(proc.stdout)
    assert rep["forced"] is True and rep["forced_reasons"]
    assert rep["matches_reference"] is True or rep["deadline_misses"] > 0
    assert json.loads((out / "report.json").read_text())["forced"] is True
    code, text, _ = run_cli(["report", str(out)])
    assert code == 0 and "forced" in text


@pytest.mark.parametrize("option", ["--listen", "--agent-listen"])
def test_an_address_this_host_lacks_is_one_line_before_anything_starts(
        option: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``run --listen tcp/1.2.3.4:7447`` (no interface of this host has 1.2.3.4): exit 2 and one
    line naming the option and the cause, from the checks of the places; nothing is written,
    and the swarm is never started (the step after the checks would fail the test)."""
    import etswarm.scenarios.commands.run as run_cmd

    def not_reached(*a: object, **k: object) -> None:
        raise AssertionError("the run went on past the checks of its places")

    monkeypatch.setattr(run_cmd, "_resolve_run_dir", not_reached)
    out = tmp_path / "run"
    code, stdout, err = run_cli(["run", "paper-example-3", "--steps", "50", "--json", "--out",
                                 str(out), option, "tcp/1.2.3.4:7447"])
    lines = err.splitlines()
    assert code == 2 and stdout == "" and len(lines) == 1, err
    assert lines[0].startswith(f"etswarm: error: {option}: 1.2.3.4 is not an address of this "
                               "host"), lines[0]
    assert "EADDRNOTAVAIL" in lines[0] and "give an address of this host" in lines[0]
    assert not out.exists()
