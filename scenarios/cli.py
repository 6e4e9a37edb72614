"""The ``etswarm`` command line: ``main(argv) -> int``, logic lives in the ``cmd_*`` modules.

Each command module exposes ``add_parser(subparsers)`` (which sets ``func``) and keeps its logic
in plain functions. Bad input (:class:`etswarm.protocol.errors.SpecError`) prints one line
naming the file, the field and the fix, and exits with code 2, never with a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from etswarm.protocol.errors import SpecError

__all__ = ["main", "entry", "COMMAND_MODULES"]

#: subcommand modules, in the order ``etswarm --help`` lists them
COMMAND_MODULES = [
    "etswarm.scenarios.cmd_analyze",
    "etswarm.scenarios.cmd_simulate",
    "etswarm.scenarios.cmd_plot",
    "etswarm.scenarios.cmd_run",
    "etswarm.scenarios.cmd_watch",
    "etswarm.scenarios.cmd_report",
    "etswarm.scenarios.cmd_agent",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="etswarm",
        description="Distributed mixed time- and event-triggered observers: analyse, simulate, "
                    "and run a swarm.", allow_abbrev=False)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed usage; exit code 2 on bad usage
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except SpecError as exc:
        print(f"etswarm: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("etswarm: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
