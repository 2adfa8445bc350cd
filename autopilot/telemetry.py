"""The autopilot's zenoh telemetry tap: publishers, a queryable, a liveliness token.

The flight loop never waits on zenoh. Per topic it asks `should_publish(topic, t_s)` (a
float compare: decimation by the autopilot clock), builds a small dict only when the answer
is yes, and hands it to `publish()`, which appends it to a bounded queue (the oldest entry
is dropped and counted when full) and returns. A background thread serialises JSON and puts
it to zenoh with congestion control DROP, so a slow or absent subscriber costs nothing.

Key expressions: `quadsil/<sysid>/<topic>` (quadsil.wire.zenoh_key) for the topics of
quadsil.wire.TELEMETRY_TOPICS; the queryable answers `get` on those keys with the latest
sample of each topic (state at least); the liveliness token `quadsil/<sysid>/alive` exists
while the tap is open. Schema: autopilot/telemetry_schema.py; docs: docs/telemetry.md.

Session config: `TelemetryConfig.zenoh_config` names a zenoh JSON5 file used as is;
otherwise peer mode, listen on quadsil.wire.ZENOH_ENDPOINT (tcp/127.0.0.1:7447), multicast
scouting and gossip off. Explicit `listen`/`connect` endpoints override either.

Over 400 lines: the tap (publishers, queue, worker thread, queryable, liveliness) is one
stateful object; its benchmark is autopilot/telemetry_bench.py.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

from autopilot.telemetry_schema import SCHEMA_VERSION
from quadsil.tomlconfig import ConfigError, spec
from quadsil.wire import TELEMETRY_TOPICS, ZENOH_ENDPOINT, zenoh_key

log = logging.getLogger(__name__)

# Two clock readings closer than this count as equal for decimation (a 500 Hz loop's
# t = k * 0.002 s must hit a 100 Hz schedule exactly despite float rounding).
_CLOCK_EPS_S = 1e-6


class TelemetryError(RuntimeError):
    """The zenoh session could not be opened or configured."""


@dataclass(frozen=True)
class TopicRates:
    """Publish rate per topic, Hz of the autopilot clock; 0 = off."""

    state_hz: float = field(default=100.0, metadata=spec(min=0.0, max=10000.0, unit="Hz"))
    reference_hz: float = field(default=50.0, metadata=spec(min=0.0, max=10000.0, unit="Hz"))
    control_hz: float = field(default=50.0, metadata=spec(min=0.0, max=10000.0, unit="Hz"))
    observer_hz: float = field(default=50.0, metadata=spec(min=0.0, max=10000.0, unit="Hz"))
    timing_hz: float = field(default=10.0, metadata=spec(min=0.0, max=10000.0, unit="Hz"))
    status_hz: float = field(
        default=2.0,
        metadata=spec(min=0.0, max=10000.0, unit="Hz", doc="plus every change (on_change)"),
    )

    def hz(self, topic: str) -> float:
        return float(getattr(self, f"{topic}_hz"))


@dataclass(frozen=True)
class TelemetryConfig:
    enabled: bool = field(default=True, metadata=spec(doc="false: NullTelemetry, no zenoh"))
    zenoh_config: str = field(
        default="", metadata=spec(doc="zenoh JSON5 config file; empty = built-in defaults")
    )
    mode: str = field(default="peer", metadata=spec(choices=("peer", "client")))
    listen: tuple[str, ...] | None = field(
        default=None,
        metadata=spec(doc=f"zenoh endpoints to listen on; None = {ZENOH_ENDPOINT} (or the file's)"),
    )
    connect: tuple[str, ...] | None = field(
        default=None,
        metadata=spec(doc="zenoh endpoints to connect to; None = none (or the file's)"),
    )
    rates: TopicRates = field(default_factory=TopicRates)
    on_change: tuple[str, ...] = field(
        default=("status",),
        metadata=spec(doc="topics also sent, out of schedule, whenever their payload changes"),
    )
    queue_size: int = field(default=512, metadata=spec(min=1, max=1_000_000, unit="samples"))
    idle_poll_s: float = field(
        default=0.01,
        metadata=spec(
            min=0.0001, max=1.0, unit="s", doc="worker's longest sleep on an empty queue"
        ),
    )
    worker_slice_s: float = field(
        default=0.0005,
        metadata=spec(
            min=0.0, max=0.005, unit="s", doc="longest GIL hold by the worker with a backlog"
        ),
    )
    close_timeout_s: float = field(default=2.0, metadata=spec(min=0.01, max=60.0, unit="s"))

    def validate(self) -> None:
        for t in self.on_change:
            if t not in TELEMETRY_TOPICS:
                raise ValueError(f"on_change: unknown topic {t!r} (known: {TELEMETRY_TOPICS})")
        for name in ("listen", "connect"):
            for ep in getattr(self, name) or ():
                if "/" not in ep:
                    raise ValueError(f"{name}: {ep!r} is not a zenoh endpoint like tcp/HOST:PORT")


def with_flags(
    base: TelemetryConfig,
    zenoh_config: str | None = None,
    listen: list[str] | tuple[str, ...] | None = None,
    connect: list[str] | tuple[str, ...] | None = None,
) -> TelemetryConfig:
    """Apply the CLI flags (`--zenoh-config`, `--zenoh-listen`, `--zenoh-connect`; None = flag
    not given) on top of the parameter file's telemetry table."""
    changes: dict[str, Any] = {}
    if zenoh_config is not None:
        changes["zenoh_config"] = zenoh_config
    if listen is not None:
        changes["listen"] = tuple(listen)
    if connect is not None:
        changes["connect"] = tuple(connect)
    cfg = replace(base, **changes)
    try:
        cfg.validate()
    except ValueError as e:
        raise ConfigError("<flags>", "zenoh", str(e)) from None
    return cfg


