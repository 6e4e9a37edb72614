"""Two hosts for the tests: two network namespaces joined by a veth pair (TEST-NET-1
addresses ``A_IP``, ``B_IP``), created by the fixture :func:`two_hosts` and removed in its
``finally``. Needs root and iproute2; the tests that use it are skipped with the reason
otherwise. The namespaces have no other interface than the veth and their own loopback."""

import os
import shutil
import subprocess

import pytest

A_IP, B_IP = "192.0.2.1", "192.0.2.2"


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def two_hosts():
    if shutil.which("ip") is None:
        pytest.skip("iproute2 ('ip') is not installed")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    tag = f"{os.getpid() % 100000}"
    ns_a, ns_b = f"etsw-a-{tag}", f"etsw-b-{tag}"
    va, vb = f"etsa{tag}", f"etsb{tag}"
    r = _ip("netns", "add", ns_a)
    if r.returncode != 0:
        pytest.skip(f"'ip netns add' is not permitted here: {r.stderr.strip()}")
    try:
        steps = [
            ("netns", "add", ns_b),
            ("link", "add", va, "type", "veth", "peer", "name", vb),
            ("link", "set", va, "netns", ns_a),
            ("link", "set", vb, "netns", ns_b),
            ("-n", ns_a, "addr", "add", f"{A_IP}/24", "dev", va),
            ("-n", ns_b, "addr", "add", f"{B_IP}/24", "dev", vb),
            ("-n", ns_a, "link", "set", va, "up"),
            ("-n", ns_b, "link", "set", vb, "up"),
            ("-n", ns_a, "link", "set", "lo", "up"),
            ("-n", ns_b, "link", "set", "lo", "up"),
        ]
        for s in steps:
            r = _ip(*s)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the namespaces ('ip {' '.join(s)}'): "
                            f"{r.stderr.strip()}")
        yield ns_a, ns_b
    finally:
        _ip("netns", "del", ns_b)  # deleting a namespace removes its end of the veth pair
        _ip("netns", "del", ns_a)
