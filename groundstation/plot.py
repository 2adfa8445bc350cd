"""`gs plot`: paper-style figures and a metrics summary from a recorded flight.

Input: OUT.telemetry.jsonl from `gs record` / `gs demo` (zenoh `state`, `reference`,
`control`, `observer`, `status`), with OUT.tlog beside it for home; or a tlog alone, as
MAVProxy, QGroundControl or `gs record --no-zenoh` write it (plot_tlog.py: positions,
setpoints, attitude, modes and armed state from the MAVLink messages); or an onboard ULog
(.ulg), PX4's or quadsil's autopilot's (plot_ulog.py).

One frame for every figure and metric, the operator's (groundstation/userframe.py): N, E, U
metres from home (HOME_POSITION of the tlog, else `status.home_m`; without either, from the
local origin, and the labels say so), heading in degrees (0 north, 90 east), roll and pitch as
MAVLink's (FRD). Time: seconds from the start of the recording, on the autopilot clock
(simulation time in lockstep); `t0_s` in the metrics is that clock's value at the start.

The tracking error uses the plant's ground truth (`state.truth`) when it was recorded, the
estimate otherwise; the metrics say which. Segments: the stretches of one flight mode while
armed (disarmed time on the ground is no segment), named by what they are: takeoff, hold,
goto (a hold whose setpoint moved), trajectory NAME (the operator's `trajectory NAME` mark,
as `gs demo` writes), mission, offboard, land, rtl.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation import userframe
from groundstation.link import UsageError
from groundstation.record import read_jsonl
from quadsil import frames


def _arr(v, n: int) -> list[float]:
    if not isinstance(v, list):
        return [math.nan] * n
    return [math.nan if x is None else float(x) for x in v[:n]] + [math.nan] * (n - len(v))


@dataclass
class Series:
    t: np.ndarray
    y: np.ndarray  # (n, k)


@dataclass
class Flight:
    """A recorded flight in the operator's frame (module docstring), t from the start."""

    pos: Series | None = None  # what the error is measured on
    pos_source: str = "estimate"
    est: Series | None = None  # N, E, U from home, m
    truth: Series | None = None
    att: Series | None = None  # roll, pitch, heading, deg (estimate)
    att_truth: Series | None = None
    ref_pos: Series | None = None
    ref_heading: Series | None = None  # deg
    ref_source: list[tuple[float, str]] | None = None  # (t, mode) at each change
    armed: list[tuple[float, bool]] = field(default_factory=list)  # (t, armed) at each change
    u_cmd: Series | None = None
    u_app: Series | None = None
    att_d: Series | None = None  # roll_d, pitch_d, deg, from the controller internals
    # estimate - truth, at the state rows that carry both: N E U m, N E U m/s, roll pitch deg
    est_err: Series | None = None
    vel_err: Series | None = None
    att_err: Series | None = None
    d_t: Series | None = None  # observer D_t_hat, N E U, m/s^2
    d_tau: Series | None = None  # observer D_tau_hat, rad/s^2 (Euler-rate axes phi theta psi)
    aux: dict[str, Series] = field(default_factory=dict)  # anti-windup states lambda1..4
    nn: dict[str, Series] = field(default_factory=dict)  # network weight norms
    events: list[tuple[float, str]] = field(default_factory=list)  # gs/event marks
    frame: str = userframe.FROM_ORIGIN
    t0_s: float = 0.0  # the autopilot clock at the recording's start


def _series(rows: list[tuple[float, list[float]]]) -> Series | None:
    if not rows:
        return None
    rows.sort(key=lambda r: r[0])
    return Series(np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=float))


def attitude_deg(euler_rad) -> list[float]:
    """Internal (phi, theta, psi) -> (roll, pitch, heading) in degrees, MAVLink's sense."""
    e = _arr(euler_rad, 3)
    if not all(math.isfinite(x) for x in e):
        return [math.nan] * 3
    return [math.degrees(a) for a in frames.euler_internal_to_ned(e)]


