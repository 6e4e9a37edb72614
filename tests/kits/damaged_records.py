"""The damaged-records battery of ``tests/batteries/test_battery_damaged_records.py``, as data:
copies of one good run directory (:func:`battery_kit.make_run_dir`), each with one file (or
two) damaged, and what ``etswarm report``, ``etswarm watch RUN_DIR --json`` and ``etswarm plot
broadcasts`` must make of it.

A case ends, per command, as exactly one of

* ``OK``: the good run's result (the damage is in a file the command does not read, or one the
  command rebuilds exactly, e.g. the leader's samples from the plan), nothing on stderr but a
  line naming the damaged file when the command read it and left it out (``note``);
* ``PARTIAL``: a partial result without the follower(s) whose records were refused, the file
  named in one line (``report``: exit 1, ``left_out``, ``matches_reference: null``, verdict
  "not checked"; ``watch``: exit 0, the follower not replayed);
* ``ERROR``: one line ``etswarm: error: ...`` naming the file, exit 2.

``DANGEROUS`` cases (decompression bombs, links to ``/dev/zero``, FIFOs, oversized counters)
would cost unbounded memory or block when read naively: the battery runs them in a child
process under a time limit and checks its peak memory.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import struct
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from battery_lines import _both, _remove, _write
from numpy.lib import format as npy_format

OK, PARTIAL, ERROR = "ok", "partial", "error"
#: the commands of the battery, each run on the same damaged copy, in this order (``report``
#: saves the report it rebuilds, so it comes last; the text run then reads what it saved)
COMMANDS = ("watch", "plot", "report --json", "report")

#: the bomb: an ``.npy`` member declaring (and deflating to) this many bytes of zeros
BOMB_BYTES = 2047 << 20


# -- damaging a copy ---------------------------------------------------------------------------

def good_trace(d: Path, agent: int) -> dict[str, Any]:
    """Agent ``agent``'s trace in the (still good) copy ``d``, as its arrays (``meta`` parsed)."""
    with np.load(d / "agents" / f"agent-{agent}.npz", allow_pickle=False) as z:
        tr = {k: z[k] for k in z.files}
    tr["meta"] = json.loads(str(tr["meta"]))
    return tr


def save_trace(path: Path, tr: dict[str, Any]) -> None:
    arrays = {k: (np.array(json.dumps(v)) if k == "meta" and not isinstance(v, np.ndarray)
                  else np.asarray(v)) for k, v in tr.items()}
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    path.write_bytes(buf.getvalue())


def edit_trace(agent: int, edit: Callable[[dict[str, Any]], None]) -> Callable[[Path], None]:
    """Rewrite agent ``agent``'s trace with ``edit`` applied to its arrays."""
    def do(d: Path) -> None:
        tr = good_trace(d, agent)
        edit(tr)
        save_trace(d / "agents" / f"agent-{agent}.npz", tr)
    return do


def edit_meta(agent: int, **changes: Any) -> Callable[[Path], None]:
    def edit(tr: dict[str, Any]) -> None:
        tr["meta"].update(changes)
    return edit_trace(agent, edit)


def set_array(agent: int, name: str, make: Callable[[np.ndarray], np.ndarray]
              ) -> Callable[[Path], None]:
    def edit(tr: dict[str, Any]) -> None:
        tr[name] = make(tr[name])
    return edit_trace(agent, edit)


def truncate(rel: str, keep: float = 0.5) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        p = d / rel
        data = p.read_bytes()
        p.write_bytes(data[:int(len(data) * keep)])
    return do


def copy_file(src: str, dst: str) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        shutil.copyfile(d / src, d / dst)
    return do


def symlink(rel: str, target: str) -> Callable[[Path], None]:
    """``rel`` replaced by a link to ``target`` (absolute, or relative to the copy)."""
    def do(d: Path) -> None:
        p = d / rel
        p.unlink(missing_ok=True)
        p.symlink_to(target if target.startswith("/") else d / target)
    return do


