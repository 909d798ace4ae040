"""Virtual cantilever bending test under gravity (large deflection), and its evaluations.

Set-up (reference coordinates, mm): a strip [0, L] x [0, b] clamped at x = 0 (position and,
through the bending model's clamp term, rotation) sags under its own weight w = m_A g
(N/mm^2). Gravity is ramped in increments from a flat start (one large step from the flat
state leaves Newton's convergence basin). The mesh is the structured 'right'-diagonal
pattern of ``meshes.blank.structured_rectangle``, on which the nodal-curvature bending model
is exact for constant curvature (forms/bending.py).

Outputs and evaluations:

* the deflected midline (nodes averaged across the width per reference station),
* the tip deflection and the chord angle theta from the clamp edge to the tip,
* Peirce's cantilever evaluation (ASTM D1388 option A): bending length
  c = l (cos(theta/2) / (8 tan theta))^(1/3) and flexural rigidity G = w c^3 (N mm per unit
  width); ASTM adjusts the overhang until theta = 41.5 deg, where c = l/2,
* the image-based evaluation of the fibre-placement paper (section 3.3): from the deflected midline alone (what
  a camera sees), the bending moment of the overhang M(s) = w int_s^L (x(s') - x(s)) ds' and
  the curvature kappa(s) = dtheta/ds give M/kappa along the strip, averaged over an interval,
  or the whole moment-curvature curve of a nonlinear material,
* ``heavy_elastica``: the exact inextensible-beam solution for any monotonic moment law
  M(kappa) (a boundary value problem solved with scipy), the reference for the FE strip.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from drape_fenicsx.characterisation._common import allgather_rows, march, owned_nodes
from drape_fenicsx.units import STANDARD_GRAVITY_MM_S2

ASTM_D1388_ANGLE_DEG = 41.5


# ----------------------------------------------------------------------------- closed forms
def weight_per_area(areal_weight_g_m2: float, gravity_mm_s2: float = STANDARD_GRAVITY_MM_S2) -> float:
    """Self-weight load w (N/mm^2) of a ply of areal weight (g/m^2)."""
    return areal_weight_g_m2 * 1e-12 * gravity_mm_s2


def peirce_bending_length(overhang_mm: float, chord_angle_rad: float) -> float:
    """Peirce (1930) bending length c (mm) from the overhang and the tip chord angle."""
    th = float(chord_angle_rad)
    if not 0 < th < math.pi / 2:
        raise ValueError("the chord angle must be between 0 and 90 deg")
    return overhang_mm * (math.cos(0.5 * th) / (8.0 * math.tan(th))) ** (1.0 / 3.0)


def peirce_flexural_rigidity(overhang_mm: float, chord_angle_rad: float, w: float) -> float:
    """G = w c^3 (N mm per unit width), w in N/mm^2."""
    return w * peirce_bending_length(overhang_mm, chord_angle_rad) ** 3


def heavy_elastica(length_mm: float, w: float, moment_law, n_nodes: int = 201, rtol: float = 1e-10) -> dict:
    """Inextensible cantilever under its own weight with a moment law M(kappa) per unit width.

    theta(s) is the downward slope angle, kappa = dtheta/ds, and the moment of the overhang
    beyond s satisfies dM/ds = -w (L - s) cos(theta), M(L) = 0 (free tip), theta(0) = 0.
    Solved by shooting on the clamp moment M0: integrate (theta, M, x, z) from the clamp
    with theta' = kappa(M) (the inverse of the monotonic law, tabulated densely) and find
    M0 in (0, w L^2 / 2] with M(L) = 0 (Brent). Shooting rather than collocation because the
    curvature of a softening or tabulated law changes abruptly at the knee.

    moment_law: object with ``moment(kappa)`` (``bending_laws``) or a float D for the linear
    law. Returns s, x, z (z < 0 downwards), theta, kappa, M (arrays on n_nodes stations).
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    from drape_fenicsx.bending_laws import LinearMoment

    law = LinearMoment(float(moment_law)) if np.isscalar(moment_law) else moment_law
    L = float(length_mm)
    M_max = 0.5 * w * L * L
    # inverse law kappa(M) on a dense grid (plus the knots of a table law, where it kinks)
    k_hi = 1e-6
    while float(law.moment(k_hi)) < 1.01 * M_max:
        k_hi *= 2.0
    kk = np.concatenate([[0.0], np.geomspace(k_hi * 1e-7, k_hi, 6000),
                         np.asarray(getattr(law, "kappa", ()), dtype=float)])
    kk = np.unique(kk[kk <= k_hi])
    MM = np.asarray(law.moment(kk), dtype=float)

    def kappa_of(M):
        return np.interp(M, MM, kk)

    def rhs(s, y):
        th, M = y[0], y[1]
        return [kappa_of(M), -w * (L - s) * np.cos(th), np.cos(th), -np.sin(th)]

    def shoot(M0, dense=False):
        return solve_ivp(rhs, (0.0, L), [0.0, M0, 0.0, 0.0], method="RK45", rtol=rtol, atol=1e-12 * max(M_max, 1e-300),
                         dense_output=dense)

    M0 = brentq(lambda m: shoot(m).y[1, -1], 0.0, M_max, xtol=1e-14 * M_max, rtol=1e-13)
    sol = shoot(M0, dense=True)
    s = np.linspace(0.0, L, n_nodes)
    th, M, x, z = sol.sol(s)
    return {"s": s, "x": x, "z": z, "theta": th, "kappa": kappa_of(M), "M": M}


