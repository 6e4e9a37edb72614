"""Operating-system hooks of an agent process: die with the runner, real-time scheduling."""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys

__all__ = ["set_parent_death_signal", "set_realtime_priority", "EXIT_ABORTED"]

log = logging.getLogger("etswarm.agent")

#: exit code of an agent whose run was stopped (or whose runner vanished) before the end
EXIT_ABORTED = 3


def set_realtime_priority(priority: int) -> bool:
    """Switch this process to ``SCHED_FIFO`` at ``priority`` before any thread is started, so
    Zenoh's threads inherit it. Returns ``False`` (and logs) where it is not permitted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError) as exc:
        log.warning("cannot use SCHED_FIFO priority %d: %s; running at normal priority",
                    priority, exc)
        return False
    return True


def set_parent_death_signal(parent_pid: int) -> None:
    """Ask Linux for SIGTERM when the parent dies; exit now if it already has."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except OSError:
            pass
    if os.getppid() != parent_pid:
        raise SystemExit(EXIT_ABORTED)