def fifo(rel: str) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        p = d / rel
        p.unlink(missing_ok=True)
        os.mkfifo(p)
    return do


def a_directory(rel: str) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        p = d / rel
        p.unlink(missing_ok=True)
        p.mkdir()
    return do


def unreadable(rel: str) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        os.chmod(d / rel, 0)
    return do


def control_key(run_id: str) -> Callable[[Path], None]:
    """A ``control.key`` naming another run (every trace then is of another run)."""
    from etswarm.protocol.wire.control import CONTROL_KEY_SIZE, ControlKeyRecord

    return _write("control.key", ControlKeyRecord(run_id, bytes(CONTROL_KEY_SIZE)).encode())


def journal_of(agent: int, *, keep_bytes: int | None = None) -> Callable[[Path], None]:
    """Agent ``agent``'s trace as its journal (``agent-<i>.npz.journal``, written by the
    agents' own :class:`Journal`), cut to ``keep_bytes`` when given."""
    def do(d: Path) -> None:
        from etswarm.agents.records.journal import Journal, journal_path
        from etswarm.agents.records.trace import TraceRecorder, load_trace

        path = d / "agents" / f"agent-{agent}.npz"
        j = Journal(journal_path(path), TraceRecorder.from_trace(load_trace(path)))
        j.flush()
        j.close()
        if keep_bytes is not None:
            truncate(f"agents/agent-{agent}.npz.journal", 1.0)(d)
            p = journal_path(path)
            p.write_bytes(p.read_bytes()[:keep_bytes])
    return do


def other_plan(d: Path) -> None:
    """The plan of the same scenario with 100 steps (so another digest)."""
    from etswarm.protocol.problem import Problem

    p = Problem.load(d / "plan.npz")
    (d / "plan.npz").write_bytes(p.with_steps(p.steps // 2).to_npz_bytes())


def nested_json(depth: int) -> str:
    return "[" * depth + "]" * depth


# -- a decompression bomb, built without holding it --------------------------------------------

def _zip_entry(name: bytes, crc: int, csize: int, usize: int, offset: int
               ) -> tuple[bytes, bytes]:
    """The local header and the central directory record of a deflated member."""
    local = struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0x21, crc, csize, usize,
                        len(name), 0) + name
    central = struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0x21, crc, csize,
                          usize, len(name), 0, 0, 0, 0, 0, offset) + name
    return local, central


def write_bomb(path: Path, keep: Path | None = None, member: str = "eta",
               nbytes: int = BOMB_BYTES) -> None:
    """An ``.npz`` at ``path`` of a few MB whose member ``member`` deflates to an ``.npy`` of
    ``nbytes`` of float64 zeros (and the other members of the archive ``keep``, unchanged).

    The deflate stream is one block of the ``.npy`` header and one block of 1 MiB of zeros
    repeated (each after a full flush, so the blocks are byte-identical): written in a second,
    never decompressed here. The zip's CRC is the real one."""
    assert nbytes % (1 << 20) == 0
    chunk = bytes(1 << 20)
    header = io.BytesIO()
    npy_format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                               "shape": (nbytes // 8,)})
    head = header.getvalue()
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    head_block = co.compress(head) + co.flush(zlib.Z_FULL_FLUSH)
    zero_block = co.compress(chunk) + co.flush(zlib.Z_FULL_FLUSH)
    tail = co.flush()
    crc = zlib.crc32(head)
    for _ in range(nbytes >> 20):
        crc = zlib.crc32(chunk, crc)
    repeats = nbytes >> 20
    csize = len(head_block) + repeats * len(zero_block) + len(tail)
    usize = len(head) + nbytes
    others: list[tuple[zipfile.ZipInfo, bytes]] = []
    if keep is not None:
        with zipfile.ZipFile(keep) as z:
            others = [(i, z.read(i)) for i in z.infolist() if i.filename != member + ".npy"]
    centrals = []
    with open(path, "wb") as f:
        for info, data in others:                           # stored, as numpy writes them
            local, central = _zip_entry(info.filename.encode(), zlib.crc32(data), len(data),
                                        len(data), f.tell())
            f.write(local[:8] + struct.pack("<H", 0) + local[10:])   # method 0: stored
            f.write(data)
            centrals.append(central[:10] + struct.pack("<H", 0) + central[12:])
        local, central = _zip_entry(f"{member}.npy".encode(), crc, csize, usize, f.tell())
        f.write(local)
        f.write(head_block)
        for _ in range(repeats):
            f.write(zero_block)
        f.write(tail)
        centrals.append(central)
        cd_at = f.tell()
        cd = b"".join(centrals)
        f.write(cd)
        f.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(centrals), len(centrals),
                            len(cd), cd_at, 0))


