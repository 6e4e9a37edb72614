"""The scenario-file battery of ``tests/batteries/test_battery_scenarios.py``, as data.

``SCENARIO_CASES``: malformed scenario files (TOML syntax, types, shapes, NaN/inf, huge
magnitudes, edges to missing followers, no spanning tree, h <= 0, mu <= 0, unknown kinds,
negative sigma/alpha, absurd sizes, a directory, an unreadable file ...), each with the field
(as the user wrote it) the one-line error must name and a fragment of its message.
Every case must end in exactly one line ``etswarm: error: ...`` on stderr and exit code 2
(the command lines and run directories are in ``battery_lines.py``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

# paper Example 3, the scenario every variant starts from
BASE = """\
name = "battery"
[system]
S = [[0.0, 1.0], [-1.0, 0.0]]
[graph]
followers = 4
edges = [[0,1],[0,2],[4,1],[1,2],[4,3],[3,4],[3,2],[2,3],[2,4]]
[observer]
h = 0.001
mu = 1.5
[trigger]
kind = "exponential"
sigma = 1.0
alpha = 0.25
[initial]
v = [1.0, 0.0]
eta = "zeros"
[run]
steps = 200
seed = 0
"""


def variant(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def after(line: str, extra: str) -> str:
    return variant(line, f"{line}\n{extra}")


@dataclass(frozen=True)
class FileCase:
    """One malformed scenario: ``make(tmp)`` writes it under ``tmp`` and returns the argument
    to pass; the error names ``field`` (None: a file-level error, the file is named) and
    contains ``says``."""

    name: str
    make: Callable[[Path], str]
    field: str | None
    says: str
    commands: frozenset[str] | None = None    # None: every scenario command


def _text(text: str | bytes) -> Callable[[Path], str]:
    def make(tmp: Path) -> str:
        p = tmp / "bad.toml"
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)
        return str(p)
    return make


def _directory(tmp: Path) -> str:
    (tmp / "adir").mkdir(exist_ok=True)
    return str(tmp / "adir")


def _run_directory(tmp: Path) -> str:
    d = tmp / "arun"
    d.mkdir(exist_ok=True)
    (d / "scenario.toml").write_text(BASE)
    return str(d)


def _sparse_huge(tmp: Path) -> str:
    p = tmp / "huge.toml"
    with open(p, "wb") as f:
        f.truncate(1 << 30)           # 1 GiB, sparse: no disk used, no byte read
    return str(p)


def _fifo(tmp: Path) -> str:
    p = tmp / "fifo.toml"
    if not p.exists():
        os.mkfifo(p)
    return str(p)


def _broken_link(tmp: Path) -> str:
    p = tmp / "link.toml"
    if not p.is_symlink():
        p.symlink_to(tmp / "nowhere.toml")
    return str(p)


def _under_a_file(tmp: Path) -> str:
    (tmp / "plain").write_text("x")
    return str(tmp / "plain" / "s.toml")


def _unreadable(tmp: Path) -> str:
    p = tmp / "locked.toml"
    p.write_text(BASE)
    p.chmod(0)
    return str(p)


def _many_followers(tmp: Path) -> str:
    return _text(variant("followers = 4", "followers = 1000000000"))(tmp)


def _long_eta(tmp: Path) -> str:
    rows = ", ".join(["[0.0, 0.0]"] * 5000)
    return _text(variant('eta = "zeros"', f"eta = [{rows}]"))(tmp)


_S = "S = [[0.0, 1.0], [-1.0, 0.0]]"
_E = "edges = [[0,1],[0,2],[4,1],[1,2],[4,3],[3,4],[3,2],[2,3],[2,4]]"

SCENARIO_CASES: list[FileCase] = [
    # TOML syntax
    FileCase("unclosed bracket", _text(variant(_S, "S = [[0.0, 1.0], [-1.0, 0.0]")), None,
             "TOML syntax error"),
    FileCase("missing value", _text(variant("h = 0.001", "h =")), None, "TOML syntax error"),
    FileCase("duplicate key", _text(after("h = 0.001", "h = 0.002")), None, "TOML syntax error"),
    FileCase("duplicate table", _text(BASE + "[observer]\nh = 1.0\n"), None,
             "TOML syntax error"),
    FileCase("unterminated string", _text(variant('"exponential"', '"exponential')), None,
             "TOML syntax error"),
    FileCase("bare word", _text(variant('"exponential"', "exponential")), None,
             "TOML syntax error"),
    FileCase("binary garbage", _text(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe"), None, "UTF-8"),
    FileCase("empty file", _text(""), "name", "required key 'name'"),
    FileCase("only comments", _text("# nothing here\n"), "name", "required key 'name'"),
    # types
    FileCase("h as a string", _text(variant("h = 0.001", 'h = "0.001"')), "observer.h",
             "expected a number"),
    FileCase("mu as a boolean", _text(variant("mu = 1.5", "mu = true")), "observer.mu",
             "expected a number"),
    FileCase("followers as a float", _text(variant("followers = 4", "followers = 4.0")),
             "graph.followers", "expected an integer"),
    FileCase("steps as a float", _text(variant("steps = 200", "steps = 2.5")), "run.steps",
             "expected an integer"),
    FileCase("S as a string", _text(variant(_S, 'S = "identity"')), "system.S",
             "expected a list"),
    FileCase("S with a string entry", _text(variant("[-1.0, 0.0]]", '[-1.0, "a"]]')),
             "system.S[1][1]", "expected a number"),
    FileCase("edges as a string", _text(variant(_E, 'edges = "0-1"')), "graph.edges",
             "expected a list"),
    FileCase("edge of four numbers", _text(variant("[2,4]]", "[2,4],[0,1,2,3]]")),
             "graph.edges[9]", "expected [from, to]"),
    FileCase("fractional vertex", _text(variant("[2,4]]", "[2,4],[0.5,1]]")), "graph.edges[9]",
             "integer vertex id"),
    FileCase("v not a list", _text(variant("v = [1.0, 0.0]", "v = 1.0")), "initial.v",
             "expected a list"),
    FileCase("eta keyword unknown", _text(variant('eta = "zeros"', 'eta = "ones"')),
             "initial.eta", "unknown value 'ones'"),
    FileCase("section as a value",
             _text('observer = 3\n' + variant("[observer]\nh = 0.001\nmu = 1.5\n", "")),
             "observer", "expected a table"),
    FileCase("seed negative", _text(variant("seed = 0", "seed = -1")), "run.seed", ">= 0"),
    # shapes
    FileCase("S not square", _text(variant(_S, "S = [[0.0, 1.0]]")), "system.S",
             "should be square"),
    FileCase("S ragged", _text(variant(_S, "S = [[0.0, 1.0], [-1.0]]")), "system.S",
             "every row must have the same length"),
    FileCase("S empty", _text(variant(_S, "S = []")), "system.S", "is empty"),
    FileCase("v too long", _text(variant("v = [1.0, 0.0]", "v = [1.0, 0.0, 0.0]")),
             "initial.v", "give 2 entries"),
    FileCase("D too short", _text(after("mu = 1.5", "D = [1.0, 2.0]")), "observer.D",
             "one gain d_i per follower"),
    FileCase("eta count", _text(variant('eta = "zeros"', "eta = [[0.0, 0.0]]")),
             "initial.eta", "one vector per follower"),
    FileCase("H not square", _text(variant(f"followers = 4\n{_E}", "H = [[1.0, 0.0]]")),
             "graph.H", "should be square"),
    FileCase("H and edges", _text(variant("followers = 4", "followers = 4\nH = [[1.0]]")),
             "graph", "not both"),
    FileCase("no graph", _text(variant(f"followers = 4\n{_E}", "")), "graph",
             "no graph given"),
    FileCase("H positive off-diagonal",
             _text(variant(f"followers = 4\n{_E}", "H = [[1.0, 0.5], [-1.0, 1.0]]")),
             "graph.H", "is positive"),
    # NaN and inf
    FileCase("h nan", _text(variant("h = 0.001", "h = nan")), "observer.h",
             "must be a finite number"),
    FileCase("mu inf", _text(variant("mu = 1.5", "mu = inf")), "observer.mu",
             "must be a finite number"),
    FileCase("S nan", _text(variant("[-1.0, 0.0]]", "[nan, 0.0]]")), "system.S[1][0]",
             "must be a finite number"),
    FileCase("v -inf", _text(variant("v = [1.0, 0.0]", "v = [1.0, -inf]")), "initial.v[1]",
             "must be a finite number"),
    FileCase("sigma nan", _text(variant("sigma = 1.0", "sigma = nan")), "trigger.sigma",
             "must be a finite number"),
    FileCase("eta nan", _text(variant('eta = "zeros"',
                                      "eta = [[0, 0], [0, nan], [0, 0], [0, 0]]")),
             "initial.eta[1][1]", "must be a finite number"),
    FileCase("weight overflowing to inf", _text(variant("[2,4]]", "[2,4,1e309]]")),
             "graph.edges[8]", "finite number > 0"),
    FileCase("weight 1e308", _text(variant("[2,4]]", "[2,4,1e308]]")),
             "graph.edges[8]", "weight 1e+308 is too large: H's entries are squared and "
             "multiplied (its eigenvalues, mu*h*H*eta), which overflow float64"),
    # huge magnitudes
    FileCase("S huge", _text(variant(_S, "S = [[0.0, 1e300], [-1e300, 0.0]]")), "observer.h",
             "lose all accuracy"),
    FileCase("h huge", _text(variant("h = 0.001", "h = 1e300")), "observer.h",
             "lose all accuracy"),
    FileCase("S near overflow", _text(variant(_S, "S = [[1e308, 1e308], [1e308, 1e308]]")),
             "observer.h", "lose all accuracy"),
    FileCase("unstable S overflowing e^(Sh)",
             _text(variant(_S, "S = [[800.0, 0.0], [0.0, 800.0]]").replace("h = 0.001",
                                                                          "h = 1.0")),
             "observer.h", "overflows"),
    # edges to missing followers, bad edges
    FileCase("edge into a missing follower", _text(variant("[2,4]]", "[2,4],[1,7]]")),
             "graph.edges[9]", "edge into vertex 7"),
    FileCase("edge from a missing follower", _text(variant("[2,4]]", "[2,4],[9,1]]")),
             "graph.edges[9]", "edge from vertex 9"),
    FileCase("negative vertex", _text(variant("[2,4]]", "[2,4],[-1,2]]")), "graph.edges[9]",
             "edge from vertex -1"),
    FileCase("edge into the leader", _text(variant("[2,4]]", "[2,4],[1,0]]")),
             "graph.edges[9]", "the leader 0 receives nothing"),
    FileCase("self-loop", _text(variant("[2,4]]", "[2,4],[3,3]]")), "graph.edges[9]",
             "self-loop"),
    FileCase("duplicate edge", _text(variant("[2,4]]", "[2,4],[1,2]]")), "graph.edges[9]",
             "duplicate edge"),
    FileCase("zero weight", _text(variant("[2,4]]", "[2,4,0.0]]")), "graph.edges[8]",
             "weight must be a finite number > 0"),
    FileCase("negative weight", _text(variant("[2,4]]", "[2,4,-1.0]]")), "graph.edges[8]",
             "weight must be a finite number > 0"),
    # no spanning tree
    FileCase("no edge from the leader", _text(variant("[0,1],[0,2],", "[1,4],")),
             "graph.edges", "no spanning tree"),
    FileCase("an unreachable pair", _text(variant(_E, "edges = [[0,1],[1,2],[4,3],[3,4]]")),
             "graph.edges", "follower(s) 3, 4"),
    FileCase("H without a spanning tree",
             _text(variant(f"followers = 4\n{_E}", "H = [[1.0, 0.0], [0.0, 0.0]]")),
             "graph.H", "no spanning tree"),
    # h <= 0, mu <= 0
    FileCase("h zero", _text(variant("h = 0.001", "h = 0.0")), "observer.h", "must be > 0"),
    FileCase("h negative", _text(variant("h = 0.001", "h = -0.001")), "observer.h",
             "must be > 0"),
    FileCase("mu zero", _text(variant("mu = 1.5", "mu = 0")), "observer.mu", "must be > 0"),
    FileCase("mu negative", _text(variant("mu = 1.5", "mu = -1.5")), "observer.mu",
             "must be > 0"),
    FileCase("D with a zero gain", _text(after("mu = 1.5", "D = [1.0, 0.0, 1.0, 1.0]")),
             "observer.D[1]", "must be > 0"),
    # unknown kinds and keys
    FileCase("unknown trigger kind", _text(variant('"exponential"', '"sometimes"')),
             "trigger.kind", "unknown trigger kind 'sometimes'"),
    FileCase("unknown override kind",
             _text(after("alpha = 0.25", '[[trigger.agents]]\nid = 2\nkind = "fast"')),
             "trigger.agents[0].kind", "unknown trigger kind 'fast'"),
    FileCase("override of a missing follower",
             _text(after("alpha = 0.25", "[[trigger.agents]]\nid = 9\nsigma = 0.5")),
             "trigger.agents[0].id", "follower 9 does not exist"),
    FileCase("unknown key", _text(after("mu = 1.5", "mu_star = 3.0")), "observer.mu_star",
             "unknown key 'mu_star'"),
    FileCase("unknown section", _text(BASE + "[plot]\nx = 1\n"), "plot", "unknown key 'plot'"),
    FileCase("bad name", _text(variant('"battery"', '"my run/1"')), "name",
             "is not a valid name"),
    # negative sigma / alpha
    FileCase("sigma negative", _text(variant("sigma = 1.0", "sigma = -1.0")), "trigger.sigma",
             "must be > 0"),
    FileCase("alpha negative", _text(variant("alpha = 0.25", "alpha = -0.25")),
             "trigger.alpha", "must be >= 0"),
    FileCase("bound_alpha negative", _text(after("alpha = 0.25", "bound_alpha = -1.0")),
             "trigger.bound_alpha", "must be >= 0"),
    # absurd sizes
    FileCase("a billion followers", _many_followers, "graph.followers", "every follower needs"),
    FileCase("zero followers", _text(variant("followers = 4", "followers = 0")),
             "graph.followers", "must be >= 1"),
    FileCase("zero steps", _text(variant("steps = 200", "steps = 0")), "run.steps",
             "must be >= 1"),
    FileCase("eta for 5000 followers", _long_eta, "initial.eta", "one vector per follower"),
    FileCase("a 1 GiB file", _sparse_huge, None, "MiB"),
    FileCase("a trillion steps", _text(variant("steps = 200", "steps = 1000000000000")),
             "run.steps", "steps", commands=frozenset({"simulate", "run", "plot errors",
                                                         "plot steps", "agent"})),
    # generated graphs ([graph] generate)
    FileCase("unknown generate kind", _text(variant(_E, 'generate = "grid"')), "graph.generate",
             "unknown kind 'grid'"),
    FileCase("random without p", _text(variant(_E, 'generate = "random"')), "graph.p",
             "add e.g. p = 0.01"),
    FileCase("p above 1", _text(variant(_E, 'generate = "random"\np = 1.5')), "graph.p",
             "probability in (0, 1]"),
    FileCase("p with a ring", _text(variant(_E, 'generate = "ring"\np = 0.5')), "graph.p",
             "goes with generate = \"random\" only"),
    FileCase("branching with a line", _text(variant(_E, 'generate = "line"\nbranching = 3')),
             "graph.branching", "goes with generate = \"tree\" only"),
    FileCase("p without generate", _text(after(_E, "p = 0.5")), "graph.p",
             "goes with 'generate' only"),
    FileCase("edges and generate", _text(after(_E, 'generate = "ring"')), "graph",
             "not edges and generate"),
    FileCase("generate without followers", _text(variant(f"followers = 4\n{_E}",
                                                         'generate = "ring"')),
             "graph.followers", "required when the graph is generated"),
    FileCase("leader link to a missing follower",
             _text(variant(_E, 'generate = "ring"\nleader_links = [2, 9]')),
             "graph.leader_links[1]", "follower 9 does not exist"),
    FileCase("leader links count too large",
             _text(variant(_E, 'generate = "star"\nleader_links = 7')), "graph.leader_links",
             "count in 1..4"),
    FileCase("a line the leader cannot reach",
             _text(variant(_E, 'generate = "line"\nleader_links = [3]')),
             "graph.leader_links", "leader_links = [1]"),
    FileCase("random too sparse for a spanning tree",
             _text(variant("followers = 4\n" + _E, 'followers = 50\ngenerate = "random"\n'
                           'p = 0.001')), "graph.p", "raise graph.p"),
    FileCase("weights range reversed",
             _text(variant(_E, 'generate = "ring"\nweights = [2.0, 1.0]')),
             "graph.weights", "0 < lo <= hi"),
    FileCase("a complete graph too large",
             _text(variant("followers = 4\n" + _E, 'followers = 100000\ngenerate = "complete"')),
             "graph.followers", "more than 2e+07"),
    # not a file
    FileCase("a directory", _directory, None, "is a directory"),
    FileCase("a run directory", _run_directory, None, "scenario.toml"),
    FileCase("a missing file", lambda tmp: str(tmp / "missing.toml"), None, "no such file"),
    FileCase("a FIFO", _fifo, None, "not a regular file"),
    FileCase("a broken symbolic link", _broken_link, None, "no such file"),
    FileCase("a path under a file", _under_a_file, None, "no such file"),
    FileCase("an empty name", lambda tmp: "", "SCENARIO", "is empty"),
    FileCase("a misspelt library name", lambda tmp: "paper-exmaple-3", None,
             "did you mean paper-example-3"),
    FileCase("an unreadable file", _unreadable, None, "cannot read"),
    FileCase("a file whose read fails (EIO, also for root)", lambda tmp: "/proc/self/mem", None,
             "cannot read"),
]

#: commands that take a scenario, as argv prefixes (the scenario follows)
SCENARIO_COMMANDS: dict[str, list[str]] = {
    "analyze": ["analyze"],
    "simulate": ["simulate"],
    "run": ["run", "--json"],
    "agent": ["agent", "--id", "1", "--run-id", "battery"],
    "plot map": ["plot", "map"],
    "plot rho": ["plot", "rho"],
    "plot errors": ["plot", "errors"],
    "plot steps": ["plot", "steps"],
    "experiment": ["experiment", "--vary", "trigger.alpha=1", "--no-figures", "--out",
                   "/nonexistent-etswarm-battery/exp"],
}
