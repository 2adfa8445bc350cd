"""A zenoh subscriber to an autopilot's `quadsil/<sysid>/state` (estimate and ground truth)."""

from __future__ import annotations

import json
import threading
import time


class StateSubscriber:
    """Collects state samples (wall time of arrival, payload) in a background zenoh session:
    peer mode, connecting to the autopilot's endpoint on loopback, multicast scouting off."""

    def __init__(self, port: int, sysid: int = 1) -> None:
        import zenoh

        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("listen/endpoints", "[]")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        self.session = zenoh.open(cfg)
        self.samples: list[tuple[float, dict]] = []
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber(f"quadsil/{sysid}/state", self._on)

    def _on(self, sample) -> None:
        doc = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.samples.append((time.monotonic(), doc))

    def snapshot(self) -> list[tuple[float, dict]]:
        with self._lock:
            return list(self.samples)

    def truth_since(self, t_wall: float) -> list[list[float]]:
        """True positions (world ENU, m) of the samples that arrived at or after t_wall."""
        return [
            d["truth"]["position_m"] for t, d in self.snapshot() if t >= t_wall and d.get("truth")
        ]

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()
