"""Clocks for the step schedule: a Linux ``timerfd`` for real runs, a virtual one for tests.

An agent steps on a shared wall-clock schedule: step :math:`k` starts at
``epoch + k * h * time_scale`` where ``epoch`` is a Unix time (ns) sent by the runner. A clock
maps that Unix time to its own monotonic base once (:meth:`Clock.from_unix`) and then waits for
absolute instants of that base, so a wall-clock step of NTP during the run does not move the
schedule.

* :class:`TimerfdClock` — ``timerfd_create(CLOCK_MONOTONIC)`` through ``ctypes`` (Python 3.11 has
  no ``os.timerfd_create``), armed one-shot at an absolute instant (``TFD_TIMER_ABSTIME``) and
  registered with ``loop.add_reader``: it wakes within ~50–100 µs, where ``asyncio.sleep`` is
  ~0.5 ms late (``/work/shared/ZENOH_NOTES.md``). Falls back to :class:`LoopClock` off Linux.
* :class:`LoopClock` — ``loop.time()`` and ``asyncio.sleep``; with :class:`VirtualTimeLoop` it is
  a virtual clock: time jumps to the next scheduled callback, so a test of thousands of steps
  runs in milliseconds and is exactly reproducible.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import gc
import math
import os
import selectors
import sys
import time
from typing import Protocol

__all__ = ["Clock", "TimerfdClock", "LoopClock", "VirtualTimeLoop", "StepSchedule",
           "real_clock", "steady_gc", "timerfd_available"]


class Clock(Protocol):
    """What the agent needs from time: now, a Unix-time mapping, and absolute waits (ns)."""

    def now_ns(self) -> int: ...

    def from_unix(self, unix_ns: int) -> int: ...

    def unix_now_ns(self) -> int: ...

    async def wait_until(self, t_ns: int) -> int:
        """Wait until ``now_ns() >= t_ns``; return the time of waking."""
        ...

    def close(self) -> None: ...


class StepSchedule:
    """Step ``k`` starts at ``start + k * period``; its receive window closes ``window`` later."""

    def __init__(self, start_ns: int, period_ns: float, window: float = 1.0):
        if not period_ns > 0:
            raise ValueError(f"period must be > 0 ns, got {period_ns!r}")
        if not 0 < window <= 1:
            raise ValueError(f"window must be a fraction of a step in (0, 1], got {window!r}")
        self.start_ns = int(start_ns)
        self.period_ns = float(period_ns)
        self.window = float(window)

    def tick(self, k: int) -> int:
        return self.start_ns + round(k * self.period_ns)

    def deadline(self, k: int) -> int:
        return self.start_ns + round((k + self.window) * self.period_ns)

    def step_at(self, t_ns: int) -> int:
        """The step under way at clock time ``t_ns`` (negative before step 0)."""
        return math.floor((t_ns - self.start_ns) / self.period_ns)


# -- timerfd through libc ------------------------------------------------------------------------
_CLOCK_MONOTONIC = 1
_TFD_NONBLOCK = os.O_NONBLOCK
_TFD_CLOEXEC = 0o2000000
_TFD_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def _libc() -> ctypes.CDLL | None:
    """glibc's ``libc.so.6`` directly: ``ctypes.util.find_library`` runs ``/sbin/ldconfig -p``
    in a child process (~10 ms, at every agent start), so it is only the fallback."""
    if not sys.platform.startswith("linux"):
        return None
    for name in ("libc.so.6", None):
        try:
            if name is None:
                from ctypes.util import find_library

                name = find_library("c")
                if name is None:
                    return None
            libc = ctypes.CDLL(name, use_errno=True)
            libc.timerfd_create  # noqa: B018 - probe the symbol
            libc.timerfd_settime.argtypes = [ctypes.c_int, ctypes.c_int,
                                             ctypes.POINTER(_Itimerspec), ctypes.c_void_p]
            return libc
        except (OSError, AttributeError):
            continue
    return None


_LIBC = _libc()


def timerfd_available() -> bool:
    return _LIBC is not None


class TimerfdClock:
    """CLOCK_MONOTONIC ``timerfd`` armed at absolute instants, woken through ``loop.add_reader``."""

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None):
        if _LIBC is None:
            raise OSError("timerfd is not available on this platform")
        self._loop = loop or asyncio.get_running_loop()
        fd = _LIBC.timerfd_create(_CLOCK_MONOTONIC, _TFD_NONBLOCK | _TFD_CLOEXEC)
        if fd < 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_create: {os.strerror(err)}")
        self._fd = fd
        self._spec = _Itimerspec()              # re-armed in place at every wait
        self._spec_ref = ctypes.byref(self._spec)
        self._settime = _LIBC.timerfd_settime
        self._waiter: asyncio.Future[None] | None = None
        self.overruns = 0  # expirations that found no waiter (should stay 0)
        self._loop.add_reader(fd, self._on_readable)

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def from_unix(self, unix_ns: int) -> int:
        return int(unix_ns) - (time.time_ns() - time.monotonic_ns())

    def unix_now_ns(self) -> int:
        return time.time_ns()

    def _arm(self, t_ns: int) -> None:
        value = self._spec.it_value
        value.tv_sec, value.tv_nsec = divmod(max(int(t_ns), 1), 1_000_000_000)
        if self._settime(self._fd, _TFD_TIMER_ABSTIME, self._spec_ref, None) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_settime: {os.strerror(err)}")

    def _on_readable(self) -> None:
        try:
            os.read(self._fd, 8)
        except BlockingIOError:
            return
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)
        else:
            self.overruns += 1

    async def wait_until(self, t_ns: int) -> int:
        now = time.monotonic_ns()
        if now >= t_ns:
            return now
        self._waiter = self._loop.create_future()
        self._arm(t_ns)
        try:
            await self._waiter
        finally:
            self._waiter = None
        return time.monotonic_ns()

    def close(self) -> None:
        if self._fd >= 0:
            with contextlib.suppress(RuntimeError, ValueError):  # loop already closed
                self._loop.remove_reader(self._fd)
            os.close(self._fd)
            self._fd = -1


class LoopClock:
    """``loop.time()`` in ns and ``asyncio.sleep``; virtual under :class:`VirtualTimeLoop`.

    On a real loop the Unix mapping uses the offset between ``time.time_ns`` and ``loop.time``;
    on a virtual loop Unix time *is* loop time (``virtual=True``).
    """

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None, *,
                 virtual: bool | None = None):
        self._loop = loop or asyncio.get_running_loop()
        self.virtual = isinstance(self._loop, VirtualTimeLoop) if virtual is None else virtual

    def now_ns(self) -> int:
        return round(self._loop.time() * 1e9)

    def from_unix(self, unix_ns: int) -> int:
        if self.virtual:
            return int(unix_ns)
        return int(unix_ns) - (time.time_ns() - self.now_ns())

    def unix_now_ns(self) -> int:
        return self.now_ns() if self.virtual else time.time_ns()

    async def wait_until(self, t_ns: int) -> int:
        now = self.now_ns()
        if now < t_ns:
            fut = self._loop.create_future()
            self._loop.call_at(t_ns / 1e9, _resolve, fut)
            await fut
        return max(self.now_ns(), int(t_ns))

    def close(self) -> None:
        pass


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


def steady_gc() -> None:
    """Keep the garbage collector from stalling steps: move everything alive (modules, the
    plan, numpy, Zenoh's objects: ~49 000 tracked objects in an agent) into the permanent
    generation (``gc.freeze``), so the collector's passes during the run only look at what the
    run allocates. A full pass over an agent's set-up heap took 42 ms here (a loaded machine;
    ~0.3 µs after the freeze), 40 steps at h = 1 ms. No ``gc.collect()`` first: it would cost
    as much at every start, for the few kB of garbage it would free. Young collections stay
    as they are (they are short). Call it once the set-up is done."""
    gc.freeze()


def real_clock(loop: asyncio.AbstractEventLoop | None = None, *,
               steady: bool = True) -> Clock:
    """The precise clock where the platform has one (timerfd), else the loop's clock.

    A real-time run: ``steady`` also calls :func:`steady_gc` (the plan is loaded by then)."""
    if steady:
        steady_gc()
    if timerfd_available():
        return TimerfdClock(loop)
    return LoopClock(loop, virtual=False)


class _VirtualSelector(selectors.DefaultSelector):
    """Never sleeps: ``select(timeout)`` polls, then moves the loop's virtual time on."""

    def __init__(self, loop_ref: list[VirtualTimeLoop]):
        super().__init__()
        self._loop_ref = loop_ref

    def select(self, timeout: float | None = None):  # type: ignore[override]
        ready = super().select(0)
        if not ready and timeout is not None and timeout > 0:
            self._loop_ref[0]._vt += timeout
        elif not ready and timeout is None and not self._loop_ref[0]._allow_block:
            raise RuntimeError("virtual-time loop would block forever: nothing is scheduled")
        return ready


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop whose time is virtual and jumps to the next scheduled callback.

    ``loop.time()`` starts at ``start`` seconds. Use with :class:`LoopClock` and
    ``loop.call_at`` (e.g. a fake transport's delivery delays). Real I/O still works (polled);
    a loop with nothing scheduled and nothing ready raises instead of hanging.
    """

    def __init__(self, start: float = 1000.0):
        ref: list[VirtualTimeLoop] = []
        super().__init__(_VirtualSelector(ref))
        ref.append(self)
        self._vt = float(start)
        self._allow_block = False

    def time(self) -> float:
        return self._vt
