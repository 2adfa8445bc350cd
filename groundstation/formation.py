"""Several vehicles on one ground-station port, and `gs formation`.

All of PX4's SITL instances (and quadsil's `autopilot --instance i`) send their GCS traffic
to the one port 14550, each with its own system id (i + 1). `FleetLink` is one `VehicleLink`
on that port that hears every vehicle: it keeps the latest messages of each system id
(`by_sysid`) and aims the ordinary command helpers (`groundstation.commands`) at one of them
with `select(sysid)`: while selected, only that vehicle's messages are returned by `recv()`
(so a COMMAND_ACK from vehicle 2 cannot answer a command sent to vehicle 1), the others' are
still cached.

`gs formation SHAPE`: every vehicle flies the same onboard trajectory (MAV_CMD_USER_1) about
its own slot: offsets N/E/U in metres from the formation's reference (vehicle 1's home) on a
line, a grid, or from a file. The trajectory commands go out back to back and their ACKs are
collected afterwards, so the vehicles start together (not one after the other's completion).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from groundstation import commands
from groundstation.link import (
    ACK_TIMEOUT_S,
    MAV_AUTOPILOT_INVALID,
    MAV_RESULT,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_TYPE_GCS,
    GsError,
    NoVehicle,
    Rejected,
    UsageError,
    VehicleLink,
    _text,
)
from quadsil.frames import GeoOrigin

LAYOUTS = ("line", "grid")
Offset = tuple[float, float, float]  # north, east, up (m)


# --- slots -----------------------------------------------------------------------------
def line_offsets(n: int, spacing_m: float) -> list[Offset]:
    """n slots along east, `spacing_m` apart, centred on the reference (vehicle 1 of 3 at
    -spacing, 2 at 0, 3 at +spacing)."""
    return [(0.0, (i - (n - 1) / 2.0) * spacing_m, 0.0) for i in range(n)]


def grid_offsets(n: int, spacing_m: float) -> list[Offset]:
    """n slots on a square-ish grid (ceil(sqrt n) columns along east, rows to the south),
    `spacing_m` apart, centred on the reference."""
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    out = []
    for i in range(n):
        r, c = divmod(i, cols)
        out.append(((rows - 1) / 2.0 * spacing_m - r * spacing_m,
                    (c - (cols - 1) / 2.0) * spacing_m, 0.0))  # fmt: skip
    return out


def parse_offsets(lines: Iterable[str], source: str = "offsets") -> list[Offset]:
    """'north east [up]' per vehicle (m; commas or spaces; '#' comments), vehicle 1 first."""
    out: list[Offset] = []
    for k, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        try:
            v = [float(x) for x in line.split()]
        except ValueError:
            raise UsageError(f"{source}:{k}: expected 'north east [up]' in metres") from None
        if len(v) not in (2, 3) or not all(math.isfinite(x) for x in v):
            raise UsageError(f"{source}:{k}: expected 'north east [up]' in metres")
        out.append((v[0], v[1], v[2] if len(v) == 3 else 0.0))
    if not out:
        raise UsageError(f"{source}: no offsets")
    return out


def min_separation_m(offsets: list[Offset]) -> float:
    """The smallest distance between two slots (inf for one vehicle)."""
    return min(
        (math.dist(a, b) for i, a in enumerate(offsets) for b in offsets[i + 1 :]),
        default=math.inf,
    )


def slot_origins(
    offsets: list[Offset], alt_m: float, homes: list[GeoOrigin] | None = None
) -> list[Offset]:
    """Each vehicle's trajectory origin (N/E/U from its own home) for its slot.

    The slots are offsets from the reference point `alt_m` above vehicle 1's home. A vehicle
    whose home lies elsewhere (spawned apart, or a real fleet) gets its slot moved into its own
    frame with the homes' geodetic positions, so the slots stay where they are in the world."""
    ref = homes[0] if homes else None
    out = []
    for i, (n, e, u) in enumerate(offsets):
        dn = de = du = 0.0
        if ref is not None and homes is not None:
            h = homes[i]
            dn, de, dd = ref.geodetic_to_ned(h.lat_deg, h.lon_deg, h.alt_m)
            du = -dd
        out.append((n - dn, e - de, alt_m + u - du))
    return out


