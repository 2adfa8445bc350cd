"""`gs formation`'s parts: slots, per-vehicle trajectory origins, progress, and `FleetLink` (one
GCS port, several vehicles) against fake vehicles that accept, deny and drop commands."""

from __future__ import annotations

import pytest

from groundstation import formation as fm
from groundstation.link import NoVehicle, Rejected, UsageError
from quadsil.frames import GeoOrigin
from tests.conftest import free_udp_port
from tests.unit.test_gs_protocols import HOME, FakeVehicle

ARM = 400


# --- slots ----------------------------------------------------------------------------------
def test_line_is_centred_along_east() -> None:
    assert fm.line_offsets(3, 2.0) == [(0.0, -2.0, 0.0), (0.0, 0.0, 0.0), (0.0, 2.0, 0.0)]
    assert fm.line_offsets(2, 3.0) == [(0.0, -1.5, 0.0), (0.0, 1.5, 0.0)]
    assert fm.line_offsets(1, 3.0) == [(0.0, 0.0, 0.0)]


def test_grid_is_square_centred_and_spaced() -> None:
    g = fm.grid_offsets(4, 2.0)
    assert sorted(g) == sorted([(1.0, -1.0, 0.0), (1.0, 1.0, 0.0), (-1.0, -1.0, 0.0),
                                (-1.0, 1.0, 0.0)])  # fmt: skip
    g5 = fm.grid_offsets(5, 3.0)  # 3 columns, 2 rows
    assert len(set(g5)) == 5 and fm.min_separation_m(g5) == pytest.approx(3.0)
    assert sum(o[1] for o in g5[:3]) == pytest.approx(0.0)  # each row centred along east


def test_offsets_file_and_its_errors() -> None:
    lines = ["# north east [up]", "0, -3", "0 0 1.5  # raised", "", "2 3"]
    assert fm.parse_offsets(lines) == [(0.0, -3.0, 0.0), (0.0, 0.0, 1.5), (2.0, 3.0, 0.0)]
    with pytest.raises(UsageError, match="f:2"):
        fm.parse_offsets(["0 0", "1 x"], "f")
    with pytest.raises(UsageError, match="f:1"):
        fm.parse_offsets(["1 2 3 4"], "f")
    with pytest.raises(UsageError, match="no offsets"):
        fm.parse_offsets(["# nothing"], "f")


def test_request_refuses_slots_too_close_and_bad_counts() -> None:
    ok = fm.FormationRequest("circle", 3, fm.line_offsets(3, 3.0))
    ok.validate()
    with pytest.raises(UsageError, match="fly into each other"):
        fm.FormationRequest("circle", 3, fm.line_offsets(3, 0.4)).validate()
    with pytest.raises(UsageError, match="2 offsets for 3 vehicles"):
        fm.FormationRequest("circle", 3, fm.line_offsets(2, 3.0)).validate()
    with pytest.raises(UsageError, match="unknown trajectory"):
        fm.FormationRequest("square", 3, fm.line_offsets(3, 3.0)).validate()
    with pytest.raises(UsageError, match="below home"):
        fm.FormationRequest("hover", 1, [(0.0, 0.0, -5.0)], alt_m=3.0).validate()


def test_slot_origins_same_home_are_the_offsets_at_altitude() -> None:
    offs = fm.line_offsets(3, 3.0)
    same = [HOME, HOME, HOME]
    got = fm.slot_origins(offs, 2.5, same)
    assert got == [(0.0, -3.0, 2.5), (0.0, 0.0, 2.5), (0.0, 3.0, 2.5)]


def test_slot_origins_move_a_vehicle_homed_elsewhere_into_its_own_frame() -> None:
    """Vehicle 2's home 4 m north, 3 m east and 1 m above vehicle 1's: its slot (east 0 of the
    line, 2.5 m above vehicle 1's home) is at N -4, E -3, U 1.5 from its own home."""
    lat, lon, alt = HOME.ned_to_geodetic(4.0, 3.0, -1.0)
    homes = [HOME, GeoOrigin(lat, lon, alt)]
    got = fm.slot_origins([(0.0, -1.5, 0.0), (0.0, 1.5, 0.0)], 2.5, homes)
    assert got[0] == pytest.approx((0.0, -1.5, 2.5), abs=1e-6)
    assert got[1] == pytest.approx((-4.0, 1.5 - 3.0, 1.5), abs=0.01)


class _Msg:
    def __init__(self, kind: str, src: int, **kw) -> None:
        self._kind, self._src = kind, src
        self.__dict__.update(kw)

    def get_type(self) -> str:
        return self._kind

    def get_srcSystem(self) -> int:
        return self._src


def _hb(src: int, mode: str, armed: bool = True) -> _Msg:
    from quadsil import px4modes

    return _Msg("HEARTBEAT", src, base_mode=128 if armed else 0,
                custom_mode=px4modes.lookup(mode).custom_mode)  # fmt: skip


