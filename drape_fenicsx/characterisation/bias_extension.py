"""Virtual bias-extension test: a woven specimen with fibres at +-45 deg to the load, clamped ends.

Set-up (reference coordinates, mm): the specimen is [0, W] x [0, H], the load along y; the
grip at y = 0 is fixed, the grip at y = H moves by d in +y; both grips hold every in-plane
displacement component of their edge nodes. The fibres run at 45 and 135 deg from x (so
the shear angle is positive when the specimen is pulled). The test is a membrane test: all
nodes are held at z = 0 (no out-of-plane load acts on the specimen).

Ideal pin-joint kinematics (inextensible fibres, Cao et al. 2008, Composites A 39,
1037-1053): three zones appear - C, the triangles of base W at the grips (undeformed); A,
the central zone in pure shear

    gamma_A(d) = pi/2 - 2 acos((H - W + d) / (sqrt(2) (H - W))),

and B, the zones between them, at gamma_A / 2. The energy balance of that kinematics gives
the ideal grip force  F = (A_A tau(gamma_A) + A_B tau(gamma_A/2)/2) dgamma_A/dd, with the zone
areas A_A, A_B of ``zone_areas`` and tau = dW_s/dgamma the shear stress resultant (N/mm) of
``materials.ShearLaw``. ``ideal_force`` and ``ideal_shear_angle`` implement both.

What the FE test adds to the ideal kinematics: fibre extensibility, and - even with
inextensible fibres - the equilibrium of the pin-jointed net. In a first-gradient membrane
(no in-plane bending stiffness of the yarns) the uniform zone A is *not* an equilibrium:
the B zones are sheared half as much, so the net lowers its energy by shearing zone A more
near its apexes and less at its centre (the first variation of the zone energies along a
fibre is not constant). The FE force then stays within a fraction of a percent of the ideal
energy-balance force, the area average of zone A within a few percent of gamma_A, but the
very centre shears 10-20 % less than gamma_A. Real fabrics regularise this with the in-plane
bending stiffness of the yarns (second-gradient models), which this engine does not have;
``BiasExtensionResult`` therefore reports both the zone-A mean and the centre value.

Meshes: the grips and the zone boundaries are +-45 deg lines through the grip corners, so a
mesh whose edges follow 0/90/+-45 deg resolves them exactly. Until the fibre-aligned builder
``drape_fenicsx.meshes.fibre_aligned`` exists the default is DOLFINx's 'crossed' rectangle with
square cells (every triangle then has one edge along each fibre: no tension locking); any
other mesh can be passed in.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from drape_fenicsx.characterisation._common import (allgather_rows, global_sum, march, membrane_only,
                                                    owned_cells)

ZONE_C, ZONE_B, ZONE_A = 0, 1, 2
ZONE_NAMES = {ZONE_A: "A (pure shear)", ZONE_B: "B (half shear)", ZONE_C: "C (undeformed)"}


# ----------------------------------------------------------------------------- ideal kinematics
def _check_geometry(width: float, height: float):
    if not (width > 0 and height > width):
        raise ValueError(f"bias extension needs height > width > 0 (got {width} x {height} mm); "
                         "aspect ratios >= 2 are the standard")


def ideal_shear_angle(d, width: float, height: float):
    """Shear angle of zone A (rad) of the ideal pin-jointed specimen at grip displacement d (mm)."""
    _check_geometry(width, height)
    D = height - width
    c = (D + np.asarray(d, dtype=float)) / (math.sqrt(2.0) * D)
    return math.pi / 2 - 2.0 * np.arccos(np.clip(c, -1.0, 1.0))


def ideal_shear_rate(d, width: float, height: float):
    """d gamma_A / d d (1/mm)."""
    D = height - width
    c = (D + np.asarray(d, dtype=float)) / (math.sqrt(2.0) * D)
    return 2.0 / (np.sqrt(np.maximum(1.0 - c * c, 1e-300)) * math.sqrt(2.0) * D)


def locking_displacement(width: float, height: float) -> float:
    """Grip displacement at which the ideal zone A would close completely (gamma_A = 90 deg)."""
    return (math.sqrt(2.0) - 1.0) * (height - width)


def zone_areas(width: float, height: float) -> dict:
    """Reference areas (mm^2) of zones A, B, C of the ideal kinematics."""
    _check_geometry(width, height)
    W, H = width, height
    a_c = 0.5 * W * W
    a_a = 0.5 * (H - W) ** 2 if H <= 2 * W else W * (H - W) - 0.5 * W * W
    return {ZONE_A: a_a, ZONE_B: W * H - a_a - a_c, ZONE_C: a_c}


def ideal_force(d, shear_stress, width: float, height: float):
    """Grip force (N) of the ideal kinematics; ``shear_stress(gamma_rad) -> tau`` (N/mm)."""
    g = ideal_shear_angle(d, width, height)
    areas = zone_areas(width, height)
    tau_a = np.asarray(shear_stress(g), dtype=float)
    tau_b = np.asarray(shear_stress(0.5 * g), dtype=float)
    return (areas[ZONE_A] * tau_a + 0.5 * areas[ZONE_B] * tau_b) * ideal_shear_rate(d, width, height)


def classify_zones(x, y, width: float, height: float, margin: float = 0.0):
    """Zone of each reference point (ZONE_A/B/C), or -1 within ``margin`` (mm) of a zone boundary.

    A point is in C when both fibres through it end in the same grip, in A when neither
    does, in B otherwise; the boundaries are the +-45 deg lines through the grip corners.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    W, H = width, height
    r = np.abs(x - 0.5 * W)
    # signed distances (along y) to the boundaries of the grip triangles and of zone A
    to_c = np.minimum(y, H - y) - (0.5 * W - r)          # < 0 inside a C triangle
    to_a = np.minimum(y, H - y) - (0.5 * W + r)          # > 0 inside zone A
    zone = np.full(x.shape, ZONE_B, dtype=int)
    zone[to_c < 0] = ZONE_C
    zone[to_a > 0] = ZONE_A
    if margin > 0:
        near = (np.abs(to_c) < margin) | (np.abs(to_a) < margin)
        zone[near] = -1
    return zone


