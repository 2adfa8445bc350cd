"""`gs plot`: paper-style figures and a metrics summary from a recorded flight.

Input: OUT.telemetry.jsonl from `gs record` / `gs demo` (zenoh `state`, `reference`,
`control`, `observer`); when it has no `state` samples, positions come from OUT.tlog's
LOCAL_POSITION_NED instead. Time axis: the autopilot clock t_s (simulation time in lockstep).
Frames: world ENU as the telemetry carries it (x east, y north, z up).

The tracking error uses the plant's ground truth (`state.truth`) when it was recorded, the
estimate otherwise; the metrics say which. Metrics are given for the whole flight and for each
segment of the reference (`reference.source`: takeoff, hold, paper, circle, land...).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.link import UsageError
from groundstation.record import read_jsonl
from quadsil import frames, wire

NAN3 = (math.nan, math.nan, math.nan)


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
    pos: Series | None = None  # what the error is measured on
    pos_source: str = "estimate"
    est: Series | None = None
    truth: Series | None = None
    euler: Series | None = None
    ref_pos: Series | None = None
    ref_yaw: Series | None = None
    ref_source: list[tuple[float, str]] | None = None  # (t, source) at each change
    u_cmd: Series | None = None
    u_app: Series | None = None
    att_d: Series | None = None  # phi_d, theta_d from the controller internals
    d_t: Series | None = None
    d_tau: Series | None = None
    events: list[tuple[float, str]] = field(default_factory=list)  # gs/event marks


def _series(rows: list[tuple[float, list[float]]]) -> Series | None:
    if not rows:
        return None
    rows.sort(key=lambda r: r[0])
    return Series(np.array([r[0] for r in rows]), np.array([r[1] for r in rows], dtype=float))


def load_flight(jsonl: Path) -> Flight:
    est, tru, eul, rp, ry, uc, ua, ad, dt, dtau = ([] for _ in range(10))
    sources: list[tuple[float, str]] = []
    events: list[tuple[float, str]] = []
    for topic, d in read_jsonl(jsonl):
        t = d.get("t_s")
        if t is None:
            continue
        if topic == "gs_event":
            events.append((float(t), str(d.get("event", ""))))
        elif topic == "state":
            e = d.get("estimate") or {}
            est.append((t, _arr(e.get("position_m"), 3)))
            eul.append((t, _arr(e.get("euler_rad"), 3)))
            if d.get("truth"):
                tru.append((t, _arr(d["truth"].get("position_m"), 3)))
        elif topic == "reference":
            rp.append((t, _arr(d.get("position_m"), 3)))
            ry.append((t, [d.get("yaw_rad") if d.get("yaw_rad") is not None else math.nan]))
            src = str(d.get("source", "?"))
            if not sources or sources[-1][1] != src:
                sources.append((t, src))
        elif topic == "control":
            uc.append((t, _arr(d.get("u_commanded"), 4)))
            ua.append((t, _arr(d.get("u_applied"), 4)))
            it = d.get("internals") or {}
            if "phi_d" in it or "theta_d" in it:
                ad.append((t, [_num(it.get("phi_d")), _num(it.get("theta_d"))]))
        elif topic == "observer":
            s = d.get("signals") or {}
            if "D_t_hat" in s:
                dt.append((t, _arr(s["D_t_hat"], 3)))
            if "D_tau_hat" in s:
                dtau.append((t, _arr(s["D_tau_hat"], 3)))
    f = Flight(
        est=_series(est),
        truth=_series(tru),
        euler=_series(eul),
        ref_pos=_series(rp),
        ref_yaw=_series(ry),
        ref_source=sources or None,
        u_cmd=_series(uc),
        u_app=_series(ua),
        att_d=_series(ad),
        d_t=_series(dt),
        d_tau=_series(dtau),
        events=events,
    )
    f.pos, f.pos_source = (f.truth, "truth") if f.truth is not None else (f.est, "estimate")
    return f


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def positions_from_tlog(tlog: Path) -> Series | None:
    """LOCAL_POSITION_NED of a tlog as world ENU positions over time_boot_ms (s)."""
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlog), dialect="common")
    rows = []
    while True:
        m = mlog.recv_match(type="LOCAL_POSITION_NED")
        if m is None:
            break
        rows.append((m.time_boot_ms / 1000.0, list(frames.enu_to_ned((m.x, m.y, m.z)))))
    mlog.close()
    return _series(rows)  # enu_to_ned swaps x/y and negates z: it is its own inverse


@dataclass
class PlotResult:
    figures: list[Path]
    metrics: dict
    metrics_path: Path


def resolve_log(log: Path) -> tuple[Path, Path | None]:
    """OUT, OUT.tlog or OUT.telemetry.jsonl -> (jsonl, tlog or None)."""
    s = str(log)
    for suffix in (".telemetry.jsonl", ".tlog"):
        if s.endswith(suffix):
            s = s[: -len(suffix)]
    jsonl, tlog = Path(s + ".telemetry.jsonl"), Path(s + ".tlog")
    if not jsonl.exists():
        raise UsageError(f"{jsonl}: no such recording (give OUT, OUT.tlog or OUT.telemetry.jsonl)")
    return jsonl, tlog if tlog.exists() else None


def tracking_error(f: Flight) -> Series | None:
    """|position - reference| at the position samples within the reference's time span."""
    if f.pos is None or f.ref_pos is None or len(f.ref_pos.t) < 2:
        return None
    t = f.pos.t
    keep = (t >= f.ref_pos.t[0]) & (t <= f.ref_pos.t[-1])
    t = t[keep]
    if t.size == 0:
        return None
    ref = np.column_stack([np.interp(t, f.ref_pos.t, f.ref_pos.y[:, i]) for i in range(3)])
    return Series(t, f.pos.y[keep] - ref)