def unwrap_deg(s: Series | None, col: int) -> None:
    """Heading without the +-180 jumps (a turn through south reads as one line)."""
    if s is not None:
        y = s.y[:, col]
        ok = np.isfinite(y)
        y[ok] = np.degrees(np.unwrap(np.radians(y[ok])))


def load_flight(jsonl: Path, home_ned=None) -> Flight:
    """The telemetry (world ENU from the local origin) in the operator's frame; home_ned:
    HOME_POSITION's x, y, z (the tlog's), else the status topic's home_m when it has one."""
    rows = read_jsonl(jsonl)
    if home_ned is None:
        for topic, d in rows:
            h = d.get("home_m") if topic == "status" else None
            if isinstance(h, list) and len(h) == 3 and None not in h:
                home_ned = frames.enu_to_ned(h)
                break
    times = [d["t_s"] for _, d in rows if isinstance(d.get("t_s"), (int, float))]
    t0 = float(min(times)) if times else 0.0

    def neu(v) -> list[float]:
        p = _arr(v, 3)
        return list(userframe.neu_from_enu(p, home_ned))

    est, tru, att, att_t, rp, ry, uc, ua, ad, dt, dtau = ([] for _ in range(11))
    e_pos, e_vel, e_att = [], [], []
    aux: dict[str, list] = {}
    nn: dict[str, list] = {}
    sources: list[tuple[float, str]] = []
    armed: list[tuple[float, bool]] = []
    events: list[tuple[float, str]] = []
    for topic, d in rows:
        t = d.get("t_s")
        if not isinstance(t, (int, float)):
            continue
        t = float(t) - t0
        if topic == "gs_event":
            events.append((t, str(d.get("event", ""))))
        elif topic == "state":
            e = d.get("estimate") or {}
            est.append((t, neu(e.get("position_m"))))
            att.append((t, attitude_deg(e.get("euler_rad"))))
            if d.get("truth"):
                tr = d["truth"]
                tru.append((t, neu(tr.get("position_m"))))
                att_t.append((t, attitude_deg(tr.get("euler_rad"))))
                e_pos.append((t, _diff(est[-1][1], tru[-1][1])))
                e_vel.append((t, _diff(_vec_neu(e.get("velocity_mps")),
                                       _vec_neu(tr.get("velocity_mps")))))  # fmt: skip
                e_att.append((t, _diff(att[-1][1][:2], att_t[-1][1][:2])))
        elif topic == "status" and "armed" in d:
            if not armed or armed[-1][1] != bool(d["armed"]):
                armed.append((t, bool(d["armed"])))
        elif topic == "reference":
            rp.append((t, neu(d.get("position_m"))))
            yaw = d.get("yaw_rad")
            ry.append((t, [userframe.heading_deg(yaw) if yaw is not None else math.nan]))
            src = str(d.get("source", "?"))
            if not sources or sources[-1][1] != src:
                sources.append((t, src))
        elif topic == "control":
            uc.append((t, _arr(d.get("u_commanded"), 4)))
            ua.append((t, _arr(d.get("u_applied"), 4)))
            it = d.get("internals") or {}
            if "phi_d" in it or "theta_d" in it:
                des = attitude_deg([_num(it.get("phi_d")), _num(it.get("theta_d")), 0.0])
                ad.append((t, des[:2]))
            for k, v in it.items():
                if k.startswith("lambda"):
                    aux.setdefault(k, []).append((t, _arr(v if isinstance(v, list) else [v], 3)))
        elif topic == "observer":
            s = d.get("signals") or {}
            if "D_t_hat" in s:
                dt.append((t, neu(s["D_t_hat"])))  # a vector in world ENU, not a position
            if "D_tau_hat" in s:
                dtau.append((t, _arr(s["D_tau_hat"], 3)))
            for k, v in s.items():
                if "norm" in k.lower() and isinstance(v, (int, float)):
                    nn.setdefault(k, []).append((t, [float(v)]))
    f = Flight(
        est=_series(est), truth=_series(tru), att=_series(att), att_truth=_series(att_t),
        ref_pos=_series(rp), ref_heading=_series(ry), ref_source=sources or None, armed=armed,
        u_cmd=_series(uc), u_app=_series(ua), att_d=_series(ad), d_t=_series(dt),
        est_err=_series(e_pos), vel_err=_series(e_vel), att_err=_series(e_att),
        d_tau=_series(dtau), events=events, t0_s=t0,
        aux={k: s for k, v in aux.items() if (s := _series(v)) is not None},
        nn={k: s for k, v in nn.items() if (s := _series(v)) is not None},
        frame=userframe.FROM_HOME if home_ned is not None else userframe.FROM_ORIGIN,
    )  # fmt: skip
    if f.d_t is not None and home_ned is not None:  # a vector: home's offset does not apply
        f.d_t.y = f.d_t.y + np.array([home_ned[0], home_ned[1], -home_ned[2]])
    for s in (f.att, f.att_truth):
        unwrap_deg(s, 2)
    unwrap_deg(f.ref_heading, 0)
    f.pos, f.pos_source = (f.truth, "truth") if f.truth is not None else (f.est, "estimate")
    return f


