"""UD prepreg / tape: one fibre family, viscous shear and viscous bending (the fibre-placement
paper §4, the membrane-preforming report §3.4).

Kinematics of one fibre family (reference unit direction a, in-plane perpendicular b =
a rotated by +90 deg, C = F^T F the 2x2 metric of ``PlyKinematics``):

    lambda_f   = sqrt(a.C.a)                     fibre stretch
    lambda_t   = sqrt(det C) / lambda_f          stretch normal to the *deformed* fibres
                                                 (fibre spacing; 1 in shear along the fibres)
    sin gamma  = a.C.b / sqrt((a.C.a)(b.C.b))    gamma: decrease of the angle between the
                                                 fibre and the transverse material line

Membrane energy per reference area (N/mm):

    W = W_f(lambda_f) + 1/2 K_t (lambda_t - 1)^2 + W_s(gamma)

* W_f: very stiff fibre tension (``FibreTension``: 1/2 K_f (lambda_f - 1)^2, reduced
  stiffness c_f K_f in compression), K_f = E_1 t;
* K_t = E_2 t: low transverse stiffness (tows are not connected, the fibre-placement paper §4); it acts on
  the fibre spacing lambda_t, so shear along the fibres is carried by W_s alone;
* W_s: elastic in-plane shear resultant tau_e(gamma) (``ShearLaw``).

Viscous in-plane shear (the membrane-preforming report §3.4.1: elastic + Cross-Carreau viscous fit of torsion-
bar tests) with the backward-Euler rate over the increment

    gdot = (gamma - gamma_n) / dt,       tau_v = eta(|gdot|) gdot     (N/mm)

    Cross (the fibre-placement paper eq. 6):  eta = eta_inf + (eta_0 - eta_inf) / (1 + (C |gdot|)^(1-n))
    Carreau:                 eta = eta_inf + (eta_0 - eta_inf) (1 + (C |gdot|)^2)^((n-1)/2)

with eta in N s/mm (the 3D viscosity in MPa s times the ply thickness) and
|gdot| = sqrt(gdot^2 + eps^2) (eps ~ 1e-9 1/s keeps the derivative of |gdot|^(1-n)
finite at rest). It enters as a *residual* term int tau_v dgamma[v] dA (Jacobian by UFL),
not as an incremental potential dt Phi(gdot), Phi = int_0^gdot eta(s) s ds: for the Cross
law Phi is a hypergeometric function with no elementary closed form, while the residual
is the same weak form for both laws (and equals the variation of dt Phi where Phi exists,
e.g. Carreau). The model's energy form calls only ``energy_density(kin)``, which has no
access to the previous state or dt, so the term is supplied by ``rate_residual(kin,
kin_prev, dt, v)``, which ``FormingModel`` adds to its residual (and Jacobian) itself
(see that function for the one-line hook FormingModel could call itself).

Viscous bending (the membrane-preforming report §3.4.2: constant bending viscosity): ``ViscousBending`` adds to
the orthotropic W_b = 1/2 kappa.D.kappa the incremental potential

    eta_b / (2 dt) |kappa - kappa_n|^2,    |k|^2 = k_xx^2 + k_yy^2 + 2 k_xy^2 (tensor norm),

so the nodal moment is m = D kappa + eta_b (kappa - kappa_n)/dt (eta_b in N mm s), and
its tangent D + eta_b/dt depends on dt (``is_linear = False``: the bending operator
rebuilds it every Newton iteration).

Default values are placeholders for calibration (the membrane-preforming report fitted its parameters but does
not print them): K_f = 2e4 N/mm (E_1 = 100 GPa, the value the membrane-preforming report §3.2.3 quotes, times
t = 0.2 mm), K_t = 2 N/mm, tau_e = 0.05 gamma N/mm, Cross eta_0 = 0.01 N s/mm
(5e4 Pa s x 0.2 mm, the order of a prepreg resin / thermoplastic melt), C = 1 s, n = 0.3,
D = 2 N mm along / 0.02 N mm across the fibres, eta_b = 1 N mm s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import ufl

from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw

__all__ = ["CrossCarreauViscosity", "ViscousBending", "UDPrepreg", "fibre_frame"]


def fibre_frame(kin, i: int = 0, b=None):
    """(lambda_f, lambda_t, sin_gamma, I_bb) of fibre family i against material line b.

    b defaults to the reference direction perpendicular to a_i (``kin.transverse_direction``).
    """
    a = kin.a[i]
    b = kin.transverse_direction(i) if b is None else b
    C = kin.C
    I4 = ufl.dot(a, C * a)
    Ibb = ufl.dot(b, C * b)
    Iab = ufl.dot(a, C * b)
    lam_f = ufl.sqrt(I4)
    lam_t = ufl.sqrt(ufl.det(C) / I4)
    return lam_f, lam_t, Iab / ufl.sqrt(I4 * Ibb), Ibb


@dataclass(frozen=True)
class CrossCarreauViscosity:
    """Shear-thinning viscosity resultant eta(rate) (N s/mm); see the module docstring."""

    eta0: float  # N s/mm, zero-rate viscosity x thickness
    time_constant: float = 1.0  # C, s
    n: float = 0.3  # power-law index (n = 1: Newtonian)
    eta_inf: float = 0.0  # N s/mm, infinite-rate plateau
    law: str = "cross"  # "cross" (the fibre-placement paper eq. 6) or "carreau"
    rate_regularisation: float = 1e-9  # 1/s

    def __post_init__(self):
        if self.law not in ("cross", "carreau"):
            raise ValueError("law must be 'cross' or 'carreau'")
        if self.eta0 < 0 or self.eta_inf < 0 or self.time_constant < 0:
            raise ValueError("viscosities and the time constant must be >= 0")

    def _eta(self, x, power):
        d = self.eta0 - self.eta_inf
        if self.law == "cross":
            return self.eta_inf + d / (1.0 + power(self.time_constant * x, 1.0 - self.n))
        return self.eta_inf + d * power(1.0 + (self.time_constant * x) ** 2, 0.5 * (self.n - 1.0))

    def viscosity(self, rate):
        """eta(|rate|) as UFL, |rate| regularised."""
        x = ufl.sqrt(rate**2 + self.rate_regularisation**2)
        return self._eta(x, lambda b, e: b**e)

    def stress(self, rate):
        """tau_v = eta(|rate|) rate, UFL."""
        return self.viscosity(rate) * rate

    def viscosity_np(self, rate):
        x = np.abs(np.asarray(rate, float))
        return self._eta(x, np.power)

    def stress_np(self, rate):
        return self.viscosity_np(rate) * np.asarray(rate, float)


@dataclass(frozen=True)
class ViscousBending(OrthotropicBending):
    """Orthotropic bending plus a constant bending viscosity eta_b (N mm s)."""

    viscosity: float = 0.0

    @property
    def is_linear(self) -> bool:  # the tangent D + eta_b/dt changes with dt
        return self.viscosity == 0.0

    @property
    def rate_dependent(self) -> bool:  # evaluate() without kappa_prev gives the elastic part
        return self.viscosity > 0.0

    def evaluate(self, kappa: np.ndarray, D: np.ndarray, kappa_prev=None, dt=None):
        W, mu, H = super().evaluate(kappa, D)
        if self.viscosity == 0.0 or kappa_prev is None or not dt:
            return W, mu, H
        M = np.array([1.0, 1.0, 2.0])  # tensor norm in Voigt with the tensor k_xy
        dk = kappa - kappa_prev
        c = self.viscosity / dt
        W = W + 0.5 * c * np.einsum("ni,i,ni->n", dk, M, dk)
        mu = mu + c * M * dk
        H = H + c * np.diag(M)[None, :, :]
        return W, mu, H


@dataclass(frozen=True)
class UDPrepreg:
    """UD prepreg / tape membrane (one fibre family) with optional viscous shear and bending."""

    fibre: FibreTension = field(default_factory=lambda: FibreTension(2.0e4, compression_factor=0.01))
    transverse_stiffness: float = 2.0  # N/mm, K_t = E_2 t
    shear: ShearLaw = field(default_factory=lambda: ShearLaw((0.05,)))
    shear_viscosity: CrossCarreauViscosity | None = field(
        default_factory=lambda: CrossCarreauViscosity(0.01, 1.0, 0.3))
    viscosity: float = 0.0  # N s/mm, Newtonian on E (the model's rate potential, the fibre-placement paper §4)
    bending: OrthotropicBending | None = field(
        default_factory=lambda: ViscousBending(2.0, 0.02, viscosity=1.0))
    name: str = "ud"
    families: int = field(default=1, init=False)

    def shear_angle(self, kin):
        _, _, s, _ = fibre_frame(kin, 0)
        return ufl.asin(s)

    def energy_density(self, kin):
        lam_f, lam_t, s, _ = fibre_frame(kin, 0)
        w = self.fibre.energy(lam_f) + 0.5 * self.transverse_stiffness * (lam_t - 1.0) ** 2
        return w + self.shear.energy(ufl.asin(s))

    def rate_residual(self, kin, kin_prev, dt, v):
        """Viscous shear tau_v(gdot) dgamma[v] (per reference area), or None without viscosity."""
        if self.shear_viscosity is None or self.shear_viscosity.eta0 == 0.0:
            return None
        gamma = self.shear_angle(kin)
        rate = (gamma - self.shear_angle(kin_prev)) / dt
        return self.shear_viscosity.stress(rate) * ufl.derivative(gamma, kin.u, v)

    def max_membrane_stiffness(self) -> float:
        return self.fibre.stiffness
