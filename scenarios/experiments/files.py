"""Experiment files: a scenario and its grid in one small TOML file, and the library's.

``etswarm experiment NAME`` takes a scenario (file or library name) or an experiment file; the
library's experiments ship in ``scenarios/library/experiments/``::

    name = "example-3-alpha-sigma"
    description = "Example 3: the triggering rate over alpha and sigma"
    scenario = "paper-example-3"        # a library name, or a path relative to this file
    seeds = 1                           # optional
    vary = ["trigger.alpha=0.05:2:40", "trigger.sigma=log:0.25:4:5"]

``--vary`` on the command line adds axes to the file's (one for a field the file varies
replaces it) and ``--seeds`` replaces ``seeds``.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from etswarm.protocol.errors import SpecError
from etswarm.protocol.spec.scenario import Scenario
from etswarm.scenarios.library import LIBRARY, library_names, open_problem

__all__ = ["ExperimentFile", "EXPERIMENTS", "experiment_names", "open_experiment",
           "merge_vary"]

EXPERIMENTS = LIBRARY / "experiments"
_KEYS = {"name", "description", "scenario", "seeds", "vary"}


@dataclass(frozen=True)
class ExperimentFile:
    """A scenario with the ``vary`` items and seeds of an experiment file (none for a plain
    scenario)."""

    scenario: Scenario
    vary: tuple[str, ...] = ()
    seeds: int | None = None
    name: str | None = None


def experiment_names() -> list[str]:
    return sorted(p.stem for p in EXPERIMENTS.glob("*.toml"))


def _experiment_path(arg: str) -> Path | None:
    p = Path(arg)
    if p.is_file():
        try:
            if p.stat().st_size > 1 << 20:      # a scenario, or not ours: open_scenario says
                return None
            head = tomllib.loads(p.read_text(errors="replace"))
        except (tomllib.TOMLDecodeError, OSError):
            return None
        return p if "scenario" in head and "vary" in head else None
    lib = EXPERIMENTS / f"{arg.removesuffix('.toml')}.toml"
    if "/" not in arg and arg not in library_names() and lib.is_file():
        return lib
    return None


def open_experiment(arg: str) -> ExperimentFile:
    """A scenario (file or library name) or an experiment file (file or library name)."""
    path = _experiment_path(arg)
    if path is None:
        return ExperimentFile(open_problem(arg)[0])   # its problem builds (errors as simulate's)
    src = str(arg)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"TOML syntax error: {exc}; fix the syntax (docs/experiments.md)",
                        source=src) from None
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise SpecError(f"unknown key {unknown[0]!r}; an experiment file has "
                        f"{', '.join(sorted(_KEYS))}", source=src, field=unknown[0])
    vary, seeds = data.get("vary"), data.get("seeds", 1)
    if not isinstance(vary, list) or not all(isinstance(v, str) for v in vary):
        raise SpecError("must be a list of \"FIELD=SPEC\" strings, e.g. "
                        "[\"trigger.alpha=0.05:2:40\"]", source=src, field="vary")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise SpecError(f"must be an integer >= 1, got {seeds!r}", source=src, field="seeds")
    ref = data["scenario"]
    if not isinstance(ref, str):
        raise SpecError("must be a scenario file or library name", source=src, field="scenario")
    local = path.parent / ref
    sc = open_problem(str(local) if local.is_file() else ref)[0]
    return ExperimentFile(sc, tuple(vary), seeds, str(data.get("name") or path.stem))


def merge_vary(file_items: tuple[str, ...], cli_items: list[str]) -> list[str]:
    """The file's ``vary`` items with the command line's added (same field: replaced)."""
    def field(item: str) -> str:
        return item.split("=", 1)[0].strip()

    given = {field(i) for i in cli_items}
    return [i for i in file_items if field(i) not in given] + list(cli_items)
