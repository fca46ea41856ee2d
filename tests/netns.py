"""Two hosts on one machine for the tests: two network namespaces joined by a veth pair
(`two_hosts`: root only, else the test is skipped, saying why)."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


def _netns_available() -> str | None:
    """Why network namespaces cannot be used here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (CAP_SYS_ADMIN)"
    probe = f"ffprobe{os.getpid()}"
    r = _ip("netns", "add", probe)
    if r.returncode != 0:
        return f"`ip netns add` fails here: {r.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


@pytest.fixture
def two_hosts():
    why = _netns_available()
    if why:
        pytest.skip(f"{why}; the cross-process path is tested in test_workers.py")
    a, b = f"ffa{os.getpid()}", f"ffb{os.getpid()}"
    va, vb = f"va{os.getpid()}"[:15], f"vb{os.getpid()}"[:15]
    steps = [
        ("netns", "add", a),
        ("netns", "add", b),
        ("link", "add", va, "type", "veth", "peer", "name", vb),
        ("link", "set", va, "netns", a),
        ("link", "set", vb, "netns", b),
        ("-n", a, "addr", "add", "10.77.0.1/24", "dev", va),
        ("-n", b, "addr", "add", "10.77.0.2/24", "dev", vb),
    ]
    for ns, dev in ((a, va), (b, vb)):
        steps += [
            ("-n", ns, "link", "set", "lo", "up"),
            ("-n", ns, "link", "set", dev, "up"),
            ("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev),
        ]  # DDS discovery multicast
    try:
        for s in steps:
            r = _ip(*s)
            assert r.returncode == 0, f"ip {' '.join(s)}: {r.stderr}"
        yield a, b, vb
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


def rx_bytes(ns: str, dev: str) -> int:
    return int(
        _ip("-n", ns, "-j", "-s", "link", "show", dev)
        .stdout.split('"rx":{"bytes":')[1]
        .split(",")[0]
    )
