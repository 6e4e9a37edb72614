"""The FollowerObserver's arithmetic, step by step, against two oracles.

* ``tests/kits/observer_ieee.py``: the update and the gap written out in Python floats in the
  order :class:`~etswarm.protocol.observer.ObserverBank` documents. Every decision, every
  broadcast and every number of eta, the predictors and their steps must be identical (compared
  as raw bytes: 0 ulp), for each follower in a bank of its own and for all of them in one bank.
* ``tests/kits/observer_oracle.py``: the observer as it was before the CPU work (a frozen copy,
  numpy and BLAS products). The same decisions and broadcasts, the numbers within rounding
  (a BLAS may fuse a multiply and an add; the bank rounds each).

Both run the same random networks — random S of every spectral kind (``randsys``), random
digraphs, every trigger kind, random delivery delays (late broadcasts rolled forward), a
keepalive, a death and a rejoin.
"""

from __future__ import annotations

import numpy as np
import pytest
from observer_ieee import IeeeObserver
from observer_oracle import OracleObserver
from randsys import random_S, random_topology

from etswarm.protocol.discretize import zoh
from etswarm.protocol.observer import (
    THRESHOLD_CHUNK,
    Broadcast,
    FollowerObserver,
    ObserverBank,
)
from etswarm.protocol.triggers import Trigger

STEPS = 600   # more than two threshold chunks


