"""Figures at scale (issue 14): every figure of a swarm (``report.png`` and ``simulate
--plot``, ``plot broadcasts``, ``plot latency``, ``plot steps``, ``plot errors``) drawn at 4
and 200 followers (``plot broadcasts`` at 1000 too, ``steps`` and ``errors`` with panels of
both sizes) with every warning an error, legends of at most a dozen entries, every artist
inside the figure and no title, label or legend over another (:mod:`tests.kits.figurekit`); a
periodic scenario's ``plot steps`` says in words that every step is an event and Theorem 3
does not apply."""

from __future__ import annotations

import figurekit as fk
import matplotlib.pyplot as plt
import numpy as np
import pytest

from etswarm.protocol.sim.simulator import simulate
from etswarm.scenarios.library import open_problem
from etswarm.scenarios.plots.sim import (
    draw_errors,
    draw_steps,
    error_panel,
    every_step,
    steps_panel,
)
from etswarm.scenarios.plots.style import paper_style
from etswarm.scenarios.plots.summary import draw_simulation
from etswarm.scenarios.plots.swarm import (
    broadcast_data,
    draw_broadcasts,
    draw_latency,
    latency_data,
)


@pytest.fixture(scope="module", params=[4, 200])
def swarm(request: pytest.FixtureRequest) -> tuple:
    p, res = fk.simulated(request.param, steps=600 if request.param > 4 else 3000)
    return p, res, fk.swarm_record(p, res)


def _checked(make) -> None:
    with paper_style():
        fig = make()
        try:
            fk.check_figure(fig)
        finally:
            plt.close(fig)


def test_report_and_simulate_figure(swarm: tuple) -> None:
    p, res, _ = swarm
    _checked(lambda: draw_simulation(**fk.simulation_args(p, res)))


def test_broadcasts(swarm: tuple) -> None:
    _checked(lambda: draw_broadcasts(broadcast_data(swarm[2])))


def test_latency(swarm: tuple) -> None:
    _checked(lambda: draw_latency(latency_data(swarm[2])))


def test_latency_of_20_followers_labels_no_bar_over_another() -> None:
    p, res = fk.simulated(20, steps=600)
    _checked(lambda: draw_latency(latency_data(fk.swarm_record(p, res))))


def test_steps(swarm: tuple) -> None:
    _checked(lambda: draw_steps([steps_panel(swarm[0])]))


def test_errors(swarm: tuple) -> None:
    _checked(lambda: draw_errors([error_panel(swarm[0])]))


def test_steps_and_errors_of_swarms_of_different_sizes() -> None:
    """A panel of 4 followers (markers, a legend) beside one of 200 (colours, its own bar)."""
    ps = [fk.problem(4, 2000), fk.problem(200, 300)]
    _checked(lambda: draw_steps([steps_panel(p) for p in ps]))
    _checked(lambda: draw_errors([error_panel(p) for p in ps]))


def test_broadcasts_of_1000_followers() -> None:
    p, res = fk.simulated(1000, steps=200)
    _checked(lambda: draw_broadcasts(broadcast_data(fk.swarm_record(p, res))))


def test_the_checks_see_a_clipped_title_and_a_long_legend() -> None:
    """The checks themselves: a title wider than the figure, a legend of 20 entries."""
    with paper_style():
        fig, ax = plt.subplots(figsize=(3.5, 3), layout="constrained")
        for i in range(20):
            ax.plot([0, 1], [i, i], label=f"follower {i + 1}")
        ax.legend()
        ax.set_title("a title far too long for one column " * 3)
        fk.draw_strictly(fig)
        assert len(fk.outside(fig)) >= 1
        with pytest.raises(AssertionError, match="legend of 20 entries"):
            fk.check_figure(fig)
        plt.close(fig)


def test_steps_of_a_periodic_scenario_say_every_step_is_an_event() -> None:
    panel = steps_panel(open_problem("paper-example-1", steps=300)[1])
    assert every_step(panel) and panel.curve is None
    with paper_style():
        fig = draw_steps([panel])
        fk.check_figure(fig)
        words = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
        lines = [ln for ax in fig.axes for ln in ax.get_lines()
                 if np.asarray(ln.get_ydata()).size]
        plt.close(fig)
    assert "every step is an event" in words and "Theorem 3 does not apply" in words
    assert lines == []                                   # no line of ones


def test_simulate_figure_of_a_periodic_scenario_says_every_step_is_an_event() -> None:
    p = open_problem("paper-example-1", steps=300)[1]
    res = simulate(p)
    with paper_style():
        fig = draw_simulation(**fk.simulation_args(p, res))
        fk.check_figure(fig)
        words = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
        plt.close(fig)
    assert "every step is an event" in words and "Theorem 3 does not apply" in words
