"""The real `simplant` and `autopilot` processes in lockstep, flown by a test ground station.

Issue 4's end-to-end check: arm, take off to 2 m, hold 10 s of simulated time, land, disarm;
LOCAL_POSITION_NED within 0.1 m of -2 m during the hold; ground truth (zenoh `state.truth`)
agreeing with the estimate; zenoh `state` at its configured rate.
"""

from __future__ import annotations

import math
import time

import pytest

from tests.conftest import free_tcp_port, free_udp_port
from tests.support.params import write_params
from tests.support.procs import Gcs, Proc, running, wait_for
from tests.support.zenoh_states import StateSubscriber

pytestmark = pytest.mark.e2e

MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LAND = 21
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_REQUEST_MESSAGE = 512
ARMED = 128


def _params(tmp_path, **flight) -> str:
    return write_params(tmp_path, {"flight": flight})


def test_takeoff_hold_land_in_lockstep(tmp_path) -> None:
    plant_port, gcs_port, z_port = free_udp_port(), free_udp_port(), free_tcp_port()
    plant = Proc(
        [
            "simplant",
            "--link",
            f"udpin:127.0.0.1:{plant_port}",
            "--scenario",
            "hover",
            "--seed",
            "3",
        ],
        "simplant",
    )
    ap = Proc(
        [
            "autopilot",
            "--plant", f"udpout:127.0.0.1:{plant_port}",
            "--gcs", f"udpout:127.0.0.1:{gcs_port}",
            "--api", "none",
            "--zenoh-listen", f"tcp/127.0.0.1:{z_port}",
            "--params", _params(tmp_path, takeoff_alt_m=2.0),
        ],
        "autopilot",
    )  # fmt: skip
    gcs = Gcs(gcs_port)
    with running(plant, ap):
        try:
            gcs.wait_heartbeat(30)
            z = StateSubscriber(z_port)
            try:
                _fly(gcs, z, ap, plant)
            finally:
                z.close()
        finally:
            gcs.close()
        assert ap.alive() and plant.alive(), ap.output + plant.output


def _fly(gcs: Gcs, z: StateSubscriber, ap: Proc, plant: Proc) -> None:
    # Arming waits for the estimator to converge (pre-arm check), as PX4's does.
    def try_arm():
        ack = gcs.command(MAV_CMD_COMPONENT_ARM_DISARM, 1)
        return ack.result == 0

    wait_for(try_arm, 90, "arming accepted", poll=0.2)  # the estimator's (simulated) time
    # Home is where the vehicle armed (PX4): altitudes are relative to it.
    gcs.command(MAV_CMD_REQUEST_MESSAGE, 242)
    home = gcs.recv("HOME_POSITION", 5)
    assert home is not None, "no HOME_POSITION"
    # NaN altitude: the takeoff-altitude parameter (2 m here) above the ground, as in PX4.
    ack = gcs.command(MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == 0, ack

    # The hold starts 1 s (simulated) after the reference has arrived at 2 m above home at
    # rest (POSITION_TARGET_LOCAL_NED is the reference the controller is given).
    # Simulated time decides; the wall clock only catches a simulation that stands still
    # (a loaded machine slows lockstep down, it does not stop it).
    hold: list[tuple[float, float]] = []
    t_hold0 = None
    t_last, moved_wall = -1.0, time.monotonic()
    while time.monotonic() - moved_wall < 30.0:
        m = gcs.recv(["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"], 5)
        assert m is not None, "telemetry stopped\n" + ap.output
        t = m.time_boot_ms / 1000.0
        if t > t_last:
            t_last, moved_wall = t, time.monotonic()
        if m.get_type() == "POSITION_TARGET_LOCAL_NED":
            arrived = abs(m.z - (home.z - 2.0)) < 1e-3 and abs(m.vz) < 1e-3
            if t_hold0 is None and arrived:
                t_hold0 = t + 1.0
            continue
        if t_hold0 is not None and t >= t_hold0:
            hold.append((t, m.z - home.z))
            if t - t_hold0 >= 10.0:
                break
    # The GCS streams run on the wall clock: in lockstep at ~10x a 30 Hz stream is ~3 samples
    # per simulated second, so the first sample may come a few tenths after t_hold0.
    assert hold and hold[-1][0] - t_hold0 >= 10.0 and hold[0][0] - t_hold0 < 1.0, (
        f"hold too short: {len(hold)} samples from {hold[0][0] if hold else None} s"
    )
    worst = max(abs(zz + 2.0) for _, zz in hold)
    assert worst < 0.1, f"altitude above home off by {worst:.3f} m during the hold"

    # Truth vs estimate over the hold (the EKF's stated accuracy: 0.1 m horizontal, 0.15 m
    # vertical at this noise, docs/estimation.md), and zenoh `state` at its 100 Hz rate of
    # the autopilot clock: in lockstep that is 100 samples per simulated second.
    samples = z.snapshot()
    assert samples, "no zenoh state received"
    with_truth = [d for _, d in samples if d.get("truth")]
    assert with_truth, "no truth in zenoh state"
    for d in with_truth[-200:]:
        est, tru = d["estimate"]["position_m"], d["truth"]["position_m"]
        assert math.hypot(est[0] - tru[0], est[1] - tru[1]) < 0.2, (est, tru)
        assert abs(est[2] - tru[2]) < 0.2, (est, tru)
    ts = [d["t_s"] for _, d in samples]
    span = ts[-1] - ts[0]
    rate = (len(ts) - 1) / span
    assert 80.0 < rate < 120.0, f"state at {rate:.1f} Hz of autopilot time"

    ack = gcs.command(MAV_CMD_NAV_LAND)
    assert ack.result == 0

    def disarmed():
        m = gcs.recv("HEARTBEAT", 2)
        return m is not None and not (m.base_mode & ARMED)

    wait_for(disarmed, 200, "disarm after landing", poll=0.0)  # ~6 s simulated; a slow lockstep
