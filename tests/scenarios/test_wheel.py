"""etswarm as users install it (issue 12): the wheel and the sdist built from this checkout, the
wheel installed into a fresh virtualenv (its dependencies from pip's cache, no editable install),
and every command of the README's tour, ``etswarm --version`` and the README's Python example run
from a folder outside the checkout.

An editable install maps whole folders and so hides a subpackage that a wheel leaves out (the
bug of issue 12: ``No module named 'etswarm.protocol.theory'``); here every module of
``etswarm/``, ``protocol/``, ``agents/`` and ``scenarios/`` and every library scenario must be in
the wheel, and the sdist must hold them too, with README.md and LICENSE. The wheel is built from
the sdist (``python -m build`` builds the sdist, then the wheel from the unpacked sdist), so a
file the sdist lacks cannot reach the wheel either. One build, one virtualenv, shared by every
check (a module fixture). The tour is read from README.md by ``tests/kits/readmekit.py``, so the
README and the code cannot drift: each command must exit 0 without a traceback, a ``--json``
command prints one JSON object (and a ``| jq -r .KEY`` its key with the value the README's
comment quotes), and every path a command says it wrote exists. Its two swarm runs and its grid
get ``--steps 300`` (the full runs take 35 s; ``tests/agents/test_swarm_example3.py`` runs the
full length from the checkout).
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import time
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from readmekit import TourCommand, python_example, tour

pytestmark = [pytest.mark.swarm, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
#: checkout folder -> its place in the installed package
LAYERS = {"etswarm": "etswarm", "protocol": "etswarm/protocol", "agents": "etswarm/agents",
          "scenarios": "etswarm/scenarios"}
#: not copied into the build folder: what a build or a test run leaves in a checkout
LEFT_BEHIND = (".git", ".venv", "build", "dist", "runs", "*.egg-info", "__pycache__", ".*_cache",
               ".hypothesis")
VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


@dataclass(frozen=True)
class Installed:
    """The built files, the fresh virtualenv's bin folder and a folder outside the checkout."""

    wheel: Path
    sdist: Path
    bin: Path
    outside: Path
    build_log: str

    def env(self) -> dict[str, str]:
        """A user's environment: nothing of the checkout on the path, the virtualenv's bin first;
        byte code written (the install compiled nothing: the first command compiles what it
        imports, once)."""
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONDONTWRITEBYTECODE")}
        env["PATH"] = f"{self.bin}{os.pathsep}{env.get('PATH', '')}"
        return env

    def run(self, argv: list[str], timeout: float = 120.0, **kw: str
            ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(argv, cwd=self.outside, env=self.env(), capture_output=True,
                              text=True, timeout=timeout, **kw)


def _timed(what: str, times: dict[str, float], argv: list[str], **kw) -> str:
    t0 = time.monotonic()
    r = subprocess.run(argv, capture_output=True, text=True, **kw)
    times[what] = time.monotonic() - t0
    assert r.returncode == 0, f"{what} failed ({' '.join(argv)}):\n{r.stdout[-3000:]}" \
                              f"\n{r.stderr[-3000:]}"
    return r.stdout + r.stderr


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    tmp = tmp_path_factory.mktemp("wheel")
    src, dist, venv, outside = tmp / "src", tmp / "dist", tmp / "venv", tmp / "outside"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*LEFT_BEHIND))
    times: dict[str, float] = {}
    # without build isolation: the backend of the dev extra (setuptools >= 77), no download
    log = _timed("build", times, [sys.executable, "-m", "build", "--no-isolation",
                                  "--outdir", str(dist), str(src)], timeout=300)
    _timed("venv", times, [sys.executable, "-m", "venv", "--without-pip", str(venv)], timeout=120)
    wheel, = dist.glob("etswarm-*.whl")
    sdist, = dist.glob("etswarm-*.tar.gz")
    # --no-compile: what the commands import is compiled when they first import it (a third of
    # the install's CPU time otherwise goes to byte-compiling all of scipy and matplotlib)
    _timed("install", times, [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"),
                              "install", "--quiet", "--no-compile", str(wheel)], timeout=600)
    outside.mkdir()
    print("wheel test set-up: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
    return Installed(wheel, sdist, venv / "bin", outside, log)


def _modules(folder: str) -> list[Path]:
    return sorted(p.relative_to(ROOT / folder) for p in (ROOT / folder).rglob("*.py")
                  if "__pycache__" not in p.parts)


def _library() -> list[str]:
    """The library's scenarios and experiment grids, as paths below it."""
    lib = ROOT / "scenarios" / "library"
    return sorted(p.relative_to(lib).as_posix() for p in lib.rglob("*.toml"))


def test_the_build_says_nothing_deprecated(installed: Installed) -> None:
    # nor warns: a folder of data that looks like a package ("Package would be ignored")
    for word in ("Deprecat", "BuildBackendWarning", "would be ignored"):
        assert word not in installed.build_log, installed.build_log[-3000:]


def test_the_wheel_holds_every_module_scenario_and_marker(installed: Installed) -> None:
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    want = {f"{LAYERS[f]}/{m.as_posix()}" for f in LAYERS for m in _modules(f)}
    want |= {f"etswarm/scenarios/library/{n}" for n in _library()}
    want |= {f"{place}/py.typed" for place in LAYERS.values()}          # PEP 561
    assert len(want) > 130 and sorted(want - names) == []
    assert {n.split("/")[0] for n in names} == {"etswarm", f"etswarm-{VERSION}.dist-info"}
    assert f"etswarm-{VERSION}.dist-info/licenses/LICENSE" in names


def test_the_metadata_a_package_index_shows(installed: Installed) -> None:
    with zipfile.ZipFile(installed.wheel) as z:
        meta = z.read(f"etswarm-{VERSION}.dist-info/METADATA").decode()
    head = meta.split("\n\n", 1)[0]
    for line in (f"Version: {VERSION}", "License-Expression: MIT", "License-File: LICENSE",
                 "Requires-Python: >=3.11", "Description-Content-Type: text/markdown",
                 "Classifier: Programming Language :: Python :: 3.11",
                 "Classifier: Typing :: Typed", "Requires-Dist: eclipse-zenoh>=1.0"):
        assert line in head.splitlines(), line
    assert re.search(r"^Summary: .*event-triggered observers", head, re.M)
    assert "Classifier: License ::" not in head          # the SPDX expression says it
    assert meta.split("\n\n", 1)[1].startswith("# etswarm")  # the README is the description


def test_the_sdist_holds_every_module_the_library_readme_and_licence(installed: Installed
                                                                     ) -> None:
    top = f"etswarm-{VERSION}"
    with tarfile.open(installed.sdist) as t:
        names = {n.removeprefix(f"{top}/") for n in t.getnames()}
    want = {f"{f}/{m.as_posix()}" for f in LAYERS for m in _modules(f)}
    want |= {f"scenarios/library/{n}" for n in _library()}
    want |= {"README.md", "LICENSE", "pyproject.toml", "setup.py", "docs/scenario-format.md"}
    assert sorted(want - names) == []
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)


