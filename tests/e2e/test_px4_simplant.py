"""PX4 SITL flies the paper's quadrotor on simplant: ready, take off, go to, land (lockstep).

One stack (`groundstation.sitl_px4.Px4Sitl`: simplant --px4 + PX4 none_iris with
px4/quad_x.params) flies once per module; the tests check parts of that one flight against
simplant's truth (its --log CSV, stamped with the same clock PX4 runs on: HIL time_usec).

Tolerances: the issue's 0.5 m between PX4's estimate, simplant's truth and the target. The
estimate can be no better than its sensors (hover scenario: GPS 0.1 m / 0.15 m sigma, baro
0.005 hPa ~ 4 cm), so 0.5 m leaves room for EKF2's transients but not for a frame or sign
error (which would put it metres off, or the vehicle on its back). Attitude: a frame error
is >= 90 deg and a wrong mag model tens of degrees; the field's declination here differs from
PX4's WMM by 0.7 deg, so 5 deg max (3 deg RMS) is generous without hiding one.
"""

from __future__ import annotations

import csv
import math
import time

import pytest

from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig
from quadsil.frames import quat_ned_frd_from_internal
from tests.peers import INSTANCES, require_px4
from tests.px4_client import Px4Client, mavlink

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

INSTANCE = INSTANCES["px4_simplant"]
HOME = (47.397742, 8.545594, 488.0)  # the hover scenario's (PX4's default home)
TAKEOFF_ALT_M = 2.5  # PX4's MIS_TAKEOFF_ALT default
TARGET_NED = (2.0, 1.0, -2.5)
TOL_M = 0.5


def euler_from_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(w, x, y, z) NED->FRD -> (roll, pitch, yaw) rad, ZYX."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Truth:
    """simplant's --log CSV, looked up by PX4's clock (s)."""

    def __init__(self, path) -> None:
        with open(path) as f:
            self.rows = list(csv.DictReader(f))
        self.t0 = float(self.rows[0]["t_s"])
        self.dt = float(self.rows[1]["t_s"]) - self.t0

    def at(self, t_s: float) -> dict[str, float] | None:
        i = round((t_s - self.t0) / self.dt)
        if not 0 <= i < len(self.rows):
            return None
        return {k: float(v) for k, v in self.rows[i].items()}

    @staticmethod
    def ned(r: dict[str, float]) -> tuple[float, float, float]:
        return (r["y_m"], r["x_m"], -r["z_m"])

    @staticmethod
    def euler_ned(r: dict[str, float]) -> tuple[float, float, float]:
        return euler_from_quat(quat_ned_frd_from_internal((r["phi_rad"], r["theta_rad"],
                                                           r["psi_rad"])))  # fmt: skip


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    peers = require_px4()
    log_dir = tmp_path_factory.mktemp("px4_simplant")
    cfg = Px4SitlConfig(instance=INSTANCE, log_dir=log_dir, peers=peers, speed_factor="max", seed=1)
    rec: dict = {"pos": [], "att": []}
    t_wall = time.monotonic()
    with Px4Sitl(cfg) as sitl:
        rec["ready_wall_s"] = sitl.wait_ready(60.0)
        c = Px4Client(cfg.api_url)

        def keep(msg):
            if msg.get_type() == "LOCAL_POSITION_NED":
                rec["pos"].append((msg.time_boot_ms * 1e-3, (msg.x, msg.y, msg.z)))
            elif msg.get_type() == "ATTITUDE":
                rec["att"].append((msg.time_boot_ms * 1e-3, (msg.roll, msg.pitch, msg.yaw)))

        c.on_message = keep
        try:
            c.wait(lambda: c.sysid, 20, "PX4's heartbeat on its API link")
            c.wait(lambda: c.acks.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == 0, 30,
                   "arming in TAKEOFF", every=lambda: (c.set_mode("TAKEOFF"), c.arm()),
                   every_s=2.0)  # fmt: skip
            rec["t_armed"] = rec["pos"][-1][0]
            c.wait(lambda: c.mode_is("TAKEOFF"), 20, "PX4 in TAKEOFF")
            c.wait(lambda: c.mode_is("LOITER"), 60, "take-off done (PX4 switches to Hold)")
            t_up = rec["pos"][-1][0]
            c.wait(lambda: rec["pos"][-1][0] > t_up + 3.0, 30, "3 s hold after take-off")
            rec["takeoff"] = rec["pos"][-1]
            c.reposition_ned(TARGET_NED[0], TARGET_NED[1], -TARGET_NED[2], HOME)

            def near_target():
                p = c.ned()
                return p and math.dist(p, TARGET_NED) < 0.3

            c.wait(near_target, 60, f"PX4's estimate within 0.3 m of {TARGET_NED}")
            t_arrive = rec["pos"][-1][0]
            c.wait(lambda: rec["pos"][-1][0] > t_arrive + 3.0, 30, "3 s hold at the target")
            rec["at_target"] = rec["pos"][-1]
            c.set_mode("LAND")
            c.wait(lambda: not c.armed, 90, "landing and auto-disarm")
            rec["landed"] = rec["pos"][-1]
            rec["texts"] = list(c.texts)
        finally:
            c.close()
    rec["flight_wall_s"] = time.monotonic() - t_wall
    rec["truth"] = Truth(log_dir / "plant.csv")
    rec["plant_log"] = (log_dir / "simplant.log").read_text()
    return rec