# --- one port, every vehicle --------------------------------------------------------------
class FleetLink(VehicleLink):
    """A `VehicleLink` that hears every vehicle on its port (see the module docstring)."""

    def __init__(self, url: str, timeout_s: float = 10.0, **kw) -> None:
        self.by_sysid: dict[int, dict[str, object]] = {}
        self.said: dict[int, list[str]] = {}  # STATUSTEXT per vehicle
        self.selected: int | None = None
        super().__init__(url, None, timeout_s, **kw)

    def _accept(self, msg) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad += 1
            return False
        if kind == "HEARTBEAT" and (
            msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type == MAV_TYPE_GCS
        ):
            return False  # another ground station  # fmt: skip
        src = msg.get_srcSystem()
        if kind != "HEARTBEAT" and src not in self.by_sysid:
            return False  # only systems that announced themselves as vehicles
        cache = self.by_sysid.setdefault(src, {})
        if kind == "STATUSTEXT":
            self.said.setdefault(src, []).append(_text(msg))
        if self.selected is None:
            cache[kind] = msg
            return True
        if src != self.selected:
            cache[kind] = msg  # the selected vehicle's own cache is `last` (recv updates it)
            return False
        return True

    def select(self, sysid: int | None) -> None:
        """Aim commands at `sysid` (None: every vehicle's messages are returned)."""
        self.selected = sysid
        self.target_system = sysid or 0
        self.last = self.by_sysid.setdefault(sysid, {}) if sysid is not None else {}

    def why(self, sysid: int, n: int = 3) -> str:
        """The vehicle's last STATUSTEXTs, for an error message."""
        t = self.said.get(sysid, [])[-n:]
        return f" (vehicle {sysid} said: {'; '.join(t)})" if t else ""

    def vehicles(self) -> list[int]:
        return sorted(self.by_sysid)

    def wait_vehicles(self, sysids: Iterable[int], timeout_s: float) -> list[int]:
        """Listen until every one of `sysids` has sent a heartbeat or timeout_s has passed;
        the ones still missing (empty: all there)."""
        want = set(sysids)
        self.select(None)
        end = time.monotonic() + timeout_s
        while not want <= set(self.by_sysid) and time.monotonic() < end:
            self.recv("HEARTBEAT", min(0.5, end - time.monotonic()))
        return sorted(want - set(self.by_sysid))

    def heartbeat_of(self, sysid: int):
        return self.by_sysid.get(sysid, {}).get("HEARTBEAT")

    def command_all(
        self, command: int, params: dict[int, list[float]], retries: int = 3
    ) -> dict[int, tuple[int, float]]:
        """COMMAND_LONG to every vehicle of `params` back to back, then their ACKs, each
        re-sent (confirmation + 1) after ACK_TIMEOUT_S without one. {sysid: (MAV_RESULT,
        wall time of its ACK)}; a vehicle that never answers raises NoVehicle."""
        self.select(None)
        got: dict[int, tuple[int, float]] = {}
        attempts = dict.fromkeys(params, 0)
        due = dict.fromkeys(params, 0.0)
        end = time.monotonic() + max(self.timeout_s, ACK_TIMEOUT_S)
        while len(got) < len(params) and time.monotonic() < end:
            now = time.monotonic()
            for s, p in params.items():
                if s not in got and now >= due[s] and attempts[s] <= retries:
                    q = [float(v) for v in p] + [0.0] * 7
                    self.mav.command_long_send(s, 1, command, attempts[s], *q[:7])
                    attempts[s] += 1
                    due[s] = now + ACK_TIMEOUT_S
            m = self.recv("COMMAND_ACK", 0.05)
            if m is None or m.command != command or m.get_srcSystem() not in params:
                continue
            if m.result == MAV_RESULT_IN_PROGRESS:
                due[m.get_srcSystem()] = end
                continue
            got.setdefault(m.get_srcSystem(), (m.result, time.monotonic()))
        missing = sorted(set(params) - set(got))
        if missing:
            raise NoVehicle(f"no COMMAND_ACK for command {command} from vehicle(s) {missing}")
        return got


