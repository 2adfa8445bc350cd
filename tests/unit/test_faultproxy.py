"""The UDP fault proxy on its own: a client socket, the proxy, a server socket, loopback."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time

import pytest

from quadsil.faultproxy import FaultProxy, Faults, parse_addr


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


@pytest.fixture
def pair():
    client, server = _sock(), _sock()
    yield client, server
    client.close()
    server.close()


def _recv_all(s: socket.socket, quiet_s: float = 0.15, limit_s: float = 5.0) -> list[bytes]:
    """Everything that arrives until nothing has for `quiet_s` (bounded by `limit_s`)."""
    out: list[bytes] = []
    s.settimeout(quiet_s)
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        try:
            out.append(s.recvfrom(65535)[0])
        except TimeoutError:
            break
    return out


def _proxy(server: socket.socket, **kw) -> FaultProxy:
    return FaultProxy(("127.0.0.1", 0), server.getsockname(), **kw).start()


def _handshake(client, server, proxy) -> tuple:
    """The client's first datagram teaches the proxy who the client is; returns the proxy's
    address as the server sees it."""
    client.sendto(b"hello", ("127.0.0.1", proxy.port))
    data, proxy_addr = server.recvfrom(100)
    assert data == b"hello"
    return proxy_addr


def test_relays_both_ways_in_order(pair) -> None:
    client, server = pair
    with _proxy(server) as p:
        via = _handshake(client, server, p)
        for i in range(300):
            client.sendto(b"up%d" % i, ("127.0.0.1", p.port))
            assert server.recvfrom(100)[0] == b"up%d" % i
            server.sendto(b"down%d" % i, via)
            assert client.recvfrom(100)[0] == b"down%d" % i
        st = p.snapshot()
    assert st.to_server.forwarded == 301 and st.to_client.forwarded == 300
    assert st.to_server.dropped == st.to_client.dropped == 0
    assert st.client_changes == 0


def test_drop_rate_per_direction_and_seeded(pair) -> None:
    client, server = pair
    n, p_drop = 2000, 0.2
    results = []
    for _ in range(2):
        with _proxy(server, to_server=Faults(drop=p_drop), seed=42) as p:
            hs_drops = _handshake_lossy(client, server, p)
            got = _burst(client, ("127.0.0.1", p.port), server, n)
            st = p.snapshot()
        results.append(got)
        # binomial(n, 0.2): sd = sqrt(n p (1-p)) ~ 18; 5 sd is far beyond chance
        sd = math.sqrt(n * p_drop * (1 - p_drop))
        assert abs(st.to_server.dropped - n * p_drop) < 5 * sd + 1, st
        assert st.to_server.forwarded + st.to_server.dropped == st.to_server.received
        assert len(got) == n - (st.to_server.dropped - hs_drops)
        assert st.to_client.dropped == 0  # the other direction untouched
    assert results[0] == results[1], "same seed, same datagrams dropped"


def _handshake_lossy(client, server, p) -> int:
    # With loss the first datagram may vanish: send until one arrives; returns how many were lost.
    for i in range(50):
        client.sendto(b"hello%d" % i, ("127.0.0.1", p.port))
        try:
            server.settimeout(0.05)
            server.recvfrom(100)
            return i
        except TimeoutError:
            continue
    raise AssertionError("nothing got through")


def _burst(client, dest, server, n: int) -> list[bytes]:
    """Send n numbered datagrams in bursts small enough for the socket buffers; collect."""
    got: list[bytes] = []
    server.settimeout(0.2)
    for i in range(n):
        client.sendto(b"m%d" % i, dest)
        if i % 50 == 49:
            got += _recv_all(server, quiet_s=0.03)
    got += _recv_all(server, quiet_s=0.1)
    return [g for g in got if g.startswith(b"m")]


def test_duplicate_sends_each_twice(pair) -> None:
    client, server = pair
    with _proxy(server, to_server=Faults(duplicate=1.0)) as p:
        _handshake(client, server, p)
        _recv_all(server, quiet_s=0.05)  # the handshake's copy
        got = _burst(client, ("127.0.0.1", p.port), server, 100)
        st = p.snapshot()
    assert sorted(got) == sorted([b"m%d" % i for i in range(100)] * 2)
    assert st.to_server.duplicated == 101


def test_delay_and_jitter_bound_the_latency(pair) -> None:
    client, server = pair
    with _proxy(server, to_client=Faults(delay_ms=30.0, jitter_ms=10.0), seed=1) as p:
        via = _handshake(client, server, p)
        lat = []
        for i in range(20):
            t0 = time.monotonic()
            server.sendto(b"d%d" % i, via)
            assert client.recvfrom(100)[0] == b"d%d" % i
            lat.append(time.monotonic() - t0)
        st = p.snapshot()
    # 30 +- 10 ms, plus scheduling slack on a loaded machine (only ever later, never earlier)
    assert min(lat) >= 0.020 - 1e-4, lat
    assert max(lat) < 0.040 + 0.050, lat
    assert max(lat) - min(lat) > 0.005, "jitter must vary the delay"
    assert st.to_client.delayed == 20


def test_reorder_swaps_but_loses_nothing(pair) -> None:
    client, server = pair
    with _proxy(server, to_server=Faults(reorder=0.3), seed=3) as p:
        _handshake(client, server, p)
        _recv_all(server, quiet_s=0.05)
        got = _burst(client, ("127.0.0.1", p.port), server, 200)
        st = p.snapshot()
    sent = [b"m%d" % i for i in range(200)]
    assert sorted(got) == sorted(sent), "reordering never loses a datagram"
    assert got != sent
    assert st.to_server.reordered > 20


def test_reordered_datagram_alone_is_released_after_the_hold(pair) -> None:
    # Lockstep has one datagram in flight: a held one must not wait for a successor forever.
    client, server = pair
    with _proxy(server, to_server=Faults(reorder=1.0, reorder_hold_ms=40.0)) as p:
        t0 = time.monotonic()
        client.sendto(b"only", ("127.0.0.1", p.port))
        assert server.recvfrom(100)[0] == b"only"
        dt = time.monotonic() - t0
    assert 0.039 <= dt < 0.2, dt


def test_outage_drops_everything_for_its_length(pair) -> None:
    client, server = pair
    with _proxy(server) as p:
        via = _handshake(client, server, p)
        p.outage(0.3)
        t0 = time.monotonic()
        client.sendto(b"lost-up", ("127.0.0.1", p.port))
        server.sendto(b"lost-down", via)
        assert _recv_all(server, quiet_s=0.1) == [] and _recv_all(client, quiet_s=0.05) == []
        time.sleep(max(0.0, 0.3 - (time.monotonic() - t0)) + 0.02)
        client.sendto(b"back", ("127.0.0.1", p.port))
        assert server.recvfrom(100)[0] == b"back"
        st = p.snapshot()
    assert st.to_server.outage_dropped == 1 and st.to_client.outage_dropped == 1
    assert st.outages == 1


def test_scheduled_outage_counts_from_the_first_datagram(pair) -> None:
    client, server = pair
    with _proxy(server, outage_at_s=0.1, outage_s=0.2) as p:
        _handshake(client, server, p)
        time.sleep(0.15)
        client.sendto(b"lost", ("127.0.0.1", p.port))
        assert _recv_all(server, quiet_s=0.05) == []
        time.sleep(0.2)
        client.sendto(b"back", ("127.0.0.1", p.port))
        assert server.recvfrom(100)[0] == b"back"
        assert p.snapshot().to_server.outage_dropped == 1


def test_the_queue_is_bounded(pair) -> None:
    client, server = pair
    with _proxy(server, to_server=Faults(delay_ms=300.0), max_queue=10) as p:
        for i in range(40):
            client.sendto(b"q%d" % i, ("127.0.0.1", p.port))
        got = _recv_all(server, quiet_s=0.5)
        st = p.snapshot()
    assert len(got) == 10 and st.to_server.queue_full == 30


def test_latest_client_takes_over(pair) -> None:
    client, server = pair
    other = _sock()
    try:
        with _proxy(server) as p:
            via = _handshake(client, server, p)
            other.sendto(b"new", ("127.0.0.1", p.port))
            assert server.recvfrom(100)[0] == b"new"
            server.sendto(b"to-new", via)
            assert other.recvfrom(100)[0] == b"to-new"
            assert p.snapshot().client_changes == 1
    finally:
        other.close()


def test_stop_is_prompt_and_frees_the_port(pair) -> None:
    _, server = pair
    p = _proxy(server, to_server=Faults(delay_ms=1000.0))
    port = p.port
    t0 = time.monotonic()
    p.stop()
    assert time.monotonic() - t0 < 1.0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # free again


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="drop"):
        FaultProxy("127.0.0.1:0", "127.0.0.1:9", to_server=Faults(drop=1.5))
    with pytest.raises(ValueError, match="delay_ms"):
        FaultProxy("127.0.0.1:0", "127.0.0.1:9", to_client=Faults(delay_ms=-1))
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_addr("localhost")


def test_command_line(pair) -> None:
    client, server = pair
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    fwd = server.getsockname()[1]
    p = subprocess.Popen(
        [sys.executable, "-m", "quadsil.faultproxy", "--listen", f"127.0.0.1:{port}",
         "--forward", f"127.0.0.1:{fwd}", "--drop", "0", "--to-server-duplicate", "1",
         "--delay-ms", "1", "--seed", "5", "--duration", "1.5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        end = time.monotonic() + 5
        got: list[bytes] = []
        while time.monotonic() < end and not got:
            client.sendto(b"x", ("127.0.0.1", port))
            got = _recv_all(server, quiet_s=0.1)
        assert got[:2] == [b"x", b"x"], got  # duplicated by the to-server override
        out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate(timeout=5)
    assert p.returncode == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("faultproxy: stats "))
    stats = json.loads(line.removeprefix("faultproxy: stats "))
    assert stats["to_server"]["duplicated"] >= 1 and stats["to_client"]["duplicated"] == 0
    bad = subprocess.run(
        [sys.executable, "-m", "quadsil.faultproxy", "--listen", "x", "--forward", "y"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert bad.returncode == 2 and "HOST:PORT" in bad.stderr
