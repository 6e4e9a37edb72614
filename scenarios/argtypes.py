"""Argument types shared by the ``etswarm`` commands (argparse reports their errors, exit 2)."""

from __future__ import annotations

import argparse
import math

__all__ = ["positive_float", "positive_int"]


def positive_float(text: str) -> float:
    """A finite number > 0 (``--h``, ``--mu``, ``--time-scale`` ...)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return x


def positive_int(text: str) -> int:
    """An integer >= 1 (``--steps``, ``--beta-steps`` ...); ``1e4`` is accepted if whole."""
    try:
        x = float(text) if any(c in text for c in ".eE") else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not (math.isfinite(x) and x == int(x) and x >= 1):
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return int(x)
