"""protocol.keys: one function names every key expression; parse_key is its inverse."""

import pytest

from etswarm.protocol.wire.keys import KINDS, RUNNER, key, parse_key, valid_run_id


@pytest.mark.parametrize(("kind", "who", "expected"), [
    ("eta", 3, "etswarm/r1/obs/3/eta"),
    ("v", None, "etswarm/r1/obs/0/v"),
    ("alive", 0, "etswarm/r1/alive/0"),
    ("alive", RUNNER, "etswarm/r1/alive/runner"),
    ("ready", 7, "etswarm/r1/ready/7"),
    ("ctl", None, "etswarm/r1/ctl"),
    ("telemetry", 2, "etswarm/r1/telemetry/2"),
    ("trace", 0, "etswarm/r1/trace/0"),
    ("status", 12, "etswarm/r1/status/12"),
    ("runner", None, "etswarm/r1/runner"),
    ("eta", "*", "etswarm/r1/obs/*/eta"),
])
def test_key_layout(kind, who, expected):
    assert key("r1", kind, who) == expected


@pytest.mark.parametrize("kind", [k for k in KINDS])
def test_parse_is_inverse_of_key(kind):
    who = None if kind in ("v", "ctl", "plan", "start", "runner") else 5
    k = key("run-A_1", kind, who)
    pk = parse_key(k)
    assert (pk.run_id, pk.kind, pk.who) == ("run-A_1", kind, who)


def test_runner_alive_parses():
    assert parse_key(key("x", "alive", RUNNER)).who == RUNNER


@pytest.mark.parametrize(("args", "match"), [
    (("bad/id", "eta", 1), "run id"),
    (("", "eta", 1), "run id"),
    (("r", "nope", 1), "unknown key kind"),
    (("r", "eta", None), "needs an agent id"),
    (("r", "v", 3), "takes no agent id"),
    (("r", "eta", 0), "leader"),
    (("r", "eta", -1), ">= 0"),
    (("r", "trace", RUNNER), "only has an 'alive'"),
    (("r", "eta", "x"), "must be an int"),
    (("r", "eta", True), "must be an int"),
])
def test_key_rejects(args, match):
    with pytest.raises(ValueError, match=match):
        key(*args)


@pytest.mark.parametrize("expr", ["etswarm/r/obs/0/eta", "etswarm/r/obs/x/eta", "other/r/ctl",
                                  "etswarm/r/obs/*/eta", "etswarm/r/unknown/1", "etswarm"])
def test_parse_rejects(expr):
    with pytest.raises(ValueError, match="not an etswarm key"):
        parse_key(expr)


def test_valid_run_id():
    assert valid_run_id("paper-example-3-1a2b")
    assert not valid_run_id("a*b") and not valid_run_id("x" * 65) and not valid_run_id(3)
