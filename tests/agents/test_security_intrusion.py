"""An intruder on the swarm's network forges follower 2's estimates and a STOP (issue 8).

A real swarm of Example 3 runs (5 processes, Zenoh on loopback); while it runs, intruder
sessions join its network through the runner's rendezvous endpoint, each listening too (so
gossip links it to every agent, as a stranger on a LAN would be), and publish forged event
broadcasts of follower 2 — well-formed, sender 2 on ``obs/2/eta``, a plausible step, a marked
send time — then a STOP on ``ctl``. Followers 3 and 4 listen to follower 2 (edges 2->3, 2->4).

* security off: the forgeries land — the victims' traces record receiving them (or count them
  invalid), and the run is damaged (aborted, or different from the simulator): the check sees
  an intrusion when there is one;
* ``--secure mtls`` / ``--secure usrpwd``: a stranger (no credentials; a certificate of its own
  CA, or a guessed password, claiming to be the runner) fails at the handshake and is linked to
  nobody; an insider with valid credentials of agent 3 is linked, its publications on its own
  keys get through, but those on agent 2's key and on ``ctl`` are dropped by the access rules:
  a watcher-side witness (a node with the run's rules) never sees them, no agent received them
  (their traces hold exactly what the run's agents sent), and the run completes and matches
  the exact simulator.

Only Zenoh-level blocking is relied on — what the victims received at all — not any check of
the payloads by the agents. The credentials are generated for the test: by the run it starts,
and by the test itself for the rogue CA and the wrong password.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh
from securekit import CLI, finish, foreign, free_port, start_run, traces, wait_for
from swarmkit import ROOT, assert_exact_or_explained, example3_problem

from etswarm.agents.transport import credentials as creds
from etswarm.agents.transport.zenoh_config import make_config, secure_endpoint
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import (
    Kind,
    MessageError,
    StopMessage,
    TelemetryMessage,
    VectorMessage,
    decode,
    encode_send_time,
)

#: every test here starts processes or real Zenoh sessions
pytestmark = [pytest.mark.swarm, pytest.mark.slow]

STEPS = 800           # events: followers 1, 2 at t0 and step 578; 3, 4 at t0
TIME_SCALE = 8        # 8 ms per step
VICTIMS = (3, 4)      # they listen to follower 2
FORGE_AT, STOP_AT = 120, 420        # steps (as the witness hears the telemetry)
#: the send time each intruder writes in its forgeries' attachment: how a trace shows them
MARK = {"stranger": 111, "rogue": 222, "insider": 333}
STOP_TAG = b"intruder"


@dataclass
class Outcome:
    rc: int
    report: dict | None
    err: str
    run_dir: Path
    linked: dict[str, bool]                       # intruder -> had a Zenoh link at all
    refused: dict[str, str] = field(default_factory=dict)   # intruder -> open() error
    witness: list[tuple[str, bytes, bytes | None]] = field(default_factory=list)

    def landed_at_victims(self) -> dict[str, int]:
        """Forged broadcasts the victims' traces record, by intruder, plus their invalid
        counts (a forgery an agent refused still reached it)."""
        tr = traces(self.run_dir)
        out = {name: 0 for name in MARK}
        for v in VICTIMS:
            for s, t in zip(tr[v]["rx_sender"], tr[v]["rx_send_ns"], strict=True):
                for name, mark in MARK.items():
                    if int(s) == 2 and int(t) == mark:
                        out[name] += 1
        out["invalid"] = sum(int(tr[v]["meta"].get("invalid", 0)) for v in VICTIMS)
        return out

    def witnessed(self, run_id: str) -> dict[str, int]:
        eta, ctl = key(run_id, "eta", 2), key(run_id, "ctl")
        marks = {encode_send_time(m): name for name, m in MARK.items()}
        out = {"forged_eta": 0, "forged_stop": 0, "ctl": 0, "insider_own_key": 0}
        for k, _payload, att in self.witness:
            if k == eta and att in marks:
                out["forged_eta"] += 1
            if k == ctl:
                out["ctl"] += 1
                out["forged_stop"] += att == STOP_TAG
            if k == key(run_id, "telemetry", 3) and att == encode_send_time(MARK["insider"]):
                out["insider_own_key"] += 1
        return out


def _session(name: str, *, connect: str, cred: creds.Credentials | None, mode: str,
             listen: bool = True) -> tuple[Any, str | None]:
    """Open an intruder's (or the witness's) session; (session or None, the error if refused)."""
    kind = cred.kind if cred is not None else None
    conf = make_config(listen=[secure_endpoint("tcp/127.0.0.1:0", kind)] if listen else [],
                       connect=[connect], mode=mode, credentials=cred)
    try:
        return zenoh.open(conf), None
    except zenoh.ZError as exc:
        return None, f"{name}: {exc}"


def _strangers(secure: str | None, tmp: Path, run_id: str) -> dict[str, creds.Credentials | None]:
    """Intruders without valid credentials: none at all; and, in a secured run, credentials of
    the run's identities made by the test (another CA; a guessed password) claiming 'runner'."""
    if secure is None:
        return {"stranger": None}
    files = creds.generate(tmp / "rogue", run_id, 4, secure)
    return {"stranger": None, "rogue": creds.load(files["runner"])}


