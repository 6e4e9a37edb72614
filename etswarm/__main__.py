"""``python -m etswarm`` is the ``etswarm`` command."""

from etswarm.scenarios.commands.cli import entry

entry()
