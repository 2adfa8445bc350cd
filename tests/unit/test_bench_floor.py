"""The reference probe's figures, /proc/stat steal and the ours/the machine's verdicts."""

from __future__ import annotations

import math
import threading

import pytest

from groundstation.bench import floor as bf
from tests.conftest import free_udp_port


def test_period_summary_of_a_regular_stream_with_one_stall() -> None:
    dt = 0.002
    arrivals = [k * dt for k in range(100)]
    arrivals = arrivals[:50] + [t + 0.005 for t in arrivals[50:]]  # one 5 ms late arrival
    s = bf.period_summary(arrivals, dt)
    assert s["n"] == 99
    assert s["p50"] == pytest.approx(0.0, abs=1e-6)
    assert s["max"] == pytest.approx(5000.0, abs=0.1)  # |7 ms - 2 ms|
    assert s["misses"] == 1  # 7 ms > 2 periods
    assert len(s["errors_us"]) == 99


def test_summarize_pools_exactly() -> None:
    a, b = [1.0] * 98 + [300.0, 900.0], [2.0] * 100
    pooled = bf.summarize(a + b, 0.002)
    assert pooled["n"] == 200 and pooled["max"] == 900.0
    assert pooled["p99"] == 2.0  # rank 198 of 200: the last of the 2.0s
    assert pooled["p999"] == 900.0
    assert pooled["misses"] == 0


def test_nearest_rank_empty_is_nan() -> None:
    assert math.isnan(bf.nearest_rank([], 50.0))


STAT = """cpu  100 0 50 800 10 0 5 {steal} 0 0
cpu0 50 0 25 400 5 0 2 {steal} 0 0
intr 1
"""


def test_steal_fraction_from_proc_stat() -> None:
    before = bf.read_cpu_times(STAT.format(steal=20))
    after_text = f"cpu  200 0 100 1600 20 0 10 {20 + 70} 0 0\n"
    after = bf.read_cpu_times(after_text)
    assert before == bf.CpuTimes(total=100 + 50 + 800 + 10 + 5 + 20, steal=20)
    # total grew by 985 jiffies, of which 70 stolen
    assert bf.steal_fraction(before, after) == pytest.approx(70 / (after.total - before.total))
    assert bf.steal_fraction(after, before) is None
    assert bf.read_cpu_times("nothing here") is None


def test_verdicts_ours_when_beyond_the_probe_by_the_margin() -> None:
    probe = {"p50": 20.0, "p99": 150.0, "max": 900.0, "misses": 0}
    v = bf.verdicts({"p50": 25.0, "p99": 190.0, "max": 5800.0, "misses": 1}, probe)
    assert v["p50"]["verdict"] == "the machine's"
    assert v["p99"]["verdict"] == "the machine's"  # 190 <= 150 + 50
    assert v["max"]["verdict"] == "ours"  # 5.8 ms > 0.9 + 1 ms
    assert v["misses"]["verdict"] == "ours"
    v = bf.verdicts({"p50": 25.0, "p99": 201.0, "max": 1800.0, "misses": 0}, probe)
    assert v["p99"]["verdict"] == "ours" and v["max"]["verdict"] == "the machine's"
    assert v["misses"]["verdict"] == "none"


def test_verdicts_the_machines_when_the_probe_saw_the_same() -> None:
    probe = {"p50": 20.0, "p99": 400.0, "max": 5600.0, "misses": 2}
    v = bf.verdicts({"p50": 22.0, "p99": 420.0, "max": 5900.0, "misses": 2}, probe)
    assert {k: d["verdict"] for k, d in v.items()} == {
        "p50": "the machine's", "p99": "the machine's", "max": "the machine's",
        "misses": "the machine's"}  # fmt: skip
    v = bf.verdicts({"p50": 22.0, "p99": 420.0, "max": 5900.0, "misses": 3}, probe)
    assert v["misses"]["verdict"] == "ours (some the machine's)"


CYCLIC = """# /dev/cpu_dma_latency set to 0us
000000 000000
000001 000010
000002 000080
000003 000009
000050 000001
# Total: 000000100
# Min Latencies: 00001
# Avg Latencies: 00002
# Max Latencies: 00050
# Histogram Overflows: 00000
"""


def test_parse_cyclictest_histogram() -> None:
    c = bf.parse_cyclictest(CYCLIC)
    assert c == {"n": 100, "p50": 2.0, "p99": 3.0, "max": 50.0, "overflows": 0}
    assert bf.parse_cyclictest("T: 0 ( 1) P:0 I:2000 C: 10 Min: 1 Act: 2 Avg: 2 Max: 5") is None
    args = bf.cyclictest_args(500.0, 3.2, 1, 50)
    assert args[1:] == ["-q", "-m", "-t", "1", "-i", "2000", "-D", "3", "-h", "20000",
                        "-a", "1", "-p", "50"]  # fmt: skip
    assert bf.cyclictest_args(1000.0, 1, None, None)[-2:] == ["--policy", "other"]


def test_probe_pair_over_loopback_counts_every_datagram() -> None:
    """The two loops for real, briefly, at 200 Hz: every datagram arrives and the errors are
    bounded by the window (a generous bound: the machine may be busy)."""
    port = free_udp_port()
    out: dict = {}
    sock = bf.bind_receiver(port)  # bound before the first send
    recv = threading.Thread(target=lambda: out.update(bf.receive(sock, 200.0, 0.5)))
    recv.start()
    sent = bf.run_sender(port, 200.0, 0.5)
    recv.join(5.0)
    assert sent == 100
    assert out["n"] == 99  # intervals between 100 arrivals
    assert out["max"] < 500_000.0  # below the window: a regression to "nothing arrives" fails


def test_attribute_in_time_by_shared_lateness() -> None:
    probe = [[10.0, 5000.0], [20.0, 2000.0]]  # the probe was 5 ms late ending at t = 10 s
    ev = bf.attribute([[10.0005, 5200.0], [20.005, 16000.0], [30.0, 6000.0]], probe)
    assert [e["verdict"] for e in ev] == ["the machine's", "ours", "ours"]
    assert ev[0]["shared_us"] == pytest.approx(4700.0, abs=1.0)  # [5.3, 10.0005] vs [5, 10] ms
    assert ev[1]["shared_us"] == pytest.approx(2000.0, abs=1.0)  # 2 of 16 ms: not enough
    v = bf.verdicts({"p50": 1.0, "p99": 2.0, "max": 16000.0, "misses": 3},
                    {"p50": 1.0, "p99": 2.0, "max": 5000.0, "misses": 2}, ev, 0.004)
    assert v["max"]["verdict"] == "ours" and v["max"]["judged"] == "in time"
    assert v["misses"] == {"ours": 2, "the_machines": 1, "probe": 2, "verdict": "both"}
