"""Cantilever under self-weight as a discrete chain of rigid links (independent of the elastica ODE).

The strip of overhang L is N rigid links of length h = L/N; joint k (k = 0 at the clamp)
carries a rotational spring with the moment law M(kappa), kappa = (theta_k - theta_{k-1})/h.
The equilibrium minimises the potential energy

    Pi(theta) = sum_k h psi(kappa_k) + sum_k w h z_k,     psi(kappa) = int_0^kappa M,

over the link angles theta (downward slope), z_k the height of link k's midpoint, w the
weight per unit length and width (N/mm^2 times 1 mm). Minimised with L-BFGS-B and an exact
gradient. Truth options: any moment law (``moment``), a natural curl kappa_0 (M depends on
kappa - kappa_0: the strip is curved when unloaded), a compliant clamp (rotation c M(0)), and
an areal weight that differs from the stated one. The recorded abscissa is the arc length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drape_fenicsx.diagnosis.recordings import Observation

G = 9806.65  # mm/s^2


@dataclass
class Truth:
    moment: object                  # M(kappa 1/mm, T degC) -> N mm/mm
    curl_per_mm: float = 0.0        # natural curvature (positive: curls downwards)
    clamp_rad_per_Nmm: float = 0.0  # clamp rotation per unit clamp moment
    areal_weight_g_m2: float = 743.0


def _energy_density(moment, k, T):
    """psi(k) = int_0^k M (16-point Gauss-Legendre), vectorised over k."""
    x, wts = np.polynomial.legendre.leggauss(16)
    s = 0.5 * (x[None, :] + 1.0) * k[:, None]
    return 0.5 * k * np.sum(wts[None, :] * moment(s, T), axis=1)


def deflection(L, truth: Truth, T=20.0, links=200, load_steps=5):
    """(s, x, z) of the deflected midline (z < 0 downwards) at N+1 stations.

    Unknowns: the link angles theta_k and, for a compliant clamp, its rotation phi. Joint k >= 1
    (between links k-1 and k) has curvature (theta_k - theta_{k-1})/h and stands for a length h;
    the clamp joint has curvature (theta_0 - phi)/(h/2) and stands for h/2. The gravity energy
    -w h^2 sum_k sin(theta_k) (N - k - 1/2) is separable, so the Hessian is tridiagonal:
    Newton's method with a banded solve and a backtracking line search on Pi, the weight ramped
    in ``load_steps``.
    """
    from scipy.linalg import solve_banded

    N = int(links)
    h = L / N
    w_full = truth.areal_weight_g_m2 * 1e-12 * G   # N/mm^2 (per unit width)
    k0 = truth.curl_per_mm
    c = truth.clamp_rad_per_Nmm
    compliant = c > 0
    lengths = np.concatenate([[0.5 * h], np.full(N - 1, h)])
    count = (N - 1 - np.arange(N)) + 0.5
    n = N + (1 if compliant else 0)

    def parts(v):
        phi, theta = (v[0], v[1:]) if compliant else (0.0, v)
        return phi, theta, np.diff(np.concatenate([[phi], theta])) / lengths

    def energy(v, w):
        phi, theta, kap = parts(v)
        E = float(np.sum(lengths * _energy_density(truth.moment, kap - k0, T)))
        E -= w * h * h * float(np.sum(np.sin(theta) * count))
        return E + (0.5 * phi ** 2 / c if compliant else 0.0)

    def grad_hess(v, w):
        phi, theta, kap = parts(v)
        eps = 1e-7 * max(float(np.max(np.abs(kap))), 1e-6)
        M = truth.moment(kap - k0, T)
        dM = (truth.moment(kap - k0 + eps, T) - truth.moment(kap - k0 - eps, T)) / (2 * eps)
        kj = dM / lengths                                     # joint stiffnesses
        g_th = M - np.concatenate([M[1:], [0.0]]) - w * h * h * np.cos(theta) * count
        diag_th = kj + np.concatenate([kj[1:], [0.0]]) + w * h * h * np.sin(theta) * count
        off = -kj[1:]                                         # coupling theta_{k-1}, theta_k
        if compliant:
            g = np.concatenate([[phi / c - M[0]], g_th])
            diag = np.concatenate([[1.0 / c + kj[0]], diag_th])
            off = np.concatenate([[-kj[0]], off])
        else:
            g, diag = g_th, diag_th
        ab = np.zeros((3, n))
        ab[0, 1:] = off
        ab[1] = diag
        ab[2, :-1] = off
        return g, ab

    v = np.zeros(n)
    for lam in np.linspace(1.0 / load_steps, 1.0, load_steps):
        w = lam * w_full
        for _ in range(100):
            g, ab = grad_hess(v, w)
            if np.max(np.abs(g)) < 1e-13 * max(w_full * L * L, 1e-300):
                break
            try:
                dv = -solve_banded((1, 1), ab, g)
            except np.linalg.LinAlgError:
                dv = -g / np.maximum(ab[1], 1e-300)
            E0, t = energy(v, w), 1.0
            while t > 1e-8 and energy(v + t * dv, w) > E0 + 1e-4 * t * float(g @ dv):
                t *= 0.5
            v = v + t * dv
            if np.max(np.abs(t * dv)) < 1e-14:
                break
    _, theta, _ = parts(v)
    x = np.concatenate([[0.0], np.cumsum(h * np.cos(theta))])
    z = np.concatenate([[0.0], -np.cumsum(h * np.sin(theta))])
    s = np.linspace(0.0, L, N + 1)
    return s, x, z


def recordings(truth: Truth, conditions: list[dict], points: int = 17, held_out: tuple = (),
               stated_areal_weight: float | None = None) -> list[Observation]:
    """Deflection -z at ``points`` arc lengths of each condition (overhang_mm, temperature_C)."""
    out = []
    for i, c in enumerate(conditions):
        L = float(c["overhang_mm"])
        T = float(c.get("temperature_C", 20.0))
        s, _, z = deflection(L, truth, T)
        x = np.linspace(L / points, L, points)
        cond = {k: float(v) for k, v in c.items()}
        if stated_areal_weight is not None:
            cond["areal_weight_g_m2"] = float(stated_areal_weight)
        out.append(Observation(f"cant:c{i}", x, np.interp(x, s, -z), None, cond, "curve", "deflection_mm",
                               "cantilever", "s_mm", "deflection [mm]", held_out=i in held_out))
    return out
