"""The scenario library shipped in ``scenarios/library/``, and name resolution for the CLI.

A ``SCENARIO`` argument is a TOML file or the name of a library scenario; errors name it as the
user wrote it (the library name, or the path) and, for a value that came from an option such as
``--h``, the option rather than the scenario's key.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping
from pathlib import Path

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import Scenario, load_scenario

__all__ = ["LIBRARY", "library_names", "resolve_scenario", "open_scenario", "open_problem",
           "CLI_NAMES", "API_NAMES"]

LIBRARY = Path(__file__).resolve().parent
#: scenario key -> the option that overrides it (``etswarm`` commands)
CLI_NAMES = {"observer.h": "--h", "observer.mu": "--mu", "run.steps": "--steps"}
#: scenario key -> the keyword that overrides it (``etswarm.load``)
API_NAMES = {"observer.h": "h", "observer.mu": "mu", "run.steps": "steps"}
#: fields of Problem.from_arrays -> scenario keys
_PROBLEM_FIELDS = {"h": "observer.h", "mu": "observer.mu", "steps": "run.steps", "S": "system.S",
                   "d": "observer.D", "v0": "initial.v", "eta0": "initial.eta"}


def library_names() -> list[str]:
    return sorted(p.stem for p in LIBRARY.glob("*.toml"))


def resolve_scenario(arg: str) -> Path:
    """A path to a TOML file, or the name of a library scenario (``paper-example-3``)."""
    if not arg or not arg.strip():
        raise SpecError("is empty; give a scenario TOML file or a library name such as "
                        "paper-example-3", field="SCENARIO")
    p = Path(arg)
    if p.is_file():
        return p
    if p.is_dir():
        hint = f"; this looks like a run directory: give {p / 'scenario.toml'}" \
            if (p / "scenario.toml").is_file() else ""
        raise SpecError(f"is a directory, not a scenario file; give a scenario TOML file or a "
                        f"library name{hint}", source=arg)
    if p.exists():
        raise SpecError("is not a regular file; give a scenario TOML file or a library name",
                        source=arg)
    if "\0" not in arg and "/" not in arg:
        lib = LIBRARY / f"{arg.removesuffix('.toml')}.toml"
        if lib.is_file():
            return lib
    close = difflib.get_close_matches(arg.removesuffix(".toml"), library_names(), n=1)
    guess = f"did you mean {close[0]}? " if close else ""
    raise SpecError(f"no such file, and no library scenario of that name; {guess}give a "
                    f"scenario TOML file or a library name: {', '.join(library_names())}",
                    source=arg)


def open_scenario(arg: str) -> Scenario:
    """The validated scenario of a file or library name (errors name ``arg``)."""
    path = resolve_scenario(arg)
    try:
        return load_scenario(path)
    except SpecError as exc:
        if exc.source == str(path):      # as the user wrote it (a library name, a path)
            raise type(exc)(exc.message, field=exc.field, source=arg) from None
        raise


def open_problem(arg: str, *, h: float | None = None, mu: float | None = None,
                 steps: int | None = None, keepalive: int | None = None,
                 faults: dict[str, object] | None = None, names: Mapping[str, str] = CLI_NAMES
                 ) -> tuple[Scenario, Problem]:
    """The scenario (overrides applied; ``faults`` merged into its ``[faults]``) and its
    :class:`~etswarm.protocol.problem.Problem`.

    An error caused by an override names it by ``names`` (``--h`` on the command line, ``h`` in
    the Python API; a fault from ``--kill`` names ``--kill``); errors of the problem's
    construction name the scenario's key.
    """
    given = {"observer.h": h, "observer.mu": mu, "run.steps": steps}
    base = sc = open_scenario(arg)

    def renamed(exc: SpecError) -> SpecError:
        field = _PROBLEM_FIELDS.get(exc.field or "", exc.field)
        if field in given and given[field] is not None:
            field = names.get(field, field)
        return type(exc)(exc.message, field=field, source=arg)

    try:
        sc = sc.with_overrides(h=h, mu=mu, steps=steps, keepalive=keepalive, faults=faults)
        return sc, Problem.from_scenario(sc)
    except SpecError as exc:
        if exc.source not in (None, sc.source):
            raise
        opt = _option_error(exc, base, faults)
        raise (opt if opt is not exc else renamed(exc)) from None


def _option_error(exc: SpecError, base: Scenario, faults: dict[str, object] | None
                  ) -> SpecError:
    """An error in a fault given on the command line names its option, not the merged
    ``[faults]`` entry (``faults.kills[2]`` -> ``--kill``)."""
    m = re.match(r"faults\.(links|kills)\[(\d+)\]", exc.field or "")
    if not faults or m is None:
        return exc
    own = base.faults
    n_own = len(getattr(own, m.group(1))) if own is not None else 0
    if int(m.group(2)) < n_own:
        return exc
    option = "--kill" if m.group(1) == "kills" else "--drop/--delay"
    return SpecError(exc.message, field=option)