def bomb(rel: str, member: str = "eta", nbytes: int = BOMB_BYTES) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        write_bomb(d / rel, d / rel if (d / rel).exists() else None, member, nbytes)
    return do


# -- the cases ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One damaged copy: ``damage`` applied to it; ``names`` the file a line must name;
    ``expect`` the outcome per command (:data:`COMMANDS`: watch, plot, report); ``left_out``
    the followers a partial report leaves out; ``note`` whether an OK ``report`` or ``watch``
    names ``names`` in one line (it read the file and did without it)."""

    damage: Callable[[Path], None]
    names: str
    expect: tuple[str, str, str]
    left_out: tuple[int, ...] = ()
    note: tuple[bool, bool, bool] = (False, False, False)       # (watch, plot, report)
    dangerous: bool = False
    needs_non_root: bool = False
    keep_report: bool = False
    partial_says: str | None = None     # an OK report that is partial says this (else: whole)

    def outcome(self, command: str) -> str:
        return self.expect[("watch", "plot", "report").index(command.split()[0])]


NO_REPORT = _remove("report.json")


def _case(damage: Callable[[Path], None], names: str, expect: str, *, left_out: tuple[int, ...]
          = (), note: str = "", keep_report: bool = False, dangerous: bool = False,
          needs_non_root: bool = False, partial_says: str | None = None) -> Case:
    """``expect``: three letters O/P/E for watch, plot, report; ``note``: the commands that
    name the damaged file in a note ("w", "p", "r")."""
    letters = {"O": OK, "P": PARTIAL, "E": ERROR}
    steps = damage if keep_report else _both(NO_REPORT, damage)
    return Case(steps, names, tuple(letters[c] for c in expect),  # type: ignore[arg-type]
                left_out, ("w" in note, "p" in note, "r" in note), dangerous, needs_non_root,
                keep_report, partial_says)


def _follower(i: int, damage: Callable[[Path], None], *, dangerous: bool = False,
              needs_non_root: bool = False) -> Case:
    """A damaged follower record: replayed without it, no figure, a partial report."""
    return _case(damage, f"agents/agent-{i}.npz", "PEP", left_out=(i,), note="wr",
                 dangerous=dangerous, needs_non_root=needs_non_root)


def _plan(damage: Callable[[Path], None], *, dangerous: bool = False,
          needs_non_root: bool = False) -> Case:
    return _case(damage, "plan.npz", "EEE", dangerous=dangerous, needs_non_root=needs_non_root)


def _report_json(damage: Callable[[Path], None], *, dangerous: bool = False,
                 needs_non_root: bool = False) -> Case:
    """A damaged report.json: report refuses it (naming it); replay and figure do not need
    it."""
    return _case(damage, "report.json", "OOE", keep_report=True, dangerous=dangerous,
                 needs_non_root=needs_non_root)


def _telemetry(damage: Callable[[Path], None], *, dangerous: bool = False) -> Case:
    """A damaged telemetry.csv: left out of the replay and the rebuilt report (a note)."""
    return _case(damage, "telemetry.csv", "OOO", note="wr", dangerous=dangerous)


def _nan_row(eta: np.ndarray) -> np.ndarray:
    eta = eta.copy()
    eta[eta.shape[0] // 2] = np.nan
    return eta


def _tx_out_of_run(tx: np.ndarray) -> np.ndarray:
    return np.full_like(tx, 10**6)


def _rx_stranger(rx: np.ndarray) -> np.ndarray:
    return np.full_like(rx, 3)          # follower 1 hears the leader and follower 4 only


def _edit_report(**changes: Any) -> Callable[[Path], None]:
    def do(d: Path) -> None:
        p = d / "report.json"
        p.write_text(json.dumps({**json.loads(p.read_text()), **changes}))
    return do


_LEADER = "the leader's samples rebuilt from the plan"

#: name -> case; the file damaged is the first word
CASES: dict[str, Case] = {
    # plan.npz: nothing can be checked without it
    "plan.npz missing": _plan(_remove("plan.npz")),
    "plan.npz empty": _plan(_write("plan.npz", b"")),
    "plan.npz truncated": _plan(truncate("plan.npz")),
    "plan.npz garbage": _plan(_write("plan.npz", b"\x93NUMPY garbage" * 10)),
    "plan.npz a text file": _plan(_write("plan.npz", "[scenario]\nname = 'x'\n")),
    "plan.npz of the wrong type (a trace)": _plan(copy_file("agents/agent-1.npz", "plan.npz")),
    "plan.npz a link to /etc/passwd": _plan(symlink("plan.npz", "/etc/passwd")),
    "plan.npz a link to /dev/zero": _plan(symlink("plan.npz", "/dev/zero"), dangerous=True),
    "plan.npz a dangling link": _plan(symlink("plan.npz", "/nonexistent/plan.npz")),
    "plan.npz a directory": _plan(a_directory("plan.npz")),
    "plan.npz a FIFO": _plan(fifo("plan.npz"), dangerous=True),
    "plan.npz a decompression bomb": _plan(bomb("plan.npz", "S"), dangerous=True),
    "plan.npz unreadable": _plan(unreadable("plan.npz"), needs_non_root=True),
    # a whole plan, of another run: every trace is refused by its digest
    "plan.npz of another run": _plan(other_plan),
    # agents/agent-<i>.npz of a follower: that follower is left out
    "agent-1.npz missing": _follower(1, _remove("agents/agent-1.npz")),
    "agent-1.npz empty": _follower(1, _write("agents/agent-1.npz", b"")),
    "agent-1.npz truncated": _follower(1, truncate("agents/agent-1.npz")),
    "agent-1.npz cut to its last byte": _follower(1, truncate("agents/agent-1.npz", 0.999)),
    "agent-1.npz garbage": _follower(1, _write("agents/agent-1.npz", os.urandom(2000))),
    "agent-1.npz of the wrong type (the plan)": _follower(1, copy_file("plan.npz",
                                                                       "agents/agent-1.npz")),
    "agent-1.npz eta of the wrong shape": _follower(1, set_array(1, "eta", lambda a: a[:-1])),
    "agent-1.npz eta of the wrong type": _follower(1, set_array(
        1, "eta", lambda a: a.astype(np.int64))),
    "agent-1.npz eta all NaN": _follower(1, set_array(1, "eta", lambda a: np.full_like(a,
                                                                                      np.nan))),
    "agent-1.npz eta one NaN row": _follower(1, set_array(1, "eta", _nan_row)),
    "agent-1.npz eta infinite": _follower(1, set_array(1, "eta",
                                                       lambda a: np.full_like(a, np.inf))),
    "agent-1.npz tick_late_ns missing": _follower(1, edit_trace(
        1, lambda tr: tr.pop("tick_late_ns"))),
    "agent-1.npz tx_step beyond the run": _follower(1, set_array(1, "tx_step", _tx_out_of_run)),
    "agent-1.npz rx_sender not a neighbour": _follower(1, set_array(1, "rx_sender",
                                                                    _rx_stranger)),
    "agent-2.npz a copy of agent 1's": _follower(2, copy_file("agents/agent-1.npz",
                                                              "agents/agent-2.npz")),
    "agent-2.npz a link to agent 1's": _follower(2, symlink("agents/agent-2.npz",
                                                            "agents/agent-1.npz")),
    "agent-2.npz agent 1's, relabelled": _follower(2, _both(
        copy_file("agents/agent-1.npz", "agents/agent-2.npz"),
        edit_trace(2, lambda tr: tr.__setitem__("agent", np.array(2))))),
    "agent-3.npz another scenario's digest": _follower(3, edit_meta(3, digest="0123456789abcdef")),
    "agent-3.npz another run id": _follower(3, edit_meta(3, run_id="another-run-1234")),
    "agent-3.npz steps_done 10**18": _follower(3, edit_meta(3, steps_done=10**18),
                                               dangerous=True),
    "agent-3.npz steps_done 'lots'": _follower(3, edit_meta(3, steps_done="lots")),
    "agent-3.npz steps 10**18": _follower(3, edit_meta(3, steps=10**18), dangerous=True),
    "agent-3.npz invalid -1": _follower(3, edit_meta(3, invalid=-1)),
    "agent-3.npz meta not JSON": _follower(3, edit_trace(
        3, lambda tr: tr.__setitem__("meta", np.array("{not json")))),
    "agent-3.npz meta nested 100000 deep": _follower(3, edit_trace(
        3, lambda tr: tr.__setitem__("meta", np.array(nested_json(100000))))),
    "agent-3.npz completed but half done": _follower(3, edit_meta(3, steps_done=100)),
    "agent-4.npz a pickled member": _follower(4, edit_trace(
        4, lambda tr: tr.__setitem__("eta_hat", np.array([{"x": 1}], dtype=object)))),
    "agent-4.npz a link to /dev/zero": _follower(4, symlink("agents/agent-4.npz", "/dev/zero"),
                                                 dangerous=True),
    "agent-4.npz a FIFO": _follower(4, fifo("agents/agent-4.npz"), dangerous=True),
    "agent-4.npz a directory": _follower(4, a_directory("agents/agent-4.npz")),
    "agent-4.npz unreadable": _follower(4, unreadable("agents/agent-4.npz"),
                                        needs_non_root=True),
    "agent-1.npz a decompression bomb": _follower(1, bomb("agents/agent-1.npz"),
                                                  dangerous=True),
    # a smaller one, within the file size a trace can have: refused by what its member declares
    "agent-2.npz a 256 MiB bomb of a trace's size": _follower(
        2, bomb("agents/agent-2.npz", nbytes=256 << 20), dangerous=True),
    # the leader's record: its samples are rebuilt from the plan, exactly
    "agent-0.npz missing": _case(_remove("agents/agent-0.npz"), "agents/agent-0.npz", "OOO",
                                 note="wr", partial_says=_LEADER),
    "agent-0.npz garbage": _case(_write("agents/agent-0.npz", b"junk"), "agents/agent-0.npz",
                                 "OOO", note="wr", partial_says=_LEADER),
    "agent-0.npz v all NaN": _case(set_array(0, "v", lambda a: np.full_like(a, np.nan)),
                                   "agents/agent-0.npz", "OOO", note="wr", partial_says=_LEADER),
    # the run as a whole
    "agents/ missing": _case(_remove("agents"), "agents/", "EEE"),
    "agents/ a file": _case(_both(_remove("agents"), _write("agents", b"x")), "agents/", "EEE"),
    "agents/ every trace garbage": _case(_both(*(_write(f"agents/agent-{i}.npz", b"junk")
                                                 for i in range(5))), "agents/agent-", "EEE"),
    "control.key of another run": _case(control_key("another-run-1234"), "agents/agent-",
                                        "EEE"),
    "agents/ every trace of another plan": _plan(_both(*(edit_meta(i, digest="0123456789abcdef")
                                                         for i in range(5)))),
    # journals (agents/agent-<i>.npz.journal, written while an agent runs)
    # (a replay uses the whole trace and says nothing of the journal; the report names it)
    "agent-1.npz.journal garbage": _case(_write("agents/agent-1.npz.journal", b"junk" * 10),
                                         "agents/agent-1.npz.journal", "OOO", note="r"),
    "agent-1.npz.journal a link to /dev/zero": _case(
        symlink("agents/agent-1.npz.journal", "/dev/zero"), "agents/agent-1.npz.journal",
        "OOO", note="r", dangerous=True),
    "agent-1.npz.journal instead of the trace": _case(
        _both(journal_of(1), _remove("agents/agent-1.npz")), "agents/agent-1.npz.journal",
        "OOO", partial_says="agents 1 did not complete"),
    "agent-1.npz.journal torn, instead of the trace": _case(
        _both(journal_of(1, keep_bytes=3000), _remove("agents/agent-1.npz")),
        "agents/agent-1.npz.journal", "PEP", left_out=(1,), note="wr"),
    "agent-2.npz.journal another agent's": _case(
        _both(journal_of(1), _remove("agents/agent-2.npz"),
              lambda d: os.replace(d / "agents/agent-1.npz.journal",
                                   d / "agents/agent-2.npz.journal")),
        "agents/agent-2.npz.journal", "PEP", left_out=(2,), note="wr"),
    # telemetry.csv: only the replay's telemetry needs it
    "telemetry.csv garbage": _telemetry(_write("telemetry.csv", os.urandom(300))),
    "telemetry.csv truncated mid-row": _telemetry(truncate("telemetry.csv", 0.7)),
    "telemetry.csv wrong header": _telemetry(_write("telemetry.csv", "a,b,c\n1,2,3\n")),
    "telemetry.csv a link to /dev/zero": _telemetry(symlink("telemetry.csv", "/dev/zero"),
                                                    dangerous=True),
    "telemetry.csv a FIFO": _telemetry(fifo("telemetry.csv"), dangerous=True),
    # report.json: the saved report, only 'report' reads it
    "report.json truncated": _report_json(truncate("report.json")),
    "report.json 100000 nested brackets": _report_json(_write("report.json",
                                                              nested_json(100000))),
    "report.json not UTF-8": _report_json(_write("report.json", b'{"run": "\xff\xfe"}')),
    "report.json a link to /dev/zero": _report_json(symlink("report.json", "/dev/zero"),
                                                    dangerous=True),
    "report.json a FIFO": _report_json(fifo("report.json"), dangerous=True),
    "report.json a link to another file": _report_json(symlink("report.json",
                                                               "agents/agent-1.npz")),
    "report.json a directory": _report_json(a_directory("report.json")),
    "report.json unreadable": _report_json(unreadable("report.json"), needs_non_root=True),
    "report.json of another scenario": _report_json(_edit_report(scenario="paper-example-1")),
    "report.json matches_reference a string": _report_json(_edit_report(matches_reference="yes")),
    # report.json kept, a trace damaged: report shows the saved report; the others refuse
    "agent-1.npz eta all NaN, report.json kept": _case(
        set_array(1, "eta", lambda a: np.full_like(a, np.nan)), "agents/agent-1.npz", "PEO",
        left_out=(1,), note="w", keep_report=True),
    # the tables written with the report: no command reads them back
    "events.csv garbage": _case(_write("events.csv", os.urandom(100)), "events.csv", "OOO",
                                keep_report=True),
    "error.csv missing": _case(_remove("error.csv"), "error.csv", "OOO", keep_report=True),
    "wire.csv a link to /dev/zero": _case(symlink("wire.csv", "/dev/zero"), "wire.csv", "OOO",
                                          dangerous=True, keep_report=True),
    "report.png truncated": _case(truncate("report.png"), "report.png", "OOO",
                                  keep_report=True),
}
