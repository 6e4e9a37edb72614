"""``python -m etswarm`` is the ``etswarm`` command."""

from etswarm.scenarios.cli import entry

entry()
