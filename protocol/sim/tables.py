"""Column tables of results (events, inter-event steps, errors), for notebooks.

A :class:`Table` holds named numpy columns of one length; :meth:`Table.to_pandas` makes a
``pandas.DataFrame`` of it when pandas is installed (pandas is not a dependency of etswarm:
``pip install pandas``), :meth:`Table.to_csv` the text. :func:`events_table`,
:func:`inter_event_table` and :func:`error_table` are the tables of a
:class:`~etswarm.protocol.sim.result.SimulationResult` (its methods of the same names).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Table", "events_table", "inter_event_table", "error_table"]


@dataclass(frozen=True)
class Table:
    """Named columns (numpy arrays of one length), in order; ``name`` says what it is."""

    name: str
    columns: dict[str, np.ndarray]

    def __post_init__(self) -> None:
        sizes = {len(c) for c in self.columns.values()}
        if len(sizes) > 1:
            raise ValueError(f"columns of different lengths: {sorted(sizes)}")

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, column: str) -> np.ndarray:
        return self.columns[column]

    def __iter__(self) -> Iterator[dict[str, Any]]:
        """The rows, as dicts of column -> value."""
        names = list(self.columns)
        for row in zip(*(c.tolist() for c in self.columns.values()), strict=True):
            yield dict(zip(names, row, strict=True))

    def __repr__(self) -> str:
        return f"Table({self.name!r}, rows={len(self)}, columns={list(self.columns)})"

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame`` of the columns (needs pandas: ``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas() needs pandas, which etswarm does not depend on: "
                              "pip install pandas") from None
        return pd.DataFrame({k: np.asarray(v) for k, v in self.columns.items()})

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(list(self.columns))
        w.writerows(zip(*(c.tolist() for c in self.columns.values()), strict=True))
        return buf.getvalue()


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def events_table(event_steps: Sequence[np.ndarray], h: float) -> Table:
    """One row per event of every follower, its :math:`t_0` event included: ``follower``,
    ``l`` (its index, 0 at :math:`t_0`), ``step``, ``t`` (= step h) and ``inter_event_steps``
    (since the follower's previous event; 0 for ``l = 0``)."""
    follower, index, step, inter = [], [], [], []
    for i, ev in enumerate(event_steps, start=1):
        ev = np.asarray(ev, dtype=np.int64)
        follower.append(np.full(ev.size, i, dtype=np.int64))
        index.append(np.arange(ev.size, dtype=np.int64))
        step.append(ev)
        inter.append(np.diff(ev, prepend=ev[:1]) if ev.size else ev)
    steps = _cat(step)
    return Table("events", {"follower": _cat(follower), "l": _cat(index), "step": steps,
                            "t": steps * float(h), "inter_event_steps": _cat(inter)})


def inter_event_table(event_steps: Sequence[np.ndarray], h: float) -> Table:
    r"""One row per inter-event interval :math:`s^i_l` (eq. (4a)): ``follower``, ``l``,
    ``start`` and ``end`` (steps of the two events), ``steps`` (their difference) and
    ``tau`` (= steps h)."""
    follower, index, start, end = [], [], [], []
    for i, ev in enumerate(event_steps, start=1):
        ev = np.asarray(ev, dtype=np.int64)
        m = max(ev.size - 1, 0)
        follower.append(np.full(m, i, dtype=np.int64))
        index.append(np.arange(m, dtype=np.int64))
        start.append(ev[:-1] if m else ev[:0])
        end.append(ev[1:] if m else ev[:0])
    s = _cat(end) - _cat(start)
    return Table("inter-event steps", {"follower": _cat(follower), "l": _cat(index),
                                       "start": _cat(start), "end": _cat(end), "steps": s,
                                       "tau": s * float(h)})


def error_table(error: np.ndarray, h: float) -> Table:
    r"""One row per step: ``step``, ``t`` and ``e1`` ... ``eN``
    (:math:`\|\eta_i(t_k) - v(t_k)\|`; NaN where follower ``i`` was dead)."""
    K = error.shape[0]
    k = np.arange(K, dtype=np.int64)
    cols: dict[str, np.ndarray] = {"step": k, "t": k * float(h)}
    for i in range(error.shape[1]):
        cols[f"e{i + 1}"] = np.asarray(error[:, i])
    return Table("errors", cols)
