"""The network-namespace helper of the across-hosts tests (`netns.network_hosts`).

Three hosts: each reaches the two others over its links and nothing else; after the block no
namespace and no veth end of it is left, also when the block raised. Needs root and ``ip``;
skipped with the reason otherwise (as the tests that use it).
"""

from __future__ import annotations

import sys

import pytest
from netns import ip, network_hosts


#: Reachable: a TCP connection to a closed port is refused by the other end (no ping needed).
_REACH = """
import socket, sys
try:
    socket.create_connection((sys.argv[1], 9), timeout=5).close()
except ConnectionRefusedError:
    pass
"""


def _reaches(host, addr) -> bool:
    return ip("netns", "exec", host, sys.executable, "-c", _REACH, addr, check=False).returncode == 0


def _left(names) -> list:
    listed = ip("netns", "list", check=False).stdout.split()
    return [n for n in names if n in listed]


def test_hosts_reach_each_other_over_their_links_and_are_removed_after():
    with network_hosts(3, multicast=True) as hosts:
        names = [h.name for h in hosts]
        assert len(set(names)) == 3 and all(len(h.peers) == 2 == len(h.addresses) for h in hosts)
        for h in hosts:
            for addr in h.peers:
                assert _reaches(h.name, addr), f"{h.name} cannot reach {addr}"
            assert not _reaches(h.name, "198.19.255.1")   # nothing else
            # Only its own links and loopback: no route out of the namespace.
            routes = ip("-n", h.name, "route", "show", check=False).stdout
            assert "default" not in routes, routes
            assert "224.0.0.0/4" in routes, routes
    assert _left(names) == []
    tag = names[0][:-1]   # the links are named after it
    assert tag not in ip("-o", "link", "show", check=False).stdout


def test_hosts_are_removed_when_the_block_fails():
    with pytest.raises(RuntimeError):
        with network_hosts(2) as hosts:
            names = [h.name for h in hosts]
            assert _left(names) == names
            raise RuntimeError("the test failed")
    assert _left(names) == []
