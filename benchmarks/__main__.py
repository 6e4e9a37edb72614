"""Run every ``benchmarks/bench_*.py`` module's ``run()`` and print its rows.

Each ``run()`` returns a list of dicts with at least ``name``, ``value``, ``unit``, and optionally
``target`` (a human-readable goal) and ``ok`` (bool). ``python -m benchmarks [NAME ...]`` runs only
modules whose name contains one of the given substrings. ``--json`` prints all rows as JSON.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
import time

import benchmarks


def main(argv: list[str]) -> int:
    as_json = "--json" in argv
    wanted = [a for a in argv if not a.startswith("--")]
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__)
                   if m.name.startswith("bench_"))
    names = [n for n in names if not wanted or any(w in n for w in wanted)]
    rows: list[dict] = []
    failed = 0
    for name in names:
        mod = importlib.import_module(f"benchmarks.{name}")
        t0 = time.perf_counter()
        out = mod.run()
        for r in out:
            r.setdefault("module", name)
            rows.append(r)
            if r.get("ok") is False:
                failed += 1
            if not as_json:
                ok = {True: "PASS", False: "MISS", None: "    "}[r.get("ok")]
                tgt = f"  (target: {r['target']})" if r.get("target") else ""
                print(f"{ok}  {name:<24} {r['name']:<52} {r['value']:>12.4g} {r['unit']}{tgt}",
                      flush=True)
        if not as_json:
            print(f"      {name} took {time.perf_counter() - t0:.1f} s", flush=True)
    if as_json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"{len(rows)} measures, {failed} below target")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
