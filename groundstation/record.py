"""Flight recording: the MAVLink stream as a .tlog and the zenoh telemetry as JSON lines.

OUT.tlog: pymavlink's/QGroundControl's telemetry log format: for each message an 8-byte
big-endian wall-clock timestamp in microseconds since the epoch, then the raw MAVLink packet
(mavlogdump.py OUT.tlog reads it). OUT.telemetry.jsonl: one zenoh sample a line,
`{"wall_s": ..., "key": "quadsil/1/state", "payload": {...}}`. Both files are flushed at
least every FLUSH_S (a background thread, also when nothing arrives), so a kill -9 of the
recorder loses at most the last FLUSH_S and tears at most the last record of each file
(tests/e2e/test_kill9_recordings.py).
"""

from __future__ import annotations

import contextlib
import json
import queue
import struct
import threading
import time
from pathlib import Path

from quadsil import wire

FLUSH_S = 0.5
EVENT_KEY = "gs/event"


def zenoh_config(config_file: str | None = None, connect: list[str] | None = None):
    """A client-side zenoh config: the file as is, else a loopback peer that connects to the
    autopilot (quadsil.wire.ZENOH_ENDPOINT), listens nowhere and does not scout."""
    import zenoh

    if config_file:
        conf = zenoh.Config.from_file(config_file)
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        conf.insert_json5("listen/endpoints", "[]")
    if connect or not config_file:
        conf.insert_json5("connect/endpoints", json.dumps(connect or [wire.ZENOH_ENDPOINT]))
    return conf


class TelemetrySubscriber:
    """Subscribes to quadsil/<sysid>/** and hands (key, payload dict) to a callback, or queues
    them (callback None: read with `get()`). The zenoh callback only parses and enqueues."""

    def __init__(
        self,
        sysid: int = 1,
        config_file: str | None = None,
        connect: list[str] | None = None,
        callback=None,
    ) -> None:
        import zenoh

        self.session = zenoh.open(zenoh_config(config_file, connect))
        self.q: queue.Queue = queue.Queue(maxsize=100_000)
        self.dropped = 0
        self.count = 0
        self._cb = callback
        self.sub = self.session.declare_subscriber(f"{wire.ZENOH_PREFIX}/{sysid}/**", self._on)

    def _on(self, sample) -> None:
        try:
            doc = json.loads(sample.payload.to_bytes())
        except (ValueError, UnicodeDecodeError):
            return
        self.count += 1
        item = (str(sample.key_expr), doc)
        if self._cb is not None:
            self._cb(*item)
            return
        try:
            self.q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def get(self, timeout_s: float = 0.0):
        try:
            return self.q.get(timeout=timeout_s) if timeout_s > 0 else self.q.get_nowait()
        except queue.Empty:
            return None

    def query(self, selector: str, timeout_s: float = 2.0) -> list[tuple[str, dict]]:
        out = []
        for reply in self.session.get(selector, timeout=timeout_s):
            if reply.ok is not None:
                with contextlib.suppress(ValueError):
                    out.append((str(reply.ok.key_expr), json.loads(reply.ok.payload.to_bytes())))
        return out

    def close(self, timeout_s: float = 3.0) -> None:
        """Undeclare and close within timeout_s, whatever zenoh does: a subscriber with a
        Python callback can hang its own teardown (eclipse-zenoh/zenoh-python#434), and a gs
        that hangs after Ctrl-C is killed by whoever waits for it. As the autopilot's
        telemetry closes (autopilot/telemetry.py): in a daemon thread, bounded; the main
        thread's join releases the GIL, so a callback in flight can finish."""

        def teardown() -> None:
            try:
                self.sub.undeclare()
            finally:
                self.session.close()

        closer = threading.Thread(target=teardown, name="zenoh-close", daemon=True)
        closer.start()
        closer.join(timeout_s)


class Recorder:
    """Writes OUT.tlog from MAVLink messages (`on_mavlink`, a VehicleLink listener) and
    OUT.telemetry.jsonl from zenoh samples (`on_sample`, from any thread). telemetry=False
    (`gs record --no-zenoh`): no .jsonl file at all, samples and marks are dropped."""

    def __init__(self, out: Path, telemetry: bool = True) -> None:
        out.parent.mkdir(parents=True, exist_ok=True)
        self.tlog_path = out.with_name(out.name + ".tlog")
        self.jsonl_path = out.with_name(out.name + ".telemetry.jsonl") if telemetry else None
        self._tlog = open(self.tlog_path, "wb")  # noqa: SIM115 (closed in close())
        self._jsonl = open(self.jsonl_path, "w") if self.jsonl_path else None  # noqa: SIM115
        self._lock = threading.Lock()
        self.messages = 0
        self.samples = 0
        self.last_t_s: float | None = None  # the autopilot clock of the newest sample
        self._closed = False
        self._next_flush = time.monotonic() + FLUSH_S
        # A flusher thread: data reaches the disk even when no message arrives for a while.
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._flusher, daemon=True)
        self._thread.start()

    def on_mavlink(self, msg) -> None:
        buf = msg.get_msgbuf()
        if not buf:
            return
        stamp = struct.pack(">Q", int(time.time() * 1e6))
        with self._lock:
            if self._closed:
                return
            self._tlog.write(stamp + bytes(buf))
            self.messages += 1

    def on_sample(self, key: str, payload: dict) -> None:
        line = json.dumps({"wall_s": round(time.time(), 6), "key": key, "payload": payload})
        t = payload.get("t_s")
        with self._lock:
            if isinstance(t, (int, float)):
                self.last_t_s = float(t)
            if self._closed or self._jsonl is None:
                return
            self._jsonl.write(line + "\n")
            self.samples += 1

    def mark(self, event: str) -> None:
        """An operator event (`gs/event`, e.g. "trajectory paper") at the autopilot clock of
        the newest sample; `gs plot` names the flight's segments with them."""
        payload = {"event": event, "t_s": self.last_t_s}
        line = json.dumps({"wall_s": round(time.time(), 6), "key": EVENT_KEY, "payload": payload})
        with self._lock:
            if not self._closed and self._jsonl is not None:
                self._jsonl.write(line + "\n")

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._tlog.flush()
                if self._jsonl is not None:
                    self._jsonl.flush()

    def _flusher(self) -> None:
        while not self._stop.wait(FLUSH_S):
            self.flush()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._tlog.close()
            if self._jsonl is not None:
                self._jsonl.close()


def read_jsonl(path: Path) -> list[tuple[str, dict]]:
    """(topic, payload) of every line; a torn last line (a killed recorder) is skipped, and
    so are undecodable bytes (a file damaged otherwise) rather than failing the whole read."""
    out = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            try:
                d = json.loads(line)
            except ValueError:
                continue
            if not isinstance(d, dict):
                continue
            key = d.get("key", "")
            topic = "gs_event" if key == EVENT_KEY else key.rsplit("/", 1)[-1]
            out.append((topic, d.get("payload") or {}))
    return out
