"""An experiment's tables: :class:`ExperimentTable` (typed, in memory) and :class:`TableWriter`
(the output directory, written as rows finish, resumable).

The directory holds ``manifest.json`` (scenario, grid, seeds, version, engine, timing, status),
``scenario.toml`` (the base scenario), ``points.csv`` (one row per point x seed) and
``followers.csv`` (one row per point x seed x follower). Rows are appended and flushed as they
finish, a point's follower rows before its own row, so a row in ``points.csv`` is a finished
row: an interrupted experiment keeps every one, and ``--resume DIR`` reads them back, drops a
line cut by a kill and the follower rows of unfinished points, and computes only the rest. At
the end both tables are rewritten sorted by ``(point, seed)`` (atomically).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etswarm.agents.records.rundir import atomic_write
from etswarm.protocol.errors import SpecError
from etswarm.scenarios.experiments.columns import (
    FOLLOWER_COLUMNS,
    KEY_COLUMNS,
    POINT_COLUMNS,
    SWARM_COLUMNS,
)
from etswarm.scenarios.experiments.grid import Grid

__all__ = ["ExperimentTable", "TableWriter", "point_header", "follower_header", "cell",
           "parse_cell", "read_csv", "MANIFEST", "POINTS", "FOLLOWERS"]

MANIFEST, POINTS, FOLLOWERS = "manifest.json", "points.csv", "followers.csv"


def point_header(grid: Grid) -> list[str]:
    return [*KEY_COLUMNS, *(a.field for a in grid.axes), *POINT_COLUMNS, *SWARM_COLUMNS]


def follower_header() -> list[str]:
    return [*KEY_COLUMNS, *FOLLOWER_COLUMNS]


def cell(x: Any) -> str:
    """A CSV field: floats by ``repr`` (read back bit for bit), ``None``/NaN empty, bools 1/0."""
    if x is None:
        return ""
    if isinstance(x, bool):
        return "1" if x else "0"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if math.isnan(x):
            return ""
        return repr(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf")
    if hasattr(x, "item"):         # numpy scalars
        return cell(x.item())
    return str(x)


def parse_cell(text: str) -> Any:
    """The value of a CSV field written by :func:`cell` (numbers back as int or float)."""
    if text == "":
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_csv(path: Path, header: Sequence[str]) -> list[dict[str, Any]]:
    """The complete rows of ``path`` (a last line cut by a kill is dropped); an error naming
    the file when its header is another experiment's."""
    if not path.is_file():
        return []
    text = path.read_text()
    complete = text if text.endswith("\n") else text[:text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(complete)))
    if not rows:
        return []
    if rows[0] != list(header):
        raise SpecError("its columns are not this experiment's; give another --out, or resume "
                        "with the same scenario and grid", source=str(path))
    return [{k: parse_cell(v) for k, v in zip(header, r, strict=True)}
            for r in rows[1:] if len(r) == len(header)]


