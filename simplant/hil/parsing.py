"""Parsing of what the peer sends: MAVLink frames out of datagrams (UDP) or a byte stream.

On a datagram link each datagram is parsed on its own; on a stream link (TCP, serial) the
bytes of a frame split across reads are kept until the rest arrives.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadsil import hilcodec

MSG_ACTUATORS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_FAST_DECODE = {MSG_ACTUATORS: hilcodec.HIL_ACTUATOR_CONTROLS}


class DatagramParser:
    """Parses what one read returned; every whole frame in it, or a count of what was wrong.

    Datagrams (`stream` False): each is parsed on its own (a truncated frame is dropped with
    its datagram, so it can never swallow the next, good datagram). Stream (`stream` True, set
    by the server for TCP/serial links): an incomplete frame at the end of a read is kept and
    completed by the next reads. Bad CRC, bad prefix, truncation, unknown ids and anything
    pymavlink raises are counted as malformed, never raised.
    """

    def __init__(self, stream: bool = False) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.malformed = 0
        self.stream = stream

    def reset(self) -> None:
        """Forget a partial frame (the stream was cut: a new peer starts afresh)."""
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def parse(self, data: bytes) -> list[Any]:
        mav = self.mav
        # HIL_ACTUATOR_CONTROLS by struct; the rest (and a stream's partial frame) pymavlink
        if not mav.signing.secret_key and not (self.stream and mav.buf_len()):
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
            if self.stream:
                self.reset()
        if mav.buf_len() and not self.stream:  # an incomplete frame at the datagram's end
            self.malformed += 1
            self.reset()
        good = []
        for m in msgs:
            if m._type == "BAD_DATA" or isinstance(m, mavlink.MAVLink_unknown):
                self.malformed += 1
            else:
                good.append(m)
        return good
