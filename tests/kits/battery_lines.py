"""The command-line and run-directory batteries of ``tests/test_battery_*.py``, as data.

``COMMANDS`` / :func:`command_lines`: per command, malformed command lines, generated from each
command's options (bad values of its own options, options of the other commands, common slips)
plus semantic slips. ``RUN_DIR_CASES``: damaged or wrong run directories for ``report``,
``watch RUN_DIR`` and ``plot broadcasts|latency``. Every case must end in exactly one line
``etswarm: error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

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
PER_PROCESS_BAD = ["0", "-1", "1.5", "abc", "", "nan", "Auto", "auto1"]
SWEEP_BAD = ["1:0:5", "0:1:5", "-1:1:5", "0.001:0.1", "0.001:0.1:1", "0.001:0.1:x", "a:b:c",
             "0.001:0.1:1.5", "nan:1:5", "0.001:inf:5", "0.001:0.1:10:3", "", "0.1:0.1:5",
             "0.001:1e300:10"]
FIGURE_BAD = [DIR, f"{FILE}/x.png", "map.xyz", "map", ""]
OUT_DIR_BAD = [FILE, f"{FILE}/sub", ""]
PREFIX_BAD = [DIR, f"{FILE}/x", ""]
CHOICE_BAD = ["", "nope", "MESH", "1"]
PROBABILITY_BAD = ["1", "1.5", "-0.1", "nan", "inf", "abc", ""]
DELAY_BAD = ["-1", "3:1", "1.5", "a:b", "1:2:3", "", "x"]
KILL_BAD = ["2", "2@", "@10", "2@10:", "a@b", "2@10:5:7", "-1@10", "2@-10", ""]
SEED_BAD = ["abc", "1.5", "", "nan"]
PERIOD_BAD = ["-1", "nan", "inf", "abc", "", "1e9"]
#: the fault options of simulate and run (docs/faults.md)
FAULT_OPTIONS = {"--keepalive": INT_BAD, "--drop": PROBABILITY_BAD, "--delay": DELAY_BAD,
                 "--kill": KILL_BAD, "--fault-seed": SEED_BAD}

#: command -> (valid argv, {option: bad values}, what the command's positional is)
COMMANDS: dict[str, tuple[list[str], dict[str, list[str]], str]] = {
    "analyze": (["analyze", SC], {"--h": POSITIVE_BAD, "--mu": POSITIVE_BAD,
                                  "--sweep": SWEEP_BAD, "--plot": FIGURE_BAD,
                                  "--beta-steps": INT_BAD}, "SCENARIO"),
    "simulate": (["simulate", SC], {"--steps": INT_BAD, "--h": POSITIVE_BAD,
                                    "--mu": POSITIVE_BAD, "--beta-steps": INT_BAD,
                                    "--out": OUT_DIR_BAD, "--plot": FIGURE_BAD,
                                    **FAULT_OPTIONS}, "SCENARIO"),
    "run": (["run", SC, "--json"],
            {"--time-scale": POSITIVE_BAD, "--steps": INT_BAD, "--h": POSITIVE_BAD,
             "--mu": POSITIVE_BAD, "--beta-steps": INT_BAD, "--out": OUT_DIR_BAD,
             "--window": FRACTION_BAD, "--run-id": RUN_ID_BAD, "--listen": ENDPOINT_BAD,
             "--agent-listen": ENDPOINT_BAD, "--remote": IDS_BAD,
             "--ready-timeout": SECONDS_BAD, "--lead": LEAD_BAD,
             "--rt-priority": PRIORITY_BAD, "--topology": CHOICE_BAD,
             "--rendezvous": CONNECT_BAD, "--agents-per-process": PER_PROCESS_BAD,
             **FAULT_OPTIONS}, "SCENARIO"),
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
               "--trace-out": [DIR, ""], "--parent-pid": ["0", "-1", "abc"],
               "--checkpoint-period": PERIOD_BAD, "--ids": IDS_BAD}, "SCENARIO"),
    "experiment": (["experiment", SC, "--vary", "trigger.alpha=1", "--out", f"{DIR}/exp",
                    "--no-figures"],
                   {"--vary": ["", "alpha", "trigger.alpa=1", "trigger.alpha=", "trigger.alpha=a",
                               "trigger.alpha=1:2", "trigger.alpha=1:2:1", "trigger.alpha=-1",
                               "trigger.sigma=optimal", "observer.h=0", "x.y=1",
                               "trigger.alpha=log:0:1:3", "initial.v[9]=1"],
                    "--seeds": INT_BAD, "--steps": INT_BAD, "--out": OUT_DIR_BAD,
                    "--resume": [FILE, DIR, ""], "--engine": CHOICE_BAD,
                    "--workers": INT_BAD, "--scheduler": ["", "127.0.0.1:8786", "garbage"],
                    "--tolerance": POSITIVE_BAD, "--swarm": INT_BAD,
                    "--swarm-points": ["", "a", "-1", "1.5"],
                    "--swarm-time-scale": POSITIVE_BAD}, "SCENARIO"),
    "host": (["host", SC, "--ids", "1-2", "--run-id", "battery"],
             {"--ids": IDS_BAD, "--agents-per-process": PER_PROCESS_BAD,
              "--connect": CONNECT_BAD, "--listen": ENDPOINT_BAD, "--run-id": RUN_ID_BAD,
              "--mode": CHOICE_BAD, "--ready-timeout": SECONDS_BAD,
              "--start-timeout": SECONDS_BAD, "--rt-priority": PRIORITY_BAD,
              "--checkpoint-period": PERIOD_BAD}, "SCENARIO"),
}

#: options every command has besides those above (flags)
FLAGS = {"analyze": ["--json", "--no-bound", "--no-scaling"],
         "simulate": ["--json", "--no-bound", "--force"],
         "run": ["--json", "--no-bound", "--force", "--no-dashboard", "--ascii", "--lowlatency",
                 "--multicast", "--overwrite"],
         "watch": ["--json", "--no-dashboard", "--ascii"], "report": ["--json"],
         "agent": ["--multicast", "--lowlatency", "--rejoin", "--trace-dir"],
         "host": ["--multicast", "--lowlatency", "--trace-dir"],
         "experiment": ["--json", "--force", "--no-baseline", "--no-figures"]}
for _plot in ("map", "rho", "errors", "steps", "broadcasts", "latency"):
    FLAGS[f"plot {_plot}"] = ["--json"]

#: semantic slips that parse but are wrong for the scenario or the command
SEMANTIC: dict[str, list[tuple[list[str], str]]] = {
    "analyze": [(["analyze", SC, "--h", "2e6"], "--h"),
                (["analyze", SC, "--sweep", "0.001:0.1:100000000"], "--sweep")],
    "simulate": [(["simulate", SC, "--steps", "1e12"], "--steps"),
                 (["simulate", SC, "--h", "1e300"], "--h"),
                 (["simulate", SC, "--kill", "9@10"], "--kill"),
                 (["simulate", SC, "--kill", "2@10:5"], "--kill"),
                 (["simulate", SC, "--fault-seed", "-3"], "--fault-seed")],
    "run": [(["run", SC, "--json", "--remote", "9"], "--remote"),
            (["run", SC, "--json", "--time-scale", "1e300"], "--time-scale"),
            (["run", SC, "--json", "--steps", "1e12"], "--steps"),
            (["run", SC, "--json", "--kill", "0@99999999"], "--kill"),
            (["run", SC, "--json", "--out", RUN], "--out"),
            (["run", SC, "--json", "--secure", "usrpwd", "--topology", "mesh"], "--topology"),
            (["run", SC, "--json", "--rendezvous", "tcp/127.0.0.1:7447", "--secure"],
             "--rendezvous"),
            (["run", SC, "--json", "--secure", "nope"], "--secure"),
            (["run", SC, "--json", "--secure", "MTLS"], "--secure")],
    "host": [(["host", SC, "--ids", "1-99", "--run-id", "battery"], "--ids"),
             (["host", SC, "--ids", "5-3", "--run-id", "battery"], "--ids"),
             (["host", SC, "--ids", "1-2", "--agents-per-process", "0"], "--agents-per-process"),
             (["host", SC, "--ids", "1-2", "--credentials", DIR], "--credentials")],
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
              (["agent", FILE + ".npz", "--id", "1"], ".npz"),
              (["agent", SC, "--ids", "1-2", "--trace-out", f"{DIR}/x.npz"], "--trace-out"),
              (["agent", SC, "--ids", "2-9"], "--ids"),
              (["agent", SC, "--id", "1", "--trace-dir", DIR], "--trace-dir"),
              (["agent", SC, "--ids", "1-2", "--rejoin"], "--rejoin")],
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


#: of the good run's scenario and steps (else the cross-check with the plan refuses it first)
_WRONG_TYPES = ('{"run": 3, "scenario": "paper-example-3", "steps": 200, "h": 0.1, "agents": 5, '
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
                                ("report",), "of this version"),
    "no traces": (_damage("nt", _remove("report.json", "agents")), ("report", "plot"),
                  "trace"),
    # report: not an error but a partial report without that follower (DAMAGED_TRACE_CASES)
    "a garbage trace": (_damage("gt", _both(_remove("report.json"),
                                            _write("agents/agent-1.npz", b"junk"))),
                        ("plot",), "trace"),
    "a truncated trace zip": (_damage("zt", _both(_remove("report.json"),
                                                  _write("agents/agent-2.npz", _NPZ_OTHER))),
                              ("plot",), "damaged"),
}

#: a damaged follower trace: ``report`` rebuilds a partial report without it (exit 1) and names
#: the file in one line; name -> (make, the follower left out, a fragment of the line)
DAMAGED_TRACE_CASES: dict[str, tuple[Callable[[Path, Path], str], int, str]] = {
    "a garbage trace": (RUN_DIR_CASES["a garbage trace"][0], 1, "not an .npz archive"),
    "a truncated trace zip": (RUN_DIR_CASES["a truncated trace zip"][0], 2, "not a whole .npz"),
}


#: argv prefixes per command of the run-directory battery
RUN_DIR_COMMANDS = {"report": [["report"], ["report", "--json"]],
                    "watch": [["watch"], ["watch", "--json"]],
                    "plot": [["plot", "broadcasts"], ["plot", "latency"]]}
