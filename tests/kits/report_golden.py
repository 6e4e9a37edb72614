"""The swarm report's contract (issue 12): the runs whose ``--json`` report the golden files in
``tests/scenarios/golden/`` hold, and the comparison of a report with its golden file.

The golden files were written by ``python tests/kits/report_golden.py`` on the code of commit
00966ae (main, before the report became a typed object): they are the contract, never to be
regenerated to make a test pass. Extending the report (a new key) is allowed; renaming or
dropping a key, or changing a deterministic value, is not.

* ``inprocess-example3``: paper-example-3, 1200 steps, in process in virtual time, every message
  0.2 ms on the wire (none late);
* ``inprocess-late``: the same with 1.4 ms on the wire (messages late: the replay keys set);
* ``inprocess-faults``: 3000 steps with lost and delayed messages, a follower killed and
  restarted, one killed for good and a keepalive (``tests/agents/test_runtime_faults.py``'s plan);
* ``rebuilt-example3``: ``etswarm report DIR --json`` of the first run with its report.json
  removed (rebuilt from the agents' traces);
* ``cli-run``: ``etswarm run paper-example-3 --steps 1500 --time-scale 2 --json`` (real
  processes: only its keys are compared, its values are measured).

In the in-process runs (virtual time) every value is deterministic except those under
:data:`VOLATILE` (paths, ids, wall-clock timings).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from etswarm.protocol.faults import AgentKill, FaultPlan, LinkFault

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "scenarios" / "golden"
COMMIT = "00966ae"

#: key paths (``a.b``) whose values are not deterministic
VOLATILE = ("run.run_id", "run.run_dir", "run.timings_s", "wall_time_s")
#: keys whose structure depends on what happened (where the swarm first differed: an event, an
#: estimate, a final estimate), compared as keys only in a measured run
VARIANT = ("first_difference", "replay_first_difference")
#: deliberate changes of a value since the golden files, each with its reason: key path (a
#: regular expression) -> the value expected now, from the golden one
CHANGED: dict[str, tuple[Callable[[Any], Any], str]] = {
    r"per_follower\.\d+\.events": (
        lambda old: old - 1,
        "issue 14, one count everywhere: per_follower[].events counted the t0 event, every "
        "other 'events' does not (docs/conventions.md); events_with_t0 has the old count"),
}

FAULTS = FaultPlan(links=(LinkFault(drop=0.2, delay=(0, 2)), LinkFault(src=0, dst=2, drop=0.5)),
                   kills=(AgentKill(2, 1000, 1800), AgentKill(3, 2000)), seed=2)


def _as_json(report: Any) -> dict[str, Any]:
    """A report as ``--json`` prints it (a dict before the typed report, then the object)."""
    from etswarm.scenarios.results.jsonout import dumps

    to_json = getattr(report, "to_json", None)
    return json.loads(dumps(to_json() if to_json is not None else report))


def inprocess_report(out: Path, *, steps: int = 1200, delay_ms: float = 0.2,
                     faults: FaultPlan | None = None, keepalive: int | None = None
                     ) -> dict[str, Any]:
    """An in-process run's report (and its run directory written in ``out``)."""
    from swarmkit import example3_problem

    from etswarm.agents.runner.inprocess import run_in_process
    from etswarm.agents.runner.runner import RunConfig
    from etswarm.scenarios.report.build import build_report, write_run_files

    p = example3_problem(steps)
    if faults is not None:
        p = dataclasses.replace(p, faults=faults, keepalive=keepalive)
    run = run_in_process(p, RunConfig(ready_timeout=5.0, run_id="golden"), out=out,
                         delay=lambda k, b: delay_ms * 1e-3)
    report, bound = build_report(run)
    write_run_files(run, report, bound)
    return _as_json(report)


def rebuilt_report(run_dir: Path, copy: Path) -> dict[str, Any]:
    """``etswarm report COPY --json`` of a copy of ``run_dir`` without its report.json."""
    shutil.copytree(run_dir, copy)
    (copy / "report.json").unlink()
    out = subprocess.run([sys.executable, "-m", "etswarm", "report", str(copy), "--json"],
                         capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout)


