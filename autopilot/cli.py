"""`autopilot`: the flight process (plant over HIL, ground stations over MAVLink, zenoh).

Over 400 lines: the command line and the wiring of every part (estimator, controller,
flight logic, links, services, telemetry); the parts themselves live in their modules.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from quadsil import hilcodec, wire
from quadsil.signing import SigningKeyError
from quadsil.tomlconfig import ConfigError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="autopilot",
        description="quadsil autopilot: estimation + the paper's finite-time controller, "
        "flying a HIL plant, speaking MAVLink like PX4, publishing telemetry on zenoh.",
    )
    p.add_argument(
        "--instance",
        type=int,
        default=0,
        help="PX4 SITL's instance offsets: plant 4560+i, API 14540+i (bind 14580+i), GCS bind "
        "18570+i, sysid i+1, zenoh listen 7447+i; GCS traffic still to 14550 (default 0)",
    )
    p.add_argument("--plant", help="plant link (HIL), default udpout:127.0.0.1:4560+i")
    p.add_argument(
        "--gcs",
        default=wire.DEFAULT_GCS,
        help="ground-station link: udpout:/udpin:HOST:PORT, tcpin:HOST:PORT (a TCP server, up "
        "to 4 clients), tcp:HOST:PORT or serial:/dev/ttyX:BAUD (%(default)s)",
    )
    p.add_argument("--api", help="API link (MAVSDK), default udpout:127.0.0.1:14540+i; 'none'")
    p.add_argument(
        "--gcs-rate-bytes",
        type=float,
        help="stream budget of the GCS link, bytes/s (PX4's mavlink -r): radio rates scaled to "
        "fit; default baud/20 on a serial link, none on UDP/TCP; 0: none",
    )
    p.add_argument("--api-rate-bytes", type=float, help="the same for the API link")
    p.add_argument("--gcs-bind", help="local GCS port other clients can talk to (18570+i)")
    p.add_argument("--api-bind", help="local API port (14580+i)")
    p.add_argument("--sysid", type=int, help="MAVLink system id 1..254 (i+1)")
    p.add_argument("--params", type=Path, help="parameter TOML (loop, flight, estimator...)")
    p.add_argument(
        "--signing-key",
        type=Path,
        help="MAVLink 2 signing on the GCS and API links: 32-byte key file, mode 600",
    )
    p.add_argument(
        "--plant-signing-key",
        type=Path,
        help="MAVLink 2 signing on the plant link too (simplant --signing-key): 32-byte key "
        "file, mode 600; unsigned plant frames are then dropped",
    )
    p.add_argument(
        "--mixer",
        type=Path,
        metavar="VEHICLE_TOML",
        help="drive a quad x's four motors (HIL_ACTUATOR_CONTROLS controls[0..3] in [0, 1], as "
        "PX4) instead of the wrench, through quadsil/mixer.py with that vehicle file's motors "
        "(simplant/vehicles/quad_x.toml; simplant --vehicle quad_x); default: the wrench",
    )
    p.add_argument("--realtime", action="store_true", help="own monotonic clock, not lockstep")
    p.add_argument("--rate", type=float, help="control rate, Hz (overrides the params file)")
    p.add_argument(
        "--controller", choices=("ft", "pid", "smc", "ft_tuned"), help="overrides the params"
    )
    p.add_argument("--estimator", choices=("ekf", "mocap", "truth"), help="overrides the params")
    p.add_argument("--zenoh-config", help="zenoh JSON5 config file")
    p.add_argument("--zenoh-listen", action="append", help="zenoh endpoint to listen on")
    p.add_argument("--zenoh-connect", action="append", help="zenoh endpoint to connect to")
    p.add_argument("--no-zenoh", action="store_true", help="no telemetry session")
    p.add_argument("--duration", type=float, help="stop after this many wall seconds")
    p.add_argument("--cpu", type=int, help="pin the loop thread to this CPU (Linux)")
    p.add_argument(
        "--priority", type=int, help="SCHED_FIFO priority 1..99 of the loop thread, if allowed"
    )
    p.add_argument(
        "--spin-us",
        type=float,
        default=0.0,
        help="lockstep: poll for the plant's next step up to this many microseconds before "
        "sleeping (0: off); faster with a core per process, wasteful without",
    )
    p.add_argument("--timing-json", type=Path, help="write the run's timing + histograms here")
    p.add_argument(
        "--log-dir",
        type=Path,
        help="write a ULog of every armed flight here (<date>/<time>.ulg, as PX4), served "
        "over MAVLink FTP and LOG_REQUEST_*; default: no flight logs",
    )
    p.add_argument(
        "--log-rate", type=float, default=100.0, help="flight log samples per second (%(default)s)"
    )
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse, then fill what was not given from the instance number (PX4 SITL's offsets)."""
    args = _parser().parse_args(argv)
    i = args.instance
    if not 0 <= i <= 253:
        raise SystemExit("autopilot: --instance must be in 0..253")
    if args.plant is None:
        args.plant = f"udpout:127.0.0.1:{wire.PLANT_PORT + i}"
    if args.api is None:
        args.api = f"udpout:127.0.0.1:{wire.API_PORT + i}"
    # Bind where the traffic goes: a loopback socket cannot send to another host (every send
    # would fail, counted, and the ground station would never hear a HEARTBEAT).
    if args.gcs_bind is None:
        args.gcs_bind = f"{_bind_host(args.gcs)}:{wire.GCS_BIND_PORT + i}"
    if args.api_bind is None:
        args.api_bind = f"{_bind_host(args.api)}:{wire.API_BIND_PORT + i}"
    if args.sysid is None:
        args.sysid = i + 1
    if args.zenoh_listen is None and args.zenoh_config is None and i:
        host, port = wire.ZENOH_ENDPOINT.rsplit(":", 1)
        args.zenoh_listen = [f"{host}:{int(port) + i}"]
    return args


