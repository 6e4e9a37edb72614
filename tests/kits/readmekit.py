"""The README's tour and Python example as a test reads them, so that it runs exactly what the
README shows (``tests/scenarios/test_wheel.py``, from the wheel installed outside the checkout)
and the two cannot drift.

The tour is the ``sh`` block under ``## A short tour``: each line that starts with
``.venv/bin/etswarm`` is a command, continued over lines that end in ``\\``; ``# ...`` to the end
of a line is its comment (a line that is only a comment continues the one above's); ``| jq -r
.KEY`` after a ``--json`` command names the key the comment's first ``"quoted"`` value is the
value of (a key without one must be ``true``). A swarm run (``etswarm run``) and a grid
(``etswarm experiment``) are shortened to :data:`SHORT_STEPS` steps (the last ``--steps``
wins), and a run without ``--time-scale`` gets ``--time-scale 5`` (5 ms per step: the pace a
2-core machine keeps).
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ROOT", "README", "TourCommand", "tour", "python_example", "SHORT_STEPS"]

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
#: the horizon of the tour's swarm runs and grid in a test (the full runs take tens of seconds)
SHORT_STEPS = 300
PROGRAM = ".venv/bin/etswarm"


@dataclass(frozen=True)
class TourCommand:
    """One command of the tour."""

    line: str                   # as the README writes it, continuations joined, no comment
    argv: tuple[str, ...]       # etswarm's arguments (the program left out)
    jq: tuple[str, ...]         # the words after ``|`` (empty: no pipe)
    comment: str

    @property
    def command(self) -> str:
        return self.argv[0]

    @property
    def starts_swarm(self) -> bool:
        return self.command == "run"

    @property
    def json(self) -> bool:
        return "--json" in self.argv

    @property
    def jq_key(self) -> str | None:
        """``.verdict`` of ``jq -r .verdict``."""
        if not self.jq:
            return None
        assert self.jq[0] == "jq", self.line
        return next(w for w in self.jq[1:] if w.startswith(".")).removeprefix(".")

    @property
    def expected(self) -> object:
        """What the comment says the jq key holds: its first quoted value, else ``True``."""
        m = re.search(r'"([^"]*)"', self.comment)
        return m.group(1) if m else True

    def short(self, steps: int = SHORT_STEPS) -> list[str]:
        """The arguments to run in a test: swarm runs and grids shortened (module docstring)."""
        argv = list(self.argv)
        if self.command in ("run", "experiment"):
            argv += ["--steps", str(steps)]
        if self.starts_swarm and "--time-scale" not in argv:
            argv += ["--time-scale", "5"]
        return argv


def _block(text: str) -> str:
    m = re.search(r"## A short tour\n.*?```sh\n(.*?)```", text, re.S)
    assert m, "README.md has no tour (a ```sh block under '## A short tour')"
    return m.group(1)


def tour(text: str | None = None) -> list[TourCommand]:
    """The tour's commands (module docstring), in the README's order."""
    lines = _block(README.read_text() if text is None else text).splitlines()
    out: list[TourCommand] = []
    j = 0
    while j < len(lines):
        line = lines[j]
        j += 1
        if not line.startswith(f"{PROGRAM} "):
            assert not line.strip() or line.lstrip().startswith("#"), \
                f"a tour line that is neither a command nor a comment: {line!r}"
            continue
        code, comments = [], []
        while True:
            body, _, comment = line.partition(" #")
            comments.append(comment.strip())
            body = body.rstrip()
            code.append(body.removesuffix("\\").strip())
            if not body.endswith("\\"):
                break
            line = lines[j]
            j += 1
        while j < len(lines) and lines[j].lstrip().startswith("#") and lines[j].startswith(" "):
            comments.append(lines[j].strip().removeprefix("#").strip())
            j += 1
        joined = " ".join(code)
        command, _, pipe = joined.partition("|")
        words = shlex.split(command)
        assert words[0] == PROGRAM, joined
        out.append(TourCommand(joined, tuple(words[1:]), tuple(shlex.split(pipe)),
                               " ".join(c for c in comments if c)))
    return out


def python_example(text: str | None = None) -> str:
    """The README's ``From Python`` code block."""
    m = re.search(r"From Python.*?```python\n(.*?)```",
                  README.read_text() if text is None else text, re.S)
    assert m, "README.md has no Python example"
    return m.group(1)
