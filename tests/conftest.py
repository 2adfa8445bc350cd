"""Shared fixtures: MAVLink 2 before pymavlink is imported, free loopback ports."""

from __future__ import annotations

import os
import socket

os.environ["MAVLINK20"] = "1"

import pytest


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    return _free_port(socket.SOCK_STREAM)


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()


@pytest.fixture
def tcp_port() -> int:
    return free_tcp_port()


# --- what each test costs: wall and CPU (this process + its reaped children) ----------------
# QUADSIL_TEST_COSTS=path.jsonl: one line per test phase. CPU seconds do not grow with the
# machine's load the way wall seconds do, so a run on a busy machine still ranks the tests by
# what they cost an idle 2-core one (CPU / 2 is the floor of their idle wall time).
_COSTS = os.environ.get("QUADSIL_TEST_COSTS")


def _cpu_s() -> float:
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


if _COSTS:
    import json
    import time

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        t0, c0 = time.monotonic(), _cpu_s()
        yield
        with open(_COSTS, "a") as f:
            f.write(json.dumps({"test": item.nodeid, "wall_s": round(time.monotonic() - t0, 3),
                                "cpu_s": round(_cpu_s() - c0, 3)}) + "\n")  # fmt: skip
