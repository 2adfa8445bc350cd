"""gs's zenoh subscriber closes within its bound even when zenoh's teardown hangs (a callback
subscriber can: eclipse-zenoh/zenoh-python#434), so a gs stopped by Ctrl-C still exits."""

from __future__ import annotations

import threading
import time

from groundstation.record import TelemetrySubscriber


class _Hangs:
    def __init__(self) -> None:
        self.release = threading.Event()
        self.called = 0

    def undeclare(self) -> None:
        self.called += 1

    def close(self) -> None:
        self.called += 1
        self.release.wait(30.0)  # as a deadlocked teardown: only the test lets it go


def test_close_is_bounded_when_zenoh_hangs() -> None:
    sub = object.__new__(TelemetrySubscriber)  # no session opened: the teardown is faked
    fake = _Hangs()
    sub.sub, sub.session = fake, fake
    t0 = time.monotonic()
    sub.close(timeout_s=0.3)
    took = time.monotonic() - t0
    fake.release.set()
    assert fake.called == 2  # undeclared, then the session's close was tried
    assert 0.25 <= took < 5.0, took  # waited its bound, not the hang
