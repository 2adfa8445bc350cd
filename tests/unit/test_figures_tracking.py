"""The tracking figure stays readable when one run falls away (make compare's motor rows)."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments import figures


def _run(pos: np.ndarray, ref: np.ndarray, t: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(t_s=t, position_m=pos, ref_position_m=ref,
                           position_error_m=np.linalg.norm(pos - ref, axis=1),
                           meta={"scenario": "unit"})  # fmt: skip


def test_a_diverged_run_is_clipped_and_labelled(tmp_path, monkeypatch) -> None:
    t = np.linspace(0.0, 20.0, 201)
    ref = np.stack([np.sin(t), np.cos(t), np.zeros_like(t)], axis=1)
    good = _run(ref + 0.05, ref, t)
    fell = ref.copy()
    fell[:, 2] = -8.0 * t**2  # 1 600 m down by 20 s
    runs = {"ft": good, "ft_motors": _run(fell, ref, t)}
    seen = {}
    monkeypatch.setattr(figures, "_save", lambda fig, out, name: seen.setdefault("fig", fig))
    figures.tracking(runs, tmp_path)
    axs = seen["fig"].axes
    lo, hi = axs[2].get_ylim()
    assert -1.0 < lo < 0.0 and 0.0 < hi < 1.0  # the z panel spans the good run, not -1600 m
    labels = [h.get_label() for h in axs[0].get_lines()]
    assert any("diverged" in s for s in labels) and sum("diverged" in s for s in labels) == 1
    plt.close(seen["fig"])
