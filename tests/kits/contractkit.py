"""The contracts other tools parse: the key structure of every ``--json`` output and the names a
scenario file may use, recorded once from ``main`` and compared key by key
(``tests/scenarios/test_contracts.py``).

A *shape* is the JSON value with its leaves replaced by their kind (``"number"``, ``"string"``,
``"bool"``, ``"null"``); a list becomes ``[shape]`` with the shapes of its items merged (the union
of their keys), ``[]`` when it is empty. :func:`missing` lists what a recorded shape has and a
current one lacks: a key removed or renamed, a value whose kind changed (``null`` is compatible
with every kind: a value may be absent in one case). Keys added are allowed (extend, never drop).

Recording (once, from the code of ``main``; the file names the commit)::

    PYTHONPATH=TREE python tests/kits/contractkit.py COMMIT

where ``TREE`` holds ``etswarm/`` with ``protocol``, ``agents``, ``scenarios`` of that commit
linked in (as ``make lint`` builds ``build/typecheck``).
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
CONTRACTS = ROOT / "tests" / "scenarios" / "contracts"
JSON_OUTPUTS = CONTRACTS / "json_outputs.json"
SCENARIO_KEYS = CONTRACTS / "scenario_keys.json"

#: placeholders of the argv below: a fresh folder, a finished run directory (in process)
TMP, RUN = "{tmp}", "{run}"

#: case -> ``etswarm`` argv: the ``--json`` outputs of analyze, simulate and plot
CASES: dict[str, list[str]] = {
    "analyze": ["analyze", "paper-example-1", "--json"],
    "analyze-pathological": ["analyze", "paper-example-1", "--h", "0.05", "--json"],
    "analyze-example3": ["analyze", "paper-example-3", "--json"],
    "analyze-no-bound": ["analyze", "paper-example-3", "--no-bound", "--json"],
    "analyze-sweep": ["analyze", "paper-example-2", "--sweep", "0.001:0.06:500", "--json"],
    "analyze-sweep-example1": ["analyze", "paper-example-1", "--sweep", "0.01:0.1:200", "--json"],
    "simulate": ["simulate", "paper-example-3", "--json"],
    "simulate-forced": ["simulate", "paper-example-2-pathological", "--force", "--json"],
    "simulate-capped-beta": ["simulate", "paper-example-3", "--steps", "200", "--beta-steps",
                             "16", "--json"],
    "simulate-no-bound": ["simulate", "paper-example-3", "--steps", "500", "--no-bound",
                          "--json"],
    "simulate-faults": ["simulate", "paper-example-3", "--steps", "2000", "--drop", "0.2",
                        "--keepalive", "200", "--kill", "2@500:900", "--json"],
    # every figure prints the same object (plot.py: ``out.as_dict()``): one of a scenario, one
    # of a run directory (map, errors and steps take 2-6 s each to draw)
    "plot-rho": ["plot", "rho", "paper-example-2", "--out", f"{TMP}/rho", "--json"],
    "plot-latency": ["plot", "latency", RUN, "--out", f"{TMP}/latency", "--json"],
    # the replay's summary: recorded later than the others (it exited 2 until the replay was
    # fixed), from the main that fixed it; ``python tests/kits/contractkit.py COMMIT CASE``
    "watch-replay": ["watch", RUN, "--json"],
}


def shape(x: Any) -> Any:
    """The key structure of a JSON value (see the module's docstring)."""
    if isinstance(x, dict):
        return {str(k): shape(v) for k, v in x.items()}
    if isinstance(x, list):
        items = [shape(v) for v in x]
        if not items:
            return []
        out = items[0]
        for s in items[1:]:
            out = merge(out, s)
        return [out]
    if x is None:
        return "null"
    if isinstance(x, bool):
        return "bool"
    if isinstance(x, int | float):
        return "number"
    if isinstance(x, str):
        return "string"
    raise TypeError(f"not a JSON value: {type(x).__name__}")


def merge(a: Any, b: Any) -> Any:
    """The shape that has every key of ``a`` and of ``b``."""
    if a == "null":
        return b
    if b == "null":
        return a
    if isinstance(a, dict) and isinstance(b, dict):
        return {k: merge(a[k], b[k]) if k in a and k in b else a.get(k, b.get(k))
                for k in {**a, **b}}
    if isinstance(a, list) and isinstance(b, list):
        if not a or not b:
            return a or b
        return [merge(a[0], b[0])]
    return a if a == b else "mixed"


def missing(recorded: Any, current: Any, where: str = "") -> list[str]:
    """What ``recorded`` has that ``current`` lacks, as one line per path (``[]``: compatible)."""
    here = where or "(top)"
    if recorded == "null" or current == "null" or recorded == "mixed":
        return []
    if isinstance(recorded, dict):
        if not isinstance(current, dict):
            return [f"{here}: was an object, now {_kind(current)}"]
        out = []
        for k, v in recorded.items():
            path = f"{where}.{k}" if where else k
            if k not in current:
                out.append(f"{path}: removed (or renamed)")
            else:
                out += missing(v, current[k], path)
        return out
    if isinstance(recorded, list):
        if not isinstance(current, list):
            return [f"{here}: was a list, now {_kind(current)}"]
        if not recorded or not current:
            return []
        return missing(recorded[0], current[0], f"{where}[]")
    if recorded != current:
        return [f"{here}: was {recorded}, now {_kind(current)}"]
    return []


def _kind(s: Any) -> str:
    return "an object" if isinstance(s, dict) else "a list" if isinstance(s, list) else str(s)


def fill(argv: list[str], tmp: Path, run: Path) -> list[str]:
    return [a.replace(TMP, str(tmp)).replace(RUN, str(run)) for a in argv]


def json_of(argv: list[str]) -> Any:
    """``etswarm ARGV`` in this process: its one JSON object (exit code 0 asserted)."""
    from etswarm.scenarios.commands.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    assert code == 0, f"etswarm {' '.join(argv)}: exit {code}: {err.getvalue()[-2000:]}"
    return json.loads(out.getvalue())


# -- the scenario format ---------------------------------------------------------------------

def _models(annotation: Any) -> Iterator[type]:
    """The pydantic models inside a field's annotation (``X | None``, ``list[X]`` ...)."""
    from pydantic import BaseModel

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        yield annotation
        return
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is not None:
        for arg in typing.get_args(annotation):
            yield from _models(arg)


def model_keys(model: type, prefix: str = "") -> list[str]:
    """Every key a TOML file may write for ``model``, dotted (``trigger.agents[].sigma``), as
    the file spells it (a field's alias: ``faults.links[].from``)."""
    out = []
    for name, f in model.model_fields.items():  # type: ignore[attr-defined]
        key = f"{prefix}{f.alias or name}"
        out.append(key)
        listed = typing.get_origin(f.annotation) is list or any(
            typing.get_origin(a) is list for a in typing.get_args(f.annotation))
        for sub in _models(f.annotation):
            out += model_keys(sub, f"{key}[]." if listed else f"{key}.")
    return sorted(set(out))


def scenario_keys() -> list[str]:
    from etswarm.protocol.spec.scenario import Scenario

    return model_keys(Scenario)


def scenario_files() -> list[Path]:
    """The shipped library and the scenarios of docs/figures/."""
    return sorted((ROOT / "scenarios" / "library").glob("*.toml")) + sorted(
        (ROOT / "docs" / "figures").glob("*.toml"))


def record(commit: str) -> None:
    """Write the recorded shapes and scenario keys of the code on ``sys.path`` (see above)."""
    import tempfile

    from battery_kit import make_run_dir

    note = (f"recorded from the code of main at {commit} by tests/kits/contractkit.py; a key "
            "may be added, never removed or renamed")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        run = make_run_dir(tmp / "run")
        cases = {name: {"argv": argv, "shape": shape(json_of(fill(argv, tmp, run)))}
                 for name, argv in CASES.items()}
    CONTRACTS.mkdir(parents=True, exist_ok=True)
    JSON_OUTPUTS.write_text(json.dumps({"note": note, "commit": commit, "cases": cases},
                                       indent=1, sort_keys=True) + "\n")
    SCENARIO_KEYS.write_text(json.dumps({"note": note, "commit": commit,
                                         "keys": scenario_keys()}, indent=1) + "\n")


def record_case(commit: str, name: str) -> None:
    """Add (or write again) one case's shape, recorded from the code on ``sys.path``; the other
    cases keep theirs (the case names the commit it was recorded from)."""
    import tempfile

    from battery_kit import make_run_dir

    data = json.loads(JSON_OUTPUTS.read_text())
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        run = make_run_dir(tmp / "run")
        data["cases"][name] = {"argv": CASES[name], "commit": commit,
                               "shape": shape(json_of(fill(CASES[name], tmp, run)))}
    JSON_OUTPUTS.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    if len(sys.argv) > 2:
        record_case(sys.argv[1], sys.argv[2])
    else:
        record(sys.argv[1])
