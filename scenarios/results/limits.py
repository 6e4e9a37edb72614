"""The limits of this machine for a command's budget (:mod:`etswarm.protocol.budget`): the
memory it has free and the environment's overrides, read here, where the operating system may
be asked, and handed to the pure :meth:`~etswarm.protocol.budget.Limits.of_machine`."""

from __future__ import annotations

import os
from collections.abc import Mapping

from etswarm.protocol.budget import Limits

__all__ = ["ASSUMED", "available_memory", "machine_limits"]

#: what is assumed when the machine says nothing (bytes, and the origin a refusal names)
ASSUMED = (8e9, "an assumed 8 GB")


def available_memory() -> tuple[float, str]:
    """The memory this machine has free, in bytes, and what the number is: ``MemAvailable`` of
    ``/proc/meminfo`` (Linux), else the free pages, else :data:`ASSUMED`."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0, "MemAvailable"
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")), "free pages"
    except (ValueError, OSError, AttributeError):
        return ASSUMED


def machine_limits(env: Mapping[str, str] | None = None) -> Limits:
    """This machine's :class:`~etswarm.protocol.budget.Limits`, with the overrides of ``env``
    (default: this process's environment)."""
    return Limits.of_machine(available_memory(), os.environ if env is None else env)
