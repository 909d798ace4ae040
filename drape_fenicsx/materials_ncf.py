"""Non-crimp fabrics (NCF): hyperelastic pseudo-invariant membranes with area locking (the NCF paper).

The NCF paper uses the hyperelastic NCF model of Schäfer et al. ([17] there: UD-NCF; [18, 19]:
transfer to bidirectional NCF), W_tot = sum_i W_i(I_i) with directional pseudo-invariants
I_i and S = 2 dW/dC. The NCF paper names the deformation mode of each invariant (I4 fibre
tension, I6 shear, I8 transverse / stitching tension, I11 compression perpendicular to the
rovings) but not their formulas, and the paper is not available here: the exact
definitions below are ours, chosen so that each invariant measures exactly its mode and
they keep the paper's labels. Everything is per unit reference area (N/mm); C = F^T F is
the 2x2 metric of ``PlyKinematics``; a (a1, a2) are reference unit roving directions and
b = a rotated by +90 deg in the reference plane.

UD-NCF (one roving family a; the stitching crosses the rovings along b):

    I4  = a.C.a                    squared roving stretch
    I6  = a.C.b / sqrt(I4 b.C.b)   = sin gamma, gamma the decrease of the angle between
                                   the rovings and the transverse material line (shear)
    I8  = b.C.b                    squared stretch of the transverse material line, i.e. of
                                   the stitching across the rovings (grows with shear
                                   along the rovings: 1 + tan^2 gamma in simple shear)
    I11 = det C / I4               squared roving spacing normal to the deformed rovings
                                   (< 1: rovings compressed side by side; 1 in simple shear)

    W4  = fibre tension law (``FibreTension``) of sqrt(I4)
    W6  = int_0^|gamma| tau(g) dg, gamma = asin(I6)           (``ShearLaw``)
    W8  = 1/2 K8 g(I11) <sqrt(I8) - 1>^2,  g = exp(-beta <1 - sqrt(I11)>^2)
    W11 = 1/2 K11 <1 - sqrt(I11)>^2 + 1/2 K11t <sqrt(I11) - 1>^2

  W8 is the coupling the paper describes: the stitching limits shear through its tension,
  but where the rovings are compressed side by side they slip under the stitch, so its
  effective stiffness drops (g < 1). <x> = max(x, 0); every term is C1. Tension-only
  terms take their tension branch at x = 0 (as ``FibreTension`` does), so a UD-NCF at rest
  has the stitch stiffness across the rovings and its tangent is not singular.

BD-NCF (two roving families a1, a2; stitching along s = cos(phi) a1 + sin(phi) b1 in the
reference, phi = ``stitch_angle_deg``; roving slippage neglected, the NCF paper eq. 3):

    I4 = a1.C.a1, I8 = a2.C.a2     squared stretches of the two roving families (for a BD
                                   fabric the direction "transverse" to roving 1 is carried
                                   by roving 2)
    I6 = a1.C.a2 / sqrt(I4 I8)     cosine of the deformed roving angle; gamma = theta0 -
                                   acos(I6) (= asin(I6) for 0/90 or +-45 rovings)
    I_stitch = s.C.s               squared stitch stretch

    W = W4(sqrt(I4)) + W8(sqrt(I8)) + W6(gamma) + 1/2 K_s <sqrt(I_stitch) - 1>^2

  The stitch carries tension only, so shear that lengthens the stitch is stiffer than shear
  that shortens it: the stitching-induced shear asymmetry of a +-45 NCF stitched along
  0 deg (phi = -45 deg from the +45 roving), and none for 0/90 stitched along a roving
  (the NCF paper Fig. 2). An explicit asymmetric shear law (``shear_negative`` for gamma < 0)
  is available for fits of the off-axis tension tests.

Area locking (the NCF paper, "area-locking function"): a 2D ply keeps its thickness, so the
fibre volume fraction is Vf = Vf0 A0/A and the physical minimum area is
A_min/A0 = J_min = Vf0/Vf_max = 0.6/0.907 = 0.6615 (J = A/A0 = sqrt(det C)). Below it a smooth
step switches on a locking stiffness E_loc (N/mm) on J:

    x = (J_on - J)/delta,  d2W_lock/dJ2 = E_loc S(x),  S = 0 (x<=0), 3x^2 - 2x^3 (0<x<1), 1 (x>=1)
    W_lock = E_loc delta^2 Phi(x),  Phi = x^4/4 - x^5/10 on [0, 1], then 3/20 + (x-1)/2 + (x-1)^2/2

with J_on = J_min by default (inactive above A_min) and delta the
width of the step (full stiffness at J_on - delta). W_lock is C2 (energy, locking stress
and locking stiffness continuous). The NCF paper words the range as "A >= A_min and A < A0";
setting ``onset`` = 1 and ``transition`` = 1 - J_min gives that reading (the step then runs
from A0 down to A_min).

All default parameters are placeholders for calibration (the NCF paper normalises its curves
and gives no values): roving stiffness 1e4 N/mm, shear tau = 0.02 g + 0.05 g^3 N/mm,
K8 = 0.5 N/mm, beta = 100, K11 = 0.5 N/mm, K_s = 1 N/mm, E_loc = 5 N/mm, delta = 0.02.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import ufl

from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw
from drape_fenicsx.materials_ud import fibre_frame

__all__ = ["AreaLocking", "UDNCF", "BDNCF"]


def _pos(x):
    return ufl.max_value(x, 0.0)


def _tension_sq(x):
    """<x>^2 with the tension branch taken at x = 0, so the tangent at rest is not zero
    (as in ``FibreTension``): a UD-NCF at rest needs the stitch stiffness across the rovings."""
    return ufl.conditional(ufl.ge(x, 0.0), x**2, 0.0)


@dataclass(frozen=True)
class AreaLocking:
    """Smooth-step locking stiffness on J = sqrt(det C) below the minimum physical area."""

    stiffness: float = 5.0  # E_loc, N/mm
    fibre_volume_fraction: float = 0.6  # Vf0, in the undeformed ply at the target cavity height
    max_fibre_volume_fraction: float = 0.907  # Vf_max, hexagonal packing of the rovings
    transition: float = 0.02  # delta, width of the step in J
    onset: float | None = None  # J_on where the step starts; default J_min

    def __post_init__(self):
        if not 0 < self.fibre_volume_fraction < self.max_fibre_volume_fraction <= 1:
            raise ValueError("need 0 < Vf0 < Vf_max <= 1")
        if self.transition <= 0 or self.stiffness < 0:
            raise ValueError("transition must be > 0 and stiffness >= 0")

    @property
    def j_min(self) -> float:
        """A_min / A0 = Vf0 / Vf_max."""
        return self.fibre_volume_fraction / self.max_fibre_volume_fraction

    @property
    def j_on(self) -> float:
        return self.j_min if self.onset is None else float(self.onset)

    def energy(self, J):
        """W_lock(J), UFL."""
        d = self.transition
        xp = _pos((self.j_on - J) / d)
        xc = ufl.min_value(xp, 1.0)
        e = xp - xc
        phi = xc**4 / 4.0 - xc**5 / 10.0 + (xc**3 - xc**4 / 2.0) * e + 0.5 * e**2
        return self.stiffness * d * d * phi

    def energy_np(self, J):
        d = self.transition
        x = np.maximum((self.j_on - np.asarray(J, float)) / d, 0.0)
        xc = np.minimum(x, 1.0)
        e = x - xc
        return self.stiffness * d * d * (xc**4 / 4 - xc**5 / 10 + (xc**3 - xc**4 / 2) * e + 0.5 * e**2)

    def stress_np(self, J):
        """dW_lock/dJ (N/mm, < 0: pushes the area back up)."""
        d = self.transition
        x = np.maximum((self.j_on - np.asarray(J, float)) / d, 0.0)
        xc = np.minimum(x, 1.0)
        return -self.stiffness * d * (xc**3 - xc**4 / 2 + (x - xc))


def _area_ratio(kin):
    return ufl.sqrt(ufl.det(kin.C))


@dataclass(frozen=True)
class UDNCF:
    """UD-NCF membrane W4(I4) + W6(I6) + W8(I8, I11) + W11(I11) (+ area locking)."""

    fibre: FibreTension = field(default_factory=lambda: FibreTension(1.0e4, compression_factor=0.01))
    shear: ShearLaw = field(default_factory=lambda: ShearLaw((0.02, 0.0, 0.05)))
    stitch_stiffness: float = 0.5  # K8, N/mm
    slip_coupling: float = 100.0  # beta (-): stitch softening by roving compression
    compression_stiffness: float = 0.5  # K11, N/mm
    spacing_tension_stiffness: float = 0.0  # K11t, N/mm (rovings pulled apart, besides the stitch)
    area_locking: AreaLocking | None = None
    bending: OrthotropicBending | None = field(default_factory=lambda: OrthotropicBending(1.0, 0.05))
    viscosity: float = 0.0  # N s/mm, Newtonian rate form (model)
    name: str = "ncf_ud"
    families: int = field(default=1, init=False)

    def invariants(self, kin) -> dict:
        lam_f, lam_t, s, Ibb = fibre_frame(kin, 0)
        return {"I4": lam_f**2, "I6": s, "I8": Ibb, "I11": lam_t**2}

    def energy_density(self, kin):
        lam_f, lam_t, s, Ibb = fibre_frame(kin, 0)
        w4 = self.fibre.energy(lam_f)
        w6 = self.shear.energy(ufl.asin(s))
        slip = ufl.exp(-self.slip_coupling * _pos(1.0 - lam_t) ** 2)
        w8 = 0.5 * self.stitch_stiffness * slip * _tension_sq(ufl.sqrt(Ibb) - 1.0)
        w11 = 0.5 * self.compression_stiffness * _pos(1.0 - lam_t) ** 2 \
            + 0.5 * self.spacing_tension_stiffness * _tension_sq(lam_t - 1.0)
        w = w4 + w6 + w8 + w11
        if self.area_locking is not None:
            w = w + self.area_locking.energy(_area_ratio(kin))
        return w

    def max_membrane_stiffness(self) -> float:
        return self.fibre.stiffness


@dataclass(frozen=True)
class BDNCF:
    """BD-NCF membrane W4 + W8 (rovings) + W6 (shear) + W_stitch (+ area locking)."""

    tension: tuple[FibreTension, FibreTension] = field(
        default_factory=lambda: (FibreTension(1.0e4, 0.01), FibreTension(1.0e4, 0.01)))
    shear: ShearLaw = field(default_factory=lambda: ShearLaw((0.02, 0.0, 0.05)))
    stitch_stiffness: float = 1.0  # K_s, N/mm
    stitch_angle_deg: float = 0.0  # phi: stitch direction from roving 1 towards b1
    shear_negative: ShearLaw | None = None  # tau for gamma < 0 (default: ``shear``, symmetric)
    area_locking: AreaLocking | None = field(default_factory=AreaLocking)
    bending: OrthotropicBending | None = field(default_factory=lambda: OrthotropicBending(0.5, 0.5))
    viscosity: float = 0.0
    name: str = "ncf_bd"
    families: int = field(default=2, init=False)

    def stitch_direction(self, kin):
        phi = math.radians(self.stitch_angle_deg)
        return math.cos(phi) * kin.a[0] + math.sin(phi) * kin.transverse_direction(0)

    def invariants(self, kin) -> dict:
        a1, a2 = kin.a[0], kin.a[1]
        C = kin.C
        I4, I8 = ufl.dot(a1, C * a1), ufl.dot(a2, C * a2)
        s = self.stitch_direction(kin)
        return {"I4": I4, "I6": ufl.dot(a1, C * a2) / ufl.sqrt(I4 * I8), "I8": I8,
                "I_stitch": ufl.dot(s, C * s)}

    def energy_density(self, kin):
        if len(kin.a) < 2:
            raise ValueError("BD-NCF needs two roving directions (fibre_angles_deg with 2 angles)")
        inv = self.invariants(kin)
        w = self.tension[0].energy(ufl.sqrt(inv["I4"])) + self.tension[1].energy(ufl.sqrt(inv["I8"]))
        gamma = kin.shear_angle  # theta0 - acos(I6)
        w6 = self.shear.energy(gamma)
        if self.shear_negative is not None:
            w6 = ufl.conditional(ufl.ge(gamma, 0.0), w6, self.shear_negative.energy(gamma))
        w = w + w6 + 0.5 * self.stitch_stiffness * _tension_sq(ufl.sqrt(inv["I_stitch"]) - 1.0)
        if self.area_locking is not None:
            w = w + self.area_locking.energy(_area_ratio(kin))
        return w

    def max_membrane_stiffness(self) -> float:
        return max(t.stiffness for t in self.tension)