def test_version_from_outside_the_checkout(installed: Installed) -> None:
    for argv in (["etswarm", "--version"], ["python", "-m", "etswarm", "--version"]):
        r = installed.run(argv)
        assert (r.returncode, r.stdout.strip()) == (0, f"etswarm {VERSION}"), (argv, r.stderr)
    r = installed.run(["python", "-c", "import etswarm; print(etswarm.__version__); "
                                       "print(etswarm.__file__)"])
    version, where = r.stdout.split()
    assert version == VERSION
    assert Path(where).is_relative_to(installed.bin.parent) and not Path(where).is_relative_to(ROOT)


TOUR = tour()


def test_the_tour_is_read_from_the_readme() -> None:
    assert len(TOUR) >= 8
    assert {c.command for c in TOUR} >= {"analyze", "simulate", "run", "plot", "experiment"}
    assert sum(c.starts_swarm for c in TOUR) >= 1
    assert all(c.jq_key for c in TOUR if c.jq)
    grid = next(c for c in TOUR if c.command == "experiment")     # a command over two lines
    assert grid.argv.count("--vary") == 2 and "--out" in grid.argv


def _written(c: TourCommand, out: str) -> list[str]:
    """The paths a command printed as written: ``plot``'s lines, ``simulate``'s ``wrote``."""
    if c.command == "plot":
        return [ln for ln in out.splitlines() if ln.strip()]
    return [ln.removeprefix("wrote ") for ln in out.splitlines() if ln.startswith("wrote ")]


@pytest.mark.parametrize("c", TOUR, ids=[" ".join(c.argv) for c in TOUR])
def test_every_command_of_the_readme_tour(c: TourCommand, installed: Installed) -> None:
    argv = ["etswarm", *c.short()]
    r = installed.run(argv, timeout=180)
    assert r.returncode == 0, f"{c.line}: exit {r.returncode}\n{r.stdout[-2000:]}\n" \
                              f"{r.stderr[-3000:]}"
    assert "Traceback" not in r.stderr
    if c.json:
        out = json.loads(r.stdout)
        if c.jq_key:                              # `| jq .KEY`: the key, and what it claims
            assert out[c.jq_key] == c.expected, r.stdout[-2000:]
    for p in _written(c, r.stdout):               # every path it says it wrote is there
        assert (installed.outside / p).is_file(), f"{c.line}: said it wrote {p}"
    if c.command == "plot" or (c.command == "simulate" and "--out" in c.argv):
        assert _written(c, r.stdout), f"{c.line}: printed no path it wrote"


RUNNER = """
import ast, sys
src = sys.stdin.read()
lines = src.splitlines()
scope = {}
for node in ast.parse(src).body:
    line = lines[node.lineno - 1]
    try:
        exec(compile(ast.Module([node], []), "README.md", "exec"), scope)
    except Exception as exc:            # a line that raises says so in its comment
        said = line.partition("#")[2]
        if type(exc).__name__ not in said:
            raise
        print("raised as documented:", type(exc).__name__)
    else:
        assert "Error" not in line.partition("#")[2], f"documented to raise: {line}"
"""


def test_the_readme_python_example(installed: Installed) -> None:
    code = python_example()
    ast.parse(code)
    r = installed.run(["python", "-c", RUNNER], input=code, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "raised as documented: RefusalError" in r.stdout