def moment_curvature_from_midline(x, z, w: float, smoothing: float = 0.0, n_eval: int = 200) -> dict:
    """Image-based evaluation (the fibre-placement paper, section 3.3): moment and curvature along a deflected midline.

    x, z: midline points from the clamp (x[0], z[0]) to the free tip, in mm (z downwards
    negative), as an image gives them. The midline is parametrised by its arc length s;
    x(s), z(s) are cubic splines (``smoothing`` > 0: smoothing splines for noisy images),
    theta = atan2(-z', x'), kappa = dtheta/ds, M(s) = w int_s^L (x(s') - x(s)) ds'.
    Returns s, kappa (1/mm), M (N mm/mm) and the secant stiffness M/kappa (N mm).
    """
    from scipy.interpolate import CubicSpline, UnivariateSpline

    x, z = np.asarray(x, float), np.asarray(z, float)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(z)))])
    if smoothing > 0:
        sx, sz = UnivariateSpline(s, x, k=5, s=smoothing), UnivariateSpline(s, z, k=5, s=smoothing)
    else:
        sx, sz = CubicSpline(s, x), CubicSpline(s, z)
    se = np.linspace(0.0, s[-1], n_eval)
    dx, dz = sx(se, 1), sz(se, 1)
    ddx, ddz = sx(se, 2), sz(se, 2)
    kappa = (-dx * ddz + dz * ddx) / np.maximum(dx * dx + dz * dz, 1e-300) ** 1.5
    xe = sx(se)
    # M(s) = w int_s^L x ds' - w x(s) (L - s): cumulative integrals from the tip
    seg = 0.5 * (xe[1:] + xe[:-1]) * np.diff(se)
    int_x = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
    M = w * (int_x - xe * (se[-1] - se))
    with np.errstate(divide="ignore", invalid="ignore"):
        secant = np.where(np.abs(kappa) > 0, M / kappa, np.nan)
    return {"s": se, "kappa": kappa, "M": M, "secant_stiffness": secant}


def image_based_stiffness(x, z, w: float, interval=(0.1, 0.6), smoothing: float = 0.0) -> float:
    """Mean M/kappa (N mm) over a fraction ``interval`` of the arc length (clamp = 0, tip = 1).

    The fibre-placement paper computes the bending stiffness "at a defined interval according to the
    Euler-Bernoulli beam theory and averaged"; near the tip kappa -> 0 and the ratio is
    ill-conditioned, near the clamp the image resolution limits it, hence the interval.
    """
    mc = moment_curvature_from_midline(x, z, w, smoothing=smoothing)
    f = mc["s"] / mc["s"][-1]
    sel = (f >= interval[0]) & (f <= interval[1])
    return float(np.mean(mc["secant_stiffness"][sel]))


# ----------------------------------------------------------------------------- the FE test
@dataclass
class CantileverResult:
    length_mm: float
    width_mm: float
    weight_N_mm2: float
    load_fraction: np.ndarray
    tip_deflection_mm: np.ndarray      # downward positive
    chord_angle_deg: np.ndarray
    midline_ref_x: np.ndarray          # reference stations
    midline_x: np.ndarray              # deformed midline at full load (mm)
    midline_z: np.ndarray
    width_spread_mm: float             # largest difference of z across the width (twist check)
    peirce_bending_length_mm: float
    peirce_flexural_rigidity_Nmm: float
    image_based_stiffness_Nmm: float
    bending_energy_mJ: float
    stats: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}


