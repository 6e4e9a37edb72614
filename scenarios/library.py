"""The scenario library shipped in ``scenarios/library/``, and name resolution for the CLI."""

from __future__ import annotations

import re
from pathlib import Path

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec import Scenario, load_scenario

__all__ = ["LIBRARY", "library_names", "resolve_scenario", "open_scenario", "open_problem"]

LIBRARY = Path(__file__).resolve().parent / "library"


def library_names() -> list[str]:
    return sorted(p.stem for p in LIBRARY.glob("*.toml"))


def resolve_scenario(arg: str) -> Path:
    """A path to a TOML file, or the name of a library scenario (``paper-example-3``)."""
    p = Path(arg)
    if p.is_file():
        return p
    lib = LIBRARY / f"{arg.removesuffix('.toml')}.toml"
    if lib.is_file():
        return lib
    raise SpecError(f"no such file, and no library scenario of that name; library: "
                    f"{', '.join(library_names())}", source=arg)


def open_scenario(arg: str) -> Scenario:
    """The validated scenario of a file or library name."""
    return load_scenario(resolve_scenario(arg))


def open_problem(arg: str, *, h: float | None = None, mu: float | None = None,
                 steps: int | None = None, keepalive: int | None = None,
                 faults: dict[str, object] | None = None) -> tuple[Scenario, Problem]:
    """The scenario (overrides applied; ``faults`` merged into its ``[faults]``) and its
    :class:`~etswarm.protocol.problem.Problem`."""
    base = open_scenario(arg)
    try:
        sc = base.with_overrides(h=h, mu=mu, steps=steps, keepalive=keepalive, faults=faults)
    except SpecError as exc:
        raise _option_error(exc, base, faults) from None
    return sc, Problem.from_scenario(sc)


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
