"""What every ``etswarm plot`` figure shares: the paper style, the sidecar table and the writer.

A figure is made in three steps, kept apart so that each can be tested on its own: a pure
function computes a dataclass of the data (``plots_theory``, ``plots_sim``, ``plots_swarm``),
another draws it (``draw_*``, returning a :class:`matplotlib.figure.Figure`), and
:func:`write_figure` writes ``PREFIX.png`` (300 dpi), ``PREFIX.svg`` and ``PREFIX.csv`` — the
data exactly as plotted, one :class:`Table` — each atomically.

Sizes are those of a two-column paper (IEEEtran): :data:`SINGLE` = 3.5 in, :data:`DOUBLE` =
7.2 in wide, 8 pt text; figures use matplotlib's constrained layout, so nothing is clipped
and the width stays exact (no tight bounding box that would change it).

Many followers: up to :data:`FEW` followers each has its own curve and legend entry; beyond,
a figure shows the swarm as quantile bands over the followers (:func:`quantile_bands`: the
median, the 10-90 % and the min-max range at each x) and names only the few that stand out
(:func:`extremes`), or colours points by follower with a colour bar. Library warnings
(matplotlib's layout notes) never reach the user: :func:`quietly` keeps them, for the tests.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from etswarm.agents.records.rundir import atomic_write  # noqa: E402
from etswarm.scenarios.results.numbers import fmt_number  # noqa: E402

__all__ = ["SINGLE", "DOUBLE", "PNG_DPI", "STYLE", "Column", "Table", "FigureFiles", "paper_style",
           "new_figure", "halo", "write_figure", "fmt_num", "fmt_rho", "prefix_path", "FEW",
           "quantile_bands", "extremes", "quietly"]

#: up to this many followers a figure draws (and names) each one; beyond, it aggregates
FEW = 8
#: the quantile bands of :func:`quantile_bands`: (low, high, alpha)
BANDS = ((0.0, 1.0, 0.18), (0.1, 0.9, 0.32))

SINGLE = 3.5    # in, one column of a two-column paper
DOUBLE = 7.2    # in, the full text width
PNG_DPI = 300

#: rcParams of every figure: 8 pt text, thin lines, light grid, reproducible SVG
STYLE: dict[str, Any] = {
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 6.5,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "figure.titlesize": 8.5,
    "lines.linewidth": 1.0, "lines.markersize": 3, "axes.linewidth": 0.6,
    "grid.linewidth": 0.4, "grid.alpha": 0.35, "axes.grid": True,
    "legend.framealpha": 0.85, "legend.borderpad": 0.3, "legend.handlelength": 1.8,
    "legend.labelspacing": 0.25, "savefig.dpi": PNG_DPI, "figure.dpi": 100,
    "svg.hashsalt": "etswarm", "mathtext.fontset": "dejavusans",
    "figure.constrained_layout.h_pad": 0.03, "figure.constrained_layout.w_pad": 0.03,
}


#: a column of a :class:`Table`: a numpy array or any sequence
Column = Sequence[Any] | np.ndarray


@contextmanager
def paper_style() -> Iterator[None]:
    """Draw and save inside this context (some rcParams are read at draw time)."""
    with plt.rc_context(STYLE):  # type: ignore[arg-type]
        yield


def new_figure(width: float, height: float, nrows: int = 1, ncols: int = 1,
               **kw: Any) -> tuple[Figure, Any]:
    """A constrained-layout figure of ``width`` x ``height`` inches and its axes."""
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, height), layout="constrained",
                             squeeze=False, **kw)
    return fig, axes


def quantile_bands(ax: Any, x: np.ndarray, Y: np.ndarray, *, color: str = "C0",
                   what: str = "followers", log: bool = False, step: bool = False) -> list[Any]:
    """The spread of the columns of ``Y`` (one per follower) at each ``x``: min-max and
    10-90 % bands and the median (``log``: quantiles of positive values only, for a log
    axis; ``step``: drawn as steps). The legend handles."""
    Yq = np.where(Y > 0, Y, np.nan) if log else Y.astype(float)
    with warnings.catch_warnings():            # an all-NaN row: a gap in the band
        warnings.simplefilter("ignore", RuntimeWarning)
        qs = np.nanquantile(Yq, [0.0, 0.1, 0.5, 0.9, 1.0], axis=1)
    kw = {"step": "post"} if step else {}
    handles = []
    for (lo, hi, alpha), (a, b) in zip(BANDS, ((qs[0], qs[4]), (qs[1], qs[3])), strict=True):
        handles.append(ax.fill_between(x, a, b, color=color, alpha=alpha, lw=0,
                                       label=f"{what}: {100 * lo:.0f}-{100 * hi:.0f} %"
                                       if (lo, hi) != (0.0, 1.0) else f"{what}: min-max",
                                       **kw))
    (med,) = ax.plot(x, qs[2], color=color, lw=1.0, label=f"{what}: median",
                     drawstyle="steps-post" if step else "default")
    return [*handles, med]


def extremes(values: np.ndarray, k: int = 3, *, largest: bool = True) -> list[int]:
    """The indices of the ``k`` largest (or smallest) finite ``values``, most extreme first."""
    v = np.where(np.isfinite(values), values, -np.inf if largest else np.inf)
    order = np.argsort(-v if largest else v, kind="stable")
    return [int(i) for i in order[:k] if np.isfinite(v[i])]


@contextmanager
def quietly() -> Iterator[list[warnings.WarningMessage]]:
    """Make a figure without printing matplotlib's (or numpy's) warnings to the user; the
    list holds them (a test can ask that it stays empty)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught


