"""quadsil.gcpolicy: the collector runs only where the loop says, and cycles are still freed."""

from __future__ import annotations

import gc
import weakref

import pytest

from quadsil.gcpolicy import LoopGc


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref:
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


@pytest.fixture
def policy():
    p = LoopGc(every_ticks=5, full_every_ticks=10)
    yield p
    p.stop()
    assert gc.isenabled()


def test_no_automatic_collection_between_scheduled_passes(policy: LoopGc) -> None:
    policy.start()
    assert not gc.isenabled()
    assert gc.get_freeze_count() > 0  # the start-up heap is frozen
    seen: list[int] = []
    cb = lambda phase, info: seen.append(info["generation"]) if phase == "start" else None  # noqa: E731
    gc.callbacks.append(cb)
    try:
        ref = _cycle()
        for _ in range(20_000):  # far more than the 700 allocations that trigger a pass
            _Node()
            [object() for _ in range(3)]
        assert seen == [] and ref() is not None  # nothing ran: the cycle waits
        for _ in range(4):
            policy.after_send()
        assert seen == []
        policy.after_send()  # the 5th period: young generations
        assert seen == [1] and ref() is None  # the cycle is freed at the scheduled pass
        for _ in range(5):
            policy.after_send()
        assert seen == [1, 2]  # the 10th: the full pass
    finally:
        gc.callbacks.remove(cb)
    rep = policy.report()
    assert rep["collections"] == 2 and rep["managed"] is True
    assert 0.0 < rep["max_us"] < 1e6


def test_stop_restores_the_interpreter() -> None:
    p = LoopGc()
    p.start()
    p.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_disabled_policy_leaves_gc_alone() -> None:
    p = LoopGc(enabled=False)
    p.start()
    assert gc.isenabled()
    p.after_send()
    assert p.report()["managed"] is False


def test_bad_schedule_refused() -> None:
    with pytest.raises(ValueError, match="every_ticks"):
        LoopGc(every_ticks=0)
    with pytest.raises(ValueError, match="full_every_ticks"):
        LoopGc(every_ticks=10, full_every_ticks=5)
