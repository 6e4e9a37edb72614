"""The scenario library shipped in ``scenarios/library/``, and name resolution for the CLI."""

from __future__ import annotations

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
    sc = open_scenario(arg).with_overrides(h=h, mu=mu, steps=steps, keepalive=keepalive,
                                           faults=faults)
    return sc, Problem.from_scenario(sc)