def zenoh_config(cfg: TelemetryConfig) -> Any:
    """The `zenoh.Config` for a TelemetryConfig (see the module docstring for the rules)."""
    import zenoh

    try:
        if cfg.zenoh_config:
            zc = zenoh.Config.from_file(cfg.zenoh_config)
            listen = cfg.listen
        else:
            zc = zenoh.Config()
            zc.insert_json5("mode", json.dumps(cfg.mode))
            # Loopback by default: nothing announces itself or gossips on a real network.
            zc.insert_json5("scouting/multicast/enabled", "false")
            zc.insert_json5("scouting/gossip/enabled", "false")
            listen = cfg.listen if cfg.listen is not None else (ZENOH_ENDPOINT,)
            if cfg.mode == "client":
                listen = cfg.listen or ()
        if listen is not None:
            zc.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if cfg.connect is not None:
            zc.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    except Exception as e:  # zenoh raises ZError (or others) with a readable message
        src = cfg.zenoh_config or "<telemetry config>"
        raise TelemetryError(f"{src}: invalid zenoh configuration: {e}") from None
    return zc


def _json_default(obj: Any) -> Any:
    to_json = getattr(obj, "to_json", None)
    if callable(to_json):
        return to_json()
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return tolist()
    if hasattr(obj, "__dataclass_fields__"):
        return {k: getattr(obj, k) for k in obj.__dataclass_fields__}
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _finite(v: Any) -> Any:
    """Replace non-finite floats by None, recursively (JSON has no NaN/inf)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if hasattr(v, "tolist") or hasattr(v, "to_json") or hasattr(v, "__dataclass_fields__"):
        return _finite(_json_default(v))
    return v


def encode(sysid: int, topic: str, seq: int, t_s: float, payload: dict[str, Any]) -> bytes:
    """One sample as JSON bytes: envelope first, then the payload's fields (envelope keys in
    the payload are ignored). Non-finite numbers become null."""
    head = {
        "schema": SCHEMA_VERSION,
        "sysid": sysid,
        "topic": topic,
        "seq": seq,
        "t_s": t_s if math.isfinite(t_s) else None,
    }
    body = {k: v for k, v in payload.items() if k not in head}
    head.update(body)
    try:
        text = json.dumps(head, allow_nan=False, default=_json_default, separators=(",", ":"))
    except ValueError:
        text = json.dumps(_finite(head), allow_nan=False, separators=(",", ":"))
    return text.encode()


class Telemetry:
    """The zenoh tap. Construct it, call `should_publish`/`publish` from the flight loop,
    `close()` at the end (or use it as a context manager). Thread-safe for one producer."""

    def __init__(self, sysid: int, config: TelemetryConfig | None = None) -> None:
        import zenoh

        self.sysid = int(sysid)
        self.config = cfg = config or TelemetryConfig()
        self.topics = TELEMETRY_TOPICS
        self._index = {t: i for i, t in enumerate(self.topics)}
        n = len(self.topics)
        self._period = [0.0] * n
        self._due = [-math.inf] * n  # publish when t_s >= due ...
        self._last = [-math.inf] * n  # ... or when the clock went back (plant reset)
        for t, i in self._index.items():
            hz = cfg.rates.hz(t)
            self._period[i] = 1.0 / hz if hz > 0.0 else math.inf
            if hz <= 0.0:
                self._due[i] = math.inf
        self._on_change = frozenset(self._index[t] for t in cfg.on_change)
        self._last_payload: list[Any] = [None] * n
        self._seq = [0] * n
        self._queue: deque[tuple[int, int, float, dict[str, Any]]] = deque()
        self._maxlen = cfg.queue_size
        self._lock = threading.Lock()
        self.dropped = 0  # samples evicted from the full queue
        self.sent = [0] * n  # samples put to zenoh, per topic index
        self.errors = 0  # samples that failed to serialise or put
        self.worker_cpu_s = 0.0  # CPU time the worker thread used (set when it exits)
        self._latest: dict[str, bytes] = {}
        self._stop = False
        self._closed = False
        self._wake = threading.Event()  # set by close()

        try:
            self._session = zenoh.open(zenoh_config(cfg))
        except TelemetryError:
            raise
        except Exception as e:
            where = cfg.zenoh_config or f"listen {list(cfg.listen or (ZENOH_ENDPOINT,))}"
            raise TelemetryError(f"zenoh: cannot open a session ({where}): {e}") from None
        try:
            enc = zenoh.Encoding.APPLICATION_JSON
            drop = zenoh.CongestionControl.DROP
            self._keys = [zenoh_key(self.sysid, t) for t in self.topics]
            self._pubs = [
                self._session.declare_publisher(k, encoding=enc, congestion_control=drop)
                for k in self._keys
            ]
            self._queryable = self._session.declare_queryable(
                f"quadsil/{self.sysid}/*", self._on_query
            )
            self._token = self._session.liveliness().declare_token(zenoh_key(self.sysid, "alive"))
        except Exception as e:
            self._session.close()
            raise TelemetryError(f"zenoh: cannot declare the telemetry entities: {e}") from None
        self._key_exprs = [zenoh.KeyExpr(k) for k in self._keys]
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)
        self._thread.start()

    # --- the flight loop's side: cheap, never blocks ------------------------------------
    def should_publish(self, topic: str, t_s: float) -> bool:
        """Is a periodic sample of `topic` due at autopilot time `t_s`? (No side effect.)"""
        i = self._index[topic]
        return t_s >= self._due[i] or t_s < self._last[i]

    def publish(
        self, topic: str, t_s: float, payload: dict[str, Any], *, force: bool = False
    ) -> bool:
        """Hand one sample to the tap; True if it was queued. It is queued when due (see
        `should_publish`), when `force`, or for an on_change topic whose payload differs
        from the last one queued. The dict then belongs to the tap: do not mutate it.
        An unknown topic raises KeyError (a programming error, not a runtime condition)."""
        if self._closed:
            return False
        i = self._index[topic]
        due = self._due[i]
        if t_s >= due or t_s < self._last[i]:
            nxt = due + _CLOCK_EPS_S + self._period[i]
            if nxt <= t_s or t_s < self._last[i]:  # first sample, fell behind, or clock reset
                nxt = t_s + self._period[i]
            self._due[i] = nxt - _CLOCK_EPS_S
            self._last[i] = t_s  # only scheduled samples: forced ones leave the grid alone
        elif not (force or (i in self._on_change and payload != self._last_payload[i])):
            return False
        self._last_payload[i] = payload
        seq = self._seq[i] = self._seq[i] + 1
        q = self._queue
        with self._lock:
            if len(q) >= self._maxlen:
                q.popleft()
                self.dropped += 1
            q.append((i, seq, t_s, payload))
        return True

    # --- the worker: JSON + zenoh put ------------------------------------------------------
    def _run(self) -> None:
        q, lock, idle = self._queue, self._lock, self.config.idle_poll_s
        slice_s = self.config.worker_slice_s
        wake = self._wake
        clock = time.perf_counter
        try:
            t_slice = clock()
            while True:
                with lock:
                    item = q.popleft() if q else None
                if item is None:
                    if self._stop:
                        break
                    # Poll: publish() does not signal (a wake-up call would cost the loop
                    # several us per sample); close() does, to stop at once.
                    wake.wait(idle)  # releases the GIL for the flight loop
                    t_slice = clock()
                    continue
                self._send(*item)
                if clock() - t_slice >= slice_s:
                    # A backlog: hand the GIL to the flight loop at least this often, so it
                    # never waits for the interpreter's 5 ms forced switch.
                    time.sleep(0)
                    t_slice = clock()
        finally:
            self.worker_cpu_s = time.thread_time()

    def _send(self, i: int, seq: int, t_s: float, payload: dict[str, Any]) -> None:
        topic = self.topics[i]
        try:
            if topic == "timing" and "telemetry_dropped" not in payload:
                payload = {**payload, "telemetry_dropped": self.dropped}
            data = encode(self.sysid, topic, seq, t_s, payload)
            self._latest[topic] = data
            self._pubs[i].put(data)
            self.sent[i] += 1
        except Exception as e:
            self.errors += 1
            if self.errors <= 3:
                log.warning("telemetry: cannot send %s sample: %s", topic, e)

    def _on_query(self, query: Any) -> None:
        """Answer a get on quadsil/<sysid>/<topic> (wildcards allowed) with the latest sample
        of every matching topic; a topic never published yet gives no reply."""
        try:
            for i, ke in enumerate(self._key_exprs):
                data = self._latest.get(self.topics[i])
                if data is not None and ke.intersects(query.key_expr):
                    query.reply(ke, data, encoding=self._pubs[i].encoding)
        except Exception as e:  # a closing session or a vanished querier
            log.debug("telemetry: query not answered: %s", e)

    # --- lifecycle ----------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        return {
            "queued": len(self._queue),
            "dropped": self.dropped,
            "errors": self.errors,
            "sent": dict(zip(self.topics, self.sent, strict=True)),
            "published": dict(zip(self.topics, self._seq, strict=True)),
        }

    def latest(self, topic: str) -> dict[str, Any] | None:
        """The last sample sent on `topic`, decoded (what the queryable answers)."""
        data = self._latest.get(topic)
        return None if data is None else json.loads(data)

    def close(self, timeout_s: float | None = None) -> None:
        """Flush what is queued, undeclare everything and close the session, within
        `timeout_s` (default config.close_timeout_s) in all cases. Idempotent."""
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + (timeout_s or self.config.close_timeout_s)
        self._stop = True
        self._wake.set()
        self._thread.join(max(0.0, 0.5 * (deadline - time.monotonic())))
        if self._thread.is_alive():  # a stalled put: give up the rest of the queue
            with self._lock:
                self._queue.clear()

        def teardown() -> None:
            for obj in (self._token, self._queryable, *self._pubs):
                try:
                    obj.undeclare()
                except Exception as e:
                    log.debug("telemetry: undeclare failed: %s", e)
            self._session.close()

        closer = threading.Thread(target=teardown, name="telemetry-close", daemon=True)
        closer.start()
        closer.join(max(0.0, deadline - time.monotonic()))
        if closer.is_alive():
            log.warning("telemetry: zenoh session did not close within the timeout")

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Telemetry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NullTelemetry:
    """The same API doing nothing, for when zenoh is disabled: should_publish() is always
    False, so the loop never even builds a payload."""

    def __init__(self, sysid: int = 1, config: TelemetryConfig | None = None) -> None:
        self.sysid = int(sysid)
        self.config = config or TelemetryConfig(enabled=False)
        self.topics = TELEMETRY_TOPICS
        self.dropped = 0
        self.errors = 0

    def should_publish(self, topic: str, t_s: float) -> bool:
        return False

    def publish(
        self, topic: str, t_s: float, payload: dict[str, Any], *, force: bool = False
    ) -> bool:
        return False

    def stats(self) -> dict[str, Any]:
        return {"queued": 0, "dropped": 0, "errors": 0, "sent": {}, "published": {}}

    def latest(self, topic: str) -> dict[str, Any] | None:
        return None

    def close(self, timeout_s: float | None = None) -> None:
        return None

    @property
    def closed(self) -> bool:
        return True

    def __enter__(self) -> NullTelemetry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_telemetry(sysid: int, config: TelemetryConfig | None = None) -> Telemetry | NullTelemetry:
    """A Telemetry, or a NullTelemetry when `config.enabled` is false."""
    cfg = config or TelemetryConfig()
    return Telemetry(sysid, cfg) if cfg.enabled else NullTelemetry(sysid, cfg)


if __name__ == "__main__":  # the benchmark lives in autopilot/telemetry_bench.py
    from autopilot.telemetry_bench import benchmark

    benchmark()
