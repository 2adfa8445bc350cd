"""Fuzz every port of a hovering vehicle: the plant's, the autopilot's GCS port and API port.

The vehicle (lockstep, hover scenario, EKF) takes off to 2 m through a test ground station;
then at least 100 000 frames go to each port, at a bounded rate, from one socket per port:

- random bytes, truncated frames, frames with a bad CRC, frames with an unknown message id,
  oversize frames (a length field past the message, or datagrams of up to 60 kB);
- valid frames (right CRC) with mutated fields: every message of the common dialect with
  random values (NaN, inf, extremes, random bytes in strings) and, where the message has one,
  a `target_system` that is not this vehicle; plus read-only requests to this vehicle
  (PARAM_REQUEST_READ of random ids, COMMAND_LONG with unknown command ids).

None of this may move the vehicle or stop a process: afterwards it still hovers within 0.2 m
of where it was (truth from zenoh `quadsil/1/state`) and every process is alive. The plant port
gets only malformed frames here; valid frames from a stranger there are the next test.
"""

from __future__ import annotations

import os
import random
import socket
import struct
import time

os.environ["MAVLINK20"] = "1"

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav2

from tests.conftest import free_tcp_port, free_udp_port
from tests.e2e.test_faults import _stats_line, arm_and_take_off, hover_params
from tests.support.procs import Gcs, Proc, running
from tests.support.zenoh_states import StateSubscriber

pytestmark = pytest.mark.e2e

FRAMES_PER_PORT = 100_000
RATE_FRAMES_PER_S = 8_000  # per port: bounded, so the test costs ~13 s of fuzzing
FUZZ_DEADLINE_S = 90.0
VEHICLE_SYSID = 1
HOVER_BOUND_M = 0.2

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1), "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1),
    "uint8_t_mavlink_version": (0, 255),
}  # fmt: skip
_FLOATS = (float("nan"), float("inf"), float("-inf"), 0.0, -0.0, 1e38, -1e38, 1e-38)
KNOWN_IDS = set(mav2.mavlink_map)
KNOWN_COMMANDS = set(mav2.enums["MAV_CMD"])


def _value(rng: random.Random, ftype: str, length: int):
    if ftype == "char":
        return rng.randbytes(rng.randrange(length + 1))
    one = _float if ftype in ("float", "double") else _int
    if length:
        return [one(rng, ftype) for _ in range(length)]
    return one(rng, ftype)


def _float(rng: random.Random, _ftype: str) -> float:
    r = rng.random()
    if r < 0.3:
        return rng.choice(_FLOATS)
    return rng.uniform(-1e6, 1e6) if r < 0.8 else rng.uniform(-10, 10)


def _int(rng: random.Random, ftype: str) -> int:
    lo, hi = _INT_RANGES[ftype]
    if rng.random() < 0.2:
        return rng.choice((lo, hi, 0))
    # every span is a power of two: getrandbits is uniform over it (and ~10x randint's speed)
    return lo + rng.getrandbits((hi - lo).bit_length())