def cli_run_report(out: Path) -> dict[str, Any]:
    """``etswarm run paper-example-3 --steps 1500 --time-scale 2 --json`` (real processes)."""
    r = subprocess.run([sys.executable, "-m", "etswarm", "run", "paper-example-3", "--steps",
                        "1500", "--time-scale", "2", "--json", "--out", str(out)],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode in (0, 1), r.stderr
    return json.loads(r.stdout)


CASES: dict[str, Callable[[Path], dict[str, Any]]] = {
    "inprocess-example3": lambda d: inprocess_report(d / "a"),
    "inprocess-late": lambda d: inprocess_report(d / "b", delay_ms=1.4),
    "inprocess-faults": lambda d: inprocess_report(d / "c", steps=3000, faults=FAULTS,
                                                   keepalive=150),
    "rebuilt-example3": lambda d: (inprocess_report(d / "r"), rebuilt_report(d / "r",
                                                                             d / "r2"))[1],
    "cli-run": lambda d: cli_run_report(d / "cli"),
}
#: the cases whose values (not only keys) are compared
DETERMINISTIC = ("inprocess-example3", "inprocess-late", "inprocess-faults", "rebuilt-example3")


def paths(x: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Every ``(key path, leaf value)`` of a JSON value (list indices as numbers)."""
    if isinstance(x, dict):
        if not x:
            yield prefix, {}
        for k, v in x.items():
            yield from paths(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(x, list):
        if not x:
            yield prefix, []
        for i, v in enumerate(x):
            yield from paths(v, f"{prefix}.{i}" if prefix else str(i))
    else:
        yield prefix, x


def volatile(path: str) -> bool:
    return any(path == v or path.startswith(v + ".") for v in VOLATILE)


def missing_keys(golden: dict[str, Any], new: dict[str, Any], *, measured: bool = False
                 ) -> list[str]:
    """The key paths of ``golden`` that ``new`` lacks (a list's elements compared by index; an
    empty dict or list in the golden file is a key, not a structure). ``measured``: the runs
    differ in what happened (a real run), so a path counts as present where ``new`` has a
    ``null`` or a list on the way to it (e.g. no ``first_difference``, fewer incidents)."""
    have = dict(paths(new))
    prefixes = {p.rsplit(".", k)[0] for p in have for k in range(p.count(".") + 1)}

    def present(p: str) -> bool:
        if p in have or p in prefixes:
            return True
        if not measured:
            return False
        parts = p.split(".")
        if parts[0] in VARIANT and (parts[0] in have or parts[0] in prefixes):
            return True
        for k in range(1, len(parts)):
            head = ".".join(parts[:k])
            if head in have and have[head] in (None, []):
                return True
            if head in prefixes and parts[k].isdigit():
                return True      # a list shorter than the golden one
        return False

    return [p for p, _ in paths(golden) if not present(p)]


def expected(path: str, golden: Any) -> Any:
    """The value ``path`` should have now (:data:`CHANGED`)."""
    for pattern, (now, _) in CHANGED.items():
        if re.fullmatch(pattern, path):
            return now(golden)
    return golden


#: relative tolerance of a float against its golden value: the goldens were recorded on another
#: machine, and OpenBLAS picks its kernels by CPU (and numpy/scipy versions change summation
#: orders), so the last bit or two of a computed float differ (seen: gamma 0.999427051078658 on
#: the recording machine, 0.9994270510786569 here, from the same commit). Counts, steps, ids and
#: words compare exactly; no printed digit can move within this tolerance.
FLOAT_RTOL = 1e-9


def same_value(a: Any, b: Any) -> bool:
    """``a == b``; floats (not ints, not bools) within :data:`FLOAT_RTOL`."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or math.isclose(a, b, rel_tol=FLOAT_RTOL, abs_tol=1e-300)
    return bool(a == b)


def changed_values(golden: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The key paths whose value differs from the expected one (except :data:`VOLATILE`),
    each with both values (floats: beyond :data:`FLOAT_RTOL`)."""
    mine = dict(paths(new))
    return [f"{p}: {expected(p, v)!r} -> {mine[p]!r}" for p, v in paths(golden)
            if not volatile(p) and p in mine and not same_value(mine[p], expected(p, v))]


def main() -> None:
    import tempfile

    sys.path.insert(0, str(Path(__file__).parent))
    GOLDEN.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, case in CASES.items():
            report = case(Path(tmp))
            (GOLDEN / f"report-{name}.json").write_text(json.dumps(report, indent=1) + "\n")
            print(f"wrote {GOLDEN / f'report-{name}.json'}")


if __name__ == "__main__":
    main()
