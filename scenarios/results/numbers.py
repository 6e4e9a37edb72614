r"""Numbers as the commands print them — one formatter for the report, ``simulate``, ``analyze``
and the dashboard.

:func:`fmt_number` gives ``digits`` significant digits in fixed or scientific notation
(``4.597``, ``0.0116``, ``5.49e-08``, ``12346``, ``1.2e+07``): a small number is never printed
as ``0.000``. One line uses one ``digits``. :func:`fmt_interval` prints an interval the same
way everywhere (``(0, 50.23331549)``), :func:`s_star_text` Theorem 3's :math:`s^*(h)` in words
where it is no number (``none: gamma e^{alpha h} >= 1``) or says nothing (below one step).
"""

from __future__ import annotations

import math

__all__ = ["fmt_number", "fmt_interval", "s_star_text", "NONE", "VACUOUS", "NO_S_STAR"]

#: what a missing or non-finite number prints as
NONE = "—"
#: Theorem 3's bound below one step at every step of the run: the check cannot fail
VACUOUS = "Theorem 3 guarantees nothing beyond one step here"
#: :math:`s^*(h)` does not exist: :math:`x = \gamma e^{\alpha h} \ge 1`, :math:`s(k,h)\to0`
NO_S_STAR = "none: gamma e^{alpha h} >= 1"


def fmt_number(x: float | int | None, digits: int = 4, *, none: str = NONE) -> str:
    """``x`` with ``digits`` significant digits (``g`` format: scientific below 1e-4 and from
    1e6 on; whole from ``10**digits`` to 1e6); ``none`` for ``None`` and non-finite values;
    integers exactly."""
    if x is None or isinstance(x, bool):
        return none if x is None else str(x)
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        return none
    if x == 0:
        return "0"
    if 10 ** digits <= abs(x) < 1e6:       # 12346, not 1.235e+04
        return f"{x:.0f}"
    return f"{x:.{digits}g}"


def fmt_interval(interval: tuple[float, float] | list[float] | None, digits: int = 10, *,
                 empty: str = "empty") -> str:
    """An open interval ``(lo, hi)`` with :func:`fmt_number` ends (``empty`` for ``None``)."""
    if interval is None:
        return empty
    lo, hi = interval
    return f"({fmt_number(lo, digits)}, {fmt_number(hi, digits)})"


def s_star_text(s_star: float | None, *, applicable: bool, x: float | None = None,
                vacuous: bool | None = None, digits: int = 4) -> str:
    r""":math:`s^*(h)` for people: the number, or why there is none (not applicable; ``x``
    :math:`= \gamma e^{\alpha h} \ge 1`), with :data:`VACUOUS` when the bound is below one step
    at every step of the run (``vacuous``)."""
    if not applicable:
        return "none: Theorem 3 does not apply"
    if s_star is None:
        return NO_S_STAR if x is None or x >= 1 else "none"
    text = fmt_number(s_star, digits)
    return f"{text} ({VACUOUS})" if vacuous else text
