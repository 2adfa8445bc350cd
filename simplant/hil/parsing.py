"""Parsing of what the peer sends: MAVLink frames out of each received datagram."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadsil import hilcodec

MSG_ACTUATORS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_FAST_DECODE = {MSG_ACTUATORS: hilcodec.HIL_ACTUATOR_CONTROLS}


class DatagramParser:
    """Parses one UDP datagram at a time; every frame in it, or a count of what was wrong.

    A datagram is parsed on its own (a truncated frame is dropped with its datagram, so it can
    never swallow the next, good datagram). Bad CRC, bad prefix, truncation, unknown ids and
    anything pymavlink raises are counted as malformed, never raised.
    """

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.malformed = 0

    def parse(self, data: bytes) -> list[Any]:
        mav = self.mav
        if not mav.signing.secret_key:  # HIL_ACTUATOR_CONTROLS by struct; the rest pymavlink
            frames_ = hilcodec.split_frames(data)
            if frames_ is not None:
                msgs = hilcodec.decode_fast(frames_, _FAST_DECODE)
                if msgs is not None:
                    return msgs
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:
            msgs = []
            self.malformed += 1
        if mav.buf_len():  # an incomplete frame left at the datagram's end
            self.malformed += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        good = []
        for m in msgs:
            if m._type == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                self.malformed += 1
            else:
                good.append(m)
        return good
