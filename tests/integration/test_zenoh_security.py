"""zenoh TLS and access control (issue 8), with the configuration blocks of docs/telemetry.md.

The three JSON5 blocks of the doc's "TLS and access control on a real network" section are
read from the page and used as written, with two substitutions a deployment makes too: the
certificate folder `/etc/quadsil/tls/` becomes a throwaway PKI made here with the `openssl`
CLI, and the endpoints become `127.0.0.1:<free port>` (tests stay on loopback). Then:
an authenticated watcher gets samples, replies and the liveliness token; its puts do not reach
the autopilot; a wrong CA, no client certificate, a certificate without a policy, or plain TCP
get nothing. Last, the real autopilot publishes `quadsil/1/state` over that TLS listener.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.conftest import free_tcp_port, free_udp_port
from tests.support.params import write_params
from tests.support.procs import Proc, running, wait_for

zenoh = pytest.importorskip("zenoh")
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")

DOC = Path(__file__).resolve().parents[2] / "docs" / "telemetry.md"
DOC_CERT_DIR = "/etc/quadsil/tls/"
SETTLE_S = 1.0  # zenoh declarations propagate within this on loopback


def doc_blocks() -> dict[str, str]:
    """The section's JSON5 blocks by their first-line comment: 'autopilot.json5',
    'groundstation.json5', 'access_control'."""
    doc = DOC.read_text()
    section = doc[doc.index("### TLS and access control") : doc.index("## The flight loop")]
    out = {}
    for text in re.findall(r"```json5\n(.*?)```", section, flags=re.S):
        name = text.splitlines()[0].removeprefix("//").strip().split(",")[0]
        out[name] = text
    assert set(out) == {"autopilot.json5", "groundstation.json5", "access_control"}, out.keys()
    return out


# --- a throwaway PKI ----------------------------------------------------------------------
def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


EC_KEY = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")


def make_ca(d: Path, name: str) -> None:
    _openssl("req", "-x509", *EC_KEY, "-days", "2", "-keyout", f"{name}-key.pem",
             "-out", f"{name}.pem", "-subj", f"/CN={name}", cwd=d)  # fmt: skip


def make_cert(d: Path, name: str, ca: str = "ca") -> None:
    """name.pem / name-key.pem with CN=name, valid for 127.0.0.1 and localhost, signed by ca."""
    (d / f"{name}.ext").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    _openssl("req", *EC_KEY, "-keyout", f"{name}-key.pem", "-out", f"{name}.csr",
             "-subj", f"/CN={name}", cwd=d)  # fmt: skip
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}-key.pem",
             "-CAcreateserial", "-days", "2", "-extfile", f"{name}.ext", "-out", f"{name}.pem",
             cwd=d)  # fmt: skip


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pki")
    make_ca(d, "ca")
    for name in ("autopilot", "groundstation", "intruder"):
        make_cert(d, name)
    make_ca(d, "other-ca")  # trusts nothing of ours
    return d


# --- configurations from the doc ----------------------------------------------------------
@dataclass
class Net:
    pki: Path
    port: int = field(default_factory=free_tcp_port)

    def _sub(self, text: str) -> str:
        text = text.replace(DOC_CERT_DIR, f"{self.pki}/")
        text = text.replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{self.port}")
        return text.replace("tls/autopilot-host:7447", f"tls/127.0.0.1:{self.port}")

    def autopilot_text(self) -> str:
        """autopilot.json5 with the access_control block added to it, as a file's text."""
        b = doc_blocks()
        acl = zenoh.Config.from_json5(b["access_control"]).get_json("access_control")
        body = self._sub(b["autopilot.json5"]).rstrip().removesuffix("}")
        return f"{body}  access_control: {acl},\n}}\n"

    def autopilot(self):
        return zenoh.Config.from_json5(self.autopilot_text())

    def watcher_text(self, cert: str | None = "groundstation", ca: str = "ca") -> str:
        """groundstation.json5 as a file's text, with another CA or client certificate (None:
        none at all) for the negative cases."""
        text = self._sub(doc_blocks()["groundstation.json5"])
        text = text.replace(f"{self.pki}/ca.pem", f"{self.pki}/{ca}.pem")
        if cert is None:
            return re.sub(r'"[^"]*groundstation(-key)?\.pem"', "null", text)
        return text.replace("groundstation", cert)

    def watcher(self, cert: str | None = "groundstation", ca: str = "ca", tcp: bool = False):
        conf = zenoh.Config.from_json5(self.watcher_text(cert, ca))
        if tcp:
            conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{self.port}"]))
        return conf


class Watcher:
    """A zenoh session subscribed to quadsil/1/**, counting what arrives."""

    def __init__(self, conf) -> None:
        self.session = zenoh.open(conf)
        self.keys: list[str] = []
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber("quadsil/1/**", self._on)

    def _on(self, sample) -> None:
        with self._lock:
            self.keys.append(str(sample.key_expr))

    def got(self, key: str) -> int:
        with self._lock:
            return self.keys.count(key)

    def get_ok(self, selector: str) -> list[str]:
        return [str(r.ok.key_expr) for r in self.session.get(selector, timeout=1.0) if r.ok]

    def alive(self) -> list[str]:
        replies = self.session.liveliness().get("quadsil/*/alive", timeout=1.0)
        return [str(r.ok.key_expr) for r in replies if r.ok]

    def close(self) -> None:
        self.session.close()