def intrude(tmp_path: Path, secure: str | None) -> tuple[Outcome, str]:
    run_id = f"intrude-{secure or 'off'}"
    port = free_port()
    out = tmp_path / "run"
    args = ["--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}"]
    if secure:
        args += ["--secure", secure]
    proc = start_run(out, *args, steps=STEPS, time_scale=TIME_SCALE)
    endpoint = secure_endpoint(f"tcp/127.0.0.1:{port}", secure)
    star = secure == "usrpwd"
    outcome = Outcome(-1, None, "", out, {})
    sessions: dict[str, Any] = {}
    try:
        witness_cred = insider_cred = None
        if secure:
            wait_for(lambda: (out / "secure" / "watcher.json").is_file()
                     and (out / "secure" / "agent-3.json").is_file(), 60, "the credentials")
            witness_cred = creds.load(out / "secure", "watcher")
            insider_cred = creds.load(out / "secure", "agent-3")
        mode = "client" if star else "peer"
        intruders = _strangers(secure, tmp_path, run_id)
        if secure:
            intruders["insider"] = insider_cred
        tele: dict[int, int] = {}

        def on_sample(s: zenoh.Sample) -> None:
            k, p = str(s.key_expr), s.payload.to_bytes()
            att = s.attachment.to_bytes() if s.attachment is not None else None
            outcome.witness.append((k, p, att))
            if "/telemetry/" in k:
                with contextlib.suppress(MessageError):
                    m = decode(p, kinds=(Kind.TELEMETRY,))
                    assert isinstance(m, TelemetryMessage)
                    tele[m.sender] = m.step

        witness, err = None, None
        for _ in range(20):     # the runner may not listen yet when the credentials are there
            witness, err = _session("witness", connect=endpoint, cred=witness_cred, mode=mode,
                                    listen=not star)
            if witness is not None:
                break
            time.sleep(0.5)
        assert witness is not None, err
        sessions["witness"] = witness
        witness.declare_subscriber(f"etswarm/{run_id}/**", on_sample)
        for name, cred in intruders.items():
            s, err = _session(name, connect=endpoint, cred=cred, mode=mode, listen=not star)
            if s is None:
                outcome.refused[name] = str(err)
            else:
                sessions[name] = s
        wait_for(lambda: tele.get(4, 0) >= FORGE_AT, 60, f"step {FORGE_AT} of the run")

        def linked(s: zenoh.Session) -> bool:
            return bool(list(s.info.peers_zid()) + list(s.info.routers_zid()))

        # the one who may link (a stranger on an open run, the insider on a secured one) gets
        # up to 20 s: on a loaded machine its link was not up yet at this step (bounded wait;
        # the assertions below say whether it linked)
        may_link = "insider" if secure else "stranger"
        if may_link in sessions:
            deadline = time.monotonic() + 20
            while not linked(sessions[may_link]) and time.monotonic() < deadline:
                time.sleep(0.05)
        outcome.linked = {n: linked(s) for n, s in sessions.items() if n != "witness"}
        outcome.linked.update({n: False for n in outcome.refused})
        forged_key = key(run_id, "eta", 2)
        for j in range(10):
            for name in intruders:
                if name in sessions:
                    msg = VectorMessage(Kind.ETA, 2, tele[4], 100 + j, (50.0, -50.0))
                    sessions[name].put(forged_key, msg.encode(),
                                       attachment=encode_send_time(MARK[name]))
            if "insider" in sessions:   # its own key: allowed (the positive control)
                sessions["insider"].put(key(run_id, "telemetry", 3), b"probe",
                                        attachment=encode_send_time(MARK["insider"]))
            wait_for(lambda j=j: tele.get(4, 0) >= FORGE_AT + 4 * (j + 1), 30, "a few steps")
        wait_for(lambda: tele.get(4, 0) >= STOP_AT or proc.poll() is not None, 60,
                 f"step {STOP_AT}")
        for name in intruders:
            if name in sessions:
                sessions[name].put(key(run_id, "ctl"), StopMessage(0).encode(),
                                   attachment=STOP_TAG)
        outcome.rc, outcome.report, outcome.err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for s in sessions.values():
            s.close()
    return outcome, run_id


