"""The version of the installed distribution: ``version`` of ``pyproject.toml``, its one copy,
read back from the package metadata (``etswarm.__version__``, ``etswarm --version``)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["DISTRIBUTION", "installed_version", "__version__"]

#: the distribution's name on a package index
DISTRIBUTION = "etswarm"


def installed_version() -> str:
    """The installed version, or ``"0+unknown"`` for source that was never installed (a plain
    ``PYTHONPATH`` checkout has no metadata to read)."""
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "0+unknown"


__version__ = installed_version()
