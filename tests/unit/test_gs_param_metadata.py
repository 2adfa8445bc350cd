"""gs's metadata client (groundstation.params.metadata over groundstation.ftp_client) against
the autopilot's FTP server in-process, and the range check of `gs param set`."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from autopilot.mavlink.ftp import FtpServer, Tree
from autopilot.mavlink.metadata import ComponentMetadata
from groundstation import params
from groundstation.link import GsError, UsageError
from quadsil import component_info


class FakeLink:
    """What the client uses of a VehicleLink, wired to an FtpServer; drops every
    `lose_every`-th reply (the client must re-send, the server answer again)."""

    def __init__(self, tree: Tree, lose_every: int = 0) -> None:
        self.server = FtpServer(tree, lambda: 0.0)
        self.md = ComponentMetadata()
        self.target_system, self.target_component = 1, 1
        self.inbox: list = []
        self.lose_every, self.n = lose_every, 0
        self.sent_sets: list = []
        self.mav = SimpleNamespace(file_transfer_protocol_send=self._ftp, param_set_send=self._set)

    def _ftp(self, net, ts, tc, payload) -> None:
        for r in self.server.handle("gs", bytes(payload)):
            self.n += 1
            if self.lose_every and self.n % self.lose_every == 0:
                continue
            self.inbox.append(SimpleNamespace(payload=list(r)))

    def _set(self, *a) -> None:
        self.sent_sets.append(a)

    def recv(self, kind, timeout):
        return self.inbox.pop(0) if self.inbox else None

    def request_message(self, msg_id, kind, timeout_s=3.0):
        if msg_id == component_info.COMPONENT_METADATA:
            return component_info.ComponentMetadata(0, self.md.general_crc, self.md.general_uri)
        return None


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setattr(params, "CACHE_DIR", tmp_path / "cache")


def _tree() -> Tree:
    t = Tree()
    ComponentMetadata().serve(t)
    return t


@pytest.mark.parametrize("lose", [0, 3])
def test_metadata_from_the_vehicle(lose) -> None:
    meta = params.metadata(FakeLink(_tree(), lose_every=lose))
    e = meta["MIS_TAKEOFF_ALT"]
    assert e["units"] == "m" and e["shortDesc"] == "takeoff altitude" and e["default"] == 2.5
    assert len(meta) > 100


def test_no_metadata_is_a_clear_error() -> None:
    lk = FakeLink(Tree())  # the vehicle answers FTP but serves no file
    with pytest.raises(GsError, match="file not found"):
        params.metadata(lk)
    lk.request_message = lambda *a, **k: None
    with pytest.raises(GsError, match="no component metadata"):
        params.metadata(lk)


def test_set_refuses_out_of_range_before_sending() -> None:
    lk = FakeLink(_tree())
    meta = params.metadata(lk)
    with pytest.raises(UsageError, match=r"above the maximum 100 m; not sent"):
        params.set_(lk, "MIS_TAKEOFF_ALT", 1000.0, meta)
    with pytest.raises(UsageError, match=r"below the minimum"):
        params.set_(lk, "MIS_TAKEOFF_ALT", 0.0, meta)
    with pytest.raises(UsageError, match=r"not one of: 0 disabled, 1 hold"):
        params.set_(lk, "NAV_DLL_ACT", 7, meta)
    assert lk.sent_sets == []
    assert params.range_problem(meta["MIS_TAKEOFF_ALT"], 3.5) is None


def test_mftp_uri() -> None:
    assert params._mftp_path("mftp://etc/extras/a.json") == "etc/extras/a.json"
    assert params._mftp_path("mftp://;comp=1/etc/x.json.xz") == "etc/x.json.xz"
    with pytest.raises(GsError):
        params._mftp_path("https://example.invalid/x.json")


def test_list_columns() -> None:
    meta = params.metadata(FakeLink(_tree()))
    assert params.describe(meta["MIS_TAKEOFF_ALT"]) == ("m", "[0.3, 100]", "takeoff altitude")
    assert params.describe(meta["QS_CTRL"])[1].startswith("0 ft, 1 pid, 2 smc")
    assert params.describe(None) == ("", "", "")
    lk = FakeLink(Tree())
    assert params.metadata_or_none(lk) is None


def test_parameter_metadata_cached_by_crc() -> None:
    lk = FakeLink(_tree())
    first = params.metadata(lk)
    n = lk.server.requests
    assert params.metadata(lk) == first
    # the second time only the small general file is read: the parameters come from the cache
    assert lk.server.requests - n < 10 < n
