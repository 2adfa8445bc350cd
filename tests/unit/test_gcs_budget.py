"""The stream budget of a GCS link (autopilot/mavlink/budget.py) and the endpoint applying it
(gcs.GcsEndpoint): PX4's rate multiplier and RADIO_STATUS handling, and the table in
docs/wire-contract.md."""

from __future__ import annotations

import math
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from autopilot.mavlink import budget, streams
from autopilot.mavlink.gcs import GcsEndpoint

DOC = (Path(__file__).resolve().parents[2] / "docs" / "wire-contract.md").read_text()
NETWORK_HZ = {n: hz for n, (hz, _) in streams.STREAMS.items()}


def test_the_radio_table_covers_every_stream() -> None:
    assert set(budget.RADIO_HZ) == set(streams.STREAMS)


def test_at_57600_baud_the_radio_rates_fit_half_the_line_and_the_network_ones_do_not() -> None:
    line, data_rate = budget.line_bytes_per_s(57600), budget.default_data_rate(57600)
    assert (line, data_rate) == (5760, 2880)
    p = budget.plan(data_rate, budget.RADIO_HZ, 1.0)
    assert p.mult == 1.0 and p.bytes_per_s <= data_rate
    assert budget.stream_bytes_per_s(NETWORK_HZ) > line  # why a radio link needs the budget


@pytest.mark.parametrize("baud", [9600, 19200, 38400])
def test_slower_links_scale_every_stream_but_the_heartbeat_to_the_budget(baud) -> None:
    data_rate = budget.default_data_rate(baud)
    p = budget.plan(data_rate, budget.RADIO_HZ, 1.0)
    assert p.mult < 1.0
    assert p.bytes_per_s == pytest.approx(data_rate, rel=1e-9)
    for name, hz in budget.RADIO_HZ.items():
        assert p.hz[name] == pytest.approx(hz * p.mult)


def test_the_multiplier_never_drops_below_5_percent() -> None:
    assert budget.multiplier(10.0, budget.RADIO_HZ, 1.0) == budget.MULT_MIN
    assert budget.multiplier(1e9, {}, 1.0) == 1.0


def test_signing_makes_every_frame_13_bytes_longer() -> None:
    assert budget.frame_bytes("ATTITUDE", signed=True) - budget.frame_bytes("ATTITUDE") == 13
    assert budget.frame_bytes("ATTITUDE") == 12 + 28


def test_radio_status_txbuf_scales_as_px4_and_times_out() -> None:
    r = budget.RadioThrottle()
    r.update(20, 0.0)
    assert r.mult == pytest.approx(0.8)
    r.update(30, 1.0)
    assert r.mult == pytest.approx(0.8 * 0.975)
    r.update(40, 2.0)  # between 35 and 50: unchanged
    assert r.mult == pytest.approx(0.8 * 0.975)
    r.update(90, 3.0)
    assert r.mult == pytest.approx(0.8 * 0.975 * 1.025)
    for i in range(100):
        r.update(0, 4.0 + i * 0.01)
    assert r.mult == budget.RADIO_MULT_MIN
    assert r.factor(4.0 + budget.RADIO_TIMEOUT_S) == budget.RADIO_MULT_MIN
    assert r.factor(10.0 + budget.RADIO_TIMEOUT_S) == 1.0  # the radio went quiet


def test_the_link_data_rate_comes_from_the_baud_or_the_flag() -> None:
    assert budget.link_data_rate("serial:/dev/ttyUSB0:57600", None) == 2880
    assert budget.link_data_rate("serial:/dev/ttyUSB0", None) == 2880  # 57600 by default
    assert budget.link_data_rate("udpout:127.0.0.1:14550", None) is None
    assert budget.link_data_rate("tcpin:127.0.0.1:5760", 1000.0) == 1000.0
    assert budget.link_data_rate("serial:/dev/ttyUSB0:57600", 0.0) is None


def _endpoint(data_rate: float | None) -> GcsEndpoint:
    signing = SimpleNamespace(sign_outgoing=False)
    return GcsEndpoint(SimpleNamespace(mav=SimpleNamespace(signing=signing)), 1.0,
                       {"ATTITUDE": 50.0}, data_rate)  # fmt: skip


def test_an_endpoint_without_budget_keeps_the_network_rates() -> None:
    ep = _endpoint(None)
    assert ep.hz == {**NETWORK_HZ, "ATTITUDE": 50.0} and ep.plan is None
    ep.radio_status(0, 1.0)  # no budget: a radio's status changes nothing
    assert ep.hz["ATTITUDE"] == 50.0


def test_a_budgeted_endpoint_scales_requests_and_follows_the_radio() -> None:
    ep = _endpoint(2880.0)
    assert ep.hz == budget.RADIO_HZ and ep.plan.mult == 1.0
    assert ep.rates["ODOMETRY"].period == math.inf  # off on a radio, as PX4
    # a client asks for ATTITUDE at 200 Hz: granted, but everything scales to fit
    assert ep.set_interval(30, 5000)
    assert ep.plan.mult < 1.0 and ep.plan.bytes_per_s == pytest.approx(2880.0)
    assert ep.hz["ATTITUDE"] == pytest.approx(200.0 * ep.plan.mult)
    assert ep.set_interval(30, 0)  # back to the link's default
    assert ep.hz["ATTITUDE"] == budget.RADIO_HZ["ATTITUDE"]
    ep.radio_status(10, 5.0)  # the radio's buffer is nearly full: down 20 %
    assert ep.plan.mult == pytest.approx(0.8)
    assert ep.hz["ATTITUDE"] == pytest.approx(0.8 * budget.RADIO_HZ["ATTITUDE"])
    ep.replan(5.0 + budget.RADIO_TIMEOUT_S + 1.0)  # and quiet since: back to full rates
    assert ep.plan.mult == 1.0


ROW = re.compile(r"^\| ([A-Z_0-9]+) \| (\d+) \| ([\d.]+|off) \| ([\d.]+|off) \|", re.M)


def test_the_budget_table_in_the_doc_is_the_code() -> None:
    rows = {n: (int(b), r, net) for n, b, r, net in ROW.findall(DOC)}
    assert set(rows) == set(budget.RADIO_HZ) | {"HEARTBEAT"}, sorted(rows)

    def hz(v: float) -> str:
        return "off" if v == 0 else f"{v:g}"

    for name, (size, radio, net) in rows.items():
        assert size == budget.frame_bytes(name), name
        if name != "HEARTBEAT":
            assert radio == hz(budget.RADIO_HZ[name]), name
            assert net == hz(NETWORK_HZ[name]), name
    p = budget.plan(2880, budget.RADIO_HZ, 1.0)
    assert f"{p.bytes_per_s:.0f} B/s" in DOC


@pytest.mark.parametrize("value", ["nan", "-1", "inf"])
def test_a_bad_rate_budget_is_refused_before_anything_starts(value, capsys) -> None:
    from autopilot import cli

    assert cli.main(["--gcs-rate-bytes", value, "--no-zenoh"]) == 2
    assert "--gcs-rate-bytes must be >= 0" in capsys.readouterr().err
