"""A zenoh router: a zenoh session opened from a router-mode JSON5 config, kept open until
SIGINT/SIGTERM. The compose stack's "zenoh" service; any zenohd 1.x can take its place with
the same config file (`zenohd -c docker/zenoh-router.json5`).

    python docker/zenoh_router.py docker/zenoh-router.json5 [--listen tcp/127.0.0.1:7447]

`--listen` (repeatable) replaces the file's listen endpoints (tests use a free port).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="zenoh_router", description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="zenoh JSON5 config file (mode: router)")
    p.add_argument("--listen", action="append", help="endpoint to listen on instead of the file's")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    stop = threading.Event()  # handlers first: a stop during start-up is still a clean one
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _s, _f: stop.set())
    import zenoh

    try:
        conf = zenoh.Config.from_file(args.config)
        if args.listen:
            conf.insert_json5("listen/endpoints", json.dumps(args.listen))
        mode = json.loads(conf.get_json("mode"))
        if mode != "router":
            print(f"zenoh_router: {args.config}: mode is {mode!r}, not 'router'", file=sys.stderr)
            return 2
        session = zenoh.open(conf)
    except Exception as e:  # zenoh raises ZError with a readable message
        print(f"zenoh_router: cannot start: {e}", file=sys.stderr)
        return 1
    endpoints = json.loads(conf.get_json("listen/endpoints"))
    print(f"zenoh_router: {session.zid()} listening on {endpoints}", flush=True)
    while not stop.wait(1.0):
        pass
    session.close()
    print("zenoh_router: stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