# ----------------------------------------------------------------------------- the FE test
@dataclass
class BiasExtensionResult:
    """Outputs of a virtual bias-extension test (all arrays per output displacement)."""

    width_mm: float
    height_mm: float
    displacement_mm: np.ndarray
    force_N: np.ndarray
    ideal_shear_deg: np.ndarray
    zone_mean_deg: dict            # zone -> array: area mean of the shear angle (cells off zone boundaries)
    centre_deg: np.ndarray         # mean over the central window
    centre_window_mm: float
    cells_xy: np.ndarray           # (n, 2) reference cell midpoints (all ranks)
    cells_area: np.ndarray
    cells_zone: np.ndarray
    shear_snapshots_deg: dict      # displacement -> (n,) shear angle per cell
    stats: dict = field(default_factory=dict)
    crosshead_mm: np.ndarray | None = None   # grip displacement + clamp slip (``specimen_slip``)

    def __post_init__(self):
        if self.crosshead_mm is None:
            self.crosshead_mm = np.asarray(self.displacement_mm, dtype=float).copy()

    def to_dict(self) -> dict:
        return {
            "width_mm": self.width_mm, "height_mm": self.height_mm,
            "displacement_mm": self.displacement_mm.tolist(), "crosshead_mm": self.crosshead_mm.tolist(),
            "force_N": self.force_N.tolist(),
            "ideal_shear_deg": self.ideal_shear_deg.tolist(),
            "zone_mean_deg": {ZONE_NAMES[k]: v.tolist() for k, v in self.zone_mean_deg.items()},
            "centre_deg": self.centre_deg.tolist(), "centre_window_mm": self.centre_window_mm,
            "stats": self.stats,
        }