class FrameFactory:
    """Valid MAVLink 2 frames with mutated fields, and broken variants of them."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.mav = mav2.MAVLink(None, srcSystem=200, srcComponent=42)
        self.classes = sorted(mav2.mavlink_map.values(), key=lambda c: c.id)
        # per class: (name, type, array length) of each constructor argument, once
        self.fields = {
            c: [
                (n, t, dict(zip(c.ordered_fieldnames, c.array_lengths, strict=True))[n])
                for n, t in zip(c.fieldnames, c.fieldtypes, strict=True)
            ]
            for c in self.classes
        }

    def valid(self) -> bytes:
        """A valid frame of a random message, random fields, never addressed to us."""
        rng = self.rng
        for _ in range(20):
            cls = rng.choice(self.classes)
            args = []
            for name, ftype, length in self.fields[cls]:
                if name == "target_system":
                    args.append(rng.randint(2, 255))  # not us, not broadcast (0)
                else:
                    args.append(_value(rng, ftype, length))
            self.mav.srcSystem, self.mav.srcComponent = rng.randint(2, 255), rng.randrange(256)
            try:
                return cls(*args).pack(self.mav)
            except (struct.error, TypeError, ValueError, OverflowError):
                continue
        return self.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(self.mav)

    def request_to_us(self) -> bytes:
        """A read-only request addressed to the vehicle: must be answered or refused, no more."""
        rng = self.rng
        if rng.random() < 0.5:
            pid = bytes(rng.randrange(33, 127) for _ in range(rng.randint(1, 16)))
            m = self.mav.param_request_read_encode(VEHICLE_SYSID, 1, pid, rng.randint(-1, 5000))
        else:
            cmd = rng.choice(
                [c for c in (rng.randrange(65536),) if c not in KNOWN_COMMANDS] or [65000]
            )
            p = [_float(rng, "float") for _ in range(7)]
            m = self.mav.command_long_encode(VEHICLE_SYSID, 1, cmd, 0, *p)
        return m.pack(self.mav)

    def broken(self, crc_ok: bool = True) -> bytes:
        """A broken frame; `crc_ok=False`: even an oversize one has a wrong CRC (an oversize
        frame with a right CRC is a valid frame of a newer dialect, MAVLink 2's extensions)."""
        rng = self.rng
        kind = rng.randrange(5)
        if kind == 0:  # random bytes, sometimes starting like a frame
            data = rng.randbytes(rng.randint(1, 280))
            return (b"\xfd" + data) if rng.random() < 0.5 else data
        frame = bytearray(self.valid())
        if kind == 1:  # truncated
            return bytes(frame[: rng.randrange(1, len(frame))])
        if kind == 2:  # bad CRC (or a flipped byte anywhere after the start byte)
            i = rng.randrange(1, len(frame))
            frame[i] ^= 1 << rng.randrange(8)
            return bytes(frame)
        if kind == 3:  # unknown message id, CRC over it as if it were known
            msgid = rng.randrange(1 << 24)
            while msgid in KNOWN_IDS:
                msgid = rng.randrange(1 << 24)
            frame[7:10] = msgid.to_bytes(3, "little")
            crc = mav2.x25crc(bytes(frame[1:-2]))
            crc.accumulate(bytes([rng.randrange(256)]))
            frame[-2:] = struct.pack("<H", crc.crc)
            return bytes(frame)
        # oversize: the length field says more than the message holds, CRC made right
        if frame[1] >= 255:
            return bytes(frame[:-1])  # already as long as a frame gets: truncate it instead
        extra = rng.randbytes(rng.randint(1, 255 - frame[1]))
        payload = bytes(frame[10:-2]) + extra
        head = bytearray(frame[:10])
        head[1] = len(payload)
        crc = mav2.x25crc(bytes(head[1:]) + payload)
        crc.accumulate(bytes([mav2.mavlink_map[int.from_bytes(head[7:10], "little")].crc_extra]))
        return bytes(head) + payload + struct.pack("<H", crc.crc ^ (0 if crc_ok else 0x5A5A))


class Fuzzer:
    """Sends datagrams of 1-4 frames to one port from one socket, counting frames."""

    def __init__(self, port: int, factory: FrameFactory, valid_share: float) -> None:
        self.dest = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.f = factory
        self.valid_share = valid_share
        self.crc_ok = valid_share > 0  # no valid frame at all when no valid share
        self.frames = self.datagrams = self.send_errors = 0
        self.by_kind = {"broken": 0, "valid": 0, "request": 0, "huge": 0}

    def _frame(self) -> bytes:
        r = self.f.rng.random()
        if r < self.valid_share * 0.95:
            self.by_kind["valid"] += 1
            return self.f.valid()
        if r < self.valid_share:
            self.by_kind["request"] += 1
            return self.f.request_to_us()
        self.by_kind["broken"] += 1
        return self.f.broken(self.crc_ok)

    def send_one(self) -> None:
        rng = self.f.rng
        if rng.random() < 0.001:  # an oversize datagram of random bytes, one frame's worth
            self.by_kind["huge"] += 1
            data, n = rng.randbytes(rng.randint(2_000, 60_000)), 1
        else:
            n = rng.randint(1, 4)
            data = b"".join(self._frame() for _ in range(n))
        try:
            self.sock.sendto(data, self.dest)
        except OSError:
            self.send_errors += 1  # a full buffer: not counted as sent
            return
        self.frames += n
        self.datagrams += 1
        self._drain()

    def _drain(self) -> None:
        # the GCS/API links answer us (streams to a recent peer): read and discard
        for _ in range(64):
            try:
                self.sock.recv(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return
            except OSError:
                return

    def close(self) -> None:
        self.sock.close()


def _fuzz(fuzzers: list[Fuzzer], per_port: int, rate: float, deadline_s: float) -> float:
    """Send until each fuzzer has sent `per_port` frames, at most `rate` frames/s per port."""
    t0 = time.monotonic()
    while any(f.frames < per_port for f in fuzzers):
        elapsed = time.monotonic() - t0
        assert elapsed < deadline_s, [f.frames for f in fuzzers]
        for f in fuzzers:
            # paced: never ahead of rate * elapsed
            while f.frames < min(per_port, rate * elapsed + 4):
                f.send_one()
        time.sleep(0.002)
    return time.monotonic() - t0


def _hover_deviation(z: StateSubscriber, since: float, at: list[float]) -> tuple[float, int]:
    pts = np.array(z.truth_since(since))
    assert len(pts), "no truth samples"
    return float(np.linalg.norm(pts - np.array(at), axis=1).max()), len(pts)


def _vehicle(tmp_path):
    plant_port, gcs_port, z_port = free_udp_port(), free_udp_port(), free_tcp_port()
    gcs_bind, api_bind, api_port = free_udp_port(), free_udp_port(), free_udp_port()
    # Paced at 2x real time: the hover is held for the fuzz's wall seconds, and an unpaced
    # lockstep would take the CPU the fuzzer needs to send (the fuzz, not the speed, matters).
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{plant_port}", "--scenario", "hover",
                  "--seed", "3", "--speed-factor", "2"], "simplant")  # fmt: skip
    ap = Proc(
        ["autopilot", "--plant", f"udpout:127.0.0.1:{plant_port}",
         "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--gcs-bind", f"127.0.0.1:{gcs_bind}",
         "--api", f"udpout:127.0.0.1:{api_port}", "--api-bind", f"127.0.0.1:{api_bind}",
         "--zenoh-listen", f"tcp/127.0.0.1:{z_port}",
         "--params", hover_params(tmp_path, takeoff_alt_m=2.0)],
        "autopilot",
    )  # fmt: skip
    return plant, ap, Gcs(gcs_port), z_port, {"plant": plant_port, "gcs": gcs_bind, "api": api_bind}


