"""Material laws of a ply: membrane (woven fabric) and bending.

Membrane energies are per unit *reference* area (N/mm = mJ/mm^2):

* fibre tension per family: W_t(lambda) = 1/2 K (lambda - 1)^2 for lambda >= 1 and
  1/2 c_f K (lambda - 1)^2 in compression (yarns buckle: c_f << 1), or the exact
  integral of a tension table T(eps) [N/mm];
* in-plane shear: W_s(gamma) = int_0^|gamma| tau(g) dg with the shear stress resultant
  tau [N/mm] (torque per unit area, what picture-frame / bias-extension tests measure)
  given as an odd polynomial in gamma [rad] or as a table over gamma [deg]; optional
  locking stiffening tau_lock = k_lock (|gamma| - gamma_lock)^2 beyond gamma_lock;
* a Newtonian viscosity in rate form (the fibre-placement paper section 4): eta/(2 dt) |E - E_n|^2
  (incremental potential of the dissipation eta |dE/dt|^2 / 2), eta in N s/mm.

Bending is decoupled (forms/bending.py): W_b = 1/2 kappa . D . kappa per unit area with
orthotropic D given per fibre direction (N mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import ufl

from drape_fenicsx.tables import Table1D


@dataclass(frozen=True)
class FibreTension:
    """Tension of one fibre family. stiffness [N/mm] = tension per unit width per strain.

    Yarns buckle in compression: the stiffness drops to ``compression_factor`` * K. The
    switch is smoothed over a strain ``transition`` delta (default 1e-3): with a sharp switch
    at eps = 0, where every unloaded fibre sits, Newton's tangent jumps 100-fold and the
    iterations stagnate. Energy W = K/2 [c_f eps^2 + (1 - c_f) eps^2 s(eps)] with
    s = (1 + tanh(x))/2, x = eps/delta clamped to [-20, 20]: exact (to e^-10) beyond
    |eps| = 5 delta. The clamp matters: UFL differentiates tanh through cosh(2x), which
    overflows to inf/inf = NaN at the large strains of a wild Newton trial point.
    (A C2 smoothstep, exact beyond delta, was tried: it stiffens fibres at 1-5 delta, which
    changed calibrated bias-extension curves by 0.2 % and broke the Twintex FE fit.)
    """

    stiffness: float
    compression_factor: float = 0.01
    table: Table1D | None = None  # engineering strain -> tension [N/mm]; overrides stiffness
    transition: float = 1e-3

    def energy(self, stretch):
        eps = stretch - 1.0
        if self.table is not None:
            return self.table.ufl_integral(eps)
        c, d = self.compression_factor, self.transition
        if c == 1.0:
            return 0.5 * self.stiffness * eps**2
        x = ufl.max_value(-20.0, ufl.min_value(20.0, eps / d))
        smooth_step = 0.5 * (1.0 + ufl.tanh(x))
        return 0.5 * self.stiffness * (c * eps**2 + (1.0 - c) * eps**2 * smooth_step)

    def tension(self, eps):
        """dW/deps (N/mm), numpy."""
        eps = np.asarray(eps, dtype=float)
        if self.table is not None:
            return self.table(eps)
        c, d = self.compression_factor, self.transition
        x = np.clip(eps / d, -20.0, 20.0)
        th = np.tanh(x)
        dstep = np.where(np.abs(eps / d) < 20.0, 0.5 * (1.0 - th**2) / d, 0.0)
        return self.stiffness * (c * eps + (1.0 - c) * (eps * 0.5 * (1.0 + th) + 0.5 * eps**2 * dstep))


@dataclass(frozen=True)
class ShearLaw:
    """Shear stress resultant tau(gamma) [N/mm], odd in gamma.

    polynomial: coefficients c_1..c_n of tau = sign(g) sum_k c_k |g|^k, g in radians.
    table: angle [deg] >= 0 -> tau [N/mm] (odd extension); overrides the polynomial.
    """

    polynomial: tuple[float, ...] = (0.0,)
    table_deg: Table1D | None = None
    locking_angle_deg: float | None = None
    locking_stiffness: float = 0.0  # N/mm per rad^2

    def _table_rad(self) -> Table1D:
        t = self.table_deg
        return Table1D(tuple(math.radians(v) for v in t.x), t.y)

    def energy(self, gamma):
        """W_s(gamma) = int_0^|gamma| tau, as UFL."""
        g = abs(gamma)
        if self.table_deg is not None:  # even extension by branches (no sign(0), see below)
            t = self._table_rad()
            w = ufl.conditional(ufl.ge(gamma, 0.0), t.ufl_integral(gamma), t.ufl_integral(-gamma))
        else:
            # even powers of gamma itself: UFL differentiates |g|^2 through sign(g), which is 0
            # at g = 0, and would lose the initial shear stiffness of an undeformed fabric
            w = sum(c * (gamma if (k + 2) % 2 == 0 else g) ** (k + 2) / (k + 2)
                    for k, c in enumerate(self.polynomial) if c != 0.0)
        if self.locking_angle_deg is not None and self.locking_stiffness > 0:
            excess = ufl.max_value(g - math.radians(self.locking_angle_deg), 0.0)
            w = w + self.locking_stiffness * excess**3 / 3.0
        return w

    def stress(self, gamma_rad):
        """tau(gamma) with numpy (for checks and plots)."""
        g = np.abs(np.asarray(gamma_rad, dtype=float))
        if self.table_deg is not None:
            tau = self._table_rad()(g)
        else:
            tau = sum(c * g ** (k + 1) for k, c in enumerate(self.polynomial))
        if self.locking_angle_deg is not None and self.locking_stiffness > 0:
            tau = tau + self.locking_stiffness * np.maximum(g - math.radians(self.locking_angle_deg), 0) ** 2
        return np.sign(gamma_rad) * tau

    def energy_np(self, gamma_rad):
        g = np.abs(np.asarray(gamma_rad, dtype=float))
        if self.table_deg is not None:
            w = self._table_rad().integral(g)
        else:
            w = sum(c * g ** (k + 2) / (k + 2) for k, c in enumerate(self.polynomial))
        if self.locking_angle_deg is not None and self.locking_stiffness > 0:
            w = w + self.locking_stiffness * np.maximum(g - math.radians(self.locking_angle_deg), 0) ** 3 / 3
        return w


@dataclass(frozen=True)
class OrthotropicBending:
    """Linear orthotropic bending per unit width, in the fibre frame (N mm).

    D1: bending with curvature along fibre 1 (warp), D2: along fibre 2 (weft),
    D12: coupling, D66: twist. W = 1/2 (D1 k11^2 + 2 D12 k11 k22 + D2 k22^2 + 4 D66 k12^2).
    """

    D1: float
    D2: float
    D12: float = 0.0
    D66: float | None = None  # default: geometric mean of D1, D2 / 4 (a stable choice)
    is_linear = True

    def voigt_fibre(self) -> np.ndarray:
        d66 = self.D66 if self.D66 is not None else 0.25 * math.sqrt(self.D1 * self.D2)
        return np.array([[self.D1, self.D12, 0.0], [self.D12, self.D2, 0.0], [0.0, 0.0, 4.0 * d66]])

    def voigt_reference(self, a1, a2) -> np.ndarray:
        """D in reference (x, y) Voigt components (k_xx, k_yy, k_xy) for fibres a1, a2."""
        return _fibre_transform(a1, a2).T @ self.voigt_fibre() @ _fibre_transform(a1, a2)

    def evaluate(self, kappa: np.ndarray, D: np.ndarray, kappa_prev=None, dt=None):
        """Energy density, moments dW/dkappa and tangent for nodal curvatures (N, 3).

        Bending laws share this signature; rate-dependent ones use kappa_prev (last converged
        nodal curvature) and dt (s).
        """
        D = np.broadcast_to(D, (kappa.shape[0], 3, 3))
        moments = np.einsum("nij,nj->ni", D, kappa)
        energy = 0.5 * np.einsum("ni,ni->n", kappa, moments)
        tangent = D
        return energy, moments, tangent


class LayeredBending:
    """Bending law of a stack: each node uses the law of its own ply.

    laws: one law per layer (None: no bending stiffness); node_layer: layer of every node.
    """

    def __init__(self, laws, node_layer):
        self.laws = list(laws)
        self.node_layer = np.asarray(node_layer)
        self.is_linear = all(law is None or law.is_linear for law in self.laws)
        self.rate_dependent = any(getattr(law, "rate_dependent", False) for law in self.laws)
        # every ply linear orthotropic: one evaluation for all nodes (D is nodal already); this is
        # evaluated once per explicit step, where the per-layer selections cost more than the law
        self._orthotropic = bool(self.laws) and all(type(law) is OrthotropicBending for law in self.laws)
        self._nodes_of = {}  # n -> node indices of each layer among the first n nodes

    def _layer_nodes(self, n):
        if n not in self._nodes_of:
            self._nodes_of[n] = [np.flatnonzero(self.node_layer[:n] == k) for k in range(len(self.laws))]
        return self._nodes_of[n]

    def evaluate(self, kappa, D, kappa_prev=None, dt=None):
        n = kappa.shape[0]
        D = np.broadcast_to(D, (n, 3, 3))
        if self._orthotropic:
            return self.laws[0].evaluate(kappa, D)
        W, mu, H = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
        for law, sel in zip(self.laws, self._layer_nodes(n)):
            if law is None or not sel.size:
                continue
            kp = None if kappa_prev is None else kappa_prev[sel]
            W[sel], mu[sel], H[sel] = law.evaluate(kappa[sel], D[sel], kappa_prev=kp, dt=dt)
        return W, mu, H


def _fibre_transform(a1, a2) -> np.ndarray:
    """Map Voigt curvature (k_xx, k_yy, k_xy) to fibre components (a1.k.a1, a2.k.a2, a1.k.a2)."""
    a1, a2 = np.asarray(a1, float), np.asarray(a2, float)

    def row(a, b):
        return [a[0] * b[0], a[1] * b[1], a[0] * b[1] + a[1] * b[0]]

    return np.array([row(a1, a1), row(a2, a2), row(a1, a2)])


@dataclass(frozen=True)
class WovenFabric:
    """Woven fabric membrane: two fibre families, nonlinear shear, optional viscosity."""

    tension: tuple[FibreTension, FibreTension]
    shear: ShearLaw
    viscosity: float = 0.0  # N s/mm, Newtonian, rate form
    bending: OrthotropicBending | None = None
    name: str = "woven"
    families: int = field(default=2, init=False)

    def energy_density(self, kin):
        w = self.tension[0].energy(kin.stretch[0]) + self.tension[1].energy(kin.stretch[1])
        return w + self.shear.energy(kin.shear_angle)

    def max_membrane_stiffness(self) -> float:
        return max(t.stiffness for t in self.tension)
