"""Domain errors. Each subclasses a built-in so callers may catch either."""

from __future__ import annotations

__all__ = ["SpecError", "DimensionError", "AssumptionError"]


class SpecError(ValueError):
    """A scenario or argument is invalid; the message names the field and the fix."""

    def __init__(self, message: str, *, field: str | None = None, source: str | None = None):
        self.message = message
        self.field = field
        self.source = source
        prefix = ""
        if source:
            prefix += f"{source}: "
        if field:
            prefix += f"{field}: "
        super().__init__(prefix + message)


class DimensionError(SpecError):
    """An array has the wrong shape."""


class AssumptionError(SpecError):
    """A hypothesis of the paper (e.g. Assumption 1, a spanning tree rooted at the leader) fails."""
