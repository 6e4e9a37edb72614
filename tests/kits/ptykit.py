"""A command run in a pseudo-terminal of a chosen size, as a user's terminal runs it: its
screen output read as it comes, keys sent to it (for the dashboard's end-to-end tests)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import termios
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["Terminal"]

_CONTROL = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x1b[()][0-9A-B]|\x1b[=>78]")


class Terminal:
    """``argv`` on a ``cols`` x ``rows`` pseudo-terminal (stdin, stdout and stderr)."""

    def __init__(self, argv: Sequence[str], *, cols: int = 120, rows: int = 40,
                 cwd: str | Path | None = None, env: dict[str, str] | None = None):
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        self.proc = subprocess.Popen(list(argv), stdin=slave, stdout=slave, stderr=slave,
                                     cwd=cwd, env=env, start_new_session=True)
        os.close(slave)
        self.output = b""

    @property
    def text(self) -> str:
        """What was written, without the terminal's control sequences (colours, cursor)."""
        return _CONTROL.sub("", self.output.decode(errors="replace"))

    def read_until(self, needle: str, timeout: float) -> bool:
        """Read the screen output until ``needle`` shows (True) or ``timeout`` s pass or the
        command closes the terminal (False)."""
        deadline = time.monotonic() + timeout
        while needle not in self.text:
            left = deadline - time.monotonic()
            if left <= 0 or self._read(min(left, 0.2)) is None:
                return needle in self.text
        return True

    def _read(self, timeout: float) -> int | None:
        """Bytes read within ``timeout`` s (None: the terminal is closed)."""
        ready, _, _ = select.select([self.master], [], [], timeout)
        if not ready:
            return 0
        try:
            data = os.read(self.master, 65536)
        except OSError:            # the child closed the terminal
            return None
        self.output += data
        return len(data) if data else None

    def send(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def wait(self, timeout: float) -> int:
        """The exit code, reading the output meanwhile (killed after ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < deadline:
            self._read(0.1)
        if self.proc.poll() is None:
            self.close()
        for _ in range(1000):               # what is still buffered
            if not self._read(0.05):
                break
        return self.proc.wait(timeout=10)

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, 9)
            self.proc.wait(timeout=10)
        with contextlib.suppress(OSError):
            os.close(self.master)

    def __enter__(self) -> Terminal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
