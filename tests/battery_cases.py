"""The bad-input batteries of ``tests/test_battery_*.py``, as data.

``SCENARIO_CASES``: malformed scenario files (TOML syntax, types, shapes, NaN/inf, huge
magnitudes, edges to missing followers, no spanning tree, h <= 0, mu <= 0, unknown kinds,
negative sigma/alpha, absurd sizes, a directory, an unreadable file ...), each with the field
(as the user wrote it) the one-line error must name and a fragment of its message.
``COMMAND_LINES``: per command, malformed command lines, generated from each command's options
(bad values of its own options, options of the other commands, common slips). Every case must
end in exactly one line ``etswarm: error: ...`` on stderr and exit code 2.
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
}


# -- command lines -----------------------------------------------------------------------------

#: placeholders replaced by the test: a valid scenario, an existing file, directory, run dir
SC, FILE, DIR, RUN = "{SC}", "{FILE}", "{DIR}", "{RUN}"

NUMBER_BAD = ["nan", "inf", "-inf", "abc", "", "1e400", "0x10", "1,5", "1.2.3", "½"]
POSITIVE_BAD = [*NUMBER_BAD, "0", "-1", "-0.5", "-1e-300"]
INT_BAD = ["1.5", "abc", "", "nan", "1e400", "0", "-3", "1e-3", "0x10", "2^10"]
ID_BAD = ["-1", "1.5", "abc", "", "nan", "1e400", "0x1"]
SECONDS_BAD = [*POSITIVE_BAD, "1e9", "86401"]
FRACTION_BAD = [*POSITIVE_BAD, "1.5", "2"]
PRIORITY_BAD = ["0", "100", "500", "-5", "1.5", "abc", "", "nan"]
LEAD_BAD = [*POSITIVE_BAD, "3601", "1e9"]
ENDPOINT_BAD = ["garbage", "tcp/", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "tcp/300.1.2.3:7447",
                "http/127.0.0.1:80", "tcp/host name:1", "", "tcp/127.0.0.1:-1", "tcp/[::1:7447",
                "tcp/:7447", "127.0.0.1:7447", "tcp/-bad-.example:7447"]
CONNECT_BAD = [*ENDPOINT_BAD, "tcp/127.0.0.1:0"]
RUN_ID_BAD = ["a/b", "a*", "x$y", "#", "?q", "", "a b", "x" * 65, "ünï", "a/b*", "**"]
IDS_BAD = ["x", "3-1", "-2", "1-1000000000", ",", "1;2", "1.5"]
SWEEP_BAD = ["1:0:5", "0:1:5", "-1:1:5", "0.001:0.1", "0.001:0.1:1", "0.001:0.1:x", "a:b:c",
             "0.001:0.1:1.5", "nan:1:5", "0.001:inf:5", "0.001:0.1:10:3", "", "0.1:0.1:5",
             "0.001:1e300:10"]
FIGURE_BAD = [DIR, f"{FILE}/x.png", "map.xyz", "map", ""]
OUT_DIR_BAD = [FILE, f"{FILE}/sub", ""]
PREFIX_BAD = [DIR, f"{FILE}/x", ""]
CHOICE_BAD = ["", "nope", "MESH", "1"]

#: command -> (valid argv, {option: bad values}, what the command's positional is)
COMMANDS: dict[str, tuple[list[str], dict[str, list[str]], str]] = {
    "analyze": (["analyze", SC], {"--h": POSITIVE_BAD, "--mu": POSITIVE_BAD,
                                  "--sweep": SWEEP_BAD, "--plot": FIGURE_BAD,
                                  "--beta-steps": INT_BAD}, "SCENARIO"),
    "simulate": (["simulate", SC], {"--steps": INT_BAD, "--h": POSITIVE_BAD,
                                    "--mu": POSITIVE_BAD, "--beta-steps": INT_BAD,
                                    "--out": OUT_DIR_BAD, "--plot": FIGURE_BAD}, "SCENARIO"),
    "run": (["run", SC, "--json"],
            {"--time-scale": POSITIVE_BAD, "--steps": INT_BAD, "--h": POSITIVE_BAD,
             "--mu": POSITIVE_BAD, "--beta-steps": INT_BAD, "--out": OUT_DIR_BAD,
             "--window": FRACTION_BAD, "--run-id": RUN_ID_BAD, "--listen": ENDPOINT_BAD,
             "--agent-listen": ENDPOINT_BAD, "--remote": IDS_BAD,
             "--ready-timeout": SECONDS_BAD, "--lead": LEAD_BAD,
             "--rt-priority": PRIORITY_BAD, "--topology": CHOICE_BAD}, "SCENARIO"),
    "watch": (["watch", "--run-id", "battery", "--connect", "tcp/127.0.0.1:7447", "--json"],
              {"--run-id": RUN_ID_BAD, "--connect": CONNECT_BAD, "--listen": ENDPOINT_BAD,
               "--mode": CHOICE_BAD, "--speed": POSITIVE_BAD, "--timeout": SECONDS_BAD},
              "RUN_DIR"),
    "report": (["report", RUN], {}, "RUN_DIR"),
    "plot map": (["plot", "map", SC], {"--out": PREFIX_BAD, "--width": CHOICE_BAD,
                                       "--h0": POSITIVE_BAD, "--h1": POSITIVE_BAD,
                                       "--mu-scale": CHOICE_BAD}, "SCENARIO"),
    "plot rho": (["plot", "rho", SC], {"--out": PREFIX_BAD, "--width": CHOICE_BAD,
                                       "--h": POSITIVE_BAD, "--mu": POSITIVE_BAD,
                                       "--mu-scale": CHOICE_BAD}, "SCENARIO"),
    "plot errors": (["plot", "errors", SC], {"--out": PREFIX_BAD, "--width": CHOICE_BAD,
                                             "--steps": INT_BAD}, "SCENARIO"),
    "plot steps": (["plot", "steps", SC], {"--out": PREFIX_BAD, "--width": CHOICE_BAD,
                                           "--steps": INT_BAD, "--beta-steps": INT_BAD},
                   "SCENARIO"),
    "plot broadcasts": (["plot", "broadcasts", RUN], {"--out": PREFIX_BAD,
                                                      "--width": CHOICE_BAD}, "RUN_DIR"),
    "plot latency": (["plot", "latency", RUN], {"--out": PREFIX_BAD, "--width": CHOICE_BAD},
                     "RUN_DIR"),
    "agent": (["agent", SC, "--id", "1", "--run-id", "battery"],
              {"--id": ID_BAD, "--connect": CONNECT_BAD, "--listen": ENDPOINT_BAD,
               "--run-id": RUN_ID_BAD, "--mode": CHOICE_BAD, "--ready-timeout": SECONDS_BAD,
               "--start-timeout": SECONDS_BAD, "--rt-priority": PRIORITY_BAD,
               "--trace-out": [DIR, ""], "--parent-pid": ["0", "-1", "abc"]}, "SCENARIO"),
}

#: options every command has besides those above (flags)
FLAGS = {"analyze": ["--json", "--no-bound", "--no-scaling"],
         "simulate": ["--json", "--no-bound", "--force"],
         "run": ["--json", "--no-bound", "--force", "--no-dashboard", "--ascii", "--lowlatency",
                 "--multicast"],
         "watch": ["--json", "--no-dashboard", "--ascii"], "report": ["--json"],
         "agent": ["--multicast", "--lowlatency"]}
for _plot in ("map", "rho", "errors", "steps", "broadcasts", "latency"):
    FLAGS[f"plot {_plot}"] = ["--json"]

#: semantic slips that parse but are wrong for the scenario or the command
SEMANTIC: dict[str, list[tuple[list[str], str]]] = {
    "analyze": [(["analyze", SC, "--h", "2e6"], "--h"),
                (["analyze", SC, "--sweep", "0.001:0.1:100000000"], "--sweep")],
    "simulate": [(["simulate", SC, "--steps", "1e12"], "--steps"),
                 (["simulate", SC, "--h", "1e300"], "--h")],
    "run": [(["run", SC, "--json", "--remote", "9"], "--remote"),
            (["run", SC, "--json", "--time-scale", "1e300"], "--time-scale"),
            (["run", SC, "--json", "--steps", "1e12"], "--steps")],
    "watch": [(["watch"], "watch"), (["watch", "--run-id", "x"], "watch"),
              (["watch", RUN, "--run-id", "x"], "--run-id"), (["watch", DIR], DIR),
              (["watch", FILE], FILE), (["watch", f"{DIR}/missing"], "missing")],
    "report": [(["report", RUN, RUN, RUN], "RUN_DIR"), (["report", DIR], DIR),
               (["report", RUN, DIR], DIR), (["report", RUN, FILE], FILE), (["report", "-"], "-"),
               (["report", FILE], FILE), (["report", f"{DIR}/missing"], "missing"),
               (["report", ""], "RUN_DIR")],
    "plot map": [(["plot", "map", SC, "--h0", "2", "--h1", "1"], "--h0")],
    "plot broadcasts": [(["plot", "broadcasts", DIR], DIR), (["plot", "broadcasts", FILE], FILE)],
    "plot latency": [(["plot", "latency", DIR], DIR)],
    "agent": [(["agent", SC, "--id", "9", "--run-id", "battery"], "--id"),
              (["agent", f"{DIR}/plan.npz", "--id", "1"], "plan.npz"),
              (["agent", FILE + ".npz", "--id", "1"], ".npz")],
}
_ALL_OPTIONS = sorted({o for _, opts, _ in COMMANDS.values() for o in opts}
                      | {f for fl in FLAGS.values() for f in fl})


def command_lines(command: str) -> list[tuple[list[str], str]]:
    """Malformed command lines of ``command``: ``(argv, field)``; the field (as typed) must be
    named by the one-line error."""
    base, options, positional = COMMANDS[command]
    head = base[:2] if base[0] == "plot" else base[:1]
    out: list[tuple[list[str], str]] = []
    for opt, bad in options.items():
        out += [([*base, opt, value], opt) for value in bad]
        out.append(([*base, opt], opt))                            # no value
        out.append(([*base, f"{opt}=", ], opt) if bad else ([*base, opt], opt))
    own = set(options) | set(FLAGS.get(command, [])) | {"--help"}
    out += [([*base, opt, "1"], opt) for opt in _ALL_OPTIONS if opt not in own]
    out += [([*base, "--bogus"], "--bogus"), ([*base, "-x"], "-x"), ([*base, "--JSON"], "--JSON"),
            ([*base, "---json"], "---json"), ([*base, "--json=1"], "--json"),
            ([*base, "-json"], "-json"), ([*base, "--help=x"], "--help")]
    if command not in ("watch",):
        out.append(([*head], positional))                          # the positional missing
    if command not in ("report",):
        out.append(([*base, "extra-argument"], "extra-argument"))
    out += SEMANTIC.get(command, [])
    return out


# -- run directories (report, watch RUN_DIR, plot broadcasts|latency) -------------------------

def _copy_run(run: Path, tmp: Path, name: str) -> Path:
    import shutil

    dst = tmp / name
    shutil.copytree(run, dst)
    return dst


def _damage(name: str, damage: Callable[[Path], None]) -> Callable[[Path, Path], str]:
    def make(run: Path, tmp: Path) -> str:
        d = _copy_run(run, tmp, name)
        damage(d)
        return str(d)
    return make


def _write(rel: str, data: str | bytes) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return do


def _remove(*rels: str) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        import shutil

        for rel in rels:
            p = d / rel
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    return do


def _both(*steps: Callable[[Path], None]) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        for s in steps:
            s(d)
    return do


def _mkdir(p: Path) -> Path:
    p.mkdir(exist_ok=True)
    return p


def _file(p: Path) -> Path:
    p.write_text("x")
    return p


_WRONG_TYPES = ('{"run": 3, "scenario": "x", "steps": 1, "h": 0.1, "agents": 5, '
                '"broadcasts": [], "latency_us": null, "tick_jitter_us": 1, '
                '"matches_reference": true, "first_difference": null, "gamma": null, '
                '"beta": null, "s_star": null, "deadline_misses": 0, "final_error": 0.0, '
                '"per_follower": 7, "error": "no"}')

_NPZ_OTHER = (b"PK\x03\x04" + b"\x00" * 40)        # a zip header and nothing else
#: name -> (make(run_dir, tmp) -> path, which commands, a fragment of the message)
RUN_DIR_CASES: dict[str, tuple[Callable[[Path, Path], str], tuple[str, ...], str]] = {
    "empty directory": (lambda run, tmp: str(_mkdir(tmp / "empty")), ("report", "watch",
                                                                      "plot"), "plan.npz"),
    "a file": (lambda run, tmp: str(_file(tmp / "f.txt")), ("report", "watch", "plot"),
               "directory"),
    "missing": (lambda run, tmp: str(tmp / "nothing"), ("report", "watch", "plot"),
                "no such run directory"),
    "garbage plan": (_damage("gplan", _both(_remove("report.json"), _write("plan.npz",
                                                                           b"\x00garbage"))),
                     ("report", "watch", "plot"), "plan"),
    "truncated plan zip": (_damage("tplan", _both(_remove("report.json"),
                                                  _write("plan.npz", _NPZ_OTHER))),
                           ("report", "watch", "plot"), "plan"),
    "report.json not JSON": (_damage("rj1", _write("report.json", "{not json")), ("report",),
                             "report.json is unreadable"),
    "report.json a list": (_damage("rj2", _write("report.json", "[1, 2, 3]")), ("report",),
                           "not a report"),
    "report.json empty object": (_damage("rj3", _write("report.json", "{}")), ("report",),
                                 "it lacks"),
    "report.json wrong types": (_damage("rj4", _write("report.json", _WRONG_TYPES)),
                                ("report",), "not a report of this version"),
    "no traces": (_damage("nt", _remove("report.json", "agents")), ("report", "plot"),
                  "trace"),
    "a garbage trace": (_damage("gt", _both(_remove("report.json"),
                                            _write("agents/agent-1.npz", b"junk"))),
                        ("report", "plot"), "trace"),
    "a truncated trace zip": (_damage("zt", _both(_remove("report.json"),
                                                  _write("agents/agent-2.npz", _NPZ_OTHER))),
                              ("report", "plot"), "damaged"),
}


#: argv prefixes per command of the run-directory battery
RUN_DIR_COMMANDS = {"report": [["report"], ["report", "--json"]],
                    "watch": [["watch"], ["watch", "--json"]],
                    "plot": [["plot", "broadcasts"], ["plot", "latency"]]}
