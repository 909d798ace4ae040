"""Compiled membrane forces of woven fabrics (``materials.WovenFabric``) for the explicit driver.

The energy is the one of ``WovenFabric.energy_density`` (per unit reference area, one
quadrature point per P1 cell, weight the reference area A):

    W = sum_f W_t,f(lambda_f) + W_s(gamma),   f_f = F a_f, lambda_f = |f_f|,
    gamma = theta_0 - acos(c),   c = f_1 . f_2 / (lambda_1 lambda_2)

and its derivative with respect to the deformation gradient F (3 x 2), by the chain rule:

    dW/dF = sum_f T_f(lambda_f - 1) / lambda_f  f_f (x) a_f
            + tau(gamma) / sqrt(1 - c^2) [ (f_2 (x) a_1 + f_1 (x) a_2) / (lambda_1 lambda_2)
                                           - c (f_1 (x) a_1 / lambda_1^2 + f_2 (x) a_2 / lambda_2^2) ]

with T the fibre tension (``FibreTension.tension``, the smooth tension/compression switch) and
tau the shear law (``ShearLaw.stress``: odd polynomial plus locking). The nodal force of cell
c is A (dW/dF) grad psi_k. Tension and shear given as tables, and every other material, are
assembled from their UFL residual instead (``explicit/assembled.py``).
``tests/test_explicit_forces.py`` checks this kernel against the UFL residual to round-off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drape_fenicsx.materials import WovenFabric


def kernel_applies(material) -> bool:
    """True for a woven fabric whose tension and shear laws are closed forms (no tables)."""
    return (isinstance(material, WovenFabric) and all(t.table is None for t in material.tension)
            and material.shear.table_deg is None)


class WovenMembraneForces:
    """Membrane forces of the cells whose layer has a woven material the kernel covers.

    Args:
        layout: ``NodalLayout``; X: reference nodal coordinates (n_local, 3);
        blank: the ``Laminate`` (``layers``, ``cell_layer``, ``fibre_dirs_layers``).
        layers: indices of the layers to evaluate here.
    """

    def __init__(self, layout, X, blank, layers):
        from drape_fenicsx.explicit.stable_step import shape_gradients

        self.layout = layout
        nco = layout.n_cells_owned  # owned cells, as DOLFINx assembles; ghosts go to their owners
        cell_layer = blank.cell_layer[:nco]
        self.cells = np.flatnonzero(np.isin(cell_layer, list(layers))).astype(np.int64)
        dN = shape_gradients(layout, X)[: nco][self.cells]
        self.dN = np.ascontiguousarray(dN)
        self.area = 0.5 / np.abs(dN[:, 1, 0] * dN[:, 2, 1] - dN[:, 1, 1] * dN[:, 2, 0])
        self.cell_nodes = np.ascontiguousarray(layout.cell_nodes[self.cells])
        L = len(blank.layers)
        self.layer = cell_layer[self.cells].astype(np.int64)
        dirs = np.asarray(blank.fibre_dirs_layers, dtype=float)  # (L, 2, 2)
        self.a = np.ascontiguousarray(dirs)
        n_poly = max((len(l.material.shear.polynomial) for k, l in enumerate(blank.layers) if k in layers), default=1)
        self.tension = np.zeros((L, 2, 3))  # K, compression factor, transition
        self.poly = np.zeros((L, n_poly))
        self.lock = np.zeros((L, 2))  # locking angle (rad, inf: none), stiffness
        self.theta0 = np.zeros(L)
        for k in layers:
            mat = blank.layers[k].material
            for f, t in enumerate(mat.tension):
                self.tension[k, f] = (t.stiffness, t.compression_factor, t.transition)
            sh = mat.shear
            self.poly[k, : len(sh.polynomial)] = sh.polynomial
            on = sh.locking_angle_deg is not None and sh.locking_stiffness > 0
            self.lock[k] = (math.radians(sh.locking_angle_deg) if on else math.inf, sh.locking_stiffness if on else 0.0)
            self.theta0[k] = math.acos(float(np.dot(dirs[k, 0], dirs[k, 1])))

    def add_residual(self, R: np.ndarray, x: np.ndarray):
        """R (n_local, 3) += membrane residual at nodal positions x (ghost rows included)."""
        _woven_forces(self.cell_nodes, self.dN, self.area, self.layer, self.a, self.tension, self.poly,
                      self.lock, self.theta0, x, R)


@njit(cache=True)
def _tension(eps, K, c, d):
    """FibreTension.tension: K [c eps + (1 - c)(eps s + eps^2 s'/2)], s = (1 + tanh(x))/2."""
    x = min(max(eps / d, -20.0), 20.0)
    th = math.tanh(x)
    ds = 0.5 * (1.0 - th * th) / d if abs(eps / d) < 20.0 else 0.0
    return K * (c * eps + (1.0 - c) * (eps * 0.5 * (1.0 + th) + 0.5 * eps * eps * ds))


@njit(cache=True)
def _shear(gamma, poly, lock_angle, lock_k):
    """ShearLaw.stress: sign(g) (sum_k c_k |g|^(k+1) + k_lock <|g| - g_lock>^2)."""
    g = abs(gamma)
    tau = 0.0
    p = g
    for k in range(poly.size):
        tau += poly[k] * p
        p *= g
    if g > lock_angle:
        tau += lock_k * (g - lock_angle) ** 2
    return tau if gamma >= 0.0 else -tau


@njit(cache=True)
def _woven_forces(cell_nodes, dN, area, layer, a, tension, poly, lock, theta0, x, R):
    F = np.empty((3, 2))
    f = np.empty((2, 3))
    lam = np.empty(2)
    P = np.empty((3, 2))
    for c in range(cell_nodes.shape[0]):
        k = layer[c]
        for i in range(3):
            for J in range(2):
                s = 0.0
                for q in range(3):
                    s += x[cell_nodes[c, q], i] * dN[c, q, J]
                F[i, J] = s
        for fam in range(2):
            n2 = 0.0
            for i in range(3):
                v = F[i, 0] * a[k, fam, 0] + F[i, 1] * a[k, fam, 1]
                f[fam, i] = v
                n2 += v * v
            lam[fam] = math.sqrt(n2)
        for i in range(3):
            for J in range(2):
                P[i, J] = 0.0
        for fam in range(2):
            T = _tension(lam[fam] - 1.0, tension[k, fam, 0], tension[k, fam, 1], tension[k, fam, 2]) / lam[fam]
            for i in range(3):
                for J in range(2):
                    P[i, J] += T * f[fam, i] * a[k, fam, J]
        dot = f[0, 0] * f[1, 0] + f[0, 1] * f[1, 1] + f[0, 2] * f[1, 2]
        l12 = lam[0] * lam[1]
        cs = dot / l12
        gamma = theta0[k] - math.acos(cs)
        tau = _shear(gamma, poly[k], lock[k, 0], lock[k, 1])
        if tau != 0.0:
            w = tau / math.sqrt(1.0 - cs * cs)
            for i in range(3):
                for J in range(2):
                    P[i, J] += w * ((f[1, i] * a[k, 0, J] + f[0, i] * a[k, 1, J]) / l12
                                    - cs * (f[0, i] * a[k, 0, J] / (lam[0] * lam[0])
                                            + f[1, i] * a[k, 1, J] / (lam[1] * lam[1])))
        A = area[c]
        for q in range(3):
            node = cell_nodes[c, q]
            for i in range(3):
                R[node, i] += A * (P[i, 0] * dN[c, q, 0] + P[i, 1] * dN[c, q, 1])
