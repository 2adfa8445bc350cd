"""CPU cost of one lockstep exchange, split by side, with no sockets and no wake-ups.

    .venv/bin/python -m bench.bench_exchange [--steps 5000] [--zenoh] [--profile plant|autopilot]
        [--codec] [--hash]

The real objects of both processes in one interpreter: simplant's `HilServer` (its encoder,
datagram parser and plant step) and the autopilot built by `autopilot.cli.build()` (its plant
link's frame filter and parser, estimator, flight logic, controller, actuator encoding). Each
exchange: the plant encodes step k into one datagram, the autopilot parses it and answers, the
plant parses the answer and integrates. What is left of a real lockstep exchange is the two
`sendto`s and the two wake-ups (docs/timing.md). A benchmark outside the three packages, so it
may import both.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import socket
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from autopilot import cli as ap_cli
from simplant.hil import HilConfig, HilServer
from simplant.plant import Plant

HOVER_PARAMS = '[estimator]\nname = "ekf"\n\n[flight]\nautostart_trajectory = "hover"\n'


class _Capture:
    """Stands in for the autopilot plant link's socket fan-out: keeps what it would send."""

    def __init__(self) -> None:
        self.out: list[bytes] = []
        self.t_write = 0.0

    def write(self, data: bytes) -> None:
        self.t_write = time.thread_time()
        self.out.append(bytes(data))


class _NoTransport:
    listen = False
    peer = ("127.0.0.1", 9)

    def accept_peer(self, silent_s: float = 0.5) -> tuple[bool, bool]:
        return True, False


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def build_pair(
    tmp: Path,
    zenoh: bool,
    rate_hz: float = 500.0,
    params_toml: str = HOVER_PARAMS,
    scenario: str | Path = "hover",
):
    params = tmp / "hover.toml"
    params.write_text(params_toml)
    argv = ["--plant", f"udpout:127.0.0.1:{_free_udp_port()}", "--gcs", "none", "--api", "none",
            "--rate", f"{rate_hz:g}", "--params", str(params)]  # fmt: skip
    argv += ["--zenoh-listen", f"tcp/127.0.0.1:{_free_udp_port()}"] if zenoh else ["--no-zenoh"]
    ap, _ = ap_cli.build(ap_cli.parse_args(argv))
    cap = _Capture()
    ap.plant.mav.file = cap
    plant = Plant.from_files(scenario=scenario, seed=1)
    srv = HilServer(plant, HilConfig(link="udpin:127.0.0.1:0", rate_hz=rate_hz))
    srv.transport = _NoTransport()  # type: ignore[assignment]
    return srv, ap, cap


def autopilot_receive(ap, data: bytes) -> None:
    """What `Autopilot.run` does with one plant datagram (UdpServerLink.recv_all's parse)."""
    link = ap.plant
    for m in link.parse_datagram(data, ("127.0.0.1", 9)):
        ap.on_plant_message(m)


def plant_receive(srv, cap: _Capture, k: int) -> None:
    """What the plant does with the autopilot's answer to step k: parse it, integrate."""
    answer = b"".join(cap.out)
    cap.out.clear()
    a = srv._handle_datagram(answer, srv.time_usec(k))
    if a is None:
        raise RuntimeError(f"step {k}: no controls in the answer")
    srv._advance(a.inputs, a.armed)


def run(steps: int, zenoh: bool, profile: str | None = None) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        srv, ap, cap = build_pair(Path(d), zenoh)
        prof = cProfile.Profile() if profile else None
        plant_s: list[float] = []
        ap_s: list[float] = []
        ap_crit_s: list[float] = []
        pc = time.thread_time  # CPU time of this thread: robust to a loaded machine
        try:
            for k in range(steps):
                t0 = pc()
                if prof and profile == "plant":
                    prof.enable()
                data = b"".join(srv._encode(k))
                if prof:
                    prof.disable()
                t1 = pc()
                if prof and profile == "autopilot":
                    prof.enable()
                autopilot_receive(ap, data)
                if prof:
                    prof.disable()
                t2 = pc()
                if prof and profile == "plant":
                    prof.enable()
                plant_receive(srv, cap, k)
                if prof:
                    prof.disable()
                t3 = pc()
                plant_s.append((t1 - t0) + (t3 - t2))
                ap_s.append(t2 - t1)
                ap_crit_s.append(cap.t_write - t1)
        finally:
            ap.close()
        z = srv.state.position_m[2]
        if prof:
            pstats.Stats(prof).sort_stats("tottime").print_stats(30)
    # Medians of the per-step CPU times (this thread's): robust to a loaded machine, where
    # means pick up preemption and cache thrash from other processes.
    return {
        "steps": steps,
        "plant_us": statistics.median(plant_s) * 1e6,
        "autopilot_us": statistics.median(ap_s) * 1e6,
        "autopilot_to_send_us": statistics.median(ap_crit_s) * 1e6,
        "plant_mean_us": statistics.fmean(plant_s) * 1e6,
        "autopilot_mean_us": statistics.fmean(ap_s) * 1e6,
        "final_height_m": z,
    }


def step_pair(srv, ap, cap, k: int) -> None:
    """One exchange of the in-process pair (as `run`, without the timing)."""
    autopilot_receive(ap, b"".join(srv._encode(k)))
    plant_receive(srv, cap, k)


