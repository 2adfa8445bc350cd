"""MAVLink FTP, component metadata and the onboard ULog, against the real processes in
lockstep, driven by MAVSDK (written by others: its ftp, component_metadata and log_files
plugins) and checked by pyulog and by our recording station on the GCS link.

One vehicle, one flight (the suite's time): MAVSDK's FTP and metadata paths on the ground,
fuzzed FTP payloads while hovering, and after landing MAVSDK downloads the flight's ULog.
"""

from __future__ import annotations

import json
import math
import random
import socket
import struct
import threading
import time

import pytest

from autopilot.mavlink import ftp
from tests.conftest import free_udp_port
from tests.support.procs import mavutil, wait_for
from tests.support.protocol import (
    ARMED_FLAG,
    NAV_LAND,
    ON_GROUND,
    Station,
    takeoff,
    vehicle,
)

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


def test_mavsdk_ftp_metadata_fuzz_and_ulog_download(tmp_path) -> None:
    api_port = free_udp_port()
    logs = tmp_path / "logs"
    args = ("--log-dir", str(logs), "--log-rate", "20")
    low = {"flight": {"takeoff_alt_m": 1.0}}  # a short climb: the test is about the log
    with vehicle(tmp_path, low, api_port=api_port, ap_args=args) as v, \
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
        home = takeoff(st, 1.0)
        _fuzz_while_hovering(v, st, home, 1.0)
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
        # ... and over FTP (/log, PX4's layout): the same bytes
        remote = f"/log/{onboard.parent.name}/{onboard.name}"
        got_dir = tmp_path / "ftp"
        got_dir.mkdir()
        res, _ = _async(lambda cb: f.download_async(remote, str(got_dir), True, cb), 60)
        assert res == FtpResult.SUCCESS, res
        assert (got_dir / onboard.name).read_bytes() == onboard.read_bytes()
        u = pyulog.ULog(str(out))
        assert not u.file_corruption
        vs = u.get_dataset("vehicle_state").data
        # the flight is in it: the estimate climbed to ~1 m above home (ENU z up) and back
        up = vs["position_enu_m[2]"] + home.z  # NED z of home -> height above home
        assert up.max() == pytest.approx(1.0, abs=0.15) and abs(up[-1]) < 0.2
        ts = vs["timestamp"]
        assert (ts[1:] > ts[:-1]).all() and (ts[-1] - ts[0]) / 1e6 > 2.0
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
        return rng.randbytes(251)
    op = rng.choice([*range(0, 18), 128, 129, 77])
    path = rng.choice([b"/log", b"/../../etc/passwd", b"/etc/extras/parameters.json", b"..",
                       b"@PARAM/param.pck", b"\xff\xfe", b"/" * 200, b""])  # fmt: skip
    return ftp.Payload(seq=rng.randrange(65536), session=rng.randrange(256), opcode=op,
                       size=rng.choice([len(path), 0, 239, 255]), offset=rng.randrange(2**32),
                       data=path).pack()  # fmt: skip


def _fuzz_while_hovering(v, st: Station, home, alt_m: float) -> None:
    """300 fuzzed FTP requests (random opcodes, sizes, offsets, sessions, targets, paths
    with '..') from another client at 100/s: every one for us answered (ACK or NAK), the
    autopilot alive, the vehicle still holding its point."""
    fz = mavutil.mavlink_connection("udpout:127.0.0.1:1", source_system=77, source_component=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    dest = next(iter(st.conn.clients))  # the autopilot's GCS port (it streams to us)
    rng = random.Random(7)
    asked, replies, stop = [], [], threading.Event()
    # receive while sending: the replies (and the streams this new client gets, and bursts
    # of whole files) would overflow the socket buffer if read only at the end
    rx = threading.Thread(target=_drain, args=(sock, fz, replies, stop), daemon=True)
    rx.start()
    try:
        for _ in range(300):
            raw = _fuzz_payload(rng)
            ts, tc = rng.choice([0, 1, 1, 1, 9]), rng.choice([0, 1, 1, 5])
            frame = fz.mav.file_transfer_protocol_encode(0, ts, tc, raw)
            sock.sendto(frame.pack(fz.mav), dest)
            asked.append((struct.unpack_from("<H", raw)[0], raw[3], ts in (0, 1) and tc in (0, 1)))
            time.sleep(0.01)
        time.sleep(1.0)  # the last answers
    finally:
        stop.set()
        rx.join(5)
        sock.close()
    answered = set()
    for m in replies:
        p = ftp.Payload.parse(bytes(m.payload))
        assert p.opcode in (ftp.ACK, ftp.NAK), p
        answered.add((p.seq - 1) & 0xFFFF)
    # every request for us is answered (a burst by its first packet: seq + 1 too)
    missing = [(seq, op) for seq, op, ours in asked if ours and seq not in answered]
    assert not missing, missing
    assert v.ap.alive(), v.output()
    m = st.wait("LOCAL_POSITION_NED", lambda m: True, 5, st.cursor())
    assert abs(m.z - (home.z - alt_m)) < 0.15 and math.hypot(m.x - home.x, m.y - home.y) < 0.3


def _drain(sock: socket.socket, conn, out: list, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            data, _ = sock.recvfrom(65535)
        except (TimeoutError, OSError):
            continue
        for m in conn.mav.parse_buffer(data) or []:
            if m.get_type() == "FILE_TRANSFER_PROTOCOL":
                out.append(m)