class BiasExtensionTest:
    """Bias-extension test of a woven ``material`` (e.g. ``WovenFabric``) with the forming engine.

    Args:
        material: the ply material (its ``shear`` law is what the test measures).
        width_mm, height_mm: specimen size W x H (H > W; H/W >= 2 is the standard).
        element_size_mm: cell size of the default crossed mesh (rounded so cells are square).
        thickness_mm: ply thickness (only used by the engine's contact/penetration outputs).
        speed_mm_s: crosshead speed; matters only for rate-dependent materials.
        mesh: optional (mesh, facet_tags) in [0, W] x [0, H]; default: crossed rectangle.
        petsc_options: SNES/KSP overrides for ``FormingSolver``. Default: the engine's
            backtracking ('bt') line search with up to 40 iterations. Measured: with a sharp
            compression switch in ``FibreTension`` full Newton steps ('basic') needed half the
            iterations of 'bt' (Twintex 150 x 450, fitted table law: 142 vs 316), but with the
            switch smoothed over a small strain the fibre energy is locally non-convex in
            compression and full steps diverge from the flat state, where 'bt' converges in
            about 6 iterations per increment. Failed increments are cut back either way.
        centre_window_mm: half size of the square window averaged as "centre" (default W/6).
        slip_compliance_mm2_per_N: yarn slip in and near the clamps in series with the
            specimen (``specimen_slip``): the result's ``crosshead_mm`` is the grip
            displacement plus c_w F / W; ``displacement_mm`` stays the grip displacement.
    """

    def __init__(self, material, width_mm: float, height_mm: float, element_size_mm: float = 5.0,
                 thickness_mm: float = 1.0, speed_mm_s: float = 1.0, mesh=None, comm=MPI.COMM_WORLD,
                 petsc_options: dict | None = None, centre_window_mm: float | None = None,
                 slip_compliance_mm2_per_N: float = 0.0):
        from drape_fenicsx.characterisation.specimen_slip import SpecimenSlip

        _check_geometry(width_mm, height_mm)
        self.slip = SpecimenSlip(float(slip_compliance_mm2_per_N))
        self.material = material
        self.W, self.H = float(width_mm), float(height_mm)
        self.thickness = float(thickness_mm)
        self.speed = float(speed_mm_s)
        self.comm = comm
        self.petsc_options = {"snes_max_it": 40}
        self.petsc_options.update(petsc_options or {})
        self.centre_window = float(centre_window_mm) if centre_window_mm else self.W / 6.0
        if mesh is None:
            mesh = (self.default_mesh(comm, self.W, self.H, element_size_mm), None)
        self.mesh, self.facet_tags = mesh
        self.element_size = float(element_size_mm)

    @staticmethod
    def default_mesh(comm, width, height, element_size):
        """Crossed structured mesh with square cells: edges along 0/90/+-45 deg."""
        from dolfinx import mesh as dmesh

        n = max(1, int(round(width / element_size)))
        h = width / n
        m = max(1, int(round(height / h)))
        if not math.isclose(m * h, height, rel_tol=1e-9):
            raise ValueError(f"bias extension mesh: height {height} mm is not a multiple of the cell size "
                             f"{h:g} mm; square cells keep the zone boundaries on mesh lines")
        return dmesh.create_rectangle(comm, [[0.0, 0.0], [width, height]], [n, m],
                                      diagonal=dmesh.DiagonalType.crossed, ghost_mode=dmesh.GhostMode.shared_facet)

    def build(self):
        """Ply, model and solver of a fresh test (the specimen starts flat and unloaded)."""
        from drape_fenicsx.model import DirichletCondition, FormingModel
        from drape_fenicsx.ply import Ply
        from drape_fenicsx.solver import FormingSolver

        H = self.H
        tol = 1e-6 * H
        self._d_of_t = lambda t: self.speed * t
        ply = Ply(self.mesh, self.material, self.thickness, (45.0, 135.0), facet_tags=self.facet_tags,
                  name="bias_specimen")
        bcs = [membrane_only(),
               DirichletCondition(lambda x: np.abs(x[1]) < tol, (0, 1), name="fixed grip"),
               DirichletCondition(lambda x: np.abs(x[1] - H) < tol, (0, 1),
                                  lambda t: (0.0, self._d_of_t(t)), name="moving grip")]
        model = FormingModel(ply, [], dirichlet=bcs, damping=0.0)
        solver = FormingSolver(model, self.petsc_options)
        return ply, model, solver

    def run(self, displacements_mm, snapshots_mm=()) -> BiasExtensionResult:
        """Pull the grip through the given displacements (mm, increasing); record outputs at each.

        snapshots_mm: displacements (members of ``displacements_mm``) at which the whole shear
        field is kept (for maps); the last displacement is always kept.
        """
        t_start = time.perf_counter()
        d_out = np.asarray(displacements_mm, dtype=float)
        if np.any(np.diff(d_out) <= 0) or d_out[0] <= 0:
            raise ValueError("displacements must be positive and increasing")
        if d_out[-1] >= locking_displacement(self.W, self.H):
            raise ValueError(f"a grip displacement of {d_out[-1]:g} mm would close zone A completely "
                             f"(limit {locking_displacement(self.W, self.H):.1f} mm)")
        ply, model, solver = self.build()
        try:
            mid, area = owned_cells(self.mesh)
            zone = classify_zones(mid[:, 0], mid[:, 1], self.W, self.H)
            zone_core = classify_zones(mid[:, 0], mid[:, 1], self.W, self.H, margin=self.element_size)
            cw = self.centre_window
            centre = (np.abs(mid[:, 0] - 0.5 * self.W) <= cw) & (np.abs(mid[:, 1] - 0.5 * self.H) <= cw)
            n_cells = area.size
            force, zmeans, centre_mean, snaps = [], {z: [] for z in (ZONE_A, ZONE_B, ZONE_C)}, [], {}
            snap_d = np.append(np.asarray(snapshots_mm, dtype=float), d_out[-1])
            keep = {int(np.argmin(np.abs(d_out - s))) for s in snap_d}
            comm = self.comm

            def wmean(values, mask):
                return global_sum(comm, float(np.sum(values[mask] * area[mask]))) / \
                    max(global_sum(comm, float(np.sum(area[mask]))), 1e-300)

            def record(t):
                k = len(force)
                force.append(float(solver.reaction(2)[1]))
                model.update_output_fields()
                g = model.shear_angle_deg.x.array[:n_cells].copy()
                for z in zmeans:
                    zmeans[z].append(wmean(g, zone_core == z))
                centre_mean.append(wmean(g, centre))
                if k in keep:
                    snaps[float(d_out[k])] = allgather_rows(comm, g)

            stats = march(model, solver, d_out / self.speed, record)
        finally:
            solver.destroy()
        return BiasExtensionResult(
            width_mm=self.W, height_mm=self.H, displacement_mm=d_out, force_N=np.array(force),
            crosshead_mm=self.slip.crosshead_displacement(d_out, np.array(force), self.W),
            ideal_shear_deg=np.degrees(ideal_shear_angle(d_out, self.W, self.H)),
            zone_mean_deg={z: np.array(v) for z, v in zmeans.items()}, centre_deg=np.array(centre_mean),
            centre_window_mm=self.centre_window, cells_xy=allgather_rows(self.comm, mid),
            cells_area=allgather_rows(self.comm, area), cells_zone=allgather_rows(self.comm, zone),
            shear_snapshots_deg=snaps,
            stats={"increments": stats.increments, "newton_iterations": stats.newton_iterations,
                   "cutbacks": stats.cutbacks, "wall_time_s": time.perf_counter() - t_start,
                   "cells": int(global_sum(self.comm, n_cells)),
                   "dofs": int(3 * ply.V.dofmap.index_map.size_global)})


