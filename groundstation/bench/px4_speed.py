"""`gs bench --lockstep --autopilot px4|both`: the lockstep speed of quadsil's autopilot and of
PX4 SITL on the same plant, in one run (issue 16 item 5; docs/timing.md).

Each autopilot gets a fresh simplant for `duration_s` simulated seconds at `rate_hz`,
`--speed-factor max`, the hover scenario on the ground, disarmed: every loop runs (sensors,
estimator, controllers; PX4's logger too) and nothing flies, so neither is favoured by a
flight the other does not make. The figure is the plant's own `steps / rate /
stepping_wall_s` (simplant's `stats` line); PX4's includes its boot (free-run at one step per
period of wall time until its first answer, ~40 steps). quadsil's pair: `simplant --link
udpin` + `autopilot --no-zenoh`, no GCS links; PX4's: `simplant --px4` (TCP) + PX4 `none_iris`
with px4/quad_x.params (groundstation.sitl_px4). Like `gs bench`, a measurement: it asserts
nothing, and it never imports simplant or the autopilot (processes and their stats line).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from groundstation.link import GsError
from quadsil import supervise

REPO_DIR = Path(__file__).resolve().parents[2]
AUTOPILOTS = ("quadsil", "px4", "both")
PX4_INSTANCE = 7  # tests/peers.py "px4_sitl_launcher": PX4's ports + 7
STATS_PREFIX = "simplant: stats "


@dataclass
class SpeedConfig:
    autopilot: str = "both"  # quadsil, px4 or both
    rate_hz: float = 250.0  # PX4 runs 250 Hz as shipped (IMU_INTEG_RATE)
    duration_s: float = 20.0  # simulated seconds per autopilot
    instance: int = PX4_INSTANCE
    python: str = sys.executable
    timeout_s: float = 600.0  # wall time per autopilot, then it is stopped


def plant_stats(log_text: str) -> dict:
    """The last `simplant: stats {json}` line of a plant's output; ValueError if none."""
    lines = [x for x in log_text.splitlines() if x.startswith(STATS_PREFIX)]
    if not lines:
        raise ValueError("simplant wrote no stats line (did it exit cleanly?)")
    return json.loads(lines[-1][len(STATS_PREFIX) :])


def speed_row(stats: dict, rate_hz: float) -> dict:
    """Simulated seconds per wall second and the round trip from a plant's stats."""
    wall = stats["stepping_wall_s"]
    rt = stats.get("round_trip_us") or {}
    return {
        "sim_s_per_wall_s": stats["steps"] / rate_hz / wall if wall > 0 else None,
        "steps": stats["steps"],
        "stepping_wall_s": wall,
        "round_trip_p50_us": rt.get("p50"),
        "round_trip_p99_us": rt.get("p99"),
        "freerun_steps": stats.get("freerun_steps", 0),
    }