def test_off_the_forgeries_land(tmp_path):
    o, run_id = intrude(tmp_path, None)
    assert o.linked == {"stranger": True}
    w = o.witnessed(run_id)
    # anyone who reaches the network reaches every subscriber of the run
    assert w["forged_eta"] == 10 and w["forged_stop"] == 1, w
    landed = o.landed_at_victims()
    assert landed["stranger"] + landed["invalid"] > 0, landed
    damaged = o.rc != 0 or not o.report["matches_reference"]
    assert damaged, "the forgeries changed nothing: the intrusion check would be blind"
    problems = foreign(o.run_dir, _in_neighbours())
    assert any(f"follower {v} received" in p and "never sent" in p
               for v in VICTIMS for p in problems) or landed["invalid"], problems


@pytest.mark.parametrize("secure", ["mtls", "usrpwd"])
def test_secure_the_forgeries_are_dropped(tmp_path, secure):
    o, run_id = intrude(tmp_path, secure)
    # strangers fail at the handshake: no link, so nothing of theirs goes anywhere
    assert not o.linked["stranger"] and not o.linked["rogue"], (o.linked, o.refused)
    # the insider (agent 3's credentials) is in, and may use its own keys ...
    assert o.linked["insider"], o.linked
    w = o.witnessed(run_id)
    assert w["insider_own_key"] == 10, w
    # ... but not agent 2's key nor ctl: nobody received those
    assert w["forged_eta"] == 0 and w["forged_stop"] == 0, w
    # the runner's final stop, and its start if the witness was in by then (it may have had to
    # retry while the runner came up); no other control message
    assert 1 <= w["ctl"] <= 2, w
    landed = o.landed_at_victims()
    assert landed == {"stranger": 0, "rogue": 0, "insider": 0, "invalid": 0}, landed
    assert foreign(o.run_dir, _in_neighbours()) == []
    # the run completes and is the reference's
    assert o.rc == 0, o.err[-3000:]
    assert_exact_or_explained(o.report)     # late deliveries on a loaded machine, replayed
    assert o.report["run"]["secure"] == secure


def _in_neighbours() -> dict[int, list[int]]:
    plan = example3_problem(STEPS)
    return {i: list(plan.in_neighbours(i)) for i in range(1, plan.N + 1)}


def test_watch_needs_the_watcher_credentials(tmp_path):
    """``etswarm watch`` of a secured run: with RUN/secure/watcher.json it sees every event;
    without, it hears no runner (its handshake fails) and says so."""
    port = free_port()
    out = tmp_path / "run"
    run_id = "watched-secure"
    proc = start_run(out, "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}", "--secure",
                     steps=600, time_scale=TIME_SCALE)
    endpoint = f"tls/127.0.0.1:{port}"
    watchers: list[subprocess.Popen[str]] = []
    try:
        wait_for(lambda: (out / "secure" / "watcher.json").is_file(), 60, "the credentials")
        base = [sys.executable, "-c", CLI, "watch", "--run-id", run_id, "--connect", endpoint,
                "--no-dashboard", "--json"]
        for extra in (["--credentials", str(out / "secure")], ["--timeout", "3"]):
            watchers.append(subprocess.Popen(base + extra, stdout=subprocess.PIPE,
                                             stderr=subprocess.PIPE, text=True, cwd=ROOT))
        rc, report, err = finish(proc)
        assert rc == 0, err[-3000:]
        assert_exact_or_explained(report)
        (w_rc, w_out, _), (x_rc, _, x_err) = (
            (p.wait(timeout=30), *p.communicate()) for p in watchers)
    finally:
        for p in [proc, *watchers]:
            if p.poll() is None:
                p.kill()
                p.communicate()
    seen = json.loads(w_out)
    assert w_rc == 0
    tr = traces(out)
    # it joined while the run started (it may miss t0): what it heard is what was sent, and
    # the mid-run events of followers 1 and 2 (step 578) it heard for sure
    for i in range(1, 5):
        sent_steps = [int(s) for s in tr[i]["tx_step"]]
        assert set(seen["events_heard"][str(i)]) <= set(sent_steps)
    assert seen["events_heard"]["1"][-1] == seen["events_heard"]["2"][-1] == 578, seen
    assert x_rc == 1 and f"no runner of run '{run_id}' answered" in x_err, x_err
