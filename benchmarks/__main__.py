"""Run every ``benchmarks/bench_*.py`` module's ``run()`` and print its rows.

Each ``run()`` returns a list of dicts with at least ``name``, ``value``, ``unit``, and optionally
``target`` (a human-readable goal) and ``ok`` (bool). ``python -m benchmarks [NAME ...]`` runs only
modules whose name contains one of the given substrings. ``--json`` prints all rows as JSON.

A module that fails (an exception, e.g. a swarm that never became ready) becomes one failed row
with its error, and the bench goes on with the next module: one failure never costs the run.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
import time
import traceback

import benchmarks


def machine_speed() -> dict:
    """A fixed pure-Python loop (best of 5): how fast this machine is right now. A shared VM's
    speed varies (here up to 2x between runs an hour apart, with nothing else running in it),
    so a bench's figures are read beside it."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        acc = 0
        for i in range(300_000):
            acc += i * i % 7
        best = min(best, time.perf_counter() - t0)
    return {"name": "machine speed probe: a fixed pure-Python loop (best of 5)",
            "value": 1e3 * best, "unit": "ms", "module": "probe"}


def main(argv: list[str]) -> int:
    as_json = "--json" in argv
    wanted = [a for a in argv if not a.startswith("--")]
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__)
                   if m.name.startswith("bench_"))
    names = [n for n in names if not wanted or any(w in n for w in wanted)]
    rows: list[dict] = [machine_speed()]
    failed = 0
    if not as_json:
        print(f"      {'probe':<24} {rows[0]['name']:<52} {rows[0]['value']:>12.4g} ms",
              flush=True)
    for name in names:
        t0 = time.perf_counter()
        try:
            out = importlib.import_module(f"benchmarks.{name}").run()
        except Exception as exc:      # a failed row; the next module runs (KeyboardInterrupt ends)
            last = traceback.format_exception_only(type(exc), exc)[-1].strip()
            out = [{"name": "the module failed", "value": None, "unit": "", "ok": False,
                    "error": last[:300]}]
        for r in out:
            r.setdefault("module", name)
            rows.append(r)
            if r.get("ok") is False:
                failed += 1
            if not as_json:
                ok = "FAIL" if r.get("error") else \
                    {True: "PASS", False: "MISS", None: "    "}[r.get("ok")]
                value = f"{r['value']:>12.4g}" if r.get("value") is not None else f"{'-':>12}"
                tgt = f"  (target: {r['target']})" if r.get("target") else ""
                tgt += f"  error: {r['error']}" if r.get("error") else ""
                print(f"{ok}  {name:<24} {r['name']:<52} {value} {r['unit']}{tgt}", flush=True)
        if not as_json:
            print(f"      {name} took {time.perf_counter() - t0:.1f} s", flush=True)
    end = machine_speed() | {"name": "machine speed probe at the end"}
    rows.append(end)
    if not as_json:
        print(f"      {'probe':<24} {end['name']:<52} {end['value']:>12.4g} ms", flush=True)
    if as_json:
        # numpy scalars (a count, a flag) as plain numbers
        print(json.dumps(rows, indent=2, default=lambda o: o.item() if hasattr(o, "item")
                         else str(o)))
    else:
        print(f"{len(rows)} measures, {failed} below target or failed")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
