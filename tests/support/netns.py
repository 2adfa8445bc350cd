"""Hosts on one machine: Linux network namespaces on a private bridge (tests run as root).

`Lan(roles)` makes one namespace per role (`qsnet-<pid>-<role>`), each with `lo` up and one
veth `eth0` at 10.77.0.<k>/24, plugged into a bridge that lives in a namespace of its own
(`qsnet-<pid>-br`), so the machine's own network is never touched: no interface, route or
address appears outside the namespaces, and the subnet cannot clash with the host's. The
only path between two roles is that bridge, as between hosts on one switch.

    with Lan(["plant", "ap"]) as lan:          # or raises NetnsUnavailable (skip on it)
        Proc([...], "plant", prefix=lan.exec_prefix("plant"))
        lan.addr("plant")                       # "10.77.0.1"

Deleting the namespaces (on exit, also after a failure) deletes their interfaces and the
bridge; namespaces left by a run that was killed (its pid gone) are removed on the next one.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field

PREFIX = "qsnet"
SUBNET = "10.77.0"  # /24; private, and only ever inside the namespaces
IP_TIMEOUT_S = 10.0


class NetnsUnavailable(RuntimeError):
    """This machine or user cannot make network namespaces (the reason is the message)."""


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S, check=False
    )


def _must(*args: str) -> None:
    r = _ip(*args)
    if r.returncode != 0:
        raise NetnsUnavailable(f"`ip {' '.join(args)}` failed: {r.stderr.strip()}")


def unavailable_reason() -> str | None:
    """Why namespaces cannot be used here, or None if they may be (creation can still fail)."""
    if os.geteuid() != 0:
        return "needs root (ip netns add)"
    if shutil.which("ip") is None:
        return "no `ip` (iproute2) on PATH"
    return None


def namespaces() -> list[str]:
    """Names of the network namespaces that exist now (`ip netns list`)."""
    r = _ip("netns", "list")
    return [line.split()[0] for line in r.stdout.splitlines() if line.strip()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Delete the namespaces of earlier runs whose process is gone; returns their names."""
    gone = []
    for ns in namespaces():
        m = re.fullmatch(rf"{PREFIX}-(\d+)-\w+", ns)
        if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            _ip("netns", "del", ns)
            gone.append(ns)
    return gone


@dataclass
class Lan:
    """One namespace per role on a shared bridge; roles get .1, .2, ... in list order."""

    roles: list[str]
    tag: str = field(default_factory=lambda: f"{PREFIX}-{os.getpid()}")
    created: list[str] = field(default_factory=list)

    def ns(self, role: str) -> str:
        return f"{self.tag}-{role}"

    def addr(self, role: str) -> str:
        return f"{SUBNET}.{self.roles.index(role) + 1}"

    def exec_prefix(self, role: str) -> list[str]:
        """Command prefix that runs a program inside the role's namespace (it execs, so the
        pid and the signals are the program's own)."""
        return ["ip", "netns", "exec", self.ns(role)]

    def _add(self, ns: str) -> None:
        _must("netns", "add", ns)
        self.created.append(ns)
        _must("-n", ns, "link", "set", "lo", "up")

    def up(self) -> Lan:
        """Create everything; on any failure delete what was made and raise NetnsUnavailable."""
        reason = unavailable_reason()
        if reason:
            raise NetnsUnavailable(reason)
        remove_stale()
        br = self.ns("br")
        try:
            self._add(br)
            _must("-n", br, "link", "add", "br0", "type", "bridge")
            _must("-n", br, "link", "set", "br0", "up")
            for k, role in enumerate(self.roles, start=1):
                ns, port = self.ns(role), f"p{k}"
                self._add(ns)
                # Both ends are created inside their namespaces: no name is ever taken in
                # the machine's own namespace, so parallel runs cannot collide.
                _must("link", "add", "eth0", "netns", ns, "type", "veth", "peer", "name", port,
                      "netns", br)  # fmt: skip
                _must("-n", br, "link", "set", port, "master", "br0")
                _must("-n", br, "link", "set", port, "up")
                _must("-n", ns, "addr", "add", f"{self.addr(role)}/24", "dev", "eth0")
                _must("-n", ns, "link", "set", "eth0", "up")
        except BaseException:
            self.down()
            raise
        return self

    def down(self) -> list[str]:
        """Delete every namespace made (their veths and the bridge go with them); returns
        the names that could not be deleted (none, normally)."""
        left = []
        while self.created:
            ns = self.created.pop()
            r = _ip("netns", "del", ns)
            if r.returncode != 0 and ns in namespaces():
                left.append(ns)
        return left

    def __enter__(self) -> Lan:
        return self.up()

    def __exit__(self, *exc: object) -> None:
        self.down()