GENERIC_SOURCES = ("AUTO.TRAJECTORY", "AUTO.MISSION", "trajectory", "mission")


def segments(f: Flight) -> list[tuple[str, float, float]]:
    """(name, t0, t1) of each stretch of one reference source. A generic source (a
    trajectory mode) takes the name of the operator's latest `trajectory NAME` mark before it,
    when the recording has one (`gs demo` writes them)."""
    if not f.ref_source or f.ref_pos is None:
        return []
    out = []
    t_end = float(f.ref_pos.t[-1])
    for i, (t0, name) in enumerate(f.ref_source):
        t1 = f.ref_source[i + 1][0] if i + 1 < len(f.ref_source) else t_end
        if t1 > t0:
            out.append((_segment_name(f.events, name, t0), float(t0), float(t1)))
    return out


def _segment_name(events: list[tuple[float, str]], name: str, t0: float) -> str:
    if name not in GENERIC_SOURCES:
        return name
    marks = [e for t, e in events if t <= t0 + 0.5 and e.startswith("trajectory ")]
    return marks[-1].split(" ", 1)[1] if marks else name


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
    t0 = float(f.ref_pos.t[0]) if f.ref_pos is not None else 0.0
    t1 = float(f.ref_pos.t[-1]) if f.ref_pos is not None else 0.0
    out = {
        "position_source": f.pos_source,
        "frame": "world ENU (x east, y north, z up), m",
        "flight": _metrics_window(f, err, t0, t1),
        "segments": [
            {"source": name, **_metrics_window(f, err, a, b)} for name, a, b in segments(f)
        ],
    }
    if f.truth is not None and f.est is not None and len(f.truth.t) == len(f.est.t):
        d = f.est.y - f.truth.y
        d = d[np.all(np.isfinite(d), axis=1)]
        if len(d):
            out["estimate_error_rms_m"] = [round(float(v), 4) for v in np.sqrt(np.mean(d**2, 0))]
    return out


def _short(name: str) -> str:
    return name.removeprefix("AUTO.").lower()


