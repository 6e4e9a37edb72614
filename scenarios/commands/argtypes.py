"""Argument types and shared options of the ``etswarm`` commands.

The checks themselves are in :mod:`etswarm.agents.argchecks` (one copy for this command and
the agent entry point); here they become ``argparse`` types, whose errors argparse reports as
the option's (``--h: must be a finite number > 0, got 'nan'``, exit 2). :func:`add_model_options`
and :func:`add_force_option` add the options that several commands share, so that they read
the same everywhere (``analyze``, ``simulate`` and ``run`` take ``--h`` and ``--mu``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from etswarm.agents import argchecks as spec_args
from etswarm.agents.argchecks import argtype, check_int, check_number
from etswarm.protocol.archive import describe_os_error
from etswarm.protocol.wire import idranges

__all__ = ["positive_float", "positive_int", "fraction", "rt_priority", "lead_seconds",
           "timeout_seconds", "file_descriptor", "run_id", "listen_endpoint",
           "connect_endpoint", "agent_ids", "agents_per_process", "sweep_range", "output_file",
           "output_dir", "check_writable",
           "figure_file", "add_model_options", "add_force_option", "add_bound_options",
           "FIGURE_SUFFIXES", "MAX_AGENT_IDS"]

positive_float = argtype(spec_args.positive_float, "positive_float")
positive_int = argtype(spec_args.positive_int, "positive_int")
run_id = argtype(spec_args.check_run_id, "run_id")
listen_endpoint = argtype(spec_args.check_listen_endpoint, "listen_endpoint")
connect_endpoint = argtype(spec_args.check_connect_endpoint, "connect_endpoint")
fraction = argtype(lambda t: check_number(t, lo=0.0, hi=1.0, lo_open=True), "fraction")
#: SCHED_FIFO priorities on Linux
rt_priority = argtype(lambda t: check_int(t, lo=1, hi=99), "rt_priority")
#: seconds from the start message to t0: more than an hour is a typo
lead_seconds = argtype(lambda t: check_number(t, lo=0.0, hi=3600.0, lo_open=True),
                       "lead_seconds")
#: a wait of at most a day
timeout_seconds = argtype(lambda t: check_number(t, lo=0.0, hi=86400.0, lo_open=True),
                          "timeout_seconds")

#: an open file descriptor number (hidden options between etswarm's own processes)
file_descriptor = argtype(lambda t: check_int(t, lo=0, hi=1 << 20), "file_descriptor")

#: what matplotlib writes (by the file's suffix)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif",
                   ".tiff", ".webp", ".pgf")
#: ids one --remote may name (a swarm is smaller)
MAX_AGENT_IDS = idranges.MAX_AGENT_IDS
#: ``"3,4"`` or ``"2-5"`` -> agent ids (0 is the leader), by
#: :func:`etswarm.protocol.wire.idranges.parse_agent_ids`
agent_ids = argtype(idranges.parse_agent_ids, "agent_ids")


def _per_process(text: str) -> int | str:
    """``auto`` or an integer >= 1 (agents per process)."""
    if text.strip() == "auto":
        return "auto"
    try:
        return check_int(text, lo=1)
    except ValueError:
        raise ValueError(f"expected an integer >= 1 or auto (agents in one process), got "
                         f"{text!r}") from None


agents_per_process = argtype(_per_process, "agents_per_process")


def _sweep_range(text: str) -> tuple[float, float, int]:
    """``H0:H1:N`` with ``0 < H0 < H1`` finite and an integer ``N >= 2``."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"expected H0:H1:N such as 1e-4:0.1:1000, got {text!r}")
    try:
        h0 = check_number(parts[0], lo=0.0, lo_open=True)
        h1 = check_number(parts[1], lo=0.0, lo_open=True)
        n = check_int(parts[2], lo=2)
    except ValueError as exc:
        raise ValueError(f"{exc} in {text!r}; expected H0:H1:N with 0 < H0 < H1 and N >= 2, "
                         "e.g. 1e-4:0.1:1000") from None
    if not h0 < h1:
        raise ValueError(f"needs H0 < H1, got {text!r}; e.g. 1e-4:0.1:1000")
    return h0, h1, n


sweep_range = argtype(_sweep_range, "sweep_range")


def _no_file_on_the_way(p: Path, text: str) -> None:
    for parent in p.parents:
        if parent.exists() and not parent.is_dir():
            raise ValueError(f"{str(parent)!r} in {text!r} is a file, not a directory; give a "
                             "path under a directory")


#: the longest suffix a command adds to an output prefix (``.png``, ``.svg``, ``.csv``)
_SUFFIX_ROOM = 4


#: the longest file name on the usual file systems (ext4, xfs, tmpfs, btrfs)
_NAME_MAX = 255


