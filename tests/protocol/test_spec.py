"""Scenario files: parsing, validation messages, numpy views, round trip, the shipped library."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etswarm.protocol.errors import AssumptionError, SpecError
from etswarm.protocol.spec.scenario import (
    MAX_H_NORM,
    load_scenario,
    parse_scenario,
    scenario_from_dict,
)
from etswarm.protocol.triggers import Trigger

LIBRARY = Path(__file__).resolve().parents[2] / "scenarios" / "library"

# The shape every scenario file must support (the contract in the brief; paper Example 3).
BASE = """\
name = "paper-example-3"
[system]
S = [[0.0, 1.0], [-1.0, 0.0]]          # leader dv/dt = S v
[graph]
followers = 4
edges = [[0,1],[0,2],[4,1],[1,2],[4,3],[3,4],[3,2],[2,3],[2,4]]   # [from, to]; 0 is the leader
[observer]
h = 0.001
mu = 1.5
[trigger]
kind = "exponential"
sigma = 1.0
alpha = 0.25
[initial]
v = [1.0, 0.0]
eta = "zeros"
[run]
steps = 20000
seed = 0
"""

EDGES = "edges = [[0,1],[0,2],[4,1],[1,2],[4,3],[3,4],[3,2],[2,3],[2,4]]"

# H of the paper's Examples 1-3 (Section V), as printed there.
PAPER_H = {
    "paper-example-1": [[2, -1, 0], [0, 1, -1], [-1, -1, 2]],
    "paper-example-2": [[2, -1, 0], [-1, 2, -1], [0, -1, 1]],
    "paper-example-3": [[2, 0, 0, -1], [-1, 3, -1, 0], [0, -1, 2, -1], [0, -1, -1, 2]],
}


def variant(old: str, new: str, text: str = BASE) -> str:
    """``text`` with the first ``old`` replaced (fails loudly if ``old`` is absent)."""
    assert old in text, old
    return text.replace(old, new, 1)


def after(section_line: str, extra: str) -> str:
    """``BASE`` with ``extra`` lines inserted right after ``section_line``."""
    return variant(section_line, section_line + "\n" + extra)


# -- the contract shape ----------------------------------------------------------------------

def test_base_example_parses_to_numpy_views():
    sc = parse_scenario(BASE)
    assert sc.name == "paper-example-3"
    assert (sc.n, sc.followers) == (2, 4)
    np.testing.assert_array_equal(sc.S(), [[0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(sc.topology().H, PAPER_H["paper-example-3"])
    np.testing.assert_array_equal(sc.gains(), np.ones(4))
    np.testing.assert_array_equal(sc.v0(), [1.0, 0.0])
    np.testing.assert_array_equal(sc.eta0(), np.zeros((4, 2)))
    assert sc.triggers() == [Trigger("exponential", 1.0, 0.25)] * 4
    assert (sc.observer.h, sc.observer.mu, sc.run.steps, sc.run.seed) == (0.001, 1.5, 20000, 0)
    assert sc.source == "<string>"


def test_H_given_directly_and_followers_optional():
    text = variant(f"followers = 4\n{EDGES}",
                   "H = [[2.0, 0.0, 0.0, -1.0], [-1.0, 3.0, -1.0, 0.0], [0.0, -1.0, 2.0, -1.0], "
                   "[0.0, -1.0, -1.0, 2.0]]")
    sc = parse_scenario(text)
    assert sc.followers == 4
    assert sc.topology().edges() == parse_scenario(BASE).topology().edges()
    assert parse_scenario(variant("H = ", "followers = 4\nH = ", text)).followers == 4


def test_weighted_edges_enter_H():
    sc = parse_scenario(variant(EDGES, "edges = [[0, 1, 2.5], [1, 2], [2, 3], [3, 4]]"))
    np.testing.assert_array_equal(sc.topology().H[:2], [[2.5, 0, 0, 0], [-1, 1, 0, 0]])


def test_gains_and_explicit_eta():
    text = after("mu = 1.5", "D = [1.0, 2.0, 3.0, 4.0]")
    text = variant('eta = "zeros"', 'eta = [[1, 2], [3, 4], [5, 6], [7, 8.5]]', text)
    sc = parse_scenario(text)
    np.testing.assert_array_equal(sc.gains(), [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(sc.eta0(), [[1, 2], [3, 4], [5, 6], [7, 8.5]])


def test_trigger_overrides_apply_per_agent():
    text = after("alpha = 0.25", "[[trigger.agents]]\nid = 2\nsigma = 0.5\n"
                                 "[[trigger.agents]]\nid = 4\nkind = \"log\"\nalpha = 1.0")
    tr = parse_scenario(text).triggers()
    assert tr == [Trigger("exponential", 1.0, 0.25), Trigger("exponential", 0.5, 0.25),
                  Trigger("exponential", 1.0, 0.25), Trigger("log", 1.0, 1.0)]


def test_envelope_uses_bound_alpha():
    sc = parse_scenario(variant('kind = "exponential"', 'kind = "reciprocal"'))
    assert sc.envelope().alpha == 0.0
    sc = parse_scenario(after("alpha = 0.25", "bound_alpha = 0.1"))
    assert sc.envelope().alpha == 0.1
    assert parse_scenario(variant('kind = "exponential"', 'kind = "periodic"')).envelope() is None


def test_eta_random_is_reproducible_by_seed():
    text = variant('eta = "zeros"', 'eta = "random"')
    a, b = parse_scenario(text).eta0(), parse_scenario(text).eta0()
    assert a.shape == (4, 2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, np.random.default_rng(0).standard_normal((4, 2)))
    c = parse_scenario(variant("seed = 0", "seed = 7", text)).eta0()
    assert not np.allclose(a, c)
    np.testing.assert_array_equal(parse_scenario(text).with_overrides(seed=7).eta0(), c)


# -- overrides --------------------------------------------------------------------------------

def test_with_overrides_returns_validated_copy():
    sc = parse_scenario(BASE, source="ex3.toml")
    new = sc.with_overrides(h=0.01, mu=2.0, steps=50)
    assert (new.observer.h, new.observer.mu, new.run.steps) == (0.01, 2.0, 50)
    assert (sc.observer.h, sc.observer.mu, sc.run.steps) == (0.001, 1.5, 20000)
    assert new.source == "ex3.toml"
    assert sc.with_overrides() == sc


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"h": 0.0}, r"^ex3\.toml: observer\.h: must be > 0, got 0\.0$"),
    ({"h": float("nan")}, r"^ex3\.toml: observer\.h: must be a finite number, got nan"),
    ({"mu": -1.0}, r"^ex3\.toml: observer\.mu: must be > 0, got -1\.0$"),
    ({"steps": 0}, r"^ex3\.toml: run\.steps: must be >= 1, got 0$"),
    ({"steps": 2.5}, r"^ex3\.toml: run\.steps: expected an integer, got 2\.5$"),
])
def test_with_overrides_rejects_bad_values(kwargs, match):
    with pytest.raises(SpecError, match=match):
        parse_scenario(BASE, source="ex3.toml").with_overrides(**kwargs)


# -- round trip ---------------------------------------------------------------------------------

ROUND_TRIP_CASES = {
    "base": BASE,
    "H": variant(f"followers = 4\n{EDGES}", "H = [[1.0, 0.0], [-0.5, 0.5]]"),
    "everything": variant(
        'eta = "zeros"', 'eta = [[1e-300, -0.0], [3.0, 4.0], [1e16, 6.0], [7.0, 8.0]]',
        after("alpha = 0.25", "bound_alpha = 0.1\n[[trigger.agents]]\nid = 3\nkind = \"log\"")
        .replace('name = "paper-example-3"',
                 'name = "x"\ndescription = "quotes \\" back\\\\slash \\t tab \\u0001 é"')
        .replace("mu = 1.5", "mu = 1.5\nD = [0.5, 1.0, 2.0, 3.0]")
        .replace("[2,4]]", "[2,4,0.25]]")),
}


@pytest.mark.parametrize("text", list(ROUND_TRIP_CASES.values()), ids=list(ROUND_TRIP_CASES))
def test_to_toml_round_trips(text):
    sc = parse_scenario(text)
    again = parse_scenario(sc.to_toml())
    assert again == sc
    assert again.model_dump() == sc.model_dump()
    assert again.to_toml() == sc.to_toml()


def test_equality_ignores_source():
    assert parse_scenario(BASE, source="a.toml") == parse_scenario(BASE, source="b.toml")
    assert parse_scenario(BASE) != parse_scenario(BASE).with_overrides(h=0.5)


finite = st.floats(min_value=-1e300, max_value=1e300, width=64)


@settings(max_examples=40, deadline=None)
@given(S=st.lists(finite, min_size=4, max_size=4), v=st.lists(finite, min_size=2, max_size=2),
       h=st.floats(min_value=1e-12, max_value=1e6), description=st.text(max_size=20))
def test_round_trip_property(S, v, h, description):
    # the scenario model refuses h ||S||_1 beyond MAX_H_NORM (e^(Sh) loses all accuracy)
    h = h / max(1.0, h * max(abs(S[0]) + abs(S[2]), abs(S[1]) + abs(S[3])) / (0.5 * MAX_H_NORM))
    sc = scenario_from_dict({
        "name": "prop", "description": description,
        "system": {"S": [S[:2], S[2:]]},
        "graph": {"followers": 2, "edges": [[0, 1], [1, 2]]},
        "observer": {"h": h, "mu": 1.0},
        "trigger": {"kind": "periodic"},
        "initial": {"v": v},
        "run": {"steps": 3},
    })
    assert parse_scenario(sc.to_toml()) == sc


# -- validation: one precise SpecError for the first problem ------------------------------------

DROP_GRAPH = f"followers = 4\n{EDGES}"
# name -> (text, pattern); a leading ``^`` anchors right after the ``ex.toml: `` source prefix.
INVALID = {
    # system
    "S not square": (variant("S = [[0.0, 1.0], [-1.0, 0.0]]", "S = [[0.0, 1.0, 2.0], [1, 2, 3]]"),
                     r"system\.S: has shape \(2, 3\) but should be square"),
    "S ragged": (variant("S = [[0.0, 1.0], [-1.0, 0.0]]", "S = [[0.0, 1.0], [-1.0]]"),
                 r"system\.S: row 1 has 1 entry but row 0 has 2 entries; every row must have"),
    "S empty": (variant("S = [[0.0, 1.0], [-1.0, 0.0]]", "S = []"),
                r"system\.S: is empty; expected a non-empty square matrix"),
    "S nan": (variant("[-1.0, 0.0]]", "[nan, 0.0]]"),
              r"system\.S\[1\]\[0\]: must be a finite number, got nan; NaN and inf are not"),
    "S text": (variant("[-1.0, 0.0]]", "[-1.0, \"x\"]]"),
               r"system\.S\[1\]\[1\]: expected a number, got 'x'"),
    "S not a table": (variant("[system]\nS = [[0.0, 1.0], [-1.0, 0.0]]", "system = 3"),
                      r"^system: expected a table \(\[system\] section\), got 3$"),
    # graph
    "edge from missing follower": (variant("[2,4]]", "[2,4],[5,1]]"),
                                   r"graph\.edges\[9\]: edge from vertex 5, but vertices are 0 "
                                   r"\(leader\) \.\. 4; raise graph\.followers or fix the edge"),
    "edge to missing follower": (variant("[2,4]]", "[2,4],[1,7]]"),
                                 r"graph\.edges\[9\]: edge into vertex 7, but followers are 1 "
                                 r"\.\. 4"),
    "edge into leader": (variant("[2,4]]", "[2,4],[1,0]]"),
                         r"graph\.edges\[9\]: edge into vertex 0.*the leader 0 receives nothing"),
    "self-loop": (variant("[2,4]]", "[2,4],[3,3]]"),
                  r"graph\.edges\[9\]: self-loop on follower 3; remove it"),
    "duplicate edge": (variant("[2,4]]", "[2,4],[1,2]]"),
                       r"graph\.edges\[9\]: duplicate edge \[1, 2\]"),
    "duplicate leader edge": (variant("[0,2],", "[0,2],[0,1],"),
                              r"graph\.edges\[2\]: duplicate edge \[0, 1\]"),
    "float vertex": (variant("[2,4]]", "[2,4],[0,1.0]]"),
                     r"graph\.edges\[9\]: 'to' must be an integer vertex id"),
    "short edge": (variant("[2,4]]", "[2,4],[0]]"),
                   r"graph\.edges\[9\]: expected \[from, to\] or \[from, to, weight\], got \[0\]"),
    "huge weight": (variant("[2,4]]", "[2,4,1e308]]"),
                    r"graph\.edges\[8\]: weight 1e\+308 is too large: .*overflow float64 beyond "
                    r"1e\+150; rescale the weights"),
    "bad weight": (variant("[2,4]]", "[2,4,-1.0]]"),
                   r"graph\.edges\[8\]: weight must be a finite number > 0, got -1\.0"),
    "no spanning tree": (variant("[0,1],[0,2],[4,1],[1,2],", "[0,1],[4,1],"),
                         r"graph\.edges: no spanning tree rooted at the leader \(Assumption 1\): "
                         r"the leader cannot reach follower\(s\) 2, 3, 4;"),
    "edges and H": (variant("followers = 4", "followers = 4\nH = [[1.0]]"),
                    r"^graph: give either 'edges' \(with 'followers'\) or 'H', not both"),
    "neither edges nor H": (variant(DROP_GRAPH, ""), r"^graph: no graph given; add 'edges ="),
    "edges without followers": (variant("followers = 4\n", ""),
                                r"graph\.followers: required when the graph is given by 'edges'"),
    "followers zero": (variant("followers = 4", "followers = 0"),
                       r"graph\.followers: must be >= 1, got 0"),
    "followers vs H": (variant(DROP_GRAPH, "followers = 3\nH = [[1.0, 0.0], [-1.0, 1.0]]"),
                       r"graph\.followers: is 3 but graph\.H is 2×2; make them agree"),
    "H positive off-diagonal": (variant(DROP_GRAPH, "H = [[1.0, 0.5], [-1.0, 1.0]]"),
                                r"graph\.H: off-diagonal entry H\[0\]\[1\] = 0\.5 is positive"),
    "H no spanning tree": (variant(DROP_GRAPH, "H = [[1.0, 0.0], [0.0, 0.0]]"),
                           r"graph\.H: no spanning tree .* cannot reach follower\(s\) 2;"),
    # observer
    "h zero": (variant("h = 0.001", "h = 0.0"), r"observer\.h: must be > 0, got 0\.0$"),
    "h negative": (variant("h = 0.001", "h = -0.1"), r"observer\.h: must be > 0, got -0\.1$"),
    "h inf": (variant("h = 0.001", "h = inf"),
              r"observer\.h: must be a finite number, got inf; NaN and inf are not allowed"),
    "h text": (variant("h = 0.001", "h = \"0.1\""), r"observer\.h: expected a number, got '0\.1'"),
    "h missing": (variant("h = 0.001\n", ""),
                  r"observer\.h: required key 'h' is missing in \[observer\]; add it, e\.g\. "
                  r"h = 0\.001"),
    "mu zero": (variant("mu = 1.5", "mu = 0"), r"observer\.mu: must be > 0, got 0$"),
    "mu nan": (variant("mu = 1.5", "mu = nan"), r"observer\.mu: must be a finite number"),
    "D length": (after("mu = 1.5", "D = [1.0, 2.0]"),
                 r"observer\.D: has 2 entries but there are 4 followers; give one gain d_i"),
    "D nonpositive": (after("mu = 1.5", "D = [1.0, 2.0, 0.0, 1.0]"),
                      r"observer\.D\[2\]: must be > 0, got 0\.0"),
    # trigger
    "unknown kind": (variant('kind = "exponential"', 'kind = "expo"'),
                     r"trigger\.kind: unknown trigger kind 'expo'; expected one of exponential, "
                     r"reciprocal, log, periodic"),
    "sigma nonpositive": (variant("sigma = 1.0", "sigma = -1.0"),
                          r"trigger\.sigma: must be > 0, got -1\.0"),
    "alpha negative": (variant("alpha = 0.25", "alpha = -0.25"),
                       r"trigger\.alpha: must be >= 0, got -0\.25"),
    "bound_alpha negative": (after("alpha = 0.25", "bound_alpha = -1.0"),
                             r"trigger\.bound_alpha: must be >= 0, got -1\.0"),
    "agent id out of range": (after("alpha = 0.25", "[[trigger.agents]]\nid = 5\nsigma = 0.5"),
                              r"trigger\.agents\[0\]\.id: follower 5 does not exist; followers "
                              r"are 1\.\.4"),
    "agent id zero": (after("alpha = 0.25", "[[trigger.agents]]\nid = 0\nsigma = 0.5"),
                      r"trigger\.agents\[0\]\.id: follower 0 does not exist"),
    "agent id duplicated": (after("alpha = 0.25", "[[trigger.agents]]\nid = 2\nsigma = 0.5\n"
                                                  "[[trigger.agents]]\nid = 2\nalpha = 1.0"),
                            r"trigger\.agents\[1\]\.id: duplicate override for follower 2 "
                            r"\(already in trigger\.agents\[0\]\); merge them"),
    "agent kind": (after("alpha = 0.25", "[[trigger.agents]]\nid = 2\nkind = \"fast\""),
                   r"trigger\.agents\[0\]\.kind: unknown trigger kind 'fast'; expected one of"),
    "agent empty": (after("alpha = 0.25", "[[trigger.agents]]\nid = 2"),
                    r"trigger\.agents\[0\]: the override for follower 2 changes nothing"),
    "agent unknown key": (after("alpha = 0.25", "[[trigger.agents]]\nid = 2\nsgima = 1.0"),
                          r"trigger\.agents\[0\]\.sgima: unknown key 'sgima' in "
                          r"trigger\.agents\[0\]; did you mean 'sigma'\? allowed keys are id, "
                          r"kind, sigma, alpha"),
    # initial
    "v length": (variant("v = [1.0, 0.0]", "v = [1.0, 0.0, 0.0]"),
                 r"initial\.v: has length 3 but system\.S is 2×2; give 2 entries"),
    "v inf": (variant("v = [1.0, 0.0]", "v = [1.0, -inf]"),
              r"initial\.v\[1\]: must be a finite number, got -inf"),
    "eta count": (variant('eta = "zeros"', "eta = [[0.0, 0.0]]"),
                  r"initial\.eta: has 1 vector but there are 4 followers; give one vector per "
                  r"follower, or \"zeros\" or \"random\""),
    "eta length": (variant('eta = "zeros"', "eta = [[0, 0], [0, 0], [0], [0, 0]]"),
                   r"initial\.eta\[2\]: has length 1 but system\.S is 2×2; give 2 entries"),
    "eta nan": (variant('eta = "zeros"', "eta = [[0, 0], [0, nan], [0, 0], [0, 0]]"),
                r"initial\.eta\[1\]\[1\]: must be a finite number, got nan"),
    "eta text entry": (variant('eta = "zeros"', "eta = [[0, 0], [0, \"a\"], [0, 0], [0, 0]]"),
                       r"initial\.eta\[1\]\[1\]: expected a number, got 'a'"),
    "eta keyword": (variant('eta = "zeros"', 'eta = "ones"'),
                    r"initial\.eta: unknown value 'ones'; expected 'zeros' or 'random', or a list"),
    # run
    "steps zero": (variant("steps = 20000", "steps = 0"), r"run\.steps: must be >= 1, got 0$"),
    "steps float": (variant("steps = 20000", "steps = 1e4"),
                    r"run\.steps: expected an integer, got 10000\.0"),
    "seed negative": (variant("seed = 0", "seed = -1"), r"run\.seed: must be >= 0, got -1$"),
    # structure
    "missing section": (variant("[run]\nsteps = 20000\nseed = 0\n", ""),
                        r"^run: required section \[run\] is missing; add it"),
    "missing name": (variant('name = "paper-example-3"\n', ""),
                     r"^name: required key 'name' is missing at the top level"),
    "bad name": (variant('"paper-example-3"', '"paper example/3"'),
                 r"^name: 'paper example/3' is not a valid name; use letters, digits"),
    "unknown key in section": (after("mu = 1.5", "gain = 2.0"),
                               r"^observer\.gain: unknown key 'gain' in \[observer\]; allowed "
                               r"keys are h, mu, D$"),
    "unknown top-level key": (after('name = "paper-example-3"', "seeds = 3"),
                              r"^seeds: unknown key 'seeds' at the top level; allowed keys are "
                              r"name, description, system, graph, observer, trigger, initial, "
                              r"run, faults$"),
    "unknown section": (BASE + "[plot]\nx = 1\n",
                        r"^plot: unknown key 'plot' at the top level"),
    "misplaced key": (after("[run]", "mu = 1.5"),
                      r"^run\.mu: unknown key 'mu' in \[run\]; allowed keys are steps, seed$"),
}


@pytest.mark.parametrize(("text", "match"), list(INVALID.values()), ids=list(INVALID))
def test_invalid_scenario_raises_precise_spec_error(text, match):
    if match.startswith("^"):
        match = r"^ex\.toml: " + match[1:]
    with pytest.raises(SpecError, match=match) as info:
        parse_scenario(text, source="ex.toml")
    assert str(info.value).startswith("ex.toml: ")
    assert type(info.value).__module__ == "etswarm.protocol.errors"


def test_field_attribute_is_the_dotted_path():
    with pytest.raises(SpecError) as info:
        parse_scenario(INVALID["agent id out of range"][0], source="ex.toml")
    assert (info.value.source, info.value.field) == ("ex.toml", "trigger.agents[0].id")


@pytest.mark.parametrize(("text", "match"), [
    (variant("h = 0.001", "h = "), r"^ex\.toml: TOML syntax error at line 8, column 5: "),
    (variant("h = 0.001", "h = 0.001\nh = 0.002"), r"at line 9, column 10: .*fix the syntax"),
    ("name = [1,", r"^ex\.toml: TOML syntax error"),
])
def test_toml_syntax_error_names_the_line(text, match):
    with pytest.raises(SpecError, match=match):
        parse_scenario(text, source="ex.toml")


def test_empty_document_reports_the_first_missing_key():
    with pytest.raises(SpecError, match=r"required key 'name' is missing"):
        parse_scenario("")


def test_scenario_from_dict_raises_spec_error_not_pydantic():
    with pytest.raises(SpecError, match=r"^<dict>: expected a table of sections, got 3$"):
        scenario_from_dict(3)
    with pytest.raises(SpecError, match=r"^<dict>: run: required section \[run\] is missing"):
        scenario_from_dict({k: v for k, v in parse_scenario(BASE).model_dump().items()
                            if k != "run"})


def test_load_scenario_attaches_the_path(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(variant("[0,1],[0,2],[4,1],[1,2],", "[0,1],[4,1],"), encoding="utf-8")
    with pytest.raises(AssumptionError, match=re.escape(f"{path}: graph.edges: no spanning tree")
                       + r".*follower\(s\) 2, 3, 4"):
        load_scenario(path)
    good = tmp_path / "good.toml"
    good.write_text(BASE, encoding="utf-8")
    assert load_scenario(good).source == str(good)
    with pytest.raises(SpecError, match=re.escape(f"{tmp_path / 'nope.toml'}: cannot read")):
        load_scenario(tmp_path / "nope.toml")


@pytest.mark.parametrize(("old", "new", "message"), [
    # a typo of a required key: 'h' is missing and 'hh' unknown; the typo is what is said
    ("h = 0.001", "hh = 0.1", "observer.hh: unknown key 'hh' in [observer]; did you mean 'h'? "
                              "allowed keys are h, mu, D"),
    ("mu = 1.5", "mu_ = 1.5", "observer.mu_: unknown key 'mu_' in [observer]; did you mean "
                              "'mu'?"),
    # a typo of a section: [trigger] is missing and [triger] unknown
    ("[trigger]", "[triger]", "triger: unknown key 'triger' at the top level (the section "
                              "[triger]); did you mean [trigger]? sections are [system], "
                              "[graph], [observer], [trigger]"),
    ("[initial]", "[inital]", "inital: unknown key 'inital' at the top level (the section "
                              "[inital]); did you mean [initial]?"),
    # an optional section (nothing missing): the closest name still
    ("[run]\nsteps = 20000\nseed = 0\n", "[run]\nsteps = 20000\nseed = 0\n[fault]\n",
     "fault: unknown key 'fault' at the top level (the section [fault]); did you mean "
     "[faults]?"),
])
def test_a_typo_names_the_file_and_the_likely_name_in_one_line(tmp_path, old, new, message):
    """Issue 14: ``hh = 0.1`` said "required key 'h' is missing", ``[triger]`` "required
    section [trigger] is missing": true, but not what was typed, nor its fix."""
    path = tmp_path / "typo.toml"
    path.write_text(variant(old, new), encoding="utf-8")
    with pytest.raises(SpecError) as info:
        load_scenario(path)
    text = str(info.value)
    assert text.startswith(f"{path}: {message}"), text
    assert "\n" not in text and "missing" not in text


