"""This checkout's bench beside an older commit's, on this machine in one run, with a ratio per
measure: ``make bench-vs [REF=commit]``, or
``python -m benchmarks.versus [--ref COMMIT] [NAME ...]``.

The reference tree is the commit's files (``git archive``) in ``build/bench-ref/<commit>/``, with a
virtualenv of its own made by its own ``make venv`` (its pyproject, its editable install); it is
made once and kept. Module by module (the modules of both trees, or those whose name contains a
``NAME``), the two trees take turns, the reference first on every other module, so that a slow
minute of the machine falls on both sides alike. Each module runs in a child of its tree's
virtualenv (a small driver calls its ``run()`` and prints the rows as JSON, whatever an older
``benchmarks/__main__.py`` can print): a module that fails or hangs (``--timeout``, 900 s) costs
that module on that side only, and is shown as failed with the last line of its error.

Rows are matched by module and name; a row of one side only is shown with a dash on the other.
The ratio is this checkout's value over the reference's. A time, a CPU time, a memory or a share
of misses is better lower, a rate (``/s``) higher; a ratio worse than 1.25 on such a unit is
flagged ``LOSS``, a better one ``gain`` (the run-to-run noise of the swarm rows on 2 cores is
about 20 %: one run cannot call a smaller difference). Counts, flags and differences (a "ready
time of A minus B" can be 0 or negative) are shown without a verdict.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: the landed code before issue 12 (wings, typed report, ...): the default reference
DEFAULT_REF = "a63c138"
LOWER_IS_BETTER = {"us", "µs", "ms", "s", "%", "% of a core", "MiB", "MB", "GiB", "µs/msg"}
HIGHER_IS_BETTER = {"/s", "msg/s", "points/s"}
FLAG = 1.25


#: one module's ``run()`` in a tree, its rows as JSON (numpy scalars as numbers) after a marker:
#: the same driver for both trees, whatever an older ``benchmarks/__main__.py`` can print
_DRIVER = """import importlib, json, sys
sys.path.insert(0, ".")
rows = importlib.import_module("benchmarks." + sys.argv[1]).run()
plain = lambda o: o.item() if hasattr(o, "item") else str(o)
print("\\n@@rows@@" + json.dumps(rows, default=plain))
"""


def reference_tree(ref: str) -> Path:
    """The files of commit ``ref`` with their own virtualenv (made once, then reused)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", f"{ref}^{{commit}}"],
                         capture_output=True, text=True, check=True).stdout.strip()
    tree = ROOT / "build" / "bench-ref" / sha
    if not (tree / ".venv" / ".installed").exists():
        tree.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile() as tar:
            subprocess.run(["git", "-C", str(ROOT), "archive", sha], stdout=tar, check=True)
            tar.seek(0)
            with tarfile.open(fileobj=tar) as t:
                t.extractall(tree, filter="data")
        print(f"reference {ref} ({sha}): making its virtualenv in {tree}", flush=True)
        subprocess.run(["make", "-C", str(tree), "venv"], check=True, stdout=subprocess.DEVNULL)
    return tree


def modules(tree: Path) -> list[str]:
    return sorted(p.stem for p in (tree / "benchmarks").glob("bench_*.py"))