def _vec_neu(v) -> list[float]:
    """A world ENU vector (a velocity: no home offset) -> N, E, U."""
    x = _arr(v, 3)
    return [x[1], x[0], x[2]]


def _diff(a, b) -> list[float]:
    """a - b per component (NaN where either is missing)."""
    return [float(x) - float(y) for x, y in zip(a, b, strict=True)]


def _rms(s: Series | None) -> list[float] | None:
    if s is None:
        return None
    y = s.y[np.all(np.isfinite(s.y), axis=1)]
    return [round(float(v), 4) for v in np.sqrt(np.mean(y**2, 0))] if len(y) else None


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


@dataclass
class PlotResult:
    figures: list[Path]
    metrics: dict
    metrics_path: Path


def resolve_log(log: Path) -> tuple[Path | None, Path | None]:
    """OUT, OUT.tlog or OUT.telemetry.jsonl -> (jsonl or None, tlog or None); a tlog alone
    (MAVProxy's `mav.tlog`, a `--no-zenoh` recording) is a recording too."""
    s = str(log)
    for suffix in (".telemetry.jsonl", ".tlog"):
        if s.endswith(suffix):
            s = s[: -len(suffix)]
    jsonl, tlog = Path(s + ".telemetry.jsonl"), Path(s + ".tlog")
    if not jsonl.exists() and not tlog.exists():
        raise UsageError(
            f"{log}: no such recording (give OUT, OUT.tlog, OUT.telemetry.jsonl or any tlog)"
        )
    return (jsonl if jsonl.exists() else None), (tlog if tlog.exists() else None)


def tracking_error(f: Flight) -> Series | None:
    """position - reference at the position samples within the reference's time span."""
    if f.pos is None or f.ref_pos is None or len(f.ref_pos.t) < 2:
        return None
    t = f.pos.t
    keep = (t >= f.ref_pos.t[0]) & (t <= f.ref_pos.t[-1])
    t = t[keep]
    if t.size == 0:
        return None
    ref = np.column_stack([np.interp(t, f.ref_pos.t, f.ref_pos.y[:, i]) for i in range(3)])
    return Series(t, f.pos.y[keep] - ref)


SEGMENT_NAMES = {"AUTO.TAKEOFF": "takeoff", "AUTO.LOITER": "hold", "AUTO.LAND": "land",
                 "AUTO.RTL": "rtl", "AUTO.MISSION": "mission", "OFFBOARD": "offboard",
                 "AUTO.TRAJECTORY": "trajectory", "POSCTL": "position", "ALTCTL": "altitude",
                 "trajectory": "trajectory", "mission": "mission"}  # fmt: skip
GOTO_MOVE_M = 0.5  # a hold whose setpoint moved more than this is a goto (DO_REPOSITION)
GOTO_SETTLE_S = 1.0