def _network(seed: int, cls: type, keepalive: int, bank: bool = False
             ) -> tuple[list, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    S = random_S(rng)
    n = S.shape[0]
    h = float(rng.choice([1e-3, 0.01, 0.05]))
    E, Phi = zoh(S, h)
    N = int(rng.integers(2, 7))
    topo = random_topology(rng, N)
    kinds = ["exponential", "reciprocal", "log", "periodic"]
    obs = []
    for i in range(1, N + 1):
        nbrs = topo.in_neighbours(i)
        tr = Trigger(str(rng.choice(kinds)), sigma=float(rng.uniform(0.01, 0.5)),
                     alpha=float(rng.uniform(0.0, 3.0)))
        eta0 = rng.standard_normal(n)
        obs.append(cls(i, nbrs, E=E, Phi=Phi, gain=float(rng.uniform(0.2, 2.0)), trigger=tr,
                       h=h, eta0=eta0, keepalive=keepalive))
    v0 = rng.standard_normal(n)
    if bank:
        ObserverBank.gather(obs)
    return obs, E, v0


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _run(seed: int, cls: type, keepalive: int, bank: bool = False) -> list[tuple]:
    """Step a network with random delays (a seeded schedule: the same for both classes);
    return everything observable at every step (``bank``: all followers in one
    :class:`ObserverBank`)."""
    obs, E, v = _network(seed, cls, keepalive, bank)
    rng = np.random.default_rng(seed + 1000)
    N = len(obs)
    out_nb = {j: [o for o in obs if j in o.neighbours] for j in range(N + 1)}
    held: dict[int, list[tuple[FollowerObserver, Broadcast]]] = {}
    dead = (int(rng.integers(1, N + 1)), 200, 260)   # follower, died at, rejoined at
    log: list[tuple] = []
    for k in range(STEPS + 1):
        if k == dead[2]:
            o = obs[dead[0] - 1]
            o.resume(k, {j: (v.copy() if j == 0 else obs[j - 1].pred[0].copy(),
                             k if j == 0 else int(obs[j - 1].pred_step[0]))
                         for j in o.neighbours})
        live = [o for o in obs if not (o.id == dead[0] and dead[1] <= k < dead[2])]
        sent = [(0, Broadcast(0, k, k, v.copy()))]
        for o in live:
            b = o.decide()
            log.append((k, o.id, None if b is None else
                        (b.step, b.index, b.forced, b.eta.copy())))
            if b is not None:
                sent.append((o.id, b))
        for j, b in sent:
            for o in out_nb[j]:
                d = int(rng.choice([0, 0, 0, 1, 3]))
                held.setdefault(k + d, []).append((o, b))
        now = sorted(held.pop(k, []), key=lambda m: (m[1].step, m[1].sender))
        for o, b in now:
            if o in live:
                log.append((k, o.id, "late", o.receive(b)))
        if k < STEPS:
            for o in live:
                o.update()
                log.append((k, o.id, o.eta.copy(), o.pred.copy(), o.pred_step.copy(),
                            o.events, o.late, o.forced))
            v = E @ v
    for o in obs:
        log.append(("end", o.id, o.own_prediction, o.k))
    return log


def _bits(x: object) -> object:
    """A log entry with its arrays as raw bytes."""
    if isinstance(x, np.ndarray):
        return x.tobytes()
    if isinstance(x, tuple):
        return tuple(_bits(y) for y in x)
    return x


def _close(a: object, b: object) -> bool:
    """Equal, but arrays of floats within rounding (relative to the entry's largest value)."""
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype.kind == "f":
        scale = max(1.0, float(np.nanmax(np.abs(b), initial=0.0)))
        return a.shape == b.shape and bool(np.all(np.abs(a - b) <= 1e-12 * scale))
    if isinstance(a, np.ndarray):
        return bool(np.array_equal(a, b))
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("keepalive", [0, 37])
@pytest.mark.parametrize("bank", [False, True], ids=["alone", "one-bank"])
def test_bit_identical_to_the_float_oracle(seed: int, keepalive: int, bank: bool) -> None:
    new = _run(seed, FollowerObserver, keepalive, bank)
    ieee = _run(seed, IeeeObserver, keepalive)
    assert len(new) == len(ieee)
    for a, b in zip(new, ieee, strict=True):
        assert _bits(a) == _bits(b)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("keepalive", [0, 37])
def test_the_original_observers_decisions_and_numbers_within_rounding(seed: int,
                                                                      keepalive: int) -> None:
    """Until the first decision whose gap is within rounding of its threshold (an unstable S
    makes the states grow: then the gap, a difference of large numbers, is known only to that
    many digits and either answer is the formula's); there the two may part."""
    new, old = _run(seed, FollowerObserver, keepalive), _run(seed, OracleObserver, keepalive)
    last: dict[int, tuple] = {}                  # each follower's latest update entry
    obs, _, _ = _network(seed, OracleObserver, keepalive)
    for a, b in zip(new, old, strict=True):
        if _close(a, b):
            if len(b) == 8:
                last[b[1]] = b
            continue
        k, i = b[0], b[1]
        assert k != "end" and (a[2] is None) != (b[2] is None), (a, b)   # a decision parted
        eta, pred = last[i][2], last[i][3]
        gap = float(np.linalg.norm(eta - pred[0]))
        o = obs[i - 1]
        thr = float(o.trigger.threshold(k * o.h))
        assert abs(gap - thr) <= 1e-12 * max(1.0, float(np.abs(eta).max())), (k, i, gap, thr)
        return
    assert len(new) == len(old)


def test_thresholds_cached_equal_the_trigger_per_step() -> None:
    rng = np.random.default_rng(5)
    for kind in ("exponential", "reciprocal", "log", "periodic"):
        tr = Trigger(kind, sigma=0.7, alpha=float(rng.uniform(0, 4)))
        o = FollowerObserver(1, {0: 1.0}, E=np.eye(2), Phi=np.eye(2), gain=1.0, trigger=tr,
                             h=0.0137, eta0=np.zeros(2))
        for k in (0, 1, 5, THRESHOLD_CHUNK - 1, THRESHOLD_CHUNK, 3 * THRESHOLD_CHUNK + 7, 2,
                  10**6):
            assert _same(np.float64(o.threshold(k)), np.float64(tr.threshold(k * 0.0137)))


def _clone(o: FollowerObserver) -> FollowerObserver:
    return o.copy()


@pytest.mark.parametrize("seed", range(6))
def test_a_batch_of_quiet_steps_is_stepping_every_tick(seed: int) -> None:
    """lookahead + commit = decide/update per tick while nothing arrives: the same decisions
    (none, then the broadcast where the run stops), the same eta row by row (the trace), the
    same state afterwards, also when messages arrive after the commit."""
    obs, E, v = _network(seed, FollowerObserver, keepalive=0 if seed % 2 else 150)
    rng = np.random.default_rng(seed)
    for o in obs:
        for _ in range(int(rng.integers(0, 40))):   # somewhere along its way
            o.decide()
            o.update()
        run = o.lookahead(400)
        assert run.start == o.k
        tick = _clone(o)
        upto = int(rng.integers(0, run.quiet + 1))
        for j in range(run.quiet):
            assert tick.decide() is None
            tick.update()
            assert _same(tick.eta, run.etas[j]) and _same(tick.pred, run.preds[j])
            if j + 1 == upto:
                stepped = _clone(tick)
        if upto == 0:
            stepped = _clone(o)
        if run.quiet < 400:
            assert tick.decide() is not None      # the step where the batch had to stop
        o.commit(run, upto)
        assert o.k == stepped.k == run.start + upto
        # the committed observer and the one stepped per tick go on identically
        for k in range(60):
            out = [x.decide() for x in (o, stepped)]
            assert (out[0] is None) == (out[1] is None)
            if out[0] is not None:
                assert _same(out[0].eta, out[1].eta) and out[0].index == out[1].index
            for x in (o, stepped):
                for j in x.neighbours:
                    if (k + j) % 7 == 0:
                        x.receive(Broadcast(j, x.k, x.k, np.full(len(x.eta), 0.1 * j)))
                x.update()
            assert _same(o.eta, stepped.eta) and _same(o.pred, stepped.pred)
            assert o.events == stepped.events


def test_commit_refuses_another_state() -> None:
    obs, _, _ = _network(1, FollowerObserver, keepalive=0)
    o = obs[0]
    run = o.lookahead(5)
    o.decide()
    o.update()
    with pytest.raises(RuntimeError, match="does not start at this state"):
        o.commit(run, 1)
    with pytest.raises(ValueError, match="can commit"):
        o.commit(o.lookahead(2), 3)


@pytest.mark.parametrize("seed", range(4))
def test_a_bank_advances_any_subset_of_its_rows_as_each_alone(seed: int) -> None:
    """Followers in one bank step on their own schedules (a random subset per round: the bank
    advances some rows, by index), another joins mid-way (the bank grows its rows, and its width
    when that one has more in-neighbours, and re-binds them): each stays bit for bit what it
    is alone."""
    obs, _, _ = _network(seed, FollowerObserver, keepalive=0)
    twins = [o.copy() for o in obs]                 # each in a bank of its own
    bank = ObserverBank.gather(obs[:-1])
    rng = np.random.default_rng(seed)
    for rnd in range(120):
        if rnd == 40:                                # the last one joins, with its state
            bank.join(obs[-1])
        members = obs if rnd >= 40 else obs[:-1]
        for o, t in zip(obs, twins, strict=True):
            if o in members and rng.random() < 0.6:
                heard = [j for j in o.neighbours if rng.random() < 0.1]
                for x in (o, t):
                    x.decide()
                    for j in heard:
                        x.receive(Broadcast(j, x.k, x.k, np.full(len(x.eta), 0.3 * j)))
                    x.update()
        for o, t in zip(obs, twins, strict=True):
            assert o.k == t.k
            assert _bits(o.eta) == _bits(t.eta) and _bits(o.pred) == _bits(t.pred)
    assert bank.size == len(obs) and obs[-1]._bank is bank
    # a bank that one of them left, and which grows later, does not take it back
    old = ObserverBank(obs[0].E, obs[0].Phi)
    first = obs[0].copy()
    old.join(first)
    bank.join(first)
    old.join(obs[-1].copy())                         # grows: 1 -> 2 -> 4 rows
    old.join(obs[-1].copy())
    assert first._bank is bank and old.members[0] is None


def test_a_bank_holds_one_runs_followers_and_its_state_is_read_only() -> None:
    obs, _, _ = _network(3, FollowerObserver, keepalive=0)
    other = FollowerObserver(1, {0: 1.0}, E=2 * obs[0].E, Phi=obs[0].Phi, gain=1.0,
                             trigger=obs[0].trigger, h=obs[0].h, eta0=obs[0].eta)
    with pytest.raises(ValueError, match="another E or Phi"):
        ObserverBank.gather(obs).join(other)
    with pytest.raises(ValueError):
        obs[0].eta[0] = 1.0                          # read-only: write through the methods
