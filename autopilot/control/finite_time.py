"""The paper's finite-time robust backstepping controller (RBF networks, disturbance observers,
saturation auxiliary systems). docs/controller.md sets every line here next to the paper.

Position loop (world ENU, m, m/s):
    e1 = xi - xi_d - lambda1
    alpha1 = -c1 lambda1 + xi_d_dot - k1 e1 - fa1 sig(e1)
    e2 = beta - alpha1 - lambda2
    U_a = -e1 - k2 e2 - L1^-1 W1^T h1 - D_t_hat - c2 lambda2 + alpha1_dot + g e3 - fb1 sig(e2)
    u1 = m ||U_a||, (phi_d, theta_d) from the direction of U_a and psi_d
Attitude loop (Euler angles, rad; Omega = eta_dot):
    e3 = eta - eta_d - lambda3
    alpha2 = -p1 lambda3 + eta_d_dot - m1 e3 - fa2 sig(e3)
    e4 = Omega - alpha2 - lambda4
    Sigma = J L^-1 (J^-1 Omega x J Omega - L2^-1 W2^T h2 - D_tau_hat - p2 lambda4 + alpha2_dot
                    - e3 - m2 e4 - fb2 sig(e4))
sig(x) = |x|^(2Va-1) sign(x). alpha1_dot and alpha2_dot are analytic; eta_d's derivatives come
from a second-order command filter on phi_d, theta_d and from the reference for psi_d.
"""

from __future__ import annotations

import math

from autopilot.control.common import (
    CommandFilter,
    thrust_attitude_from_accel,
    thrust_axis,
)
from autopilot.control.observer import AuxiliarySystem, DisturbanceObserver
from autopilot.control.params import ControlParams
from autopilot.control.rbf import RBFNet
from autopilot.types import ControlOutput, Inputs, Reference, VehicleState
from quadsil.frames import wrap_pi