def _long_names(text: str) -> None:
    """Names longer than any file system takes, refused before a ``stat`` fails on them."""
    for name in Path(text).parts:
        if len(os.fsencode(name)) > _NAME_MAX:
            raise ValueError(f"the name {name[:24]!r}... is {len(os.fsencode(name))} bytes, "
                             f"more than the {_NAME_MAX} a file name can have; give a shorter "
                             "name")


def _lexists(p: Path, text: str) -> bool:
    try:
        os.lstat(p)
    except FileNotFoundError:
        return False
    except OSError as exc:          # ENAMETOOLONG, ELOOP, EACCES on the way ...
        raise ValueError(f"{text!r}: {describe_os_error(exc)}; give another path") from None
    return True


def check_writable(p: Path, text: str, *, room: int = 0) -> None:
    """That ``p`` (a file or a directory, new or not) can be written, checked before any work:
    the whole path within PATH_MAX, every name still to be made within the file system's
    NAME_MAX (``room``: characters a suffix will add to the last one), and the nearest existing
    directory takes a new file (tried: a probe file made and removed, so a read-only or special
    file system such as ``/proc`` or ``/sys`` is found out now, not after the run)."""
    absolute = Path(os.path.abspath(p))
    if len(os.fsencode(absolute)) + room >= 4096:
        raise ValueError(f"{text!r} is a path of {len(str(absolute))} characters, more than "
                         "the 4095 a path can have; give a shorter one")
    existing, new = absolute, []
    while not _lexists(existing, text):
        new.append(existing.name)
        existing = existing.parent
    if not existing.is_dir():
        return                              # a file on the way: _no_file_on_the_way says so
    try:
        limit = int(os.pathconf(existing, "PC_NAME_MAX"))
    except (OSError, ValueError):
        limit = _NAME_MAX
    for j, name in enumerate(new):
        size = len(os.fsencode(name)) + (room if j == 0 else 0)
        if size > limit:
            raise ValueError(f"the name {name[:24]!r}... would be {size} bytes, more than the "
                             f"{limit} this file system allows; give a shorter name")
    try:
        fd, probe = tempfile.mkstemp(prefix=".etswarm-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(f"cannot write in {str(existing)!r}: {describe_os_error(exc)}; give a "
                         "directory you can write to") from None


def _output_file(text: str) -> Path:
    """A file to write (or the prefix of several): not a directory, under directories (created
    as needed), in a place that can be written."""
    if not text:
        raise ValueError("is empty; give a file name")
    _long_names(text)
    p = Path(text)
    if p.is_dir():
        raise ValueError(f"{text!r} is a directory; give a file name in it")
    _no_file_on_the_way(p, text)
    check_writable(p, text, room=_SUFFIX_ROOM)
    return p


def _figure_file(text: str) -> Path:
    p = _output_file(text)
    if p.suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"{text!r} has no figure suffix; end it with one of "
                         f"{', '.join(FIGURE_SUFFIXES[:4])} ... (e.g. map.png)")
    return p


def _output_dir(text: str) -> Path:
    """A directory to write into: absent (created) or a directory."""
    if not text:
        raise ValueError("is empty; give a directory")
    _long_names(text)
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{text!r} exists and is not a directory; give a new or an existing "
                         "directory")
    _no_file_on_the_way(p, text)
    check_writable(p, text)
    return p


output_file = argtype(_output_file, "output_file")
figure_file = argtype(_figure_file, "figure_file")
output_dir = argtype(_output_dir, "output_dir")


def add_model_options(p: argparse.ArgumentParser, *, steps: bool = True) -> None:
    """``--h``, ``--mu`` (and ``--steps``): overrides of the scenario's model, validated."""
    p.add_argument("--h", type=positive_float, help="sampling period (default: the scenario's)")
    p.add_argument("--mu", type=positive_float, help="observer gain (default: the scenario's)")
    if steps:
        p.add_argument("--steps", type=positive_int, default=None, metavar="K",
                       help="horizon in steps (default: the scenario's)")


def add_force_option(p: argparse.ArgumentParser) -> None:
    """``--force``: run a pathological h or an infeasible mu anyway (the report says so)."""
    p.add_argument("--force", action="store_true",
                   help="run even if h is pathological or mu outside the feasible interval "
                        "(Theorem 1); the report then says \"forced\": true, with the reasons")


def add_bound_options(p: argparse.ArgumentParser) -> None:
    """``--beta-steps`` and ``--no-bound``: Theorem 3's beta scan, capped or skipped."""
    p.add_argument("--beta-steps", type=positive_int, default=None, metavar="K",
                   help="powers of F the scan for Theorem 3's beta may take (default: about "
                        "4e10 flops' worth, at most 200000; a count, so reports are the same "
                        "on every machine)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip Theorem 3's bound (the dense N n x N n matrix F and its beta "
                        "scan): for large swarms")
