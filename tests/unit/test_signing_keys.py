"""Signing keys: format and permissions checked, with the file named in every error."""

from __future__ import annotations

import pytest

from quadsil import signing


def test_raw_and_hex_keys_load(tmp_path) -> None:
    key = signing.write_key(tmp_path / "raw")
    assert signing.load_key(tmp_path / "raw") == key
    hexed = tmp_path / "hex"
    hexed.write_text(key.hex() + "\n")
    hexed.chmod(0o600)
    assert signing.load_key(hexed) == key


@pytest.mark.parametrize(
    ("content", "mode", "why"),
    [(bytes(range(32)), 0o640, "group/others"), (b"short", 0o600, "32 bytes"),
     (b"zz" * 32, 0o600, "32 bytes")],
    ids=["readable-by-others", "short", "not-hex"],  # stable ids: pytest-xdist workers agree
)  # fmt: skip
def test_bad_keys_are_refused_with_the_file_and_the_reason(tmp_path, content, mode, why) -> None:
    p = tmp_path / "k"
    p.write_bytes(content)
    p.chmod(mode)
    with pytest.raises(signing.SigningKeyError, match=why) as e:
        signing.load_key(p)
    assert str(p) in str(e.value)


def test_a_missing_key_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(signing.SigningKeyError, match="cannot read"):
        signing.load_key(tmp_path / "nope")


def test_resign_is_pymavlinks_signature_at_the_next_timestamps() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    def pack_two(mav) -> bytes:
        return b"".join(
            bytes(m.pack(mav))
            for m in (
                mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3),
                mavlink2.MAVLink_system_time_message(123, 456),
            )
        )

    key = bytes(range(32))
    a = mavlink2.MAVLink(None, srcSystem=1, srcComponent=25)
    signing.apply(a, key, link_id=3)
    frames = pack_two(a)
    # pymavlink packing the same frames (same seq) at the timestamps resign will use next
    b = mavlink2.MAVLink(None, srcSystem=1, srcComponent=25)
    signing.apply(b, key, link_id=3)
    b.signing.timestamp = a.signing.timestamp
    expect = pack_two(b)
    again = signing.resign(frames, a)
    assert again == expect and again != frames
    assert a.signing.timestamp == b.signing.timestamp  # one timestamp per frame
    # a receiver that saw the originals accepts the re-signed copies, refuses a replay
    r = mavlink2.MAVLink(None)
    r.robust_parsing = True
    signing.apply(r, key, unsigned_ok=frozenset())
    assert [m.get_type() for m in r.parse_buffer(frames)] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert [m.get_type() for m in r.parse_buffer(again)] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert r.signing.goodsig_count == 4 and r.signing.badsig_count == 0
    assert [m.get_type() for m in r.parse_buffer(frames)] == ["BAD_DATA", "BAD_DATA"]