def run_quadsil(cfg: SpeedConfig) -> dict:
    """simplant + quadsil's autopilot, lockstep at max for cfg.duration_s: the plant's stats."""
    port = supervise.free_port()
    env = supervise.python_env()
    rate = f"{cfg.rate_hz:g}"
    plant = supervise.spawn(
        [cfg.python, "-m", "simplant", "--link", f"udpin:127.0.0.1:{port}", "--rate", rate,
         "--duration", f"{cfg.duration_s:g}", "--speed-factor", "max"],
        cwd=REPO_DIR, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    ap = supervise.spawn(
        [cfg.python, "-m", "autopilot", "--plant", f"udpout:127.0.0.1:{port}", "--rate", rate,
         "--gcs", "none", "--api", "none", "--no-zenoh"],
        cwd=REPO_DIR, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out, _ = plant.communicate(timeout=cfg.timeout_s)
    except subprocess.TimeoutExpired:
        raise GsError(f"quadsil's pair ran over {cfg.timeout_s:g} s of wall time") from None
    finally:
        supervise.stop(plant, 5.0)
        supervise.finish(ap, 10.0, signal.SIGINT)
    return plant_stats(out)


def run_px4(cfg: SpeedConfig) -> dict:
    """simplant --px4 + PX4 SITL for cfg.duration_s simulated seconds: the plant's stats.
    Px4Missing (a GsError naming both places looked in) when there is no PX4."""
    from groundstation.sitl_px4 import Px4Sitl, Px4SitlConfig, find_peers

    peers = find_peers()
    with tempfile.TemporaryDirectory(prefix="gs-bench-px4-") as tmp:
        more = ["--duration", f"{cfg.duration_s:g}", "--rate", f"{cfg.rate_hz:g}"]
        pcfg = Px4SitlConfig(instance=cfg.instance, log_dir=Path(tmp), peers=peers,
                             speed_factor="max", plant_args=more, python=cfg.python)  # fmt: skip
        with Px4Sitl(pcfg) as sitl:
            plant = sitl.children[0]
            end = time.monotonic() + cfg.timeout_s
            while plant.alive() and time.monotonic() < end:
                time.sleep(0.2)
            if plant.alive():
                raise GsError(f"PX4's pair ran over {cfg.timeout_s:g} s of wall time")
        return plant_stats((Path(tmp) / "simplant.log").read_text())


def run_speed(cfg: SpeedConfig, say=print) -> dict:
    """The side-by-side run: {"config": ..., "rows": {name: speed_row}} (quadsil first)."""
    if cfg.autopilot not in AUTOPILOTS:
        raise GsError(f"--autopilot {cfg.autopilot!r}: one of {', '.join(AUTOPILOTS)}")
    names = ["quadsil", "px4"] if cfg.autopilot == "both" else [cfg.autopilot]
    rows = {}
    for name in names:
        say(f"lockstep speed: {name} on simplant, {cfg.duration_s:g} s simulated ...")
        try:
            stats = run_quadsil(cfg) if name == "quadsil" else run_px4(cfg)
        except (RuntimeError, ValueError, OSError) as e:  # a child that failed: its tail
            raise GsError(f"{name}'s run failed: {e}") from None
        rows[name] = speed_row(stats, cfg.rate_hz)
    conf = {"rate_hz": cfg.rate_hz, "duration_s": cfg.duration_s, "scenario": "hover",
            "armed": False, "speed_factor": "max", "px4_instance": cfg.instance}  # fmt: skip
    return {"config": conf, "rows": rows}


def speed_text(rep: dict) -> str:
    """The report as a small table (one row per autopilot)."""
    c = rep["config"]
    lines = [f"lockstep speed on the same plant: {c['rate_hz']:g} Hz, {c['duration_s']:g} s "
             "simulated each, hover on the ground, disarmed, --speed-factor max",
             f"{'autopilot':10s} {'sim s / wall s':>14s} {'steps':>7s} {'wall s':>7s} "
             f"{'round trip p50 / p99':>22s} {'free-run':>8s}"]  # fmt: skip
    for name, r in rep["rows"].items():
        sp = r["sim_s_per_wall_s"]
        p50, p99 = r["round_trip_p50_us"], r["round_trip_p99_us"]
        rt = "n/a" if p50 is None else f"{p50 / 1e3:.2f} / {p99 / 1e3:.2f} ms"
        lines.append(f"{name:10s} {'n/a' if sp is None else f'{sp:.2f}':>14s} {r['steps']:7d} "
                     f"{r['stepping_wall_s']:7.1f} {rt:>22s} {r['freerun_steps']:8d}")  # fmt: skip
    return "\n".join(lines) + "\n"


def run_speed_request(cfg: SpeedConfig, json_path: Path, say=print) -> dict:
    """Run, print the table, write json_path (and its .txt)."""
    rep = run_speed(cfg, say)
    text = speed_text(rep)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(rep, indent=2) + "\n")
    json_path.with_suffix(".txt").write_text(text)
    say(text.rstrip("\n"))
    say(f"wrote {json_path}, {json_path.with_suffix('.txt')}")
    return rep
