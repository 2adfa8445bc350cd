"""Link faults between the real `simplant` and `autopilot`, through `quadsil.faultproxy`.

    autopilot --plant udpout:PROXY --> faultproxy --> simplant --link udpin:PLANT

`to_server` is the autopilot's direction (HIL_ACTUATOR_CONTROLS), `to_client` the plant's
(one datagram per step: HIL_GPS?, HIL_STATE_QUATERNION, ODOMETRY, HIL_SENSOR).

Lockstep (the paper scenario on ground truth, experiments/sil/paper_truth.toml): a lost
datagram, either way, only makes the plant re-send the same step byte for byte after
--lockstep-timeout, and the autopilot answers a re-sent HIL_SENSOR again without fusing it. The
plant's noise advances per step, not per send, so the flight must be the *same* flight as
without faults: every logged state and input equal to the fault-free run's (bound 0, not a
tolerance), which also bounds the tracking error by the fault-free one. Each lost datagram
costs exactly one re-send (up to spurious re-sends of a slow machine, which show up as stale
answers at the plant), so the counters must balance.

Real time: 5 % loss each way while hovering; the position stays within the bound derived in
the test.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from quadsil import signing, supervise
from quadsil.faultproxy import FaultProxy, Faults, ProxyStats
from tests.conftest import free_tcp_port, free_udp_port
from tests.support.params import write_params
from tests.support.procs import Gcs, Proc, running, wait_for
from tests.support.zenoh_states import StateSubscriber

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
PAPER_TRUTH = ROOT / "experiments" / "sil" / "paper_truth.toml"
RATE_HZ = 500.0
DURATION_S = 2.0  # 1 000 lockstep steps (the outages start at step 600)
LOCKSTEP_TIMEOUT_S = 0.005  # a lost step costs 5 ms of wall time, not 0.5 s
STEPS = round(DURATION_S * RATE_HZ)
# A few datagrams are not step traffic: the autopilot's HEARTBEATs (every 0.5 s until the plant
# answers) may be lost without costing a re-send.
SLACK = 3


@dataclass
class LockstepRun:
    log: dict[str, np.ndarray]
    plant: dict  # simplant's `stats` line
    autopilot: dict  # the autopilot's counters at exit
    proxy: ProxyStats
    wall_s: float
    output: str

    @property
    def drops(self) -> int:
        return self.proxy.to_server.dropped + self.proxy.to_client.dropped


def _stats_line(text: str, prefix: str) -> dict:
    for line in text.splitlines():
        if line.startswith(prefix):
            return json.loads(line[len(prefix) :].replace("'", '"'))
    raise AssertionError(f"no {prefix!r} line in:\n{text}")


def run_lockstep(
    to_server: Faults | None = None,
    to_client: Faults | None = None,
    duration_s: float = DURATION_S,
    lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S,
    outage_at_step: int | None = None,
    outage_s: float = 0.5,
    seed: int = 1,
    timeout_s: float = 90.0,
    plant_args: tuple[str, ...] = (),
    ap_args: tuple[str, ...] = (),
) -> LockstepRun:
    """The paper's run (truth estimator, autostarted reference) through a fault proxy."""
    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    plant_port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "plant.csv"
        plant = supervise.spawn(
            [sys.executable, "-m", "simplant", "--link", f"udpin:127.0.0.1:{plant_port}",
             "--scenario", "paper", "--rate", f"{RATE_HZ:g}", "--duration", f"{duration_s:g}",
             "--lockstep-timeout", f"{lockstep_timeout_s:g}", "--log", str(log), *plant_args,
             "--speed-factor", "max"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        proxy = FaultProxy(
            ("127.0.0.1", 0), ("127.0.0.1", plant_port), to_server, to_client, seed=seed,
        ).start()  # fmt: skip
        if outage_at_step is not None:
            _outage_when(proxy, outage_at_step, outage_s)
        ap = supervise.spawn(
            [sys.executable, "-m", "autopilot", "--plant", f"udpout:127.0.0.1:{proxy.port}",
             "--gcs", "none", "--api", "none", "--no-zenoh", "--rate", f"{RATE_HZ:g}",
             "--params", str(PAPER_TRUTH), *ap_args],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        t0 = time.monotonic()
        try:
            plant_out, _ = plant.communicate(timeout=timeout_s)  # deadlock = timeout here
            wall = time.monotonic() - t0
        finally:
            if plant.poll() is None:
                plant_out = supervise.finish(plant, 0.0, signal.SIGKILL)
            ap_out = supervise.finish(ap, 10.0, signal.SIGINT)
            proxy.stop()
        output = f"--- simplant\n{plant_out}\n--- autopilot\n{ap_out}"
        assert plant.returncode == 0, output
        assert ap.returncode == 0, output
        with log.open() as f:
            rows = list(csv.DictReader(f))
    cols = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    ap_stats = _stats_line(ap_out, "autopilot: stopped; ")
    return LockstepRun(
        cols, _stats_line(plant_out, "simplant: stats "), ap_stats, proxy.stats, wall, output
    )


def _outage_when(proxy: FaultProxy, datagrams: int, seconds: float) -> None:
    """Black out the link once the plant has sent `datagrams` (one per step): mid-flight,
    whatever the machine's speed."""

    def watch() -> None:
        end = time.monotonic() + 60.0
        while time.monotonic() < end and proxy.stats.to_client.received < datagrams:
            time.sleep(0.001)
        proxy.outage(seconds)

    threading.Thread(target=watch, daemon=True).start()


@pytest.fixture(scope="module")
def clean() -> LockstepRun:
    run = run_lockstep()
    assert run.plant["steps"] == STEPS and run.drops == 0
    return run


def _same_flight(run: LockstepRun, clean: LockstepRun) -> None:
    """Every logged column equal to the fault-free run's (a prefix if the run is shorter)."""
    n = len(run.log["t_s"])
    assert n <= len(clean.log["t_s"])
    for key, col in run.log.items():
        ref = clean.log[key][:n]
        if not np.array_equal(col, ref):
            k = int(np.argmax(col != ref))
            raise AssertionError(
                f"{key} differs from the fault-free flight from row {k} (t = {run.log['t_s'][k]}"
                f" s): {col[k]!r} != {ref[k]!r}\n{run.output[-3000:]}"
            )


def _balanced(run: LockstepRun) -> None:
    """Each lost datagram costs one re-send; a spurious re-send (a slow answer) leaves one
    stale answer at the plant; lost HEARTBEATs before the first step cost none."""
    resends, stale = run.plant["resends"], run.plant["stale_controls"]
    assert run.drops - SLACK <= resends <= run.drops + stale + SLACK, (run.plant, run.proxy)
    # an answer lost on the way to the plant means a HIL_SENSOR the autopilot has seen again
    dup = run.autopilot["duplicate_sensors"]
    assert dup >= run.proxy.to_server.dropped - SLACK, (run.autopilot, run.proxy)


@pytest.mark.parametrize("p", [0.01, 0.05, 0.20])
@pytest.mark.parametrize("direction", ["to_server", "to_client"])
def test_lockstep_loss_never_deadlocks_and_flies_the_same_flight(direction, p, clean) -> None:
    faults = {direction: Faults(drop=p)}
    run = run_lockstep(**faults)
    st = getattr(run.proxy, direction)
    print(f"\n{direction} drop {p:.0%}: {st.dropped} lost of {st.received}, plant {run.plant}, "
          f"wall {run.wall_s:.1f} s")  # fmt: skip
    assert run.plant["steps"] == STEPS, "the run reached its --duration"
    assert len(run.log["t_s"]) == STEPS
    # binomial(n, p) losses: within 5 standard deviations of n p, and some at all
    sd = math.sqrt(st.received * p * (1 - p))
    assert abs(st.dropped - st.received * p) < 5 * sd + 2, st
    assert st.dropped >= 1
    _balanced(run)
    _same_flight(run, clean)


def test_signed_plant_link_under_loss_flies_the_same_flight(clean, tmp_path) -> None:
    # Signing on the plant link (both ends, one key): a re-sent step carries new signatures
    # (the same bytes again would be refused as a replay and the lockstep would deadlock), and
    # the signatures change nothing else: the same flight as unsigned and fault-free.
    key = tmp_path / "plant.key"
    signing.write_key(key)
    f = Faults(drop=0.05)
    run = run_lockstep(
        f, f, plant_args=("--signing-key", str(key)), ap_args=("--plant-signing-key", str(key))
    )
    assert run.plant["steps"] == STEPS
    assert run.drops > 0 and run.plant["resends"] >= run.proxy.to_client.dropped - SLACK
    sig = run.plant["signing"]
    assert sig["good"] >= STEPS and sig["bad"] == 0 and sig["rejected"] == 0, sig
    ap_sig = _stats_line(run.output.split("--- autopilot")[1], "autopilot: signing ")["plant"]
    assert ap_sig["good"] >= STEPS and ap_sig["bad"] == 0, ap_sig  # no resend seen as replay
    _balanced(run)
    _same_flight(run, clean)


def test_spin_polling_flies_the_same_flight(clean) -> None:
    # --spin-us changes how each side waits, never what is exchanged: the same flight.
    spin = ("--spin-us", "300")
    run = run_lockstep(plant_args=spin, ap_args=spin)
    # Resends are allowed: two spinning loops on a busy 2-core machine can miss the 0.5 s
    # wall-clock answer window (seen: 21 of 1000 steps); a resend repeats the same step.
    assert run.plant["steps"] == STEPS
    _same_flight(run, clean)


def test_delay_and_jitter_fly_the_same_flight(clean) -> None:
    # 2 +- 1 ms each way: a round trip of 2-6 ms, so the re-send timeout is set above that.
    f = Faults(delay_ms=2.0, jitter_ms=1.0)
    run = run_lockstep(f, f, duration_s=1.0, lockstep_timeout_s=0.05)
    assert run.plant["steps"] == round(RATE_HZ)
    assert run.proxy.to_client.delayed > 0.9 * run.plant["steps"]
    # the round trip shows the delay: at least the two smallest delays, 2 x 1 ms
    assert run.plant["round_trip_us"]["p50"] >= 2000.0, run.plant["round_trip_us"]
    _same_flight(run, clean)


def test_duplicates_are_answered_once_and_ignored(clean) -> None:
    f = Faults(duplicate=0.05)
    run = run_lockstep(f, f)
    assert run.plant["steps"] == STEPS
    dup_up, dup_down = run.proxy.to_server.duplicated, run.proxy.to_client.duplicated
    assert dup_up > 0 and dup_down > 0
    # A duplicated answer is stale once its twin has moved the plant on; a duplicated step is
    # answered again by the autopilot (not fused), and that answer is stale too.
    assert run.plant["stale_controls"] >= dup_up + dup_down - SLACK, run.plant
    assert run.autopilot["duplicate_sensors"] >= dup_down - SLACK, run.autopilot
    assert run.autopilot["sensors"] == STEPS, "each step fused exactly once"
    _same_flight(run, clean)


def test_reorder_flies_the_same_flight(clean) -> None:
    # In lockstep one datagram is in flight: a reordered one waits its hold (20 ms), the plant
    # re-sends meanwhile, and the held copy arrives after its successor, as a late duplicate.
    f = Faults(reorder=0.05)
    run = run_lockstep(f, f)
    assert run.plant["steps"] == STEPS
    assert run.proxy.to_server.reordered > 0 and run.proxy.to_client.reordered > 0
    # each step fused once; a copy held past its successor (a busy machine) is stale, dropped,
    # and never taken for a restarted plant (which would disarm the vehicle)
    assert run.autopilot["sensors"] == STEPS, run.autopilot
    assert run.autopilot["time_jumps"] == 0, run.autopilot
    _same_flight(run, clean)


def test_half_second_outage_is_ridden_out(clean) -> None:
    # Both directions dark for 0.5 s from step 600 (mid-flight): the plant keeps
    # re-sending every timeout; the autopilot's sensor-loss failsafe (1 s in lockstep) must not
    # fire, and the flight resumes where it was.
    run = run_lockstep(outage_at_step=600)
    out = run.proxy.to_client.outage_dropped + run.proxy.to_server.outage_dropped
    assert run.proxy.outages == 1 and out > 0, run.proxy
    assert run.plant["steps"] == STEPS
    # re-sent every 5 ms (at most: a busy machine wakes up later) for 0.5 s
    assert run.plant["resends"] >= 20, run.plant
    assert run.plant["resends"] >= run.proxy.to_client.outage_dropped - SLACK
    _same_flight(run, clean)


def test_lockstep_outage_longer_than_the_sensor_timeout_pauses_not_lands(clean) -> None:
    # 1.5 s dark, beyond the 1 s wall-clock sensor timeout: in lockstep the simulation is
    # paused, not lost (PX4's lockstep clock stops too), so no failsafe landing: the same
    # flight as without the outage, whatever the machine's load.
    run = run_lockstep(outage_at_step=600, outage_s=1.5, lockstep_timeout_s=0.05)
    assert run.proxy.outages == 1 and run.plant["steps"] == STEPS
    _same_flight(run, clean)


# --- real time -----------------------------------------------------------------------------

MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400


def hover_params(tmp_path: Path, **flight) -> str:
    return write_params(tmp_path, {"flight": flight} if flight else None)


def arm_and_take_off(gcs: Gcs, z: StateSubscriber, alt_m: float, timeout_s: float = 60.0) -> list:
    """Arm (once the estimator has converged), take off, and return the true position once it
    has settled near `alt_m`: within 0.25 m of it (the EKF's altitude error is ~0.1 m) and
    steady, within 0.05 m, over the last second of wall time (the mean of that second)."""
    wait_for(lambda: gcs.command(MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0, 30, "arming",
             poll=0.2)  # fmt: skip
    ack = gcs.command(MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == 0, ack

    def settled():
        recent = np.array(z.truth_since(time.monotonic() - 1.0))
        if len(recent) < 20 or np.abs(recent[:, 2] - alt_m).max() > 0.25:
            return None
        spread = recent.max(axis=0) - recent.min(axis=0)
        return list(recent.mean(axis=0)) if spread.max() < 0.05 else None

    return wait_for(settled, timeout_s, f"hover at {alt_m} m", poll=0.2)  # type: ignore[return-value]


def realtime_priority() -> list[str]:
    """`chrt -f 50` where this user may use SCHED_FIFO (root, CAP_SYS_NICE, an rtprio limit),
    else nothing. A real-time pair is run as PX4 SITL runs its loops, at real-time priority:
    at normal priority on a 2-core machine loaded 4-5x over (the suite and other work beside
    it), each hop waits for the scheduler and the plant <-> autopilot round trip reaches
    20-40 ms, past the finite-time controller's delay margin (~20 ms in process, yaw first);
    docs/faults.md has the figures."""
    try:
        ok = subprocess.run(["chrt", "-f", "50", "true"], capture_output=True).returncode == 0
    except OSError:
        ok = False
    return ["chrt", "-f", "50"] if ok else []


@pytest.mark.serial
def test_realtime_hover_under_5_percent_loss(tmp_path) -> None:
    plant_port, proxy_port = free_udp_port(), free_udp_port()
    gcs_port, z_port = free_udp_port(), free_tcp_port()
    rt = realtime_priority()
    ap_rt = ["--priority", "50"] if rt else []  # the loop FIFO 50, its helper threads 49
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{plant_port}", "--scenario", "hover",
                  "--seed", "3", "--realtime"], "simplant", prefix=rt)  # fmt: skip
    # The proxy as its own process (it relays every datagram: in this test's process it would
    # wait for the interpreter lock behind the zenoh subscriber's decoding).
    proxy = Proc(["quadsil.faultproxy", "--listen", f"127.0.0.1:{proxy_port}",
                  "--forward", f"127.0.0.1:{plant_port}", "--drop", "0.05", "--seed", "7"],
                 "faultproxy", prefix=rt)  # fmt: skip
    ap = Proc(
        ["autopilot", "--plant", f"udpout:127.0.0.1:{proxy_port}", "--realtime",
         "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--api", "none",
         "--zenoh-listen", f"tcp/127.0.0.1:{z_port}",
         "--params", hover_params(tmp_path, takeoff_alt_m=2.0), *ap_rt],
        "autopilot",
    )  # fmt: skip
    gcs = Gcs(gcs_port)
    try:
        # stopped plant first: a plant outliving the autopilot by 0.5 s counts zero-input steps
        with running(ap, proxy, plant):
            gcs.wait_heartbeat(30)
            z = StateSubscriber(z_port)
            try:
                hold = arm_and_take_off(gcs, z, 2.0)
                t_hold = time.monotonic()
                time.sleep(5.0)
                pts = z.truth_since(t_hold)
            finally:
                z.close()
            assert ap.alive() and plant.alive() and proxy.alive(), ap.output + plant.output
    finally:
        gcs.close()
    st = _stats_line(proxy.output, "faultproxy: stats ")
    assert st["to_server"]["dropped"] > 0 and st["to_client"]["dropped"] > 0, st
    # 5 s at 100 Hz of state: the stream kept coming through the loss
    assert len(pts) > 300, len(pts)
    # A lost sensor step is one missing IMU sample of 2 ms; a lost answer keeps the previous
    # controls 2 ms longer (the plant holds the latest controls): at hover both perturb the
    # thrust by far less than the EKF's own noise, so the hold must be as good as without loss:
    # the drift from the settled hover stays within the estimator's stated accuracy, 0.1 m
    # horizontal and 0.15 m vertical (docs/estimation.md).
    dev = np.array(pts) - np.array(hold)
    horiz = float(np.hypot(dev[:, 0], dev[:, 1]).max())
    vert = float(np.abs(dev[:, 2]).max())
    rt_note = "real-time priority" if rt else "normal priority (SCHED_FIFO not permitted)"
    print(f"\nreal time, 5 % loss, {rt_note}: drift {horiz:.3f} m horizontal, {vert:.3f} m "
          f"vertical; proxy {st}")  # fmt: skip
    assert horiz < 0.1 and vert < 0.15, (horiz, vert)
    plant_stats = _stats_line(plant.output, "simplant: stats ")
    assert plant_stats["zero_input_steps"] == 0, "never 0.5 s without controls"