class CantileverTest:
    """Cantilever of a ply under its own weight, solved by the forming engine.

    Args:
        material: ply material with a ``bending`` law (linear or ``bending_laws.NonlinearBending``).
        length_mm: overhang L; width_mm: strip width b.
        areal_weight_g_m2: areal weight (g/m^2) -> w = m_A g.
        element_size_mm: cell size of the structured 'right'-diagonal mesh.
        fibre_angles_deg: fibre directions (0 along the strip by default).
        increments: gravity ramp increments (load fractions 1/n ... 1).
        petsc_options: default full Newton steps ('basic' line search): from the flat state
            the backtracking line search stalls on the membrane terms (measured), while
            gravity increments keep full steps inside Newton's basin; failures cut back.
    """

    def __init__(self, material, length_mm: float, width_mm: float, areal_weight_g_m2: float,
                 thickness_mm: float = 1.0, element_size_mm: float = 5.0, fibre_angles_deg=(0.0, 90.0),
                 gravity_mm_s2: float = STANDARD_GRAVITY_MM_S2, increments: int = 10, comm=MPI.COMM_WORLD,
                 petsc_options: dict | None = None, mesh=None):
        from drape_fenicsx.meshes.blank import BOUNDARY_TAGS, structured_rectangle

        if getattr(material, "bending", None) is None:
            raise ValueError("the cantilever test needs a material with a bending law")
        self.material = material
        self.L, self.b = float(length_mm), float(width_mm)
        self.areal_weight = float(areal_weight_g_m2)
        self.thickness = float(thickness_mm)
        self.fibre_angles = tuple(fibre_angles_deg)
        self.g = float(gravity_mm_s2)
        self.increments = int(increments)
        self.comm = comm
        self.petsc_options = {"snes_linesearch_type": "basic", "snes_max_it": 40}
        self.petsc_options.update(petsc_options or {})
        if mesh is None:
            nx = max(2, int(round(self.L / element_size_mm)))
            ny = max(1, int(round(self.b / element_size_mm)))
            mesh = structured_rectangle(comm, self.L, self.b, nx, ny, center=(0.5 * self.L, 0.5 * self.b))
        self.mesh, self.facet_tags = mesh
        self.clamp_tag = BOUNDARY_TAGS["left"]
        self.w = weight_per_area(self.areal_weight, self.g)

    def run(self) -> CantileverResult:
        from drape_fenicsx.model import DirichletCondition, FormingModel
        from drape_fenicsx.ply import Ply
        from drape_fenicsx.solver import FormingSolver

        t_start = time.perf_counter()
        L, comm = self.L, self.comm
        ply = Ply(self.mesh, self.material, self.thickness, self.fibre_angles, areal_weight_g_m2=self.areal_weight,
                  facet_tags=self.facet_tags, name="cantilever_strip")
        clamp = DirichletCondition(lambda x: np.abs(x[0]) < 1e-9 * L, (0, 1, 2), name="clamp")
        model = FormingModel(ply, [], gravity=(0.0, 0.0, -self.g), dirichlet=[clamp], damping=0.0,
                             clamp_tag=self.clamp_tag)
        solver = FormingSolver(model, self.petsc_options)
        fractions = np.linspace(1.0 / self.increments, 1.0, self.increments)
        tips, chords = [], []

        def ramp(t):
            model.gravity.value[:] = (0.0, 0.0, -self.g * t)

        def midline():
            X, u = owned_nodes(ply)
            rows = allgather_rows(comm, np.column_stack([X[:, 0], X[:, 1], X[:, 0] + u[:, 0], u[:, 2]]))
            xs = np.unique(np.round(rows[:, 0], 9))
            key = np.round(rows[:, 0], 9)
            xd = np.array([rows[key == v, 2].mean() for v in xs])
            zd = np.array([rows[key == v, 3].mean() for v in xs])
            spread = max(float(np.ptp(rows[key == v, 3])) for v in xs)
            return xs, xd, zd, spread

        def record(t):
            _, xd, zd, _ = midline()
            tips.append(-zd[-1])
            chords.append(math.degrees(math.atan2(-zd[-1], xd[-1])))

        try:
            stats = march(model, solver, fractions, record, before_solve=ramp)
            xs, xd, zd, spread = midline()
            energy = model.bending.energy(comm) if model.bending is not None else 0.0
        finally:
            solver.destroy()
        theta = math.radians(chords[-1])
        c = peirce_bending_length(L, theta) if 0 < theta < math.pi / 2 else float("nan")
        return CantileverResult(
            length_mm=L, width_mm=self.b, weight_N_mm2=self.w, load_fraction=fractions,
            tip_deflection_mm=np.array(tips), chord_angle_deg=np.array(chords),
            midline_ref_x=xs, midline_x=xd, midline_z=zd, width_spread_mm=spread,
            peirce_bending_length_mm=c, peirce_flexural_rigidity_Nmm=self.w * c**3,
            image_based_stiffness_Nmm=image_based_stiffness(xd, zd, self.w),
            bending_energy_mJ=energy,
            stats={"increments": stats.increments, "newton_iterations": stats.newton_iterations,
                   "cutbacks": stats.cutbacks, "wall_time_s": time.perf_counter() - t_start,
                   "dofs": int(3 * ply.V.dofmap.index_map.size_global)})