# --- the formation -------------------------------------------------------------------------
@dataclass
class FormationRequest:
    shape: str  # a trajectory of the onboard library (commands.TRAJECTORIES)
    vehicles: int = 3
    offsets: list[Offset] = field(default_factory=list)  # slot of sysid 1, 2, ...
    alt_m: float = 3.0  # the reference's height above vehicle 1's home
    size_m: float | None = None
    rate_radps: float | None = None
    duration_s: float | None = None
    arm_wait_s: float = 30.0
    min_separation_m: float = 1.0

    def validate(self) -> None:
        commands.TrajectoryRequest(self.shape).params()  # an unknown shape is a usage error
        if self.vehicles < 1 or self.vehicles > 254:
            raise UsageError("--vehicles must be in 1..254")
        if len(self.offsets) != self.vehicles:
            raise UsageError(f"{len(self.offsets)} offsets for {self.vehicles} vehicles")
        if not math.isfinite(self.alt_m) or self.alt_m <= 0:
            raise UsageError(f"formation altitude must be > 0 m, got {self.alt_m}")
        sep = min_separation_m(self.offsets)
        if sep < self.min_separation_m:
            raise UsageError(
                f"slots only {sep:.2f} m apart (< {self.min_separation_m:g} m): the vehicles "
                "would fly into each other; use a larger --spacing"
            )
        for o in self.offsets:
            if self.alt_m + o[2] <= 0:
                raise UsageError(f"slot {o} is below home: altitude + up offset must be > 0")

    @property
    def sysids(self) -> list[int]:
        return list(range(1, self.vehicles + 1))

    def trajectory(self, origin: Offset) -> commands.TrajectoryRequest:
        return commands.TrajectoryRequest(
            self.shape, self.size_m, self.rate_radps, self.duration_s, origin
        )


@dataclass
class FormationStart:
    origins: dict[int, Offset]  # sysid -> trajectory origin N/E/U from its home (m)
    ack_spread_s: float  # wall time between the first and the last trajectory ACK
    armed_here: list[int]
    took_off: list[int]


def _in_air(fleet: FleetLink, sysid: int) -> bool:
    ext = fleet.by_sysid.get(sysid, {}).get("EXTENDED_SYS_STATE")
    return ext is not None and ext.landed_state == commands.LANDED_IN_AIR


def _prepare(fleet: FleetLink, req: FormationRequest, say: Callable[[str], None]):
    """Arm every disarmed vehicle (all of them, or none: a vehicle that cannot arm disarms the
    ones armed here), then take off every one on the ground to its slot's height."""
    armed_here: list[int] = []
    for s in req.sysids:
        fleet.select(s)
        if commands.is_armed(fleet.heartbeat_of(s)):
            continue
        try:
            commands.arm(fleet, wait_s=req.arm_wait_s)
        except GsError as e:
            for a in armed_here:
                fleet.select(a)
                try:
                    commands.disarm(fleet)
                except GsError as e2:
                    say(f"vehicle {a}: disarm failed: {e2}")
            raise Rejected(f"vehicle {s} cannot arm ({e}); no vehicle was flown") from None
        armed_here.append(s)
        say(f"vehicle {s}: armed")
    took_off = []
    for s, o in zip(req.sysids, req.offsets, strict=True):
        fleet.select(s)
        fleet.drain(0.1)
        if _in_air(fleet, s):
            continue
        commands.takeoff(fleet, req.alt_m + o[2])
        took_off.append(s)
        say(f"vehicle {s}: taking off to {req.alt_m + o[2]:g} m")
    for s in took_off:  # they climb together; wait for each in turn
        fleet.select(s)
        commands.wait_takeoff_done(fleet, max(60.0, fleet.timeout_s))
        say(f"vehicle {s}: holding")
    return armed_here, took_off


