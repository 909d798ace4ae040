"""Virtual friction tests: the pull-through bench of the fibre-placement paper sec. 3 simulated with the
contact code of the forming model.

The fibre-placement paper (Fig. 1) measures friction on a bench where temperature, contact pressure,
speed and fibre orientation are set independently:

* tool-ply (sec. 3.1): one tow (12 mm wide) is pulled between two heated guides loaded by
  weights; mu(T, v) = F_pull / (2 F_normal), eq. (1);
* ply-ply (sec. 3.2): the middle ply of a three-ply specimen is pulled through the two
  outer plies, which are clamped in a frame; tau(p, T, v) = F_pull / (2 A), eq. (2).

The virtual rig (``PullThroughRig``) is a ``FormingModel`` of one strip (length L, width
W, thickness t, P1 membrane on a structured mesh, no bending) between two rigid plates:

* lower plate: the plane z = 0, fixed; upper plate: the plane z = t, force-controlled
  along -z (``Tool(control="force")``) with the normal force F_N = p L W - the weights of
  the bench. Both plates carry the interface law under test; the plates cover the whole
  strip, so the contact area A = L W stays constant, as on the bench, where the strip is
  longer than the guides;
* the strip end x = L is pulled by a Dirichlet displacement u_x = x_0 + v (t - t_0)
  (u_y = 0) at a constant speed v, in increments of ``slip_per_step_mm`` (dt = slip/v,
  physical time, so rate-dependent laws see v); successive points continue the pull;
* ply-ply: the clamped outer plies are modelled as the two rigid plates carrying the
  ply-ply law - they are clamped, so they do not move or deform; their fibre direction
  enters the law through ``OrientationDependent`` (a constant relative angle, or the
  current fibre of the middle ply against ``other_fibre_angle_deg``).

The pull force is the Dirichlet reaction minus the (tiny, numerical) nodal damping;
steady sliding is reached after the first increment (the strip's elastic stretch is then
constant and every node slides at v), and the last of ``steps`` increments is measured:
tau = F_pull / (2 A), mu = F_pull / (2 F_N). ``RigPoint.tau_law`` is the law's closed
form at the same (p, v, T), ``rel_error`` the relative difference.

``normal_rig`` checks normal laws (adhesion, tack, damping): the strip is moved through a
prescribed gap history against one plate and the normal traction p = -R_z / A is compared
with the law's closed form.

Units: mm, N, s, MPa, deg C.
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from mpi4py import MPI

from drape_fenicsx.tables import Table1D


@dataclass
class RigPoint:
    """One steady-sliding measurement of the virtual rig."""

    interface: str
    pressure_MPa: float
    speed_mm_s: float
    temperature_C: float
    normal_force_N: float
    pull_force_N: float
    tau_MPa: float  # F_pull / (2 A), the fibre-placement paper eq. (2)
    mu: float  # F_pull / (2 F_N), the fibre-placement paper eq. (1)
    tau_law_MPa: float
    rel_error: float
    contact_pressure_MPa: float  # measured: lower-plate normal force / A
    friction_force_tools_N: float  # - sum of the tools' tangential forces (cross-check)
    newton_iterations: list = field(default_factory=list)

    @property
    def mu_law(self) -> float:
        return self.tau_law_MPa / self.pressure_MPa


def _strip_material(stiffness, transverse):
    from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric

    # stiff in-plane (fibres and shear): the stretch F/(K W) ~ 1e-5 stays far below the slip per
    # step and the contact area stays L x W, also for +-45 strips that would otherwise trellis
    return WovenFabric((FibreTension(stiffness), FibreTension(transverse)), ShearLaw((0.01 * stiffness,)))


class PullThroughRig:
    """Virtual pull-through bench (see the module docstring).

    Args:
        law: interface law on both plates (``forms/interface_laws.py`` or ``Coulomb``).
        interface: "tool-ply" (tow between heated guides) or "ply-ply" (middle ply between
            clamped outer plies); only labels and defaults differ.
        length_mm, width_mm, thickness_mm: strip (= contact area L x W).
        cells: mesh cells along x and y.
        fibre_angles_deg: strip fibre families (deg from the pull direction x).
        stiffness_N_mm: tension stiffness of fibre family 1 (family 2 gets
            ``transverse_ratio`` of it).
        other_fibre_angle_deg: fibre angle of the outer plies (ply-ply). With an
            ``OrientationDependent`` law the rig then evaluates the angle from the current
            direction of the strip's first fibre family against it; the law's constant
            ``relative_angle_deg`` stays the reference of the closed-form comparison.
        slip_per_step_mm: slip per increment (sets dt = slip / v); must be >> eps.
        steps: increments per measurement point (the last one is measured; the first ones
            are the transient from rest or from the previous point).
        friction_regularisation_mm: eps of the model's friction regularisation.
        comm: MPI communicator; default COMM_SELF - the rig is tiny, so under mpirun every
            rank runs its own copy (and a partition where the pulled nodes sit on one rank
            only would need collective Dirichlet row operations in the solver).
    """

    def __init__(self, law, *, interface: str = "tool-ply", length_mm: float = 40.0, width_mm: float = 12.0,
                 thickness_mm: float = 0.3, cells=(8, 2), fibre_angles_deg=(0.0, 90.0),
                 stiffness_N_mm: float = 1.0e4, transverse_ratio: float | None = None,
                 other_fibre_angle_deg: float | None = None, slip_per_step_mm: float = 0.1, steps: int = 3,
                 friction_regularisation_mm: float = 1e-4, damping: float = 1e-8, penalty: float | None = None,
                 comm=MPI.COMM_SELF, jit_options=None):
        from drape_fenicsx.meshes.blank import structured_rectangle
        from drape_fenicsx.model import DirichletCondition, FormingModel
        from drape_fenicsx.ply import Ply
        from drape_fenicsx.solver import FormingSolver
        from drape_fenicsx.tools import Plane, Tool

        if interface not in ("tool-ply", "ply-ply"):
            raise ValueError("interface must be 'tool-ply' or 'ply-ply'")
        if slip_per_step_mm < 20 * friction_regularisation_mm:
            raise ValueError("slip_per_step_mm must be >> friction_regularisation_mm (>= 20 x)")
        self.interface = interface
        self.L, self.W, self.t = float(length_mm), float(width_mm), float(thickness_mm)
        self.area = self.L * self.W
        self.slip_per_step = float(slip_per_step_mm)
        self.steps = int(steps)
        self.eps = float(friction_regularisation_mm)
        if transverse_ratio is None:  # a UD tow has no transverse stiffness; a woven ply has two families
            transverse_ratio = 0.01 if interface == "tool-ply" else 1.0
        msh, _ = structured_rectangle(comm, self.L, self.W, int(cells[0]), int(cells[1]),
                                      center=(self.L / 2, self.W / 2))
        self.ply = Ply(msh, _strip_material(stiffness_N_mm, transverse_ratio * stiffness_N_mm), self.t,
                       fibre_angles_deg, z0=0.5 * self.t, name="strip")
        from drape_fenicsx.forms.interface_laws import OrientationDependent

        self.reference_law = law  # closed form of the comparison (constant relative angle)
        if isinstance(law, OrientationDependent) and other_fibre_angle_deg is not None and law.ply_fibre is None:
            a = math.radians(other_fibre_angle_deg)
            law = replace(law, ply_fibre=self.ply.kin.fibre_direction[0], other_fibre=(math.cos(a), math.sin(a), 0.0))
        self.law = law
        # pulled-end displacement x0 + v (t - t0): continuous when a new point changes v
        self._speed, self._x0, self._t0 = 1.0, 0.0, 0.0
        self._started = False
        self.lower = Tool("lower", Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), direction=(0.0, 0.0, 1.0),
                          control="fixed", interface=law, penalty=penalty)
        self.upper = Tool("upper", Plane((0.0, 0.0, self.t), (0.0, 0.0, -1.0)), direction=(0.0, 0.0, -1.0),
                          control="force", force=Table1D((0.0, 1e12), (1.0, 1.0)), interface=law, penalty=penalty,
                          max_travel=100.0 * self.t)  # generous: Newton trial points may overshoot
        L = self.L
        pull = DirichletCondition(lambda x: np.isclose(x[0], L), (0, 1),
                                  lambda t: (self._x0 + self._speed * (t - self._t0), 0.0), name="pull")
        self.model = FormingModel(self.ply, [self.lower, self.upper], dirichlet=[pull], damping=damping,
                                  friction_regularisation=self.eps, bending=False, jit_options=jit_options)
        self.solver = FormingSolver(self.model)
        self.comm = comm
        self.on_accept = []  # callables f(rig) after every accepted increment (e.g. rates.SlipRateMonitor)

    def _shape_predictor(self, speed_ratio: float, dt: float):
        """Start Newton from sliding: the model's predictor, in-plane and at the new speed.

        Regularised friction is nearly a step at zero slip, so Newton needs an initial guess
        that already slides: the model's predictor (last velocity x dt), rescaled when a new
        point changes the speed, or, for the very first increment, a rigid translation with
        the pulled end (the steady state up to the small elastic stretch). The out-of-plane
        part is dropped: an extrapolated z-motion after a pressure change can lift the strip
        off the lower plate, leaving no z stiffness.
        """
        u = self.ply.u.x.array.reshape(-1, 3)
        u0 = self.ply.u_prev.x.array.reshape(-1, 3)  # start of the increment (FormingModel.set_increment)
        if not self._started:
            u[:, 0] = u0[:, 0] + self._speed * dt
            self._started = True
        else:
            u[:, :2] = u0[:, :2] + speed_ratio * (u[:, :2] - u0[:, :2])
        u[:, 2] = u0[:, 2]

    def _why(self) -> str:
        dom = self.solver.last_domain_error
        return f"; {dom}" if dom else ""

    def _set_temperature(self, T):
        temp = self.ply.temperature
        if hasattr(temp, "x"):
            temp.x.array[:] = T
        else:
            temp.value = T

    def run(self, pressure_MPa: float, speed_mm_s: float, temperature_C: float = 20.0, on_step=None) -> RigPoint:
        """Pull at ``speed_mm_s`` under the contact pressure ``pressure_MPa`` at ``temperature_C``.

        on_step(rig): called after every converged increment, before it is accepted.
        """
        if pressure_MPa <= 0 or speed_mm_s <= 0:
            raise ValueError("pressure and speed must be > 0")
        m, solver = self.model, self.solver
        # each point continues the pull of the previous one (public stepping API only): the
        # first increments at the new (p, v, T) are the transient, the last one is steady
        self._x0 += self._speed * (m.time - self._t0)
        self._t0 = m.time
        speed_ratio = float(speed_mm_s) / self._speed
        self._speed = float(speed_mm_s)
        FN = float(pressure_MPa) * self.area
        self.upper.force = Table1D((0.0, 1e12), (FN, FN))
        self._set_temperature(float(temperature_C))
        dt = self.slip_per_step / self._speed
        its_list = []
        for k in range(1, self.steps + 1):
            m.set_increment(self._t0 + k * dt, dt)
            self._shape_predictor(speed_ratio if k == 1 else 1.0, dt)
            ok, its, reason = solver.solve()
            if not ok:
                raise RuntimeError(f"rig: Newton failed (reason {reason}{self._why()}) at p={pressure_MPa} MPa, "
                                   f"v={speed_mm_s} mm/s, T={temperature_C} C, increment {k}")
            its_list.append(int(its))
            if k == self.steps:
                reaction = solver.reaction(0)
                damping = m.damping_force()
                forces = [tt.force() for tt in m.tool_terms]
            if on_step is not None:
                on_step(self)
            m.accept()
            for observer in self.on_accept:
                observer(self)
        F_pull = float(reaction[0] - damping[0])
        tau = F_pull / (2.0 * self.area)
        tau_law = float(self.reference_law.analytic_stress(pressure_MPa, speed_mm_s, temperature_C))
        return RigPoint(self.interface, float(pressure_MPa), float(speed_mm_s), float(temperature_C), FN, F_pull,
                        tau, F_pull / (2.0 * FN), tau_law, (tau - tau_law) / tau_law if tau_law != 0 else math.nan,
                        float(forces[0][2]) / self.area, -float(forces[0][0] + forces[1][0]), its_list)

    def sweep(self, pressures_MPa, speeds_mm_s, temperatures_C=(20.0,)) -> list[RigPoint]:
        """tau and mu over the grid of pressures x speeds x temperatures."""
        return [self.run(p, v, T) for T in temperatures_C for p in pressures_MPa for v in speeds_mm_s]

    def destroy(self):
        self.solver.destroy()


def write_csv(points: list[RigPoint], path) -> Path:
    """Write rig points (tau and mu vs v, p, T, with the law's value) to CSV."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [asdict(p) | {"mu_law": p.mu_law} for p in points]
    for r in rows:
        r["newton_iterations"] = " ".join(str(i) for i in r["newton_iterations"])
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


# ----------------------------------------------------------------------------- normal rig
@dataclass
class NormalPoint:
    gap_mm: float
    gap_rate_mm_s: float
    traction_MPa: float  # p > 0 compression, < 0 tension
    traction_law_MPa: float


def normal_rig(law, gaps_mm, *, dt: float = 0.1, size_mm=(10.0, 10.0), cells=(2, 2), thickness_mm: float = 0.3,
               penalty: float | None = None, comm=MPI.COMM_SELF) -> tuple[list[NormalPoint], float]:
    """Move a strip through the gap history ``gaps_mm`` (one value per increment dt) against
    a plate carrying ``law``; return the normal traction vs gap (and the penalty k_n used).

    Every node is prescribed (u = (0, 0, g)), so g_eff = g exactly and p = -R_z / A is the
    traction of the contact code; the gap rate is (g_k - g_{k-1}) / dt.
    """
    from drape_fenicsx.meshes.blank import structured_rectangle
    from drape_fenicsx.model import DirichletCondition, FormingModel
    from drape_fenicsx.ply import Ply
    from drape_fenicsx.solver import FormingSolver
    from drape_fenicsx.tools import Plane, Tool

    a, b = float(size_mm[0]), float(size_mm[1])
    t = float(thickness_mm)
    msh, _ = structured_rectangle(comm, a, b, int(cells[0]), int(cells[1]), center=(a / 2, b / 2))
    ply = Ply(msh, _strip_material(1e3, 1e3), t, (0.0, 90.0), z0=0.5 * t)
    gaps = [float(g) for g in gaps_mm]
    times = [dt * (k + 1) for k in range(len(gaps))]
    gap_at = Table1D(tuple([0.0] + times), tuple([0.0] + gaps))
    bc = DirichletCondition(lambda x: np.full(x.shape[1], True), (0, 1, 2), lambda s: (0.0, 0.0, float(gap_at(s))))
    plate = Tool("plate", Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), control="fixed", interface=law, penalty=penalty)
    model = FormingModel(ply, [plate], dirichlet=[bc], damping=0.0, bending=False)
    solver = FormingSolver(model)
    k_n = model.tool_terms[0].k_n
    out, g_prev = [], 0.0
    for tk, g in zip(times, gaps):
        model.set_increment(tk, dt)
        ok, its, reason = solver.solve()
        if not ok:
            raise RuntimeError(f"normal rig: solve failed at gap {g} mm (reason {reason})")
        p = -float(solver.reaction(0)[2]) / (a * b)
        rate = (g - g_prev) / dt
        out.append(NormalPoint(g, rate, p, float(law.normal_traction_np(g, rate, k_n=k_n))))
        model.accept()
        g_prev = g
    solver.destroy()
    return out, k_n
