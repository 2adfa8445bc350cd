"""The zenoh telemetry tap against a real subscriber session on loopback (free TCP port,
multicast scouting off): rates, schema, queryable, liveliness, a stalled consumer, close."""

from __future__ import annotations

import inspect
import json
import math
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from autopilot.telemetry import (
    NullTelemetry,
    Telemetry,
    TelemetryConfig,
    TelemetryError,
    TopicRates,
    open_telemetry,
    with_flags,
    zenoh_config,
)
from autopilot.telemetry_schema import (
    ENVELOPE_FIELDS,
    SCHEMA_VERSION,
    STATE_FIELDS,
    TOPIC_FIELDS,
    check_payload,
    control_payload,
    observer_payload,
    reference_payload,
    state_payload,
    status_payload,
    timing_payload,
)
from autopilot.timing import LoopTiming
from autopilot.types import ControlOutput, Reference, VehicleState
from quadsil.tomlconfig import from_dict
from quadsil.wire import TELEMETRY_TOPICS, ZENOH_ENDPOINT
from tests.conftest import free_tcp_port

SYSID = 7


class Received:
    """Samples collected by a subscriber callback (zenoh's thread), with arrival times."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[float, str, dict]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        doc = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.items.append((time.monotonic(), str(sample.key_expr), doc))

    def topic(self, topic: str) -> list[dict]:
        key = f"quadsil/{SYSID}/{topic}"
        with self.lock:
            return [d for _, k, d in self.items if k == key]

    def wait_for(self, topic: str, n: int, timeout_s: float = 3.0) -> list[dict]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = self.topic(topic)
            if len(got) >= n:
                return got
            time.sleep(0.01)
        return self.topic(topic)


def subscriber_session(endpoint: str) -> zenoh.Session:
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(c)


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_tcp_port()}"


@pytest.fixture
def tap(endpoint: str) -> Iterator[Telemetry]:
    tel = Telemetry(SYSID, TelemetryConfig(listen=(endpoint,)))
    yield tel
    tel.close()


@pytest.fixture
def sub(endpoint: str, tap: Telemetry) -> Iterator[tuple[zenoh.Session, Received]]:
    session = subscriber_session(endpoint)
    rx = Received()
    s = session.declare_subscriber(f"quadsil/{SYSID}/*", rx)
    # The subscription must reach the publishers before samples count: wait until every
    # topic's publisher is matched (only the state one was waited for, and at load 10 the
    # other topics' first samples were lost).
    deadline = time.monotonic() + 10.0
    while not all(p.matching_status for p in tap._pubs) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert all(p.matching_status for p in tap._pubs), "subscriber never matched a publisher"
    yield session, rx
    s.undeclare()
    session.close()


def sample_outputs() -> tuple[VehicleState, VehicleState, Reference, ControlOutput]:
    est = VehicleState((1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.01, -0.02, 1.5), (0.0, 0.0, 0.1))
    truth = VehicleState((1.01, 2.0, 2.99), (0.1, 0.2, 0.3), (0.011, -0.02, 1.5))
    ref = Reference((0.0, 0.0, 2.0), yaw_rad=0.5)
    out = ControlOutput(
        (9.8, 0.5, -0.25, 9.0),
        (9.0, 0.5, -0.25, 8.0),
        {
            "e1": (0.1, 0.2, 0.3),
            "lambda1": (0.0, 0.0, -0.1),
            "phi_d": 0.01,
            "D_t_hat": (0.5, 0.5, 0.5),
            "D_tau_hat": (2.0, 2.0, math.nan),
            "W1_norm": 0.3,
        },
    )
    return est, truth, ref, out


def test_state_arrives_at_the_configured_rate(tap: Telemetry, sub):
    """Real-time clock, 500 Hz loop, state at 100 Hz: count what arrives in a 1 s window."""
    _, rx = sub
    est = sample_outputs()[0]
    t0 = time.monotonic()
    next_tick = t0
    while (now := time.monotonic()) < t0 + 1.6:
        t = now - t0
        if tap.should_publish("state", t):
            tap.publish("state", t, state_payload(est, None, "truth"))
        next_tick += 0.002
        time.sleep(max(0.0, next_tick - time.monotonic()))
    time.sleep(0.2)
    with rx.lock:
        got = [(a - t0, d["t_s"]) for a, k, d in rx.items if k.endswith("/state")]
    # 100 per second of autopilot clock. A sample is lost only if the loop wakes more than a
    # whole 10 ms period late (then the schedule restarts), which a loaded 2-core machine
    # may do a few times: -10 % is generous, yet catches a wrong period or a stall.
    in_window = [ts for _, ts in got if 0.3 <= ts < 1.3]
    assert 90 <= len(in_window) <= 101, len(in_window)
    # ... and they arrive live, not in a burst at the end
    lags = sorted(a - ts for a, ts in got)
    assert lags[len(lags) // 2] < 0.05, lags[len(lags) // 2]
    seqs = [d["seq"] for d in rx.topic("state")]
    # nothing lost and in order from the first sample the subscriber saw: the first few may
    # go out before zenoh has matched the subscriber (seen at load 10: it began at seq 3),
    # which the 0.3 s margin of the window above allows for
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), seqs[:5]
    assert tap.dropped == 0


def test_decimation_by_the_autopilot_clock(tap: Telemetry):
    """Synthetic lockstep clock: 10 s at 500 Hz gives exactly rate * 10 samples per topic,
    status also on every change, and a clock that jumps back restarts the schedule."""
    dt = 0.002
    changes = {1001, 1201, 1202}  # status changes here, between the 2 Hz samples
    armed = False
    for k in range(5000):
        t = k * 2000 * 1e-6  # as from HIL_SENSOR.time_usec
        if k in changes:
            armed = not armed
        for topic in ("state", "reference", "control", "observer", "timing"):
            if tap.should_publish(topic, t):
                assert tap.publish(topic, t, {"k": k})
        tap.publish("status", t, status_payload(armed, "hold"))  # the tap decides
    pub = tap.stats()["published"]
    assert pub["state"] == 1000
    assert pub["reference"] == pub["control"] == pub["observer"] == 500
    assert pub["timing"] == 100
    assert pub["status"] == 20 + len(changes)
    # a plant reset: time goes back to 0, the next sample is due at once
    assert tap.should_publish("state", 0.0)
    assert tap.publish("state", 0.0, {"k": -1})
    assert not tap.should_publish("state", dt)
    assert tap.should_publish("state", 0.01)
    # forced out of schedule (reference: last at 9.98 s, next due at 10.0 s), without
    # shifting the schedule
    assert not tap.should_publish("reference", 9.999)
    assert not tap.publish("reference", 9.999, {"k": 0})
    assert tap.publish("reference", 9.999, {"k": 0}, force=True)
    assert not tap.should_publish("reference", 9.9995)
    assert tap.should_publish("reference", 10.0)
    with pytest.raises(KeyError):
        tap.should_publish("nope", 0.0)


def test_rate_zero_turns_a_topic_off(endpoint: str):
    cfg = TelemetryConfig(listen=(endpoint,), rates=TopicRates(observer_hz=0.0))
    with Telemetry(SYSID, cfg) as tel:
        assert not any(tel.should_publish("observer", k * 0.002) for k in range(1000))
        assert tel.should_publish("state", 0.0)
        assert tel.publish("observer", 5.0, {"x": 1}, force=True)  # forced: still goes out
        assert not tel.should_publish("observer", 1.0)  # ... and does not re-enable it


def test_every_topic_payload_matches_the_schema_field_by_field(tap: Telemetry, sub):
    _, rx = sub
    est, truth, ref, out = sample_outputs()
    lt = LoopTiming(500.0)
    for k in range(20):
        lt.tick(k * 0.002)
        lt.add("controller_us", 50.0)
    t = 12.5
    tap.publish("state", t, state_payload(est, truth, "ekf"))
    tap.publish("reference", t, reference_payload(ref, "hold"))
    tap.publish("control", t, control_payload(out, "ft"))
    tap.publish("observer", t, observer_payload(out, "ft"))
    tap.publish("timing", t, timing_payload(lt))
    tap.publish("status", t, status_payload(True, "hold", None, True, True))
    docs = {topic: rx.wait_for(topic, 1, timeout_s=10.0) for topic in TELEMETRY_TOPICS}
    for topic, got in docs.items():
        assert len(got) == 1, topic
        d = got[0]
        assert check_payload(topic, d) == [], (topic, d)
        assert d["schema"] == SCHEMA_VERSION and d["sysid"] == SYSID and d["topic"] == topic
        assert d["seq"] == 1 and d["t_s"] == t
        assert list(d)[: len(ENVELOPE_FIELDS)] == list(ENVELOPE_FIELDS)  # envelope first
    s = docs["state"][0]
    assert s["estimator"] == "ekf"
    for part, vs in (("estimate", est), ("truth", truth)):
        assert set(s[part]) == set(STATE_FIELDS)
        for name in STATE_FIELDS:
            assert s[part][name] == list(getattr(vs, name)), (part, name)
    r = docs["reference"][0]
    assert r["position_m"] == [0.0, 0.0, 2.0] and r["yaw_rad"] == 0.5 and r["source"] == "hold"
    c = docs["control"][0]
    assert c["u_commanded"] == [9.8, 0.5, -0.25, 9.0]
    assert c["u_applied"] == [9.0, 0.5, -0.25, 8.0]
    assert c["saturated"] == [True, False, False, True]
    assert set(c["internals"]) == {"e1", "lambda1", "phi_d"}
    o = docs["observer"][0]
    assert o["signals"]["D_t_hat"] == [0.5, 0.5, 0.5]
    assert o["signals"]["D_tau_hat"] == [2.0, 2.0, None]  # NaN -> null: valid JSON
    assert o["signals"]["W1_norm"] == 0.3
    tm = docs["timing"][0]
    assert tm["controller_us"]["n"] == 20 and tm["controller_us"]["p50"] == pytest.approx(50.5)
    assert tm["telemetry_dropped"] == 0 and tm["iterations"] == 20
    assert tm["estimator_us"] == {
        "n": 0,
        "p50": None,
        "p90": None,
        "p99": None,
        "p999": None,
        "max": None,
    }  # no samples: NaN -> null
    st = docs["status"][0]
    assert st == {**st, "armed": True, "mode": "hold", "failsafe": None, "lockstep": True}
    assert set(TOPIC_FIELDS) == set(TELEMETRY_TOPICS)


def test_queryable_answers_with_the_latest_samples(tap: Telemetry, sub):
    session, rx = sub
    est = sample_outputs()[0]
    assert list(session.get(f"quadsil/{SYSID}/state", timeout=2.0)) == []  # nothing yet
    for k in range(5):
        tap.publish("state", k * 0.01, state_payload(est, None, "truth"))
    tap.publish("status", 0.04, status_payload(False, "disarmed"))
    rx.wait_for("state", 5)
    replies = list(session.get(f"quadsil/{SYSID}/state", timeout=2.0))
    assert len(replies) == 1 and replies[0].ok is not None
    assert str(replies[0].ok.key_expr) == f"quadsil/{SYSID}/state"
    doc = json.loads(replies[0].ok.payload.to_bytes())
    assert doc["seq"] == 5 and doc["t_s"] == pytest.approx(0.04)
    assert doc == tap.latest("state")
    every = list(session.get(f"quadsil/{SYSID}/*", timeout=2.0))
    keys = sorted(str(r.ok.key_expr) for r in every if r.ok is not None)
    assert keys == [f"quadsil/{SYSID}/state", f"quadsil/{SYSID}/status"]
    assert list(session.get("quadsil/99/state", timeout=0.5)) == []  # other vehicles: none


def test_liveliness_token_while_open_and_gone_after_close(endpoint: str):
    tel = Telemetry(SYSID, TelemetryConfig(listen=(endpoint,)))
    session = subscriber_session(endpoint)
    try:
        events: list[zenoh.SampleKind] = []
        seen = threading.Event()
        gone = threading.Event()

        def on_alive(s: zenoh.Sample) -> None:
            assert str(s.key_expr) == f"quadsil/{SYSID}/alive"
            events.append(s.kind)
            (seen if s.kind == zenoh.SampleKind.PUT else gone).set()

        ls = session.liveliness().declare_subscriber(
            f"quadsil/{SYSID}/alive", on_alive, history=True
        )
        assert seen.wait(3.0), "the token never appeared"
        assert len(list(session.liveliness().get(f"quadsil/{SYSID}/alive", timeout=2.0))) == 1
        t0 = time.monotonic()
        tel.close()
        assert time.monotonic() - t0 < 1.0
        assert gone.wait(3.0), "the token did not disappear on close"
        assert events == [zenoh.SampleKind.PUT, zenoh.SampleKind.DELETE]
        assert list(session.liveliness().get(f"quadsil/{SYSID}/alive", timeout=1.0)) == []
        ls.undeclare()
    finally:
        tel.close()
        session.close()


def test_full_queue_drops_oldest_counts_and_publish_stays_fast(endpoint: str):
    """Stall the consumer (a put that never returns); publish() must neither block nor slow
    down, the queue keeps the newest samples, and the worker resumes afterwards."""
    cfg = TelemetryConfig(listen=(endpoint,), queue_size=50, close_timeout_s=2.0)
    tel = Telemetry(SYSID, cfg)
    session = subscriber_session(endpoint)
    rx = Received()
    s = session.declare_subscriber(f"quadsil/{SYSID}/state", rx)
    entered, release = threading.Event(), threading.Event()
    real_send = tel._send

    def stalled_send(*item):
        entered.set()
        release.wait(10.0)
        real_send(*item)

    tel._send = stalled_send  # type: ignore[method-assign]
    try:
        deadline = time.monotonic() + 3.0
        while not tel._pubs[0].matching_status and time.monotonic() < deadline:
            time.sleep(0.01)
        payload = {"x": 1.0, "v": (0.0, 0.0, 0.0)}
        assert tel.publish("state", 0.0, payload)
        assert entered.wait(2.0)  # the worker holds sample 1 and is stuck
        n = 2000
        costs = []
        for k in range(1, n + 1):
            a = time.perf_counter()
            tel.publish("state", k * 0.01, payload)
            costs.append(time.perf_counter() - a)
        assert tel.dropped == n - cfg.queue_size
        assert tel.stats()["queued"] == cfg.queue_size
        costs.sort()
        # measured ~1 us; a blocking put would take the whole stall (10 s); the max allows
        # for the OS preempting the test on a loaded 2-core machine
        assert costs[len(costs) // 2] < 20e-6, costs[len(costs) // 2]
        assert costs[-1] < 50e-3, costs[-1]
        release.set()
        got = rx.wait_for("state", 1 + cfg.queue_size)
        seqs = [d["seq"] for d in got]
        assert seqs == [1, *range(n + 2 - cfg.queue_size, n + 2)]  # the newest 50 survive
    finally:
        release.set()
        s.undeclare()
        session.close()
        tel.close()


def test_close_is_bounded_even_with_a_stuck_worker(endpoint: str):
    tel = Telemetry(SYSID, TelemetryConfig(listen=(endpoint,)))
    release = threading.Event()
    tel._send = lambda *item: release.wait(10.0)  # type: ignore[method-assign]
    try:
        tel.publish("state", 0.0, {"x": 1})
        time.sleep(0.05)
        t0 = time.monotonic()
        tel.close(timeout_s=0.5)
        assert time.monotonic() - t0 < 0.9
        assert tel.closed and not tel.publish("status", 1.0, {}, force=True)
        tel.close()  # idempotent
    finally:
        release.set()


def test_null_telemetry_has_the_same_api_and_does_nothing():
    for name, member in inspect.getmembers(Telemetry, callable):
        if name.startswith("_") and name not in ("__enter__", "__exit__"):
            continue
        assert hasattr(NullTelemetry, name), name
        null_sig = inspect.signature(getattr(NullTelemetry, name))
        assert null_sig.parameters == inspect.signature(member).parameters, name
    null = open_telemetry(SYSID, TelemetryConfig(enabled=False))
    assert isinstance(null, NullTelemetry)
    assert not null.should_publish("state", 0.0)
    assert not null.publish("state", 0.0, {}, force=True)
    with null:
        pass


def test_session_configuration(tmp_path, endpoint: str):
    def get(zc: zenoh.Config, key: str):
        return json.loads(zc.get_json(key))

    default = zenoh_config(TelemetryConfig())
    assert get(default, "mode") == "peer"
    assert get(default, "scouting/multicast/enabled") is False
    assert get(default, "scouting/gossip/enabled") is False
    assert get(default, "listen/endpoints") == [ZENOH_ENDPOINT]
    # a zenoh JSON5 file is used as is; explicit flags override its endpoints
    port = endpoint.rsplit(":", 1)[1]
    f = tmp_path / "zenoh.json5"
    f.write_text(
        "{ mode: 'peer', // comments are JSON5\n"
        f"  listen: {{ endpoints: ['tcp/127.0.0.1:{port}'] }},\n"
        "  scouting: { multicast: { enabled: false } } }\n"
    )
    cfg = with_flags(TelemetryConfig(), zenoh_config=str(f))
    assert get(zenoh_config(cfg), "listen/endpoints") == [f"tcp/127.0.0.1:{port}"]
    with Telemetry(SYSID, cfg) as tel:
        session = subscriber_session(endpoint)
        try:
            tel.publish("status", 0.0, status_payload(False, "disarmed"))
            time.sleep(0.1)
            assert len(list(session.get(f"quadsil/{SYSID}/status", timeout=2.0))) == 1
        finally:
            session.close()
    over = with_flags(cfg, listen=["tcp/127.0.0.1:1"], connect=["tcp/127.0.0.1:2"])
    zc = zenoh_config(over)
    assert get(zc, "listen/endpoints") == ["tcp/127.0.0.1:1"]
    assert get(zc, "connect/endpoints") == ["tcp/127.0.0.1:2"]
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(TelemetryError, match=r"bad\.json5"):
        zenoh_config(with_flags(TelemetryConfig(), zenoh_config=str(bad)))
    with pytest.raises(ValueError, match="endpoint"):
        with_flags(TelemetryConfig(), listen=["localhost"])


def test_parameter_table_loads_through_tomlconfig():
    cfg = from_dict(
        TelemetryConfig,
        {"listen": ["tcp/127.0.0.1:7448"], "rates": {"state_hz": 50.0}, "queue_size": 64},
        source="autopilot.toml",
    )
    assert cfg.listen == ("tcp/127.0.0.1:7448",) and cfg.rates.state_hz == 50.0
    assert cfg.rates.timing_hz == 10.0 and cfg.queue_size == 64
    with pytest.raises(ValueError, match=r"autopilot.toml: rates.state_hz: must be >= 0"):
        from_dict(TelemetryConfig, {"rates": {"state_hz": -1.0}}, source="autopilot.toml")
    with pytest.raises(ValueError, match="on_change"):
        from_dict(TelemetryConfig, {"on_change": ["bogus"]}, source="autopilot.toml")


def test_listen_port_in_use_is_a_clear_error(tap: Telemetry, endpoint: str):
    with pytest.raises(TelemetryError, match="cannot open"):
        Telemetry(SYSID + 1, TelemetryConfig(listen=(endpoint,)))


def test_docs_describe_the_schema_and_the_config():
    """docs/telemetry.md names every field and config key, and its zenoh examples load."""
    import dataclasses
    import re
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "telemetry.md").read_text()
    fields = set(ENVELOPE_FIELDS) | set(STATE_FIELDS)
    for topic, tf in TOPIC_FIELDS.items():
        assert f"`quadsil/<sysid>/{topic}`" in doc, topic
        fields |= set(tf)
    for name in fields:
        assert f"`{name}`" in doc, name
    for f in dataclasses.fields(TelemetryConfig):
        if f.name != "rates":
            assert f"`{f.name}`" in doc, f.name
    rates = TopicRates()
    row = ", ".join(f"{rates.hz(t):g}" for t in TELEMETRY_TOPICS)
    assert f"| {row} |" in doc, row
    blocks = re.findall(r"```json5\n(.*?)```", doc, flags=re.S)
    assert len(blocks) == 3  # autopilot, watcher, access control
    for text in blocks:
        zenoh.Config.from_json5(text)  # raises on an unknown key or value
    assert "BENCH_FIGURES" not in doc
