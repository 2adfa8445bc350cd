"""`gs bench --soak`: one pair in real time for the whole duration, flying, sampling RSS and
the rolling timing; memory flat? deadline behaviour drifting?"""


from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from groundstation.bench.histograms import merge_plant
from groundstation.bench.phases import autopilot_args, check_exit, plant_args
from groundstation.bench.procs import Child, policy_of, proc_status, sched_preexec
from groundstation.bench.report import (
    autopilot_figures,
    round_figures,
    write_outputs,
)

# --------------------------------------------------------------------------------------------
# the soak: one pair for a long time, memory and deadline drift
# --------------------------------------------------------------------------------------------
from groundstation.bench.soak_report import (
    SoakConfig,
    SoakSample,
    plot_soak,
    soak_report,
    soak_text,
)
from groundstation.link import GsError
from quadsil.supervise import free_port


class TimingListener:
    """The autopilot's zenoh `timing` topic only (not the 100 Hz state): (t, payload) list."""

    def __init__(self, endpoint: str, sysid: int, t0: float) -> None:
        import zenoh

        from groundstation.record import zenoh_config
        from quadsil import wire

        self.t0 = t0
        self.payloads: list[tuple[float, dict]] = []
        self.session = zenoh.open(zenoh_config(None, [endpoint]))
        self.sub = self.session.declare_subscriber(wire.zenoh_key(sysid, "timing"), self._on)

    def _on(self, sample) -> None:
        with contextlib.suppress(ValueError, UnicodeDecodeError):
            self.payloads.append(
                (time.monotonic() - self.t0, json.loads(sample.payload.to_bytes()))
            )

    def latest(self) -> dict | None:
        return self.payloads[-1][1] if self.payloads else None

    def close(self) -> None:
        try:
            self.sub.undeclare()
        finally:
            self.session.close()


class SoakStopped(Exception):
    """The soak's time is up: ends the flying thread's MAVLink wait."""


def _fly(
    link,
    names: Sequence[str],
    alt_m: float,
    stop: threading.Event,
    flown: list,
    errors: list,
    events: list,
):
    """Arm, take off, then the trajectories in turn until `stop` (a thread: MAVLink waits)."""
    from groundstation import commands

    def check_stop() -> None:  # run by every MAVLink wait (VehicleLink's periodic jobs)
        if stop.is_set():
            raise SoakStopped

    link.add_periodic(0.05, check_stop)
    try:
        events.append((time.monotonic(), "arm"))
        commands.arm(link, wait_s=60.0)
        events.append((time.monotonic(), "takeoff"))
        commands.takeoff(link, alt_m)
        commands.wait_takeoff_done(link, 60.0)
        i = 0
        while not stop.is_set():
            name = names[i % len(names)]
            events.append((time.monotonic(), f"start {name}"))
            commands.start_trajectory(link, commands.TrajectoryRequest(name))
            commands.wait_trajectory(link, 120.0)
            flown.append(name)
            i += 1
    except SoakStopped:
        pass
    except Exception as e:  # reported in soak.json
        errors.append(f"{type(e).__name__}: {e}")


def run_soak(cfg: SoakConfig, json_path: Path, command: str, progress=None) -> dict:
    """One pair in real time for `duration_s`, flying; soak.json/.txt/.png next to json_path."""
    from groundstation.link import VehicleLink

    load_before = os.getloadavg()
    port, gcs_port = free_port(), free_port()
    zenoh_ep = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    samples: list[SoakSample] = []
    flown: list[str] = []
    events: list[tuple[float, str]] = []  # (monotonic s, what): when the gs commanded what
    errors: list[str] = []
    stop = threading.Event()
    with tempfile.TemporaryDirectory() as tmp:
        timing_json = Path(tmp) / "timing.json"
        ap_cmd = autopilot_args(port, cfg.rate_hz, timing_json, cfg.autopilot_cpu, cfg.priority)
        ap_cmd += ["--realtime", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                   "--gcs-bind", f"127.0.0.1:{free_port()}", "--api", "none",
                   "--zenoh-listen", zenoh_ep]  # fmt: skip
        plant = Child(
            [*plant_args(port, "hover", cfg.rate_hz, cfg.seed), "--realtime"],
            sched_preexec(cfg.plant_cpu, cfg.priority),
        )
        ap: Child | None = None
        link = listener = flyer = None
        try:
            plant.wait_line("simplant: link", 30.0)
            link = VehicleLink(f"udpin:127.0.0.1:{gcs_port}", 1, 10.0, fallback=False, quiet=True)
            ap = Child(ap_cmd)
            t0 = ap.wait_line("autopilot: sysid", 60.0)
            sched = {"simplant": policy_of(plant.p.pid), "autopilot": policy_of(ap.p.pid)}
            listener = TimingListener(zenoh_ep, 1, t0)
            flyer = threading.Thread(
                target=_fly,
                args=(link, cfg.trajectories, cfg.takeoff_alt_m, stop, flown, errors, events),
                daemon=True,
            )
            flyer.start()
            pids = {"simplant": plant.p.pid, "autopilot": ap.p.pid}
            k = 0
            while True:
                t_next = t0 + min(k * cfg.sample_s, cfg.duration_s)
                time.sleep(max(0.0, t_next - time.monotonic()))
                for name, c in (("simplant", plant), ("autopilot", ap)):
                    if c.p.poll() is not None:
                        raise GsError(f"{name} exited with {c.p.returncode}:\n{c.output}")
                last = listener.latest() or {}
                samples.append(
                    SoakSample(
                        t_s=time.monotonic() - t0,
                        rss_kb={n: proc_status(pid, "VmRSS")["VmRSS"] for n, pid in pids.items()},
                        period_error_p99_us=last.get("period_error_us", {}).get("p99"),
                        late_iterations=last.get("late_iterations"),
                        load1=os.getloadavg()[0],
                    )
                )
                if progress is not None:
                    progress(samples[-1], flown, errors)
                if t_next >= t0 + cfg.duration_s:
                    break
                k += 1
            t_end = time.monotonic() - t0
            stop.set()
            flyer.join(2.0)
            payloads = list(listener.payloads)
            listener.close()
            listener = None
            ap.stop_and_reap()
            plant.stop_and_reap()
        finally:
            stop.set()
            if flyer is not None:
                flyer.join(2.0)  # its next MAVLink wait raises SoakStopped
            if listener is not None:
                listener.close()
            for c in (ap, plant):
                if c is not None:
                    c.kill()
            if link is not None:
                link.close()
        pstats = check_exit(plant, ap, timing_json)
        timing = json.loads(timing_json.read_text())
    run = autopilot_figures([timing])
    run["round_trip_us"] = round_figures(merge_plant([pstats["round_trip_us"]]))
    run["deadline_misses"] = timing["counters"]["deadline_misses"]
    run["sensor_samples"] = timing["counters"]["sensors"]
    extra = {
        "command": command,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "cores": os.cpu_count(),
        "scheduling": sched,
        "trajectories_flown": len(flown),
        "trajectories": flown,
        "flight_events": [[round(t - t0, 2), what] for t, what in events],
        "flight_errors": errors,
        "run": run,
    }
    rep = soak_report(cfg, samples, payloads, t_end, extra)
    write_outputs(rep, json_path, soak_text(rep))
    plot_soak(rep, json_path.with_suffix(".png"))
    return rep
