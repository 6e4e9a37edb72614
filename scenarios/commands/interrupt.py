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

One rule for every command and every moment (``docs/cli-errors.md``): SIGINT and SIGTERM end it
with exit code 130 and one line (``etswarm: interrupted``, ``... by SIGTERM``). The console
entry point calls :func:`install_handlers` first, so that SIGTERM, like SIGINT, raises
(:class:`Interrupted`) instead of killing the process without a word while its modules are
still being imported; :func:`deferred_signals` holds a signal back while a command writes what
it has (the run's report), and only a second one cuts that short.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import traceback
from collections.abc import Callable, Iterator
from types import FrameType
from typing import TypeVar

T = TypeVar("T")

__all__ = ["run_supervised", "in_child", "INTERRUPTED", "NO_FORK_ENV", "Interrupted",
           "install_handlers", "deferred_signals", "interrupted_line", "signal_name",
           "signal_number", "check_interrupted",
           "EXIT_INTERRUPTED"]

#: the exit code of an interrupted command, for SIGINT and SIGTERM alike
EXIT_INTERRUPTED = 130

#: the one line printed when a command is interrupted
INTERRUPTED = "etswarm: interrupted"
NO_FORK_ENV = "ETSWARM_NO_FORK"


class _StopError(Exception):
    """SIGINT or SIGTERM reached the waiting parent."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM (``signum``) reached this process."""

    def __init__(self, signum: int = signal.SIGINT):
        self.signum = int(signum)
        super().__init__(signal_name(signum))


def signal_name(signum: int) -> str:
    """``SIGINT``, ``SIGTERM``."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def signal_number(name: str) -> int:
    """``"SIGTERM"`` -> 15."""
    return int(getattr(signal, name, signal.SIGINT))


def interrupted_line(exc: BaseException | int | None = None) -> str:
    """The one line of an interrupted command: ``etswarm: interrupted`` (SIGINT, Ctrl-C) or
    ``etswarm: interrupted by SIGTERM``."""
    signum = exc if isinstance(exc, int) else getattr(exc, "signum", signal.SIGINT)
    return INTERRUPTED if signum == signal.SIGINT else f"{INTERRUPTED} by {signal_name(signum)}"


#: the signal :func:`install_handlers` saw (also when the exception it raised was swallowed
#: by a bare ``except:`` in an imported library: :func:`check_interrupted` raises it again)
_pending: list[int] = []


def _raise(signum: int, frame: FrameType | None) -> None:
    _pending.append(signum)
    raise Interrupted(signum)


def check_interrupted() -> None:
    """Raise :class:`Interrupted` if a signal came (since :func:`install_handlers`) whose
    exception did not end the command — called between the stages of a command."""
    if _pending:
        raise Interrupted(_pending[0])


def install_handlers() -> None:
    """SIGINT and SIGTERM raise :class:`Interrupted` (a ``KeyboardInterrupt``) in this process
    from now on (the console entry point, before the commands are imported)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _raise)


class _Deferred:
    """What :func:`deferred_signals` saw: the first signal held back (``None``: none)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    @property
    def received(self) -> bool:
        return self.signum is not None


@contextlib.contextmanager
def deferred_signals() -> Iterator[_Deferred]:
    """Within the block the first SIGINT or SIGTERM is only noted (``.signum``), a second one
    raises :class:`Interrupted`; the handlers before are restored after it."""
    state = _Deferred()

    def note(signum: int, frame: FrameType | None) -> None:
        if state.signum is None:
            state.signum = signum
        else:
            raise Interrupted(signum)

    old = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, h in old.items():
            signal.signal(s, h)


#: set in the forked child of :func:`run_supervised`: the parent says the one line
_SUPERVISED_CHILD = False


def in_supervised_child() -> bool:
    """Whether this process is the worker of :func:`run_supervised` (its parent prints the one
    line of an interruption; the child must stay silent)."""
    return _SUPERVISED_CHILD


def _child(work: Callable[[], int]) -> None:
    """In the forked child: do the work, flush, and leave without running the parent's
    clean-ups (``os._exit``)."""
    global _SUPERVISED_CHILD
    _SUPERVISED_CHILD = True
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent answers Ctrl-C
        signal.signal(signal.SIGTERM, _raise)             # the parent's stop: clean up, leave
        from etswarm.agents.runtime.oshooks import set_parent_death_signal

        set_parent_death_signal(os.getppid())
        code = int(work() or 0)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except Interrupted:       # stopped by the parent: files being written removed their temps
        code = EXIT_INTERRUPTED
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

    got: list[int] = []

    def stop(signum: int, frame: FrameType | None) -> None:
        got.append(signum)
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
                _end_child(pid)
            print(interrupted_line(got[0] if got else None), file=sys.stderr, flush=True)
            return EXIT_INTERRUPTED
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


#: a stopped child has this long to leave by itself (and remove a file it was writing)
CHILD_GRACE_S = 0.25


def _end_child(pid: int) -> None:
    """SIGTERM (the child removes what it was writing and leaves), SIGKILL after
    :data:`CHILD_GRACE_S` (a child inside LAPACK cannot answer), reaped either way."""
    import time

    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + CHILD_GRACE_S
    while time.monotonic() < deadline:
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return
        if done:
            return
        time.sleep(0.005)
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)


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
