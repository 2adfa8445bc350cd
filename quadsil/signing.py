"""MAVLink 2 message signing, configured the same way on both ends of a link.

A key file holds the 32-byte secret, raw or as 64 hex characters, and must not be readable by
group or others (as ssh insists for its keys). With a key, outgoing frames are signed; incoming
frames must carry a valid signature with a timestamp newer than the last one seen on their
stream (pymavlink checks both: forged and replayed frames are rejected and counted), except
HEARTBEAT and RADIO_STATUS, which may stay unsigned, as in PX4.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from pathlib import Path

UNSIGNED_OK = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS
_EPOCH_2015 = 1420070400  # MAVLink signing timestamps: 10 us units since 2015-01-01


class SigningKeyError(ValueError):
    """The key file is missing, malformed or too open. str() names the file and the problem."""


def load_key(path: str | Path) -> bytes:
    p = Path(path)
    try:
        st = p.stat()
        raw = p.read_bytes()
    except OSError as e:
        raise SigningKeyError(f"{p}: cannot read the signing key: {e.strerror}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningKeyError(
            f"{p}: signing key is accessible by group/others (mode {stat.S_IMODE(st.st_mode):o});"
            " chmod 600 it"
        )
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(f"{p}: a signing key is 32 bytes, raw or as 64 hex characters")


def now_timestamp() -> int:
    return int((time.time() - _EPOCH_2015) * 1e5)


def apply(mav, key: bytes, link_id: int = 0, unsigned_ok: frozenset[int] = UNSIGNED_OK) -> None:
    """Sign everything `mav` (a pymavlink MAVLink object) sends; accept only signed frames
    (the message ids in `unsigned_ok` excepted: HEARTBEAT and RADIO_STATUS by default; the
    plant link, machine to machine, passes an empty set)."""
    s = mav.signing
    s.secret_key = key
    s.link_id = link_id & 0xFF
    s.timestamp = max(s.timestamp, now_timestamp())
    s.sign_outgoing = True
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in unsigned_ok


def resign(frames: bytes, mav) -> bytes:
    """Signed MAVLink 2 frames (one datagram) signed again with `mav`'s key, link id and next
    timestamps: a re-sent datagram that the receiver would otherwise drop as a replay.
    Signature = first 6 bytes of sha256(key + frame up to its CRC + link id + timestamp)."""
    s = mav.signing
    out = bytearray()
    i = 0
    while i < len(frames):
        end = i + 12 + frames[i + 1]  # header 10 + payload + CRC 2
        body = frames[i:end]
        stamp = bytes([s.link_id]) + s.timestamp.to_bytes(8, "little")[:6]
        s.timestamp += 1
        sig = hashlib.sha256(s.secret_key + body + stamp).digest()[:6]
        out += body + stamp + sig
        i = end + 13
    return bytes(out)


def counts(mav) -> dict[str, int]:
    """Signature statistics of one link: good, bad (forged or replayed), unsigned accepted,
    rejected."""
    s = mav.signing
    return {
        "good": s.goodsig_count,
        "bad": s.badsig_count,
        "unsigned_accepted": s.unsigned_count,
        "rejected": s.reject_count,
    }


def write_key(path: str | Path) -> bytes:
    """A new random key at `path`, mode 600 (for users and tests)."""
    key = os.urandom(32)
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    return key