def metrics_table(metrics: dict, min_s: float = 3.0):
    """The flight and its segments of at least min_s (all of them are in the JSON)."""
    from rich.table import Table

    t = Table(title=f"tracking error of the {metrics.get('position_source')} position, m")
    for c in ("segment", "T s", "RMSE x y z", "RMS|e|", "max|e|", "sat% u1-u4"):
        t.add_column(c, justify="right", no_wrap=True)
    segs = [(s["source"], s) for s in metrics["segments"] if s.get("duration_s", 0) >= min_s]
    for name, m in [("flight", metrics["flight"]), *segs]:
        t.add_row(
            _short(name),
            f"{m.get('duration_s', 0):.1f}",
            " ".join(f"{v:.3f}" for v in m.get("rmse_m", [])) or "-",
            f"{m['rms_norm_m']:.3f}" if "rms_norm_m" in m else "-",
            f"{m['max_norm_m']:.3f}" if "max_norm_m" in m else "-",
            " ".join(f"{100 * v:.0f}" for v in m.get("saturated_fraction", [])) or "-",
        )
    return t


# --- figures ------------------------------------------------------------------------------
def _shade(ax, segs: list[tuple[str, float, float]], label: bool = False) -> None:
    colours = ["#f2f2f2", "#e0ecf8"]
    span = (segs[-1][2] - segs[0][1]) if segs else 1.0
    for i, (name, a, b) in enumerate(segs):
        ax.axvspan(a, b, color=colours[i % 2], zorder=0, lw=0)
        if label and (b - a) > 0.08 * span:  # short stretches stay unlabelled
            ax.text((a + b) / 2, 1.0, _short(name), transform=ax.get_xaxis_transform(), ha="center",
                    va="bottom", fontsize=7, color="0.35")  # fmt: skip


def _robust_ylim(ax, data: np.ndarray, keep: tuple[float, float] | None = None) -> None:
    """Zoom on the bulk of the data when a few samples (ground contact at touch-down, the
    first transient) would flatten everything else; `keep` (the saturation lines) always
    stays in view. The metrics still count every sample."""
    v = np.ravel(data)
    v = v[np.isfinite(v)]
    if v.size < 10:
        return
    lo, hi = np.percentile(v, [0.5, 99.5])
    if keep is not None:
        lo, hi = min(lo, keep[0]), max(hi, keep[1])
    if v.max() - v.min() > 1.5 * max(hi - lo, 1e-9):
        pad = 0.1 * max(hi - lo, 1e-3)
        ax.set_ylim(lo - pad, hi + pad)
        ax.text(0.005, 0.02, "y zoomed on 99 % of samples", transform=ax.transAxes,
                fontsize=6, color="0.4")  # fmt: skip


