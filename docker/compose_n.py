"""Write the compose file of an N-vehicle quadsil stack (docker/compose.yaml is N = 1).

    python docker/compose_n.py 3 -o docker/compose.3.yaml
    docker compose -f docker/compose.3.yaml up --build

Instance i (0-based) is PX4 SITL's instance i: plant port 4560+i, API port 14540+i, vehicle
GCS port 18570+i, API bind port 14580+i, sysid i+1, zenoh keys quadsil/<sysid>/...; every
autopilot sends to the one ground-station port 14550.

All services share one network namespace, that of the `net` service (a pause container), so
every link is the loopback one of a native run: the autopilot's plant link sends from
127.0.0.1, and its UDP links resolve a host name on every send (docker/README.md, "Limits").
The instance offsets keep the ports apart, as on a PX4 multi-vehicle host. The host reaches
the stack through the ports `net` publishes on 127.0.0.1.

Only the standard library: it runs with any Python 3.11, no venv needed.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

# PX4 SITL's ports (quadsil/wire.py holds the first three; the bind ports are the
# autopilot's --gcs-bind/--api-bind defaults). Literal here so this runs without the project.
PLANT_PORT = 4560
GCS_PORT = 14550
API_PORT = 14540
VEHICLE_GCS_PORT = 18570
API_BIND_PORT = 14580
ZENOH_PORT = 7447

IMAGE = "${QUADSIL_IMAGE:-quadsil:latest}"
BUILD = {"context": "..", "dockerfile": "docker/Dockerfile"}
CONF = "/etc/quadsil"  # where the mounted config files live in the containers
ZENOH_CLIENT = f"{CONF}/zenoh-client.json5"
ZENOH_ROUTER = f"{CONF}/zenoh-router.json5"
AUTOPILOT_TOML = f"{CONF}/autopilot.toml"
RUNS_VOLUME = "quadsil-runs"
MAX_VEHICLES = 10  # API port 14540+i must stay below the GCS port 14550, as in PX4


def _base(health: str | None = None) -> dict:
    svc: dict = {"image": IMAGE, "build": dict(BUILD), "init": True}
    if health is not None:
        svc["environment"] = {"QUADSIL_HEALTH": health}
    return svc


def _joined(svc: dict, depends: dict[str, str]) -> dict:
    """A service in the `net` namespace, restarted when it fails (e.g. started too early)."""
    svc["network_mode"] = "service:net"
    svc["depends_on"] = {"net": {"condition": "service_started"}} | {
        name: {"condition": cond} for name, cond in depends.items()
    }
    svc["restart"] = "on-failure"
    return svc


def net_service(n: int) -> dict:
    """The pause container holding the stack's network namespace and its published ports."""
    svc = _base()
    svc["command"] = ["sleep", "infinity"]
    svc["healthcheck"] = {"disable": True}
    ports = [f"127.0.0.1:${{QUADSIL_ZENOH_HOST_PORT:-{ZENOH_PORT}}}:{ZENOH_PORT}/tcp"]
    for i in range(n):
        ports.append(f"127.0.0.1:{VEHICLE_GCS_PORT + i}:{VEHICLE_GCS_PORT + i}/udp")
        ports.append(f"127.0.0.1:{API_BIND_PORT + i}:{API_BIND_PORT + i}/udp")
    svc["ports"] = ports
    return svc


def zenoh_service() -> dict:
    svc = _base(f"tcp:{ZENOH_PORT}")
    svc["command"] = ["python", "/opt/quadsil/docker/zenoh_router.py", ZENOH_ROUTER]
    svc["volumes"] = [f"./zenoh-router.json5:{ZENOH_ROUTER}:ro"]
    return _joined(svc, {})


def plant_service(i: int) -> dict:
    port = PLANT_PORT + i
    svc = _base(f"udp:{port}")
    svc["command"] = [
        "simplant",
        "--link",
        f"udpin:0.0.0.0:{port}",
        "--scenario",
        "${QUADSIL_SCENARIO:-hover}",
        "--seed",
        f"${{QUADSIL_SEED_{i + 1}:-{i}}}",
    ]
    return _joined(svc, {})


def autopilot_service(i: int) -> dict:
    sysid = i + 1
    svc = _base(f"udp:{VEHICLE_GCS_PORT + i}")
    svc["command"] = [
        "autopilot",
        "--plant",
        f"udpout:127.0.0.1:{PLANT_PORT + i}",
        "--gcs",
        f"udpout:127.0.0.1:{GCS_PORT}",
        "--gcs-bind",
        f"0.0.0.0:{VEHICLE_GCS_PORT + i}",
        "--api",
        f"udpout:127.0.0.1:{API_PORT + i}",
        "--api-bind",
        f"0.0.0.0:{API_BIND_PORT + i}",
        "--sysid",
        str(sysid),
        "--params",
        AUTOPILOT_TOML,
        "--controller",
        "${QUADSIL_CONTROLLER:-ft}",
        "--estimator",
        "${QUADSIL_ESTIMATOR:-ekf}",
        "--zenoh-config",
        ZENOH_CLIENT,
    ]
    svc["volumes"] = [
        f"./zenoh-client.json5:{ZENOH_CLIENT}:ro",
        f"./autopilot.toml:{AUTOPILOT_TOML}:ro",
    ]
    return _joined(svc, {f"plant-{sysid}": "service_healthy", "zenoh": "service_healthy"})