def plot_bias_extension(result: BiasExtensionResult, path, title: str = "bias extension"):
    """Force-displacement, zone shear angles vs ideal kinematics and the final shear map (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8), gridspec_kw={"width_ratios": [1.2, 1.2, 0.7]})
    d = result.displacement_mm
    axes[0].plot(d, result.force_N, "o-", ms=3, label="FE")
    axes[0].set_xlabel("grip displacement (mm)")
    axes[0].set_ylabel("force (N)")
    axes[0].legend()
    axes[1].plot(d, result.ideal_shear_deg, "k--", label="ideal kinematics, zone A")
    axes[1].plot(d, 0.5 * result.ideal_shear_deg, "k:", label="ideal, zone B")
    for z, style in ((ZONE_A, "-"), (ZONE_B, "-"), (ZONE_C, "-")):
        axes[1].plot(d, result.zone_mean_deg[z], style, label=f"FE mean, zone {ZONE_NAMES[z]}")
    axes[1].plot(d, result.centre_deg, "s", ms=3, label=f"FE centre (+-{result.centre_window_mm:.0f} mm)")
    axes[1].set_xlabel("grip displacement (mm)")
    axes[1].set_ylabel("shear angle (deg)")
    axes[1].legend(fontsize=7)
    d_last = max(result.shear_snapshots_deg)
    g = result.shear_snapshots_deg[d_last]
    sc = axes[2].scatter(result.cells_xy[:, 0], result.cells_xy[:, 1], c=g, s=4, cmap="viridis")
    axes[2].set_aspect("equal")
    axes[2].set_title(f"shear angle (deg) at d = {d_last:.0f} mm", fontsize=9)
    fig.colorbar(sc, ax=axes[2], shrink=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
