"""Battery: a record that is never silently wrong (issue 13). Copies of one good run
directory, each with one file damaged (:mod:`damaged_records`), given to ``etswarm watch
RUN_DIR --json``, ``etswarm plot broadcasts RUN_DIR`` and ``etswarm report RUN_DIR [--json]``:
each ends as the good result, a partial one naming what it left out, or one line naming the
file (exit 2) — never a traceback, never a damaged record used. The cases that would cost
unbounded memory or block when read naively run in one child process under a time limit, its
peak memory checked."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from battery_kit import make_run_dir, one_line_error, run_cli
from damaged_records import BOMB_BYTES, CASES, COMMANDS, ERROR, OK, PARTIAL, Case, write_bomb

KITS = Path(__file__).resolve().parents[1] / "kits"
#: a child running every dangerous case must stay under this (its peak RSS)
MEMORY_LIMIT = 500 << 20
SAFE = [n for n, c in CASES.items() if not c.dangerous]
DANGEROUS = [n for n, c in CASES.items() if c.dangerous]
ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _argv(command: str, d: Path, figures: Path) -> list[str]:
    return {"watch": ["watch", str(d), "--json"],
            "plot": ["plot", "broadcasts", str(d), "--out", str(figures / "fig")],
            "report --json": ["report", str(d), "--json"],
            "report": ["report", str(d)]}[command]


def _copy(good: Path, dst: Path, case: Case) -> Path:
    import shutil

    shutil.copytree(good, dst, symlinks=True)
    case.damage(dst)
    return dst


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The good run directory and what every command makes of it."""
    root = tmp_path_factory.mktemp("damaged")
    run = make_run_dir(root / "good")
    figures = root / "good-fig"
    out: dict[str, Any] = {"dir": run}
    for cmd in COMMANDS:
        code, stdout, err = run_cli(_argv(cmd, run, figures))
        assert code == 0 and not err, (cmd, err)
        out[cmd] = stdout
    out["report.json"] = json.loads(out["report --json"])
    out["watch.json"] = json.loads(out["watch"])
    out["plot.csv"] = (figures / "fig.csv").read_text()
    assert out["report.json"]["matches_reference"] is True
    return out


# -- what each outcome must be -----------------------------------------------------------------

def _named(err: str, names: str) -> list[str]:
    return [line for line in err.splitlines() if names in line]


def check(name: str, case: Case, command: str, code: int, out: str, err: str,
          good: dict[str, Any], figures: Path) -> None:
    """The result of ``command`` on case ``name``'s copy is what the case expects."""
    want = case.outcome(command)
    where = f"{name} / {command}: exit {code}, stderr {err!r}"
    assert "Traceback" not in err and "allow_pickle" not in err, where
    if want == ERROR:
        line = one_line_error(code, err)
        assert case.names in line, f"{where}: the line does not name {case.names}"
        return
    is_report = command.startswith("report")
    first_report = command == "report --json"
    note = case.note[("watch", "plot", "report").index(command.split()[0])]
    if want == PARTIAL and is_report:
        assert code == 1, where
    else:
        assert code == 0, where
    # the notes: the damaged file named once, when this command read it and did without it;
    # besides them only report's "rebuilt ... and saved" line
    lines = [x for x in err.splitlines() if "rebuilt from the agents' traces and saved" not in x]
    if note and (first_report or not is_report):
        assert len(_named(err, case.names)) == 1, f"{where}: {case.names} not named once"
        assert len(lines) == 1, where
    else:
        assert lines == [], where
    if command == "watch":
        summary = json.loads(out)
        ref = good["watch.json"]
        for i in range(1, len(ref["events_heard"]) + 1):
            heard = summary["events_heard"][str(i)]
            assert heard == ([] if i in case.left_out else ref["events_heard"][str(i)]), where
        if case.names != "telemetry.csv" and not case.left_out:
            assert summary["telemetry_messages"] == ref["telemetry_messages"], where
    elif command == "plot":
        assert (figures / "fig.csv").read_text() == good["plot.csv"], where
    elif command == "report --json":
        report = json.loads(out)
        ref = good["report.json"]
        if want == PARTIAL:
            assert sorted(map(int, report["left_out"])) == list(case.left_out), where
            assert report["matches_reference"] is None, where
            assert report["verdict"] == "not checked", where
            assert report["partial"] and "left out" in report["partial"], where
            assert all(case.names in why for why in report["left_out"].values()), where
        else:
            assert not report.get("left_out"), where
            assert report["matches_reference"] is ref["matches_reference"], where
            for key in ("events", "total_events", "final_error", "first_difference"):
                assert report[key] == ref[key], f"{where}: {key}"
            says = case.partial_says
            assert (report["partial"] is None) if says is None else \
                (says in (report["partial"] or "")), f"{where}: partial {report['partial']!r}"
    else:                                       # the text report: what report.json now says
        assert ("left out" in out) == (want == PARTIAL), where


def run_case(name: str, good: dict[str, Any], tmp: Path) -> None:
    case = CASES[name]
    d = _copy(good["dir"], tmp / "run", case)
    for command in COMMANDS:
        figures = tmp / f"fig-{command.replace(' ', '')}"
        check(name, case, command, *run_cli(_argv(command, d, figures)), good, figures)


