"""Generated graphs (``[graph] generate``): every kind's edges, the leader's links, the weights,
determinism from the seed, the random kind's Bernoulli draw and its resampling."""

from __future__ import annotations

import numpy as np
import pytest

from etswarm.protocol.errors import SpecError
from etswarm.protocol.graph import unreachable_followers
from etswarm.protocol.graph_gen import generate_topology
from etswarm.protocol.spec.scenario import parse_scenario

BASE = """\
name = "gen"
[system]
S = [[0.0, 1.0], [-1.0, 0.0]]
[graph]
followers = {N}
{graph}
[observer]
h = 0.01
mu = 1.0
[trigger]
kind = "exponential"
[initial]
v = [1.0, 0.0]
[run]
steps = 10
"""


def inner_edges(t) -> set[tuple[int, int]]:
    return {(j, i) for j, i in t.edges() if j != 0}


def test_line_ring_star_tree_complete_edges() -> None:
    assert inner_edges(generate_topology("line", 4)) == {(1, 2), (2, 3), (3, 4)}
    assert inner_edges(generate_topology("ring", 4)) == {(1, 2), (2, 3), (3, 4), (4, 1)}
    assert inner_edges(generate_topology("star", 4)) == {(1, 2), (1, 3), (1, 4)}
    assert inner_edges(generate_topology("tree", 7, branching=2)) == {
        (1, 2), (1, 3), (2, 4), (2, 5), (3, 6), (3, 7)}
    assert inner_edges(generate_topology("tree", 5, branching=3)) == {
        (1, 2), (1, 3), (1, 4), (2, 5)}
    full = generate_topology("complete", 4)
    assert inner_edges(full) == {(j, i) for j in range(1, 5) for i in range(1, 5) if i != j}
    for kind in ("line", "ring", "star", "tree", "complete"):
        t = generate_topology(kind, 6)
        assert t.out_neighbours(0) == [1]            # default leader link
        assert unreachable_followers(t, t.a0) == []


def test_leader_links_count_and_list() -> None:
    assert generate_topology("ring", 6, leader_links=3).out_neighbours(0) == [1, 2, 3]
    assert generate_topology("ring", 6, leader_links=[5, 2]).out_neighbours(0) == [2, 5]
    with pytest.raises(SpecError, match="follower 9 does not exist"):
        generate_topology("ring", 6, leader_links=[9])


def test_weights_constant_and_range_from_the_seed() -> None:
    t = generate_topology("ring", 10, weights=2.5)
    assert np.all(t.weights == 2.5) and t.a0[0] == 2.5
    a = generate_topology("complete", 10, weights=[0.5, 1.5], seed=3)
    b = generate_topology("complete", 10, weights=[0.5, 1.5], seed=3)
    c = generate_topology("complete", 10, weights=[0.5, 1.5], seed=4)
    assert np.all((a.weights >= 0.5) & (a.weights <= 1.5))
    np.testing.assert_array_equal(a.weights, b.weights)
    assert not np.array_equal(a.weights, c.weights)
    # the documented order: the followers' edges in CSR order, then the leader's
    rng = np.random.default_rng(3)
    w = rng.uniform(0.5, 1.5, size=90 + 1)
    np.testing.assert_array_equal(a.weights, w[:90])
    assert a.a0[0] == w[90]


def test_random_is_deterministic_and_bernoulli() -> None:
    a = generate_topology("random", 300, p=0.02, leader_links=3, seed=5)
    b = generate_topology("random", 300, p=0.02, leader_links=3, seed=5)
    c = generate_topology("random", 300, p=0.02, leader_links=3, seed=6)
    assert inner_edges(a) == inner_edges(b) and inner_edges(a) != inner_edges(c)
    assert all(i != j for j, i in inner_edges(a))
    # edge count ~ Binomial(N (N - 1), p): within 5 standard deviations of its mean
    n, p = 300 * 299, 0.02
    assert abs(len(inner_edges(a)) - n * p) < 5 * np.sqrt(n * p * (1 - p))
    # the documented algorithm: geometric gaps over the flat index (i - 1)(N - 1) + c
    assert inner_edges(a) == _first_draw(300, p, 5)   # (its first draw reaches everyone)
    assert unreachable_followers(a, a.a0) == []


def _first_draw(N: int, p: float, seed: int) -> set[tuple[int, int]]:
    rng = np.random.default_rng(seed)
    n = N * (N - 1)
    flat = np.cumsum(rng.geometric(p, size=int(p * n * 1.05) + 64)) - 1
    flat = flat[flat < n]
    i, col = flat // (N - 1), flat % (N - 1)
    j = col + (col >= i)
    return {(int(jj) + 1, int(ii) + 1) for ii, jj in zip(i, j, strict=True)}


def test_random_is_redrawn_until_the_leader_reaches_everyone() -> None:
    # 60 followers at p = 0.05 (3 in-neighbours on average): seed 0's first draw leaves 3
    # followers unreachable, so the graph returned is a later draw of the same stream
    first = _first_draw(60, 0.05, 0)
    A = np.zeros((60, 60))
    for j, i in first:
        A[i - 1, j - 1] = 1.0
    a0 = np.eye(60)[0]
    assert len(unreachable_followers(A, a0)) == 3
    t = generate_topology("random", 60, p=0.05, seed=0)
    assert unreachable_followers(t, t.a0) == [] and inner_edges(t) != first
    assert inner_edges(generate_topology("random", 60, p=0.05, seed=0)) == inner_edges(t)
    with pytest.raises(SpecError, match="raise graph.p") as exc:
        generate_topology("random", 50, p=0.001, seed=0)
    assert exc.value.field == "graph.p"


def test_scenario_keeps_generate_keys_and_builds_once() -> None:
    sc = parse_scenario(BASE.format(N=40, graph='generate = "random"\np = 0.2\nseed = 2\n'
                                               'leader_links = [1, 2]\nweights = [1.0, 2.0]'))
    assert sc.topology() is sc.topology()
    again = parse_scenario(sc.to_toml())
    assert again == sc and 'generate = "random"' in sc.to_toml() and "edges" not in sc.to_toml()
    np.testing.assert_array_equal(again.topology().H, sc.topology().H)
    assert sc.topology().out_neighbours(0) == [1, 2]


@pytest.mark.parametrize(("graph", "field", "says"), [
    ('generate = "random"', "graph.p", "required for generate"),
    ('generate = "tree"\nbranching = 0', "graph.branching", ">= 1"),
    ('generate = "line"\nseed = -1', "graph.seed", ">= 0"),
    ('generate = "ring"\nweights = -1.0', "graph.weights", "must be > 0"),
    ('edges = [[0, 1], [1, 2], [2, 3]]\nleader_links = 2', "graph.leader_links",
     "goes with 'generate' only"),
])
def test_validation_names_the_field(graph: str, field: str, says: str) -> None:
    with pytest.raises(SpecError) as exc:
        parse_scenario(BASE.format(N=3, graph=graph))
    assert exc.value.field == field and says in str(exc.value)