# -- the shipped library ---------------------------------------------------------------------

LIBRARY_FILES = sorted(LIBRARY.glob("*.toml"))


def test_library_names_the_paper_by_its_printed_numbers():
    """Issue 14: 'satisfies Theorem radio', 'Corollary corral': the paper's LaTeX labels
    (docs/paper-map.md's label column) leaked into the scenarios' comments for the printed
    'Theorem 1', 'Corollary 2'."""
    import re

    word = re.compile(r"\b(Theorems?|Lemmas?|Corollar(?:y|ies)|Propert(?:y|ies)|Remarks?|"
                      r"Assumptions?|Fig\.|Section)\s+([^\s,;:.)]+)")
    bad = [f"{path.name}: {m.group(0)}" for path in LIBRARY_FILES
           for m in word.finditer(path.read_text(encoding="utf-8"))
           if not re.match(r"(\d|[IVX]+\b)", m.group(2))]
    assert bad == []


def test_library_has_the_paper_examples():
    assert {p.stem for p in LIBRARY_FILES} >= {
        "paper-example-1", "paper-example-1-pathological", "paper-example-2",
        "paper-example-2-pathological", "paper-example-3", "paper-example-3-alpha2"}


@pytest.mark.parametrize("path", LIBRARY_FILES, ids=[p.stem for p in LIBRARY_FILES])
def test_library_file_loads_and_round_trips(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    head = "# Paper, Section V" if path.stem.startswith("paper-") else "# "
    assert path.read_text(encoding="utf-8").startswith(head)
    assert parse_scenario(sc.to_toml()) == sc


@pytest.mark.parametrize("name", [
    "paper-example-1", "paper-example-1-pathological", "paper-example-2",
    "paper-example-2-pathological", "paper-example-3", "paper-example-3-alpha2"])
def test_library_H_matches_the_paper(name):
    """H printed in the paper's Section V for Examples 1-3 (Example 2's H equals its S)."""
    sc = load_scenario(LIBRARY / f"{name}.toml")
    key = "-".join(name.split("-")[:3])
    np.testing.assert_array_equal(sc.topology().H, PAPER_H[key])


def test_library_parameters_match_the_paper():
    p = {path.stem: load_scenario(path) for path in LIBRARY_FILES}
    assert [(p[k].observer.h, p[k].observer.mu) for k in (
        "paper-example-1", "paper-example-1-pathological", "paper-example-2",
        "paper-example-2-pathological", "paper-example-3")] == [
        (0.2, 25.0), (0.0265, 25.0), (0.035, 17.0), (0.04, 17.0), (0.001, 1.5)]
    np.testing.assert_array_equal(p["paper-example-2"].S(), PAPER_H["paper-example-2"])
    assert {t.kind for k in p for t in p[k].triggers()
            if k.startswith("paper-") and "example-3" not in k} == {"periodic"}
    assert p["paper-example-3-alpha2"].triggers()[0] == Trigger("exponential", 1.0, 2.0)
    assert parse_scenario(BASE) == p["paper-example-3"].model_copy(update={"description": ""})


@pytest.mark.parametrize("weight", [1e20, 1e100, 1e150])
def test_weights_spanning_beyond_float64_name_the_span_not_assumption_1(weight):
    """A spanning tree is there (checked first), so an eigenvalue of H at 0 is rounding: the
    message says the weights span too much, not that Assumption 1 fails."""
    from etswarm.protocol.graph import topology_from_edges
    from etswarm.protocol.spectra import Spectra

    edges = [[0, 1, weight], [0, 2], [4, 1], [1, 2], [4, 3], [3, 4], [3, 2], [2, 3], [2, 4]]
    t = topology_from_edges(4, edges)
    with pytest.raises(SpecError, match=r"cannot be resolved in float64: its entries span 1 \.\. "
                                        r".*give weights within a smaller range") as exc:
        Spectra.of(np.array([[0.0, 1.0], [-1.0, 0.0]]), t.H)
    assert "Assumption 1" not in exc.value.message