def test_fuzz_every_port_while_hovering(tmp_path) -> None:
    plant, ap, gcs, z_port, ports = _vehicle(tmp_path)
    fuzzers: list[Fuzzer] = []
    try:
        with running(plant, ap):
            gcs.wait_heartbeat(30)
            z = StateSubscriber(z_port)
            try:
                hover = arm_and_take_off(gcs, z, 2.0)
                t_start = time.monotonic()
                factory = FrameFactory(random.Random(11))
                fuzzers = [
                    Fuzzer(ports["plant"], factory, valid_share=0.0),  # malformed only
                    Fuzzer(ports["gcs"], factory, valid_share=0.5),
                    Fuzzer(ports["api"], factory, valid_share=0.5),
                ]
                took = _fuzz(fuzzers, FRAMES_PER_PORT, RATE_FRAMES_PER_S, FUZZ_DEADLINE_S)
                during, n_during = _hover_deviation(z, t_start, hover)
                time.sleep(2.0)  # and afterwards
                t_after = time.monotonic()
                time.sleep(1.0)
                after, n_after = _hover_deviation(z, t_after, hover)
                # The GCS link still answers, the first time: no retry (a retry hid a partial
                # frame left by the fuzz swallowing the next real command; test_hostile_values
                # has the focused case). Our own socket first: unread for seconds, its buffer
                # is full and the kernel would drop the ACK there (seen: 3 108 drops).
                gcs.drain()
                ack = gcs.command(512, 242, timeout=3.0)  # REQUEST_MESSAGE HOME_POSITION
                assert ack.result == 0, "the GCS link no longer answers commands"
            finally:
                z.close()
            alive = {"simplant": plant.alive(), "autopilot": ap.alive()}
    finally:
        gcs.close()
        for f in fuzzers:
            f.close()
    sent = {
        name: (f.frames, f.datagrams, f.by_kind) for name, f in zip(ports, fuzzers, strict=True)
    }
    print(f"\nfuzz: {sent} in {took:.1f} s; hover deviation during {during:.3f} m "
          f"({n_during} samples), after {after:.3f} m ({n_after})")  # fmt: skip
    assert alive == {"simplant": True, "autopilot": True}, ap.output[-3000:] + plant.output[-3000:]
    assert all(f.frames >= FRAMES_PER_PORT for f in fuzzers)
    assert n_during > 100 and n_after > 20, "the state stream kept coming"
    assert during < HOVER_BOUND_M and after < HOVER_BOUND_M, (during, after)
    stats = _stats_line(plant.output, "simplant: stats ")
    # every datagram to the plant held only broken frames: counted as malformed, never a peer
    assert stats["peer_changes"] == 0, stats
    assert stats["malformed"] > 0.5 * fuzzers[0].datagrams, (stats, fuzzers[0].datagrams)
    assert "Traceback" not in ap.output and "Traceback" not in plant.output


def test_valid_frames_from_a_stranger_do_not_take_the_plant_link(tmp_path) -> None:
    plant, ap, gcs, z_port, ports = _vehicle(tmp_path)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.setblocking(False)
    mav = mav2.MAVLink(None, srcSystem=77, srcComponent=1)
    try:
        with running(plant, ap):
            gcs.wait_heartbeat(30)
            z = StateSubscriber(z_port)
            try:
                hover = arm_and_take_off(gcs, z, 2.0)
                t_start = time.monotonic()
                end = t_start + 3.0
                while time.monotonic() < end:  # a HEARTBEAT every 2 ms for 3 s
                    stranger.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav),
                                    ("127.0.0.1", ports["plant"]))  # fmt: skip
                    time.sleep(0.002)
                time.sleep(1.0)
                t_after = time.monotonic()
                time.sleep(1.0)
                pts = z.truth_since(t_after)
            finally:
                z.close()
            assert plant.alive() and ap.alive()
    finally:
        stranger.close()
        gcs.close()
    # simplant follows the sender of the latest valid frame (docs/wire-contract.md), so each
    # HEARTBEAT flips its peer to the stranger, and the autopilot's next answer flips it back
    # before the next step is sent. The vehicle must still fly (lockstep advances) and hover.
    assert len(pts) > 20, "lockstep stalled: the plant streams to the stranger"
    dev = float(np.linalg.norm(np.array(pts) - np.array(hover), axis=1).max())
    assert dev < HOVER_BOUND_M, dev
