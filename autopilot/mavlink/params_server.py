"""Parameters: the store (current values, validated sets, TOML save/load) and the MAVLink
PARAM_* server (PX4 behaviour).

Protocol choices (docs/parameters.md says the same):
- PARAM_REQUEST_LIST streams every parameter, paced by `tick()` at `rate_hz` (not one burst,
  which would overrun a UDP socket buffer or a radio), and on a serial link no faster than
  the line takes them (`Endpoint.can_send`).
- PARAM_REQUEST_READ by index (param_index >= 0) or by name (param_index = -1).
- PARAM_SET is always answered with PARAM_VALUE: the new value, or the unchanged old value
  when refused (plus a STATUSTEXT with the reason). An unknown name gets only a STATUSTEXT (a
  PARAM_VALUE for a name we do not have would add a phantom parameter to the client's list).
- Messages for another system or component are ignored (0 = broadcast is accepted).
- ints/enums/bools are INT32 sent bytewise (see param_table).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from autopilot.control.params import ControlParams
from autopilot.mavlink.param_table import (
    MAV_PARAM_TYPE_REAL32,
    TABLE,
    ParamDef,
    decode_value,
    encode_value,
)
from autopilot.params import AutopilotParams
from quadsil.tomlconfig import ConfigError, from_dict, to_dict

MAV_SEVERITY_ERROR = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
INTEGER_PARAM_TYPES = range(1, 9)  # MAV_PARAM_TYPE_UINT8 .. INT64

ChangeCallback = Callable[[AutopilotParams, ControlParams, str], None]


class Endpoint(Protocol):
    """What the servers need from a link: gcs.GcsEndpoint satisfies it."""

    mav: Any

    def statustext(self, severity: int, text: str) -> None: ...

    def can_send(self, nbytes: int) -> bool: ...


class ParamStore:
    """The current parameter values, held as the two frozen dataclasses."""

    def __init__(
        self,
        autopilot: AutopilotParams,
        control: ControlParams,
        table: tuple[ParamDef, ...] = TABLE,
    ) -> None:
        self._roots: dict[str, Any] = {"autopilot": autopilot, "control": control}
        self.table = table
        self._by_name = {d.name: i for i, d in enumerate(table)}
        self._callbacks: list[ChangeCallback] = []

    @property
    def autopilot(self) -> AutopilotParams:
        return self._roots["autopilot"]

    @property
    def control(self) -> ControlParams:
        return self._roots["control"]

    def names(self) -> list[str]:
        return [d.name for d in self.table]

    def __len__(self) -> int:
        return len(self.table)

    def index(self, name: str) -> int | None:
        return self._by_name.get(name)

    def definition(self, name: str) -> ParamDef:
        return self.table[self._by_name[name]]

    def get(self, name: str) -> float:
        """Current value as a number (enum: index into its choices, bool: 0/1). KeyError if
        the name is unknown."""
        d = self.definition(name)
        v: Any = self._roots[d.root]
        for p in d.path:
            v = getattr(v, p)
        if d.index is not None:
            v = v[d.index]
        if d.kind == "enum" and d.choices is not None and isinstance(v, str):
            return float(d.choices.index(v))
        return float(v)

    def on_change(self, callback: ChangeCallback) -> None:
        """callback(autopilot_params, control_params, name) after every accepted change."""
        self._callbacks.append(callback)

    def check(self, name: str, value: float, *, flying: bool = False) -> tuple[bool, str, Any]:
        """Validate without changing anything: (ok, reason, new root dataclass)."""
        i = self._by_name.get(name)
        if i is None:
            return False, f"unknown parameter {name!r}", None
        d = self.table[i]
        try:
            v = float(value)
        except (TypeError, ValueError):
            return False, f"{name}: not a number: {value!r}", None
        if flying and not d.in_flight:
            if v == self.get(name):
                return True, "", self._roots[d.root]
            return False, f"{name}: cannot change in flight", None
        if not math.isfinite(v):
            return False, f"{name}: must be finite, got {v}", None
        field_value: Any = v
        if d.kind != "float":
            if v != int(v):
                return False, f"{name}: must be an integer, got {v:g}", None
            n = int(v)
            if d.kind == "bool":
                if n not in (0, 1):
                    return False, f"{name}: must be 0 or 1, got {n}", None
                field_value = bool(n)
            elif d.kind == "enum" and d.choices is not None and isinstance(d.choices[0], str):
                if not 0 <= n < len(d.choices):
                    return False, f"{name}: must be 0..{len(d.choices) - 1}, got {n}", None
                field_value = d.choices[n]
            else:
                field_value = n
        data = to_dict(self._roots[d.root])
        node = data
        for p in d.path[:-1]:
            node = node[p]
        if d.index is None:
            node[d.path[-1]] = field_value
        else:
            node[d.path[-1]][d.index] = field_value
        try:
            new_root = from_dict(type(self._roots[d.root]), data)
        except ConfigError as e:
            return False, f"{name}: {e.problem}", None
        return True, "", new_root

    def set(self, name: str, value: float, *, flying: bool = False) -> tuple[bool, str]:
        """Validated set: (True, "") or (False, why); a refused set changes nothing."""
        ok, why, new_root = self.check(name, value, flying=flying)
        if not ok:
            return False, why
        d = self.definition(name)
        if new_root == self._roots[d.root]:
            return True, ""
        self._roots[d.root] = new_root
        for cb in self._callbacks:
            cb(self.autopilot, self.control, name)
        return True, ""

    # --- files -----------------------------------------------------------------------------

    def to_toml(self) -> str:
        """Every parameter as `NAME = value` (ints as ints, so the file reads naturally)."""
        lines = ["# quadsil autopilot parameters (gs param save); NAME = value"]
        for d in self.table:
            v = self.get(d.name)
            lines.append(f"{d.name} = {repr(v) if d.kind == 'float' else int(v)}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_toml())

    def load(self, path: str | Path, *, flying: bool = False) -> list[str]:
        """Apply every `NAME = value` of a file; returns the problems (unknown names, refused
        values), each 'file: NAME: reason'. Valid entries are applied even if others fail."""
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise ConfigError(str(p), "", f"cannot read parameters: {e}") from None
        problems = []
        for name, value in data.items():
            if isinstance(value, bool):
                value = int(value)
            if not isinstance(value, int | float):
                problems.append(f"{p}: {name}: expected a number, got {value!r}")
                continue
            ok, why = self.set(name, value, flying=flying)
            if not ok:
                problems.append(f"{p}: {why}")
        return problems


PARAM_VALUE_BYTES = 37 + 13  # a PARAM_VALUE frame (header and CRC 12 + 25), signed


class _ListStream:
    """One PARAM_REQUEST_LIST answer in progress, to one endpoint."""

    def __init__(self, ep: Endpoint) -> None:
        self.ep = ep
        self.next_index = 0
        self.next_due: float | None = None


class ParamServer:
    """PARAM_* messages for one ParamStore; serves any number of endpoints."""

    MAX_PER_TICK = 50  # a late tick never turns into a long burst

    def __init__(
        self,
        store: ParamStore,
        rate_hz: float = 200.0,
        flying: Callable[[], bool] = lambda: False,
    ) -> None:
        self.store = store
        self.period_s = 1.0 / rate_hz
        self.flying = flying
        self._streams: dict[int, _ListStream] = {}
        self.refused = 0

    @property
    def streaming(self) -> bool:
        return bool(self._streams)

    def handle(self, msg: Any, ep: Endpoint) -> bool:
        """Act on one message. True if it is a parameter message (acted on or deliberately
        ignored: another target), False if it is not ours to handle."""
        t = msg.get_type()
        if t not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return False
        if not _for_us(msg, ep):
            return True
        if t == "PARAM_REQUEST_LIST":
            self._streams[id(ep)] = _ListStream(ep)
        elif t == "PARAM_REQUEST_READ":
            self._read(msg, ep)
        else:
            self._set(msg, ep)
        return True

    def tick(self, now_wall_s: float) -> None:
        """Send the due part of every list stream."""
        for key, s in list(self._streams.items()):
            if s.next_due is None or s.next_due < now_wall_s - 0.1:
                s.next_due = now_wall_s  # start, or resume after a stall without a burst
            sent = 0
            # ... and no faster than the link carries them (a radio: gcs.GcsEndpoint.can_send)
            while (
                s.next_due <= now_wall_s
                and sent < self.MAX_PER_TICK
                and s.ep.can_send(PARAM_VALUE_BYTES)
            ):
                self.send_value(s.ep, s.next_index)
                s.next_index += 1
                s.next_due += self.period_s
                sent += 1
                if s.next_index >= len(self.store):
                    del self._streams[key]
                    break

    def send_value(self, ep: Endpoint, index: int) -> None:
        d = self.store.table[index]
        ep.mav.param_value_send(
            d.name.encode(),
            encode_value(d, self.store.get(d.name)),
            d.mav_type,
            len(self.store),
            index,
        )

    def _read(self, msg: Any, ep: Endpoint) -> None:
        if msg.param_index >= 0:
            if msg.param_index >= len(self.store):
                ep.statustext(MAV_SEVERITY_WARNING, f"param read: no index {msg.param_index}")
                return
            self.send_value(ep, msg.param_index)
            return
        name = _name(msg.param_id)
        i = self.store.index(name)
        if i is None:
            ep.statustext(MAV_SEVERITY_WARNING, f"param read: unknown {name!r}")
            return
        self.send_value(ep, i)

    def _set(self, msg: Any, ep: Endpoint) -> None:
        name = _name(msg.param_id)
        i = self.store.index(name)
        if i is None:
            self.refused += 1
            ep.statustext(MAV_SEVERITY_WARNING, f"param set: unknown {name!r}")
            return
        d = self.store.table[i]
        if d.mav_type == MAV_PARAM_TYPE_REAL32 and msg.param_type in INTEGER_PARAM_TYPES:
            # which reading was meant (bytewise, or a cast) cannot be known for a float
            ok, why = False, f"{name}: REAL32, sent as integer type {msg.param_type}"
        else:
            value = decode_value(d, msg.param_value, msg.param_type)
            ok, why = self.store.set(name, value, flying=self.flying())
        if not ok:
            self.refused += 1
            ep.statustext(MAV_SEVERITY_ERROR, why)
        self.send_value(ep, i)


def _for_us(msg: Any, ep: Endpoint) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, ep.mav.srcSystem) and tc in (0, ep.mav.srcComponent)


def _name(param_id: Any) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return str(param_id).split("\x00", 1)[0]
