"""The ``etswarm`` command line: ``main(argv) -> int``, logic lives in the ``cmd_*`` modules.

Each command module exposes ``add_parser(subparsers)`` (which sets ``func``) and keeps its logic
in plain functions. Every error of the user's — a malformed command line, a bad scenario
(:class:`etswarm.protocol.errors.SpecError`), work that will not fit in memory or time
(:class:`etswarm.protocol.budget.BudgetError`) — ends in one line ``etswarm: error: ...`` on
stderr naming the file, the field as the user wrote it and the fix, and exit code 2, never a
traceback (a refusal of a pathological h adds one line per failing condition). No parser
accepts abbreviations (``run --h 0.5`` is ``--h``, never ``--help``). Ctrl-C ends a command
within a second with exit code 130 (:mod:`.interrupt`). ``docs/cli-errors.md`` lists the
refusals and their way out.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import re
import sys
from typing import Any, NoReturn

from etswarm.protocol.errors import SpecError

__all__ = ["main", "entry", "COMMAND_MODULES", "Parser", "UsageError", "build_parser",
           "SUPERVISED", "format_error", "zenoh_message"]

#: subcommand modules, in the order ``etswarm --help`` lists them
COMMAND_MODULES = [
    "etswarm.scenarios.commands.analyze",
    "etswarm.scenarios.commands.simulate",
    "etswarm.scenarios.commands.plot",
    "etswarm.scenarios.commands.experiment",
    "etswarm.scenarios.commands.run",
    "etswarm.scenarios.commands.watch",
    "etswarm.scenarios.commands.report",
    "etswarm.scenarios.commands.agent",
    "etswarm.scenarios.commands.host",
]
#: commands whose work runs in a forked child when started from the console (Ctrl-C at once)
SUPERVISED = frozenset({"analyze", "simulate", "plot", "report"})


class _Version(argparse.Action):
    """``--version``: print ``etswarm VERSION`` and exit (the metadata is read only then)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        from etswarm.scenarios.version import installed_version

        print(f"{parser.prog} {installed_version()}")
        parser.exit()


class UsageError(SpecError):
    """A malformed command line (the field is the option or argument as typed)."""


_ARG = re.compile(r"^argument (?P<field>[^:]+?): (?P<msg>.*)$", re.S)


def _field_name(field: str) -> str:
    """``-h/--help`` -> ``--help``; ``COMMAND`` stays."""
    return field.split("/")[-1]


