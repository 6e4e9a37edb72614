"""Agent ids as a user writes them: ``"3,4"``, ``"2-5"``, ``"1-25,40"`` (0 is the leader).

Used by ``etswarm run --remote`` and by ``etswarm host --ids`` / ``python -m etswarm.agents
--ids`` (a packed host's agents). Pure: strings in, sorted id tuples out, :class:`ValueError`
with the fix otherwise; :func:`format_ids` writes them back compactly; :func:`check_agent_ids`
is the one check that ids name agents of a run (the leader 0, the followers 1..N), used by the
agent process, a packed host, the runner, ``etswarm run --remote`` and the access rules.
"""

from __future__ import annotations

from collections.abc import Iterable

from etswarm.protocol.errors import SpecError

__all__ = ["parse_agent_ids", "format_ids", "check_agent_ids", "MAX_AGENT_IDS"]

#: ids one option may name (a swarm is smaller)
MAX_AGENT_IDS = 100_000


def parse_agent_ids(text: str) -> tuple[int, ...]:
    """``"3,4"`` or ``"2-5"`` -> agent ids (0 is the leader), sorted, each once."""
    out: set[int] = set()
    parts = [p.strip() for p in text.split(",")]
    if not any(parts):
        raise ValueError(f"expected agent ids like '3,4' or '2-5', got {text!r}")
    for part in filter(None, parts):
        a, dash, b = part.partition("-")
        try:
            lo, hi = int(a), int(b if dash else a)
        except ValueError:
            raise ValueError(f"expected agent ids like '3,4' or '2-5', got {text!r}") from None
        if lo < 0 or hi < lo:
            raise ValueError(f"{part!r} is not a range of agent ids (0 = the leader, then "
                             "1..N); write LOW-HIGH with LOW <= HIGH, e.g. 2-5")
        if hi - lo + len(out) >= MAX_AGENT_IDS:
            raise ValueError(f"{text!r} names more than {MAX_AGENT_IDS} agents; a swarm has "
                             "N + 1, give the ids of this run")
        out.update(range(lo, hi + 1))
    return tuple(sorted(out))


def format_ids(ids: Iterable[int]) -> str:
    """``[1, 2, 3, 7]`` -> ``"1-3,7"`` (what :func:`parse_agent_ids` reads back)."""
    xs = sorted(set(ids))
    runs: list[str] = []
    j = 0
    while j < len(xs):
        k = j
        while k + 1 < len(xs) and xs[k + 1] == xs[k] + 1:
            k += 1
        runs.append(str(xs[j]) if k == j else f"{xs[j]}-{xs[k]}")
        j = k + 1
    return ",".join(runs)


def check_agent_ids(ids: Iterable[int], followers: int, *, field: str) -> None:
    """Every id names an agent of a run of ``followers`` followers: the leader 0 or a follower
    ``1..N``; else :class:`SpecError` naming ``field``, the ids and the range."""
    bad = sorted({int(i) for i in ids if not 0 <= int(i) <= followers})
    if bad:
        who = f"agent {bad[0]} does not" if len(bad) == 1 else \
            f"agents {format_ids(bad)} do not"
        raise SpecError(f"{who} exist: the scenario has the leader 0 and followers "
                        f"1..{followers}; give {field} in 0..{followers}", field=field)
