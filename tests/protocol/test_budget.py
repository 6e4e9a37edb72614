"""Sizes: heavy work is estimated first and refused, in one line with the estimate and a way
out, when it will not fit (``protocol/budget.py``); the limits are injected small here
(``ETSWARM_MEMORY_BUDGET``, ``ETSWARM_TIME_BUDGET``) instead of allocating gigabytes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from battery_kit import one_line_error, run_cli
from swarmkit import random_scenario_toml

from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.scenarios.results import limits


@pytest.fixture(autouse=True)
def machine_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    """No override from the caller's environment: each test sets what it needs."""
    monkeypatch.delenv(budget.MEMORY_ENV, raising=False)
    monkeypatch.delenv(budget.TIME_ENV, raising=False)


def _fit(line: str, option: str) -> str:
    m = re.search(rf"{re.escape(option)} ?(\d+)\)?$", line)
    assert m, line
    return m.group(1)


# -- the estimators ---------------------------------------------------------------------------

def test_simulation_bytes_are_the_error_array_and_the_events_of_a_periodic_trigger() -> None:
    sparse = budget.simulation(4, 2, 999, periodic=False)
    dense = budget.simulation(4, 2, 999, periodic=True)
    assert sparse.bytes == 8 * 1000 * 4 + 8 * 4 * 2       # (steps + 1) x N float64, final eta
    assert dense.bytes == sparse.bytes + 24 * 1000 * 4     # every follower fires every step


@pytest.mark.parametrize("N", [10, 100, 1000])
def test_dense_costs_grow_with_the_square_and_cube_of_Nn(N: int) -> None:
    a, b = budget.dense_theory(N, 2), budget.dense_theory(2 * N, 2)
    assert b.bytes == pytest.approx(4 * a.bytes) and b.seconds == pytest.approx(8 * a.seconds)
    s1, s2 = budget.beta_scan(N, 2, 100), budget.beta_scan(N, 2, 200)
    assert s2.seconds == pytest.approx(2 * s1.seconds)


def test_refusal_names_the_costliest_step_the_limit_and_the_count_that_fits() -> None:
    lim = budget.Limits(memory_bytes=1e6, seconds=100.0)
    cost = budget.simulation(4, 2, 10**6, periodic=False, way_out="fewer steps: --steps {fit}")
    with pytest.raises(budget.BudgetError, match=r"needs about 32 MB of memory.*the 1 MB "
                                                 r"allowed.*--steps (\d+)$") as info:
        budget.refuse_unless_fits([cost], lim, field="--steps", source="s.toml")
    assert isinstance(info.value, SpecError) and info.value.field == "--steps"
    fit = int(_fit(str(info.value), "--steps"))
    assert budget.refuse_unless_fits([budget.simulation(4, 2, fit, periodic=False)], lim)
    slow = budget.Limits(memory_bytes=1e12, seconds=1e-3)
    with pytest.raises(budget.BudgetError, match="would take about .* time budget"):
        budget.refuse_unless_fits([cost], slow)


def test_limits_come_from_the_machine_or_the_environment() -> None:
    mine = limits.machine_limits({})
    assert mine.memory_bytes > 0 and mine.seconds == budget.DEFAULT_SECONDS
    assert "MemAvailable" in mine.memory_origin or "pages" in mine.memory_origin
    given = budget.Limits.of_machine((1e9, "MemAvailable"), {})      # the pure part: given
    assert given.memory_bytes == budget.MEMORY_FRACTION * 1e9
    assert given.memory_origin == f"80% of MemAvailable; {budget.MEMORY_ENV} overrides"
    set_ = limits.machine_limits({budget.MEMORY_ENV: "2G", budget.TIME_ENV: "5"})
    assert set_.memory_bytes == 2 * 1024**3 and set_.seconds == 5.0
    for env in ({budget.MEMORY_ENV: "lots"}, {budget.TIME_ENV: "-1"}):
        with pytest.raises(SpecError, match=next(iter(env))):
            limits.machine_limits(env)


def test_a_run_longer_than_a_day_is_refused() -> None:
    lim = budget.Limits(memory_bytes=1e9, seconds=10.0, run_seconds=60.0)
    assert budget.run_duration(1000, 0.01, 1.0, 5, lim) < 60
    with pytest.raises(budget.BudgetError, match=r"would last about .*--steps \d+"):
        budget.run_duration(10**6, 0.01, 1.0, 5, lim)


# -- the commands, with small artificial limits --------------------------------------------------

