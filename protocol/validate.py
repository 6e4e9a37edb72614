"""One validator for arrays, so every shape error reads the same."""

from __future__ import annotations

import numpy as np

from etswarm.protocol.errors import DimensionError, SpecError

__all__ = ["as_matrix", "as_vector"]


def as_matrix(A: object, *, name: str, square: bool = False, rows: int | None = None,
              cols: int | None = None) -> np.ndarray:
    """Return ``A`` as a finite float64 2-D array or raise an error naming ``name``."""
    try:
        M = np.array(A, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"expected a matrix of numbers ({exc})", field=name) from None
    if M.ndim != 2:
        raise DimensionError(f"expected a 2-D matrix, got an array with {M.ndim} dimension(s)",
                             field=name)
    if square and M.shape[0] != M.shape[1]:
        raise DimensionError(f"has shape {M.shape} but should be square", field=name)
    if rows is not None and M.shape[0] != rows:
        raise DimensionError(f"has shape {M.shape} but should have {rows} rows", field=name)
    if cols is not None and M.shape[1] != cols:
        raise DimensionError(f"has shape {M.shape} but should have {cols} columns", field=name)
    if M.size == 0:
        raise DimensionError("is empty", field=name)
    if not np.all(np.isfinite(M)):
        raise SpecError("contains NaN or infinite entries; every entry must be finite", field=name)
    return M


def as_vector(x: object, *, name: str, length: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 1-D array or raise an error naming ``name``."""
    try:
        v = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"expected a vector of numbers ({exc})", field=name) from None
    if v.ndim != 1:
        raise DimensionError(f"expected a 1-D vector, got shape {v.shape}", field=name)
    if length is not None and v.shape[0] != length:
        raise DimensionError(f"has length {v.shape[0]} but should have length {length}",
                             field=name)
    if not np.all(np.isfinite(v)):
        raise SpecError("contains NaN or infinite entries; every entry must be finite", field=name)
    return v
