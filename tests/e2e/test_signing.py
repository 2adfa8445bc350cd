"""MAVLink 2 signing on the GCS link (issue 8): with a key configured, 0 of N unsigned,
forged or replayed ARM commands are accepted; signed ones are; gs signs with the same key."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from quadsil import signing
from tests.conftest import free_udp_port
from tests.support.procs import ROOT, Proc, mavutil, running, wait_for

pytestmark = pytest.mark.e2e
N = 20
ARM, ARMED = 400, 128


def _station(port: int, key: bytes | None):
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="common")  # fmt: skip
    conn.mav.robust_parsing = True
    if key is not None:
        signing.apply(conn.mav, key)
    return conn


def _acks(conn, seconds: float) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type=["COMMAND_ACK"], blocking=True, timeout=0.1)
        if m is not None and m.command == ARM:
            out.append(m)
    return out


def test_unsigned_forged_and_replayed_commands_are_refused(tmp_path) -> None:
    key = signing.write_key(tmp_path / "key")
    pp, gp = free_udp_port(), free_udp_port()
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{pp}", "--scenario", "hover"], "plant")
    ap = Proc(["autopilot", "--plant", f"udpout:127.0.0.1:{pp}", "--gcs", f"udpout:127.0.0.1:{gp}",
               "--gcs-bind", "127.0.0.1:0", "--api", "none", "--no-zenoh",
               "--signing-key", str(tmp_path / "key")], "autopilot")  # fmt: skip
    with running(plant, ap):
        good = _station(gp, key)
        try:
            hb = good.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
            assert hb is not None, ap.output
            good.mav.heartbeat_send(6, 8, 0, 0, 4)  # (a heartbeat may be unsigned or signed)
            # 1. unsigned: the same socket, signing switched off
            good.mav.signing.sign_outgoing = False
            for _ in range(N):
                good.mav.command_long_send(1, 1, ARM, 0, 1, 21196, 0, 0, 0, 0, 0)
            assert _acks(good, 1.0) == []
            # 2. forged: signed with another key
            good.mav.signing.secret_key = os.urandom(32)
            good.mav.signing.sign_outgoing = True
            for _ in range(N):
                good.mav.command_long_send(1, 1, ARM, 0, 1, 21196, 0, 0, 0, 0, 0)
            assert _acks(good, 1.0) == []
            # 3. the right key: accepted (a forced arm, so the estimator's readiness is moot)
            good.mav.signing.secret_key = key
            good.mav.command_long_send(1, 1, ARM, 0, 1, 21196, 0, 0, 0, 0, 0)
            acks = _acks(good, 2.0)
            assert [a.result for a in acks] == [0]
            wait_for(lambda: (m := good.recv_match(type="HEARTBEAT", blocking=True, timeout=1))
                     is not None and m.base_mode & ARMED, 10, "armed")  # fmt: skip
            # 4. replay: the same signed DISARM three times; only the first is fresh
            frame = mavlink2.MAVLink_command_long_message(1, 1, ARM, 0, 0, 21196, 0, 0, 0, 0, 0)
            signed = frame.pack(good.mav)
            good.write(signed)
            assert [a.result for a in _acks(good, 1.5)] == [0]  # disarmed
            good.write(signed)
            good.write(signed)
            assert _acks(good, 1.0) == []
        finally:
            good.close()
    line = next(x for x in ap.lines if x.startswith("autopilot: signing "))
    gcs = json.loads(line[len("autopilot: signing ") :])["gcs"]
    # counted: N unsigned + N forged + 2 replays refused, the 3 signed frames good
    assert gcs["rejected"] == 2 * N + 2 and gcs["bad"] == N + 2 and gcs["good"] >= 3, gcs


def test_gs_signs_with_the_same_key_and_is_refused_without(tmp_path) -> None:
    key_path = tmp_path / "key"
    signing.write_key(key_path)
    pp, gp = free_udp_port(), free_udp_port()
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{pp}", "--scenario", "hover"], "plant")
    ap = Proc(["autopilot", "--plant", f"udpout:127.0.0.1:{pp}", "--gcs", f"udpout:127.0.0.1:{gp}",
               "--gcs-bind", "127.0.0.1:0", "--api", "none", "--no-zenoh",
               "--signing-key", str(key_path)], "autopilot")  # fmt: skip
    env = dict(os.environ, MAVLINK20="1")
    gs = [
        sys.executable,
        "-m",
        "groundstation",
        "--link",
        f"udpin:127.0.0.1:{gp}",
        "--timeout",
        "4",
    ]
    with running(plant, ap):
        # arm --wait: retried until the pre-arm checks pass (a forced arm 0.3 s after start
        # is accepted, then the estimator failsafe disarms it on the ground, as it should).
        # --timeout 10 (the last given wins): at load 10 the next 1 Hz heartbeat of this
        # real-time stack came more than 4 s after the ACK.
        ok = subprocess.run([*gs, "--timeout", "10", "--signing-key", str(key_path), "arm",
                             "--wait", "30"], cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=60)  # fmt: skip
        assert ok.returncode == 0, ok.stdout + ok.stderr
        no = subprocess.run([*gs, "disarm"], cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=60)  # fmt: skip
        assert no.returncode == 1, no.stdout + no.stderr  # unsigned: no answer within --timeout
    loose = tmp_path / "loose"
    loose.write_bytes(os.urandom(32))
    loose.chmod(0o644)
    bad = subprocess.run([sys.executable, "-m", "autopilot", "--signing-key", str(loose)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "chmod 600" in bad.stderr, bad.stderr


def _stats(proc: Proc, prefix: str) -> dict:
    line = next((ln for ln in proc.lines if ln.startswith(prefix)), None)
    assert line is not None, proc.output
    return json.loads(line[len(prefix) :].replace("'", '"'))


@pytest.mark.parametrize("ap_key", ["wrong", "none"])
def test_signed_plant_link_refuses_an_unsigned_or_wrongly_signed_peer(tmp_path, ap_key) -> None:
    # The plant signs and insists on signatures; the autopilot has another key or none. No
    # step may be taken on its controls (lockstep: the plant re-sends step 0 and waits), the
    # refusals are counted on both sides, and both still stop cleanly.
    signing.write_key(tmp_path / "plant.key")
    signing.write_key(tmp_path / "other.key")
    pp = free_udp_port()
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{pp}", "--scenario", "hover",
                  "--lockstep-timeout", "0.05", "--signing-key", str(tmp_path / "plant.key")],
                 "plant")  # fmt: skip
    ap_args = ["autopilot", "--plant", f"udpout:127.0.0.1:{pp}", "--gcs", "none", "--api",
               "none", "--no-zenoh"]  # fmt: skip
    if ap_key == "wrong":
        ap_args += ["--plant-signing-key", str(tmp_path / "other.key")]
    ap = Proc(ap_args, "autopilot")
    with running(plant, ap):
        wait_for(lambda: any("autopilot: sysid" in ln for ln in ap.lines), 30, "autopilot up")
        time.sleep(2.0)  # the autopilot's HEARTBEATs (and any answer) arrive meanwhile
        assert ap.alive() and plant.alive(), ap.output + plant.output
    assert plant.p.returncode == 0 and ap.p.returncode == 0, plant.output + ap.output
    st = _stats(plant, "simplant: stats ")
    assert st["steps"] == 0 and st["controls"] == 0, st
    sig = st["signing"]
    assert sig["good"] == 0, sig
    refused = sig["bad"] if ap_key == "wrong" else sig["rejected"]
    assert refused >= 2, sig  # its HEARTBEATs, every 0.5 s until the plant answers
    assert _stats(ap, "autopilot: stopped; ")["sensors"] == 0, ap.output
    if ap_key == "wrong":
        # nor does the autopilot accept the plant's frames (it never saw one arrive: the
        # plant does not send before its peer has spoken validly)
        assert _stats(ap, "autopilot: signing ")["plant"]["good"] == 0