# -- the battery -------------------------------------------------------------------------------

def test_the_battery_is_large_and_covers_every_file() -> None:
    """At least 60 cases; every file of a run directory damaged (the first word of a case's
    name); every outcome reached."""
    assert len(CASES) >= 60
    damaged = {name.split()[0] for name in CASES}
    assert {"plan.npz", "report.json", "telemetry.csv", "events.csv", "error.csv", "wire.csv",
            "report.png", "control.key", "agents/", "agent-1.npz.journal"} <= damaged
    assert {f"agent-{i}.npz" for i in range(5)} <= damaged
    assert {OK, PARTIAL, ERROR} <= {o for c in CASES.values() for o in c.expect}


@pytest.mark.parametrize("name", SAFE)
def test_a_damaged_run_directory(name: str, good: dict[str, Any], tmp_path: Path) -> None:
    if CASES[name].needs_non_root and ROOT:
        pytest.skip("root reads a file of mode 000")
    run_case(name, good, tmp_path)


_CHILD = r"""
import json, resource, sys
sys.path.insert(0, sys.argv[1])
from battery_kit import run_cli
for line in sys.stdin:
    name, argv = json.loads(line)
    print(json.dumps(["start", name, argv]), flush=True)
    code, out, err = run_cli(argv)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps(["done", name, argv, code, out, err, rss]), flush=True)
"""


@pytest.fixture(scope="module")
def dangerous(good: dict[str, Any], tmp_path_factory: pytest.TempPathFactory
              ) -> dict[str, Any]:
    """Every dangerous case's commands run in one child (60 s at most): its results by case,
    its peak RSS after each, and its peak RSS as the kernel saw it."""
    root = tmp_path_factory.mktemp("dangerous")
    jobs = []
    for k, name in enumerate(DANGEROUS):
        d = _copy(good["dir"], root / f"case-{k}", CASES[name])
        for command in COMMANDS:
            figures = root / f"fig-{k}-{command.replace(' ', '')}"
            jobs.append((name, command, figures, _argv(command, d, figures)))
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(KITS)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    timer = threading.Timer(60.0, child.kill)      # a hang: the child is killed, the case named
    timer.start()
    try:
        assert child.stdin is not None and child.stdout is not None
        child.stdin.write("".join(json.dumps([n, a]) + "\n" for n, _, _, a in jobs))
        child.stdin.close()
        stdout = child.stdout.read()
    finally:
        timer.cancel()
    # reaped here, not by Popen: the kernel's account of this child alone (its peak RSS)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    results: dict[tuple[str, str], Any] = {}
    started = None
    lines = [json.loads(x) for x in stdout.splitlines() if x.startswith("[")]
    for rec in lines:
        if rec[0] == "start":
            started = rec[1:]
        else:
            results[(rec[1], " ".join(rec[2]))] = rec[3:]
            started = None
    peak = usage.ru_maxrss * 1024
    return {"jobs": jobs, "results": results, "hung": started, "peak": peak,
            "code": child.returncode}


@pytest.mark.xdist_group("damaged-records-dangerous")   # one child for all, on one worker
@pytest.mark.parametrize("name", DANGEROUS)
def test_a_dangerous_damage_is_bounded(name: str, good: dict[str, Any],
                                       dangerous: dict[str, Any]) -> None:
    assert dangerous["hung"] is None or dangerous["hung"][0] != name, \
        f"{name}: {' '.join(dangerous['hung'][1])} did not end within the time limit"
    for job_name, command, figures, argv in dangerous["jobs"]:
        if job_name != name:
            continue
        got = dangerous["results"].get((name, " ".join(argv)))
        assert got is not None, f"{name} / {command}: the child died or hung before it"
        code, out, err, rss = got
        assert rss < MEMORY_LIMIT, f"{name} / {command}: peak RSS {rss >> 20} MiB"
        check(name, CASES[name], command, code, out, err, good, figures)


@pytest.mark.xdist_group("damaged-records-dangerous")
def test_the_child_of_the_dangerous_cases_stayed_small(dangerous: dict[str, Any]) -> None:
    assert dangerous["code"] == 0 and dangerous["hung"] is None
    assert len(dangerous["results"]) == len(dangerous["jobs"])
    assert dangerous["peak"] < MEMORY_LIMIT, f"peak RSS {dangerous['peak'] >> 20} MiB"


def test_the_bomb_is_one(tmp_path: Path) -> None:
    """The bomb is a few MB declaring (and deflating to) 2 GiB: checked on its first MiB."""
    import zipfile
    import zlib

    p = tmp_path / "bomb.npz"
    write_bomb(p)
    assert p.stat().st_size < 4 << 20
    with zipfile.ZipFile(p) as z:
        (info,) = z.infolist()
        assert info.file_size > BOMB_BYTES and info.compress_type == zipfile.ZIP_DEFLATED
        with z.open(info) as m:
            head = m.read(1 << 20)
    header = head.index(b"\n") + 1
    assert head.startswith(b"\x93NUMPY") and str(BOMB_BYTES // 8).encode() in head[:header]
    assert head[header:] == bytes(len(head) - header)
    assert zlib.crc32(head) != info.CRC               # the CRC is of the whole member
