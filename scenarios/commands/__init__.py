"""etswarm.scenarios.commands: the ``etswarm`` command line, one module per command.

:mod:`.cli` dispatches; each command parses its arguments into options and makes one call;
:mod:`.argtypes`, :mod:`.fault_options` — shared options; :mod:`.interrupt` — Ctrl-C that
acts at once.
"""
