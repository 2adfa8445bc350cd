"""MAVLink FTP, component metadata and the onboard ULog, against the real processes in
lockstep, driven by MAVSDK (written by others: its ftp, component_metadata and log_files
plugins) and checked by pyulog and by our recording station on the GCS link.

One vehicle per test (each ~30 s): MAVSDK's FTP and metadata paths and a flight whose ULog
MAVSDK then downloads; fuzzed FTP payloads while hovering.
"""

from __future__ import annotations

import json
import random
import socket
import struct
import threading
import time

import pytest

from autopilot.mavlink import ftp
from tests.conftest import free_udp_port
from tests.e2e.test_protocol_support import (
    ARM_DISARM,
    ARMED_FLAG,
    NAV_LAND,
    ON_GROUND,
    Station,
    takeoff,
    vehicle,
)
from tests.support.procs import mavutil, wait_for

pytestmark = pytest.mark.e2e

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")
pyulog = pytest.importorskip("pyulog")
from mavsdk.plugins.component_metadata import ComponentMetadata, MetadataType  # noqa: E402
from mavsdk.plugins.ftp import Ftp, FtpResult  # noqa: E402
from mavsdk.plugins.log_files import LogFiles, LogFilesResult  # noqa: E402

from tests.e2e.test_mavsdk import mavsdk_system  # noqa: E402


def _async(start, timeout: float = 20.0):
    """Run a MAVSDK *_async call; return its last (result, progress) once it is final."""
    done, last = threading.Event(), []

    def cb(result, progress, _ud):
        last.append((result, progress))
        if result.name not in ("NEXT",):
            done.set()

    start(cb)
    assert done.wait(timeout), f"no final callback in {timeout} s: {last[-3:]}"
    return last[-1]


def test_mavsdk_ftp_metadata_and_ulog_download(tmp_path) -> None:
    api_port = free_udp_port()
    logs = tmp_path / "logs"
    with vehicle(tmp_path, api_port=api_port, ap_args=("--log-dir", str(logs))) as v, \
            mavsdk_system(api_port) as system:  # fmt: skip
        st: Station = v.st
        f = Ftp(system)
        # list_directory: the metadata folder (PX4's etc/extras)
        listing = f.list_directory("/etc/extras")
        files = {e.name: e.size_bytes for e in listing.entries if e.entry_type == 1}
        assert {"component_general.json", "parameters.json"} <= set(files), files
        # download a served file: it is the parameter metadata, PX4's schema
        res, _ = _async(lambda cb: f.download_async("/etc/extras/parameters.json",
                                                     str(tmp_path), True, cb))  # fmt: skip
        assert res == FtpResult.SUCCESS, res
        got = (tmp_path / "parameters.json").read_bytes()
        assert len(got) == files["parameters.json"]
        entry = {p["name"]: p for p in json.loads(got)["parameters"]}["MIS_TAKEOFF_ALT"]
        assert entry["units"] == "m" and entry["default"] == 2.5 and entry["type"] == "Float"
        assert entry["min"] < 2.5 < entry["max"] and entry["shortDesc"]
        # an upload is refused (read-only), and says so
        local = tmp_path / "up.txt"
        local.write_text("x")
        res, _ = _async(lambda cb: f.upload_async(str(local), "/log", cb))
        assert res in (FtpResult.FILE_PROTECTED, FtpResult.PROTOCOL_ERROR), res
        with pytest.raises(mavsdk.plugins.ftp.FtpError) as e:
            f.list_directory("/no/such/folder")
        assert e.value.result == FtpResult.FILE_DOES_NOT_EXIST

        # MAVSDK's component metadata path: COMPONENT_METADATA -> general JSON -> parameters
        cm = ComponentMetadata(system)
        cm.request_autopilot_component()
        meta = wait_for(lambda: _metadata(cm), 20, "MAVSDK parameter metadata", poll=0.3)
        assert any(p["name"] == "FT_K1_X" for p in json.loads(meta)["parameters"])

        # a short flight: one ULog, downloaded by MAVSDK's log_files, read by pyulog
        home = takeoff(st, 1.5)
        time.sleep(1.0)
        c = st.cursor()
        assert st.command(NAV_LAND).result == 0
        st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ON_GROUND, 40, c)
        st.wait("HEARTBEAT", lambda m: not m.base_mode & ARMED_FLAG, 20, c)
        lf = LogFiles(system)
        entries = wait_for(lambda: lf.get_entries() or None, 10, "log entries")
        assert len(entries) == 1 and entries[0].size_bytes > 10_000, entries
        out = tmp_path / "down.ulg"
        res, _ = _async(lambda cb: lf.download_log_file_async(entries[0], str(out), cb), 60)
        assert res == LogFilesResult.SUCCESS, res
        onboard = next(logs.glob("*/*.ulg"))
        assert out.read_bytes() == onboard.read_bytes()
        u = pyulog.ULog(str(out))
        assert not u.file_corruption
        vs = u.get_dataset("vehicle_state").data
        # the flight is in it: the estimate climbed to ~1.5 m above home (ENU z up)
        ground = -home.z  # NED z -> up
        assert vs["position_enu_m[2]"].max() == pytest.approx(ground + 1.5, abs=0.2)
        ts = vs["timestamp"]
        assert (ts[1:] > ts[:-1]).all() and (ts[-1] - ts[0]) / 1e6 > 5.0
        assert {"actuator_inputs", "controller_internals", "reference"} <= {
            d.name for d in u.data_list
        }
        assert v.ap.alive(), v.output()