def plot_log(log: Path, out_dir: Path | None = None) -> PlotResult:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    jsonl, tlog = resolve_log(log)
    f = load_flight(jsonl)
    if f.pos is None and tlog is not None:
        f.pos = f.est = positions_from_tlog(tlog)
        f.pos_source = "estimate (tlog LOCAL_POSITION_NED)"
    if f.pos is None and f.ref_pos is None and f.u_app is None:
        raise UsageError(f"{jsonl}: no state, reference or control samples to plot")
    base = str(jsonl)[: -len(".telemetry.jsonl")]
    out_dir = out_dir or Path(base).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = Path(base).name
    segs = segments(f)
    figs: list[Path] = []

    def save(fig, name: str) -> None:
        p = out_dir / f"{stem}_{name}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        figs.append(p)

    # tracking per axis
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        _shade(ax, segs, label=i == 0)
        if f.ref_pos is not None:
            ax.plot(f.ref_pos.t, f.ref_pos.y[:, i], "k--", lw=1.2, label="reference")
        if f.truth is not None:
            ax.plot(f.truth.t, f.truth.y[:, i], "C0", lw=1.0, label="true")
        if f.est is not None:
            ax.plot(f.est.t, f.est.y[:, i], "C1", lw=0.8, alpha=0.8, label="estimate")
        ax.set_ylabel(f"{'xyz'[i]} ({['east', 'north', 'up'][i]}) [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Position tracking (world ENU)")
    fig.tight_layout()
    save(fig, "tracking")

    # attitude
    if f.euler is not None:
        fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
        names = ["phi (roll)", "theta (pitch)", "psi (yaw)"]
        for i, ax in enumerate(axes):
            _shade(ax, segs, label=i == 0)
            ax.plot(f.euler.t, np.degrees(f.euler.y[:, i]), "C0", lw=1.0, label="estimate")
            if i < 2 and f.att_d is not None:
                ax.plot(f.att_d.t, np.degrees(f.att_d.y[:, i]), "k--", lw=1.0, label="desired")
            if i == 2 and f.ref_yaw is not None:
                ax.plot(f.ref_yaw.t, np.degrees(f.ref_yaw.y[:, 0]), "k--", lw=1.0, label="desired")
            ax.set_ylabel(f"{names[i]} [deg]")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle("Attitude (Euler ZYX of R_b^e)")
        fig.tight_layout()
        save(fig, "attitude")

    # error norm (log)
    err = tracking_error(f)
    if err is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        _shade(ax, segs, label=True)
        n = np.linalg.norm(err.y, axis=1)
        ax.semilogy(err.t, np.maximum(n, 1e-5), "C3", lw=1.0)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|p - p_d| [m]")
        ax.set_title(f"Tracking error norm ({f.pos_source} position)", fontsize=10, pad=14)
        ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        save(fig, "error")

    # inputs with saturation lines
    if f.u_app is not None:
        fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
        labels = ["u1 thrust [N]", "u2", "u3", "u4"]
        for i, ax in enumerate(axes):
            _shade(ax, segs, label=i == 0)
            if f.u_cmd is not None:
                uc = np.clip(f.u_cmd.y[:, i], -30, 30)  # keep a wild transient on the page
                ax.plot(f.u_cmd.t, uc, "0.6", lw=0.8, label="commanded (clipped at 30)")
            ax.plot(f.u_app.t, f.u_app.y[:, i], "C0", lw=1.0, label="applied")
            if i > 0 and f.u_cmd is not None:
                _robust_ylim(ax, f.u_cmd.y[:, i], (-wire.MOMENT_MAX, wire.MOMENT_MAX))
            if i == 0:
                ax.axhline(wire.THRUST_MAX_N, color="r", ls=":", lw=1.0, label="9 N limit")
                ax.axhline(0.0, color="r", ls=":", lw=1.0)
            else:
                for s in (-1, 1):
                    ax.axhline(s * wire.MOMENT_MAX, color="r", ls=":", lw=1.0)
            ax.set_ylabel(labels[i])
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle("Control inputs: commanded vs applied (limits dotted: 9 N, 8 N·m)")
        fig.tight_layout()
        save(fig, "inputs")

    # observer estimates
    if f.d_t is not None or f.d_tau is not None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        for ax, s, name in ((axes[0], f.d_t, "D_t_hat [m/s^2]"), (axes[1], f.d_tau, "D_tau_hat")):
            _shade(ax, segs, label=ax is axes[0])
            if s is not None:
                for i in range(3):
                    ax.plot(s.t, s.y[:, i], lw=1.0, label="xyz"[i])
                _robust_ylim(ax, s.y)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        fig.suptitle("Observer estimates of the lumped disturbance (D + Delta - NN)")
        fig.tight_layout()
        save(fig, "observer")

    metrics = compute_metrics(f)
    metrics["figures"] = [str(p) for p in figs]
    mpath = out_dir / f"{stem}_metrics.json"
    mpath.write_text(json.dumps(metrics, indent=2) + "\n")
    return PlotResult(figs, metrics, mpath)
