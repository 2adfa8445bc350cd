"""Multi-host (issue 9): plant, autopilot, zenoh router and ground station on four "hosts".

Each program runs in its own Linux network namespace on a private bridge (tests/support/
netns.py), so the only way between them is by address, as between machines on one switch:

    plant  10.77.0.1  simplant --link udpin:10.77.0.1:4560
    ap     10.77.0.2  autopilot --plant udpout:10.77.0.1:4560 --gcs udpout:10.77.0.3:14550
                      --gcs-bind 10.77.0.2:18570 --zenoh-connect tcp/10.77.0.4:7447
    gs     10.77.0.3  gs --link udpin:10.77.0.3:14550 --zenoh-connect ... record (MAVLink + zenoh)
                      gs --link udpout:10.77.0.2:18570 arm / takeoff / trajectory
    router 10.77.0.4  docker/zenoh_router.py docker/zenoh-router.json5 (tcp/10.77.0.4:7447)

The gs commands' ACKs prove MAVLink crosses both ways; the recording made in the gs namespace
(zenoh through the router) shows the vehicle held its altitude and tracked the circle. Needs
root and `ip netns`; skipped with the reason otherwise. docs/deployment.md is the manual.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.netns import Lan, NetnsUnavailable, unavailable_reason
from tests.support.params import write_params
from tests.support.procs import ROOT, Proc, running, wait_for

pytestmark = pytest.mark.e2e

ROLES = ["plant", "ap", "gs", "router"]
# The programs' own default ports: each namespace is a host of its own, nothing else is there.
PLANT_PORT, GCS_PORT, GCS_BIND_PORT, ZENOH_PORT = 4560, 14550, 18570, 7447
ALT_M = 1.5
RADIUS_M, OMEGA_RADPS, DURATION_S = 0.5, 1.0, 2 * math.pi  # one lap of a small circle
HOLD_TOL_M = 0.2  # truth estimator: a hold is flat within a few cm
TRACK_TOL_M = 0.15  # the multi-vehicle formation's bound, same estimator
# reference.source is the flight mode that produced the reference (PX4 names)
HOLD, TRAJECTORY = "AUTO.LOITER", "AUTO.TRAJECTORY"


@pytest.fixture
def lan():
    reason = unavailable_reason()
    if reason:
        pytest.skip(reason)
    net = Lan(ROLES)
    try:
        net.up()
    except NetnsUnavailable as e:
        pytest.skip(str(e))
    try:
        yield net
    finally:
        left = net.down()
        assert not left, f"namespaces not deleted: {left}"


def _gs(lan: Lan, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """One `gs` command in the gs namespace, talking to the autopilot's GCS port by address."""
    link = f"udpout:{lan.addr('ap')}:{GCS_BIND_PORT}"
    cmd = [*lan.exec_prefix("gs"), sys.executable, "-m", "groundstation", "--link", link,
           "--timeout", "10", *args]  # fmt: skip
    env = dict(os.environ, MAVLINK20="1", COLUMNS="160")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)
    assert r.returncode == 0, f"gs {' '.join(args)}: {r.returncode}\n{r.stdout}{r.stderr}"
    return r