def _metadata(cm):
    try:
        return cm.get_metadata(1, MetadataType.PARAMETER).json_metadata
    except mavsdk.plugins.component_metadata.ComponentMetadataError:
        return None


def _fuzz_payload(rng: random.Random) -> bytes:
    if rng.random() < 0.3:
        return bytes(rng.randrange(256) for _ in range(251))
    op = rng.choice([*range(0, 18), 128, 129, 77])
    path = rng.choice([b"/log", b"/../../etc/passwd", b"/etc/extras/parameters.json", b"..",
                       b"@PARAM/param.pck", b"\xff\xfe", b"/" * 200, b""])  # fmt: skip
    return ftp.Payload(seq=rng.randrange(65536), session=rng.randrange(256), opcode=op,
                       size=rng.choice([len(path), 0, 239, 255]), offset=rng.randrange(2**32),
                       data=path).pack()  # fmt: skip


def test_fuzzed_ftp_while_hovering(tmp_path) -> None:
    with vehicle(tmp_path, ap_args=("--log-dir", str(tmp_path / "logs"))) as v:
        st: Station = v.st
        home = takeoff(st, 2.0)
        fz = mavutil.mavlink_connection("udpout:127.0.0.1:1", source_system=77,
                                        source_component=1)  # fmt: skip
        # talk to the autopilot's GCS port directly (our station's link knows it)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        dest = st.conn.last_address
        rng = random.Random(7)
        asked, answered_seqs = {}, set()
        for k in range(300):
            raw = _fuzz_payload(rng)
            seq = struct.unpack_from("<H", raw)[0]
            frame = fz.mav.file_transfer_protocol_encode(0, rng.choice([0, 1, 1, 1, 9]),
                                                         rng.choice([0, 1, 1, 5]), raw)  # fmt: skip
            sock.sendto(frame.pack(fz.mav), dest)
            asked[k] = (
                seq,
                raw[3],
                frame.target_system in (0, 1) and frame.target_component in (0, 1),
            )
            time.sleep(0.01)
        replies = _drain(sock, fz)
        for m in replies:
            p = ftp.Payload.parse(bytes(m.payload))
            assert p.opcode in (ftp.ACK, ftp.NAK)
            answered_seqs.add((p.seq - 1) & 0xFFFF)
        # every request for us is answered (a burst by its first packet, seq + 1 too)
        for seq, op, ours in asked.values():
            if ours:
                assert seq in answered_seqs, (seq, op)
        assert v.ap.alive(), v.output()
        # still hovering where it was asked to
        m = st.wait("LOCAL_POSITION_NED", lambda m: True, 5, st.cursor())
        assert abs(m.z - (home.z - 2.0)) < 0.15 and abs(m.x - home.x) < 0.3
        st.command(ARM_DISARM, 0, 21196)


def _drain(sock: socket.socket, conn) -> list:
    out, end = [], time.monotonic() + 10
    quiet_until = time.monotonic() + 2.0
    while time.monotonic() < min(end, quiet_until):
        try:
            data, _ = sock.recvfrom(65535)
        except TimeoutError:
            continue
        for m in conn.mav.parse_buffer(data) or []:
            if m.get_type() == "FILE_TRANSFER_PROTOCOL":
                out.append(m)
                quiet_until = time.monotonic() + 2.0
    return out