def start(fleet: FleetLink, req: FormationRequest, say: Callable[[str], None]) -> FormationStart:
    """Check every vehicle is there, arm and take off those that need it, then start the
    trajectory on all of them at once. Raises GsError (nothing flown) when one is missing."""
    req.validate()
    missing = fleet.wait_vehicles(req.sysids, fleet.timeout_s)
    if missing:
        seen = ", ".join(map(str, fleet.vehicles())) or "none"
        raise NoVehicle(
            f"vehicle(s) {', '.join(map(str, missing))} missing on {fleet.url} within "
            f"{fleet.timeout_s:g} s (seen: {seen}); nothing was sent"
        )
    try:
        armed_here, took_off = _prepare(fleet, req, say)
    except GsError as e:
        e.args = (str(e) + fleet.why(fleet.selected or 0),)
        raise
    homes = []
    for s in req.sysids:
        fleet.select(s)
        homes.append(commands.home(fleet))
    origins = slot_origins(req.offsets, req.alt_m, homes)
    by_sysid = dict(zip(req.sysids, origins, strict=True))
    acks = fleet.command_all(
        commands.MAV_CMD_USER_1, {s: req.trajectory(o).params() for s, o in by_sysid.items()}
    )
    bad = {s: r for s, (r, _) in acks.items() if r != MAV_RESULT_ACCEPTED}
    if bad:
        names = ", ".join(f"{s}: {MAV_RESULT.get(r, r)}" for s, r in sorted(bad.items()))
        raise Rejected(f"trajectory {req.shape} rejected by vehicle(s) {names}")
    times = [t for _, t in acks.values()]
    return FormationStart(by_sysid, max(times) - min(times), armed_here, took_off)


@dataclass
class Progress:
    """Per vehicle: started (left AUTO.LOITER or sent progress), done (back in AUTO.LOITER
    after starting), the last progress 0..1. Pure: fed one message at a time."""

    sysids: list[int]
    started: set[int] = field(default_factory=set)
    done: set[int] = field(default_factory=set)
    progress: dict[int, float] = field(default_factory=dict)

    def feed(self, msg) -> None:
        s = msg.get_srcSystem()
        if s not in self.sysids:
            return
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
            if name.rstrip("\x00") == "traj_prog":
                self.progress[s] = float(msg.value)
                self.started.add(s)
        elif msg.get_type() == "HEARTBEAT":
            if not commands.is_armed(msg):
                raise Rejected(f"vehicle {s} disarmed during the formation")
            if commands.mode_name(msg) != "AUTO.LOITER":
                self.started.add(s)
            elif s in self.started:
                self.done.add(s)
                self.progress[s] = 1.0

    @property
    def finished(self) -> bool:
        return set(self.sysids) <= self.done


def follow(fleet: FleetLink, sysids: list[int], timeout_s: float, on_progress=None) -> Progress:
    """Until every vehicle is back in AUTO.LOITER after its trajectory."""
    prog = Progress(sysids)
    fleet.select(None)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not prog.finished:
        m = fleet.recv(["HEARTBEAT", "NAMED_VALUE_FLOAT"], min(0.5, end - time.monotonic()))
        if m is not None:
            try:
                prog.feed(m)
            except Rejected as e:
                raise Rejected(str(e) + fleet.why(m.get_srcSystem())) from None
            if on_progress is not None:
                on_progress(prog)
    if not prog.finished:
        left = sorted(set(sysids) - prog.done)
        raise GsError(f"formation not finished within {timeout_s:g} s (vehicles {left})")
    return prog


def offsets_for(layout: str, n: int, spacing_m: float, file: Path | None) -> list[Offset]:
    if file is not None:
        try:
            text = file.read_text()
        except OSError as e:
            raise UsageError(f"{file}: {e.strerror}") from None
        return parse_offsets(text.splitlines(), str(file))
    if layout == "line":
        return line_offsets(n, spacing_m)
    if layout == "grid":
        return grid_offsets(n, spacing_m)
    raise UsageError(f"unknown layout {layout!r}; known: {', '.join(LAYOUTS)}")
