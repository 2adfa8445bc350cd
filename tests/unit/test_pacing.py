"""simplant.pacing: lockstep held to F x wall time, on a fake clock (no real sleeping)."""

from __future__ import annotations

import math

import pytest

from simplant.pacing import Pacer, default_speed_factor, parse_speed_factor


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        assert s >= 0.0
        self.t += s


def _run(f: float, step_cost_s: float, steps: int = 5000, dt: float = 0.002) -> tuple[float, Pacer]:
    """Sim time over wall time for `steps` steps, each costing step_cost_s of wall time."""
    c = FakeClock()
    p = Pacer(f, clock=c, sleep=c.sleep)
    t0 = c.t
    for k in range(steps):
        c.t += step_cost_s
        p.pace((k + 1) * dt)
    return steps * dt / (c.t - t0), p


@pytest.mark.parametrize("f", [1.0, 5.0, 0.5])
def test_a_fast_stack_is_held_to_the_speed_factor(f: float) -> None:
    ratio, p = _run(f, step_cost_s=0.0002)  # the stack alone would run 10x
    assert ratio == pytest.approx(f, rel=0.01)
    assert p.slept_s > 0 and p.restarts == 0


def test_max_never_sleeps() -> None:
    ratio, p = _run(math.inf, step_cost_s=0.0002)
    assert ratio == pytest.approx(10.0) and p.slept_s == 0.0


def test_a_slow_stack_runs_as_fast_as_it_can() -> None:
    ratio, p = _run(5.0, step_cost_s=0.001)  # 2x is all it can do
    assert ratio == pytest.approx(2.0, rel=0.01) and p.slept_s == 0.0


def test_a_stall_restarts_the_schedule_instead_of_racing() -> None:
    c = FakeClock()
    p = Pacer(1.0, clock=c, sleep=c.sleep)
    for k in range(100):
        p.pace(k * 0.01)
    c.t += 5.0  # the autopilot stalls 5 s
    p.pace(1.0)
    assert p.restarts == 1
    wall = c.t
    for k in range(1, 101):  # afterwards: real time again, not 5 s of catching up
        p.pace(1.0 + k * 0.01)
    assert c.t - wall == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize(("text", "want"), [("1", 1.0), ("5", 5.0), ("max", math.inf),
                                            ("MAX", math.inf), ("0.5", 0.5)])  # fmt: skip
def test_parse(text: str, want: float) -> None:
    assert parse_speed_factor(text) == want


@pytest.mark.parametrize("text", ["0", "-1", "nan", "fast", ""])
def test_parse_refuses_nonsense(text: str) -> None:
    with pytest.raises(ValueError, match="speed factor"):
        parse_speed_factor(text)


def test_default_from_px4_env() -> None:
    assert default_speed_factor({}) == "1"
    assert default_speed_factor({"PX4_SIM_SPEED_FACTOR": "max"}) == "max"
