"""Test-wide settings: one BLAS thread per process (2 cores; many small matrices and agent
processes), set before numpy is first imported so that it also holds for child processes."""

import os
import sys
from pathlib import Path

import pytest

# the shared test kits (swarmkit, wirekit, importgraph, ...) are imported by their bare names
sys.path.insert(0, str(Path(__file__).resolve().parent / "kits"))

from etswarm.scenarios.commands.cli import BLAS_THREADS  # noqa: E402 - imports no numpy

for _var, _count in BLAS_THREADS.items():
    os.environ.setdefault(_var, _count)

# Zenoh's runtime pools with two app and two net workers, for this process and every process a
# test starts: with Zenoh's one, a declaration can hang for good while links open (an upstream
# bug, eclipse-zenoh/zenoh#2581; once in two loaded runs of the suite, in the mesh test). The
# suite checks what etswarm computes and records, not its real-time margins, which the second
# workers narrow (the bench measures etswarm's own default, Zenoh's; RUNTIME_WORKERS says why).
from etswarm.agents.transport.zenoh_config import RUNTIME_WORKERS  # noqa: E402

os.environ.setdefault("ZENOH_RUNTIME", RUNTIME_WORKERS)

# property tests are derandomized, so that a CI run is reproducible; explore with
# `pytest --hypothesis-seed=N` (or a profile of your own) when changing the code under test
from hypothesis import settings  # noqa: E402

settings.register_profile("etswarm", derandomize=True, deadline=None)
settings.load_profile("etswarm")

# two network namespaces for the two-host tests (tests/kits/netnskit.py; skipped unless root)
from netnskit import two_hosts  # noqa: E402, F401

BATTERIES = Path(__file__).resolve().parent / "batteries"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test of ``tests/batteries/`` is a ``battery`` (the markers: ``pyproject.toml``).

    For ``make test`` (one pytest-xdist pass, ``--dist loadgroup --no-loadscope-reorder``): the
    tests of one module that start processes (``swarm``) stay on one worker, so the swarm a module
    shares between its checks (a module fixture) is started once; and they run first, the
    ``slow`` ones at the head, so the long real-time runs overlap one another and the many short
    CPU-bound tests fill the end instead of waiting behind them."""
    for item in items:
        if BATTERIES in item.path.parents:
            item.add_marker(pytest.mark.battery)
        if item.get_closest_marker("swarm") is not None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
    items.sort(key=lambda item: (item.get_closest_marker("swarm") is None,
                                 item.get_closest_marker("slow") is None))