def halo(width: float = 2.6) -> list[Any]:
    """A white outline under a line, so it stays visible over a colour map."""
    return [pe.Stroke(linewidth=width, foreground="white"), pe.Normal()]


def fmt_num(x: float | None, digits: int = 4) -> str:
    """A short number for titles and legends (``4.597``, ``0.0116``, ``1.2e+04``): the one
    formatter, :func:`~etswarm.scenarios.results.numbers.fmt_number`."""
    return fmt_number(x, digits)


def fmt_rho(x: float) -> str:
    """A spectral radius: 6 digits, or ``1 − 3.8e-07`` when that would print as 1."""
    if math.isfinite(x) and x != 1 and abs(x - 1) < 5e-6:
        return f"1 {'−' if x < 1 else '+'} {abs(x - 1):.2g}"
    return fmt_num(x, 6)


@dataclass(frozen=True)
class Table:
    """The sidecar CSV: named columns of equal length (numbers, bools, strings).

    Floats are written with :func:`repr` (shortest round-trip: reading the file back gives the
    plotted values bit for bit), NaN and ``None`` as empty fields, bools as ``1``/``0``.
    """

    header: tuple[str, ...]
    columns: tuple[Column, ...]

    def __post_init__(self) -> None:
        if len(self.header) != len(self.columns):
            raise ValueError(f"{len(self.header)} names for {len(self.columns)} columns")
        lengths = {len(c) for c in self.columns}
        if len(lengths) > 1:
            raise ValueError(f"columns of different lengths {sorted(lengths)}")

    @staticmethod
    def cell(x: Any) -> str:
        if x is None:
            return ""
        if isinstance(x, bool | np.bool_):
            return "1" if x else "0"
        if isinstance(x, int | np.integer):
            return str(int(x))
        if isinstance(x, float | np.floating):
            return repr(float(x)) if math.isfinite(x) else ("" if math.isnan(x) else
                                                           ("inf" if x > 0 else "-inf"))
        return str(x)

    @classmethod
    def concat(cls, tables: Sequence[Table]) -> Table:
        """Rows of several tables with the same header, one after the other."""
        head = tables[0].header
        if any(t.header != head for t in tables):
            raise ValueError("tables with different headers")
        cols = tuple([x for t in tables for x in t.columns[j]] for j in range(len(head)))
        return cls(head, cols)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.header)
        n = len(self.columns[0]) if self.columns else 0
        cols = [list(c) for c in self.columns]
        for r in range(n):
            w.writerow([self.cell(c[r]) for c in cols])
        return buf.getvalue()


@dataclass(frozen=True)
class FigureFiles:
    """The three files of one figure."""

    png: Path
    svg: Path
    csv: Path

    def as_dict(self) -> dict[str, str]:
        return {"png": str(self.png), "svg": str(self.svg), "csv": str(self.csv)}


#: the endings of the files a figure writes: a ``PREFIX`` that ends in one of them is the file's
#: name given in full (``--out s4.png`` writes ``s4.png``, ``s4.svg`` and ``s4.csv``)
FIGURE_ENDINGS = (".png", ".svg", ".csv")


def prefix_path(prefix: str | Path, suffix: str) -> Path:
    """``PREFIX`` + ``suffix``: ``run.v2`` + ``.png`` is ``run.v2.png`` (no suffix replaced),
    but ``s4.png`` (or ``.svg``, ``.csv``, any case) is the stem ``s4`` given as a file name:
    ``s4.png`` + ``.svg`` is ``s4.svg``, not ``s4.png.svg``."""
    text = str(prefix)
    if text.lower().endswith(FIGURE_ENDINGS) and len(Path(text).name) > 4:
        text = text[:-4]
    return Path(f"{text}{suffix}")


def write_figure(prefix: str | Path, draw: Callable[[], Figure], table: Table) -> FigureFiles:
    """Draw (in :func:`paper_style`) and write ``PREFIX.png``, ``.svg`` and ``.csv`` atomically."""
    files = FigureFiles(prefix_path(prefix, ".png"), prefix_path(prefix, ".svg"),
                        prefix_path(prefix, ".csv"))
    files.png.parent.mkdir(parents=True, exist_ok=True)
    with paper_style(), quietly():
        fig = draw()
        try:
            for path, fmt, meta in ((files.png, "png", {"Software": None}),
                                    (files.svg, "svg", {"Date": None})):
                buf = io.BytesIO()
                fig.savefig(buf, format=fmt, dpi=PNG_DPI, metadata=meta)
                atomic_write(path, buf.getvalue())
        finally:
            plt.close(fig)
    atomic_write(files.csv, table.to_csv())
    return files
