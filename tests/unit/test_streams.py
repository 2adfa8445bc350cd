"""Ground-station streams: built from a snapshot, robust to absurd values, rates settable."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink import streams
from autopilot.mavlink.gcs import GcsEndpoint
from autopilot.mavlink.udp_server import UdpServerLink
from autopilot.types import Reference, VehicleState
from quadsil.frames import GeoOrigin

HOME = streams.Home((0, 0, 0), 0.0, 47.397742, 8.545594, 488.0)


def _snap(z_m: float = 2.0) -> streams.Snapshot:
    return streams.Snapshot(
        time_boot_ms=1234, time_usec=1_234_000, armed=True, mode="AUTO.LOITER", landed_state=2,
        state=VehicleState(position_m=(1.0, 2.0, z_m), euler_rad=(0.1, -0.2, 1.0)),
        estimate_ok=True, origin=GeoOrigin(), home=HOME,
        reference=Reference(position_m=(1.0, 2.0, 2.0)),
    )  # fmt: skip


class _Capture:
    def __init__(self) -> None:
        self.msgs: list = []
        self.rx = mavlink2.MAVLink(None)

    def write(self, data: bytes) -> None:
        self.msgs += self.rx.parse_buffer(data) or []


def test_global_position_is_consistent_with_local() -> None:
    cap = _Capture()
    mav = mavlink2.MAVLink(cap, srcSystem=1, srcComponent=1)
    streams.global_position_int(mav, _snap())
    streams.local_position_ned(mav, _snap())
    g, loc = cap.msgs
    # ENU (1, 2, 2) is NED (2, 1, -2): 2 m north, 1 m east, 2 m up
    back = GeoOrigin().geodetic_to_ned(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
    assert back == pytest.approx((loc.x, loc.y, loc.z), abs=0.02)
    assert (loc.x, loc.y, loc.z) == pytest.approx((2.0, 1.0, -2.0))
    assert g.relative_alt == 2000


def test_an_absurd_altitude_costs_a_message_not_the_autopilot() -> None:
    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    try:
        ep = GcsEndpoint(link)
        from autopilot.mavlink.gcs import Identity

        ep.streams(1.0, Identity(True, "AUTO.LOITER"), _snap(z_m=-1e12))
        ep.streams(1.0, Identity(True, "AUTO.LOITER"), _snap(z_m=float("nan")))
    finally:
        link.close()


def test_a_taken_well_known_port_falls_back_to_any_port() -> None:
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        link = UdpServerLink("udpout:127.0.0.1:14550", 1, 1, "gcs", bind=("127.0.0.1", port))
        assert link.local[1] not in (0, port)
        link.close()
        with pytest.raises(OSError, match="cannot bind"):
            UdpServerLink(f"udpin:127.0.0.1:{port}", 1, 1, "gcs")
    finally:
        holder.close()


def test_set_message_interval_changes_and_restores_the_rate() -> None:
    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    try:
        ep = GcsEndpoint(link)
        mid = streams.MSG_IDS["ATTITUDE"]
        assert ep.set_interval(mid, 200_000)
        assert ep.rates["ATTITUDE"].period == pytest.approx(0.2)
        assert ep.set_interval(mid, -1) and ep.rates["ATTITUDE"].period == float("inf")
        assert ep.set_interval(mid, 0)
        assert ep.rates["ATTITUDE"].period == pytest.approx(1 / streams.STREAMS["ATTITUDE"][0])
        assert not ep.set_interval(streams.MSG_IDS["HEARTBEAT"], 100_000)  # fixed, as PX4
        assert not ep.set_interval(99999, 100_000)
    finally:
        link.close()


def test_a_snapshot_function_is_called_only_when_a_stream_is_due() -> None:
    import functools

    from autopilot.mavlink.gcs import Identity

    link = UdpServerLink("udpin:127.0.0.1:0", 1, 1, "t")
    try:
        ep = GcsEndpoint(link)
        calls = []

        def snap() -> streams.Snapshot:
            calls.append(1)
            return _snap()

        ident = Identity(True, "AUTO.LOITER")
        ep.streams(1.0, ident, functools.cache(snap))  # the first pass: every stream is due
        assert calls == [1]  # once for all the streams of the pass
        ep.streams(1.0005, ident, functools.cache(snap))  # 0.5 ms later: none is due
        assert calls == [1]
        ep.streams(3.0, ident, functools.cache(snap))
        assert calls == [1, 1]
    finally:
        link.close()


def test_prearm_bit_waits_for_the_settled_height_as_arming_does() -> None:
    """MAVSDK's is_armable reads SYS_STATUS's PREARM_CHECK bit: it must not say armable while
    arming would still be refused ("height estimate not stable")."""
    import dataclasses

    def prearm_bit(**kw) -> bool:
        cap = _Capture()
        mav = mavlink2.MAVLink(cap, srcSystem=1, srcComponent=1)
        snap = dataclasses.replace(_snap(), armed=False, landed_state=1, sensors_ok=True, **kw)
        streams.sys_status(mav, snap)
        return bool(cap.msgs[0].onboard_control_sensors_health & streams.PREARM_CHECK)

    assert prearm_bit(prearm_ok=True)
    assert not prearm_bit(prearm_ok=False)  # healthy estimate, height still settling
    assert not prearm_bit(estimate_ok=False, prearm_ok=True)
