"""A swarm plan: everything an agent needs, in numbers, with a digest that names the scenario.

The runner turns a :class:`protocol.spec.Scenario` into a :class:`SwarmPlan` once (the ZOH
discretisation :math:`E = e^{Sh}`, :math:`\\Phi = \\int_0^h e^{S\\tau}d\\tau`, the topology, the
gains :math:`\\mu d_i`, the triggers, :math:`v(0)`, :math:`\\eta(0)`) and writes it as
``plan.npz`` in the run directory; agents it spawns load that file, which needs only numpy (no
scipy, no TOML/pydantic parsing: 50 agents start in a few seconds on 2 cores). An agent started
by hand on another host may load the scenario TOML instead; both give the same :attr:`digest`,
which the runner's start message carries and every agent checks.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.protocol.graph import Topology
from etswarm.protocol.observer import FollowerObserver, LeaderGenerator
from etswarm.protocol.triggers import Trigger

__all__ = ["SwarmPlan", "plan_from_scenario", "load_plan"]

_KIND_CODES = {"exponential": 0, "reciprocal": 1, "log": 2, "periodic": 3}
_KIND_NAMES = {v: k for k, v in _KIND_CODES.items()}


@dataclass(frozen=True)
class SwarmPlan:
    """The numbers of one swarm run (steps and pacing come with the start message)."""

    name: str
    S: np.ndarray
    E: np.ndarray
    Phi: np.ndarray
    h: float
    mu: float
    A: np.ndarray
    a0: np.ndarray
    d: np.ndarray
    triggers: tuple[Trigger, ...]
    v0: np.ndarray
    eta0: np.ndarray
    steps: int

    @property
    def n(self) -> int:
        return int(self.S.shape[0])

    @property
    def followers(self) -> int:
        return int(self.a0.shape[0])

    @property
    def topology(self) -> Topology:
        return Topology(self.A, self.a0)

    @property
    def digest(self) -> int:
        """64-bit digest of the model (S, h, mu, graph, gains, triggers, v0, eta0); not steps."""
        hsh = hashlib.sha256()
        for arr in (self.S, np.array([self.h, self.mu]), self.A, self.a0, self.d, self.v0,
                    self.eta0):
            a = np.ascontiguousarray(arr, dtype="<f8")
            hsh.update(str(a.shape).encode())
            hsh.update(a.tobytes())
        for tr in self.triggers:
            hsh.update(f"{tr.kind}:{float(tr.sigma)!r}:{float(tr.alpha)!r};".encode())
        return int.from_bytes(hsh.digest()[:8], "little")

    def out_neighbours(self, j: int) -> list[int]:
        """Followers that listen to agent ``j`` (``0`` is the leader)."""
        return self.topology.out_neighbours(j)

    def in_neighbours(self, i: int) -> dict[int, float]:
        return self.topology.in_neighbours(i)

    def follower(self, i: int) -> FollowerObserver:
        """Follower ``i``'s observer state machine (:class:`protocol.observer.FollowerObserver`)."""
        if not 1 <= i <= self.followers:
            raise ValueError(f"follower ids are 1..{self.followers}, got {i}")
        return FollowerObserver(i, self.in_neighbours(i), E=self.E, Phi=self.Phi,
                                gain=self.mu * float(self.d[i - 1]), trigger=self.triggers[i - 1],
                                h=self.h, eta0=self.eta0[i - 1])

    def leader(self) -> LeaderGenerator:
        return LeaderGenerator(self.E, self.v0)

    # -- npz ------------------------------------------------------------------------------------
    def to_npz_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, **self._arrays())
        return buf.getvalue()

    def save(self, path: str | Path) -> None:
        Path(path).write_bytes(self.to_npz_bytes())

    def _arrays(self) -> dict[str, Any]:
        return {
            "format": np.array("etswarm-plan-1"), "name": np.array(self.name),
            "S": self.S, "E": self.E, "Phi": self.Phi, "h": np.array(self.h),
            "mu": np.array(self.mu), "A": self.A, "a0": self.a0, "d": self.d,
            "trigger_kind": np.array([_KIND_CODES[t.kind] for t in self.triggers]),
            "trigger_sigma": np.array([t.sigma for t in self.triggers], dtype=float),
            "trigger_alpha": np.array([t.alpha for t in self.triggers], dtype=float),
            "v0": self.v0, "eta0": self.eta0, "steps": np.array(self.steps),
        }


def load_plan(path: str | Path) -> SwarmPlan:
    """Load a ``plan.npz`` written by :meth:`SwarmPlan.save`."""
    with np.load(path, allow_pickle=False) as z:
        if str(z["format"]) != "etswarm-plan-1":
            raise ValueError(f"{path}: not an etswarm plan (format {z['format']!s})")
        trig = tuple(Trigger(_KIND_NAMES[int(k)], float(s), float(a)) for k, s, a in
                     zip(z["trigger_kind"], z["trigger_sigma"], z["trigger_alpha"], strict=True))
        return SwarmPlan(name=str(z["name"]), S=z["S"], E=z["E"], Phi=z["Phi"], h=float(z["h"]),
                         mu=float(z["mu"]), A=z["A"], a0=z["a0"], d=z["d"], triggers=trig,
                         v0=z["v0"], eta0=z["eta0"], steps=int(z["steps"]))


def plan_from_scenario(scenario: Any) -> SwarmPlan:
    """Build the plan of a :class:`protocol.spec.Scenario` (overrides already applied)."""
    from etswarm.protocol.discretize import (
        zoh,  # scipy: only where a scenario is turned into a plan
    )

    S = np.asarray(scenario.S(), dtype=float)
    h = float(scenario.observer.h)
    E, Phi = zoh(S, h)
    topo = scenario.topology()
    trig = tuple(scenario.triggers())
    N = topo.followers
    eta0 = np.asarray(scenario.eta0(), dtype=float).reshape(N, S.shape[0])
    return SwarmPlan(name=str(scenario.name), S=S, E=E, Phi=Phi, h=h,
                     mu=float(scenario.observer.mu), A=np.asarray(topo.A, dtype=float),
                     a0=np.asarray(topo.a0, dtype=float),
                     d=np.asarray(scenario.gains(), dtype=float).reshape(N), triggers=trig,
                     v0=np.asarray(scenario.v0(), dtype=float).reshape(S.shape[0]), eta0=eta0,
                     steps=int(scenario.run.steps))
