"""The figures of `gs plot` (PNG, matplotlib Agg), from a Flight in the operator's frame.

Every axis has its unit; time is seconds from the recording's start; the limits drawn are the
wire's (quadsil.wire: u1 in [0, 9] N, |u2..u4| <= 8 N·m), each panel with its own legend.
Figures: tracking (N, E, U vs reference), path3d, attitude (estimate, truth, desired), error
(|p - p_d|, log), inputs (commanded over applied), estimate (estimate - truth of position,
velocity, roll/pitch, when the telemetry has the plant's truth: at hover the centimetres the
tracking figure's metres hide), observer (with the true disturbance when
the scenario's model is known in closed form), internals (anti-windup states, network weight
norms: when the recording has them).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from quadsil import wire

AXES = ("N (north of home)", "E (east of home)", "U (above home)")
T_LABEL = "t from the recording's start [s]"


def true_disturbance(scenario: Path, f) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t, D_t N E U m/s^2, D_tau rad/s^2) of the scenario's [disturbance] at the observer's
    sample times, for the closed-form models (paper: A sin(w t + phase), constant, off); the
    plant's clock is the autopilot's (lockstep). None for a seeded gust or an unreadable file."""
    if f.d_t is None:
        return None
    try:
        d = tomllib.loads(scenario.read_text()).get("disturbance", {})
    except (OSError, tomllib.TOMLDecodeError):
        return None
    model = d.get("model", "paper")
    t = f.d_t.t
    t_abs = t + f.t0_s
    if model == "paper":
        s = np.sin(float(d.get("omega_radps", 1.0)) * t_abs + float(d.get("phase_rad", 0.0)))
        a_t = np.array(d.get("force_amplitude_mps2", [1.0, 1.0, 1.0]), dtype=float)
        a_tau = np.array(d.get("torque_amplitude_radps2", [4.0, 4.0, 4.0]), dtype=float)
        dt_enu, dtau = s[:, None] * a_t, s[:, None] * a_tau
    elif model in ("constant", "off"):
        k = 1.0 if model == "constant" else 0.0
        dt_enu = np.tile(k * np.array(d.get("force_constant_mps2", [0, 0, 0]), float), (len(t), 1))
        dtau = np.tile(k * np.array(d.get("torque_constant_radps2", [0, 0, 0]), float), (len(t), 1))
    else:
        return None
    return t, dt_enu[:, [1, 0, 2]], dtau  # ENU -> N E U (a vector: x/y swap, z stays up)


def _shade(ax, segs, label: bool = False) -> None:
    colours = ["#f2f2f2", "#e0ecf8"]
    span = (segs[-1][3] - segs[0][2]) if segs else 1.0
    for i, (name, _mode, a, b) in enumerate(segs):
        ax.axvspan(a, b, color=colours[i % 2], zorder=0, lw=0)
        if label and (b - a) > 0.08 * span:  # short stretches stay unlabelled
            ax.text((a + b) / 2, 1.0, name, transform=ax.get_xaxis_transform(), ha="center",
                    va="bottom", fontsize=7, color="0.35")  # fmt: skip


def _robust_ylim(ax, data: np.ndarray, keep: tuple[float, float] | None = None) -> None:
    """Zoom on the bulk of the data when a few samples (ground contact at touch-down, the
    first transient) would flatten everything else; `keep` (the limit lines) stays in view.
    The metrics still count every sample."""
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


