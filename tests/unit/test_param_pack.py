"""`@PARAM/param.pck` (autopilot.mavlink.param_pack): ArduPilot's packed parameter file, read
back by MAVProxy's own decoder (MAVProxy.modules.lib.param_ftp, what `param` uses), and served
by the FTP tree from the live parameter store."""

from __future__ import annotations

import struct

import pytest

from autopilot.control.params import ControlParams
from autopilot.mavlink import ftp, param_pack
from autopilot.mavlink.ftp_service import FtpService
from autopilot.mavlink.params_server import ParamStore
from autopilot.params import AutopilotParams
from tests.unit.test_ftp import WHO, nak_code, one, req

param_ftp = pytest.importorskip("MAVProxy.modules.lib.param_ftp")


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


@pytest.fixture
def store() -> ParamStore:
    return ParamStore(AutopilotParams(), ControlParams())


def test_mavproxy_decodes_every_parameter(store) -> None:
    assert store.set("MIS_TAKEOFF_ALT", 3.5) == (True, "")
    data = param_pack.build(store, "withdefaults=1")
    pdata = param_ftp.ftp_param_decode(data)
    assert pdata is not None
    got = {n.decode(): (v, t) for n, v, t in pdata.params}
    assert list(got) == store.names()  # in index order, every name whole (prefix sharing)
    for d in store.table:
        v, t = got[d.name]
        if d.kind == "float":
            assert t == param_pack.TYPE_FLOAT and v == f32(store.get(d.name)), d.name
        else:
            assert t == param_pack.TYPE_INT32 and v == int(store.get(d.name)), d.name
    defaults = {n.decode(): v for n, v, _ in pdata.defaults}
    assert defaults["MIS_TAKEOFF_ALT"] == pytest.approx(2.5) and got["MIS_TAKEOFF_ALT"][0] == 3.5
    # only the changed one carries its default (ArduPilot's packing): the file stays small
    assert len(param_pack.build(store, "")) + 4 == len(data)


def test_start_count_and_refused_queries(store) -> None:
    pdata = param_ftp.ftp_param_decode(param_pack.build(store, "start=2&count=3"))
    # MAVProxy checks num_params == total_params, so it refuses a partial file; header says so
    assert pdata is None
    head = struct.unpack("<HHH", param_pack.build(store, "start=2&count=3")[:6])
    assert head == (param_pack.MAGIC, 3, len(store))
    for bad in ("start=-1", "foo=1", "count=x", "withdefaults"):
        with pytest.raises(ValueError):
            param_pack.build(store, bad)
    with pytest.raises(ValueError):
        param_pack.pack([param_pack.Entry("X" * 17, True, 0.0, 0.0)])


def test_served_over_ftp_from_the_live_store(store) -> None:
    svc = FtpService(1, params=store)
    srv = svc.server(object())

    def download(path: str) -> bytes:
        p = one(srv, req(ftp.OPEN_RO, 0, path=path))
        assert p.opcode == ftp.ACK, path
        size, out, seq = struct.unpack("<I", p.data[:4])[0], b"", 1
        while len(out) < size:
            r = one(srv, req(ftp.READ, seq, session=p.session, size=239, offset=len(out)))
            out, seq = out + r.data[: r.size], seq + 1
        one(srv, req(ftp.TERMINATE, seq, session=p.session))
        return out

    assert download("@PARAM/param.pck?withdefaults=1") == param_pack.build(store, "withdefaults=1")
    store.set("MIS_TAKEOFF_ALT", 4.0)
    got = param_ftp.ftp_param_decode(download("/@PARAM/param.pck"))
    assert dict((n.decode(), v) for n, v, _ in got.params)["MIS_TAKEOFF_ALT"] == 4.0
    for path in ("@PARAM/param.pck?bogus=1", "@PARAM/other.pck", "@PARAM/../etc/passwd"):
        assert nak_code(one(srv, req(ftp.OPEN_RO, 0, path=path), WHO)) == ftp.ERR_NOT_FOUND
    root = one(srv, req(ftp.LIST, 0, path="/"))
    assert b"@PARAM" not in root.data  # not listed, as ArduPilot's @ files


def test_int_parameter_set_as_real32_after_an_ftp_fetch(store) -> None:
    """MAVProxy marks every parameter fetched over FTP as REAL32, so it sets an INT32 one as
    the float 1.0 (not bytewise): the server reads the number meant."""
    from autopilot.mavlink.param_table import MAV_PARAM_TYPE_REAL32, decode_value

    d = next(d for d in store.table if d.kind == "int" and d.default != 1 and
             (d.min is None or d.min <= 1) and (d.max is None or d.max >= 1))  # fmt: skip
    assert decode_value(d, 1.0, MAV_PARAM_TYPE_REAL32) == 1.0
    assert store.set(d.name, decode_value(d, 1.0, MAV_PARAM_TYPE_REAL32)) == (True, "")
    assert store.get(d.name) == 1