def test_progress_done_only_after_each_vehicle_left_loiter_and_came_back() -> None:
    p = fm.Progress([1, 2])
    p.feed(_hb(1, "AUTO.LOITER"))  # before the start: not done
    assert not p.done
    p.feed(_hb(1, "AUTO.TRAJECTORY"))
    p.feed(_Msg("NAMED_VALUE_FLOAT", 2, name="traj_prog", value=0.4))
    p.feed(_hb(9, "AUTO.LOITER"))  # another system: ignored
    p.feed(_hb(1, "AUTO.LOITER"))
    assert p.done == {1} and p.progress == {1: 1.0, 2: 0.4} and not p.finished
    p.feed(_hb(2, "AUTO.LOITER"))
    assert p.finished
    with pytest.raises(Rejected, match="vehicle 2 disarmed"):
        p.feed(_hb(2, "AUTO.LOITER", armed=False))


# --- FleetLink against fake vehicles ----------------------------------------------------------
def _mine(v: FakeVehicle, m) -> bool:
    return getattr(m, "target_system", 0) == v.conn.mav.srcSystem


@pytest.fixture
def fleet_of():
    made: list = []

    def make(handlers: dict[int, object], timeout_s: float = 3.0):
        port = free_udp_port()
        link = fm.FleetLink(f"udpin:127.0.0.1:{port}", timeout_s, fallback=False)
        vs = {s: FakeVehicle(port, h, sysid=s) for s, h in handlers.items()}
        made.append((link, vs))
        return link, vs

    yield make
    for link, vs in made:
        for v in vs.values():
            v.close()
        link.close()


def _acker(results: dict[int, int]):
    def h(v, m):
        if m.get_type() == "COMMAND_LONG" and _mine(v, m):
            v.mav.command_ack_send(m.command, results.get(m.command, 0), 0, 0, 255, 190)

    return h


def test_missing_vehicle_refused_and_nothing_sent(fleet_of) -> None:
    link, vs = fleet_of({1: _acker({}), 2: _acker({})}, timeout_s=1.5)
    req = fm.FormationRequest("circle", 3, fm.line_offsets(3, 3.0))
    with pytest.raises(NoVehicle, match=r"vehicle\(s\) 3 missing .*seen: 1, 2.*nothing was sent"):
        fm.start(link, req, print)
    assert not vs[1].of("COMMAND_LONG") and not vs[2].of("COMMAND_LONG")


def test_command_all_keeps_each_vehicles_ack_apart(fleet_of) -> None:
    """Vehicle 1 accepts, vehicle 2 denies, vehicle 3 drops the first copy: each result is its
    own vehicle's, and only vehicle 3 got a re-send (confirmation 1)."""

    def lossy(v, m):
        if m.get_type() == "COMMAND_LONG" and _mine(v, m) and m.confirmation >= 1:
            v.mav.command_ack_send(m.command, 0, 0, 0, 255, 190)

    link, vs = fleet_of({1: _acker({}), 2: _acker({31010: 2}), 3: lossy})
    assert link.wait_vehicles([1, 2, 3], 3.0) == []
    got = link.command_all(31010, {s: [1, 1.0, 0.6, 12, 0, (s - 2) * 3.0, 2.5] for s in vs})
    assert {s: r for s, (r, _) in got.items()} == {1: 0, 2: 2, 3: 0}
    for s, v in vs.items():
        mine = [m for m in v.of("COMMAND_LONG") if _mine(v, m)]
        assert [m.confirmation for m in mine] == ([0, 1] if s == 3 else [0])
        assert mine[0].param6 == pytest.approx((s - 2) * 3.0)  # its own slot's east


def test_a_vehicle_that_cannot_arm_fails_all_and_disarms_the_others(fleet_of) -> None:
    def arms(v, m):
        if m.get_type() == "COMMAND_LONG" and _mine(v, m) and m.command == ARM:
            v.base_mode = 1 | (128 if m.param1 == 1 else 0)
            v.mav.command_ack_send(ARM, 0, 0, 0, 255, 190)

    def refuses(v, m):
        if m.get_type() == "COMMAND_LONG" and _mine(v, m) and m.command == ARM:
            v.mav.command_ack_send(ARM, 2, 0, 0, 255, 190)
            v.mav.statustext_send(4, b"Arming denied: estimator not ready")

    link, vs = fleet_of({1: arms, 2: refuses})
    req = fm.FormationRequest("circle", 2, fm.line_offsets(2, 3.0), arm_wait_s=0.0)
    with pytest.raises(Rejected, match=r"vehicle 2 cannot arm.*estimator not ready"):
        fm.start(link, req, lambda s: None)
    cmds = [(m.command, m.param1) for m in vs[1].of("COMMAND_LONG") if _mine(vs[1], m)]
    assert cmds == [(ARM, 1.0), (ARM, 0.0)]  # armed, then disarmed again: nothing flies
    assert not vs[1].base_mode & 128
    assert not any(m.command == 22 for m in vs[2].of("COMMAND_LONG"))