def draw_all(f, segs, err, out_dir: Path, stem: str, truth_d=None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[Path] = []

    def save(fig, name: str) -> None:
        p = out_dir / f"{stem}_{name}.png"
        fig.savefig(p, dpi=100)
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
        ax.set_ylabel(f"{AXES[i]} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel(T_LABEL)
    fig.suptitle(f"Position tracking ({f.frame})")
    fig.tight_layout()
    save(fig, "tracking")

    # the path in 3-D (x east, y north, z up: a map seen from the south-east)
    path = f.truth if f.truth is not None else f.est
    if path is not None or f.ref_pos is not None:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        if f.ref_pos is not None:
            r = f.ref_pos.y
            ax.plot(r[:, 1], r[:, 0], r[:, 2], "k--", lw=1.0, label="reference")
        if path is not None:
            p = path.y
            ax.plot(p[:, 1], p[:, 0], p[:, 2], "C0", lw=1.0,
                    label="true" if path is f.truth else "estimate")  # fmt: skip
        ax.set_xlabel("E [m]")
        ax.set_ylabel("N [m]")
        ax.set_zlabel("U [m]")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_title(f"Flight path ({f.frame})", fontsize=10)
        fig.tight_layout()
        save(fig, "path3d")

    # attitude: roll, pitch (FRD) and heading, as MAVLink and `gs status`
    if f.att is not None:
        fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
        names = ["roll [deg]", "pitch [deg]", "heading [deg] (0 N, 90 E)"]
        for i, ax in enumerate(axes):
            _shade(ax, segs, label=i == 0)
            if f.att_truth is not None:
                ax.plot(f.att_truth.t, f.att_truth.y[:, i], "C0", lw=1.0, label="true")
            ax.plot(f.att.t, f.att.y[:, i], "C1", lw=0.8, alpha=0.8, label="estimate")
            if i < 2 and f.att_d is not None:
                ax.plot(f.att_d.t, f.att_d.y[:, i], "k--", lw=1.0, label="desired")
            if i == 2 and f.ref_heading is not None:
                ax.plot(f.ref_heading.t, f.ref_heading.y[:, 0], "k--", lw=1.0, label="desired")
            ax.set_ylabel(names[i])
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel(T_LABEL)
        fig.suptitle("Attitude (roll, pitch of body FRD; heading from north)")
        fig.tight_layout()
        save(fig, "attitude")

    # error norm (log)
    if err is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        _shade(ax, segs, label=True)
        n = np.linalg.norm(err.y, axis=1)
        ax.semilogy(err.t, np.maximum(n, 1e-5), "C3", lw=1.0)
        ax.set_xlabel(T_LABEL)
        ax.set_ylabel("|p - p_d| [m]")
        ax.set_title(f"Tracking error norm ({f.pos_source} position)", fontsize=10, pad=14)
        ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        save(fig, "error")

    if f.u_app is not None:
        _inputs(plt, f, segs, save)
    if f.est_err is not None:
        _estimate(plt, f, segs, save)
    if f.d_t is not None or f.d_tau is not None:
        _observer(plt, f, segs, save, truth_d)
    if f.aux or f.nn:
        _internals(plt, f, segs, save)
    return figs


def _inputs(plt, f, segs, save) -> None:
    """u1..u4: applied (thick, behind) and commanded (thin, dashed, on top) with each
    panel's own limit."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    labels = ["u1 thrust [N]", "u2 [N·m]", "u3 [N·m]", "u4 [N·m]"]
    for i, ax in enumerate(axes):
        _shade(ax, segs, label=i == 0)
        ax.plot(f.u_app.t, f.u_app.y[:, i], "C0", lw=2.0, alpha=0.6, label="applied")
        if f.u_cmd is not None:
            uc = np.clip(f.u_cmd.y[:, i], -30, 30)  # keep a wild transient on the page
            ax.plot(f.u_cmd.t, uc, "C3", lw=0.8, ls="--", zorder=3,
                    label="commanded (clipped at ±30)")  # fmt: skip
            if i > 0:
                _robust_ylim(ax, f.u_cmd.y[:, i], (-wire.MOMENT_MAX, wire.MOMENT_MAX))
        if i == 0:
            ax.axhline(wire.THRUST_MAX_N, color="k", ls=":", lw=1.0,
                       label=f"limits 0 and {wire.THRUST_MAX_N:g} N")  # fmt: skip
            ax.axhline(0.0, color="k", ls=":", lw=1.0)
        else:
            ax.axhline(wire.MOMENT_MAX, color="k", ls=":", lw=1.0,
                       label=f"limits ±{wire.MOMENT_MAX:g} N·m")  # fmt: skip
            ax.axhline(-wire.MOMENT_MAX, color="k", ls=":", lw=1.0)
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel(T_LABEL)
    fig.suptitle("Control inputs: commanded (dashed) over applied (saturated)")
    fig.tight_layout()
    save(fig, "inputs")


def _finish(fig, last_ax, title: str, save, name: str) -> None:
    """Time axis label on the bottom panel, the title, layout, and save as `name`."""
    last_ax.set_xlabel(T_LABEL)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save(fig, name)


def _estimate(plt, f, segs, save) -> None:
    """The estimator against the plant's truth: estimate - truth per axis, RMS in the legend."""
    panels = [(f.est_err, "position est - true [m]", "NEU"),
              (f.vel_err, "velocity est - true [m/s]", "NEU"),
              (f.att_err, "attitude est - true [deg]", ("roll", "pitch"))]  # fmt: skip
    panels = [p for p in panels if p[0] is not None]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.3 * len(panels) + 0.8), sharex=True,
                             squeeze=False)  # fmt: skip
    for ax, (s, name, comps) in zip(axes[:, 0], panels, strict=True):
        _shade(ax, segs, label=ax is axes[0, 0])
        for i, c in enumerate(comps):
            y = s.y[:, i]
            ok = np.isfinite(y)
            rms = float(np.sqrt(np.mean(y[ok] ** 2))) if ok.any() else float("nan")
            ax.plot(s.t, y, f"C{i}", lw=0.9, label=f"{c} (RMS {rms:.3g})")
        _robust_ylim(ax, s.y)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    _finish(fig, axes[-1, 0], "Estimate against the plant's truth (telemetry's state.truth)",
            save, "estimate")  # fmt: skip


