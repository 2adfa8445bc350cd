"""Missing and stale sensor steps (issue #15): what a lost HIL_SENSOR, or a backlog of them on
a CPU-starved machine, does to the gyro low-pass, the controller's time step and the loop.

- A lost sample is one 4 ms interval at 500 Hz: the gyro low-pass must not re-tune to 250 Hz
  for it (it did, and threw the filtered rate to 2.8x the true one for a sample).
- The controller advances its observers by the autopilot time since its last update, not one
  period, after a lost step.
- In real time, a drain holding three or more HIL_SENSORs fuses and answers all of them but
  ticks only the newest (a tick per queued sample costs ~5x its fusion and kept a slowed
  autopilot behind).
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot import cli
from autopilot.estimation.output import RETUNE_AFTER, GyroLowPass
from autopilot.flight.logic import LANDED_IN_AIR
from autopilot.loop import MAX_CONTROL_DT_S, controller_dt_s
from tests.conftest import free_udp_port

PERIOD_S = 0.002  # 500 Hz
RATE_RADPS = (0.5, -0.3, 0.2)  # a steady body rate, FRD


def test_a_lost_imu_sample_leaves_the_filtered_rate_alone() -> None:
    f = GyroLowPass(40.0, 500.0)
    for _ in range(100):
        f.apply(RATE_RADPS, PERIOD_S)
    # One sample lost: a 4 ms interval, then on schedule again. A constant rate stays constant
    # through a filter of unit DC gain whatever the interval; before the fix it re-tuned to
    # 250 Hz and back, and the kept state gave 1.42 rad/s for 0.5 on the first sample.
    out = [f.apply(RATE_RADPS, dt) for dt in [2 * PERIOD_S] + [PERIOD_S] * 20]
    worst = max(abs(y[i] - RATE_RADPS[i]) for y in out for i in range(3))
    assert worst < 1e-9, worst
    assert f.sample_hz == 500.0


def test_a_real_rate_change_is_followed_without_a_jump() -> None:
    f = GyroLowPass(40.0, 500.0)
    for _ in range(100):
        f.apply(RATE_RADPS, PERIOD_S)
    out = [f.apply(RATE_RADPS, 0.001) for _ in range(3 * RETUNE_AFTER)]  # the plant at 1 kHz
    assert f.sample_hz == pytest.approx(1000.0)
    worst = max(abs(y[i] - RATE_RADPS[i]) for y in out for i in range(3))
    assert worst < 1e-9, worst  # re-primed to the last output: continuous


def test_controller_dt_is_the_time_since_its_last_update() -> None:
    p = PERIOD_S
    assert controller_dt_s(None, 1.0, p) == p  # after a reset: one period
    assert controller_dt_s(1.0, 1.002, p) == p  # on schedule: exactly the period
    assert controller_dt_s(1.0, 1.004, p) == pytest.approx(0.004)  # one step lost
    assert controller_dt_s(1.0, 1.5, p) == MAX_CONTROL_DT_S  # a stall: bounded
    assert controller_dt_s(1.0, 1.0, p) == p  # never zero or negative


def hil_sensor(time_usec: int):
    # At rest, level, FRD: specific force -g on z; a plausible magnetic field.
    return mavlink.MAVLink_hil_sensor_message(
        time_usec, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0, 20.0,
        0x1FFF, 0,
    )  # fmt: skip


@pytest.fixture(params=["realtime", "lockstep"])
def ap(request):
    mode = ["--realtime"] if request.param == "realtime" else []
    args = cli.parse_args(
        [*mode, "--no-zenoh", "--gcs", "none", "--api", "none", "--rate", "500",
         "--plant", f"udpout:127.0.0.1:{free_udp_port()}"]
    )  # fmt: skip
    ap, _ = cli.build(args)
    sent: list[int] = []
    inner = ap.plant.send_fast
    ap.plant.send_fast = lambda codec, usec, *rest: (sent.append(usec), inner(codec, usec, *rest))
    ap.sent = sent
    yield ap
    ap.close()


class RecordingController:
    """The real controller, with the dt of every update recorded."""

    def __init__(self, inner) -> None:
        self.inner, self.params, self.dts = inner, inner.params, []

    def update(self, t_s, state, ref, dt_s):
        self.dts.append(dt_s)
        return self.inner.update(t_s, state, ref, dt_s)

    def finish(self) -> None:
        self.inner.finish()

    def reset(self) -> None:
        self.inner.reset()


def test_a_lost_sensor_step_advances_the_controller_two_periods(ap) -> None:
    rec = RecordingController(ap.controller)
    ap.replace_controller(rec, "recording")
    ap.flight.arm(True, force=True)
    ap.flight.landed_state = LANDED_IN_AIR  # flying: the controller runs every tick
    for k in [0, 1, 2, 4, 5]:  # step 3 lost on the way
        ap.on_sensor(hil_sensor(k * 2000))
    assert rec.dts == pytest.approx([PERIOD_S, PERIOD_S, PERIOD_S, 2 * PERIOD_S, PERIOD_S])


def test_a_backlog_is_fused_and_answered_but_only_the_newest_ticked_in_real_time(ap) -> None:
    ap.on_plant_messages([hil_sensor(0)])
    backlog = [hil_sensor(k * 2000) for k in range(1, 6)]
    imu_before = ap.estimator.counters["imu"]
    ap.on_plant_messages(backlog)
    c = ap.counters
    assert c.sensors == 6
    assert ap.estimator.counters["imu"] - imu_before == 5, "every sample fused"
    assert ap.sent == [0, 2000, 4000, 6000, 8000, 10000], "every sample answered"
    if ap.lockstep:
        assert c.control_ticks == 6 and c.backlog_sensors == 0
    else:
        assert c.control_ticks == 2 and c.backlog_sensors == 4, "real time: the newest ticked"
    # two at once (the plant catching up one late step): both ticked
    ap.on_plant_messages([hil_sensor(12000), hil_sensor(14000)])
    assert c.control_ticks == (8 if ap.lockstep else 4)
    # a re-sent step in a backlog is answered again, not fused
    ap.on_plant_messages([hil_sensor(14000), hil_sensor(16000), hil_sensor(18000)])
    assert c.duplicate_sensors == 1 and ap.sent[-3:] == [14000, 16000, 18000]


def test_an_overtaken_sensor_step_is_dropped_not_taken_for_a_restart(ap) -> None:
    # autopilot.loop.sensor_time_kind classifies (tests/unit/test_sensor_time.py); here the loop
    # acts on it, also from the real-time backlog path
    ap.flight.arm(True, force=True)
    ap.flight.landed_state = LANDED_IN_AIR
    for k in range(4):
        ap.on_sensor(hil_sensor(k * 2000))
    imu = ap.estimator.counters["imu"]
    sent = len(ap.sent)
    # step 1 again, queued behind step 3 and behind a newer one in the same drain (reordered):
    # taken for a time jump it reset the estimator and disarmed the vehicle in flight
    ap.on_plant_messages([hil_sensor(2000), hil_sensor(8000)])
    c = ap.counters
    assert c.stale_sensors == 1 and c.time_jumps == 0 and ap.flight.armed
    assert ap.estimator.counters["imu"] == imu + 1, "the late one not fused, the next one is"
    assert ap.sent[sent:] == [8000], "no answer to the late one"
    restart = hil_sensor(0)  # a restarted plant: time back to 0 with the reset bit
    restart.fields_updated |= 1 << 31
    ap.on_plant_messages([restart])
    assert c.time_jumps == 1 and not ap.flight.armed
