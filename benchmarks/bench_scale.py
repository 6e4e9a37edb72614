"""Large swarms through the theory: wall time and peak memory of whole ``etswarm`` processes.

Each command runs as its own process (``os.wait4`` gives its peak resident memory, forked
workers included): ``analyze`` and ``simulate`` of the library's ``random-1000`` (1000
followers, targets 1.5 s each: issue 16), ``simulate`` of 10^4 followers x 1000 steps on a
generated tree with random weights (the Theorem 1 check and Theorem 3's bound included; target
10 s, 2 GB), the same on a 10^4-follower random digraph with ``--force --no-bound`` (its Theorem
1 spectrum, one strongly connected block of 10^4, is refused at once without them), and that
refusal. The before/after rows time Theorem 3's constants on the dense path (the dense F, its
eigenvalues and beta scan, which every graph took before) and on the structured path, in one
process each, at N = 30, 60 and 100 (the dense path at N = 1000 did not finish in 120 s).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ETSWARM = [str(Path(sys.executable).parent / "etswarm")]

TREE = 'generate = "tree"\nbranching = 3\nweights = [0.5, 1.5]\nleader_links = 3'
RANDOM = 'generate = "random"\np = 0.0012\nleader_links = 20'

DENSE_VS_STRUCTURED = """
import sys, time
from etswarm.protocol import problem as pm
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.scenarios.results.analysis import theorem1_gains
pm.STRUCTURED_MIN_N = 10**9 if sys.argv[2] == "dense" else 1
sc = load_scenario(sys.argv[1])
p = Problem.from_scenario(sc)
p = Problem.from_scenario(sc, mu=0.9 * theorem1_gains(p.spectra, p.h, p.mu)[1]["mu_optimal"])
t0 = time.perf_counter()
b = theorem3_bound(p)
print(time.perf_counter() - t0, b.gamma, b.beta)
"""


#: a small parent for the measured command: it spawns the command (stdout, stderr to
#: /dev/null) in ``cwd``, waits, and prints its exit code and peak RSS (KiB). A child started
#: from this bench directly would report the bench's own high-water RSS: with fork, and also
#: with posix_spawn (vfork shares this process's memory until exec, whose peak the kernel then
#: keeps), so the command's parent is this small process instead
_WRAP = """import os, sys
os.chdir(sys.argv[1])
null = [(os.POSIX_SPAWN_OPEN, fd, os.devnull, os.O_WRONLY, 0) for fd in (1, 2)]
pid = os.posix_spawn(sys.argv[2], sys.argv[2:], os.environ, file_actions=null)
_, status, usage = os.wait4(pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


def _measure(argv: list[str], cwd: Path, timeout: float = 300.0) -> tuple[int, float, float]:
    """(exit code, wall seconds, peak RSS in MB) of one process (and its waited children)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-S", "-c", _WRAP, str(cwd), *argv],
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.communicate()
        return -9, time.perf_counter() - t0, math.nan
    wall = time.perf_counter() - t0
    code, kib = out.split()
    return int(code), wall, int(kib) / 1024.0


def _library_file(name: str, followers: int, d: Path) -> Path:
    text = (ROOT / "scenarios" / "library" / "random-200.toml").read_text()
    text = text.replace("followers = 200", f"followers = {followers}")
    text = text.replace("p = 0.03", f"p = {min(1.0, 3.0 * math.log(followers) / followers):.4f}")
    text = text.replace('name = "random-200"', f'name = "{name}"')
    out = d / f"{name}.toml"
    out.write_text(text)
    return out


def run() -> list[dict]:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "kits"))
    from swarmkit import generated_scenario_toml

    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for name, graph, mu in (("tree", TREE, 1.5), ("random", RANDOM, 0.5)):
            (d / f"{name}.toml").write_text(generated_scenario_toml(
                10_000, graph=graph, seed=1, steps=1000, mu=mu, name=f"{name}-10k"))
        cases = [
            ("analyze random-1000 (1000 followers)", ["analyze", "random-1000", "--json"],
             1.5, None),
            ("simulate random-1000 (1000 followers, 400 steps)",
             ["simulate", "random-1000", "--json"], 1.5, None),
            ("simulate 10^4 followers (tree) x 1000 steps", ["simulate", "tree.toml", "--json"],
             10.0, 2048.0),
            ("simulate 10^4 followers (random) x 1000 steps, --force --no-bound",
             ["simulate", "random.toml", "--json", "--force", "--no-bound"], 10.0, 2048.0),
            ("simulate 10^4 followers (random), refused: Theorem 1's 10^4 block",
             ["simulate", "random.toml", "--json"], 2.0, None),
        ]
        for name, argv, t_target, mb_target in cases:
            code, wall, mb = _measure([*ETSWARM, *argv], d)
            want = 2 if "refused" in name else 0
            rows.append({"name": f"{name}: wall", "value": wall, "unit": "s",
                         "target": f"< {t_target:g} s, exit {want}",
                         "ok": code == want and wall < t_target})
            rows.append({"name": f"{name}: peak RSS", "value": mb, "unit": "MB",
                         "target": f"< {mb_target:g} MB" if mb_target else None,
                         "ok": (mb < mb_target) if mb_target else None})
        for n in (30, 60, 100):
            f = _library_file(f"random-{n}", n, d)
            for path in ("dense", "structured"):
                out = subprocess.run([sys.executable, "-c", DENSE_VS_STRUCTURED, str(f), path],
                                     cwd=d, capture_output=True, text=True, timeout=600)
                sec, gamma, beta = (float(x) for x in out.stdout.split()) \
                    if out.returncode == 0 else (math.nan,) * 3
                rows.append({"name": f"Theorem 3 constants, N = {n}, {path} path "
                                     f"(gamma {gamma:.9f}, beta {beta:.4g})",
                             "value": sec, "unit": "s", "target": None, "ok": None})
    return rows
