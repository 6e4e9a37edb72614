"""Every Zenoh key expression of a swarm run, built by one function: :func:`key`.

A run owns the subtree ``etswarm/<run-id>/``::

    etswarm/<run>/obs/<i>/eta      follower i's event broadcast (only when its event fires)
    etswarm/<run>/obs/0/v          the leader's sample v(t_k), every step
    etswarm/<run>/alive/<who>      liveliness: joined (subscriptions declared); who = id | runner
    etswarm/<run>/ready/<i>        liveliness: agent i sees every agent it publishes to
    etswarm/<run>/ctl              control from the runner (start, stop)
    etswarm/<run>/telemetry/<i>    agent i's progress, a few times a second
    etswarm/<run>/trace/<i>        queryable: agent i's trace (an ``.npz``), also before the end
    etswarm/<run>/status/<i>       queryable: agent i's status (JSON: id, pid, host, plan digest)
    etswarm/<run>/plan             queryable (the runner): the run's plan, the Problem's .npz
    etswarm/<run>/start            queryable (the runner): the start message, once sent
    etswarm/<run>/runner           queryable (the runner): who runs the run (its endpoint, host,
                                   pid): a second runner of the same run id asks it first

``who`` may be ``"*"`` to build a subscription that matches every agent. :func:`parse_key` is
the inverse for concrete keys, :func:`key_matches` decides whether a key expression with
wildcards (``*`` one chunk, ``**`` any number) matches a concrete key, as Zenoh does. Pure: no
Zenoh import, strings only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["ROOT", "KINDS", "RUNNER", "key", "parse_key", "ParsedKey", "valid_run_id",
           "key_matches"]

ROOT = "etswarm"
RUNNER = "runner"
#: kind -> (path template relative to ``etswarm/<run>/``, needs a ``who``)
_TEMPLATES = {
    "eta": "obs/{who}/eta",
    "v": "obs/0/v",
    "alive": "alive/{who}",
    "ready": "ready/{who}",
    "ctl": "ctl",
    "telemetry": "telemetry/{who}",
    "trace": "trace/{who}",
    "status": "status/{who}",
    "plan": "plan",
    "start": "start",
    "runner": "runner",
}
KINDS = tuple(_TEMPLATES)
_RUN_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def valid_run_id(run_id: str) -> bool:
    """A run id is 1–64 characters of ``[A-Za-z0-9_-]`` (no ``/``, ``*``, ``$``, ``?``, ``#``)."""
    return isinstance(run_id, str) and bool(_RUN_ID.match(run_id))


def key(run_id: str, kind: str, who: int | str | None = None) -> str:
    """Return the key expression of ``kind`` in run ``run_id`` for agent ``who``.

    ``who`` is an agent id (``0`` leader, ``1..N`` followers), ``"*"`` (all agents),
    ``"runner"`` (``alive`` only) or ``None`` for the kinds without one (``v``, ``ctl``).

    >>> key("r1", "eta", 3)
    'etswarm/r1/obs/3/eta'
    >>> key("r1", "v")
    'etswarm/r1/obs/0/v'
    """
    if not valid_run_id(run_id):
        raise ValueError(f"run id must be 1-64 characters of [A-Za-z0-9_-], got {run_id!r}")
    if kind not in _TEMPLATES:
        raise ValueError(f"unknown key kind {kind!r}; expected one of {', '.join(KINDS)}")
    template = _TEMPLATES[kind]
    if "{who}" not in template:
        if who is not None:
            raise ValueError(f"key kind {kind!r} takes no agent id, got {who!r}")
        return f"{ROOT}/{run_id}/{template}"
    if who is None:
        raise ValueError(f"key kind {kind!r} needs an agent id (or '*')")
    if isinstance(who, bool):
        raise ValueError(f"agent id must be an int, '*' or 'runner', got {who!r}")
    if isinstance(who, int):
        if who < 0:
            raise ValueError(f"agent id must be >= 0, got {who}")
        if kind == "eta" and who == 0:
            raise ValueError("the leader (id 0) publishes on 'v', not 'eta'")
    elif who == RUNNER:
        if kind != "alive":
            raise ValueError(f"'runner' only has an 'alive' key, not {kind!r}")
    elif who != "*":
        raise ValueError(f"agent id must be an int, '*' or 'runner', got {who!r}")
    return f"{ROOT}/{run_id}/{template.format(who=who)}"


@dataclass(frozen=True)
class ParsedKey:
    """A concrete key split into its run id, kind and agent (``None`` or ``"runner"``)."""

    run_id: str
    kind: str
    who: int | str | None


def parse_key(expr: str) -> ParsedKey:
    """Inverse of :func:`key` for concrete (wildcard-free) keys; ``ValueError`` otherwise."""
    parts = str(expr).split("/")
    if len(parts) < 3 or parts[0] != ROOT or not valid_run_id(parts[1]):
        raise ValueError(f"not an etswarm key: {expr!r}")
    run_id, rest = parts[1], parts[2:]
    for kind, template in _TEMPLATES.items():
        tpl = template.split("/")
        if len(tpl) != len(rest):
            continue
        who: int | str | None = None
        ok = True
        for t, r in zip(tpl, rest, strict=True):
            if t == "{who}":
                if r.isdigit():
                    who = int(r)
                elif r == RUNNER and kind == "alive":
                    who = RUNNER
                else:
                    ok = False
            elif t != r:
                ok = False
        if ok and not (kind == "eta" and who == 0):
            return ParsedKey(run_id, kind, who)
    raise ValueError(f"not an etswarm key: {expr!r}")


def key_matches(expr: str, concrete: str) -> bool:
    """Whether the key expression ``expr`` (chunks ``*``: exactly one, ``**``: zero or more)
    matches the wildcard-free key ``concrete``.

    >>> key_matches("etswarm/r1/obs/*/eta", "etswarm/r1/obs/3/eta")
    True
    >>> key_matches("etswarm/**", "etswarm/r1/ctl")
    True
    """
    pat, key_ = expr.split("/"), concrete.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(pat):
            return j == len(key_)
        if pat[i] == "**":
            return any(match(i + 1, m) for m in range(j, len(key_) + 1))
        if j == len(key_):
            return False
        return (pat[i] == "*" or pat[i] == key_[j]) and match(i + 1, j + 1)

    return match(0, 0)
