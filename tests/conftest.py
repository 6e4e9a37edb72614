"""Test-wide settings: one BLAS thread per process (2 cores; many small matrices and agent
processes), set before numpy is first imported so that it also holds for child processes."""

import os
import sys
from pathlib import Path

import pytest

# the shared test kits (swarmkit, wirekit, importgraph, ...) are imported by their bare names
sys.path.insert(0, str(Path(__file__).resolve().parent / "kits"))

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# property tests are derandomized, so that a CI run is reproducible; explore with
# `pytest --hypothesis-seed=N` (or a profile of your own) when changing the code under test
from hypothesis import settings  # noqa: E402

settings.register_profile("etswarm", derandomize=True, deadline=None)
settings.load_profile("etswarm")

# two network namespaces for the two-host tests (tests/kits/netnskit.py; skipped unless root)
from netnskit import two_hosts  # noqa: E402, F401

BATTERIES = Path(__file__).resolve().parent / "batteries"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test of ``tests/batteries/`` is a ``battery`` (the markers: ``pyproject.toml``)."""
    for item in items:
        if BATTERIES in item.path.parents:
            item.add_marker(pytest.mark.battery)