def _check_point(rec, key: str, target: tuple[float, float, float]) -> None:
    t, est = rec[key]
    truth = Truth.ned(rec["truth"].at(t))
    print(f"{key} at t = {t:.2f} s: PX4 {tuple(round(v, 3) for v in est)}, "
          f"simplant {tuple(round(v, 3) for v in truth)}, target {target}")  # fmt: skip
    assert math.dist(est, truth) < TOL_M, "PX4's estimate vs simplant's truth"
    assert math.dist(truth, target) < TOL_M, "simplant's truth vs the target"
    assert math.dist(est, target) < TOL_M, "PX4's estimate vs the target"


def test_px4_reaches_ready_for_takeoff_on_simplants_sensors(flight):
    print(f"PX4 ready for takeoff {flight['ready_wall_s']:.1f} s (wall) after start; "
          f"whole flight {flight['flight_wall_s']:.1f} s")  # fmt: skip
    assert flight["ready_wall_s"] < 60.0
    stats = flight["plant_log"].rsplit("simplant: stats ", 1)[1]
    assert '"rejected_motor_commands": 0' in stats and '"malformed": 0' in stats


def test_takeoff_goto_land_within_half_a_metre(flight):
    _check_point(flight, "takeoff", (0.0, 0.0, -TAKEOFF_ALT_M))
    _check_point(flight, "at_target", TARGET_NED)
    t, _ = flight["landed"]
    _check_point(flight, "landed", (TARGET_NED[0], TARGET_NED[1], 0.0))
    assert flight["truth"].at(t)["z_m"] == 0.0  # on simplant's ground, at rest


def test_ekf2_attitude_and_position_agree_with_truth(flight):
    truth = flight["truth"]
    pos_err, att_err = [], []
    at_rest = []
    t_armed = flight["t_armed"]  # before: at rest on the ground
    for t, est in flight["pos"]:
        r = truth.at(t)
        if r is not None:
            pos_err.append(math.dist(est, Truth.ned(r)))
            if t < t_armed:
                at_rest.append(pos_err[-1])
    for t, est in flight["att"]:
        r = truth.at(t)
        if r is not None:
            tr = Truth.euler_ned(r)
            att_err.append(max(abs(wrap(a - b)) for a, b in zip(est, tr, strict=True)))
    assert len(pos_err) > 100 and len(att_err) > 100

    def rms(v):
        return math.sqrt(sum(x * x for x in v) / len(v))

    deg = math.degrees
    if at_rest:
        print(f"EKF2 position offset at rest before take-off: {rms(at_rest):.3f} m RMS")
    print(
        f"EKF2 vs truth over the flight: position RMS {rms(pos_err):.3f} m, max "
        f"{max(pos_err):.3f} m ({len(pos_err)} samples); attitude (worst axis) RMS "
        f"{deg(rms(att_err)):.2f} deg, max {deg(max(att_err)):.2f} deg ({len(att_err)})"
    )
    # the estimate's local origin is one noisy GPS fix (0.1 m / 0.15 m sigma): a constant
    # offset of up to ~0.3 m stays (seed 1: 0.2-0.3 m); take-off and touchdown add a little
    assert rms(pos_err) < 0.35 and max(pos_err) < TOL_M
    assert deg(rms(att_err)) < 3.0 and deg(max(att_err)) < 5.0