def test_simulate_refuses_in_one_line_and_the_suggested_steps_fit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(budget.MEMORY_ENV, "1M")
    line = one_line_error(*run_cli(["simulate", "paper-example-3", "--steps", "100000",
                                    "--no-bound"])[::2])
    assert "paper-example-3: --steps: needs about 3.2 MB" in line and "1.05 MB allowed" in line
    fit = _fit(line, "--steps")
    assert run_cli(["simulate", "paper-example-3", "--steps", fit, "--no-bound",
                    "--json"])[0] == 0


def test_sweep_refuses_and_names_a_sweep_that_fits(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(budget.MEMORY_ENV, "20M")
    line = one_line_error(*run_cli(["analyze", "paper-example-3", "--sweep",
                                    "0.001:0.1:100000", "--json"])[::2])
    assert "--sweep: needs about" in line and "sampling periods x 3 eigen-pairs" in line
    n = _fit(line, "--sweep H0:H1:")
    assert 4000 < int(n) < 100000
    assert run_cli(["analyze", "paper-example-3", "--sweep", f"0.001:0.1:{n}", "--json"])[0] == 0


def test_beta_scan_over_budget_points_to_beta_steps_and_no_bound(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(budget.TIME_ENV, "0.5")
    sc = tmp_path / "r50.toml"
    sc.write_text(random_scenario_toml(50, seed=1, steps=100))
    line = one_line_error(*run_cli(["simulate", str(sc), "--json"])[::2])
    assert "the scan for Theorem 3's beta" in line and "--no-bound" in line
    assert run_cli(["simulate", str(sc), "--json", "--no-bound"])[0] == 0
    line = one_line_error(*run_cli(["analyze", str(sc), "--no-bound"])[::2])
    assert "Fisher-Fuller" in line and "--no-scaling" in line
    assert run_cli(["analyze", str(sc), "--no-bound", "--no-scaling", "--json"])[0] == 0


def test_run_refuses_more_agent_processes_than_memory_holds(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(budget.MEMORY_ENV, "500M")
    sc = tmp_path / "r20.toml"
    sc.write_text(random_scenario_toml(20, seed=1, steps=100))
    line = one_line_error(*run_cli(["run", str(sc), "--json", "--force"])[::2])
    assert "21 agent processes" in line and "--remote" in line


# -- the absurd requests of the issue, with this machine's limits: one line, at once -----------

@pytest.mark.parametrize(("argv", "says"), [
    (["analyze", "paper-example-3", "--h", "1e300"], "--h: h * ||S||_1 = 1e+300"),
    (["simulate", "paper-example-3", "--h", "1e300"], "lose all accuracy"),
    (["simulate", "paper-example-3", "--steps", "1e12"], "TB of memory"),
    (["run", "paper-example-3", "--steps", "1e12"], "years"),
    (["analyze", "paper-example-3", "--sweep", "0.001:0.1:10000000"], "--sweep H0:H1:"),
    (["plot", "errors", "paper-example-3", "--steps", "1e12"], "TB of memory"),
])
def test_absurd_sizes_end_in_one_line(argv: list[str], says: str) -> None:
    line = one_line_error(*run_cli(argv)[::2])
    assert says in line, line


@pytest.fixture(scope="module")
def ten_thousand(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("big") / "r10k.toml"
    p.write_text(random_scenario_toml(10_000, seed=1, steps=200))
    return p


@pytest.mark.parametrize(("argv", "says"), [
    (["analyze"], "the spectrum of the 10000x10000 H"),
    (["simulate"], "--force"),
    (["simulate", "--force"], "--no-bound"),
    (["run", "--json"], "10001 agent processes"),
    # the structured path needs no dense F (it was 96 GB); gamma still needs every eigenvalue
    (["plot", "steps"], "the spectrum of the 10000x10000 H"),
])
def test_ten_thousand_followers_end_in_one_line(argv: list[str], says: str,
                                                ten_thousand: Path) -> None:
    cmd = [*argv[:2], str(ten_thousand), *argv[2:]] if argv[0] == "plot" else \
        [argv[0], str(ten_thousand), *argv[1:]]
    line = one_line_error(*run_cli(cmd)[::2])
    assert says in line, line


def test_ten_thousand_followers_simulate_without_the_dense_theory(ten_thousand: Path) -> None:
    """The sparse simulator needs neither the dense F nor the spectra: --force --no-bound."""
    code, out, err = run_cli(["simulate", str(ten_thousand), "--force", "--no-bound", "--json"])
    assert code == 0, err
    import json

    rep = json.loads(out)
    assert rep["followers"] == 10_000 and rep["forced"] is True
    assert rep["forced_reasons"][0].startswith("Theorem 1 not checked")
