"""etswarm.protocol.spec: the scenario file format — its schema, one-line errors and TOML writer.

* :mod:`.scenario` — the :class:`Scenario` model, :func:`load_scenario`, :func:`parse_scenario`;
* :mod:`.sections` — the sections ``[system]``, ``[graph]``, ``[observer]``, ``[trigger]``, ...;
* :mod:`.faults` — the ``[faults]`` section;
* :mod:`.errors` — every validation error as one line: ``source: field: message``;
* :mod:`.toml_writer` — a scenario written back as TOML that reads back equal.

See ``docs/scenario-format.md``.
"""

from __future__ import annotations

from etswarm.protocol.lazy import lazy_exports

_EXPORTS = {"Scenario": ".scenario", "load_scenario": ".scenario", "parse_scenario": ".scenario"}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
