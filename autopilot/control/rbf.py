"""Radial basis function network with the paper's leakage update law.

H_hat(Z) = W^T S(Z), S_j(Z) = exp(-||Z - c_j||^2 / (2 b^2)), W an (N x 3) weight matrix.
Update (paper): W_dot = Lambda (h e^T L^{-1} - rho W), with Lambda = gamma I (the paper's
table gives I), e the loop's second error (e2 or e4) and L the observer gain of that loop.
The network's contribution to the control law is L^{-1} W^T h.

Centres lie on the diagonal of the input space, c_j = s_j (1, ..., 1), s_j evenly spaced in
[-spread, spread]. Then ||Z - c_j||^2 = ||Z||^2 - 2 s_j sum(Z) + n s_j^2, so a basis vector
costs one pass over Z plus one exp per node (the hot path stays in plain floats).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field


@dataclass(slots=True)
class RBFNet:
    """N Gaussian nodes on an n_inputs-dimensional input, 3 outputs."""

    n_inputs: int = 6
    n_nodes: int = 7
    spread: float = 1.5
    width: float = 2.0
    gamma: float = 1.0  # Lambda = gamma I
    rho: float = 0.5  # leakage
    centres: tuple[float, ...] = field(init=False)
    w: list[list[float]] = field(init=False)  # w[j] = row j of W (3 outputs)
    _inv2b2: float = field(init=False)

    def __post_init__(self) -> None:
        n = self.n_nodes
        if n < 1:
            raise ValueError("n_nodes must be >= 1")
        if n == 1:
            self.centres = (0.0,)
        else:
            self.centres = tuple(-self.spread + 2.0 * self.spread * j / (n - 1) for j in range(n))
        self._inv2b2 = 1.0 / (2.0 * self.width * self.width)
        self.reset()

    def reset(self) -> None:
        self.w = [[0.0, 0.0, 0.0] for _ in range(self.n_nodes)]

    def basis(self, z: Sequence[float]) -> list[float]:
        """S(Z): the node activations for input z."""
        zz = 0.0
        zs = 0.0
        for v in z:
            zz += v * v
            zs += v
        n = self.n_inputs
        k = self._inv2b2
        exp = math.exp
        return [exp(-(zz - 2.0 * c * zs + n * c * c) * k) for c in self.centres]

    def output(self, h: Sequence[float]) -> tuple[float, float, float]:
        """W^T h (3 outputs)."""
        o0 = o1 = o2 = 0.0
        for hj, wj in zip(h, self.w, strict=True):
            o0 += hj * wj[0]
            o1 += hj * wj[1]
            o2 += hj * wj[2]
        return o0, o1, o2

    def update(
        self, h: Sequence[float], e: Sequence[float], l_inv: Sequence[float], dt_s: float
    ) -> None:
        """One explicit-Euler step of W_dot = gamma (h e^T L^{-1} - rho W)."""
        g = self.gamma * dt_s
        decay = 1.0 - g * self.rho
        a0 = g * e[0] * l_inv[0]
        a1 = g * e[1] * l_inv[1]
        a2 = g * e[2] * l_inv[2]
        for hj, wj in zip(h, self.w, strict=True):
            wj[0] = decay * wj[0] + hj * a0
            wj[1] = decay * wj[1] + hj * a1
            wj[2] = decay * wj[2] + hj * a2

    def weight_norm(self) -> float:
        """Frobenius norm of W."""
        # a list, not a generator (cheaper at 7 rows); the same sum() in the same order
        return math.sqrt(sum([a * a + b * b + c * c for a, b, c in self.w]))