# The bit-identity check (issue 19: "without changing a single output bit"): both phases of
# `gs bench` (groundstation/bench/phases.py: hover from the ground on the EKF, the paper's
# scenario and reference on the paper's EKF file), every datagram of both sides hashed.
PAPER_PARAMS = (
    '[estimator]\nname = "ekf"\nparams = "{ekf}"\n\n[flight]\nautostart_trajectory = "paper"\n'
)
HASH_PHASES = (("hover", HOVER_PARAMS), ("paper", PAPER_PARAMS))


def lockstep_hash(steps: int = 2500) -> str:
    """sha256 over every byte both sides send in `steps` exchanges of each phase (the plant's
    datagrams, the autopilot's answers) and the plant's final true state: equal hashes = a
    bit-identical lockstep flight. Same code as the processes' lockstep hot path (`_encode`,
    the plant link's parse, `on_plant_message`, `_handle_datagram`, `_advance`); only the
    sockets are left out."""
    import hashlib

    ekf = Path(__file__).resolve().parents[1] / "experiments" / "sil" / "estimator_paper.toml"
    h = hashlib.sha256()
    for scenario, params in HASH_PHASES:
        with tempfile.TemporaryDirectory() as d:
            srv, ap, cap = build_pair(Path(d), False, 500.0, params.format(ekf=ekf), scenario)
            try:
                for k in range(steps):
                    data = b"".join(srv._encode(k))
                    h.update(data)
                    autopilot_receive(ap, data)
                    h.update(b"".join(cap.out))
                    plant_receive(srv, cap, k)
            finally:
                ap.close()
            h.update(repr(srv.state).encode())
    return h.hexdigest()


def codec_costs(n: int = 20000) -> dict[str, float]:
    """us per call, best of 5: pymavlink's pack/parse of HIL_SENSOR and HIL_ACTUATOR_CONTROLS
    against quadsil.hilcodec's."""
    from pymavlink.dialects.v20 import common as mavlink

    from quadsil import hilcodec

    sensor = (123456, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0, 10.0, 15.0,
              0x1FFF, 0)  # fmt: skip
    act = (123456, 1, 0.5, 0.1, -0.1, 0.0, *([0.0] * 12), 128)  # wire order
    mav = mavlink.MAVLink(None, 1, 1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    s_frame = hilcodec.HIL_SENSOR.pack(0, 1, 1, *sensor)
    a_frame = hilcodec.HIL_ACTUATOR_CONTROLS.pack(0, 1, 1, *act)
    a_fields = hilcodec.HIL_ACTUATOR_CONTROLS.fields_from_wire(act)
    calls = {
        "pymavlink pack HIL_SENSOR": lambda: mav.hil_sensor_encode(*sensor).pack(mav),
        "hilcodec pack HIL_SENSOR": lambda: hilcodec.HIL_SENSOR.pack(0, 1, 1, *sensor),
        "pymavlink parse HIL_SENSOR": lambda: parser.parse_buffer(s_frame),
        "hilcodec parse HIL_SENSOR": lambda: hilcodec.HIL_SENSOR.message(s_frame),
        "pymavlink pack HIL_ACTUATOR_CONTROLS": lambda: mav.hil_actuator_controls_encode(
            *a_fields
        ).pack(mav),
        "hilcodec pack HIL_ACTUATOR_CONTROLS": lambda: hilcodec.HIL_ACTUATOR_CONTROLS.pack(
            0, 1, 1, *act
        ),
        "pymavlink parse HIL_ACTUATOR_CONTROLS": lambda: parser.parse_buffer(a_frame),
        "hilcodec parse HIL_ACTUATOR_CONTROLS": lambda: hilcodec.HIL_ACTUATOR_CONTROLS.message(
            a_frame
        ),
    }
    out = {}
    for name, f in calls.items():
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(n):
                f()
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
        out[name] = best
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--zenoh", action="store_true", help="telemetry session on (default off)")
    p.add_argument("--profile", choices=("plant", "autopilot"))
    p.add_argument("--codec", action="store_true", help="also pymavlink vs hilcodec per frame")
    p.add_argument(
        "--hash",
        action="store_true",
        help="only the bit-identity check: sha256 of a fixed lockstep flight's bytes",
    )
    a = p.parse_args(argv)
    if a.hash:
        print(f"lockstep sha256 ({2500} exchanges x {len(HASH_PHASES)} phases): {lockstep_hash()}")
        return 0
    r = run(a.steps, a.zenoh, a.profile)
    serial = r["plant_us"] + r["autopilot_to_send_us"]
    print(
        f"exchange CPU per step (no sockets, medians): plant {r['plant_us']:.1f} us, autopilot "
        f"{r['autopilot_us']:.1f} us of which {r['autopilot_to_send_us']:.1f} us before its "
        f"send; serial path {serial:.1f} us -> at most {2000.0 / serial:.1f}x real time at "
        f"500 Hz before syscalls and wake-ups; height after {a.steps} steps "
        f"{r['final_height_m']:.3f} m"
    )
    if a.codec:
        for name, us in codec_costs().items():
            print(f"  {name:40s} {us:5.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
