"""Test helper (not a test file): "machines" as network namespaces joined by veth pairs.

`network_hosts(count)` makes ``count`` namespaces and joins every two of them by their own veth
pair, each pair its own /30 of ``198.18.<octet>.0/24`` (198.18.0.0/15, the benchmarking range),
so that traffic between namespaces crosses a link and nothing else reaches them. It yields one
`Host` per namespace: its name (for ``ip netns exec NAME ...``), the addresses of the other
hosts as seen from it (for ``ROS_STATIC_PEERS``), and its own addresses.

Skips the test with the reason when not root, without the ``ip`` command, or where ``ip netns
add`` is refused (a container without the capability). At the end every namespace it made is
deleted (and with it the veth ends inside it), every veth end still outside one is deleted too,
also on failure; then it checks that none of its namespaces and links is left and fails the
test otherwise. Used by ``test_ros_fleet_hosts.py`` and ``test_ros_fleet_regions_hosts.py``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import random
import shutil
import subprocess
from dataclasses import dataclass, field

import pytest

#: Most hosts: every pair has its own /30 in one /24 (8 hosts: 28 links, 112 addresses).
MAX_HOSTS = 8
_made = itertools.count()


@dataclass
class Host:
    """One "machine": a network namespace and its links."""

    name: str
    peers: list = field(default_factory=list)       # the other hosts' addresses, one per link
    addresses: list = field(default_factory=list)   # its own addresses, one per link


def ip(*args, check=True):
    """Run ``ip ARGS`` (30 s at most); raises on failure when ``check``."""
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


def require():
    """Skip the calling test, with the reason, where network namespaces cannot be made."""
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("needs the ip command (iproute2) for network namespaces")


@contextlib.contextmanager
def network_hosts(count: int, *, multicast: bool = False):
    """``count`` namespaces, every two joined by a veth pair; yields ``[Host]`` (see the module).

    ``multicast``: route 224.0.0.0/4 over each host's first link, for DDS discovery by multicast
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``); without it, give the peers as ``ROS_STATIC_PEERS``.
    """
    if not 2 <= count <= MAX_HOSTS:
        raise ValueError(f"network_hosts: count {count}, expected 2 to {MAX_HOSTS}")
    require()
    tag = f"agv{os.getpid() % 100000}n{next(_made) % 10}"   # <= 10 characters: link names <= 15
    names = [f"{tag}{chr(ord('a') + k)}" for k in range(count)]
    octet = random.Random(f"{os.getpid()}{tag}").randrange(256)
    made, links = [], []
    try:
        for n in names:
            r = ip("netns", "add", n, check=False)
            if r.returncode != 0:
                pytest.skip(f"ip netns is unavailable here: {r.stderr.strip()}")
            made.append(n)
            ip("-n", n, "link", "set", "lo", "up")
        hosts = {n: Host(n) for n in names}
        for k, (i, j) in enumerate(itertools.combinations(range(count), 2)):
            a, b = names[i], names[j]
            la, lb = f"{tag}{i}{j}", f"{tag}{j}{i}"
            addr_a, addr_b = f"198.18.{octet}.{4 * k + 1}", f"198.18.{octet}.{4 * k + 2}"
            ip("link", "add", la, "type", "veth", "peer", "name", lb)
            links += [la, lb]
            for ns, link, addr in ((a, la, addr_a), (b, lb, addr_b)):
                ip("link", "set", link, "netns", ns)
                ip("-n", ns, "addr", "add", f"{addr}/30", "dev", link)
                ip("-n", ns, "link", "set", link, "up")
                hosts[ns].addresses.append(addr)
                if multicast and len(hosts[ns].addresses) == 1:
                    ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", link)  # DDS discovery multicast
            hosts[a].peers.append(addr_b)
            hosts[b].peers.append(addr_a)
        yield [hosts[n] for n in names]
    finally:
        for n in made:
            ip("netns", "del", n, check=False)      # deletes the veth ends inside it
        for link in links:
            ip("link", "del", link, check=False)    # an end never moved into a namespace
        left = [n for n in made if n in ip("netns", "list", check=False).stdout.split()]
        left += [link for link in links if ip("link", "show", link, check=False).returncode == 0]
        assert not left, f"network namespaces or links left after the test: {left}"
