"""The MAVLink mission protocol server (PX4 behaviour, MISSION_ITEM_INT; MISSION_ITEM too).

Upload: MISSION_COUNT -> we request each seq with MISSION_REQUEST_INT (re-sent after
`timeout_s`, at most `retries` times) -> MISSION_ITEM_INT, each checked on arrival
(autopilot.flight.mission.check_item) -> MISSION_ACK. The stored mission is replaced only when
the whole upload is accepted; any refusal (MISSION_ACK with the MAV_MISSION_RESULT + a
STATUSTEXT with the reason) keeps the old one. A duplicate of the previous item is ignored
(our request crossed it); any other out-of-sequence item aborts with INVALID_SEQUENCE.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> the client's MISSION_REQUEST_INT (or
MISSION_REQUEST) -> MISSION_ITEM_INT (or MISSION_ITEM) -> the client's MISSION_ACK.
Fence and rally plans are not supported: their download is an empty list and an empty upload
or clear is accepted (as PX4 with none stored, so QGroundControl and MAVSDK are content); a
non-empty upload gets MAV_MISSION_UNSUPPORTED.
MISSION_CLEAR_ALL, MISSION_SET_CURRENT; MISSION_CURRENT and MISSION_ITEM_REACHED are sent by
`send_current()` / `item_reached()`, which the flight logic and the stream scheduler call.

No clock inside: `handle` and `tick` take now_wall_s.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from autopilot.flight.mission import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_UNSUPPORTED,
    MissionError,
    MissionItem,
    MissionLimits,
    MissionPlan,
    check_item,
    item_from_float,
    plan_mission,
)
from autopilot.mavlink.params_server import (
    MAV_SEVERITY_ERROR,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    Endpoint,
)
from autopilot.params import AutopilotParams
from quadsil.frames import GeoOrigin

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_ALL = 255
MAV_FRAME_LOCAL_NED = 1
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5

_TYPES = (
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
)


@dataclass
class _Upload:
    ep: Endpoint
    partner: tuple[int, int]
    count: int
    deadline: float
    retries_left: int
    items: list[MissionItem] = field(default_factory=list)

    @property
    def expected(self) -> int:
        return len(self.items)


class MissionServer:
    """Holds the mission (tuple of MissionItem) and speaks the protocol on any endpoint.

    params() -> the current AutopilotParams (limits: geofence, min altitude, max items);
    home() -> home position or None; origin() -> the local frame's geodetic origin (default:
    home). on_mission(items, plan) is called when a new mission is stored (plan None: cleared).
    on_set_current(seq) when a client sets the current item.
    """

    def __init__(
        self,
        params: Callable[[], AutopilotParams],
        home: Callable[[], GeoOrigin | None],
        origin: Callable[[], GeoOrigin | None] | None = None,
        *,
        timeout_s: float = 1.0,
        retries: int = 5,
        on_mission: Callable[[tuple[MissionItem, ...], MissionPlan | None], None] | None = None,
        on_set_current: Callable[[int], None] | None = None,
    ) -> None:
        self.params, self.home = params, home
        self.origin = origin or home
        self.timeout_s, self.retries = timeout_s, retries
        self.on_mission, self.on_set_current = on_mission, on_set_current
        self.items: tuple[MissionItem, ...] = ()
        self.plan: MissionPlan | None = None
        self.current_seq = 0
        self.reached_seq = -1
        self.active = False  # the flight logic sets it while flying the mission
        self._upload: _Upload | None = None
        self.refused = 0
        self.timeouts = 0

    # --- state the flight logic and the streams read ---------------------------------------

    @property
    def count(self) -> int:
        return len(self.items)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def mission_state(self) -> int:
        if not self.items:
            return MISSION_STATE_NO_MISSION
        if self.reached_seq >= self.count - 1:
            return MISSION_STATE_COMPLETE
        if self.active:
            return MISSION_STATE_ACTIVE
        return MISSION_STATE_PAUSED if self.reached_seq >= 0 else MISSION_STATE_NOT_STARTED

    def send_current(self, ep: Endpoint) -> None:
        """MISSION_CURRENT (PX4 streams it at 1 Hz and on every change)."""
        ep.mav.mission_current_send(self.current_seq, self.count, self.mission_state(), 0)

    def set_current(self, seq: int, eps: Iterable[Endpoint] = ()) -> bool:
        """Make `seq` the current item (MISSION_SET_CURRENT, MAV_CMD_DO_SET_MISSION_CURRENT)."""
        if not 0 <= seq < max(self.count, 1) or not self.items:
            return False
        self.current_seq = seq
        self.reached_seq = min(self.reached_seq, seq - 1)
        for ep in eps:
            self.send_current(ep)
        return True

    def item_reached(self, seq: int, eps: Iterable[Endpoint]) -> None:
        """The flight logic passed item `seq`: MISSION_ITEM_REACHED, then MISSION_CURRENT with
        the next item current (the last one stays current, state COMPLETE)."""
        if not 0 <= seq < self.count:
            return
        self.reached_seq = max(self.reached_seq, seq)
        self.current_seq = min(seq + 1, self.count - 1)
        for ep in eps:
            ep.mav.mission_item_reached_send(seq)
            self.send_current(ep)

    # --- protocol ---------------------------------------------------------------------------

    def handle(self, msg: Any, ep: Endpoint, now_wall_s: float) -> bool:
        """Act on one message. True if it is a mission message (acted on or deliberately
        ignored), False if it is not ours to handle."""
        t = msg.get_type()
        if t not in _TYPES:
            return False
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, ep.mav.srcSystem) or tc not in (0, ep.mav.srcComponent):
            return True
        mtype = getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_COUNT":
            self._count(msg, ep, src, mtype, now_wall_s)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(msg, ep, src, now_wall_s)
        elif t == "MISSION_REQUEST_LIST":
            n = self.count if mtype == MAV_MISSION_TYPE_MISSION else 0
            ep.mav.mission_count_send(src[0], src[1], n, mtype)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(msg, ep, src, mtype, as_int=t == "MISSION_REQUEST_INT")
        elif t == "MISSION_ACK":
            up = self._upload
            if up is not None and up.partner == src:  # the client gave up on its upload
                self._upload = None
        elif t == "MISSION_CLEAR_ALL":
            if mtype in (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_ALL):
                self._store((), None)
            ep.mav.mission_ack_send(src[0], src[1], MAV_MISSION_ACCEPTED, mtype)
        elif t == "MISSION_SET_CURRENT":
            if self.set_current(msg.seq, (ep,)):
                if self.on_set_current:
                    self.on_set_current(msg.seq)
            else:
                ep.statustext(MAV_SEVERITY_WARNING, f"mission: no item {msg.seq}")
                self.send_current(ep)
        return True

    def tick(self, now_wall_s: float) -> None:
        """Re-request a lost item after timeout_s; give up after `retries`."""
        up = self._upload
        if up is None or now_wall_s < up.deadline:
            return
        if up.retries_left <= 0:
            self._upload = None
            self.timeouts += 1
            self._refuse(
                up.ep,
                up.partner,
                MAV_MISSION_OPERATION_CANCELLED,
                f"mission upload timed out at item {up.expected}",
            )
            return
        up.retries_left -= 1
        self._request(up, now_wall_s)

    # --- upload -----------------------------------------------------------------------------

    def _count(self, msg: Any, ep: Endpoint, src: tuple[int, int], mtype: int, now: float) -> None:
        n = msg.count
        self._upload = None  # a new upload replaces one in progress (PX4 does the same)
        if mtype != MAV_MISSION_TYPE_MISSION:
            if n == 0:
                ep.mav.mission_ack_send(src[0], src[1], MAV_MISSION_ACCEPTED, mtype)
            else:
                self._refuse(
                    ep, src, MAV_MISSION_UNSUPPORTED, f"mission type {mtype} unsupported", mtype
                )
            return
        limit = self.params().mission.max_items
        if n > limit:
            self._refuse(ep, src, MAV_MISSION_NO_SPACE, f"mission: {n} items > {limit}")
            return
        if n == 0:
            self._store((), None)
            ep.mav.mission_ack_send(src[0], src[1], MAV_MISSION_ACCEPTED, mtype)
            return
        self._upload = _Upload(ep, src, n, now, self.retries)
        self._request(self._upload, now)

    def _request(self, up: _Upload, now: float) -> None:
        up.ep.mav.mission_request_int_send(
            up.partner[0], up.partner[1], up.expected, MAV_MISSION_TYPE_MISSION
        )
        up.deadline = now + self.timeout_s

    def _item(self, msg: Any, ep: Endpoint, src: tuple[int, int], now: float) -> None:
        up = self._upload
        if getattr(msg, "mission_type", 0) != MAV_MISSION_TYPE_MISSION:
            return
        if up is None or up.partner != src:
            return  # no upload from this client in progress: a stray or late duplicate
        if msg.seq != up.expected:
            if msg.seq == up.expected - 1:
                return  # our request crossed a re-sent item
            self._upload = None
            self._refuse(
                ep,
                src,
                MAV_MISSION_INVALID_SEQUENCE,
                f"mission: got item {msg.seq}, expected {up.expected}",
            )
            return
        try:
            item = _to_item(msg)
            limits = MissionLimits.from_params(self.params())
            check_item(item, self.home(), self.origin(), limits)
        except MissionError as e:
            self._upload = None
            self._refuse(ep, src, e.result, e.reason)
            return
        up.items.append(item)
        up.retries_left = self.retries
        if up.expected < up.count:
            self._request(up, now)
            return
        self._upload = None
        items = tuple(up.items)
        home = self.home()
        try:
            assert home is not None  # check_item refused every item without one
            plan = plan_mission(items, home, self.origin())
        except MissionError as e:
            self._refuse(ep, src, e.result, e.reason)
            return
        self._store(items, plan)
        ep.mav.mission_ack_send(src[0], src[1], MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_MISSION)
        ep.statustext(MAV_SEVERITY_INFO, f"mission: {len(items)} items accepted")

    def _store(self, items: tuple[MissionItem, ...], plan: MissionPlan | None) -> None:
        self.items, self.plan = items, plan
        self.current_seq, self.reached_seq, self.active = 0, -1, False
        if self.on_mission:
            self.on_mission(items, plan)

    def _refuse(
        self, ep: Endpoint, src: tuple[int, int], result: int, reason: str, mtype: int = 0
    ) -> None:
        self.refused += 1
        ep.mav.mission_ack_send(src[0], src[1], result, mtype)
        ep.statustext(MAV_SEVERITY_ERROR, reason)

    # --- download ---------------------------------------------------------------------------

    def _send_item(
        self, msg: Any, ep: Endpoint, src: tuple[int, int], mtype: int, as_int: bool
    ) -> None:
        seq = msg.seq
        if mtype != MAV_MISSION_TYPE_MISSION or not 0 <= seq < self.count:
            self._refuse(ep, src, MAV_MISSION_INVALID_SEQUENCE, f"mission: no item {seq}", mtype)
            return
        it = self.items[seq]
        current = int(seq == self.current_seq)
        common = (
            src[0],
            src[1],
            seq,
            it.frame,
            it.command,
            current,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
        )
        if as_int:
            ep.mav.mission_item_int_send(*common, it.x, it.y, it.z, mtype)
        else:
            scale = 1e4 if it.frame == MAV_FRAME_LOCAL_NED else 1e7
            ep.mav.mission_item_send(*common, it.x / scale, it.y / scale, it.z, mtype)


def _to_item(msg: Any) -> MissionItem:
    params = (msg.param1, msg.param2, msg.param3, msg.param4)
    if msg.get_type() == "MISSION_ITEM":
        return item_from_float(
            msg.seq,
            msg.frame,
            msg.command,
            params,
            msg.x,
            msg.y,
            msg.z,
            msg.autocontinue,
            msg.current,
        )
    return MissionItem(
        msg.seq, msg.frame, msg.command, *params, msg.x, msg.y, msg.z, msg.autocontinue, msg.current
    )
