"""``etswarm plot``: every figure from one command, valid PNG and SVG files, and a sidecar CSV
whose numbers are the simulator's and the theory's (recomputed here independently)."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.inprocess import run_in_process
from etswarm.agents.runner.runner import RunConfig
from etswarm.protocol.sim.result import NonFiniteStateError
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.protocol.theory.gains import optimal_gain, parabolas, property1_bound, rho_at
from etswarm.protocol.theory.sampling import (
    gain_interval,
    pair_geometry,
    sinusoidal_feasible_periods,
)
from etswarm.scenarios.commands.cli import main
from etswarm.scenarios.library import LIBRARY, open_problem
from etswarm.scenarios.report.build import build_report, write_run_files

RTOL = 1e-9
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def plot(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    """Run ``etswarm plot ... --json`` in-process; check and return its JSON object."""
    assert main(["plot", *argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    check_files(out["files"])
    return out


def check_files(files: dict[str, str]) -> None:
    png, svg = Path(files["png"]), Path(files["svg"])
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    img = matplotlib.image.imread(png)
    assert img.ndim == 3 and img.shape[1] in (1050, 2160)    # 3.5 in or 7.2 in at 300 dpi
    assert ET.parse(svg).getroot().tag.endswith("svg")
    assert Path(files["csv"]).stat().st_size > 0


def read_csv(path: str) -> dict[str, list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: [r[j] for r in rows[1:]] for j, name in enumerate(rows[0])}


def num(col: list[str]) -> np.ndarray:
    return np.array([float(x) if x else math.nan for x in col])


def close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=0, equal_nan=True)


# ---------------------------------------------------------------------------------- theory
def test_map_is_theorem1_over_h(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = plot(capsys, "map", "paper-example-2", "--out", str(tmp_path / "m"))
    assert out["figure"] == "map" and out["files"]["png"] == str(tmp_path / "m.png")
    t = read_csv(out["files"]["csv"])
    _, p = open_problem("paper-example-2")
    h = num(t["h"])
    close(h, np.linspace(0.05 * p.h, 2 * p.h, 600))            # analyze --plot's default range
    geo = pair_geometry(p.spectra, h)
    lo, hi, feas = gain_interval(geo)
    assert np.array_equal(num(t["feasible"]) == 1, feas)
    close(num(t["mu_lo"]), lo)
    close(num(t["mu_hi"]), hi)
    og = optimal_gain(geo)
    close(num(t["mu_opt"]), np.where(feas, og.mu, np.nan))
    close(num(t["rho_opt"]), np.where(feas, og.rho, np.nan))
    assert feas[h < 0.0375].all() and not feas[h > 0.0376].any()   # Example 2's boundary


def test_map_bands_are_corollary2(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = plot(capsys, "map", "paper-example-1", "--h0", "0.01", "--h1", "0.1")
    assert out["files"]["png"] == "figures/paper-example-1-map.png"     # the default prefix
    t = read_csv(out["files"]["csv"])
    h, feas = num(t["h"]), num(t["feasible"]) == 1
    _, p = open_problem("paper-example-1")
    ivs = sinusoidal_feasible_periods(p.spectra, 0.1)            # independent: eq. (22)
    inside = np.zeros(h.size, dtype=bool)
    for a, b in ivs:
        inside |= (h > a) & (h < b)
    assert np.array_equal(feas, inside)
    assert not feas[(h > 0.02651) & (h < 0.0628)].any()          # erratum 2's first band
    assert np.all(num(t["mu_lo"])[feas] == 0.0)                   # Q3: mu_lo = 0


def test_rho_is_the_maximum_of_the_parabolas(capsys: pytest.CaptureFixture[str],
                                             tmp_path: Path) -> None:
    out = plot(capsys, "rho", "paper-example-1", "--out", str(tmp_path / "r"))
    t = read_csv(out["files"]["csv"])
    _, p = open_problem("paper-example-1")
    mu = num(t["mu"])
    geo = pair_geometry(p.spectra, np.array([p.h]))
    close(num(t["rho"]), rho_at(geo, mu[:, None])[:, 0])
    a, m, b = (x[0] for x in parabolas(geo))
    zcols = [c for c in t if c.startswith("z")]
    assert len(zcols) == a.size == 3
    for j, c in enumerate(zcols):
        close(num(t[c]), np.sqrt(a[j] * (mu - m[j]) ** 2 + b[j]))
    lo, hi, _ = gain_interval(geo)
    og = optimal_gain(geo)
    close(num(t["mu_lo"])[:1], lo)
    close(num(t["mu_hi"])[:1], hi)
    assert round(float(hi[0]), 4) == 50.2333                     # the paper's (0, 50.2333)
    close(num(t["mu_opt"])[:1], og.mu)
    close(num(t["rho_opt"])[:1], og.rho)
    close(num(t["property1_bound"])[:1], property1_bound(geo))
    assert float(t["scenario_mu"][0]) == 25.0
    assert og.mu[0] in mu                                        # the grid passes through mu*


def test_rho_at_a_pathological_h(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = plot(capsys, "rho", "paper-example-1", "--h", "0.03", "--out", str(tmp_path / "r"))
    t = read_csv(out["files"]["csv"])
    assert t["mu_lo"][0] == t["mu_hi"][0] == ""                  # no interval: Theorem 1 fails
    assert num(t["rho"]).min() >= 1.0
    assert any("pathological" in n for n in out["notes"])


# ---------------------------------------------------------------------------------- simulation
def test_errors_are_the_simulators(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    names = ["paper-example-1-pathological", "paper-example-1"]
    out = plot(capsys, "errors", *names, "--steps", "300", "--out", str(tmp_path / "e"))
    t = read_csv(out["files"]["csv"])
    assert np.array_equal(num(t["step"]), np.arange(301))
    for name in names:
        _, p = open_problem(name, steps=300)
        err = simulate(p).error
        close(num(t[f"{name}:t"]), np.arange(301) * p.h)
        for i in range(p.N):
            close(num(t[f"{name}:e{i + 1}"]), err[:, i])
    assert out["notes"] == []


def test_errors_of_a_divergent_run_stop_at_the_last_finite_step(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    name = "paper-example-1-pathological"
    _, p = open_problem(name, steps=3000)
    with pytest.raises(NonFiniteStateError) as exc:
        simulate(p)
    k = exc.value.step
    out = plot(capsys, "errors", name, "--steps", "3000", "--out", str(tmp_path / "e"))
    assert any(f"overflow at step {k}" in n for n in out["notes"])
    t = read_csv(out["files"]["csv"])
    assert len(t["step"]) == k                                    # steps 0 .. k - 1
    err = simulate(p.with_steps(k - 1)).error
    for i in range(p.N):
        close(num(t[f"{name}:e{i + 1}"]), err[:, i])


def test_steps_are_the_simulators_against_theorem3(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    names = ["paper-example-3", "paper-example-3-alpha2"]
    out = plot(capsys, "steps", *names, "--out", str(tmp_path / "s"))
    t = read_csv(out["files"]["csv"])
    scen = np.array(t["scenario"])
    for name in names:
        _, p = open_problem(name)
        res = simulate(p, record_errors=False)
        bound = theorem3_bound(p)
        rows = scen == name
        fol, step = num(t["follower"])[rows], num(t["step"])[rows]
        s, b = num(t["inter_event_steps"])[rows], num(t["bound_s"])[rows]
        for i, ev in enumerate(res.event_steps, start=1):
            mine = fol == i
            assert np.array_equal(step[mine], ev[1:])           # k_{l+1}: ends the interval
            assert np.array_equal(s[mine], np.diff(ev))
            close(b[mine], bound.s(ev[1:]))
        close(num(t["t"])[rows], step * p.h)
        star = num(t["s_star"])[rows]
        if bound.s_star is None:
            assert np.isnan(star).all()
        else:
            close(star, np.full(star.size, bound.s_star))
        assert np.all(s > b)                                     # Theorem 3 holds
    assert (scen == "paper-example-3").sum() == 64               # the events of Example 3


# ---------------------------------------------------------------------------------- swarm
@pytest.fixture(scope="module")
def swarm_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """Example 3 in process, in virtual time, with follower 1's broadcasts 2.5 steps late (by
    key, not by a count of all publications: their order at one instant is no contract)."""
    _, p = open_problem("paper-example-3")
    count = [0]

    def delay(key: str, payload: bytes) -> float:
        count[0] += 1
        return 2.5e-3 if key.endswith("/obs/1/eta") else 20e-6 * (1 + count[0] % 7)

    out = tmp_path_factory.mktemp("swarm") / "run"
    run = run_in_process(p.with_steps(1200), RunConfig(ready_timeout=5.0), out=out, delay=delay)
    rep, bound = build_report(run)
    write_run_files(run, rep, bound)
    report = rep.to_json()
    return out, report


def test_broadcasts_are_the_traces(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                   swarm_run: tuple[Path, dict]) -> None:
    run_dir, report = swarm_run
    out = plot(capsys, "broadcasts", str(run_dir), "--out", str(tmp_path / "b"))
    t = read_csv(out["files"]["csv"])
    traces = RunDirectory(run_dir).load_traces()
    k = num(t["step"])
    assert np.array_equal(k, np.arange(1201))
    for i in range(1, 5):
        tx = traces[i]["tx_step"]
        assert np.array_equal(num(t[f"f{i}"]), [np.sum(tx <= j) for j in range(1201)])
    assert np.array_equal(num(t["periodic"]), 4 * (k + 1))
    b = report["broadcasts"]
    assert num(t["event_total"])[-1] == b["sent"] + b["initial"]


def test_latency_and_misses_are_the_traces(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                           swarm_run: tuple[Path, dict]) -> None:
    run_dir, report = swarm_run
    out = plot(capsys, "latency", str(run_dir), "--out", str(tmp_path / "l"))
    t = read_csv(out["files"]["csv"])
    q = np.array(t["quantity"])
    traces = RunDirectory(run_dir).load_traces()
    lat = np.concatenate([(traces[i]["rx_recv_ns"] - traces[i]["rx_send_ns"]) / 1e3
                          for i in range(1, 5)])
    close(num(t["value"])[q == "latency_us"], lat)
    lu = report["latency_us"]
    close(num(t["value"])[q == "latency_p50_us"], [lu["p50"]])
    close(num(t["value"])[q == "latency_p99_us"], [lu["p99"]])
    misses = num(t["value"])[(q == "late_events") | (q == "late_samples")]
    assert misses.sum() == report["deadline_misses"] > 0
    ticks = num(t["value"])[q == "tick_late_us"]
    assert ticks.size == sum(int(np.sum(tr["tick_late_ns"] >= 0)) for tr in traces.values())


# ---------------------------------------------------------------------------------- bad input
def _bad_cases(tmp: Path) -> dict[str, list[str]]:
    half = tmp / "half-run"
    (half / "agents").mkdir(parents=True)
    _, p = open_problem("paper-example-3")
    RunDirectory(half).create(p, None)                           # a plan but no traces
    return {
        "missing run directory": ["latency", str(tmp / "nope")],
        "scenario name for a run-dir figure": ["broadcasts", "paper-example-3"],
        "scenario file for a run-dir figure": ["latency", str(LIBRARY / "paper-example-3.toml")],
        "run directory without traces": ["broadcasts", str(half)],
        "unknown scenario": ["errors", "paper-example-9"],
        "empty h range": ["map", "paper-example-1", "--h0", "0.3", "--h1", "0.1"],
    }


def test_bad_input_exits_2_with_one_line(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    for what, argv in _bad_cases(tmp_path).items():
        assert main(["plot", *argv]) == 2, what
        cap = capsys.readouterr()
        assert cap.out == "", what
        lines = cap.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("etswarm: error: "), (what, cap.err)
        assert "Traceback" not in cap.err
    assert not list(tmp_path.glob("*.png"))
    shutil.rmtree(tmp_path / "half-run")


def test_docs_figures_exist_and_their_commands_name_real_files() -> None:
    docs = Path(__file__).resolve().parents[2] / "docs"
    text = (docs / "figures.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(images) >= 12
    for rel in images:
        png = docs / rel
        assert png.is_file(), png
        assert png.with_suffix(".svg").is_file(), png
        assert png.read_bytes()[:8] == PNG_SIGNATURE
    for line in text.splitlines():
        if line.startswith("$E plot") and "--out docs/figures/" in line:
            stem = line.split("--out ")[1].split()[0]
            assert (docs.parent / f"{stem}.png").is_file(), stem


# ---------------------------------------------------------------------------------- places
def test_without_out_figures_go_to_figures_and_every_path_is_printed(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
        ) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["plot", "rho", "paper-example-1"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [f"figures/paper-example-1-rho.{x}" for x in ("png", "svg", "csv")]
    assert all((tmp_path / p).is_file() for p in printed)
    assert [p.name for p in tmp_path.iterdir()] == ["figures"]   # nothing loose in the cwd


@pytest.mark.parametrize("out, stem", [("s4.png", "s4"), ("s4.SVG", "s4"), ("s4.csv", "s4"),
                                       ("run.v2", "run.v2"), ("d/.png", "d/.png")])
def test_out_given_as_a_file_name_is_its_stem(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              out: str, stem: str) -> None:
    """``--out s4.png`` writes ``s4.png``, ``s4.svg``, ``s4.csv`` (it wrote ``s4.png.png``); a
    prefix with another dot keeps it; a bare ``.png`` is a name, not an ending."""
    monkeypatch.chdir(tmp_path)
    assert main(["plot", "rho", "paper-example-1", "--out", out]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [f"{stem}.{x}" for x in ("png", "svg", "csv")]
    assert all((tmp_path / p).is_file() for p in printed)


def test_without_out_a_runs_figures_go_into_its_directory(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        swarm_run: tuple[Path, dict]) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(swarm_run[0], run_dir)
    monkeypatch.chdir(tmp_path)
    for fig in ("broadcasts", "latency"):
        assert main(["plot", fig, str(run_dir)]) == 0
        printed = capsys.readouterr().out.split()
        assert printed == [str(run_dir / f"{fig}.{x}") for x in ("png", "svg", "csv")]
        assert all(Path(p).is_file() for p in printed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    RunDirectory(run_dir).check_free(overwrite=True)     # 'run --overwrite' replaces them too


def test_plot_help_lists_every_figures_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for fig in ("map", "rho", "errors", "steps", "broadcasts", "latency"):
        assert f"etswarm plot {fig} [--out PREFIX]" in text
    for opt in ("--h0 H0", "--mu MU", "--steps STEPS", "--beta-steps K", "--mu-scale",
                "RUN_DIR", "plot FIGURE --help", "figures/<scenario>-<figure>"):
        assert opt in text, opt


def test_simulate_out_lists_the_files_it_wrote(capsys: pytest.CaptureFixture[str],
                                               tmp_path: Path) -> None:
    out = tmp_path / "sim"
    assert main(["simulate", "paper-example-3", "--steps", "300", "--out", str(out)]) == 0
    wrote = [ln.removeprefix("wrote ") for ln in capsys.readouterr().out.splitlines()
             if ln.startswith("wrote ")]
    assert sorted(wrote) == sorted(str(p) for p in out.iterdir())
    assert main(["simulate", "paper-example-3", "--steps", "300", "--out", str(out),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["files"] == wrote


def test_a_default_place_that_cannot_be_written_is_refused_before_the_work(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
        ) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "figures").write_text("a file where the folder would go")
    assert main(["plot", "map", "paper-example-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'figures/'" in err[0] and "--out" in err[0], err