def armed_spans(f: Flight, t_end: float) -> list[tuple[float, float]]:
    """(t0, t1) while armed; no armed state in the recording: the whole of it."""
    if not f.armed:
        return [(0.0, t_end)]
    out, start = [], None
    for t, a in f.armed:
        if a and start is None:
            start = t
        elif not a and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, t_end))
    return out


def segments(f: Flight) -> list[tuple[str, str, float, float]]:
    """(name, mode, t0, t1) of each stretch of one mode while armed (module docstring)."""
    if not f.ref_source:
        return []
    ends = [s.t[-1] for s in (f.ref_pos, f.pos, f.u_app) if s is not None and len(s.t)]
    t_end = float(max(ends)) if ends else f.ref_source[-1][0]
    spans = armed_spans(f, t_end)
    out = []
    for i, (a, mode) in enumerate(f.ref_source):
        b = f.ref_source[i + 1][0] if i + 1 < len(f.ref_source) else t_end
        for s0, s1 in spans:
            t0, t1 = max(a, s0), min(b, s1)
            if t1 > t0:
                out.append((_segment_name(f, mode, t0, t1), mode, float(t0), float(t1)))
    return out


def _segment_name(f: Flight, mode: str, t0: float, t1: float) -> str:
    name = SEGMENT_NAMES.get(mode, mode.removeprefix("AUTO.").lower())
    if name == "trajectory":
        marks = [e for t, e in f.events if t <= t0 + 0.5 and e.startswith("trajectory ")]
        return marks[-1] if marks else name
    if name == "hold" and f.ref_pos is not None:
        # from GOTO_SETTLE_S on: a hold re-references once as it begins (the end of a
        # trajectory, the current position), which is no goto
        w = (f.ref_pos.t >= t0 + GOTO_SETTLE_S) & (f.ref_pos.t <= t1)
        r = f.ref_pos.y[w]
        r = r[np.all(np.isfinite(r), axis=1)]
        if len(r) and float(np.linalg.norm(r.max(axis=0) - r.min(axis=0))) > GOTO_MOVE_M:
            return "goto"
    return name


def _metrics_window(f: Flight, err: Series | None, t0: float, t1: float) -> dict:
    m: dict = {"t0_s": round(t0, 3), "duration_s": round(t1 - t0, 3)}
    if err is not None:
        w = (err.t >= t0) & (err.t <= t1)
        e = err.y[w]
        e = e[np.all(np.isfinite(e), axis=1)]
        if len(e):
            n = np.linalg.norm(e, axis=1)
            m["rmse_m"] = [round(float(v), 4) for v in np.sqrt(np.mean(e**2, axis=0))]
            m["rms_norm_m"] = round(float(np.sqrt(np.mean(n**2))), 4)
            m["max_norm_m"] = round(float(n.max()), 4)
            m["final_norm_m"] = round(float(n[-1]), 4)
    if f.u_cmd is not None and f.u_app is not None:
        w = (f.u_app.t >= t0) & (f.u_app.t <= t1)
        if w.any():
            ua, uc = f.u_app.y[w], f.u_cmd.y[w]
            sat = np.abs(ua - uc) > 1e-6
            m["saturated_fraction"] = [round(float(v), 4) for v in sat.mean(axis=0)]
            m["max_abs_u_applied"] = [round(float(v), 3) for v in np.nanmax(np.abs(ua), axis=0)]
            m["max_abs_u_commanded"] = [round(float(v), 3) for v in np.nanmax(np.abs(uc), axis=0)]
    return m


