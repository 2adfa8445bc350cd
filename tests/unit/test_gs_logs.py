"""`gs log list/download` against a fake vehicle serving LOG_ENTRY / LOG_DATA (as PX4's log
handler does): a download cut midway keeps what it had, the next one asks only for the rest,
and the file that appears is byte for byte the vehicle's."""

from __future__ import annotations

import random

import pytest

from groundstation import logs
from groundstation.link import GsError
from tests.unit.test_gs_protocols import pair  # noqa: F401 - the fixture

LOG = bytes(random.Random(7).randrange(256) for _ in range(20_000))


def serve(cut_at: int | None = None):
    """A handler serving LOG; silent beyond byte `cut_at` (a link that dies midway)."""

    def h(v, m):
        kind = m.get_type()
        if kind == "LOG_REQUEST_LIST":
            v.mav.log_entry_send(3, 1, 3, 1_700_000_000, len(LOG))
        elif kind == "LOG_REQUEST_DATA" and m.id == 3:
            v.state.setdefault("asked", []).append(m.ofs)
            end = min(len(LOG), m.ofs + m.count)
            for ofs in range(m.ofs, end, 90):
                if cut_at is not None and ofs >= cut_at:
                    return
                chunk = LOG[ofs : min(end, ofs + 90)]
                v.mav.log_data_send(3, ofs, len(chunk), chunk.ljust(90, b"\0"))

    return h


@pytest.fixture
def fast(monkeypatch):
    monkeypatch.setattr(logs, "REPLY_TIMEOUT_S", 0.2)
    monkeypatch.setattr(logs, "RETRIES", 1)
    monkeypatch.setattr(logs, "REQUEST_BYTES", 90 * 40)


def test_list_and_download(pair, fast, tmp_path) -> None:  # noqa: F811
    link, _ = pair(serve())
    (e,) = logs.list_logs(link)
    assert (e.id, e.size_bytes, e.num_logs) == (3, len(LOG), 1)
    out = tmp_path / "flight.ulg"
    got, size = logs.download(link, 3, out)
    assert (got, size) == (len(LOG), len(LOG))
    assert out.read_bytes() == LOG
    assert not (tmp_path / "flight.ulg.part").exists()
    with pytest.raises(GsError, match="no log 9 on the vehicle"):
        logs.download(link, 9, tmp_path / "x.ulg")


def test_an_interrupted_download_resumes_and_nothing_is_corrupt(pair, fast, tmp_path) -> None:  # noqa: F811
    out = tmp_path / "flight.ulg"
    link, _ = pair(serve(cut_at=9_000))
    with pytest.raises(GsError, match="run again to resume"):
        logs.download(link, 3, out)
    assert not out.exists()  # never a truncated OUT
    part = (tmp_path / "flight.ulg.part").read_bytes()
    assert part[:9_000] == LOG[:9_000]

    link2, veh2 = pair(serve())
    got, size = logs.download(link2, 3, out)
    assert got == len(LOG) - 9_000 and size == len(LOG)
    assert min(veh2.state["asked"]) == 9_000  # only the rest was asked for
    assert out.read_bytes() == LOG


def test_missing_ranges() -> None:
    assert logs.missing([], 10) == [(0, 10)]
    assert logs.missing([[0, 4], [6, 10]], 10) == [(4, 6)]
    assert logs.missing([[3, 5], [0, 3]], 5) == []
