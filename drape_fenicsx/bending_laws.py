"""Nonlinear (softening) bending laws for the nodal-curvature bending operator.

Fabrics held together by a binder, a stitch or friction between the filaments bend stiffly at
small curvature and soften once the bond yields or the filaments on the compressed side
buckle (the fibre-placement paper section 3.3 measures a bending stiffness that depends on the overhang; the
binder fabric of ``../shared/data/real/bending_moment_curvature_binder_fabric.csv`` softens
beyond about 2.3 1/m). These laws give the moment per unit width of each fibre direction as
a nonlinear function of the curvature along that direction:

* ``SofteningMoment``: a smooth law with an initial stiffness D0, a knee curvature kappa_c
  and a residual tangent stiffness D_inf,
  ``M(k) = D_inf k + (D0 - D_inf) k / (1 + |k/kappa_c|^n)^(1/n)``; n sets how sharp the
  knee is (n -> infinity: bilinear). M is odd and strictly increasing (dM/dk >= D_inf > 0),
  so the energy is convex and Newton's tangent stays positive definite.
* ``TabulatedMoment``: a measured moment-curvature table (piecewise linear, odd extension,
  the last segment extrapolated), energy the exact integral.

``NonlinearBending`` combines one law per fibre direction with a linear coupling D12 and a
linear twist stiffness D66, in the fibre frame (k11, k22, k12 = a1.k.a2):

    W = W1(k11) + W2(k22) + D12 k11 k22 + 2 D66 k12^2,   W_i(k) = int_0^k M_i,

which for linear laws M_i = D_i k is exactly ``materials.OrthotropicBending``. It has the
interface the bending operator calls: ``voigt_reference(a1, a2)`` and
``evaluate(kappa, D, kappa_prev=None, dt=None) -> (W (N,), mu (N, 3), H (N, 3, 3))`` with
``is_linear = False`` (the operator then re-assembles the tangent in every Newton iteration).

Why the frame registry: ``FormingModel`` passes to ``evaluate`` only the matrix that
``voigt_reference`` returned, but a law that softens per fibre direction needs the fibre
components of the curvature. ``voigt_reference`` therefore returns the small-curvature
stiffness in reference axes (so the matrix means what it means for the linear law) and
remembers which fibre transform produced it; ``evaluate`` looks the transform up from the
matrix it receives. A cleaner interface (the operator handing the fibre transform to the
law) is a change to ``bending_operator.py`` / ``model.py``, proposed in the issue-6 report.

Units: curvature 1/mm, moment per unit width N mm/mm (= N), stiffness N mm. Data in
N m/m and 1/m convert as M [N mm/mm] = M [N m/m] and kappa [1/mm] = 1e-3 kappa [1/m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


# ----------------------------------------------------------------------------- 1D laws
@dataclass(frozen=True)
class SofteningMoment:
    """Smooth softening moment per unit width of one fibre direction (see module docstring).

    Args:
        D0: initial bending stiffness per unit width (N mm), > 0.
        D_inf: tangent stiffness far beyond the knee (N mm), 0 < D_inf <= D0.
        kappa_c: knee curvature (1/mm), > 0; M(kappa_c) is D0 kappa_c 2^(-1/n) for D_inf = 0.
        n: sharpness of the knee (> 0); n = 1 is a hyperbola, n >= 8 is nearly bilinear.
    """

    D0: float
    D_inf: float
    kappa_c: float
    n: float = 4.0

    def __post_init__(self):
        if not (self.D0 > 0 and 0 < self.D_inf <= self.D0 and self.kappa_c > 0 and self.n > 0):
            raise ValueError(f"SofteningMoment needs D0 > 0, 0 < D_inf <= D0, kappa_c > 0, n > 0 (got {self})")

    def _r(self, k):
        return np.abs(np.asarray(k, dtype=float)) / self.kappa_c

    def moment(self, k):
        k = np.asarray(k, dtype=float)
        r = self._r(k)
        return self.D_inf * k + (self.D0 - self.D_inf) * k / (1.0 + r**self.n) ** (1.0 / self.n)

    def tangent(self, k):
        r = self._r(k)
        return self.D_inf + (self.D0 - self.D_inf) * (1.0 + r**self.n) ** (-1.0 - 1.0 / self.n)

    def energy(self, k):
        """W(k) = int_0^k M: kappa_c^2 r^2/2 2F1(1/n, 2/n; 1 + 2/n; -r^n) for the softening part."""
        from scipy.special import hyp2f1

        k = np.asarray(k, dtype=float)
        r = self._r(k)
        n = self.n
        soft = self.kappa_c**2 * 0.5 * r**2 * hyp2f1(1.0 / n, 2.0 / n, 1.0 + 2.0 / n, -(r**n))
        return 0.5 * self.D_inf * k**2 + (self.D0 - self.D_inf) * soft

    @property
    def initial_stiffness(self) -> float:
        return self.D0


@dataclass(frozen=True)
class TabulatedMoment:
    """Moment-curvature table of one fibre direction: kappa (1/mm, from 0) -> M (N mm/mm).

    Piecewise linear with an odd extension; beyond the last point the last segment is
    extrapolated. The energy is the exact integral; the tangent jumps at the table points
    (Newton still converges, it only loses its quadratic rate exactly at a kink).
    """

    kappa: tuple[float, ...]
    moment_values: tuple[float, ...]

    def __post_init__(self):
        k, m = np.asarray(self.kappa, float), np.asarray(self.moment_values, float)
        if k.ndim != 1 or k.size < 2 or k.size != m.size:
            raise ValueError("TabulatedMoment needs at least two (kappa, M) points of equal length")
        if k[0] != 0.0 or m[0] != 0.0:
            raise ValueError("TabulatedMoment must start at (0, 0): the law is odd in the curvature")
        if np.any(np.diff(k) <= 0) or np.any(np.diff(m) <= 0):
            raise ValueError("TabulatedMoment needs strictly increasing curvature and moment (a convex energy)")

    def moment(self, k):
        k = np.asarray(k, dtype=float)
        x, y = np.asarray(self.kappa), np.asarray(self.moment_values)
        a = np.abs(k)
        j = np.clip(np.searchsorted(x, a, side="right") - 1, 0, len(x) - 2)
        return np.sign(k) * (y[j] + (y[j + 1] - y[j]) / (x[j + 1] - x[j]) * (a - x[j]))

    def tangent(self, k):
        a = np.abs(np.asarray(k, dtype=float))
        x, y = np.asarray(self.kappa), np.asarray(self.moment_values)
        j = np.clip(np.searchsorted(x, a, side="right") - 1, 0, len(x) - 2)
        return (y[j + 1] - y[j]) / (x[j + 1] - x[j])

    def energy(self, k):
        """Exact integral of the interpolant from 0 to |k| (vectorised: called every Newton iteration)."""
        a = np.abs(np.asarray(k, dtype=float))
        x, y = np.asarray(self.kappa), np.asarray(self.moment_values)
        base = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))])
        j = np.clip(np.searchsorted(x, a, side="right") - 1, 0, len(x) - 2)
        slope = (y[j + 1] - y[j]) / (x[j + 1] - x[j])
        d = a - x[j]
        return base[j] + y[j] * d + 0.5 * slope * d * d

    @property
    def initial_stiffness(self) -> float:
        return float(self.moment_values[1] / self.kappa[1])


@dataclass(frozen=True)
class LinearMoment:
    """M = D k (the linear law, for mixing a linear direction with a softening one)."""

    D: float

    def moment(self, k):
        return self.D * np.asarray(k, dtype=float)

    def tangent(self, k):
        return np.full(np.shape(k), self.D, dtype=float)

    def energy(self, k):
        return 0.5 * self.D * np.asarray(k, dtype=float) ** 2

    @property
    def initial_stiffness(self) -> float:
        return self.D


# ----------------------------------------------------------------------------- the plate law
def fibre_transform(a1, a2) -> np.ndarray:
    """Map Voigt curvature (k_xx, k_yy, k_xy) to fibre components (a1.k.a1, a2.k.a2, a1.k.a2).

    Same convention as ``materials.OrthotropicBending`` (k_xy is the tensor component).
    """
    a1, a2 = np.asarray(a1, float), np.asarray(a2, float)

    def row(a, b):
        return [a[0] * b[0], a[1] * b[1], a[0] * b[1] + a[1] * b[0]]

    return np.array([row(a1, a1), row(a2, a2), row(a1, a2)])


@dataclass(frozen=True)
class NonlinearBending:
    """Per-fibre-direction nonlinear bending with linear coupling and twist (N mm).

    Args:
        warp, weft: 1D moment laws (``SofteningMoment``, ``TabulatedMoment``, ``LinearMoment``)
            of fibre directions 1 and 2.
        D12: linear coupling (N mm); keep D12^2 < M1' M2' at all curvatures (convexity).
        D66: twist stiffness (N mm); default sqrt(D1_0 D2_0)/4 from the initial stiffnesses,
            the same default as ``OrthotropicBending``.
    """

    warp: object
    weft: object
    D12: float = 0.0
    D66: float | None = None
    is_linear = False
    _frames: dict = field(default_factory=dict, compare=False, repr=False, init=False)

    def _d66(self) -> float:
        if self.D66 is not None:
            return float(self.D66)
        return 0.25 * math.sqrt(self.warp.initial_stiffness * self.weft.initial_stiffness)

    def voigt_fibre(self) -> np.ndarray:
        """Small-curvature stiffness in the fibre frame (Voigt, k12 tensor component)."""
        return np.array([[self.warp.initial_stiffness, self.D12, 0.0],
                         [self.D12, self.weft.initial_stiffness, 0.0],
                         [0.0, 0.0, 4.0 * self._d66()]])

    def voigt_reference(self, a1, a2) -> np.ndarray:
        """Small-curvature stiffness in reference axes; remembers the fibre transform for ``evaluate``."""
        T = fibre_transform(a1, a2)
        D = T.T @ self.voigt_fibre() @ T
        key = D.tobytes()
        known = self._frames.get(key)
        if known is not None and not np.allclose(known, T) and not self._symmetric_directions():
            raise ValueError("NonlinearBending: two fibre frames give the same small-curvature stiffness but "
                             "the warp and weft laws differ; use one law object per ply orientation")
        self._frames[key] = T
        return D

    def _symmetric_directions(self) -> bool:
        return self.warp == self.weft

    def _transforms(self, D: np.ndarray) -> np.ndarray:
        """Fibre transform per node (N, 3, 3) for the per-node matrices the operator passes."""
        D = np.asarray(D, dtype=float)
        if D.ndim == 2:
            D = D[None]
        if D.strides[0] == 0 or D.shape[0] == 1:  # one matrix broadcast to every node
            T = self._lookup(D[0])
            return np.broadcast_to(T, (D.shape[0], 3, 3))
        flat = D.reshape(D.shape[0], 9)
        uniq, inverse = np.unique(flat, axis=0, return_inverse=True)
        Ts = np.stack([self._lookup(u.reshape(3, 3)) for u in uniq])
        return Ts[inverse.ravel()]

    def _lookup(self, D: np.ndarray) -> np.ndarray:
        T = self._frames.get(np.ascontiguousarray(D, dtype=float).tobytes())
        if T is None:
            raise ValueError("NonlinearBending.evaluate got a stiffness matrix that voigt_reference did not "
                             "produce; build D with law.voigt_reference(a1, a2)")
        return T

    def evaluate(self, kappa: np.ndarray, D: np.ndarray, kappa_prev=None, dt=None):
        """Energy density (N,), moments dW/dkappa (N, 3) and tangent (N, 3, 3) in reference Voigt axes.

        kappa: nodal curvatures (N, 3) (k_xx, k_yy, k_xy); D: what ``voigt_reference`` returned,
        broadcast per node. kappa_prev / dt are accepted for the common signature (this law has
        no rate or history dependence).
        """
        kappa = np.asarray(kappa, dtype=float)
        N = kappa.shape[0]
        T = self._transforms(np.broadcast_to(D, (N, 3, 3)))
        kf = np.einsum("nij,nj->ni", T, kappa)
        k1, k2, k12 = kf[:, 0], kf[:, 1], kf[:, 2]
        d66 = self._d66()
        W = self.warp.energy(k1) + self.weft.energy(k2) + self.D12 * k1 * k2 + 2.0 * d66 * k12**2
        mf = np.column_stack([self.warp.moment(k1) + self.D12 * k2, self.weft.moment(k2) + self.D12 * k1,
                              4.0 * d66 * k12])
        Hf = np.zeros((N, 3, 3))
        Hf[:, 0, 0] = self.warp.tangent(k1)
        Hf[:, 1, 1] = self.weft.tangent(k2)
        Hf[:, 0, 1] = Hf[:, 1, 0] = self.D12
        Hf[:, 2, 2] = 4.0 * d66
        mu = np.einsum("nji,nj->ni", T, mf)
        H = np.einsum("nki,nkl,nlj->nij", T, Hf, T)
        return W, mu, H

    def moment_curvature(self, kappa, direction: int = 1):
        """Uniaxial moment of fibre direction 1 or 2 at curvatures kappa (for plots)."""
        law = self.warp if direction == 1 else self.weft
        return law.moment(kappa)