def run_module(tree: Path, name: str, timeout: float) -> tuple[list[dict[str, Any]], str | None]:
    """One module's rows in ``tree`` (its own virtualenv), or no rows and why."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    env.pop("PYTHONPATH", None)
    try:
        p = subprocess.run([str(tree / ".venv" / "bin" / "python"), "-c", _DRIVER, name],
                           cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return [], f"no end within {timeout:g} s"
    if p.returncode != 0:
        return [], (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1][:200]
    try:
        rows = json.loads(p.stdout.rpartition("@@rows@@")[2])
    except ValueError:
        return [], "printed no JSON rows"
    return rows, None


def verdict(unit: str, ratio: float | None) -> str:
    if ratio is None:
        return ""
    worse = ratio if unit in LOWER_IS_BETTER else 1 / ratio if unit in HIGHER_IS_BETTER else None
    if worse is None:
        return ""
    return "LOSS" if worse > FLAG else "gain" if worse < 1 / FLAG else ""


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return f"{'-' if v is None else str(v):>11}"
    return f"{v:>11.4g}" if isinstance(v, (int, float)) else f"{str(v)[:11]:>11}"


def compare(name: str, ref_rows: list[dict], new_rows: list[dict]) -> list[dict[str, Any]]:
    """One line per measure of either side, matched by name, with the ratio new / ref."""
    ref = {r["name"]: r for r in ref_rows}
    new = {r["name"]: r for r in new_rows}
    lines = []
    for key in [*new, *(k for k in ref if k not in new)]:
        a, b = ref.get(key, {}), new.get(key, {})
        va, vb = a.get("value"), b.get("value")
        unit = b.get("unit", a.get("unit", ""))
        ratio = None
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (va, vb)) \
                and va:
            ratio = vb / va
        # a difference (ready time of A minus B) can be 0 or negative: a ratio, no verdict
        judged = ratio if ratio is not None and va > 0 and vb > 0 else None
        lines.append({"module": name, "name": key, "unit": unit, "ref": va, "new": vb,
                      "ratio": ratio, "verdict": verdict(unit, judged)})
    return lines


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.versus", description=__doc__)
    ap.add_argument("names", nargs="*", help="only modules whose name contains one of these")
    ap.add_argument("--ref", default=DEFAULT_REF, help=f"the older commit (default {DEFAULT_REF})")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per module and side")
    ap.add_argument("--json", action="store_true", help="print the lines as JSON at the end")
    args = ap.parse_args(argv)
    tree = reference_tree(args.ref)
    names = sorted(set(modules(ROOT)) | set(modules(tree)))
    names = [n for n in names if not args.names or any(w in n for w in args.names)]
    print(f"{'':4}  {'module':<18} {'measure':<64} {'ref':>11} {'this':>11} {'ratio':>6} unit")
    out: list[dict[str, Any]] = []
    from benchmarks.__main__ import machine_speed
    probe = machine_speed()
    print(f"      {'probe':<18} {probe['name']:<64} {probe['value']:>11.4g} ms", flush=True)
    for k, name in enumerate(names):
        sides = [("ref", tree), ("new", ROOT)]
        got: dict[str, tuple[list[dict], str | None]] = {}
        t0 = time.perf_counter()
        for side, where in sides if k % 2 == 0 else sides[::-1]:
            here = name in modules(where)
            got[side] = run_module(where, name, args.timeout) if here else ([], "no such module")
        for line in compare(name, got["ref"][0], got["new"][0]):
            out.append(line)
            ratio = f"{line['ratio']:>6.2f}" if line["ratio"] is not None else f"{'-':>6}"
            print(f"{line['verdict']:<4}  {name:<18} {line['name']:<64} {_fmt(line['ref'])}"
                  f" {_fmt(line['new'])} {ratio} {line['unit']}", flush=True)
        for side in ("ref", "new"):
            if got[side][1] and got[side][1] != "no such module":
                print(f"FAIL  {name:<18} {side}: {got[side][1]}", flush=True)
        print(f"      {name} took {time.perf_counter() - t0:.0f} s (both sides)", flush=True)
    probe = machine_speed()
    print(f"      {'probe':<18} {'same, at the end':<64} {probe['value']:>11.4g} ms", flush=True)
    losses = [ln for ln in out if ln["verdict"] == "LOSS"]
    print(f"{len(out)} measures, {sum(ln['ratio'] is not None for ln in out)} compared, "
          f"{len(losses)} worse than x{FLAG} (LOSS), "
          f"{sum(ln['verdict'] == 'gain' for ln in out)} better than x{1 / FLAG:.2f} (gain)")
    if args.json:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
