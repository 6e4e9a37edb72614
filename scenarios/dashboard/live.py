"""The dashboard on a terminal: a steady few frames a second, keys, pause, saved frames.

:class:`LiveDashboard` runs as a task on the event loop of whoever watches the run — the runner
of ``etswarm run``, or ``etswarm watch`` — never in an agent. Each frame is
``render(model.snapshot())`` shown with ``rich.live.Live(auto_refresh=False)``; keys are read
from the terminal in cbreak mode (Ctrl-C still interrupts) through ``loop.add_reader``, so
nothing blocks. Theorem 3's bound is computed in a worker thread meanwhile (its beta scan can
take seconds for a large swarm).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
import termios
import time
import tty
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from rich.console import Console
from rich.live import Live

from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bounds import InterEventBound, beta_certified, theorem3_bound
from etswarm.scenarios.dashboard.render import SORT_KEYS, ViewOptions, render
from etswarm.scenarios.dashboard.state import DashboardModel, Snapshot, report_verdict
from etswarm.scenarios.results.numbers import fmt_number, s_star_text

__all__ = ["LiveDashboard", "bound_note", "KeyReader"]

REFRESH_HZ = 4.0


def bound_note(bound: InterEventBound | None) -> str:
    """One line on Theorem 3 for the header."""
    if bound is None:
        return "Theorem 3: not applicable (periodic trigger)"
    if not bound.applicable:
        return f"Theorem 3: {bound.reason}"
    s_star = s_star_text(bound.s_star, applicable=True, x=bound.x)
    cert = "certified" if beta_certified(bound) else "beta scan capped"
    return f"Theorem 3: gamma = {fmt_number(bound.gamma, 6)}, beta = " \
           f"{fmt_number(bound.beta, 6)} ({cert}), " \
           f"s*(h) = {s_star}"


class KeyReader:
    """Single key presses from a terminal, delivered on the loop (a no-op off a terminal)."""

    def __init__(self, on_key: Callable[[str], None], stream: object = None):
        self.on_key = on_key
        self.stream = stream if stream is not None else sys.stdin
        self._fd: int | None = None
        self._saved: list[object] | None = None
        self._buf = ""

    def __enter__(self) -> KeyReader:
        try:
            fd = self.stream.fileno()  # type: ignore[attr-defined]
        except (AttributeError, OSError, ValueError):
            return self
        if not os.isatty(fd):
            return self
        self._fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        asyncio.get_running_loop().add_reader(fd, self._readable)
        return self

    def _readable(self) -> None:
        assert self._fd is not None
        try:
            data = os.read(self._fd, 64).decode(errors="ignore")
        except OSError:
            return
        self._buf += data
        while self._buf:
            if self._buf.startswith("\x1b["):
                if len(self._buf) < 3:
                    return
                key, self._buf = {"C": "right", "D": "left", "A": "up", "B": "down"}.get(
                    self._buf[2], ""), self._buf[3:]
            else:
                key, self._buf = self._buf[0], self._buf[1:]
            if key:
                self.on_key(key)

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._fd)
            if self._saved is not None:
                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)  # type: ignore
            self._fd = None


class LiveDashboard:
    """A full-screen live view of one run (``run(monitor)`` is the task)."""

    def __init__(self, problem: Problem, *, console: Console | None = None,
                 source: str = "live", ascii: bool = False, refresh_hz: float = REFRESH_HZ,
                 save_dir: Path | None = None, keys: bool = True,
                 clock: Callable[[], int] | None = None, time_scale: float | None = None,
                 bound: InterEventBound | None | str = "compute"):
        self.problem = problem
        self.console = console or Console()
        self.source, self.refresh = source, 1.0 / refresh_hz
        self.view = ViewOptions(ascii=ascii, replay=source == "replay")
        self.save_dir = save_dir or Path(".")     # the run directory, when there is one
        self.keys = keys
        self.clock = clock or time.time_ns
        self.time_scale = time_scale
        self.quit = asyncio.Event()
        self.model: DashboardModel | None = None
        self.frame: Snapshot | None = None
        self.handlers: dict[str, Callable[[], None]] = {}
        self.bound = bound   # "compute": in a worker thread once the view runs
        self._message_until: float | None = None

    # -- keys -------------------------------------------------------------------------------------
    def on_key(self, key: str) -> None:
        v = self.view
        if key in ("q", "Q"):
            self.quit.set()
        elif key in ("p", " "):
            self.view = replace(v, paused=not v.paused, message="")
        elif key in ("h", "?"):
            self.view = replace(v, help=not v.help)
        elif key in (",", "."):
            i = SORT_KEYS.index(v.sort) + (1 if key == "." else -1)
            self.view = replace(v, sort=SORT_KEYS[i % len(SORT_KEYS)], message="")
        elif key == "r":
            self.view = replace(v, reverse=not v.reverse)
        elif key == "f":
            self.view = replace(v, problems_only=not v.problems_only)
        elif key == "x" and self.model is not None:
            self.model.clear_alerts()
        elif key == "s":
            try:
                self.say(f"saved {self.save()}")
            except OSError as exc:
                self.say(f"could not save the frame: {exc}")
        elif key in self.handlers:
            self.handlers[key]()

    def say(self, message: str, seconds: float | None = 8.0) -> None:
        """``message`` in the footer instead of the keys, for ``seconds`` (None: for good)."""
        self.view = replace(self.view, message=message)
        self._message_until = None if seconds is None else time.monotonic() + seconds

    def save(self) -> str:
        """The current frame as ``dashboard-<time>.txt`` and ``.svg`` in ``save_dir`` (the run
        directory of ``etswarm run`` and of a replay); the full paths, for the footer."""
        if self.frame is None:
            return "nothing yet"
        w, h = self.console.width, self.console.height
        stem = self.save_dir.resolve() / time.strftime("dashboard-%Y%m%d-%H%M%S")
        self.save_dir.mkdir(parents=True, exist_ok=True)
        with open(os.devnull, "w") as sink:
            rec = Console(width=w, height=h, record=True, file=sink)
            rec.print(render(self.frame, width=w, height=h,
                             view=replace(self.view, message="")))
            rec.save_text(str(stem.with_suffix(".txt")), clear=False)
            rec.save_svg(str(stem.with_suffix(".svg")), title=f"etswarm {self.problem.name}")
        return f"{stem}.txt and .svg"

    # -- the loop -------------------------------------------------------------------------------
    async def _bound(self, sink: Callable[[InterEventBound | None, str], None]) -> None:
        try:
            b = await asyncio.to_thread(theorem3_bound, self.problem)
            sink(b, bound_note(b))
        except Exception as exc:  # noqa: BLE001 - the view goes on without a bound
            sink(None, f"Theorem 3: not computed ({exc})")

    def model_for(self, monitor: SwarmMonitor) -> DashboardModel:
        return DashboardModel(self.problem, monitor, source=self.source,
                              time_scale=self.time_scale)

    def finish(self, message: str) -> None:
        """The run is over: the clock stops, ``message`` replaces the keys in the footer."""
        if self.model is not None:
            self.model.finish(self.clock())
        self.view = replace(self.view, paused=False)
        self.say(message, None)

    def show_verdict(self, report: dict[str, object]) -> None:
        """The report's verdict on the frame (read by key: older reports have none)."""
        if self.model is not None:
            self.model.set_verdict(*report_verdict(report))

    def print_final(self) -> None:
        """The last frame, printed on the terminal's normal screen (it stays there)."""
        if self.frame is not None:
            c = self.console
            c.print(render(self.frame, width=c.width, height=c.height,
                           view=replace(self.view, paused=False, help=False)))

    async def run(self, monitor: SwarmMonitor, *, model: DashboardModel | None = None,
                  snap: Callable[[], Snapshot] | None = None,
                  bound_sink: Callable[[InterEventBound | None, str], None] | None = None
                  ) -> None:
        """Show frames until ``q`` (or cancellation); ``snap`` overrides how a frame is taken
        and ``bound_sink`` where Theorem 3's bound goes once computed (the replay's, which
        makes a new model at each seek back)."""
        self.model = model or self.model_for(monitor)
        sink = bound_sink or self.model.set_bound
        bound_task = None
        if self.bound == "compute":
            bound_task = asyncio.ensure_future(self._bound(sink))
        else:
            sink(self.bound, bound_note(self.bound))  # type: ignore[arg-type]
        take = snap or (lambda: self.model.snapshot(self.clock()))  # type: ignore[union-attr]
        monitor.viewer_ready.set()
        keys = KeyReader(self.on_key) if self.keys else contextlib.nullcontext()
        try:
            with keys, Live(console=self.console, screen=self.console.is_terminal,
                            auto_refresh=False, transient=True) as live:
                while not self.quit.is_set():
                    if self._message_until is not None and time.monotonic() > self._message_until:
                        self.view, self._message_until = replace(self.view, message=""), None
                    if not self.view.paused or self.frame is None:
                        self.frame = take()
                    c = self.console
                    live.update(render(self.frame, width=c.width, height=c.height,
                                       view=self.view), refresh=True)
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(self.refresh):
                            await self.quit.wait()
        finally:
            if bound_task is not None:
                bound_task.cancel()

