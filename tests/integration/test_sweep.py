"""`make sweep` on dask: a tiny sweep on an in-process LocalCluster (loopback, dashboard off),
bad ranges refused, an address with no scheduler refused within a bounded wait, a worker that
dies mid-sweep retried, one that dies every time reported."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

import cloudpickle

from experiments import sweep
from experiments.parallel import SchedulerUnreachable, open_client, run_tasks
from quadsil.tomlconfig import ConfigError
from tests.conftest import free_tcp_port

# the worker processes below must unpickle this module's functions: send them by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

# 2 scenarios x 2 controllers of 6 s at 100 Hz: the machinery, not the physics
TINY = dataclasses.replace(
    sweep.SweepConfig(),
    n=2,
    duration_s=6.0,
    rate_hz=100.0,
    physics_rate_hz=100.0,
    controllers=("ft", "pid"),
)


def test_tiny_sweep_on_a_local_cluster(tmp_path):
    with open_client(workers=1, processes=False) as client:
        s = sweep.run_sweep(TINY, client, tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk.keys() == s.keys() == {"ft", "pid", "meta"}
    for c in ("ft", "pid"):
        assert s[c]["runs"] == s[c]["completed"] == 2 and s[c]["failed"] == []
        r = s[c]["rms_position_error_m"]
        assert r["n"] == 2 and r["median"] <= r["p90"] <= r["max"]
        assert 0.0 <= s[c]["diverged_fraction"] <= 1.0
        assert s[c]["max_tilt_deg"]["max"] < 90.0
    assert (tmp_path / "boxplots.png").stat().st_size > 10_000
    # paired and seeded: the same draws for every controller, every time
    assert sweep.draw(TINY, 1) == sweep.draw(TINY, 1) != sweep.draw(TINY, 0)


@pytest.mark.parametrize(
    "text, key, problem",
    [
        ("[ranges]\nmass_kg = []\n", "ranges.mass_kg", "empty range"),
        ("[ranges]\nmass_kg = [0.9, 0.7]\n", "ranges", "inverted range"),
        ("[ranges]\nforce_omega_radps = [1.0]\n", "ranges.force_omega_radps", "expected [low"),
        ("n = 0\n", "n", "must be >= 1"),
        ('controllers = ["ft", "lqr"]\n', "", "unknown ['lqr']"),
        ("[ranges]\nmas_kg = [0.7, 0.8]\n", "ranges.mas_kg", "unknown key"),
    ],
)
def test_bad_ranges_are_refused(tmp_path, text, key, problem):
    p = tmp_path / "ranges.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        sweep.load_config(p)
    assert e.value.source == str(p) and e.value.key == key and problem in e.value.problem
    assert sweep.main(["--ranges", str(p), "--out", str(tmp_path / "out")]) == 2


def test_a_scheduler_that_does_not_answer_is_a_clear_bounded_error(capsys):
    addr = f"tcp://127.0.0.1:{free_tcp_port()}"  # nothing listens there
    t0 = time.monotonic()
    with (
        pytest.raises(SchedulerUnreachable, match=r"did not answer within 1\.5 s"),
        open_client(addr, connect_timeout_s=1.5),
    ):
        pass
    assert time.monotonic() - t0 < 15.0
    rc = sweep.main(["--scheduler", addr, "--connect-timeout", "1", "--n", "1"])
    assert rc == 2 and "did not answer" in capsys.readouterr().err


def _die_once(task):
    """Kill the worker process the first time this task runs (marker file), then answer."""
    marker = Path(task["marker"])
    if not marker.exists():
        marker.write_text("died")
        os._exit(1)
    return task["i"] * 10


def _always_die(task):
    if task["i"] == 1:
        os._exit(1)
    return task["i"]


def test_a_worker_dying_mid_sweep_is_retried_or_reported(tmp_path):
    with open_client(workers=1, processes=True) as client:
        # dask's default allowed-failures (3): a run whose worker died once is run again
        tasks = [{"i": 1, "marker": str(tmp_path / "m1")}]
        results, failures = run_tasks(client, _die_once, tasks)
        assert results == [10] and failures == []
        assert Path(tasks[0]["marker"]).exists()  # it did kill its first worker
        # a run that kills every worker it meets is reported (not raised, not hung), and the
        # cluster goes on with the next runs
        client.run_on_scheduler(_no_second_chance)
        results, failures = run_tasks(client, _always_die, [{"i": 1}])
        assert results == [None] and [f.index for f in failures] == [0]
        assert "KilledWorker" in failures[0].reason
        assert run_tasks(client, _always_die, [{"i": 0}, {"i": 2}]) == ([0, 2], [])


def _no_second_chance(dask_scheduler=None):
    dask_scheduler.allowed_failures = 0
