"""Ctrl-C that acts at once: the work of a command runs in a forked child, this process waits.

A KeyboardInterrupt reaches Python code only between bytecodes of the main thread, and some
LAPACK calls of scipy (``eig`` with eigenvectors, ``schur``) hold the GIL for seconds or minutes
on large matrices, so no handler, thread or chunking inside the process can answer a Ctrl-C
during them. :func:`run_supervised` therefore forks: the child does the work (and prints, and
writes its files atomically) with SIGINT ignored; the parent only waits. On SIGINT or SIGTERM
the parent kills the child, prints one line and returns 130 within milliseconds. The child dies
with the parent (``PR_SET_PDEATHSIG``) if the parent is killed.

Used by the console entry point for the commands that compute (``analyze``, ``simulate``,
``plot``, ``report``); ``run``, ``watch`` and ``agent`` handle signals themselves (their asyncio
loops stop the swarm cleanly). Without ``os.fork`` (or with ``ETSWARM_NO_FORK=1``) the work runs
in this process.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import traceback
from collections.abc import Callable
from types import FrameType
from typing import TypeVar

T = TypeVar("T")

__all__ = ["run_supervised", "in_child", "INTERRUPTED", "NO_FORK_ENV"]

#: the one line printed when a command is interrupted
INTERRUPTED = "etswarm: interrupted"
NO_FORK_ENV = "ETSWARM_NO_FORK"


class _StopError(Exception):
    """SIGINT or SIGTERM reached the waiting parent."""


def _child(work: Callable[[], int]) -> None:
    """In the forked child: do the work, flush, and leave without running the parent's
    clean-ups (``os._exit``)."""
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent answers Ctrl-C
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        from etswarm.agents.runtime.oshooks import set_parent_death_signal

        set_parent_death_signal(os.getppid())
        code = int(work() or 0)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # a bug: show it as the process would have
        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(code)


def run_supervised(work: Callable[[], int]) -> int:
    """``work()`` in a forked child (module docstring); its exit code, or 130 when interrupted."""
    if not hasattr(os, "fork") or os.environ.get(NO_FORK_ENV):
        return work()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()

    def stop(signum: int, frame: FrameType | None) -> None:
        raise _StopError

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    pid, parent = 0, os.getpid()
    gc.freeze()   # the imported modules' objects leave the collector: fewer copy-on-write faults
    try:
        try:
            pid = os.fork()
            if pid == 0:
                _child(work)
            _, status = os.waitpid(pid, 0)
        except _StopError:
            if pid == 0 and os.getpid() != parent:    # the child, before _child's handlers
                os._exit(130)
            if pid:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            print(INTERRUPTED, file=sys.stderr, flush=True)
            return 130
    finally:
        gc.unfreeze()
        for s, h in old.items():
            signal.signal(s, h)
    code = os.waitstatus_to_exitcode(status)
    if code < 0:
        name = signal.Signals(-code).name
        hint = " (out of memory? the kernel ends the largest process)" if -code == 9 else ""
        print(f"etswarm: error: the computation was killed by {name}{hint}", file=sys.stderr)
        return 1
    return code


def in_child(compute: Callable[[], T]) -> T:
    """``compute()`` in a forked child, its result pickled back: a KeyboardInterrupt reaches this
    process at once even while the child is inside LAPACK (the child is then killed). For
    heavy, pure computations before anything with threads or sockets exists (the bound that
    ``etswarm run`` computes before it starts the swarm)."""
    import pickle

    if not hasattr(os, "fork") or os.environ.get(NO_FORK_ENV):
        return compute()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        code = 0
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                payload = pickle.dumps((True, compute()))
            except BaseException as exc:  # handed to the parent, raised there
                payload = pickle.dumps((False, exc))
            with os.fdopen(w, "wb") as f:
                f.write(payload)
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    os.close(w)
    try:
        with os.fdopen(r, "rb") as f:
            data = f.read()
        os.waitpid(pid, 0)
    except BaseException:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, 0)
        raise
    if not data:
        raise RuntimeError("the computation's child process died without a result")
    ok, value = pickle.loads(data)
    if not ok:
        raise value
    return value  # type: ignore[no-any-return]
