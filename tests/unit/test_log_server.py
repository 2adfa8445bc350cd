"""The log protocol server (autopilot.mavlink.log_server): listing, paced LOG_DATA, a
download interrupted midway and resumed (byte-identical), a log that grows while fetched,
erase, targets; without sockets."""

from __future__ import annotations

import contextlib
from pathlib import Path
from types import SimpleNamespace

from autopilot.mavlink.log_server import LOG_DATA_LEN, LogServer


class FakeEp:
    def __init__(self) -> None:
        self.entries: list[tuple] = []
        self.data: list[tuple] = []
        self.only_addr: list = []
        self.mav = SimpleNamespace(log_entry_send=self._entry, log_data_send=self._data)
        self.link = SimpleNamespace(only=self._only)

    @contextlib.contextmanager
    def _only(self, addr):
        self.only_addr.append(addr)
        yield

    def _entry(self, *a) -> None:
        self.entries.append(a)

    def _data(self, log_id, ofs, count, data) -> None:
        assert len(data) == LOG_DATA_LEN
        self.data.append((log_id, ofs, bytes(data[:count])))


def msg(kind: str, **kw):
    m = SimpleNamespace(target_system=1, target_component=1, _quadsil_addr=("127.0.0.1", 9), **kw)
    m.get_type = lambda: kind
    return m


def _logs(tmp: Path) -> list[Path]:
    a = tmp / "2026-12-21" / "12_00_00.ulg"
    b = tmp / "2026-12-21" / "12_05_00.ulg"
    a.parent.mkdir(parents=True)
    a.write_bytes(bytes(range(256)) * 20)  # 5 120 B
    b.write_bytes(b"second" * 100)
    return [a, b]


def _run(srv: LogServer, ticks: int = 1000) -> None:
    for _ in range(ticks):
        srv.tick(0.0)


def test_list_ids_from_zero_sizes_and_times(tmp_path) -> None:
    _logs(tmp_path)
    srv, ep = LogServer(tmp_path, sysid=1), FakeEp()
    assert srv.handle(ep, msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _run(srv, 2)
    # (id, num_logs, last_log_num, time_utc, size)
    assert ep.entries == [(0, 2, 1, 1797854400, 5120), (1, 2, 1, 1797854700, 600)]
    assert set(ep.only_addr) == {("127.0.0.1", 9)}


def test_no_logs_is_one_empty_entry(tmp_path) -> None:
    srv, ep = LogServer(tmp_path / "none", sysid=1), FakeEp()
    srv.handle(ep, msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _run(srv, 2)
    assert ep.entries == [(0, 0, 0, 0, 0)]


def _bytes(ep: FakeEp) -> bytes:
    out = bytearray()
    for _, ofs, chunk in ep.data:
        assert ofs == len(out) or not chunk
        out += chunk
    return bytes(out)


def test_interrupted_download_resumes_byte_identical(tmp_path) -> None:
    a, _ = _logs(tmp_path)
    srv, ep = LogServer(tmp_path, sysid=1), FakeEp()
    srv.handle(ep, msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=0, ofs=0, count=0xFFFFFFFF))
    _run(srv, 1)  # one tick: 20 packets, then the client stops it
    srv.handle(ep, msg("LOG_REQUEST_END"))
    _run(srv, 10)
    got = _bytes(ep)
    assert len(got) == 20 * LOG_DATA_LEN
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=0, ofs=len(got), count=0xFFFFFFFF))
    _run(srv)
    assert _bytes(ep) == a.read_bytes()
    # past the end: one empty LOG_DATA (the end marker); unknown id: nothing
    n = len(ep.data)
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=0, ofs=5120, count=90))
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=7, ofs=0, count=90))
    _run(srv)
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=0, ofs=5120, count=90))
    _run(srv)
    assert ep.data[n:] == [(0, 5120, b"")]


def test_a_growing_log_is_fetched_in_two_goes(tmp_path) -> None:
    a, _ = _logs(tmp_path)
    srv, ep = LogServer(tmp_path, sysid=1, busy=lambda: a), FakeEp()
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=0, ofs=0, count=0xFFFFFFFF))
    _run(srv)
    first = _bytes(ep)
    with a.open("ab") as f:  # the flight goes on: the writer appends
        f.write(b"more" * 50)
    srv.handle(ep, msg("LOG_REQUEST_DATA", id=0, ofs=len(first), count=0xFFFFFFFF))
    _run(srv)
    assert _bytes(ep) == a.read_bytes() and len(first) == 5120


def test_erase_keeps_the_log_being_written_and_targets(tmp_path) -> None:
    a, b = _logs(tmp_path)
    srv, ep = LogServer(tmp_path, sysid=1, busy=lambda: b), FakeEp()
    other = msg("LOG_ERASE")
    other.target_system = 2
    assert srv.handle(ep, other) and a.exists()  # another vehicle's: ignored
    srv.handle(ep, msg("LOG_ERASE"))
    assert not a.exists() and b.exists()
    assert not srv.handle(ep, msg("PARAM_REQUEST_LIST"))
