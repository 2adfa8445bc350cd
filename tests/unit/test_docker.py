"""docker/: the compose stack checked against the programs' real command lines, the zenoh
configs and the router proven with real sessions, the healthcheck against real sockets, and
the Dockerfile's install steps run outside Docker (no engine on this machine).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.conftest import free_tcp_port

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
sys.path.insert(0, str(DOCKER))
import compose_n  # noqa: E402
import healthcheck  # noqa: E402

IMAGE_ROOT = "/opt/quadsil"  # where the Dockerfile puts the project
VAR = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def defaults(s: str) -> str:
    """Compose's `${VAR:-default}` with the variable unset."""
    return VAR.sub(lambda m: m.group(2) or "", s)


def udp_addr(url: str) -> tuple[str, str, int]:
    kind, host, port = url.split(":")
    return kind, host, int(port)


def mounts(svc: dict) -> dict[str, Path]:
    """Container path -> host file, for the bind mounts (paths relative to docker/)."""
    out = {}
    for v in svc.get("volumes", []):
        src, dst = v.split(":")[:2]
        if src.startswith("."):
            out[dst] = (DOCKER / src).resolve()
    return out


def host_file(svc: dict, container_path: str) -> Path:
    m = mounts(svc)
    assert container_path in m, f"{container_path} is used but not mounted"
    assert m[container_path].is_file(), f"{m[container_path]} does not exist"
    return m[container_path]


def zenoh_json(path: Path, key: str):
    import zenoh

    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


# --- the compose file -----------------------------------------------------------------------
def test_compose_yaml_is_the_generators_one_vehicle_output():
    text = (DOCKER / "compose.yaml").read_text()
    assert text == compose_n.render(1), "docker/compose.yaml is stale: run docker/compose_n.py 1"
    assert yaml.safe_load(text) == compose_n.build(1)


@pytest.mark.parametrize("n", [2, 10])
def test_generator_yaml_parses_to_its_document(n):
    assert yaml.safe_load(compose_n.render(n)) == compose_n.build(n)


@pytest.mark.parametrize("n", [0, 11])
def test_generator_refuses_port_collisions(n):
    # 11 vehicles would put instance 10's API port (14550) on the GCS port
    with pytest.raises(ValueError):
        compose_n.build(n)


def _parse_gs(args: list[str], env: dict[str, str], monkeypatch):
    import typer

    from groundstation.cli import app

    for k, v in env.items():
        monkeypatch.setenv(k, v)
    cmd = typer.main.get_command(app)
    ctx = cmd.make_context("gs", list(args))
    rest = [*(getattr(ctx, "protected_args", None) or ctx._protected_args), *ctx.args]
    name, sub, rest = cmd.resolve_command(ctx, rest)
    sctx = sub.make_context(name, rest, parent=ctx)
    envvars = {p.envvar for p in cmd.params if p.envvar} | {
        p.envvar for p in sub.params if p.envvar
    }
    return ctx.params, name, sctx.params, envvars