def _observer(plt, f, segs, save, truth_d) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    panels = ((axes[0], f.d_t, "D_t_hat [m/s²]", "NEU", 1), (axes[1], f.d_tau,
              "D_tau_hat [rad/s²]", ("phi", "theta", "psi"), 2))  # fmt: skip
    for ax, s, name, comps, k in panels:
        _shade(ax, segs, label=ax is axes[0])
        if s is not None:
            for i in range(3):
                ax.plot(s.t, s.y[:, i], f"C{i}", lw=1.0, label=f"{comps[i]} estimate")
            _robust_ylim(ax, s.y)
        if truth_d is not None:  # on top, black: the paper's D is the same on every axis
            for i in range(3):
                ax.plot(truth_d[0], truth_d[k][:, i], "k", lw=1.3, ls=":", zorder=4,
                        label="true D (scenario)" if i == 0 else None)  # fmt: skip
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel(T_LABEL)
    what = "dotted: the scenario's true D" if truth_d is not None else "true D not known"
    fig.suptitle(f"Observer estimates of the lumped disturbance (D + Delta - NN); {what}",
                 fontsize=10)  # fmt: skip
    fig.tight_layout()
    save(fig, "observer")


def _internals(plt, f, segs, save) -> None:
    """The controller's auxiliary (anti-windup) states lambda1..4 and the RBF network's
    weight norms, as the telemetry's `control.internals` and `observer.signals` carry them."""
    rows = [r for r in (("aux", f.aux), ("nn", f.nn)) if r[1]]
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 2.8 * len(rows) + 0.6), sharex=True,
                             squeeze=False)  # fmt: skip
    for ax, (kind, series) in zip(axes[:, 0], rows, strict=True):
        _shade(ax, segs, label=ax is axes[0, 0])
        for j, (key, s) in enumerate(sorted(series.items())):
            y = s.y if kind == "nn" else np.linalg.norm(np.nan_to_num(s.y), axis=1)[:, None]
            ax.plot(s.t, y[:, 0], f"C{j}", lw=1.0, label=key if kind == "nn" else f"|{key}|")
        ax.set_ylabel("auxiliary states |lambda_i|" if kind == "aux" else "weight norm ||W||")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    _finish(fig, axes[-1, 0], "Controller internals: anti-windup states and network weights",
            save, "internals")  # fmt: skip
