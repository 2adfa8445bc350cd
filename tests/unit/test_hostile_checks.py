"""The pure checks behind the hostile-value refusals (docs/mavlink.md, "Hostile values and the
answers"): message intervals, library trajectories, offboard setpoint reasons, and the GCS
link's parser state between datagrams."""

from __future__ import annotations

import math
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.command_checks import interval_problem, trajectory_problem, trajectory_request
from autopilot.flight.offboard import ACC, POS, VEL, YAW_IGNORE, YAW_RATE_IGNORE, decode
from autopilot.mavlink.udp_server import UdpServerLink
from autopilot.trajectory import make_trajectory


@pytest.mark.parametrize("interval_us", [-1, 0, 2000, 100_000, 1e12])
def test_intervals_accepted(interval_us: float) -> None:
    assert interval_problem(interval_us) is None


@pytest.mark.parametrize(
    ("interval_us", "why"),
    [(math.nan, "nan"), (math.inf, "inf"), (-5, "-1 off"), (-1.5, "-1 off"), (1, "500 Hz"),
     (1999, "500 Hz")],
)  # fmt: skip
def test_intervals_refused_with_a_reason(interval_us: float, why: str) -> None:
    got = interval_problem(interval_us)
    assert got is not None and why in got


def _inside_100m(p) -> bool:
    return math.hypot(p[0], p[1]) <= 100.0 and p[2] <= 50.0


def _traj(p: list[float]):
    name, kw = trajectory_request(p)
    return make_trajectory(name, **kw)


def test_library_defaults_fly() -> None:
    for tid in range(5):
        assert trajectory_problem(_traj([tid, math.nan, math.nan, math.nan]), _inside_100m) is None


@pytest.mark.parametrize(
    ("p", "why"),
    [([1, 1.0, 1e4, 10.0], "m/s"),  # 10 km/s around a 1 m circle
     ([1, 200.0, 0.01, 60.0], "geofence"),  # a circle 400 m across
     ([2, 1.0, 0.5, 3600.0], None)],  # a helix for an hour: see below
)  # fmt: skip
def test_absurd_trajectories_refused(p: list[float], why: str | None) -> None:
    t = _traj(p)
    got = trajectory_problem(t, _inside_100m)
    if why is None:  # climbing for an hour leaves through the ceiling, if it climbs at all
        climbs = t.sample(3600.0).position_m[2] > 50.0
        assert (got is not None and "geofence" in got) == climbs, got
    else:
        assert got is not None and why in got, got


def test_a_long_blend_is_checked_at_its_end() -> None:
    """The arrival of a trajectory whose duration is past the hour sampled evenly."""

    class FarAtTheEnd:
        duration_s = 10_000.0

        def sample(self, t: float):
            return make_trajectory("hover", position_m=(0.0, 0.0, 0.0)).sample(0.0) if (
                t < self.duration_s) else make_trajectory(
                    "hover", position_m=(1e5, 0.0, 0.0)).sample(0.0)  # fmt: skip

    got = trajectory_problem(FarAtTheEnd(), _inside_100m)
    assert got is not None and "geofence" in got


def test_nonfinite_trajectory_sample_refused() -> None:
    class Broken:
        duration_s = 1.0

        def sample(self, t: float):
            r = make_trajectory("hover").sample(t)
            return type(r)(position_m=(math.nan, 0.0, 0.0)) if t > 0.5 else r

    got = trajectory_problem(Broken(), _inside_100m)
    assert got is not None and "not finite" in got


HERE = (0.0, 0.0, 1.5)


@pytest.mark.parametrize(
    ("mask", "pos", "vel", "acc", "why"),
    [(VEL | ACC, (math.nan, 0, 0), (0, 0, 0), (0, 0, 0), "non-finite position"),
     (POS | ACC, (0, 0, 0), (0, math.inf, 0), (0, 0, 0), "non-finite velocity"),
     (POS | VEL, (0, 0, 0), (0, 0, 0), (0, 0, -math.inf), "non-finite acceleration"),
     (VEL | ACC, (2e4, 0, 0), (0, 0, 0), (0, 0, 0), "position beyond"),
     (POS | ACC, (0, 0, 0), (99, 0, 0), (0, 0, 0), "velocity beyond")],
)  # fmt: skip
def test_setpoint_refusals_name_the_group(mask, pos, vel, acc, why: str) -> None:
    """Each group has its own reason, so the once-per-2-s STATUSTEXT tells each apart."""
    r = decode(mask | YAW_IGNORE | YAW_RATE_IGNORE, 1, pos, vel, acc, 0.0, 0.0, HERE, 0.0)
    assert isinstance(r, str) and r.startswith(why), r


def test_a_partial_frame_does_not_swallow_the_next_datagram() -> None:
    """UDP carries whole frames: a truncated one from one client must not eat the next
    datagram's frame (from anyone). Without the per-datagram parser reset this fails."""
    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        cmd = mavlink2.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)
        frame = cmd.pack(mav)
        a.sendto(frame[:15], link.local)  # a stranger's truncated frame
        time.sleep(0.05)
        b.sendto(frame, link.local)  # the ground station's command
        deadline = time.monotonic() + 2
        msgs: list = []
        while not msgs and time.monotonic() < deadline:
            msgs = link.recv_all()
            time.sleep(0.01)
        assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]
        assert msgs[0].command == 512 and link.bad_packets == 1
    finally:
        a.close()
        b.close()
        link.close()
