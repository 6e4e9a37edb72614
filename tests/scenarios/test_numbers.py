"""Numbers as the commands print them (issue 14): small ones readable (never ``0.000`` for
5.49e-08), a vacuous bound said plainly, ``s*(h)`` in words where it is no number, one precision
per line, intervals alike; and an ``h`` too small to compute with refused as ``--h 1e6`` is."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from report_golden import GOLDEN
from rich.console import Console

import etswarm
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import SQRT_TINY, smallest_h
from etswarm.scenarios.commands.cli import main
from etswarm.scenarios.report.model import SwarmReport
from etswarm.scenarios.report.render import render_report
from etswarm.scenarios.results.numbers import VACUOUS, fmt_interval, fmt_number


def _out(capsys, argv: list[str], code: int = 0) -> str:
    assert main(argv) == code
    return " ".join(capsys.readouterr().out.split())


def test_the_one_formatter():
    assert fmt_number(5.492048271e-08) == "5.492e-08"          # never 0.000
    assert fmt_number(4.597225289327494) == "4.597"
    assert fmt_number(1400.0) == "1400" and fmt_number(123456.7) == "123457"
    assert fmt_number(1.5e7) == "1.5e+07" and fmt_number(27) == "27"
    assert fmt_number(None) == fmt_number(math.inf) == fmt_number(math.nan) == "—"
    assert fmt_interval((0.0, 110.16806253590586)) == "(0, 110.1680625)"
    assert fmt_interval([0.0, 50.23331549]) == "(0, 50.23331549)"


def test_a_vacuous_bound_in_the_report_is_a_readable_number_and_said_plainly():
    """random-200's report: s*(h) = s(k,h) = 5.49e-08 (issue 14), margins 1 - 5.49e-08."""
    js = json.loads((GOLDEN / "report-inprocess-example3.json").read_text())
    s = 5.492048271e-08
    js["s_star"] = s
    js["bound_vacuous"] = True
    for row in js["per_follower"]:
        row["bound_at_events"] = {"first": s, "last": s, "max": s}
        row["min_margin"] = 1 - s
        row["s_star"] = s
    console = Console(width=200, record=True, color_system=None)
    console.print(render_report(SwarmReport.from_json(js)))
    text = console.export_text()
    assert "0.000" not in text and "5.492e-08" in text
    assert f"5.49205e-08 ({VACUOUS})" in text                   # s*(h), 6 digits in the head
    assert VACUOUS in " ".join(text.split("\n")[0:40])


def test_simulate_says_when_the_bound_is_vacuous(capsys):
    # mu = 100: s(k,h) falls from 0.64 to s* = 0.117, below one step all along
    text = _out(capsys, ["simulate", "paper-example-3", "--mu", "100", "--steps", "300"])
    assert "s*(h) = 0.1166346613" in text and VACUOUS in text
    js = json.loads(_out(capsys, ["simulate", "paper-example-3", "--mu", "100", "--steps",
                                  "300", "--json"]))
    assert js["bound_vacuous"] is True and js["s_star"] == pytest.approx(0.11663466128902816)
    js = json.loads(_out(capsys, ["simulate", "paper-example-3", "--steps", "300", "--json"]))
    assert js["bound_vacuous"] is False                          # s* = 4.597 steps


def test_simulate_prints_one_precision_and_s_star_in_words(capsys):
    text = _out(capsys, ["simulate", "paper-example-3", "--steps", "2000"])
    assert "gamma = 0.9994270511, beta = 1.008786456, s*(h) = 4.597225289;" in text
    text = _out(capsys, ["simulate", "paper-example-3-alpha2", "--steps", "2000"])
    assert "s*(h) = none: gamma e^{alpha h} >= 1;" in text and "None" not in text


def test_analyze_prints_the_mu_intervals_alike(capsys):
    text = _out(capsys, ["analyze", "paper-example-1"])
    assert "feasible mu interval │ (0, 50.23331549)" in text
    assert "mu interval (0, 110.1680625), rho* = 0.9092344642" in text
    assert "[0.0," not in text


def test_analyze_on_a_pipe_cuts_no_eigenvalue(capsys, monkeypatch):
    """Issue 14: on a pipe rich printed 80 columns and cut '2.41964-0.606291j' to
    '2.41964-0.60…'; the commands print 110 columns there, and an eigenvalue column is as wide
    as its widest value."""
    monkeypatch.delenv("COLUMNS", raising=False)
    assert main(["analyze", "paper-example-1"]) == 0
    out = capsys.readouterr().out
    assert "…" not in out
    assert out.count("2.41964-0.606291j") == 2 and out.count("2.41964+0.606291j") == 2
    assert "mu interval (0, 110.1680625), rho* = 0.9092344642" in out     # on one line


def test_analyze_prints_theorem3_at_one_precision(capsys):
    text = _out(capsys, ["analyze", "paper-example-3"])
    assert ("Theorem 3: gamma = 0.9994270511, beta = 1.008786456, s*(h) = 4.597225289, "
            "tau_d* = 0.004597225289") in text
    assert "optimal mu* (exact minimax) │ 591.3719" in text     # fmt_number, 10 digits


def test_a_sweep_prints_every_sampling_period_alike(capsys):
    """The feasible intervals at 12 digits and those with D at 6 ('(0.0628319, ...)' beside
    '0.0628318530718'): one precision for every h of a sweep."""
    text = _out(capsys, ["analyze", "paper-example-1", "--sweep", "0.01:0.1:200"])
    assert "│ 0.0628318530718 │ 0.0893374730218 │" in text
    assert "with D: (0.01, 0.0314159265359), (0.0628318530718, 0.0942477796077)" in text
    assert "h = 0.0893374730218 leaves the feasible set" in text


# --------------------------------------------------------------------------- h too small
def test_the_smallest_h_is_where_alpha_underflows():
    """alpha_(i,q) ~ (|lambda_i(H)| h)^2 (eq. (15)) underflows below |lambda_i(H)| h =
    sqrt(tiny); the floor of |lambda_i| (an M-matrix bound) is within 16 % of the exact one."""
    p = etswarm.load("paper-example-1")
    exact = SQRT_TINY / float(np.abs(p.spectra.lam_H).min())       # 9.28e-154
    h_min = smallest_h(p.topology, p.d)
    assert p.smallest_h == h_min and exact <= h_min <= 1.16 * exact
    a = etswarm.analyze(etswarm.load("paper-example-1", h=h_min))
    assert a.feasible and a.reasons == [] and a.mu_interval[1] > 1e150   # the h -> 0 limit


@pytest.mark.parametrize("argv", [
    ["analyze", "paper-example-1", "--h", "1e-300"],
    ["simulate", "paper-example-1", "--h", "1e-200"],
    ["analyze", "paper-example-1", "--sweep", "1e-300:0.1:100"],
])
def test_an_h_too_small_is_refused_in_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "aliasing" not in err
    assert ("--h: h = 1e-" in err or "--sweep: H0 = 1e-300" in err) and "too small" in err
    assert "h >= 1.05e-153" in err or "H0 >= 1.05e-153" in err


def test_the_python_api_refuses_it_too():
    with pytest.raises(SpecError, match=r"h: h = 1e-200 is too small .* choose h >= 1.05e-153"):
        etswarm.load("paper-example-1", h=1e-200)