class Recording:
    """(topic, payload) of the zenoh samples in a growing `gs record` telemetry.jsonl, read
    incrementally (the file grows by ~1000 lines per wall second in lockstep)."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset = path, 0
        self.samples: list[tuple[str, dict]] = []

    def read(self) -> list[tuple[str, dict]]:
        if self.path.exists():
            with self.path.open("rb") as f:
                f.seek(self.offset)
                chunk = f.read()
            whole = chunk.rfind(b"\n") + 1  # the last line may be half written
            self.offset += whole
            for line in chunk[:whole].splitlines():
                doc = json.loads(line)
                self.samples.append((doc["key"].rsplit("/", 1)[-1], doc["payload"]))
        return self.samples


def test_takeoff_and_circle_across_namespaces(lan: Lan, tmp_path: Path) -> None:
    a = {r: lan.addr(r) for r in ROLES}
    zenoh_at = f"tcp/{a['router']}:{ZENOH_PORT}"
    router = Proc(["docker/zenoh_router.py", "docker/zenoh-router.json5", "--listen", zenoh_at],
                  "router", module=False, prefix=lan.exec_prefix("router"))  # fmt: skip
    plant = Proc(["simplant", "--link", f"udpin:{a['plant']}:{PLANT_PORT}", "--scenario", "hover",
                  "--seed", "4"], "plant", prefix=lan.exec_prefix("plant"))  # fmt: skip
    ap = Proc([
        "autopilot", "--plant", f"udpout:{a['plant']}:{PLANT_PORT}",
        "--gcs", f"udpout:{a['gs']}:{GCS_PORT}", "--gcs-bind", f"{a['ap']}:{GCS_BIND_PORT}",
        "--api", "none", "--zenoh-connect", zenoh_at, "--estimator", "truth",
        "--params", write_params(tmp_path, {"flight": {"takeoff_alt_m": ALT_M}}),
    ], "autopilot", prefix=lan.exec_prefix("ap"))  # fmt: skip
    rec_prefix = tmp_path / "flight"
    recording = Recording(tmp_path / "flight.telemetry.jsonl")
    # The gs side is a zenoh *client* of the router (docker's client file, the router's
    # address over the file's): a router does not forward between two gossip-less peers.
    rec = Proc([
        "groundstation", "--link", f"udpin:{a['gs']}:{GCS_PORT}",
        "--zenoh-config", "docker/zenoh-client.json5", "--zenoh-connect", zenoh_at,
        "record", str(rec_prefix),
    ], "gs-record", prefix=lan.exec_prefix("gs"))  # fmt: skip
    procs = (router, plant, ap, rec)
    with running(*procs):
        try:
            wait_for(lambda: any("listening on" in x for x in router.lines), 15, "the router")
            # Zenoh through the router into the gs namespace, MAVLink to 10.77.0.3:14550.
            wait_for(lambda: any(t == "state" for t, _ in recording.read()), 30, "zenoh state")
            wait_for(lambda: any("recording to" in x for x in rec.lines), 15, "a heartbeat")
            assert "armed" in _gs(lan, "arm", "--wait", "30").stdout
            r = _gs(lan, "takeoff", str(ALT_M), "--wait")
            assert "takeoff accepted" in r.stdout and "holding" in r.stdout, r.stdout
            wait_for(lambda: _hold(recording.read(), 1.0), 20, "1 s of hold", poll=0.25)
            r = _gs(lan, "trajectory", "circle", "--size", str(RADIUS_M), "--rate",
                    str(OMEGA_RADPS), "--duration", f"{DURATION_S:.3f}", "--wait")  # fmt: skip
            assert "trajectory circle started" in r.stdout and "trajectory done" in r.stdout
        except BaseException:
            print("\n\n".join(f"--- {p.name}\n{p.output}" for p in procs))
            raise
        finally:
            # gs record stops on SIGTERM too, also where SIGINT is ignored (a background job).
            rec.p.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                rec.p.wait(10)
            rec.stop()
    # Every program was up to the end and stopped cleanly on SIGINT (exit 0).
    assert [p.p.returncode for p in procs] == [0, 0, 0, 0], [p.p.returncode for p in procs]
    assert f"bound {a['plant']}:{PLANT_PORT}" in plant.output, plant.output
    recorded = next(x for x in rec.lines if x.startswith("recorded"))
    assert int(recorded.split()[1]) > 100, recorded  # MAVLink crossed to the gs namespace
    samples = recording.read()
    assert {"state", "reference", "status"} <= {t for t, _ in samples}

    hold = _hold(samples, 1.0)
    ground = next(d["truth"]["position_m"][2] for t, d in samples if t == "state" and d["truth"])
    worst = max(abs(z - ground - ALT_M) for z in hold)
    assert worst < HOLD_TOL_M, f"hold at {ALT_M} m off by {worst:.3f} m ({len(hold)} samples)"

    pairs = _circle_pairs(samples)
    assert len(pairs) >= 0.8 * DURATION_S * 50, f"{len(pairs)} circle samples"  # 50 Hz reference
    err = max(math.dist(p, r) for p, r in pairs)
    assert err < TRACK_TOL_M, f"circle tracking error {err:.3f} m"
    # It was the circle asked for: a diameter of 2 R, and R omega along it once blended in
    # (the trajectory starts from the hold without a jump, so its first second is a blend).
    refs = [r for _, r in pairs]
    span = max(math.dist(p[:2], q[:2]) for p in refs for q in refs)
    assert span == pytest.approx(2 * RADIUS_M, abs=0.05), f"circle diameter {span:.3f} m"
    speeds = [math.hypot(*v[:2]) for t, d in samples if t == "reference"
              and d["source"] == TRAJECTORY for v in [d["velocity_mps"]]]  # fmt: skip
    late = speeds[len(speeds) // 2 :]
    assert max(abs(v - RADIUS_M * OMEGA_RADPS) for v in late) < 0.02, (min(late), max(late))


def _hold(samples: list[tuple[str, dict]], after_s: float) -> list[float]:
    """True heights (ENU z, m) of the state samples from `after_s` into the first hold after
    the takeoff until it ends (empty until that hold has lasted `after_s`)."""
    start, end, seen_takeoff = None, None, False
    for topic, d in samples:
        if topic != "reference":
            continue
        seen_takeoff = seen_takeoff or d["source"] == "AUTO.TAKEOFF"
        if seen_takeoff and d["source"] == HOLD and start is None:
            start = d["t_s"]
        elif start is not None and d["source"] != HOLD:
            end = d["t_s"]
            break
    if start is None:
        return []
    heights = [
        d["truth"]["position_m"][2]
        for t, d in samples
        if t == "state" and d["truth"] and start + after_s <= d["t_s"] < (end or math.inf)
    ]
    return heights


def _circle_pairs(samples: list[tuple[str, dict]]) -> list[tuple[list[float], list[float]]]:
    """(true position, reference position) at the same autopilot instant, world ENU m, for
    the reference samples of the circle."""
    truth = {round(d["t_s"], 4): d["truth"]["position_m"] for t, d in samples
             if t == "state" and d["truth"]}  # fmt: skip
    refs = [(round(d["t_s"], 4), d["position_m"]) for t, d in samples
            if t == "reference" and d["source"] == TRAJECTORY]  # fmt: skip
    return [(truth[t], r) for t, r in refs if t in truth]
