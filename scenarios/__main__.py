"""``python -m scenarios`` is the ``etswarm`` command."""

from scenarios.cli import entry

entry()
