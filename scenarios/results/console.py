"""How a command's tables fit where they are printed: the console of a terminal or a pipe
(:func:`stdout_console`) and the rows a table shows (:func:`rows_shown`). Light on purpose:
``analyze`` and ``simulate`` import it without the swarm report's model."""

from __future__ import annotations

from typing import Any

from rich.console import Console

__all__ = ["ROWS_MAX", "rows_shown", "stdout_console", "PIPE_WIDTH"]

#: the width of what the commands print to a pipe or a file (a terminal's own width otherwise):
#: rich's default of 80 columns cut complex eigenvalues and long rows with "…"
PIPE_WIDTH = 110


def stdout_console() -> Console:
    """The console a command prints its tables on: the terminal's, or :data:`PIPE_WIDTH` wide
    when stdout is a pipe or a file (``COLUMNS`` still wins when set)."""
    import os
    import sys

    if sys.stdout.isatty() or os.environ.get("COLUMNS"):
        return Console()
    return Console(width=PIPE_WIDTH)


#: a printed table lists at most this many rows (per follower, per eigen-pair); --json has all
ROWS_MAX = 40


def rows_shown(rows: list[Any], what: str) -> tuple[list[Any], str | None]:
    """The first :data:`ROWS_MAX` ``rows`` and a note on the rest (``None`` if none is left
    out): printing a thousand rows took seconds and no one reads them."""
    if len(rows) <= ROWS_MAX:
        return rows, None
    return rows[:ROWS_MAX], (f"... and {len(rows) - ROWS_MAX} more {what} (--json lists all "
                             f"{len(rows)})")