class Publisher:
    """The autopilot's side in miniature: puts quadsil/1/state at 20 Hz, answers queries,
    holds the liveliness token, and listens on quadsil/1/cmd/** (what a watcher must not
    reach)."""

    def __init__(self, conf) -> None:
        self.session = zenoh.open(conf)
        self.cmds: list[str] = []
        self.sub = self.session.declare_subscriber(
            "quadsil/1/cmd/**", lambda s: self.cmds.append(str(s.key_expr))
        )
        self.q = self.session.declare_queryable(
            "quadsil/1/state", lambda q: q.reply("quadsil/1/state", b'{"seq": 0}')
        )
        self.token = self.session.liveliness().declare_token("quadsil/1/alive")
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.session.put("quadsil/1/state", b'{"seq": 1}')

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)
        self.session.close()


def test_the_doc_blocks_authenticate_and_restrict(pki: Path) -> None:
    net = Net(pki)
    pub = Publisher(net.autopilot())
    watchers: dict[str, Watcher] = {}
    try:
        cases = {
            "groundstation": {},
            "wrong CA": {"ca": "other-ca"},  # the autopilot's certificate is not trusted
            "no client certificate": {"cert": None},  # mTLS refuses it
            "intruder": {"cert": "intruder"},  # same CA, no policy: default deny
            "plain tcp": {"tcp": True},  # no TLS handshake on a TLS port
        }
        for name, kw in cases.items():
            watchers[name] = Watcher(net.watcher(**kw))
        ok = watchers["groundstation"]
        wait_for(lambda: ok.got("quadsil/1/state") >= 5, 10, "state samples over TLS")
        assert ok.get_ok("quadsil/1/state") == ["quadsil/1/state"]  # the queryable's reply
        assert ok.alive() == ["quadsil/1/alive"]
        ok.session.put("quadsil/1/cmd/arm", b"1")  # ingress put: not in any allow rule
        ok.session.put("quadsil/1/cmd/arm", b"1")
        time.sleep(SETTLE_S)
        assert pub.cmds == []
        n = ok.got("quadsil/1/state")
        assert n >= 15, n  # ~20 Hz all along
        for name in ("wrong CA", "no client certificate", "intruder", "plain tcp"):
            w = watchers[name]
            assert w.keys == [], (name, w.keys)
            assert w.get_ok("quadsil/1/state") == [], name
            assert w.alive() == [], name
    finally:
        for w in watchers.values():
            w.close()
        pub.close()


def test_without_the_acl_a_watcher_could_command(pki: Path) -> None:
    """The counter-test: with TLS alone the same put does arrive, so the ACL is what stops it
    (and the put above was really sent)."""
    net = Net(pki)
    conf = zenoh.Config.from_json5(net._sub(doc_blocks()["autopilot.json5"]))
    pub = Publisher(conf)
    w = Watcher(net.watcher())
    try:
        wait_for(lambda: w.got("quadsil/1/state") >= 1, 10, "state samples over TLS")
        wait_for(lambda: w.session.put("quadsil/1/cmd/arm", b"1") or pub.cmds, 5, "the put")
        assert set(pub.cmds) == {"quadsil/1/cmd/arm"}
    finally:
        w.close()
        pub.close()


@pytest.mark.e2e
def test_the_autopilot_publishes_over_tls_with_the_doc_files(pki: Path, tmp_path) -> None:
    """simplant + autopilot --zenoh-config (the doc's autopilot file with its ACL); the gs
    subscriber, given the doc's watcher file, gets the state, status and liveliness."""
    from groundstation.record import TelemetrySubscriber

    net = Net(pki)
    ap_file, gs_file = tmp_path / "autopilot.json5", tmp_path / "groundstation.json5"
    ap_file.write_text(net.autopilot_text())
    gs_file.write_text(net.watcher_text())
    pp = free_udp_port()
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{pp}", "--scenario", "hover"], "plant")
    ap = Proc(["autopilot", "--plant", f"udpout:127.0.0.1:{pp}",
               "--gcs", f"udpout:127.0.0.1:{free_udp_port()}", "--gcs-bind", "127.0.0.1:0",
               "--api", "none", "--zenoh-config", str(ap_file),
               "--params", write_params(tmp_path)], "autopilot")  # fmt: skip
    with running(plant, ap):
        sub = TelemetrySubscriber(1, config_file=str(gs_file))
        try:
            got: dict[str, dict] = {}

            def state_seen() -> bool:
                while (item := sub.get()) is not None:
                    got[item[0]] = item[1]
                return "quadsil/1/state" in got and "quadsil/1/status" in got

            wait_for(state_seen, 30, f"state over TLS\n{ap.output}")
            pos = got["quadsil/1/state"]["estimate"]["position_m"]
            assert len(pos) == 3 and abs(pos[2]) < 0.5  # on the ground at home
            assert got["quadsil/1/status"]["armed"] is False
            alive = sub.session.liveliness().get("quadsil/*/alive", timeout=2.0)
            assert [str(r.ok.key_expr) for r in alive if r.ok] == ["quadsil/1/alive"]
        finally:
            sub.close()
        assert ap.alive(), ap.output
