"""The fault options of ``etswarm run`` (and of ``etswarm simulate``): the same faults as a
scenario's ``[faults]`` section and ``trigger.keepalive``, from the command line
(``docs/faults.md``)::

    --keepalive M          broadcast at least every M steps
    --drop P               every link loses a message with probability P
    --delay D | LO:HI      every link holds a message D steps (or LO..HI, uniformly)
    --kill I@K[:R]         agent I dies at step K (and rejoins at step R); repeatable
    --fault-seed S         the seed of the drop and delay draws

They are merged into the scenario's own faults (links and kills appended) and validated with
it, so an error names the option.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from etswarm.protocol.errors import SpecError

__all__ = ["add_fault_arguments", "fault_overrides", "parse_kill", "parse_delay"]

_KILL = re.compile(r"(\d+)@(\d+)(?::(\d+))?")


def parse_kill(text: str) -> dict[str, int]:
    """``"2@1500:2500"`` -> ``{"agent": 2, "step": 1500, "restart": 2500}``."""
    m = _KILL.fullmatch(text.strip())
    if m is None:
        raise argparse.ArgumentTypeError(f"expected AGENT@STEP or AGENT@STEP:RESTART (e.g. "
                                         f"2@1500:2500), got {text!r}")
    out = {"agent": int(m.group(1)), "step": int(m.group(2))}
    if m.group(3) is not None:
        out["restart"] = int(m.group(3))
    return out


def parse_delay(text: str) -> int | list[int]:
    """``"3"`` -> 3 steps; ``"1:5"`` -> ``[1, 5]`` (uniform)."""
    lo, sep, hi = text.partition(":")
    try:
        a = int(lo)
        b = int(hi) if sep else a
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected steps D or LO:HI (e.g. 3 or 1:5), got "
                                         f"{text!r}") from None
    if not 0 <= a <= b:
        raise argparse.ArgumentTypeError(f"expected 0 <= LO <= HI, got {text!r}")
    return [a, b] if sep else a


def _probability(text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1), got {text!r}"
                                         ) from None
    if not 0.0 <= p < 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1), got {text!r}")
    return p


def _steps(text: str) -> int:
    try:
        m = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of steps >= 1, got {text!r}"
                                         ) from None
    if m < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of steps >= 1, got {text!r}")
    return m


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("faults (docs/faults.md; added to the scenario's [faults])")
    g.add_argument("--keepalive", type=_steps, default=None, metavar="M",
                   help="broadcast at least every M steps, event or not")
    g.add_argument("--drop", type=_probability, default=None, metavar="P",
                   help="every link loses a message with probability P")
    g.add_argument("--delay", type=parse_delay, default=None, metavar="D|LO:HI",
                   help="every link holds a message D steps (or LO..HI uniformly)")
    g.add_argument("--kill", type=parse_kill, action="append", default=[], metavar="I@K[:R]",
                   help="agent I dies at step K (and rejoins at step R); repeatable")
    g.add_argument("--fault-seed", type=int, default=None, metavar="S",
                   help="seed of the drop and delay draws (default: the scenario's, or 0)")


def fault_overrides(a: argparse.Namespace) -> tuple[int | None, dict[str, Any] | None]:
    """``(keepalive, faults)`` for :meth:`Scenario.with_overrides` from the options."""
    faults: dict[str, Any] = {}
    if a.drop is not None or a.delay is not None:
        link: dict[str, Any] = {}
        if a.drop is not None:
            link["drop"] = a.drop
        if a.delay is not None:
            link["delay"] = a.delay
        faults["links"] = [link]
    if a.kill:
        faults["kills"] = list(a.kill)
    if a.fault_seed is not None:
        if a.fault_seed < 0:
            raise SpecError(f"must be >= 0, got {a.fault_seed}", field="--fault-seed")
        faults["seed"] = a.fault_seed
    return a.keepalive, faults or None
