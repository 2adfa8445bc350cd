"""The image's HEALTHCHECK: exit 0 when healthy, 1 otherwise (one line on stdout says why).

QUADSIL_HEALTH lists what must be bound in this container's network namespace, e.g.
"udp:4560" (simplant's HIL port), "udp:18570" (the autopilot's GCS port), "tcp:7447" (a zenoh
router listening). It reads /proc/net/{udp,udp6,tcp,tcp6}: no packet is sent, so checking
never disturbs a lockstep plant. Without QUADSIL_HEALTH: the three programs import.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

TCP_LISTEN = "0A"  # /proc/net/tcp state column


def parse_spec(spec: str) -> list[tuple[str, int]]:
    """'udp:4560 tcp:7447' (spaces or commas) -> [('udp', 4560), ('tcp', 7447)]."""
    out = []
    for item in spec.replace(",", " ").split():
        proto, _, port = item.partition(":")
        if proto not in ("udp", "tcp") or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"QUADSIL_HEALTH: {item!r} is not udp:PORT or tcp:PORT")
        out.append((proto, int(port)))
    return out


def bound_ports(proto: str, proc_net: Path = Path("/proc/net")) -> set[int]:
    """Local ports bound (udp) or listening (tcp), IPv4 and IPv6, in this namespace."""
    ports = set()
    for name in (proto, proto + "6"):
        try:
            lines = (proc_net / name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) < 4 or (proto == "tcp" and cols[3] != TCP_LISTEN):
                continue
            ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def check(spec: str | None) -> tuple[bool, str]:
    if not spec:
        import autopilot.cli  # noqa: F401
        import groundstation.cli  # noqa: F401
        import simplant.cli  # noqa: F401

        return True, "programs import"
    wanted = parse_spec(spec)
    missing = [f"{p}:{n}" for p, n in wanted if n not in bound_ports(p)]
    if missing:
        return False, "not bound: " + " ".join(missing)
    return True, "bound: " + spec


def main() -> int:
    try:
        ok, why = check(os.environ.get("QUADSIL_HEALTH"))
    except Exception as e:  # a broken install or a bad spec is unhealthy, with the reason
        ok, why = False, f"{type(e).__name__}: {e}"
    print(why)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