def gs_service() -> dict:
    svc = _base(f"udp:{GCS_PORT}")
    svc["environment"]["GS_LINK"] = f"udpin:127.0.0.1:{GCS_PORT}"
    svc["command"] = [
        "gs",
        "--zenoh-config",
        ZENOH_CLIENT,
        "--timeout",
        "60",
        "record",
        "/data/${QUADSIL_RECORD:-flight}",
    ]
    svc["volumes"] = [f"./zenoh-client.json5:{ZENOH_CLIENT}:ro", f"{RUNS_VOLUME}:/data"]
    return _joined(svc, {"zenoh": "service_healthy"})


def build(n: int) -> dict:
    """The compose document of an n-vehicle stack, as plain dicts and lists."""
    if not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"vehicles: {n} is not in 1..{MAX_VEHICLES}")
    services = {"net": net_service(n), "zenoh": zenoh_service()}
    for i in range(n):
        services[f"plant-{i + 1}"] = plant_service(i)
        services[f"autopilot-{i + 1}"] = autopilot_service(i)
    services["gs"] = gs_service()
    return {"name": "quadsil", "services": services, "volumes": {RUNS_VOLUME: {}}}


COMMENTS = {
    "net": "holds the network namespace every service shares; publishes the host's ports",
    "zenoh": "the zenoh router (zenoh-router.json5); everyone connects to it as a client",
    "plant": "simplant, instance {i}: HIL on udp {port}, lockstep, waits for its autopilot",
    "autopilot": "autopilot sysid {sysid}: plant {port}, GCS 14550, API {api}, "
    "vehicle GCS port {vgcs}",
    "gs": "gs record: all vehicles' MAVLink, sysid 1's zenoh telemetry -> volume quadsil-runs",
}


def render(n: int) -> str:
    """The compose file's text: YAML, with a comment above each service."""
    doc = build(n)
    out = [
        f"# quadsil SIL stack, {n} vehicle{'s' if n > 1 else ''}.",
        f"# Generated by `python docker/compose_n.py {n}`: edit that script, not this file.",
        "# How to run it, ports and variables: docker/README.md.",
        f"name: {doc['name']}",
        "services:",
    ]
    for name, svc in doc["services"].items():
        kind, _, num = name.partition("-")
        i = int(num) - 1 if num else 0
        note = COMMENTS[kind].format(
            i=i, sysid=i + 1, port=PLANT_PORT + i, api=API_PORT + i, vgcs=VEHICLE_GCS_PORT + i
        )
        out.append(f"  # {note}")
        out.append(f"  {name}:")
        out.extend(_yaml(svc, 4))
    out.append("volumes:")
    out.extend(_yaml(doc["volumes"], 2))
    return "\n".join(out) + "\n"


_PLAIN = re.compile(r"^[A-Za-z/_.][A-Za-z0-9_./-]*$")


def _scalar(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    s = str(v)
    if _PLAIN.match(s) and s.lower() not in ("true", "false", "yes", "no", "on", "off", "null"):
        return s
    return json.dumps(s)  # a JSON string is a YAML double-quoted scalar


def _yaml(v: object, indent: int) -> list[str]:
    """Block-style YAML of dicts, lists and scalars (all this file needs)."""
    pad = " " * indent
    lines = []
    if isinstance(v, dict):
        if not v:
            return [pad + "{}"]
        for k, x in v.items():
            if isinstance(x, dict | list) and x:
                lines.append(f"{pad}{k}:")
                lines.extend(_yaml(x, indent + 2))
            else:
                lines.append(f"{pad}{k}: {_scalar(x) if not isinstance(x, dict | list) else '{}'}")
        return lines
    if isinstance(v, list):
        for x in v:
            if isinstance(x, dict | list):
                sub = _yaml(x, indent + 2)
                lines.append(f"{pad}- {sub[0].lstrip()}")
                lines.extend(sub[1:])
            else:
                lines.append(f"{pad}- {_scalar(x)}")
        return lines
    return [pad + _scalar(v)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="compose_n", description=__doc__.split("\n\n")[0])
    p.add_argument("vehicles", type=int, help=f"number of vehicles, 1..{MAX_VEHICLES}")
    p.add_argument("-o", "--out", type=Path, help="write here (default: stdout)")
    args = p.parse_args(argv)
    try:
        text = render(args.vehicles)
    except ValueError as e:
        p.error(str(e))
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
        print(f"wrote {args.out} ({args.vehicles} vehicle(s))", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