@pytest.mark.parametrize("n", [1, 3])
def test_every_service_runs_a_real_command_line(n, monkeypatch):
    from autopilot.cli import _parser as autopilot_parser
    from autopilot.params import load_params
    from quadsil import wire
    from simplant.cli import build_parser as simplant_parser
    from simplant.config import load_scenario

    doc = yaml.safe_load(compose_n.render(n))
    services = doc["services"]
    expected = {"net", "zenoh", "gs"} | {
        f"{k}-{s}" for k in ("plant", "autopilot") for s in range(1, n + 1)
    }
    assert set(services) == expected
    bound: list[tuple[str, int, str]] = []  # (proto, port, service) in the shared namespace
    plant_ports, sysids = {}, []
    for name, svc in services.items():
        assert svc["image"] == "${QUADSIL_IMAGE:-quadsil:latest}"
        assert (DOCKER / svc["build"]["context"] / svc["build"]["dockerfile"]).resolve() == (
            DOCKER / "Dockerfile"
        )
        if name != "net":
            assert svc["network_mode"] == "service:net"
            for dep, cond in svc["depends_on"].items():
                assert dep in services
                if cond["condition"] == "service_healthy":
                    assert "QUADSIL_HEALTH" in services[dep]["environment"], dep
        cmd = [defaults(a) for a in svc["command"]]
        env = {k: defaults(str(v)) for k, v in svc.get("environment", {}).items()}
        kind = name.split("-")[0]
        cli_envvars: set[str] = set()
        if kind == "net":
            assert cmd == ["sleep", "infinity"]
        elif kind == "zenoh":
            assert cmd[:2] == ["python", f"{IMAGE_ROOT}/docker/zenoh_router.py"]
            import zenoh_router

            a = zenoh_router._parser().parse_args(cmd[2:])
            conf = host_file(svc, a.config)
            assert zenoh_json(conf, "mode") == "router"
            (ep,) = zenoh_json(conf, "listen/endpoints")
            router_port = int(ep.rsplit(":", 1)[1])
            bound.append(("tcp", router_port, name))
        elif kind == "plant":
            assert cmd[0] == "simplant"
            a = simplant_parser().parse_args(cmd[1:])
            k, host, port = udp_addr(a.link)
            assert (k, host) == ("udpin", "0.0.0.0")
            plant_ports[name] = port
            bound.append(("udp", port, name))
            load_scenario(a.scenario)  # the default name resolves (editable install)
            assert not a.realtime  # lockstep: the pair keeps time together
        elif kind == "autopilot":
            assert cmd[0] == "autopilot"
            a = autopilot_parser().parse_args(cmd[1:])
            i = a.sysid - 1
            sysids.append(a.sysid)
            assert name == f"autopilot-{a.sysid}"
            assert udp_addr(a.plant) == ("udpout", "127.0.0.1", plant_ports[f"plant-{a.sysid}"])
            assert plant_ports[f"plant-{a.sysid}"] == wire.PLANT_PORT + i
            assert udp_addr(a.gcs) == ("udpout", "127.0.0.1", wire.GCS_PORT)
            assert udp_addr(a.api) == ("udpout", "127.0.0.1", wire.API_PORT + i)
            gcs_bind, api_bind = (int(b.split(":")[1]) for b in (a.gcs_bind, a.api_bind))
            assert (gcs_bind, api_bind) == (18570 + i, 14580 + i)
            bound += [("udp", gcs_bind, name), ("udp", api_bind, name)]
            load_params(host_file(svc, str(a.params)))
            zc = host_file(svc, a.zenoh_config)
            assert zenoh_json(zc, "mode") == "client"
            assert svc["depends_on"][f"plant-{a.sysid}"]["condition"] == "service_healthy"
        elif kind == "gs":
            assert cmd[0] == "gs"
            gopts, sub, sopts, cli_envvars = _parse_gs(cmd[1:], env, monkeypatch)
            assert sub == "record"
            assert str(sopts["out_prefix"]).startswith("/data/")
            assert "/data" in [v.split(":")[1] for v in svc["volumes"]]
            assert udp_addr(gopts["link"]) == ("udpin", "127.0.0.1", wire.GCS_PORT)
            zc = host_file(svc, gopts["zenoh_config"])
            assert zenoh_json(zc, "mode") == "client"
            bound.append(("udp", wire.GCS_PORT, name))
        # environment: the healthcheck's variable, or a variable the program itself reads
        for key, value in env.items():
            if key == "QUADSIL_HEALTH":
                for proto, port in healthcheck.parse_spec(value):
                    assert (proto, port, name) in bound, f"{name}: {value} is not its own port"
            else:
                assert key in cli_envvars, f"{name}: {key} is read by no option of {cmd[0]}"
    # one namespace: no two bindings of a port; every published port is bound in it
    keys = [(p, n_) for p, n_, _ in bound]
    assert len(keys) == len(set(keys)), sorted(bound)
    for spec in services["net"]["ports"]:
        host_ip, _host_port, container = defaults(spec).split(":")
        port, proto = container.split("/")
        assert host_ip == "127.0.0.1"  # the host's loopback only
        assert (proto, int(port)) in keys, spec
    # clients connect to the router; ids and zenoh keys kept apart
    client = zenoh_json(DOCKER / "zenoh-client.json5", "connect/endpoints")
    assert client == [f"tcp/127.0.0.1:{router_port}"]
    assert sorted(sysids) == list(range(1, n + 1))
    assert len({wire.zenoh_key(s, "state") for s in sysids}) == n
    # every named volume declared; every variable documented
    named = {v.split(":")[0] for s in services.values() for v in s.get("volumes", [])}
    assert {v for v in named if not v.startswith(".")} <= set(doc["volumes"])
    readme = (DOCKER / "README.md").read_text()
    for var in set(VAR.findall(compose_n.render(n))):
        assert f"`{var[0]}`" in readme or var[0].startswith("QUADSIL_SEED_"), var[0]


