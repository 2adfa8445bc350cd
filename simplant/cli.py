"""`simplant`: the plant as a MAVLink HIL simulator process (as jMAVSim or Gazebo for PX4).

    simplant --link udpin:127.0.0.1:4560 [--realtime | --speed-factor F|max] [--rate HZ]
             [--physics-rate HZ]
             [--vehicle FILE] [--scenario FILE] [--seed N] [--ideal] [--duration S]
             [--lockstep-timeout S] [--spin-us US] [--log FILE] [--signing-key FILE]
             [--actuators wrench|quad_x] [--freerun-until-answer] [--time-origin-us US]
    simplant --px4 [--instance I] ...   # PX4 SITL's simulator (docs/px4.md)

`--link` takes udpin:/udpout: (datagrams), tcpin:HOST:PORT (a TCP server, one client at a
time: PX4's simulator link) and tcp:/serial: (via pymavlink: `/dev/ttyUSB0:921600`).

Prints one status line on start, the link counters as one JSON line at exit; SIGINT/SIGTERM
stop it cleanly (exit 0). A bad vehicle/scenario file or option exits 2 with 'file: key:
problem' on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from collections.abc import Sequence

from quadsil import wire
from quadsil.tomlconfig import ConfigError
from simplant import pacing

# The program's default starts on the ground, so bare `simplant` + bare `autopilot` can arm and
# take off; the Python API's default (`Plant.from_files(scenario=None)`) stays the paper's.
DEFAULT_SCENARIO = "hover"
PX4_RATE_HZ = 250.0  # what PX4 SITL works with as shipped (IMU_INTEG_RATE 250)
PX4_TIME_ORIGIN_US = 1_000_000  # PX4's clock is set from time_usec; 0 would mean "unset"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="simplant",
        description="The paper's quadrotor as a MAVLink 2 HIL simulator (lockstep by default).",
    )
    p.add_argument(
        "--link",
        default=None,
        metavar="URL",
        help=f"pymavlink connection string (default {wire.DEFAULT_PLANT_LISTEN}, port 4560 + "
        "--instance; the plant waits for the peer)",
    )
    p.add_argument(
        "--instance", type=int, default=0, metavar="I", help="PX4 SITL instance: port 4560+I"
    )
    p.add_argument(
        "--px4",
        action="store_true",
        help="serve PX4 SITL (none_iris): tcpin on 4560+instance, vehicle quad_x, scenario "
        "hover, 250 Hz, free-run until PX4's first answer, time from 1 s (each one overridable)",
    )
    p.add_argument("--realtime", action="store_true", help="step on the wall clock")
    p.add_argument(
        "--speed-factor",
        default=None,
        metavar="F",
        help="lockstep: hold simulated time to F x real time, or 'max' (as fast as the peer "
        f"answers: tests, benchmarks); default ${pacing.ENV} if set, else 1 (PX4 SITL's)",
    )
    p.add_argument(
        "--rate", type=float, default=None, metavar="HZ", help="HIL exchange rate (500; --px4 250)"
    )
    p.add_argument(
        "--actuators",
        choices=("wrench", "quad_x"),
        default=None,
        help="how controls[0..3] drive the vehicle (default: the vehicle file's actuators.mode)",
    )
    p.add_argument(
        "--freerun-until-answer",
        action="store_true",
        help="lockstep: step with zero inputs, one step per period of wall time, until the "
        "peer's first answer (PX4 boots silently)",
    )
    p.add_argument(
        "--time-origin-us",
        type=int,
        default=None,
        metavar="US",
        help="time_usec of step 0 (0; --px4 1000000: PX4 reads 0 as unset)",
    )
    p.add_argument(
        "--physics-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="RK4 rate, a multiple of --rate (default: the scenario's, 1000)",
    )
    p.add_argument("--vehicle", default=None, metavar="FILE", help="vehicle TOML or name")
    p.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        metavar="FILE",
        help=f"scenario TOML or name (default {DEFAULT_SCENARIO}: at rest on the ground at home, "
        "as PX4 SITL starts; the paper's air start: paper)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="noise/gust seed (0)")
    p.add_argument("--ideal", action="store_true", help="no noise, uncertainty or disturbances")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S simulated seconds (default: run until stopped)",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="re-send a step unanswered for S wall seconds (0.5)",
    )
    p.add_argument(
        "--spin-us",
        type=float,
        default=0.0,
        metavar="US",
        help="lockstep: poll for the answer up to US microseconds before sleeping (0: off); "
        "faster with a core per process, wasteful without",
    )
    p.add_argument("--log", default=None, metavar="FILE", help="CSV of every step")
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing on the plant link (32-byte key file, mode 600; the autopilot's "
        "--plant-signing-key): unsigned or forged frames are dropped and counted",
    )
    return p


def _fail(msg: str, code: int = 2) -> int:
    print(f"simplant: error: {msg}", file=sys.stderr, flush=True)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.link is None:
        if not 0 <= args.instance <= 253:
            return _fail("--instance must be in 0..253", 2)
        scheme = "tcpin" if args.px4 else "udpin"
        args.link = f"{scheme}:127.0.0.1:{wire.PLANT_PORT + args.instance}"
    if args.px4:
        args.vehicle = args.vehicle or "quad_x"
        args.scenario = args.scenario or "hover"
        args.rate = PX4_RATE_HZ if args.rate is None else args.rate
        args.freerun_until_answer = True
        if args.time_origin_us is None:
            args.time_origin_us = PX4_TIME_ORIGIN_US
    args.rate = 500.0 if args.rate is None else args.rate
    args.time_origin_us = args.time_origin_us or 0
    if args.time_origin_us < 0:
        return _fail(f"--time-origin-us: must be >= 0, got {args.time_origin_us}")
    if not (0.0 <= args.spin_us <= wire.SPIN_MAX_US):  # NaN fails too
        return _fail(f"--spin-us: must be in [0, {wire.SPIN_MAX_US:g}], got {args.spin_us}")
    for name in ("rate", "physics_rate", "duration", "lockstep_timeout"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v >= 0.0):
            return _fail(f"--{name.replace('_', '-')}: must be a finite number >= 0, got {v}")
    if args.rate <= 0.0 or args.lockstep_timeout <= 0.0:
        return _fail("--rate and --lockstep-timeout must be > 0")
    try:
        given = args.speed_factor is not None
        speed = pacing.parse_speed_factor(args.speed_factor or pacing.default_speed_factor())
    except ValueError as e:
        return _fail(f"--speed-factor ({'given' if given else '$' + pacing.ENV}): {e}")
    if args.realtime and given and speed != 1.0:
        return _fail("--speed-factor paces lockstep; --realtime always runs at 1x")

    from simplant.hil import HilConfig, HilServer
    from simplant.plant import Plant

    try:
        plant = Plant.from_files(
            vehicle=args.vehicle,
            scenario=args.scenario,
            seed=args.seed,
            ideal=args.ideal,
            physics_rate_hz=args.physics_rate,
        )
        substeps = plant.substeps(1.0 / args.rate)
    except ConfigError as e:
        return _fail(str(e))
    except ValueError as e:
        return _fail(f"--rate/--physics-rate: {e}")

    config = HilConfig(
        link=args.link,
        realtime=args.realtime,
        rate_hz=args.rate,
        lockstep_timeout_s=args.lockstep_timeout,
        duration_s=args.duration,
        log_path=args.log,
        spin_s=args.spin_us * 1e-6,
        freerun_until_answer=args.freerun_until_answer,
        time_origin_us=args.time_origin_us,
        actuators=args.actuators,
        speed_factor=math.inf if args.realtime else speed,
    )
    server = HilServer(plant, config)
    if args.signing_key is not None:
        from quadsil import signing

        try:
            server.enable_signing(signing.load_key(args.signing_key))
        except signing.SigningKeyError as e:
            return _fail(str(e))
    try:
        server.open()
    except (OSError, ValueError) as e:
        return _fail(f"--link {args.link}: {e}", 1)

    def _on_signal(signum: int, _frame: object) -> None:
        server.stop()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)

    mode = "realtime" if args.realtime else f"lockstep (timeout {args.lockstep_timeout:g} s)"
    if not args.realtime:
        mode += f", speed factor {'max' if math.isinf(speed) else f'{speed:g}'}"
    if args.freerun_until_answer and not args.realtime:
        mode += ", free-run until the first answer"
    print(
        f"simplant: link {args.link} (bound {_addr(server.local_address)}), mode {mode}, "
        f"rate {args.rate:g} Hz, physics {plant.physics_rate_hz:g} Hz ({substeps} substeps), "
        f"vehicle {plant.vehicle.name} (actuators {server.actuators.mode}), "
        f"scenario {plant.scenario.name}, seed {args.seed}"
        f"{', ideal' if args.ideal else ''}",
        flush=True,
    )
    from simplant.hil.full_scale import FullScaleMismatch

    try:
        counters = server.run()
    except FullScaleMismatch as e:  # the pair must not fly: docs/wire-contract.md
        return _fail(str(e))
    finally:
        server.close()
    s = counters.summary()
    if args.signing_key is not None:
        from quadsil import signing

        s["signing"] = signing.counts(server.parser.mav)
    t_s = server.time_usec(server.k) * 1e-6
    print(
        f"simplant: stopped at t = {t_s:.3f} s after {s['steps']} steps, "
        f"{s['resends']} resends, {s['stale_controls']} stale, "
        f"{s['nonfinite_controls']} non-finite, {s['rejected_motor_commands']} rejected, "
        f"{s['malformed']} malformed, {s['late_steps']} late, {s['disconnects']} disconnects",
        flush=True,
    )
    print("simplant: stats " + json.dumps(s, allow_nan=False, default=str), flush=True)
    return 0


def _addr(a: object) -> str:
    if isinstance(a, tuple) and len(a) == 2:
        return f"{a[0]}:{a[1]}"
    return str(a)


if __name__ == "__main__":
    sys.exit(main())
