"""CPU seconds per simulated second of the real lockstep stack, as the tests fly it.

    .venv/bin/python -m bench.bench_stack_cpu [--seconds 20] [--short 2] [--no-zenoh]
        [--no-gcs] [--no-log] [--py-spy DIR] [--json]

Starts `python -m simplant` (scenario `hover`, `--speed-factor max`, lockstep, sleeping in
`select`: no spin) and `python -m autopilot` (the EKF, take-off to 1 m and hold by
`autostart_trajectory`, zenoh telemetry on a loopback listen endpoint, a GCS and an API link
to loopback sockets that this script drains as a ground station would, ULog flight logs) as
`gs sitl --speed-factor max` and the e2e tests run them, unpinned, at normal priority. It
flies `--seconds` and `--short` simulated seconds in two fresh runs and takes the difference
of each process's CPU (utime + stime of /proc/<pid>/stat, all threads, read when the plant
has exited): start-up and imports cancel, what is left is the stepping. Prints CPU s per
simulated s for each process, per exchange (us at 500 Hz) and the wall speed of the long run.

`--py-spy DIR` also samples both processes of the long run with py-spy (PyPI, needs ptrace:
root) into DIR/{simplant,autopilot}.txt (collapsed stacks; `--top` prints the functions with
the most samples, self and inclusive). Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quadsil import supervise

RATE_HZ = 500.0
PARAMS = '[estimator]\nname = "ekf"\n\n[flight]\nautostart_trajectory = "hover"\n'
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> tuple[float, float]:
    """(utime, stime) of a live process, all threads, s."""
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    return int(rest[11]) / CLK_TCK, int(rest[12]) / CLK_TCK


def py_spy() -> str | None:
    here = Path(sys.executable).parent / "py-spy"
    return str(here) if here.exists() else shutil.which("py-spy")


def threads_cpu_s(pid: int) -> dict[str, float]:
    """CPU s (utime + stime) by thread: 'main' (the loop), 'python' (other Python threads:
    the telemetry worker, the flight-log writer), else the OS thread name (zenoh's own)."""
    out: dict[str, float] = collections.defaultdict(float)
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                txt = f.read()
        except OSError:
            continue
        comm = txt[txt.index("(") + 1 : txt.rindex(")")]
        rest = txt.rsplit(")", 1)[1].split()
        name = "main" if int(tid) == pid else ("python" if comm.startswith("python") else comm)
        out[name.rstrip("0123456789-")] += (int(rest[11]) + int(rest[12])) / CLK_TCK
    return dict(out)


def fly(seconds: float, zenoh: bool, gcs: bool, log: bool, spy: Path | None,
        prof: Path | None = None) -> dict:  # fmt: skip
    """One run: (plant CPU s, autopilot CPU s, wall s of the plant's run)."""
    socks = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "p.toml").write_text(PARAMS)
        port = supervise.free_port()
        plant_cmd = [sys.executable, "-m", "simplant", "--link", f"udpin:127.0.0.1:{port}",
                     "--scenario", "hover", "--seed", "0", "--rate", f"{RATE_HZ:g}",
                     "--speed-factor", "max", "--duration", f"{seconds:g}"]  # fmt: skip
        ap_cmd = [sys.executable, "-m", "autopilot", "--plant", f"udpout:127.0.0.1:{port}",
                  "--rate", f"{RATE_HZ:g}", "--params", str(d / "p.toml")]  # fmt: skip
        for opt in ("--gcs", "--api"):
            if gcs:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                s.setblocking(False)
                socks.append(s)
                ap_cmd += [opt, f"udpout:127.0.0.1:{s.getsockname()[1]}"]
            else:
                ap_cmd += [opt, "none"]
        if gcs:
            ap_cmd += ["--gcs-bind", f"127.0.0.1:{supervise.free_port()}"]
        if zenoh:
            ap_cmd += ["--zenoh-listen", f"tcp/127.0.0.1:{supervise.free_port(socket.SOCK_STREAM)}"]
        else:
            ap_cmd.append("--no-zenoh")
        if log:
            ap_cmd += ["--log-dir", str(d / "logs")]
        if prof is not None:  # the main thread only (cProfile), deterministic: ranks, not us
            plant_cmd[1:1] = ["-m", "cProfile", "-o", str(prof / "simplant.prof")]
            ap_cmd[1:1] = ["-m", "cProfile", "-o", str(prof / "autopilot.prof")]
        env = supervise.python_env()
        plant = supervise.spawn(plant_cmd, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)  # fmt: skip
        ap = supervise.spawn(ap_cmd, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)  # fmt: skip
        spies = []
        try:
            if spy is not None:
                time.sleep(1.5)  # past the imports
                for name, p in (("simplant", plant), ("autopilot", ap)):
                    spies.append(subprocess.Popen(
                        [py_spy(), "record", "--pid", str(p.pid), "--rate", "250",
                         "--format", "raw", "--nonblocking", "-o", str(spy / f"{name}.txt")],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
            t0 = time.monotonic()
            plant_cpu = ap_cpu = (0.0, 0.0)
            ap_threads: dict[str, float] = {}
            while plant.poll() is None:  # drain the GCS sockets as a ground station would
                if socks:
                    r = select.select(socks, [], [], 0.05)[0]
                else:
                    r, _ = [], time.sleep(0.05)
                for s in r:
                    while True:
                        try:
                            s.recv(65536)
                        except BlockingIOError:
                            break
                try:
                    plant_cpu = cpu_s(plant.pid)
                    ap_cpu = cpu_s(ap.pid)
                    ap_threads = threads_cpu_s(ap.pid)
                except (OSError, IndexError):
                    pass
                if time.monotonic() - t0 > 600:
                    raise RuntimeError("the plant did not finish in 600 s")
            wall = time.monotonic() - t0
            out = plant.stdout.read() if plant.stdout else ""
            stats = next((ln for ln in out.splitlines() if "stats" in ln), "")
            for s in spies:  # py-spy writes its file on SIGINT
                s.send_signal(signal.SIGINT)
                s.wait(timeout=30)
        finally:
            for s in spies:
                if s.poll() is None:
                    s.kill()
                    s.wait()
            supervise.stop(ap, 10.0)
            if plant.poll() is None:
                supervise.stop(plant, 10.0)
            for s in socks:
                s.close()
    # the last /proc reading before the plant's exit: at most 50 ms of stepping short
    stepping = json.loads(stats.split("stats", 1)[1]) if stats else {}
    return {"plant_cpu_s": plant_cpu, "autopilot_cpu_s": ap_cpu, "wall_s": wall,
            "autopilot_threads": ap_threads,
            "stepping_wall_s": stepping.get("stepping_wall_s")}  # fmt: skip


def top(path: Path, n: int = 25) -> list[tuple[str, int, int]]:
    """(function, self samples, inclusive samples) from a py-spy raw (collapsed) file."""
    self_c: collections.Counter[str] = collections.Counter()
    incl: collections.Counter[str] = collections.Counter()
    total = 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        c = int(count)
        frames_ = [f.split(" (")[0] + " " + f.rsplit("/", 1)[-1].split(":")[0].rstrip(")")
                   for f in stack.split(";")]  # fmt: skip
        total += c
        self_c[frames_[-1]] += c
        for f in set(frames_):
            incl[f] += c
    rows = [(f, self_c[f], incl[f]) for f, _ in incl.most_common(n)]
    return [("TOTAL", total, total), *rows]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="simulated s of the long run")
    p.add_argument("--short", type=float, default=2.0, help="simulated s of the short run")
    p.add_argument("--no-zenoh", action="store_true")
    p.add_argument("--no-gcs", action="store_true", help="no GCS/API links")
    p.add_argument("--no-log", action="store_true", help="no ULog flight log")
    p.add_argument("--py-spy", type=Path, help="sample the long run's processes into DIR")
    p.add_argument("--cprofile", type=Path, help="one more long run under cProfile into DIR")
    p.add_argument("--top", type=int, default=0, help="print this many py-spy rows")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    if a.py_spy is not None:
        if py_spy() is None:
            p.error("py-spy not found (pip install py-spy)")
        a.py_spy.mkdir(parents=True, exist_ok=True)
    opts = (not a.no_zenoh, not a.no_gcs, not a.no_log)
    load = os.getloadavg()[0]
    short = fly(a.short, *opts, None)
    long_ = fly(a.seconds, *opts, a.py_spy)
    sim = a.seconds - a.short
    res = {"load1": load, "seconds": a.seconds, "short": a.short,
           "zenoh": opts[0], "gcs": opts[1], "log": opts[2],
           "speed_x": a.seconds / (long_["stepping_wall_s"] or long_["wall_s"])}  # fmt: skip
    for side in ("plant", "autopilot"):
        (lu, ls), (su, ss) = long_[f"{side}_cpu_s"], short[f"{side}_cpu_s"]
        d = lu + ls - su - ss
        res[f"{side}_cpu_s_per_sim_s"] = d / sim
        res[f"{side}_system_fraction"] = (ls - ss) / d if d > 0 else 0.0
        res[f"{side}_us_per_exchange"] = d / sim / RATE_HZ * 1e6
    lt, st = long_["autopilot_threads"], short["autopilot_threads"]
    res["autopilot_threads_us_per_exchange"] = {
        k: round((lt[k] - st.get(k, 0.0)) / sim / RATE_HZ * 1e6, 1) for k in sorted(lt)
    }
    res["total_cpu_s_per_sim_s"] = res["plant_cpu_s_per_sim_s"] + res["autopilot_cpu_s_per_sim_s"]
    if a.json:
        print(json.dumps(res))
    else:
        print(f"load {load:.1f}; {a.seconds:g} - {a.short:g} simulated s at {RATE_HZ:g} Hz; "
              f"zenoh {opts[0]}, gcs {opts[1]}, flight log {opts[2]}")  # fmt: skip
        for side in ("plant", "autopilot", "total"):
            us = res[f"{side}_cpu_s_per_sim_s"] / RATE_HZ * 1e6
            sysf = res.get(f"{side}_system_fraction")
            sys_txt = f", {100 * sysf:.0f} % in the kernel" if sysf is not None else ""
            print(f"  {side:9s} {res[f'{side}_cpu_s_per_sim_s']:.3f} CPU s / sim s "
                  f"({us:.0f} us per exchange{sys_txt})")  # fmt: skip
        by_thread = res["autopilot_threads_us_per_exchange"]
        print(f"  autopilot by thread (us per exchange): {by_thread}")
        print(f"  speed {res['speed_x']:.2f}x real time (long run, unpinned, no spin)")
    if a.cprofile is not None:
        import pstats

        a.cprofile.mkdir(parents=True, exist_ok=True)
        fly(a.seconds, *opts, None, a.cprofile)
        for name in ("simplant", "autopilot"):
            print(f"\n{name} (cProfile, main thread, by own time)")
            pstats.Stats(str(a.cprofile / f"{name}.prof")).sort_stats("tottime").print_stats(
                a.top or 30
            )
    if a.py_spy is not None and a.top:
        for name in ("simplant", "autopilot"):
            f = a.py_spy / f"{name}.txt"
            if not f.exists():
                continue
            rows = top(f, a.top)
            tot = rows[0][1] or 1
            print(f"\n{name}: {tot} samples; self %, inclusive %")
            for fn, s, i in rows[1:]:
                print(f"  {100 * s / tot:5.1f} {100 * i / tot:5.1f}  {fn}")
    return 0


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.exit(main())
