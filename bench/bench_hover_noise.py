"""How much the closed loop moves in a calm hover, by estimator and controller ablation.

    .venv/bin/python -m bench.bench_hover_noise [--steps 6000]

The in-process pair of `bench.bench_exchange` (the real plant and the real autopilot, no
sockets), scenario `hover` (light sensor noise, calm air), the autopilot's autostart to 1 m.
After 5 s, the standard deviation of the roll moment u2 the autopilot sends and of the plant's
TRUE roll rate and roll angle: motion the vehicle really makes, not only noisy commands.
Rows: EKF with the paper's controller, then with one part of it switched off
(`[ft.ablation]` in a copy of autopilot/control/gains.toml), and the truth estimator (no
estimation error at all). A benchmark measures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from bench.bench_exchange import build_pair, step_pair

GAINS = Path(__file__).resolve().parents[1] / "autopilot" / "control" / "gains.toml"
SETTLE_STEPS = 2500  # 5 s at 500 Hz: after the take-off
ROWS = (
    ("ekf, paper controller", "ekf", None),
    ("ekf, no finite-time terms", "ekf", "finite_time"),
    ("ekf, no RBF network", "ekf", "network"),
    ("ekf, no observers", "ekf", "observers"),
    ("truth estimator", "truth", None),
)


def hover(estimator: str, ablate: str | None, steps: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        gains = Path(d) / "gains.toml"
        text = GAINS.read_text()
        if ablate is not None:
            text = text.replace(f"{ablate} = true", f"{ablate} = false")
        gains.write_text(text)
        params = (f'[estimator]\nname = "{estimator}"\n\n[controller]\nparams = "{gains}"\n\n'
                  '[flight]\nautostart_trajectory = "hover"\n')  # fmt: skip
        srv, ap, cap = build_pair(Path(d), zenoh=False, params_toml=params)
        u2, p, phi = [], [], []
        try:
            for k in range(steps):
                step_pair(srv, ap, cap, k)
                if k >= SETTLE_STEPS:
                    u2.append(ap._u_applied[1])
                    p.append(srv.state.body_rate_radps[0])
                    phi.append(srv.state.euler_rad[0])
        finally:
            ap.close()
    sd = statistics.pstdev
    return {"u2_std_nm": sd(u2), "p_true_std_radps": sd(p), "phi_true_std_deg": sd(phi) * 57.2958}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6000)
    a = ap.parse_args(argv)
    head = ("u2 std (N m)", "true p std (rad/s)", "true roll std (deg)")
    print(f"{'row':28s} {head[0]:>13s} {head[1]:>19s} {head[2]:>20s}")
    for label, est, ablate in ROWS:
        r = hover(est, ablate, a.steps)
        print(f"{label:28s} {r['u2_std_nm']:13.3f} {r['p_true_std_radps']:19.4f} "
              f"{r['phi_true_std_deg']:20.3f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