class Parser(argparse.ArgumentParser):
    """``argparse`` without abbreviations, whose errors are one :class:`UsageError`, not a
    usage text and ``SystemExit``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        see = f"see '{self.prog} --help'"
        m = _ARG.match(message)
        if m is None:
            req = re.match(r"the following arguments are required: (.*)", message)
            if req:
                names = [_field_name(x.strip()) for x in req.group(1).split(",")]
                what = "a command" if names == ["COMMAND"] else " and ".join(names)
                raise UsageError(f"missing {what}; {see}", field=names[0])
            raise UsageError(f"{message}; {see}")
        field, msg = _field_name(m.group("field")), m.group("msg")
        if msg == "expected one argument":
            raise UsageError(f"expects a value, e.g. {field} VALUE; {see}", field=field)
        if msg.startswith("ignored explicit argument"):
            raise UsageError(f"takes no value ({msg}); write {field} alone", field=field)
        choice = re.match(r"invalid choice: '(.*)' \(choose from (.*)\)", msg, re.S)
        if choice:
            options = [c.strip().strip("'") for c in choice.group(2).split(",")]
            close = difflib.get_close_matches(choice.group(1), options, n=1)
            guess = f"did you mean {close[0]}? " if close else ""
            raise UsageError(f"{choice.group(1)!r} is not one of {', '.join(options)}; {guess}"
                             f"{see}", field=field)
        raise UsageError(f"{msg}; {see}" if "e.g." not in msg else msg, field=field)


#: command name -> its module (each module's parser is named after it)
_MODULE_OF = {m.rpartition(".")[2]: m for m in COMMAND_MODULES}


def build_parser(argv: list[str] | None = None) -> Parser:
    """The whole command line's parser; given ``argv`` whose first word names a command, only
    that command's module is imported (``analyze`` needs none of ``run``'s or ``plot``'s
    imports: 0.1 s of start-up), any other ``argv`` (``--help``, a typo) gets every command."""
    parser = Parser(
        prog="etswarm",
        description="Distributed mixed time- and event-triggered observers: analyse, simulate, "
                    "and run a swarm.")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    names = [_MODULE_OF[argv[0]]] if argv and argv[0] in _MODULE_OF else COMMAND_MODULES
    for name in names:
        importlib.import_module(name).add_parser(sub)
    return parser


def _chosen(parser: argparse.ArgumentParser, ns: argparse.Namespace) -> argparse.ArgumentParser:
    """The (sub)parser that read the command line (``etswarm plot map`` -> ``plot map``)."""
    p = parser
    for dest in ("command", "figure"):
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        name = getattr(ns, dest, None)
        if not subs or name is None or name not in subs[0].choices:
            break
        p = subs[0].choices[name]
    return p


def _unrecognized(parser: argparse.ArgumentParser, extras: list[str]) -> UsageError:
    """One error for what the chosen (sub)parser did not recognise, with the closest option."""
    see = f"see '{parser.prog} --help'"
    options = sorted(s for s in parser._option_string_actions if s.startswith("--"))
    first = extras[0]
    if first.startswith("-") and len(first) > 1:
        name = first.split("=", 1)[0]
        close = difflib.get_close_matches(name, options, n=1, cutoff=0.6)
        guess = f"did you mean {close[0]}? " if close else ""
        return UsageError(f"unknown option for '{parser.prog}'; {guess}{see}", field=name)
    return UsageError(f"unexpected argument {first!r} ('{parser.prog}' takes no more "
                      f"arguments); {see}", field=first)


def format_error(exc: SpecError) -> str:
    """The text printed for ``exc``: ``etswarm: error: ...`` (one line), then one indented
    line per detail of a refusal (``exc.details``)."""
    head = " ".join(str(exc).split("\n"))
    lines = [f"etswarm: error: {head}"]
    lines += [f"  {d}" for d in getattr(exc, "details", ())]
    return "\n".join(lines)


def _dispatch(args: argparse.Namespace) -> int:
    """Run the chosen command; the user's errors become one line and exit code 2."""
    try:
        return int(args.func(args) or 0)
    except SpecError as exc:
        print(format_error(exc), file=sys.stderr)
        return 2
    except MemoryError:
        print("etswarm: error: out of memory; the estimate missed this case (please report "
              "it): give fewer steps, followers or sweep points", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:
        from etswarm.scenarios.commands.interrupt import (
            EXIT_INTERRUPTED,
            in_supervised_child,
            interrupted_line,
        )

        if in_supervised_child():   # stopped by the supervising parent, which says the line
            raise
        print(interrupted_line(exc), file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        zenoh = sys.modules.get("zenoh")   # Zenoh refused an endpoint (a port in use ...)
        if zenoh is None or not isinstance(exc, zenoh.ZError):
            raise
        print(f"etswarm: error: {zenoh_message(exc)}", file=sys.stderr)
        return 2


def zenoh_message(exc: Exception) -> str:
    """A Zenoh error in one line: its first sentence, without Rust source locations."""
    text = " ".join(str(exc).split())
    text = re.sub(r"\s*at /\S+\.rs:\d+\.?", "", text)
    text = re.sub(r"\[([^\]]*)\]", r"(\1)", text).strip()
    return (f"Zenoh: {text[:300]}; check --listen and --connect (a free port, an address of "
            "this host, a reachable peer)")


def main(argv: list[str] | None = None, *, supervise: bool = False) -> int:
    """Parse ``argv`` and run the command. ``supervise``: run the computing commands in a
    forked child (:mod:`.interrupt`), as the console entry point does. SIGINT (and, from the
    console, SIGTERM) at any moment: one line and exit code 130."""
    started: list[bool] = []
    try:
        return _main(argv, supervise, started)
    except KeyboardInterrupt as exc:     # while the commands are imported, or between steps
        from etswarm.scenarios.commands.interrupt import EXIT_INTERRUPTED, interrupted_line

        print(interrupted_line(exc) + ("" if started else " before the command started: "
                                       "nothing was done or written"), file=sys.stderr)
        return EXIT_INTERRUPTED


def _main(argv: list[str] | None, supervise: bool, started: list[bool]) -> int:
    parser = build_parser(sys.argv[1:] if argv is None else argv)
    try:
        args, extras = parser.parse_known_args(argv)
        if extras:
            raise _unrecognized(_chosen(parser, args), extras)
    except SpecError as exc:
        print(format_error(exc), file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help, --version: argparse printed it
        return int(exc.code or 0)
    from etswarm.scenarios.commands.interrupt import check_interrupted

    check_interrupted()      # a signal swallowed by a library while the commands were imported
    started.append(True)
    if supervise and args.command in SUPERVISED:
        from etswarm.scenarios.commands.interrupt import run_supervised

        return run_supervised(lambda: _dispatch(args))
    return _dispatch(args)


#: the BLAS thread counts of the command line unless the user's environment sets them: one.
#: etswarm's matrices are small or its work is many small products, where a second BLAS thread
#: only spins: ``etswarm analyze random-1000`` took 3.4-4.4 s of wall and 5.6-7.7 CPU-s with
#: OpenBLAS's default on 2 cores, 3.0 s and 2.9-3.0 CPU-s with one (the bench's setting, from
#: the Makefile). The agents the runner starts inherit it.
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def entry() -> None:
    """Console-script entry point: the BLAS thread counts (:data:`BLAS_THREADS`, before numpy is
    imported); SIGTERM raises like SIGINT from here on (:func:`~.interrupt.install_handlers`),
    so a signal at any moment ends in one line."""
    import os
    import signal

    from etswarm.scenarios.commands.interrupt import install_handlers

    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)
    install_handlers()
    code = main(supervise=True)
    # the work is done and said: a signal while the interpreter shuts down (Python would restore
    # the default actions, which end the process without a word) changes nothing
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    sys.exit(code)