def compute_metrics(f: Flight) -> dict:
    err = tracking_error(f)
    segs = segments(f)
    if segs:  # the flight: first armed segment to the last
        t0, t1 = segs[0][2], segs[-1][3]
    else:
        t0 = float(f.ref_pos.t[0]) if f.ref_pos is not None else 0.0
        t1 = float(f.ref_pos.t[-1]) if f.ref_pos is not None else 0.0
    out = {
        "position_source": f.pos_source,
        "frame": f"{f.frame}, m; t from the recording's start, s",
        "recording_t0_s": round(f.t0_s, 3),
        "flight": _metrics_window(f, err, t0, t1),
        "segments": [
            {"name": name, "source": mode, **_metrics_window(f, err, a, b)}
            for name, mode, a, b in segs
        ],
    }
    for key, s in (("estimate_error_rms_m", f.est_err), ("velocity_error_rms_mps", f.vel_err),
                   ("attitude_error_rms_deg", f.att_err)):  # fmt: skip
        if (r := _rms(s)) is not None:
            out[key] = r
    return out


def metrics_table(metrics: dict, min_s: float = 3.0):
    """The flight and its segments of at least min_s (all of them are in the JSON)."""
    from rich.table import Table

    t = Table(title=f"tracking error of the {metrics.get('position_source')} position, m")
    for c in ("segment", "T s", "RMSE N E U", "RMS|e|", "max|e|", "sat% u1-u4"):
        t.add_column(c, justify="right", no_wrap=True)
    segs = [(s["name"], s) for s in metrics["segments"] if s.get("duration_s", 0) >= min_s]
    for name, m in [("flight", metrics["flight"]), *segs]:
        t.add_row(
            name,
            f"{m.get('duration_s', 0):.1f}",
            " ".join(f"{v:.3f}" for v in m.get("rmse_m", [])) or "-",
            f"{m['rms_norm_m']:.3f}" if "rms_norm_m" in m else "-",
            f"{m['max_norm_m']:.3f}" if "max_norm_m" in m else "-",
            " ".join(f"{100 * v:.0f}" for v in m.get("saturated_fraction", [])) or "-",
        )
    return t


def _load(log: Path) -> tuple[Flight, str]:
    """(the flight, the path stem figures are named after) of a recording or an onboard log."""
    from groundstation import plot_tlog

    if log.suffix == ".ulg":  # an onboard log: PX4's, or quadsil's (plot_ulog.py)
        from groundstation import plot_ulog

        if not log.is_file():
            raise UsageError(f"{log}: no such ULog")
        return plot_ulog.load_ulog(log), str(log)[: -len(".ulg")]
    jsonl, tlog = resolve_log(log)
    if jsonl is None:
        assert tlog is not None
        return plot_tlog.load_tlog(tlog), str(tlog)[: -len(".tlog")]
    f = load_flight(jsonl, plot_tlog.home_ned(tlog) if tlog is not None else None)
    if f.pos is None and tlog is not None:
        f.pos = f.est = plot_tlog.load_tlog(tlog).est
        f.pos_source = "estimate (tlog LOCAL_POSITION_NED)"
    return f, str(jsonl)[: -len(".telemetry.jsonl")]


def plot_log(log: Path, out_dir: Path | None = None, scenario: Path | None = None) -> PlotResult:
    """Figures + metrics of a recording (resolve_log). scenario: the simplant scenario TOML
    the flight ran (default: scenario.toml beside the recording, as `gs demo` writes it),
    for the true disturbance on the observer figure."""
    from groundstation import plot_figures

    f, base = _load(log)
    if f.pos is None and f.ref_pos is None and f.u_app is None:
        raise UsageError(f"{log}: no state, reference or control samples to plot")
    out_dir = out_dir or Path(base).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = Path(base).name
    if scenario is None and (Path(base).parent / "scenario.toml").exists():
        scenario = Path(base).parent / "scenario.toml"
    truth_d = plot_figures.true_disturbance(scenario, f) if scenario is not None else None
    figs = plot_figures.draw_all(f, segments(f), tracking_error(f), out_dir, stem, truth_d)
    metrics = compute_metrics(f)
    metrics["figures"] = [str(p) for p in figs]
    mpath = out_dir / f"{stem}_metrics.json"
    mpath.write_text(json.dumps(metrics, indent=2) + "\n")
    return PlotResult(figs, metrics, mpath)
