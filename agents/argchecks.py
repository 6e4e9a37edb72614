"""Checks of the values given on a command line: numbers in a range, run ids, Zenoh endpoints.

One copy for the ``etswarm`` command (:mod:`etswarm.scenarios.commands.argtypes`) and the agent
entry point (:mod:`etswarm.agents.cli`). Each ``check_*`` takes the text as typed and returns the
value, or raises :class:`ValueError` whose message says what is wrong and what to give instead;
:func:`argtype` turns a check into an ``argparse`` type (argparse then names the option).
Pure: strings in, values out.

Endpoints are Zenoh's ``<protocol>/<address>[?<metadata>][#<config>]``; for the IP protocols
(``tcp``, ``udp``, ``tls``, ``quic``, ``ws``) the address is ``HOST:PORT`` with ``HOST`` an IPv4
address, a bracketed IPv6 address or a host name and ``PORT`` in 0..65535 (0: any free port, only
where one listens); ``unixsock-stream/PATH`` takes a socket path.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import re
from collections.abc import Callable
from typing import TypeVar

from etswarm.protocol.wire.keys import valid_run_id

__all__ = ["check_number", "check_int", "positive_float", "positive_int", "check_run_id",
           "check_endpoint", "check_listen_endpoint", "check_connect_endpoint", "argtype",
           "IP_PROTOCOLS", "ENDPOINT_EXAMPLE"]

T = TypeVar("T")

#: Zenoh link protocols whose address is HOST:PORT
IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
#: protocols whose address is a path
PATH_PROTOCOLS = ("unixsock-stream",)
ENDPOINT_EXAMPLE = "tcp/127.0.0.1:7447"
_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")


def _bounds(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return (f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}")
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return "finite"


def check_number(text: str, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False) -> float:
    """A finite number in the given range (``lo_open``: ``lo`` itself excluded)."""
    want = f"a finite number {_bounds(lo, hi, lo_open, hi_open)}"
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"expected {want}, got {text!r}") from None
    bad = (not math.isfinite(x) or (lo is not None and (x < lo or (lo_open and x == lo)))
           or (hi is not None and (x > hi or (hi_open and x == hi))))
    if bad:
        raise ValueError(f"must be {want}, got {text!r}")
    return x


def check_int(text: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """A whole number in ``[lo, hi]``; ``1e4`` is accepted when it is whole."""
    want = f"an integer {_bounds(lo, hi, False, False)}"
    try:
        if any(c in text for c in ".eE"):
            f = float(text)
            if not (math.isfinite(f) and f == int(f)):
                raise ValueError
            x = int(f)
        else:
            x = int(text)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"expected {want}, got {text!r}") from None
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise ValueError(f"must be {want}, got {text!r}")
    return x


def positive_float(text: str) -> float:
    """A finite number > 0 (``--h``, ``--mu``, ``--time-scale`` ...)."""
    return check_number(text, lo=0.0, lo_open=True)


def positive_int(text: str) -> int:
    """An integer >= 1 (``--steps``, ``--beta-steps`` ...)."""
    return check_int(text, lo=1)


def check_run_id(text: str) -> str:
    """A run id: one chunk of a Zenoh key (:func:`etswarm.protocol.wire.keys.valid_run_id`)."""
    if not valid_run_id(text):
        raise ValueError(f"must be 1-64 characters of A-Z a-z 0-9 _ - (one chunk of a Zenoh key: "
                         f"no '/', '*', '$', '#', '?', spaces), got {text!r}; e.g. lab1")
    return text


def _host_ok(host: str) -> bool:
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1].split("%")[0])
        except ValueError:
            return False
        return True
    if re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return False
        return True
    labels = host.rstrip(".").split(".")
    return len(host) <= 253 and all(_HOST_LABEL.match(lb) for lb in labels)


def check_endpoint(text: str, *, any_port: bool = True) -> str:
    """A Zenoh endpoint (module docstring); ``any_port=False``: port 0 is refused (one cannot
    connect to "any port")."""
    fix = f"write PROTOCOL/HOST:PORT, e.g. {ENDPOINT_EXAMPLE}"
    if not isinstance(text, str) or not text or any(c.isspace() for c in text):
        raise ValueError(f"expected a Zenoh endpoint, got {text!r}; {fix}")
    proto, sep, rest = text.partition("/")
    if not sep:
        raise ValueError(f"{text!r} has no protocol; {fix}")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if proto in PATH_PROTOCOLS:
        if not address:
            raise ValueError(f"{text!r} has no socket path; e.g. unixsock-stream//tmp/etswarm.sock")
        return text
    if proto not in IP_PROTOCOLS:
        raise ValueError(f"unknown protocol {proto!r} in {text!r}; use one of "
                         f"{', '.join(IP_PROTOCOLS + PATH_PROTOCOLS)}, e.g. {ENDPOINT_EXAMPLE}")
    host, colon, port = address.rpartition(":")
    if not colon or not host:
        raise ValueError(f"{text!r} has no HOST:PORT; {fix}")
    if not _host_ok(host):
        raise ValueError(f"{host!r} in {text!r} is not an IPv4 address, a [bracketed] IPv6 "
                         f"address or a host name; {fix}")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"port {port!r} in {text!r} must be an integer in 0..65535; {fix}")
    if not any_port and int(port) == 0:
        raise ValueError(f"port 0 in {text!r} means 'any free port', which one can listen on "
                         "but not connect to; give the port the other side listens on")
    return text


def check_listen_endpoint(text: str) -> str:
    """An endpoint to listen on (port 0: any free port)."""
    return check_endpoint(text, any_port=True)


def check_connect_endpoint(text: str) -> str:
    """An endpoint to connect to (a real port)."""
    return check_endpoint(text, any_port=False)


def argtype(check: Callable[[str], T], name: str | None = None) -> Callable[[str], T]:
    """``check`` as an ``argparse`` type: its :class:`ValueError` becomes the option's error."""

    def convert(text: str) -> T:
        try:
            return check(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name or check.__name__
    convert.__doc__ = check.__doc__
    return convert
