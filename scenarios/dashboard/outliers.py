r"""How far each follower is from the swarm's normal: a robust z-score, for the dashboard's
``attention`` order and its ``z`` column.

"Has deadline misses" singles nobody out when every follower has some (a loaded machine);
what deserves a look is the follower that is *unlike the others*. For one measure
:math:`x_1..x_N` (a value per follower) the modified z-score of Iglewicz and Hoaglin (*How to
Detect and Handle Outliers*, ASQC 1993) is

.. math::  z_i = \frac{x_i - \tilde x}{1.4826\,\mathrm{MAD}}, \qquad
           \mathrm{MAD} = \operatorname{median}_j |x_j - \tilde x|,

with :math:`\tilde x` the median (1.4826 MAD estimates the standard deviation of normal data,
so :math:`z` reads as one). When more than half the values are equal the MAD is 0; then
:math:`1.2533\,\mathrm{MeanAD}` (the mean absolute deviation from the median, scaled the same
way) takes its place, and when that is 0 too every value is the median and every
:math:`z_i = 0`. A follower's **deviation** is the largest of its scores over four measures:
deadline misses, p99 delivery latency, refused messages and event rate, each counted only
above normal (fewer misses than the others is no problem, and neither are fewer events: a
follower far from the leader's disturbance is quiet; far more events than the others is worth
a look). :data:`UNUSUAL` = 3.5 is the authors' recommended cut-off: a follower at or
beyond it is *unusual* and counted as needing attention (with a bound violation or a dead
agent, which always need it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["robust_z", "deviation", "UNUSUAL"]

#: a modified z-score at or beyond this marks an outlier (Iglewicz & Hoaglin)
UNUSUAL = 3.5


def robust_z(x: np.ndarray) -> np.ndarray:
    """The modified z-score of every value of ``x`` (NaN: unknown, scored 0 and left out of
    the median)."""
    x = np.asarray(x, dtype=float)
    known = np.isfinite(x)
    z = np.zeros_like(x)
    if known.sum() < 2:
        return z
    med = float(np.median(x[known]))
    dev = np.abs(x[known] - med)
    scale = 1.4826 * float(np.median(dev))
    if scale == 0.0:
        scale = 1.2533 * float(np.mean(dev))
    if scale == 0.0:
        return z
    z[known] = (x[known] - med) / scale
    return z


def deviation(misses: np.ndarray, p99_us: np.ndarray, rejects: np.ndarray,
              rate: np.ndarray) -> np.ndarray:
    """Each follower's deviation from the swarm's normal (the module's definition): the largest
    of the z-scores of its misses, p99 latency, rejects and event rate, above normal only (0
    for every follower of a swarm where all are alike)."""
    worst = np.maximum.reduce([robust_z(misses), robust_z(p99_us), robust_z(rejects),
                               robust_z(rate)])
    return np.maximum(worst, 0.0)
