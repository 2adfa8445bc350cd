"""Start a trajectory from where the vehicle (or the current reference) is, without a jump.

Additive quintic blend: sample(t) = inner(t) + delta(t) for t < blend_s, where each component
of delta is the quintic with delta(0) = start - inner(0) in position, velocity and
acceleration (yaw: the wrapped yaw difference and its rates) and delta = delta' = delta'' = 0
at blend_s. So the reference starts exactly at the start state, meets the trajectory at
blend_s with continuous position, velocity and acceleration, and is the trajectory itself
afterwards. (Time-scaling was the alternative; it cannot remove a position offset.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

from autopilot.trajectory.waypoints import Quintic, quintic_coeffs, quintic_eval
from autopilot.types import Reference
from quadsil.frames import wrap_pi


@dataclass(frozen=True)
class BlendedStart:
    inner: object  # a trajectory (duration_s, sample)
    start: Reference
    blend_s: float = 2.0
    _c: tuple[Quintic, ...] = field(init=False)

    def __post_init__(self) -> None:
        if not self.blend_s > 0.0:
            raise ValueError(f"blend_s must be positive, got {self.blend_s!r}")
        r0: Reference = self.inner.sample(0.0)  # type: ignore[attr-defined]
        s, T = self.start, self.blend_s
        cs = [
            quintic_coeffs(
                s.position_m[k] - r0.position_m[k],
                s.velocity_mps[k] - r0.velocity_mps[k],
                s.accel_mps2[k] - r0.accel_mps2[k],
                0.0,
                0.0,
                0.0,
                T,
            )
            for k in range(3)
        ]
        cs.append(
            quintic_coeffs(
                wrap_pi(s.yaw_rad - r0.yaw_rad),
                s.yaw_rate_radps - r0.yaw_rate_radps,
                s.yaw_accel_radps2 - r0.yaw_accel_radps2,
                0.0,
                0.0,
                0.0,
                T,
            )
        )
        object.__setattr__(self, "_c", tuple(cs))

    @property
    def duration_s(self) -> float:
        return max(float(self.inner.duration_s), self.blend_s)  # type: ignore[attr-defined]

    def sample(self, t_s: float) -> Reference:
        r: Reference = self.inner.sample(t_s)  # type: ignore[attr-defined]
        if t_s >= self.blend_s:
            return r
        d = [quintic_eval(c, max(t_s, 0.0)) for c in self._c]
        return Reference(
            tuple(r.position_m[k] + d[k][0] for k in range(3)),  # type: ignore[arg-type]
            tuple(r.velocity_mps[k] + d[k][1] for k in range(3)),  # type: ignore[arg-type]
            tuple(r.accel_mps2[k] + d[k][2] for k in range(3)),  # type: ignore[arg-type]
            tuple(r.jerk_mps3[k] + d[k][3] for k in range(3)),  # type: ignore[arg-type]
            r.yaw_rad + d[3][0],  # continuous in t (the offset itself is wrapped)
            r.yaw_rate_radps + d[3][1],
            r.yaw_accel_radps2 + d[3][2],
        )
