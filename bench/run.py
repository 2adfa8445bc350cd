"""`make bench`: every benchmark, one after the other, figures printed.

Benchmarks measure; they assert nothing. Run them on an idle machine: the figures of a loaded
2-core machine say more about the other load than about this code. The latency/jitter
benchmark of the real processes is `gs bench` (groundstation/bench.py, docs/timing.md):
`make bench` runs it after these, at 500 Hz, 1 kHz and in lockstep; `make soak` is separate.
"""

from __future__ import annotations

import os
import subprocess
import sys

BENCHES = (
    "bench.bench_model",
    "bench.bench_controller",
    "bench.bench_lockstep",
    "bench.bench_sil",
    "bench.bench_exchange",
    "bench.bench_pingpong",
    "bench.bench_hover_noise",
)


def main() -> int:
    env = dict(os.environ, MAVLINK20="1")
    failed = 0
    for mod in BENCHES:
        print(f"\n=== {mod} ===", flush=True)
        failed += subprocess.call([sys.executable, "-m", mod], env=env) != 0
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
