"""Incompressible rubber membranes (diaphragms of vacuum / diaphragm forming, the membrane-preforming report).

A diaphragm is a thin rubber sheet of reference thickness t0 (mm). Its mid-surface is a 2D
surface in 3D: the in-plane metric is the 2x2 right Cauchy-Green tensor C = F^T F of
``PlyKinematics`` (F is 3x2). Rubber is incompressible and a membrane carries no
through-thickness stress (plane stress), so the thickness stretch is fixed by volume
conservation:

    lambda_3 = 1 / sqrt(det C),      t = t0 lambda_3,

and the 3D right Cauchy-Green tensor is C3 = diag(C, lambda_3^2) with det C3 = 1. The
hydrostatic pressure of the incompressible solid is eliminated exactly by sigma_33 = 0,
which is what inserting lambda_3 into the 3D energy does. Energies are per unit *reference
area* (N/mm): W_membrane = t0 W_3D(C3), W_3D in MPa.

3D invariants with lambda_3 inserted (tr, det of the 2x2 C):

    I1 = tr C + 1/det C,             I2 = tr C / det C + det C.

Laws (W_3D):

* neo-Hookean        W = mu/2 (I1 - 3)                               (shear modulus mu)
* Mooney-Rivlin      W = C10 (I1 - 3) + C01 (I2 - 3)                 (mu = 2 (C10 + C01))
* Ogden (N terms)    W = sum_p mu_p/alpha_p (l1^a_p + l2^a_p + l3^a_p - 3), mu = 1/2 sum mu_p a_p

  with the membrane-preforming report / Meunier et al. convention mu_p/alpha_p. The in-plane principal
  stretches are l_{1,2}^2 = eigenvalues of the 2x2 C in closed form,

      c_{1,2} = tr C/2 +- r,     r = sqrt((C11 - C22)^2/4 + C12^2 + eps^2),

  and l3 = (c1 c2)^(-1/2) = det C^(-1/2). The eps^2 regularises the equal-eigenvalue case
  (r = 0 at C = I, where d r/dC is undefined): the energy is a symmetric function of
  c1, c2, so with r >= eps its UFL derivatives are finite and the error in W is
  O(f'' eps^2) (eps = 1e-7: ~1e-14 relative), far below anything measurable.

Uniaxial stress of an incompressible strip (lambda along the load, lambda_2 = lambda_3 =
lambda^(-1/2)), closed forms used by the tests (nominal stress P = force / reference
cross-section t0 w0; the Cauchy stress is sigma = lambda P):

* neo-Hookean   P = mu (lambda - lambda^-2)
* Mooney-Rivlin P = 2 (C10 + C01/lambda) (lambda - lambda^-2)
* Ogden         P = sum_p mu_p (lambda^(a_p - 1) - lambda^(-a_p/2 - 1))

The membrane-preforming report section 3.2.1 writes sigma = sum_p (mu_p lambda^a_p - mu_p lambda^(-a_p/2)); that
is the *Cauchy* (true) stress, correct for the mu_p/alpha_p convention, not the
engineering stress it is then plotted as; the engineering (nominal) stress is that divided
by lambda. Its initial slope is E0 = 3 mu0 = 3/2 sum mu_p a_p = 1.007 MPa for Table 1, not the
0.5 MPa the report reads off its figure (so the "x 20" stabilised variant starts at ~20 MPa,
not 10 MPa).

``ConstantTensionMembrane`` (W = T sqrt(det C), an isotropic membrane tension T in N/mm
independent of the stretch: a soap film / prestressed form-finding membrane) is the
limit of a strongly prestretched diaphragm; under pressure its exact equilibrium shape is
a spherical cap, R = 2 T / p, which is what the pressure test verifies.

Damping: the membrane-preforming report section 3.3.2 stabilises the vacuum loading with nodal and strain-rate
damping. Nodal damping is the model's ``damping``; ``viscosity`` (N s/mm) here is the
Newtonian rate-form viscosity the model already applies to every material
(eta/(2 dt) |E - E_n|^2, forms/membrane.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ufl

__all__ = ["NeoHookeanMembrane", "MooneyRivlinMembrane", "OgdenMembrane", "ConstantTensionMembrane",
           "OGDEN_MEUNIER_SILICONE", "OGDEN_PRESETS", "ogden_preset", "plane_stress_invariants"]

# The membrane-preforming report Table 1 (Meunier et al., unfilled silicone rubber): (mu_p [MPa], alpha_p)
OGDEN_MEUNIER_SILICONE = ((0.46, 1.4), (0.00027, 10.0), (-0.0074, -3.3))
# The membrane-preforming report section 3.2.2: the report multiplied every mu_p by 20 for stability in Pam-Form.
OGDEN_PRESETS = {
    "meunier_silicone": (OGDEN_MEUNIER_SILICONE, 1.0),
    "meunier_silicone_x20": (OGDEN_MEUNIER_SILICONE, 20.0),
}


def plane_stress_invariants(C):
    """(I1, I2, det C) of the incompressible plane-stress 3D tensor diag(C, 1/det C)."""
    trC, detC = ufl.tr(C), ufl.det(C)
    return trC + 1.0 / detC, trC / detC + detC, detC


@dataclass(frozen=True)
class NeoHookeanMembrane:
    """Incompressible neo-Hookean membrane: W = t0 mu/2 (I1 - 3)."""

    mu: float  # MPa, small-strain shear modulus
    thickness: float  # mm, reference thickness t0 (should equal the ply thickness)
    viscosity: float = 0.0  # N s/mm, Newtonian rate-form damping (model)
    bending = None
    name: str = "neo_hookean"

    def energy_density(self, kin):
        I1, _, _ = plane_stress_invariants(kin.C)
        return self.thickness * 0.5 * self.mu * (I1 - 3.0)

    def shear_modulus(self) -> float:
        return self.mu

    def max_membrane_stiffness(self) -> float:
        # small-strain equibiaxial plane-stress stiffness of an incompressible sheet: 4 mu t0
        return 4.0 * self.shear_modulus() * self.thickness

    def uniaxial_nominal_stress(self, stretch):
        lam = np.asarray(stretch, float)
        return self.mu * (lam - lam**-2)


@dataclass(frozen=True)
class MooneyRivlinMembrane:
    """Incompressible Mooney-Rivlin membrane: W = t0 [C10 (I1 - 3) + C01 (I2 - 3)].

    AniForm (the membrane-preforming report section 4.2) writes the Cauchy stress as
    (C10 (B - I) + C01 (B^-1 - I))/J; the usual strain-energy form here gives
    sigma = 2 C10 B - 2 C01 B^-1 - p I, i.e. the report's constants are 2x (and C01 of
    opposite sign to) these if that expression is taken literally: convert when copying
    fitted AniForm values.
    """

    C10: float  # MPa
    C01: float  # MPa
    thickness: float  # mm
    viscosity: float = 0.0
    bending = None
    name: str = "mooney_rivlin"

    def energy_density(self, kin):
        I1, I2, _ = plane_stress_invariants(kin.C)
        return self.thickness * (self.C10 * (I1 - 3.0) + self.C01 * (I2 - 3.0))

    def shear_modulus(self) -> float:
        return 2.0 * (self.C10 + self.C01)

    def max_membrane_stiffness(self) -> float:
        return 4.0 * self.shear_modulus() * self.thickness

    def uniaxial_nominal_stress(self, stretch):
        lam = np.asarray(stretch, float)
        return 2.0 * (self.C10 + self.C01 / lam) * (lam - lam**-2)


@dataclass(frozen=True)
class OgdenMembrane:
    """Incompressible Ogden membrane, W = t0 sum_p mu_p/alpha_p (l1^a + l2^a + l3^a - 3).

    terms: ((mu_p [MPa], alpha_p), ...). Use ``ogden_preset("meunier_silicone", t0)`` for
    the membrane-preforming report Table 1, or ``"meunier_silicone_x20"`` for the report's stabilised variant.
    """

    terms: tuple[tuple[float, float], ...]
    thickness: float
    viscosity: float = 0.0
    eigen_regularisation: float = 1e-7  # eps in r = sqrt(disc + eps^2) (dimensionless, C ~ 1)
    bending = None
    name: str = "ogden"

    def __post_init__(self):
        if not self.terms:
            raise ValueError("Ogden: at least one (mu, alpha) term")
        if any(a == 0 for _, a in self.terms):
            raise ValueError("Ogden: alpha_p must be non-zero")
        if self.shear_modulus() <= 0:
            raise ValueError("Ogden: the initial shear modulus 1/2 sum mu_p alpha_p must be > 0")

    def principal_squares(self, C):
        """Closed-form eigenvalues (c1 >= c2) of the symmetric 2x2 C, regularised."""
        half_tr = 0.5 * (C[0, 0] + C[1, 1])
        r = ufl.sqrt(0.25 * (C[0, 0] - C[1, 1]) ** 2 + C[0, 1] * C[1, 0] + self.eigen_regularisation**2)
        return half_tr + r, half_tr - r

    def energy_density(self, kin):
        c1, c2 = self.principal_squares(kin.C)
        detC = ufl.det(kin.C)  # exact l1^2 l2^2 (c1 c2 is off by eps^2)
        w = 0
        for mu, a in self.terms:
            w = w + mu / a * (c1 ** (0.5 * a) + c2 ** (0.5 * a) + detC ** (-0.5 * a) - 3.0)
        return self.thickness * w

    def shear_modulus(self) -> float:
        return 0.5 * sum(mu * a for mu, a in self.terms)

    def max_membrane_stiffness(self) -> float:
        return 4.0 * self.shear_modulus() * self.thickness

    def uniaxial_nominal_stress(self, stretch):
        lam = np.asarray(stretch, float)
        return sum(mu * (lam ** (a - 1.0) - lam ** (-0.5 * a - 1.0)) for mu, a in self.terms)


def ogden_preset(name: str, thickness: float, viscosity: float = 0.0) -> OgdenMembrane:
    """Named Ogden parameter sets (see ``OGDEN_PRESETS``)."""
    if name not in OGDEN_PRESETS:
        raise ValueError(f"unknown Ogden preset {name!r}; known: {', '.join(OGDEN_PRESETS)}")
    terms, scale = OGDEN_PRESETS[name]
    return OgdenMembrane(tuple((scale * mu, a) for mu, a in terms), thickness, viscosity=viscosity,
                         name=name)


@dataclass(frozen=True)
class ConstantTensionMembrane:
    """Isotropic membrane tension T (N/mm) independent of the stretch: W = T sqrt(det C).

    The stress resultant is T times the identity in the deformed surface for any
    deformation (dJ/dC = J C^-1 / 2), so the membrane has no in-plane elastic stiffness:
    use it with in-plane constraints (e.g. a graph-like deformation) or damping.
    """

    tension: float
    viscosity: float = 0.0
    bending = None
    name: str = "constant_tension"

    def energy_density(self, kin):
        return self.tension * ufl.sqrt(ufl.det(kin.C))

    def max_membrane_stiffness(self) -> float:
        return self.tension


def spherical_cap_height(rim_radius: float, tension: float, pressure: float) -> float:
    """Apex height h of the cap p = 2T/R over a rim of radius a: R = (a^2 + h^2)/(2h)."""
    R = 2.0 * tension / pressure
    if R < rim_radius:
        raise ValueError("pressure too high: the cap would be more than a hemisphere")
    return R - math.sqrt(R * R - rim_radius * rim_radius)