class FiniteTimeController:
    """The paper's controller behind the `Controller` protocol (pure floats in the step)."""

    name = "ft"

    def __init__(self, params: ControlParams | None = None) -> None:
        self.params = params or ControlParams()
        p = self.params
        g = p.ft
        self._m = p.vehicle.mass_kg
        self._J = p.vehicle.inertia_kgm2
        self._l = p.vehicle.arm_m
        self._g = p.vehicle.g_mps2
        self._lim = p.limits
        self._tilt = math.radians(p.limits.tilt_max_deg)
        self._a = 2.0 * g.Va - 1.0
        ab = g.ablation
        self.use_nn, self.use_obs, self.use_aux, self.use_ft = (
            ab.network,
            ab.observers,
            ab.auxiliary,
            ab.finite_time,
        )
        ft_on = 1.0 if self.use_ft else 0.0
        self._fa1 = tuple(ft_on * v for v in g.fa1)
        self._fb1 = tuple(ft_on * v for v in g.fb1)
        self._fa2 = tuple(ft_on * v for v in g.fa2)
        self._fb2 = tuple(ft_on * v for v in g.fb2)
        self._L1inv = tuple(1.0 / v for v in g.L1)
        self._L2inv = tuple(1.0 / v for v in g.L2)
        r = g.rbf
        self.net1 = RBFNet(6, r.n_nodes, r.spread, r.width, g.Lambda, g.rho1)
        self.net2 = RBFNet(6, r.n_nodes, r.spread, r.width, g.Upsilon, g.rho2)
        self.obs1 = DisturbanceObserver(g.L1)
        self.obs2 = DisturbanceObserver(g.L2)
        self.aux1 = AuxiliarySystem(g.c1, g.c2)
        self.aux2 = AuxiliarySystem(g.p1, g.p2)
        cf = g.command_filter
        self.filt_phi = CommandFilter(cf.omega_n_radps, cf.zeta)
        self.filt_theta = CommandFilter(cf.omega_n_radps, cf.zeta)
        self._pending: tuple | None = None

    @property
    def hover_thrust_n(self) -> float:
        """m g of the nominal vehicle (N)."""
        return self.params.vehicle.mass_kg * self.params.vehicle.g_mps2

    def reset(self) -> None:
        self._pending = None
        for part in (self.net1, self.net2, self.obs1, self.obs2, self.aux1, self.aux2):
            part.reset()
        self.filt_phi.reset()
        self.filt_theta.reset()

    def finish(self) -> None:
        """Advance the internal states (auxiliary systems, observers, RBF weights, command
        filters) by the last update's dt with its values. Idempotent; called by the next
        update() or reset() if the caller did not."""
        p = self._pending
        if p is None:
            return
        self._pending = None
        (eta, u1, u1s, sg2, sg3, sg4, s2, s3, s4, gyro, nn1, nn2, d_t, d_tau,
         h1, h2, e2, e4, phi_raw, theta_raw, dt_s) = p  # fmt: skip
        m, grav, arm = self._m, self._g, self._l
        J0, J1, J2 = self._J
        r3 = thrust_axis(eta[0], eta[1], eta[2])
        if self.use_aux:
            du = (u1s - u1) / m
            self.aux1.advance((r3[0] * du, r3[1] * du, r3[2] * du), dt_s)
            self.aux2.advance(((s2 - sg2) * arm / J0, (s3 - sg3) * arm / J1, (s4 - sg4) / J2), dt_s)
        if self.use_obs:
            au = u1s / m
            self.obs1.advance((r3[0] * au, r3[1] * au, r3[2] * au - grav), nn1, d_t, dt_s)
            self.obs2.advance(
                (s2 * arm / J0 - gyro[0], s3 * arm / J1 - gyro[1], s4 / J2 - gyro[2]),
                nn2,
                d_tau,
                dt_s,
            )
        if h1 is not None:
            self.net1.update(h1, e2, self._L1inv, dt_s)
        if h2 is not None:
            self.net2.update(h2, e4, self._L2inv, dt_s)
        self.filt_phi.advance(phi_raw, dt_s)
        self.filt_theta.advance(theta_raw, dt_s)

    def applied(self, u_app: Inputs) -> None:
        """The inputs an output stage really applied (a motor mixer cut the last update's
        further than the limits): the auxiliary systems and observers advance with these."""
        p = self._pending
        if p is not None:
            u1s, s2, s3, s4 = u_app
            self._pending = (*p[:2], u1s, *p[3:6], s2, s3, s4, *p[9:])

    def update(self, t_s: float, state: VehicleState, ref: Reference, dt_s: float) -> ControlOutput:
        if self._pending is not None:
            self.finish()
        g = self.params.ft
        a, eps = self._a, g.sig_eps
        # sig() and sig_deriv() written in below (18 calls a tick); the same operations on the
        # same values, so the same bits (common.py has the documented functions)
        eps2, half_am1 = eps * eps, 0.5 * (a - 1.0)
        m, grav = self._m, self._g
        lim = self._lim
        xi, beta = state.position_m, state.velocity_mps
        eta, om = state.euler_rad, state.euler_rate_radps
        pd, vd, ad = ref.position_m, ref.velocity_mps, ref.accel_mps2

        # ---- position loop ------------------------------------------------------------
        c1, c2, k1, k2 = g.c1, g.c2, g.k1, g.k2
        fa1, fb1 = self._fa1, self._fb1
        lam1, lam2 = tuple(self.aux1.a), tuple(self.aux1.b)
        lam1_dot = self.aux1.rates()
        e1 = [0.0, 0.0, 0.0]
        e2 = [0.0, 0.0, 0.0]
        alpha1_dot = [0.0, 0.0, 0.0]
        for i in range(3):
            e1i = xi[i] - pd[i] - lam1[i]
            al = -c1[i] * lam1[i] + vd[i] - k1[i] * e1i
            e1dot = beta[i] - vd[i] - lam1_dot[i]
            ald = -c1[i] * lam1_dot[i] + ad[i] - k1[i] * e1dot
            if fa1[i]:
                al -= fa1[i] * (e1i**a if e1i >= 0.0 else -((-e1i) ** a))
                ald -= fa1[i] * (a * (e1i * e1i + eps2) ** half_am1) * e1dot
            e1[i] = e1i
            e2[i] = beta[i] - al - lam2[i]
            alpha1_dot[i] = ald

        d_t = self.obs1.estimate(beta) if self.use_obs else (0.0, 0.0, 0.0)
        if self.use_nn:
            h1 = self.net1.basis(e1 + e2)
            w = self.net1.output(h1)
            li = self._L1inv
            nn1 = (li[0] * w[0], li[1] * w[1], li[2] * w[2])
        else:
            h1, nn1 = None, (0.0, 0.0, 0.0)
        ua = [0.0, 0.0, 0.0]
        for i in range(3):
            e2i = e2[i]
            u = -e1[i] - k2[i] * e2i - nn1[i] - d_t[i] - c2[i] * lam2[i] + alpha1_dot[i]
            if fb1[i]:
                u -= fb1[i] * (e2i**a if e2i >= 0.0 else -((-e2i) ** a))
            ua[i] = u
        ua[2] += grav

        psi_d = ref.yaw_rad
        u1, phi_raw, theta_raw, uax, uay, uaz = thrust_attitude_from_accel(
            ua[0], ua[1], ua[2], psi_d, m, lim.ua_z_min_mps2, self._tilt
        )
        u1s = (
            lim.thrust_min_n
            if u1 < lim.thrust_min_n
            else lim.thrust_max_n
            if u1 > lim.thrust_max_n
            else u1
        )

        # ---- attitude loop ------------------------------------------------------------
        phi_d, phi_d_dot, phi_d_ddot = self.filt_phi.output(phi_raw)
        theta_d, theta_d_dot, theta_d_ddot = self.filt_theta.output(theta_raw)
        etad = (phi_d, theta_d, psi_d)
        etad_dot = (phi_d_dot, theta_d_dot, ref.yaw_rate_radps)
        etad_ddot = (phi_d_ddot, theta_d_ddot, ref.yaw_accel_radps2)
        p1, p2, m1, m2 = g.p1, g.p2, g.m1, g.m2
        fa2, fb2 = self._fa2, self._fb2
        lam3, lam4 = tuple(self.aux2.a), tuple(self.aux2.b)
        lam3_dot = self.aux2.rates()
        e3 = [0.0, 0.0, 0.0]
        e4 = [0.0, 0.0, 0.0]
        alpha2_dot = [0.0, 0.0, 0.0]
        for i in range(3):
            de = eta[i] - etad[i]
            if i == 2:
                de = wrap_pi(de)  # yaw error on the circle
            e3i = de - lam3[i]
            al = -p1[i] * lam3[i] + etad_dot[i] - m1[i] * e3i
            e3dot = om[i] - etad_dot[i] - lam3_dot[i]
            ald = -p1[i] * lam3_dot[i] + etad_ddot[i] - m1[i] * e3dot
            if fa2[i]:
                al -= fa2[i] * (e3i**a if e3i >= 0.0 else -((-e3i) ** a))
                ald -= fa2[i] * (a * (e3i * e3i + eps2) ** half_am1) * e3dot
            e3[i] = e3i
            e4[i] = om[i] - al - lam4[i]
            alpha2_dot[i] = ald

        d_tau = self.obs2.estimate(om) if self.use_obs else (0.0, 0.0, 0.0)
        if self.use_nn:
            h2 = self.net2.basis(e3 + e4)
            w = self.net2.output(h2)
            li = self._L2inv
            nn2 = (li[0] * w[0], li[1] * w[1], li[2] * w[2])
        else:
            h2, nn2 = None, (0.0, 0.0, 0.0)
        J0, J1, J2 = self._J
        # J^-1 (Omega x J Omega): zero for the paper's isotropic J, kept for generality
        gyro = (
            (om[1] * om[2] * (J2 - J1)) / J0,
            (om[2] * om[0] * (J0 - J2)) / J1,
            (om[0] * om[1] * (J1 - J0)) / J2,
        )
        v = [0.0, 0.0, 0.0]
        for i in range(3):
            e4i = e4[i]
            vi = gyro[i] - nn2[i] - d_tau[i] - p2[i] * lam4[i] + alpha2_dot[i] - e3[i] - m2[i] * e4i
            if fb2[i]:
                vi -= fb2[i] * (e4i**a if e4i >= 0.0 else -((-e4i) ** a))
            v[i] = vi
        arm = self._l
        sg2, sg3, sg4 = J0 * v[0] / arm, J1 * v[1] / arm, J2 * v[2]
        mm = lim.moment_max
        s2 = -mm if sg2 < -mm else mm if sg2 > mm else sg2
        s3 = -mm if sg3 < -mm else mm if sg3 > mm else sg3
        s4 = -mm if sg4 < -mm else mm if sg4 > mm else sg4

        # ---- the internal states' advance to t + dt: deferred to finish() ---------------
        # so a caller can send the inputs first (the autopilot does; in lockstep the plant
        # integrates meanwhile). Any next update() or reset() runs it first: same results.
        self._pending = (eta, u1, u1s, sg2, sg3, sg4, s2, s3, s4, gyro, nn1, nn2, d_t, d_tau,
                         h1, h2, e2, e4, phi_raw, theta_raw, dt_s)  # fmt: skip

        internals = {
            "e1": tuple(e1),
            "e2": tuple(e2),
            "e3": tuple(e3),
            "e4": tuple(e4),
            "lambda1": lam1,
            "lambda2": lam2,
            "lambda3": lam3,
            "lambda4": lam4,
            "D_t_hat": d_t,
            "D_tau_hat": d_tau,
            "nn1": nn1,
            "nn2": nn2,
            "W1_norm": self.net1.weight_norm() if self.use_nn else 0.0,
            "W2_norm": self.net2.weight_norm() if self.use_nn else 0.0,
            "phi_d": phi_d,
            "theta_d": theta_d,
            "psi_d": psi_d,
            "phi_d_raw": phi_raw,
            "theta_d_raw": theta_raw,
            "U_a": (uax, uay, uaz),
        }
        return ControlOutput((u1, sg2, sg3, sg4), (u1s, s2, s3, s4), internals)
