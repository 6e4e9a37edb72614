"""Every command of the README's tour runs as written, from the checkout (issue 14), so the
README and the code cannot drift: the commands are read from README.md by
:mod:`tests.kits.readmekit` (the parser ``test_wheel.py`` uses for an installed wheel), the swarm
runs and the grid shortened to 300 steps (``run`` keeps ``--time-scale 5``). Each must exit 0
without a traceback; a ``--json`` command prints one JSON object, and a ``| jq -r .KEY`` its key
with the value the README's comment quotes (``"exact"``); every path a command says it wrote
exists. The swarm runs start their processes (``python -m etswarm run ...``, one at a time), the
other commands run in process, all in one folder of their own. About 35 s on 2 cores, two
thirds of it the grid's figures and the swarms' start."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from readmekit import TourCommand, tour
from swarmkit import stop_all

from etswarm.scenarios.commands.cli import main

pytestmark = pytest.mark.swarm

TOUR = tour()


@pytest.fixture(scope="module")
def place(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the tour runs: ``runs/``, ``figures/`` and ``map.png`` are made in it."""
    return tmp_path_factory.mktemp("tour")


def test_the_tour_is_read_from_the_readme() -> None:
    assert len(TOUR) >= 8
    assert {c.command for c in TOUR} >= {"analyze", "simulate", "run", "plot", "experiment"}
    assert sum(c.starts_swarm for c in TOUR) >= 1
    assert all(c.jq_key for c in TOUR if c.jq)
    grid = next(c for c in TOUR if c.command == "experiment")     # a command over two lines
    assert grid.argv.count("--vary") == 2 and "--out" in grid.argv


def _written(c: TourCommand, out: str) -> list[str]:
    """The paths a command printed as written: ``plot``'s lines, ``simulate``'s ``wrote``."""
    if c.command == "plot":
        return [ln for ln in out.splitlines() if ln.strip()]
    return [ln.removeprefix("wrote ") for ln in out.splitlines() if ln.startswith("wrote ")]


@pytest.mark.parametrize("c", TOUR, ids=[" ".join(c.argv) for c in TOUR])
def test_every_command_of_the_readme_tour(c: TourCommand, place: Path,
                                          capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    argv = c.short()
    if c.starts_swarm:              # agent processes: the command as a user starts it
        proc = subprocess.Popen([sys.executable, "-m", "etswarm", *argv], cwd=place,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:                        # one at a time: a swarm keeps its pace on 2 cores alone
            out, err = proc.communicate(timeout=120)
        finally:
            stop_all([proc])
        code = proc.returncode
    else:
        monkeypatch.chdir(place)
        code = main(argv)
        out, err = capsys.readouterr()
    assert code == 0, f"{c.line}: exit {code}\n{out[-2000:]}\n{err[-3000:]}"
    assert "Traceback" not in err
    if c.json:
        obj = json.loads(out)
        if c.jq_key:
            assert obj[c.jq_key] == c.expected, (c.line, obj.get(c.jq_key))
    for p in _written(c, out):
        assert (place / p).is_file(), f"{c.line}: said it wrote {p}"
    if c.command == "plot" or (c.command == "simulate" and "--out" in argv):
        assert _written(c, out), f"{c.line}: printed no path it wrote"