def _bind_host(url: str | None) -> str:
    """127.0.0.1 for a loopback remote (or none, or one the link will refuse anyway), 0.0.0.0
    for any other host."""
    from autopilot.mavlink.udp_server import parse_udp_url

    try:
        host = parse_udp_url(url or "")[1][0]
    except ValueError:
        return "127.0.0.1"
    return "127.0.0.1" if host.startswith("127.") or host == "localhost" else "0.0.0.0"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if not 1 <= args.sysid <= 254:
        print("autopilot: --sysid must be in 1..254", file=sys.stderr)
        return 2
    if not 0.0 <= args.spin_us <= wire.SPIN_MAX_US:  # NaN fails too
        print(
            f"autopilot: --spin-us must be in [0, {wire.SPIN_MAX_US:g}], got {args.spin_us}",
            file=sys.stderr,
        )
        return 2
    why = _log_dir_problem(args.log_dir, args.log_rate) or _rate_bytes_problem(args)
    if why:
        print(f"autopilot: {why}", file=sys.stderr)
        return 2
    try:
        ap, telemetry = build(args)
    except ConfigError as e:
        print(f"autopilot: {e}", file=sys.stderr)
        return 2
    except SigningKeyError as e:
        print(f"autopilot: {e}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError, ValueError) as e:
        print(f"autopilot: cannot start: {e}", file=sys.stderr)
        return 1

    def _stop(signum: int, _frame: object) -> None:
        ap.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    # SIGUSR1: "the measurement window starts now" (docs/timing.md; `gs bench` sends it).
    signal.signal(signal.SIGUSR1, lambda _s, _f: ap.timing and ap.timing.mark_window())
    _schedule(args.cpu, args.priority)  # after build(): zenoh's threads keep normal priority
    mode = "real time" if args.realtime else "lockstep"
    print(
        f"autopilot: sysid {args.sysid}, plant {args.plant}, gcs {args.gcs}, api {args.api}, "
        f"{mode}, {ap.params.loop.rate_hz:g} Hz, controller {ap.controller_name}, "
        f"estimator {ap.estimator.name}, zenoh {'off' if telemetry is None else 'on'}",
        flush=True,
    )
    for g in ap.gcs:
        if g.plan is not None:  # a budgeted link (a radio): say what it carries
            print(
                f"autopilot: {g.link.name} link {g.link.url}: stream budget {g.data_rate:g} B/s, "
                f"planned {g.plan.bytes_per_s:.0f} B/s (rates x{g.plan.mult:.2f})",
                flush=True,
            )
    try:
        ap.run(args.duration)
    finally:
        if ap.flight_log is not None:
            ap.flight_log.close(wait_s=2.0)
        ap.close()
        print(f"autopilot: stopped; {ap.counters.as_dict()}", flush=True)
        for g in ap.gcs:
            stats = getattr(g.link, "stats", None)  # stream links (stream_link.py)
            if stats is not None:
                print(f"autopilot: {g.link.name} link {json.dumps(stats())}", flush=True)
        if args.signing_key is not None or args.plant_signing_key is not None:
            from quadsil import signing

            links = [g.link for g in ap.gcs] if args.signing_key is not None else []
            links += [ap.plant] if args.plant_signing_key is not None else []
            sig = {lk.name: signing.counts(lk.mav) for lk in links}
            print(f"autopilot: signing {json.dumps(sig)}", flush=True)
        _report_timing(ap, args.timing_json)
    return 0


def _log_dir_problem(log_dir: Path | None, rate: float) -> str | None:
    """Why --log-dir / --log-rate cannot be used (the folder is made if missing), or None."""
    if log_dir is None:
        return None
    if not 1.0 <= rate <= 1000.0:  # NaN fails too
        return f"--log-rate must be in [1, 1000] samples per second, got {rate}"
    if log_dir.exists() and not log_dir.is_dir():
        return f"--log-dir {log_dir}: not a folder"
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return f"--log-dir {log_dir}: {e.strerror or e}"
    return None


def _rate_bytes_problem(args: argparse.Namespace) -> str | None:
    for flag in ("gcs_rate_bytes", "api_rate_bytes"):
        v = getattr(args, flag)
        if v is not None and not 0.0 <= v < 1e9:  # NaN fails too
            return f"--{flag.replace('_', '-')} must be >= 0 bytes/s (0: no budget), got {v}"
    return None


def _schedule(cpu: int | None, priority: int | None) -> None:
    """Pin the calling (loop) thread and raise it to SCHED_FIFO where the system allows it;
    say clearly when it does not, and run on regardless."""
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            print(f"autopilot: loop pinned to CPU {cpu}", flush=True)
        except (OSError, AttributeError, ValueError) as e:
            print(f"autopilot: cannot pin to CPU {cpu}: {e}", file=sys.stderr, flush=True)
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            print(f"autopilot: loop at SCHED_FIFO priority {priority}", flush=True)
        except (OSError, AttributeError, ValueError) as e:
            print(
                f"autopilot: cannot use SCHED_FIFO {priority} ({e}); needs root or "
                "CAP_SYS_NICE (or an rtprio limit): running at normal priority",
                file=sys.stderr,
                flush=True,
            )
            return
        _schedule_helpers(cpu, max(1, priority - 1))


def _schedule_helpers(cpu: int | None, priority: int) -> None:
    """The other Python threads (the telemetry worker) share the GIL with the loop. Left at
    normal priority, other load preempts them while they hold it and the loop stalls for
    milliseconds (priority inversion, measured in docs/timing.md); so they follow the loop's
    CPU one FIFO step below it, and a waiting loop gets the GIL after 0.2 ms, not 5 ms."""
    import threading

    sys.setswitchinterval(0.0002)
    for th in threading.enumerate():
        tid = th.native_id
        if th is threading.main_thread() or tid is None:
            continue
        try:
            if cpu is not None:
                os.sched_setaffinity(tid, {cpu})
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as e:
            print(f"autopilot: thread {th.name}: {e}", file=sys.stderr, flush=True)


def _finite(x):
    """JSON-safe copy: NaN/inf (empty figures) become null."""
    if isinstance(x, float):
        return x if x == x and abs(x) != float("inf") else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def _report_timing(ap, path: Path | None) -> None:
    """`autopilot: timing {json}` on stdout (as simplant's stats line); with a path, the same
    plus the counters and every figure's run histogram [[lower_us, upper_us, count], ...]."""
    import json

    if ap.timing is None:
        return
    rep = ap.timing.report()
    rep["gc"] = ap.gc.report()  # the collector's scheduled passes (quadsil.gcpolicy)
    rep["lockstep"] = ap.lockstep
    rep["counters"] = ap.counters.as_dict()
    line = {k: v for k, v in rep.items() if k != "late_events"}  # the file has them
    print("autopilot: timing " + json.dumps(_finite(line)), flush=True)
    if path is not None:
        rep["histograms"] = {f: s.histogram() for f, s in ap.timing.stats.items()}
        try:
            path.write_text(json.dumps(_finite(rep)))
        except OSError as e:
            print(f"autopilot: cannot write {path}: {e}", file=sys.stderr, flush=True)


def build(args: argparse.Namespace):
    from autopilot.control.registry import make_controller
    from autopilot.estimation import make_estimator
    from autopilot.estimation.params import OriginParams
    from autopilot.estimation.params import load_params as load_estimator_params
    from autopilot.flight.logic import FlightLogic
    from autopilot.loop import PLANT_MESSAGES, Autopilot
    from autopilot.mavlink.budget import link_data_rate
    from autopilot.mavlink.gcs import GcsEndpoint
    from autopilot.mavlink.link import Link
    from autopilot.mavlink.stream_link import StreamLink, is_stream_gcs_url
    from autopilot.mavlink.udp_server import UdpServerLink
    from autopilot.params import load_params
    from autopilot.telemetry import NullTelemetry, Telemetry, with_flags
    from autopilot.timing import LoopTiming
    from autopilot.trajectory import make_trajectory

    params = load_params(args.params)
    base = args.params.parent if args.params else Path.cwd()
    if args.rate is not None:
        params = replace(params, loop=replace(params.loop, rate_hz=args.rate))
    ctrl_name = args.controller or params.controller.name
    est_name = args.estimator or params.estimator.name
    controller = make_controller(ctrl_name, _rel(base, params.controller.params))
    est_params = load_estimator_params(_rel(base, params.estimator.params))
    estimator = make_estimator(est_name, est_params)

    def truth_factory(origin):
        o = OriginParams("configured", origin.lat_deg, origin.lon_deg, origin.alt_m)
        return make_estimator("truth", replace(est_params, origin=o))

    mixer = None
    if args.mixer is not None:
        from quadsil.mixer import Mixer, load_mixer_params

        mixer = Mixer(load_mixer_params(args.mixer))  # ConfigError: file, key, problem
    hover = controller.hover_thrust_n
    flight = FlightLogic(params.flight, hover_thrust_n=hover, make_trajectory=make_trajectory)
    plant = (
        UdpServerLink(args.plant, args.sysid, 1, "plant")
        if args.plant.startswith(("udpout:", "udpin:", "udp:"))
        else Link(args.plant, args.sysid, 1, "plant")  # serial, tcp: pymavlink's own
    )
    s = params.streams
    plant.wanted = set(PLANT_MESSAGES | estimator.consumes)
    plant.fast = hilcodec.BY_ID  # the per-step HIL frames: struct, not pymavlink
    rates = {"LOCAL_POSITION_NED": s.local_position_hz, "ATTITUDE": s.attitude_hz}

    def gcs_link(name: str, url: str, bind: str):
        if is_stream_gcs_url(url):  # TCP server/client, serial: a byte stream
            return StreamLink(url, args.sysid, 1, name)
        return UdpServerLink(url, args.sysid, 1, name, _addr(bind))

    gcs = [
        GcsEndpoint(gcs_link(name, url, bind), s.heartbeat_hz, rates, link_data_rate(url, budget))
        for name, url, bind, budget in (
            ("gcs", args.gcs, args.gcs_bind, args.gcs_rate_bytes),
            ("api", args.api, args.api_bind, args.api_rate_bytes),
        )
        if url and url.lower() != "none"
    ]
    if args.signing_key is not None:
        from quadsil import signing

        key = signing.load_key(args.signing_key)
        for i, g in enumerate(gcs):
            signing.apply(g.link.mav, key, link_id=i)
    if args.plant_signing_key is not None:
        from quadsil import signing

        # Machine to machine: no unsigned exceptions (the GCS links allow HEARTBEAT).
        signing.apply(plant.mav, signing.load_key(args.plant_signing_key), unsigned_ok=frozenset())
    tcfg = with_flags(params.telemetry, args.zenoh_config, args.zenoh_listen, args.zenoh_connect)
    telemetry = None if args.no_zenoh or not tcfg.enabled else Telemetry(args.sysid, tcfg)
    ap = Autopilot(
        params=params,
        estimator=estimator,
        controller=controller,
        flight=flight,
        plant=plant,
        gcs=gcs,
        lockstep=not args.realtime,
        spin_s=args.spin_us * 1e-6,
        telemetry=telemetry or NullTelemetry(args.sysid),
        timing=LoopTiming(params.loop.rate_hz),
        controller_name=ctrl_name,
        truth_factory=truth_factory,
        sysid=args.sysid,
        mixer=mixer,
    )
    _wire_servers(ap, params, controller.params)
    from autopilot import onboard

    ap.flight_log = onboard.attach(ap, args.log_dir, args.log_rate)
    return ap, telemetry


def _wire_servers(ap, params, control_params) -> None:
    """Parameter and mission protocol servers, and what a parameter change does."""
    from autopilot.control.params import ControlParams
    from autopilot.control.registry import make_controller
    from autopilot.flight.logic import LANDED_ON_GROUND
    from autopilot.mavlink.mission_server import MissionServer
    from autopilot.mavlink.params_server import ParamServer, ParamStore

    store = ParamStore(params, control_params or ControlParams())

    def flying() -> bool:
        return ap.flight.armed and ap.flight.landed_state != LANDED_ON_GROUND

    def changed(new_ap, new_ctrl, name: str) -> None:
        ap.apply_params(new_ap)
        if new_ctrl is not ap.controller.params or new_ap.controller.name != ap.controller_name:
            # A new controller with the new gains; its observers, network and auxiliary states
            # start again from zero (they converge within 1/L of a second, docs/parameters.md).
            ctrl = make_controller(new_ap.controller.name, params=new_ctrl)
            ap.replace_controller(ctrl, new_ap.controller.name)

    store.on_change(changed)
    ap.attach_params(ParamServer(store, flying=flying))
    # A telemetry radio's RADIO_STATUS: its free buffer scales that link's streams (budget.py)
    ap.router.on("RADIO_STATUS", lambda ep, msg, now: ep.radio_status(msg.txbuf, now))

    def home():
        h = ap.home
        if h is None:
            return None
        from quadsil.frames import GeoOrigin

        return GeoOrigin(h.lat_deg, h.lon_deg, h.alt_m)

    ap.attach_mission(
        MissionServer(
            lambda: ap.params,
            home=lambda: home() or ap.estimator.origin,
            origin=lambda: ap.estimator.origin,
        )
    )


def _addr(hostport: str) -> tuple[str, int] | None:
    if not hostport or hostport.lower() == "none":
        return None
    host, _, port = hostport.rpartition(":")
    return (host or "127.0.0.1", int(port))


def _rel(base: Path, p: str) -> Path | None:
    if not p:
        return None
    q = Path(p)
    return q if q.is_absolute() else base / q


if __name__ == "__main__":
    sys.exit(main())