# --- the zenoh configs and the router -----------------------------------------------------
def _wait_listening(port: int, proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()[1]
        if port in healthcheck.bound_ports("tcp"):
            return
        time.sleep(0.05)
    raise AssertionError(f"router not listening on {port}")


def test_router_routes_between_two_clients_of_the_client_config():
    """What compose runs: the router from zenoh-router.json5, an autopilot-like publisher and
    a gs-like subscriber from zenoh-client.json5, both clients (they cannot see each other
    without the router). Only the port is changed, to a free one."""
    import zenoh

    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(
        [
            sys.executable,
            str(DOCKER / "zenoh_router.py"),
            str(DOCKER / "zenoh-router.json5"),
            "--listen",
            ep,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sessions = []
    try:
        _wait_listening(port, router)

        def client():
            c = zenoh.Config.from_file(str(DOCKER / "zenoh-client.json5"))
            c.insert_json5("connect/endpoints", json.dumps([ep]))
            s = zenoh.open(c)
            sessions.append(s)
            return s

        got = []
        sub = client().declare_subscriber("quadsil/2/**", lambda s: got.append(str(s.key_expr)))
        pub = client()
        end = time.monotonic() + 5.0
        while not got and time.monotonic() < end:
            pub.put("quadsil/2/state", b"{}")
            pub.put("quadsil/1/state", b"{}")  # another vehicle: not delivered
            time.sleep(0.05)
        assert got and set(got) == {"quadsil/2/state"}
        sub.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.terminate()
        out, err = router.communicate(timeout=10)
    assert router.returncode == 0, err
    assert "stopped" in out


def test_router_refuses_a_client_config():
    r = subprocess.run(
        [sys.executable, str(DOCKER / "zenoh_router.py"), str(DOCKER / "zenoh-client.json5")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "not 'router'" in r.stderr


# --- the healthcheck ----------------------------------------------------------------------
def _health(spec: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "QUADSIL_HEALTH"}
    if spec is not None:
        env["QUADSIL_HEALTH"] = spec
    return subprocess.run(
        [sys.executable, str(DOCKER / "healthcheck.py")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )


def test_healthcheck_follows_real_sockets():
    u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        u.bind(("127.0.0.1", 0))
        t.bind(("127.0.0.1", 0))
        up, tp = u.getsockname()[1], t.getsockname()[1]
        assert up in healthcheck.bound_ports("udp")
        assert tp not in healthcheck.bound_ports("tcp")  # bound, not listening: not a server
        t.listen()
        assert tp in healthcheck.bound_ports("tcp")
        r = _health(f"udp:{up} tcp:{tp}")
        assert r.returncode == 0, r.stdout
    finally:
        u.close()
        t.close()
    r = _health(f"udp:{up}")
    assert r.returncode == 1 and f"udp:{up}" in r.stdout


def test_healthcheck_default_and_bad_spec():
    assert _health(None).returncode == 0
    r = _health("udp:port")
    assert r.returncode == 1 and "not udp:PORT" in r.stdout
    with pytest.raises(ValueError):
        healthcheck.parse_spec("sctp:5")
    assert healthcheck.parse_spec("udp:4560, tcp:7447") == [("udp", 4560), ("tcp", 7447)]


# --- the Dockerfile -----------------------------------------------------------------------
def instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined, comments dropped."""
    out, buf = [], ""
    for line in text.splitlines():
        if not buf and (not line.strip() or line.lstrip().startswith("#")):
            continue
        if line.rstrip().endswith("\\"):
            buf += line.rstrip()[:-1] + " "
            continue
        buf += line
        word, _, rest = buf.strip().partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    return out


DOCKERFILE = instructions((DOCKER / "Dockerfile").read_text())
USER_SETUP = ("useradd", "mkdir", "chown")  # the one RUN line run only inside Docker


def _is_user_setup(cmd: str) -> bool:
    return "useradd" in cmd


def test_dockerfile_shape():
    kinds = [k for k, _ in DOCKERFILE]
    assert DOCKERFILE[0] == ("FROM", "python:3.11-slim")
    users = [a for k, a in DOCKERFILE if k == "USER"]
    assert users and users[-1] not in ("root", "0")
    last_run = max(i for i, k in enumerate(kinds) if k == "RUN")
    assert kinds.index("USER") > last_run  # installed as root, run as the user
    (health,) = [a for k, a in DOCKERFILE if k == "HEALTHCHECK"]
    assert f"{IMAGE_ROOT}/docker/healthcheck.py" in health
    (cmd,) = [json.loads(a) for k, a in DOCKERFILE if k == "CMD"]
    assert cmd[0] in ("simplant", "autopilot", "gs")
    # every source COPYed exists, and every package the project installs is copied
    copied = set()
    for k, a in DOCKERFILE:
        if k == "COPY":
            srcs = shlex.split(a)[:-1]
            assert not any(s.startswith("--from") for s in srcs)
            for s in srcs:
                assert (REPO / s).exists(), s
                copied.add(s.split("/")[0])
    assert {"pyproject.toml", "quadsil", "simplant", "autopilot", "groundstation"} <= copied
    # install lines: the Makefile's venv recipe (python -m venv, pip upgrade, pip install -e)
    runs = [a for k, a in DOCKERFILE if k == "RUN"]
    for r in runs:
        if _is_user_setup(r):
            words = {c.split()[0] for c in r.split("&&")}
            assert words <= set(USER_SETUP), r
    install = " ".join(r for r in runs if not _is_user_setup(r))
    makefile = (REPO / "Makefile").read_text()
    assert "-m venv .venv" in install and "-m venv $(VENV)" in makefile
    assert "pip install --quiet --upgrade pip" in install and "--upgrade pip" in makefile
    # the image: the programs only; the venv adds the test tools and the harness's extra
    assert "pip install --quiet -e ." in install and "[" not in install.split("-e .")[1][:1]
    assert "install --quiet -e '.[test,experiments]'" in makefile


ABS = re.compile(r"(?<![\w.$])(/opt/quadsil|/etc/quadsil|/data)(?=[/:\s\"']|$)")


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_dockerfile_install_steps_outside_docker(tmp_path):
    """Run the Dockerfile from a `git archive HEAD` copy: its ENV, WORKDIR, COPY and RUN in
    order, every absolute path under tmp_path/root; the user-setup RUN (useradd) is the only
    line skipped. Then the image's console scripts, healthcheck and CMD must work."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs the git repository (git archive HEAD)")
    src, root = tmp_path / "src", tmp_path / "root"
    src.mkdir()
    arch = subprocess.run(["git", "archive", "HEAD"], cwd=REPO, capture_output=True, timeout=60)
    assert arch.returncode == 0, arch.stderr
    subprocess.run(["tar", "-x", "-C", str(src)], input=arch.stdout, check=True, timeout=60)

    def m(s: str) -> str:
        return ABS.sub(lambda g: str(root) + g.group(1), s)

    # `python` on the base image's PATH is CPython 3.11: this interpreter's base one
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "python").symlink_to(getattr(sys, "_base_executable", sys.executable))
    env = {"PATH": f"{shim}:/usr/local/bin:/usr/bin:/bin", "HOME": os.environ.get("HOME", "/")}
    for k in ("PIP_CERT", "PIP_FIND_LINKS", "PIP_DEFAULT_TIMEOUT", "SSL_CERT_FILE"):
        if k in os.environ:
            env[k] = os.environ[k]  # this machine's registry set-up; Docker uses PyPI's
    cwd = root
    for kind, arg in DOCKERFILE:
        if kind == "ENV":
            for pair in shlex.split(arg):
                k, _, v = pair.partition("=")
                if k != "PIP_NO_CACHE_DIR":  # image size only; here the cache saves minutes
                    env[k] = VAR.sub(lambda g: env.get(g.group(1), ""), m(v)).replace(
                        "$PATH", env["PATH"]
                    )
        elif kind == "WORKDIR":
            cwd = Path(m(arg))
            cwd.mkdir(parents=True, exist_ok=True)
        elif kind == "COPY":
            *srcs, dest = shlex.split(arg)
            d = Path(m(dest)) if dest.startswith("/") else cwd / dest
            for s in srcs:
                p = src / s
                if p.is_dir():
                    shutil.copytree(p, d, dirs_exist_ok=True)
                else:
                    d.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(p, d / p.name)
        elif kind == "RUN":
            if _is_user_setup(arg):
                continue
            r = subprocess.run(
                ["sh", "-ec", m(arg)],
                cwd=cwd,
                env=env,
                capture_output=True,
                text=True,
                timeout=840,
            )
            assert r.returncode == 0, f"RUN {arg}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        else:
            assert kind in ("FROM", "USER", "HEALTHCHECK", "CMD"), kind
    venv_bin = root / IMAGE_ROOT.lstrip("/") / ".venv" / "bin"
    data = Path(m("/data"))
    data.mkdir(parents=True, exist_ok=True)

    def run(argv: list[str], **kw) -> subprocess.CompletedProcess:
        return subprocess.run(
            argv, cwd=data, env=env | kw, capture_output=True, text=True, timeout=120
        )

    for prog in ("simplant", "autopilot", "gs"):
        assert shutil.which(prog, path=env["PATH"]) == str(venv_bin / prog)
        r = run([prog, "--help"])
        assert r.returncode == 0 and "usage" in r.stdout.lower(), (prog, r.stderr)
    # the compose defaults resolve in the installed tree, from the runtime working folder
    r = run(["python", "-c", "from simplant.config import load_scenario as f; f('hover')"])
    assert r.returncode == 0, r.stderr
    (health,) = [a for k, a in DOCKERFILE if k == "HEALTHCHECK"]
    r = run([m(a) for a in json.loads(health.split("CMD", 1)[1])])
    assert r.returncode == 0 and "programs import" in r.stdout, r.stdout + r.stderr
    (cmd,) = [json.loads(a) for k, a in DOCKERFILE if k == "CMD"]
    assert run(cmd).returncode == 0
