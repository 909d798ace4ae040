"""Bias extension of a discrete pin-jointed yarn net (independent of the library's closed forms).

The specimen W x H (load along y) is a lattice of yarn crossovers with spacing ``a`` along the
two yarn families at +-45 deg. Each lattice cell (a small rhombus) belongs to a zone found by
tracing its two yarns to the specimen boundary: a yarn that ends in a clamp (y = 0 or y = H)
is held, one that ends on a free edge is not. Cells whose two yarns are held by the same
clamp do not deform; cells with one held yarn shear by half the angle of cells with none
(the pin-jointed net with inextensible yarns). The angle of the free cells follows from the
yarn geometry: the rhombus of free cells spanning the grips has sides of fixed length
l = (H - W)/sqrt(2) along the yarns, and its diagonal along the load grows with the specimen
extension; the half angle phi between the yarn and the load axis solves
2 l cos(phi) = (H - W) + d (found numerically, brentq).

The energy is summed over the cells, E(d) = sum_c A_c w(gamma_c) + boundary terms, with the
areal shear energy w(gamma) = int_0^gamma tau (Gauss-Legendre quadrature of the law), and the
grip force is F = dE/dd by central differences. Non-ideal physics of the truth (``Truth``):
shear laws of any shape, a viscous part (rate = d gamma/dt), a temperature factor, a clamp
slip of any shape (the crosshead displacement is d + slip(F/W): series element), an energy in
the cells along the zone boundaries (yarn bending), a load offset, a load-cell drift in time,
a local dip (yarn buckling event).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drape_fenicsx.diagnosis.recordings import Observation

_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


@dataclass
class Truth:
    """The physics of a synthetic bias-extension test (everything optional except the shear law)."""

    tau: object                                 # tau(gamma_rad) -> N/mm (vectorised)
    viscous: object = None                      # tau_v(gamma_dot 1/s) -> N/mm
    temperature_factor: object = None           # f(T) multiplying tau
    slip: object = None                         # slip_mm(line_load N/mm)
    boundary_energy_N: float = 0.0              # per mm of zone boundary per rad^2 of angle jump
    offset_N: float = 0.0
    drift_N_per_s: float = 0.0
    dip: tuple | None = None                    # (displacement mm, width mm, depth N)
    extras: dict = field(default_factory=dict)


class PinJointNet:
    """Lattice of a W x H specimen; ``force(d, speed, T, truth)`` the crosshead force (N)."""

    def __init__(self, width_mm: float, height_mm: float, spacing_mm: float = 2.0):
        self.W, self.H, self.a = float(width_mm), float(height_mm), float(spacing_mm)
        # cell centres on the rotated lattice, kept when inside the specimen
        e1, e2 = np.array([1.0, 1.0]) / math.sqrt(2.0), np.array([-1.0, 1.0]) / math.sqrt(2.0)
        n = int(math.ceil((self.W + self.H) / self.a)) + 2
        i, j = np.meshgrid(np.arange(-n, n), np.arange(-n, n), indexing="ij")
        c = (i.ravel()[:, None] + 0.5) * self.a * e1 + (j.ravel()[:, None] + 0.5) * self.a * e2
        inside = (c[:, 0] > 0) & (c[:, 0] < self.W) & (c[:, 1] > 0) & (c[:, 1] < self.H)
        self.centres = c[inside]
        self.cell_area = self.a * self.a
        self.held = np.stack([self._held_by(self.centres, e1), self._held_by(self.centres, e2)], axis=1)
        # zone: 0 undeformed (both yarns in the same clamp), 1 half shear, 2 full shear
        same = (self.held[:, 0] == self.held[:, 1]) & (self.held[:, 0] != 0)
        n_held = np.count_nonzero(self.held, axis=1)
        self.zone = np.where(same, 0, np.where(n_held == 1, 1, np.where(n_held == 0, 2, 1)))
        # cells with a neighbour of another zone: the zone boundaries (for the yarn-bending energy)
        self.boundary_cells = self._boundary_cells()

    def _held_by(self, P, e):
        """+1 / -1: the yarn through P along +-e ends in the top / bottom clamp; 0: on a free edge (both ends)."""
        out = np.zeros(len(P), dtype=int)
        for sgn in (1.0, -1.0):
            d = sgn * e
            # distance along d to each side of the rectangle
            with np.errstate(divide="ignore", invalid="ignore"):
                tx = np.where(d[0] > 0, (self.W - P[:, 0]) / d[0], np.where(d[0] < 0, -P[:, 0] / d[0], np.inf))
                ty = np.where(d[1] > 0, (self.H - P[:, 1]) / d[1], np.where(d[1] < 0, -P[:, 1] / d[1], np.inf))
            hits_clamp = ty < tx
            val = np.where(d[1] > 0, 1, -1)
            out = np.where(hits_clamp & (out == 0), val, np.where(hits_clamp & (out != 0), 2, out))
        # 2 means both ends clamped (top and bottom): such a yarn is held as well
        return out

    def _boundary_cells(self):
        from scipy.spatial import cKDTree

        tree = cKDTree(self.centres)
        pairs = tree.query_pairs(self.a * 1.01)
        b = np.zeros(len(self.centres), bool)
        for p, q in pairs:
            if self.zone[p] != self.zone[q]:
                b[p] = b[q] = True
        return b

    def free_angle(self, d):
        """Shear angle (rad) of the free cells at specimen extension d (numerical yarn geometry)."""
        from scipy.optimize import brentq

        D = self.H - self.W
        side = D / math.sqrt(2.0)
        target = D + float(d)
        if target >= 2.0 * side:
            raise ValueError("the net is fully closed")
        phi = brentq(lambda ph: 2.0 * side * math.cos(ph) - target, 0.0, math.pi / 4 + 1e-12)
        return math.pi / 2 - 2.0 * phi

    @staticmethod
    def _energy_density(tau, g):
        """w(g) = int_0^g tau (Gauss-Legendre, 24 points), vectorised over g."""
        g = np.asarray(g, float)
        x = 0.5 * (_GL_X[None, :] + 1.0) * g[..., None]
        return 0.5 * g * np.sum(_GL_W[None, :] * tau(x), axis=-1)

    def energy(self, d, truth: Truth, T: float = 20.0, rate_s: float = 0.0):
        """Stored energy (N mm) at specimen extension d, with the viscous stress frozen at ``rate_s``."""
        gA = self.free_angle(d)
        g = np.where(self.zone == 2, gA, np.where(self.zone == 1, 0.5 * gA, 0.0))
        fT = truth.temperature_factor(T) if truth.temperature_factor is not None else 1.0

        def tau(x):
            return fT * truth.tau(x)

        E = self.cell_area * float(np.sum(self._energy_density(tau, g)))
        if truth.boundary_energy_N:
            # each boundary cell carries its share of one yarn-width layer with the angle jump gamma_A / 2
            E += truth.boundary_energy_N * self.a * float(np.count_nonzero(self.boundary_cells)) * 0.5 * (0.5 * gA) ** 2
        return E

    def specimen_force(self, d, truth: Truth, speed: float, T: float, h: float = 0.05):
        """Grip force (N) at specimen extension d: central difference of the energy + viscous power."""
        d = float(d)
        lo = max(d - h, 0.0)
        E1, E0 = self.energy(d + h, truth, T), self.energy(lo, truth, T)
        F = (E1 - E0) / (d + h - lo)
        if truth.viscous is not None and speed > 0:
            # viscous power sum A_c tau_v(gdot_c) gdot_c = F_v v
            g1, g0 = self.free_angle(d + h), self.free_angle(lo)
            gdot_A = (g1 - g0) / (d + h - lo) * speed
            zones = np.bincount(self.zone, minlength=3) * self.cell_area
            P = sum(zones[z] * f * truth.viscous(f * gdot_A) * f * gdot_A for z, f in ((1, 0.5), (2, 1.0)))
            F += P / speed
        return F

    def curve(self, x_crosshead, truth: Truth, speed: float = 1.0, T: float = 20.0, points: int = 120):
        """Crosshead force (N) at the crosshead displacements (mm): series slip, offset, drift, dip."""
        x = np.asarray(x_crosshead, float)
        D = self.H - self.W
        d_lock = (math.sqrt(2.0) - 1.0) * D
        ds = np.linspace(0.0, min(x.max(), 0.995 * d_lock), points)
        F = np.array([self.specimen_force(v, truth, speed, T) for v in ds])
        xc = ds + (truth.slip(F / self.W) if truth.slip is not None else 0.0)
        f = np.interp(x, xc, F)
        f = f + truth.offset_N + truth.drift_N_per_s * x / speed
        if truth.dip is not None:
            x0, wdt, depth = truth.dip
            f = f - depth * np.exp(-0.5 * ((x - x0) / wdt) ** 2)
        return f


def recordings(truth: Truth, conditions: list[dict], x_points: int = 24, x_fraction: float = 0.8,
               held_out: tuple = (), spacing_mm: float = 2.0, max_angle_deg: float = 60.0) -> list[Observation]:
    """Noise-free curves for each condition dict (width_mm, height_mm, speed_mm_s, temperature_C)."""
    nets, out = {}, []
    for i, c in enumerate(conditions):
        W, H = float(c["width_mm"]), float(c["height_mm"])
        key = (W, H)
        if key not in nets:
            nets[key] = PinJointNet(W, H, spacing_mm)
        D = H - W
        # up to the displacement of max_angle_deg in the free cells (or x_fraction of closing)
        d_top = min(x_fraction * (math.sqrt(2.0) - 1.0) * D,
                    math.sqrt(2.0) * D * math.cos(math.pi / 4 - 0.5 * math.radians(max_angle_deg)) - D)
        x = np.linspace(d_top / x_points, d_top, x_points)
        y = nets[key].curve(x, truth, float(c.get("speed_mm_s", 1.0)), float(c.get("temperature_C", 20.0)))
        out.append(Observation(f"bias:c{i}", x, y, None, {k: float(v) for k, v in c.items()}, "curve", "force_N",
                               "bias_extension", "displacement_mm", "force [N]", held_out=i in held_out))
    return out
