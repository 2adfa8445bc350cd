"""quadsil.hilcodec against pymavlink: the same bytes out, the same fields in, and every frame
it should not take (bad CRC, signed, MAVLink 1, other id, wrong length) left to pymavlink."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mavlink.udp_server import UdpServerLink
from quadsil import hilcodec
from simplant.hil import DatagramParser
from tests.conftest import free_udp_port

CODECS = list(hilcodec.BY_ID.values())
FMT_RANGES = {  # struct code -> a random value of that type
    "Q": lambda r: r.randrange(0, 2**64),
    "I": lambda r: r.randrange(0, 2**32),
    "i": lambda r: r.randrange(-(2**31), 2**31),
    "H": lambda r: r.randrange(0, 2**16),
    "h": lambda r: r.randrange(-(2**15), 2**15),
    "B": lambda r: r.randrange(0, 256),
    "b": lambda r: r.randrange(-128, 128),
    "f": lambda r: float(mavlink_f32(r.uniform(-1e3, 1e3))),
}


def mavlink_f32(x: float) -> float:
    import struct

    return struct.unpack("<f", struct.pack("<f", x))[0]


def wire_codes(codec: hilcodec.MessageCodec) -> list[str]:
    """One struct code per flat wire value ('16f' -> 16 x 'f')."""
    out, num = [], ""
    for ch in codec.payload.format.lstrip("<"):
        if ch.isdigit():
            num += ch
            continue
        out += [ch] * int(num or 1)
        num = ""
    return out


def random_wire(codec: hilcodec.MessageCodec, r: random.Random, zero_tail: int = 0) -> list:
    vals = [FMT_RANGES[c](r) for c in wire_codes(codec)]
    for i in range(1, zero_tail + 1):  # trailing zeros: MAVLink 2 truncates them on the wire
        vals[-i] = 0.0 if isinstance(vals[-i], float) else 0
    return vals


def reference_frame(codec, wire_values, seq=7, sysid=3, compid=25, signing_key=None) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    if signing_key is not None:
        mav.signing.secret_key = signing_key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = 1
    return bytes(codec.cls(*codec.fields_from_wire(wire_values)).pack(mav))


def pymavlink_parse(frame: bytes):
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    msgs = p.parse_buffer(frame) or []
    assert len(msgs) == 1
    return msgs[0]


def same_value(a, b) -> bool:
    if isinstance(a, list):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


@pytest.mark.parametrize("codec", CODECS, ids=lambda c: c.name)
@pytest.mark.parametrize("zero_tail", [0, 1, 3])
def test_pack_is_byte_identical_to_pymavlink(codec, zero_tail) -> None:
    r = random.Random(codec.msgid * 10 + zero_tail)
    for _ in range(50):
        vals = random_wire(codec, r, zero_tail)
        seq, sysid, compid = r.randrange(256), r.randrange(1, 255), r.randrange(256)
        got = codec.pack(seq, sysid, compid, *vals)
        assert got == reference_frame(codec, vals, seq, sysid, compid)


@pytest.mark.parametrize("codec", CODECS, ids=lambda c: c.name)
def test_all_zero_payload_keeps_one_byte_as_pymavlink(codec) -> None:
    vals = [0.0 if c == "f" else 0 for c in wire_codes(codec)]
    got = codec.pack(0, 1, 1, *vals)
    assert got == reference_frame(codec, vals, 0, 1, 1)
    assert got[1] == 1  # payload length on the wire


@pytest.mark.parametrize("codec", CODECS, ids=lambda c: c.name)
def test_decoded_fields_and_accessors_match_pymavlink(codec) -> None:
    r = random.Random(codec.msgid)
    for zero_tail in (0, 2, 5):
        vals = random_wire(codec, r, zero_tail)
        frame = reference_frame(codec, vals, seq=200, sysid=9, compid=42)
        ref = pymavlink_parse(frame)
        got = codec.message(frame)
        assert got is not None
        assert got.get_type() == ref.get_type() == codec.name
        assert got.get_msgId() == ref.get_msgId() == codec.msgid
        assert (got.get_srcSystem(), got.get_srcComponent(), got.get_seq()) == (9, 42, 200)
        for name in codec.cls.fieldnames:
            assert same_value(getattr(got, name), getattr(ref, name)), name
        d, ref_d = got.to_dict(), ref.to_dict()
        assert d.keys() == ref_d.keys()
        assert all(same_value(d[k], v) for k, v in ref_d.items())


def test_rejects_what_it_must_leave_to_pymavlink() -> None:
    codec = hilcodec.HIL_SENSOR
    vals = random_wire(codec, random.Random(1))
    frame = codec.pack(1, 1, 1, *vals)
    assert codec.unpack(frame) is not None
    bad_crc = bytearray(frame)
    bad_crc[12] ^= 0x01
    assert codec.unpack(bytes(bad_crc)) is None
    assert codec.unpack(frame[:-1]) is None  # truncated
    assert codec.unpack(frame + b"\0") is None  # length disagrees with the header
    assert hilcodec.HIL_GPS.unpack(frame) is None  # another message's id
    signed = reference_frame(codec, vals, signing_key=bytes(range(32)))
    assert signed[2] & hilcodec.IFLAG_SIGNED
    assert codec.unpack(signed) is None
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    v1_frame = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(v1, True))
    assert hilcodec.split_frames(v1_frame) == [(0, v1_frame)]
    assert codec.unpack(v1_frame) is None
    # decode_fast is all or nothing: one frame it cannot take sends the datagram to pymavlink
    frames_ = [(codec.msgid, frame), (codec.msgid, bytes(bad_crc))]
    assert hilcodec.decode_fast(frames_, hilcodec.BY_ID) is None
    assert len(hilcodec.decode_fast(frames_[:1], hilcodec.BY_ID)) == 1


def _server_link() -> UdpServerLink:
    link = UdpServerLink(f"udpout:127.0.0.1:{free_udp_port()}", 1, 1, "plant")
    link.wanted = {hilcodec.HIL_SENSOR.msgid, hilcodec.HIL_GPS.msgid}
    link.fast = hilcodec.BY_ID
    return link


def test_autopilot_plant_link_fast_path_same_messages_and_counts_bad_frames() -> None:
    r = random.Random(5)
    sensor = reference_frame(hilcodec.HIL_SENSOR, random_wire(hilcodec.HIL_SENSOR, r))
    odom = reference_frame(hilcodec.ODOMETRY, random_wire(hilcodec.ODOMETRY, r))
    link = _server_link()
    try:
        got = link.parse_datagram(odom + sensor, ("127.0.0.1", 9))
        assert [m.get_type() for m in got] == ["HIL_SENSOR"]  # ODOMETRY not wanted: skipped
        assert got[0]._quadsil_addr == ("127.0.0.1", 9)
        ref = pymavlink_parse(sensor)
        assert all(getattr(got[0], n) == getattr(ref, n) for n in ref.get_fieldnames())
        assert link.decode_latest(hilcodec.ODOMETRY.msgid).get_type() == "ODOMETRY"
        bad = bytearray(sensor)
        bad[-1] ^= 0xFF
        assert link.parse_datagram(bytes(bad), ("127.0.0.1", 9)) == []
        assert link.bad_packets == 1  # pymavlink saw it and counted it
        assert link.received == 1
    finally:
        link.close()


def test_autopilot_send_fast_is_pymavlinks_frame_with_the_links_sequence() -> None:
    link = _server_link()
    sent: list[bytes] = []
    link.mav.file = type("W", (), {"write": lambda self, b: sent.append(bytes(b))})()
    try:
        controls = [0.5, -0.25, 0.125, 0.0] + [0.0] * 12
        for _ in range(2):
            link.send_fast(hilcodec.HIL_ACTUATOR_CONTROLS, 4000, 1, *controls, 128)
        ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        expect = [
            bytes(ref.hil_actuator_controls_encode(4000, controls, 128, 1).pack(ref)),
        ]
        ref.seq = 1
        expect.append(bytes(ref.hil_actuator_controls_encode(4000, controls, 128, 1).pack(ref)))
        assert sent == expect
        assert link.mav.seq == 2
    finally:
        link.close()


def test_plant_parser_fast_path_and_malformed_counted() -> None:
    vals = [4000, 1, 0.5, 0.0, 0.0, 0.0] + [0.0] * 12 + [128]
    frame = reference_frame(hilcodec.HIL_ACTUATOR_CONTROLS, vals)
    p = DatagramParser()
    (m,) = p.parse(frame)
    assert (m.time_usec, m.controls[0], m.mode, m.flags) == (4000, 0.5, 128, 1)
    bad = bytearray(frame)
    bad[11] ^= 0x10
    assert p.parse(bytes(bad)) == []
    assert p.malformed == 1
