"""PNG figures like the paper's, from RunResults (matplotlib, Agg backend)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.closed_loop import RunResult

COLORS = {"ft": "tab:blue", "ft_tuned": "tab:purple", "pid": "tab:orange", "smc": "tab:green",
          "px4": "tab:red", "px4_tuned": "tab:brown",
          # the same laws on the quad-x motors (make compare): the law's colour family
          "ft_motors": "tab:cyan", "pid_motors": "tab:olive", "smc_motors": "tab:pink"}
LABELS = {
    "ft": "finite-time (paper gains)",
    "ft_tuned": "finite-time (tuned)",
    "pid": "PID (gains.toml [pid])",
    "smc": "SMC (gains.toml [smc])",
    "px4": "PX4 (default gains)",
    "px4_tuned": "PX4 (tuned gains)",
    "ft_motors": "finite-time on the quad-x motors",
    "pid_motors": "PID on the quad-x motors",
    "smc_motors": "SMC on the quad-x motors",
}


def _c(name: str) -> str:
    return COLORS.get(name, "tab:gray")


def _l(name: str) -> str:
    return LABELS.get(name, name)


def _save(fig, out: Path, name: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    p = out / name
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


DIVERGED_M = 1.0  # as experiments.metrics: off the reference by more than this after 5 s


def _diverged(r: RunResult) -> bool:
    late = r.position_error_m[r.t_s >= 5.0]
    return bool(late.size) and not bool(np.all(np.isfinite(late)) and late.max() <= DIVERGED_M)


def tracking(runs: Mapping[str, RunResult], out: Path) -> Path:
    """x, y, z against the reference. The axes span the reference and the runs that stayed
    near it: a run that fell away (hundreds of metres) would otherwise squash every other
    trace to a line; it is drawn, clipped, and its legend entry says so."""
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    first = next(iter(runs.values()))
    for i, ax in enumerate(axs):
        ax.plot(first.t_s, first.ref_position_m[:, i], "k--", lw=1.2, label="reference")
        span = [first.ref_position_m[:, i]]
        for name, r in runs.items():
            gone = _diverged(r)
            label = _l(name) + (" (diverged, clipped)" if gone else "")
            ax.plot(r.t_s, r.position_m[:, i], color=_c(name), lw=1.0, label=label,
                    ls=":" if gone else "-")  # fmt: skip
            if not gone:
                span.append(r.position_m[:, i])
        lo = min(float(np.nanmin(v)) for v in span)
        hi = max(float(np.nanmax(v)) for v in span)
        pad = max(0.5, 0.15 * (hi - lo))
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{'xyz'[i]} [m] (ENU)")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[0].set_title(f"Position tracking, scenario {first.meta.get('scenario', '?')!s}")
    axs[-1].set_xlabel("t [s]")
    return _save(fig, out, "tracking.png")


def attitude(runs: Mapping[str, RunResult], out: Path) -> Path:
    """Roll, pitch, yaw and the tilt (angle of the thrust axis from vertical, what the tilt
    limit and the tuning's bound are on) with the limit the runs flew with."""
    from experiments.metrics import tilt_rad

    fig, axs = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    names = ("phi", "theta", "psi")
    for i, ax in enumerate(axs[:3]):
        for name, r in runs.items():
            ax.plot(r.t_s, np.degrees(r.euler_rad[:, i]), color=_c(name), lw=1.0, label=_l(name))
        if "ft" in runs:
            r = runs["ft"]
            key = ("phi_d", "theta_d", "psi_d")[i]
            if key in r.internals:
                ax.plot(r.t_s, np.degrees(r.internals[key]), "k:", lw=1.0, label="ft desired")
        ax.set_ylabel(f"{names[i]} [deg]")
        ax.grid(alpha=0.3)
    for name, r in runs.items():
        axs[3].plot(r.t_s, np.degrees(tilt_rad(r.euler_rad)), color=_c(name), lw=1.0)
    lims = {r.meta.get("tilt_max_deg") for r in runs.values()} - {None}
    for lim in sorted(lims):
        if lim < 90.0:  # 90 deg = no limit
            axs[3].axhline(lim, color="r", ls=":", lw=1.0, label=f"tilt limit {lim:g} deg")
            axs[3].legend(loc="upper right", fontsize=8)
    axs[3].set_ylabel("tilt [deg]")
    axs[3].grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[0].set_title("Attitude (Euler ZYX, ENU/FLU) and tilt")
    axs[-1].set_xlabel("t [s]")
    return _save(fig, out, "attitude.png")


def error_norm(runs: Mapping[str, RunResult], out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, r in runs.items():
        ax.semilogy(
            r.t_s, np.maximum(r.position_error_m, 1e-6), color=_c(name), lw=1.0, label=_l(name)
        )
    ax.axhline(0.1, color="k", ls=":", lw=0.8, label="settling band 0.1 m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("||xi - xi_d|| [m]")
    ax.set_title("Position tracking-error norm (log scale)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, out, "error_norm.png")


def inputs(
    r: RunResult, out: Path, name: str, thrust_max_n: float = 9.0, moment_max: float = 8.0
) -> Path:
    fig, axs = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    # torque = (l u2, l u3, u4) (the paper's L = diag(l, l, 1)): u2, u3 in N, u4 in N m
    labels = ("u1 thrust [N]", "u2 [N] (roll torque l u2)", "u3 [N] (pitch torque l u3)",
              "u4 [N m] (yaw torque)")  # fmt: skip
    for i, ax in enumerate(axs):
        ax.plot(r.t_s, r.u_commanded[:, i], color="tab:red", lw=0.8, alpha=0.7, label="commanded")
        ax.plot(r.t_s, r.u_applied[:, i], color=_c(name), lw=1.2, label="applied")
        if i == 0:
            ax.axhline(thrust_max_n, color="k", ls="--", lw=0.8, label=f"limit {thrust_max_n:g} N")
            ax.axhline(0.0, color="k", ls="--", lw=0.8)
            ax.set_ylim(-1.0, 1.6 * thrust_max_n)
        else:
            ax.axhline(moment_max, color="k", ls="--", lw=0.8, label=f"limit +/-{moment_max:g}")
            ax.axhline(-moment_max, color="k", ls="--", lw=0.8)
            ax.set_ylim(-1.5 * moment_max, 1.5 * moment_max)
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[1].legend(loc="upper right", fontsize=8)
    axs[0].set_title(
        f"Control inputs, {_l(name)} (commanded beyond the axes is clipped in the plot)"
    )
    axs[-1].set_xlabel("t [s]")
    return _save(fig, out, f"inputs_{name}.png")


def observer(r: RunResult, out: Path) -> Path | None:
    it = r.internals
    if "D_t_hat" not in it:
        return None
    nn1 = it.get("nn1", np.zeros_like(it["D_t_hat"]))
    nn2 = it.get("nn2", np.zeros_like(it["D_tau_hat"]))
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for i in range(3):
        ax = axs[i, 0]
        ax.plot(
            r.t_s, r.lumped_t_mps2[:, i] - nn1[:, i], "k", lw=1.2, label="true D_t + Delta(xi) - NN"
        )
        ax.plot(r.t_s, it["D_t_hat"][:, i], color="tab:blue", lw=1.0, ls="--", label="D_t_hat")
        ax.set_ylabel(f"{'xyz'[i]} [m/s^2]")
        ax.grid(alpha=0.3)
        ax = axs[i, 1]
        ax.plot(
            r.t_s,
            r.lumped_tau_radps2[:, i] - nn2[:, i],
            "k",
            lw=1.2,
            label="true D_tau + Delta(eta) - NN",
        )
        ax.plot(
            r.t_s, it["D_tau_hat"][:, i], color="tab:purple", lw=1.0, ls="--", label="D_tau_hat"
        )
        ax.set_ylabel(f"{('phi', 'theta', 'psi')[i]} [rad/s^2]")
        ax.grid(alpha=0.3)
    axs[0, 0].set_title("Position observer vs the LUMPED disturbance")
    axs[0, 1].set_title("Attitude observer vs the LUMPED disturbance")
    axs[0, 0].legend(fontsize=7, loc="upper right")
    axs[0, 1].legend(fontsize=7, loc="upper right")
    axs[-1, 0].set_xlabel("t [s]")
    axs[-1, 1].set_xlabel("t [s]")
    return _save(fig, out, "observer.png")


def internals_ft(r: RunResult, out: Path) -> Path | None:
    it = r.internals
    if "lambda1" not in it:
        return None
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k in ("lambda1", "lambda2", "lambda3", "lambda4"):
        axs[0].plot(r.t_s, np.linalg.norm(it[k], axis=1), lw=1.0, label=f"||{k}||")
    axs[0].set_yscale("symlog", linthresh=1e-4)
    axs[0].set_ylabel("auxiliary states")
    axs[0].legend(fontsize=8)
    axs[0].grid(alpha=0.3)
    axs[1].plot(r.t_s, it["W1_norm"], lw=1.0, label="||W1|| (position)")
    axs[1].plot(r.t_s, it["W2_norm"], lw=1.0, label="||W2|| (attitude)")
    axs[1].set_ylabel("RBF weight norms")
    axs[1].legend(fontsize=8)
    axs[1].grid(alpha=0.3)
    axs[0].set_title("Finite-time controller internals")
    axs[-1].set_xlabel("t [s]")
    return _save(fig, out, "internals_ft.png")


def all_figures(runs: Mapping[str, RunResult], out: str | Path) -> list[Path]:
    out = Path(out)
    paths = [tracking(runs, out), attitude(runs, out), error_norm(runs, out)]
    for name, r in runs.items():
        lim = (r.meta.get("thrust_max_n", 9.0), r.meta.get("moment_max", 8.0))
        paths.append(inputs(r, out, name, *lim))
    if "ft" in runs:
        for f in (observer(runs["ft"], out), internals_ft(runs["ft"], out)):
            if f is not None:
                paths.append(f)
    return paths
