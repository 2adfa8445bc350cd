"""Instructions per lockstep exchange, per side: a figure the machine's load cannot move.

    .venv/bin/python -m bench.bench_exchange_ir [--side plant|autopilot|both]
        [--phase hover|paper] [--from-step 500] [--to-step 1500]

On a shared or virtual machine the CPU time of a step moves by 2x from run to run with the
other tenants' load (`bench_exchange` at load 6-9 on 2 cores: the same code measured 229 and
328 us per plant step), so a 10 % change cannot be seen in time. Instructions retired can:
this records a flight of the in-process pair of `bench_exchange` (its `HASH_PHASES`: the two
phases of `gs bench`), then replays ONE side of it under valgrind (`--tool=cachegrind
--cache-sim=no`, Debian's valgrind) for `from` and for `to` exchanges and prints the
difference per exchange: start-up and imports cancel, what is left is that side's Python
per step (the plant: encode, parse the answer, integrate; the autopilot: parse, estimator,
flight logic, controller, answer, the after-send work). The replay checks every byte it
produces against the recording, so it is also a per-side bit-identity check. Compare two
checkouts by running it in each (same valgrind, same Python).
"""

from __future__ import annotations

import argparse
import os
import pickle
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from bench import bench_exchange as be

EKF = Path(__file__).resolve().parents[1] / "experiments" / "sil" / "estimator_paper.toml"


def _pair(d: Path, phase: str):
    params = dict(be.HASH_PHASES)[phase].format(ekf=EKF)
    return be.build_pair(d, False, 500.0, params, phase)


def record(phase: str, steps: int) -> list[tuple[bytes, bytes]]:
    """(plant datagram, autopilot answer) of each exchange of a fresh in-process flight."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        srv, ap, cap = _pair(Path(d), phase)
        try:
            for k in range(steps):
                data = b"".join(srv._encode(k))
                be.autopilot_receive(ap, data)
                answer = b"".join(cap.out)
                out.append((data, answer))
                be.plant_receive(srv, cap, k)
        finally:
            ap.close()
    return out


def replay(side: str, phase: str, rec: list[tuple[bytes, bytes]]) -> None:
    """One side alone, fed the other's recorded bytes; raises if its own bytes differ."""
    with tempfile.TemporaryDirectory() as d:
        srv, ap, cap = _pair(Path(d), phase)
        try:
            for k, (data, answer) in enumerate(rec):
                if side == "plant":
                    if b"".join(srv._encode(k)) != data:
                        raise SystemExit(f"plant: step {k} differs from the recording")
                    cap.out[:] = [answer]
                    be.plant_receive(srv, cap, k)
                else:
                    be.autopilot_receive(ap, data)
                    if b"".join(cap.out) != answer:
                        raise SystemExit(f"autopilot: answer {k} differs from the recording")
                    cap.out.clear()
        finally:
            ap.close()


def instructions(side: str, phase: str, rec_file: Path, steps: int) -> int:
    """Instructions (valgrind "I refs") of a whole replay process of `steps` exchanges."""
    cmd = ["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null",
           sys.executable, "-m", "bench.bench_exchange_ir", "--child", side, phase,
           str(rec_file), str(steps)]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=1800,
                       cwd=Path(__file__).resolve().parents[1])  # fmt: skip
    m = re.search(r"I\s+refs:\s+([\d,]+)", r.stderr)
    if r.returncode != 0 or m is None:
        raise SystemExit(f"valgrind failed ({r.returncode}): {r.stderr[-2000:]}")
    return int(m.group(1).replace(",", ""))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--side", choices=("plant", "autopilot", "both"), default="both")
    p.add_argument("--phase", choices=tuple(dict(be.HASH_PHASES)), default="paper")
    p.add_argument("--from-step", type=int, default=500)
    p.add_argument("--to-step", type=int, default=1500)
    p.add_argument("--child", nargs=4, metavar=("SIDE", "PHASE", "FILE", "N"),
                   help=argparse.SUPPRESS)  # fmt: skip
    a = p.parse_args(argv)
    if a.child:
        side, phase, fn, n = a.child
        replay(side, phase, pickle.loads(Path(fn).read_bytes())[: int(n)])
        return 0
    if shutil.which("valgrind") is None:
        print("valgrind not found (Debian: apt-get install valgrind)", file=sys.stderr)
        return 2
    if not 0 <= a.from_step < a.to_step:
        p.error("need 0 <= --from-step < --to-step")
    sides = ("plant", "autopilot") if a.side == "both" else (a.side,)
    with tempfile.TemporaryDirectory() as d:
        rec_file = Path(d) / "flight.pkl"
        rec_file.write_bytes(pickle.dumps(record(a.phase, a.to_step)))
        for side in sides:
            lo = instructions(side, a.phase, rec_file, a.from_step)
            hi = instructions(side, a.phase, rec_file, a.to_step)
            per = (hi - lo) / (a.to_step - a.from_step)
            print(f"{side}: {per:,.0f} instructions per exchange ({a.phase} phase, exchanges "
                  f"{a.from_step}-{a.to_step}, valgrind cachegrind)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