@dataclass(frozen=True)
class ExperimentTable:
    """The rows of an experiment (dicts of column -> value) with their column names.

    ``points`` has one row per point x seed, ``followers`` one per point x seed x follower;
    ``manifest`` is the manifest's dict. ``to_pandas()`` / ``to_polars()`` need pandas / polars
    (not dependencies of etswarm).
    """

    points: tuple[dict[str, Any], ...]
    followers: tuple[dict[str, Any], ...]
    header: tuple[str, ...]
    follower_header: tuple[str, ...]
    manifest: dict[str, Any]

    def __len__(self) -> int:
        return len(self.points)

    def __repr__(self) -> str:
        where = self.manifest.get("out")
        return (f"ExperimentTable(points={len(self.points)}, followers={len(self.followers)}, "
                f"columns={len(self.header)}" + (f", out='{where}'" if where else "") + ")")

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.points)

    def column(self, name: str) -> list[Any]:
        if name not in self.header:
            raise KeyError(f"no column {name!r}; columns are {', '.join(self.header)}")
        return [r.get(name) for r in self.points]

    def where(self, **equal: Any) -> list[dict[str, Any]]:
        """The rows whose columns equal the given values (``status="ok"``, ``seed=0``)."""
        return [r for r in self.points if all(r.get(k) == v for k, v in equal.items())]

    def to_csv(self, path: str | Path | None = None, *, followers: bool = False) -> str:
        """The table (``followers=True``: the per-follower table) as CSV text, also written to
        ``path`` when given."""
        head, rows = (self.follower_header, self.followers) if followers else \
            (self.header, self.points)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(head)
        for r in rows:
            w.writerow([cell(r.get(k)) for k in head])
        text = buf.getvalue()
        if path is not None:
            atomic_write(Path(path), text)
        return text

    def _records(self, followers: bool) -> tuple[tuple[str, ...], list[dict[str, Any]]]:
        head, rows = (self.follower_header, self.followers) if followers else \
            (self.header, self.points)
        return head, [{k: r.get(k) for k in head} for r in rows]

    def to_pandas(self, *, followers: bool = False) -> Any:
        """A ``pandas.DataFrame`` (``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_pandas() needs pandas: pip install pandas") from None
        head, recs = self._records(followers)
        return pd.DataFrame.from_records(recs, columns=list(head))

    def to_polars(self, *, followers: bool = False) -> Any:
        """A ``polars.DataFrame`` (``pip install polars``)."""
        try:
            import polars as pl
        except ImportError:
            raise ImportError("to_polars() needs polars: pip install polars") from None
        head, recs = self._records(followers)
        return pl.DataFrame({k: [r[k] for r in recs] for k in head}, strict=False)

    @classmethod
    def read(cls, directory: str | Path) -> ExperimentTable:
        """The tables of an experiment directory."""
        d = Path(directory)
        mpath = d / MANIFEST
        if not mpath.is_file():
            raise SpecError(f"has no {MANIFEST}; give a directory written by etswarm experiment",
                            source=str(d))
        manifest = json.loads(mpath.read_text())
        grid = Grid.from_dict(manifest["grid"])
        head = point_header(grid)
        rows = sorted(read_csv(d / POINTS, head), key=lambda r: (r["point"], r["seed"]))
        done = {(r["point"], r["seed"]) for r in rows}
        fol = sorted((r for r in read_csv(d / FOLLOWERS, follower_header())
                      if (r["point"], r["seed"]) in done),
                     key=lambda r: (r["point"], r["seed"], r["follower"]))
        return cls(tuple(rows), tuple(fol), tuple(head), tuple(follower_header()), manifest)


class TableWriter:
    """Appends finished rows to ``points.csv`` / ``followers.csv`` in ``directory``."""

    def __init__(self, directory: Path, grid: Grid, manifest: dict[str, Any], *,
                 resume: bool = False):
        self.dir = directory
        self.header = point_header(grid)
        self.fheader = follower_header()
        self.manifest = manifest
        directory.mkdir(parents=True, exist_ok=True)
        self.done: dict[tuple[int, int], dict[str, Any]] = {}
        followers: list[dict[str, Any]] = []
        if resume:
            for r in read_csv(directory / POINTS, self.header):
                self.done[(r["point"], r["seed"])] = r
            followers = [r for r in read_csv(directory / FOLLOWERS, self.fheader)
                         if (r["point"], r["seed"]) in self.done]
        elif (directory / POINTS).exists() or (directory / MANIFEST).exists():
            raise SpecError(f"holds an experiment already ({POINTS}); resume it with --resume "
                            f"{directory}, or give another --out", field="--out")
        # the files as they are trusted: finished rows only, then appended to
        self._rewrite(list(self.done.values()), followers)
        self._points = open(directory / POINTS, "a", newline="")      # noqa: SIM115
        self._followers = open(directory / FOLLOWERS, "a", newline="")  # noqa: SIM115
        self._pw, self._fw = csv.writer(self._points, lineterminator="\n"), \
            csv.writer(self._followers, lineterminator="\n")
        self.write_manifest()

    def _rewrite(self, points: Iterable[dict[str, Any]], followers: Iterable[dict[str, Any]]
                 ) -> None:
        for name, head, rows in ((POINTS, self.header, points),
                                 (FOLLOWERS, self.fheader, followers)):
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(head)
            for r in rows:
                w.writerow([cell(r.get(k)) for k in head])
            atomic_write(self.dir / name, buf.getvalue())

    def write_manifest(self) -> None:
        atomic_write(self.dir / MANIFEST, json.dumps(self.manifest, indent=2, default=str))

    def add(self, row: dict[str, Any], followers: Sequence[dict[str, Any]]) -> None:
        """Append one finished row (its follower rows first) and flush both files."""
        for f in followers:
            self._fw.writerow([cell(row[k] if k in KEY_COLUMNS else f.get(k))
                               for k in self.fheader])
        self._followers.flush()
        self._pw.writerow([cell(row.get(k)) for k in self.header])
        self._points.flush()
        self.done[(row["point"], row["seed"])] = row

    def close(self) -> None:
        self._points.close()
        self._followers.close()

    def finish(self, swarm: dict[tuple[int, int], dict[str, Any]] | None = None) -> None:
        """Rewrite both tables sorted by (point, seed), the swarm columns merged in."""
        self.close()
        rows = sorted(read_csv(self.dir / POINTS, self.header),
                      key=lambda r: (r["point"], r["seed"]))
        for r in rows:
            r.update((swarm or {}).get((r["point"], r["seed"]), {}))
        done = {(r["point"], r["seed"]) for r in rows}
        fol = sorted((r for r in read_csv(self.dir / FOLLOWERS, self.fheader)
                      if (r["point"], r["seed"]) in done),
                     key=lambda r: (r["point"], r["seed"], r["follower"]))
        self._rewrite(rows, fol)
