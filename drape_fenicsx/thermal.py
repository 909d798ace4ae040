"""Temperature fields of the plies: uniform, analytic, from a file, or from a preheating solve.

Temperature-dependent laws read ``ply.temperature`` (deg C): a ``fem.Constant`` (uniform,
the default 20 C) or a P1 ``fem.Function`` on the ply's reference mesh, evaluated locally
at the quadrature points (the vertex rule of contact: at the nodes). Set it *before*
building the ``FormingModel`` (the forms capture the object):

    set_temperature(ply, 160.0)                                  # uniform
    set_temperature(ply, centre_to_edge(ply, 375.0, 320.0))      # analytic gradient
    set_temperature(ply, from_csv(ply, "blank_T.csv"))           # measured x, y, T
    heat = Preheat(ply.mesh, layers=7, layer_thickness_mm=0.31); heat.run(phases, dt_s=0.5)
    set_temperature(ply, heat.layer(3))                          # a ply of the stack

As in the thermoforming paper ("the forming process is fast enough to consider the temperature field
constant in a given point during forming"), the field is held fixed during forming and
moves with the material (it lives on the reference mesh).

Preheating (the thermoforming paper sec. 4: "conduction and convection effects", 320-375 C across a
7-ply carbon/PEEK stack, gradients through the thickness and from the centre to the edges):
``Preheat`` solves transient conduction in a stack of n layers on the 2D reference mesh.
Each layer i (thickness t_i) carries its own P1 temperature T_i(x, y, t):

    rho c t_i dT_i/dt = div(k_p t_i grad T_i) + sum_j G_ij (T_j - T_i)
                        + [i top]    (h_top^eff (T_top - T_i) + q_top)
                        + [i bottom] (h_bot^eff (T_bot - T_i) + q_bot)
    edges:  -k_p t_i grad T_i . n = h_edge t_i (T_i - T_edge)

with the through-thickness conductance between neighbours G_ij = 1/(t_i/(2 k_z) + t_j/(2 k_z))
and surface coefficients in series with half a layer, h^eff = 1/(1/h + t_i/(2 k_z)).
q are absorbed heat fluxes (IR emitters, hot plates), constants or functions of (x, y).
Time integration: theta-scheme (theta = 1/2 Crank-Nicolson, 1 backward Euler) with the
capacity and exchange terms on the vertex rule (lumped: no over/undershoot at sharp
fronts) and conduction with one point per cell (exact for P1).

Units: mm, s, N; temperatures deg C; inputs in the usual SI heat units, converted:
k in W/(m K) (= N/(s K), unchanged), h in W/(m^2 K) (x 1e-3 -> N/(mm s K)), q in W/m^2
(x 1e-3 -> N/(mm s)), rho in kg/m^3 and c in J/(kg K) (rho c x 1e-6 -> N/(mm^2 K)).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from drape_fenicsx.forms.quadrature import dx_membrane, dx_vertex

W_M2K = 1e-3  # W/(m^2 K) -> N/(mm s K)
W_M2 = 1e-3  # W/m^2 -> N/(mm s)
J_M3K = 1e-6  # J/(m^3 K) -> N/(mm^2 K)


# ----------------------------------------------------------------------------- fields on a ply
def temperature_space(mesh):
    return fem.functionspace(mesh, ("Lagrange", 1))


def set_temperature(ply, value):
    """Make ``value`` the ply's temperature (deg C) - call before building the model.

    value: a number (uniform Constant), a P1 Function on the ply mesh, or a callable
    f(x, y) -> T on reference coordinates (interpolated to P1).
    """
    if isinstance(value, (int, float)):
        ply.temperature = fem.Constant(ply.mesh, float(value))
    elif isinstance(value, fem.Function):
        if value.function_space.mesh is not ply.mesh:
            raise ValueError("the temperature Function must live on the ply's mesh")
        value.name = "temperature_C"
        ply.temperature = value
    elif callable(value):
        ply.temperature = analytic(ply, value)
    else:
        raise TypeError("temperature: a number, a P1 Function or a callable f(x, y)")
    return ply.temperature


def analytic(ply, f) -> fem.Function:
    """P1 temperature from f(x, y) (numpy arrays of reference coordinates, mm)."""
    T = fem.Function(temperature_space(ply.mesh), name="temperature_C")
    T.interpolate(lambda X: np.asarray(f(X[0], X[1]), dtype=float) + 0.0 * X[0])
    return T


def _bbox(mesh):
    x = mesh.geometry.x
    comm = mesh.comm
    lo = np.array([comm.allreduce(x[:, i].min(initial=np.inf), op=MPI.MIN) for i in range(2)])
    hi = np.array([comm.allreduce(x[:, i].max(initial=-np.inf), op=MPI.MAX) for i in range(2)])
    return lo, hi


def centre_to_edge(ply, centre_C: float, edge_C: float, centre=None, exponent: float = 2.0) -> fem.Function:
    """Centre-to-edge gradient on a rectangular blank:

        T = T_c + (T_e - T_c) s^k,   s = max(|x - x_c| / a, |y - y_c| / b)

    with (a, b) the half sizes of the blank's bounding box (s = 0 at the centre, 1 on the
    edges) and k = ``exponent`` (2: parabolic, like a plate losing heat at its edges).
    """
    lo, hi = _bbox(ply.mesh)
    c = 0.5 * (lo + hi) if centre is None else np.asarray(centre, float)
    half = 0.5 * (hi - lo)

    def f(x, y):
        s = np.maximum(np.abs(x - c[0]) / half[0], np.abs(y - c[1]) / half[1])
        return centre_C + (edge_C - centre_C) * np.clip(s, 0.0, 1.0) ** exponent

    return analytic(ply, f)


def read_csv_points(path) -> np.ndarray:
    """Rows x_mm, y_mm, T_C from a CSV file (a header line is optional; UTF-8, a byte-order mark
    is skipped). ``ValueError`` naming the line for anything else: too few columns, text, NaN or
    infinite values, temperatures below absolute zero, fewer than 3 points or all on one line."""
    import io

    from drape_fenicsx.case.base import read_text

    text = read_text(path, "temperature.file", "a UTF-8 CSV of x_mm, y_mm, T_C")
    rows = []
    try:
        reader = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as err:
        raise ValueError(f"{path}: not a CSV file ({err})") from None
    for k, row in enumerate(reader):
        if not row or not "".join(row).strip() or row[0].strip().startswith("#"):
            continue
        try:
            vals = [float(v) for v in row[:3]]
            if len(vals) < 3:
                raise ValueError
        except ValueError:
            if not rows and k == next(i for i, r in enumerate(reader) if r and "".join(r).strip()):
                continue  # the header line
            raise ValueError(f"{path}: line {k + 1}: expected three numbers x_mm, y_mm, T_C "
                             f"(got {','.join(row)[:60]!r})") from None
        if not all(np.isfinite(vals)):
            raise ValueError(f"{path}: line {k + 1}: values must be finite numbers (got {','.join(row)[:60]!r})")
        if vals[2] < -273.15 or vals[2] > 1000:
            raise ValueError(f"{path}: line {k + 1}: temperature {vals[2]:g} deg C outside -273.15 .. 1000")
        rows.append(vals)
    pts = np.asarray(rows, dtype=float)
    if pts.ndim != 2 or pts.shape[0] < 3 or pts.shape[1] != 3:
        raise ValueError(f"{path}: need at least 3 rows of x_mm, y_mm, T_C")
    xy = pts[:, :2] - pts[:, :2].mean(axis=0)
    if np.linalg.matrix_rank(xy, tol=1e-9 * max(1.0, np.abs(xy).max())) < 2:
        raise ValueError(f"{path}: the points lie on one line (or one point): no field to interpolate")
    return pts


def from_points(ply, points: np.ndarray) -> fem.Function:
    """P1 temperature interpolated from scattered (x, y, T) points.

    Linear (Delaunay) interpolation inside the points' convex hull, nearest point outside
    it (a measured field rarely reaches exactly to the blank's edge).
    """
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

    pts = np.asarray(points, float)
    lin = LinearNDInterpolator(pts[:, :2], pts[:, 2])
    near = NearestNDInterpolator(pts[:, :2], pts[:, 2])

    def f(x, y):
        xy = np.column_stack([x, y])
        v = lin(xy)
        bad = ~np.isfinite(v)
        if bad.any():
            v[bad] = near(xy[bad])
        return v

    return analytic(ply, f)


def from_csv(ply, path) -> fem.Function:
    """P1 temperature from a CSV file of x_mm, y_mm, T_C on the (reference) blank."""
    return from_points(ply, read_csv_points(path))


def field_range(T) -> tuple[float, float]:
    """(min, max) of a temperature Constant or Function, over all ranks."""
    if not hasattr(T, "x"):
        v = float(T.value)
        return v, v
    comm = T.function_space.mesh.comm
    n = T.function_space.dofmap.index_map.size_local
    a = T.x.array[:n]
    return (comm.allreduce(float(a.min(initial=np.inf)), op=MPI.MIN),
            comm.allreduce(float(a.max(initial=-np.inf)), op=MPI.MAX))


# ----------------------------------------------------------------------------- preheating
@dataclass
class HeatingPhase:
    """Boundary conditions of one stage of preheating (oven, transfer ...), SI heat units.

    flux_*_W_m2: absorbed flux, a number or f(x, y) -> W/m^2 (e.g. an IR emitter's profile).
    """

    duration_s: float
    T_top_C: float = 20.0
    T_bottom_C: float = 20.0
    T_edge_C: float = 20.0
    h_top_W_m2K: float = 10.0
    h_bottom_W_m2K: float = 10.0
    h_edge_W_m2K: float = 10.0
    flux_top_W_m2: object = 0.0
    flux_bottom_W_m2: object = 0.0
    name: str = "phase"


class Preheat:
    """Transient conduction with convection in a stack of layers on a 2D mesh (see module doc).

    Args:
        mesh: 2D reference mesh of the blank (mm), e.g. ``ply.mesh``.
        layers: number of layers (plies) through the thickness; layer 0 is the bottom.
        layer_thickness_mm: one value or one per layer.
        k_inplane_W_mK, k_through_W_mK: conductivities in-plane / through the thickness.
        rho_kg_m3, c_J_kgK: density and specific heat.
        T_initial_C: initial temperature (number or f(x, y)).
        theta: 0.5 Crank-Nicolson, 1 backward Euler.
        lu_solver: LU package of the linear solves ("superlu_dist": identical results run to run
            on several ranks, see ``drape_fenicsx.solver.REPRODUCIBLE_LU``).
    Defaults: carbon/PEEK prepreg (k ~ 3.5 / 0.5 W/(m K), 1600 kg/m^3, 1100 J/(kg K)).
    """

    def __init__(self, mesh, layers: int = 1, layer_thickness_mm=0.31, *, k_inplane_W_mK: float = 3.5,
                 k_through_W_mK: float = 0.5, rho_kg_m3: float = 1600.0, c_J_kgK: float = 1100.0,
                 T_initial_C=20.0, theta: float = 0.5, jit_options=None, lu_solver: str = "mumps"):
        if layers < 1:
            raise ValueError("layers must be >= 1")
        if not 0.5 <= theta <= 1.0:
            raise ValueError("theta must be in [0.5, 1] (unconditionally stable range)")
        self.mesh, self.n, self.theta = mesh, int(layers), float(theta)
        self.lu_solver = lu_solver
        t = np.broadcast_to(np.asarray(layer_thickness_mm, float), (self.n,)).copy()
        if np.any(t <= 0):
            raise ValueError("layer thicknesses must be > 0 mm")
        self.t = t
        self.k_p, self.k_z = float(k_inplane_W_mK), float(k_through_W_mK)
        self.rho_c = rho_kg_m3 * c_J_kgK * J_M3K
        self.jit_options = jit_options
        # one P1 component per layer (a plain P1 space for one layer: no subsystems there)
        self.V = fem.functionspace(mesh, ("Lagrange", 1, (self.n,))) if self.n > 1 else temperature_space(mesh)
        self.T = fem.Function(self.V, name="temperature_C")
        self.T_n = fem.Function(self.V)
        self.Q = temperature_space(mesh)
        self._scalar = fem.Function(self.Q)
        if callable(T_initial_C):
            for i in range(self.n):
                self._set_layer(i, lambda X: np.asarray(T_initial_C(X[0], X[1]), float) + 0 * X[0])
        else:
            self.T.x.array[:] = float(T_initial_C)
        self.time = 0.0
        self.history = []

    # ------------------------------------------------------------------ layers
    def _set_layer(self, i, f):
        if self.n == 1:
            self.T.interpolate(f)
            return
        sub = fem.Function(self.Q)
        sub.interpolate(f)
        self.T.sub(i).interpolate(sub)

    def layer(self, i: int) -> fem.Function:
        """P1 temperature of layer i (0 = bottom), usable as ``ply.temperature``."""
        if not -self.n <= i < self.n:
            raise IndexError(f"layer {i} of {self.n}")
        if self.n == 1:
            out = fem.Function(self.Q)
            out.x.array[:] = self.T.x.array
        else:
            out = self.T.sub(i % self.n).collapse()
        out.name = "temperature_C"
        return out

    def range(self) -> tuple[float, float]:
        comm = self.mesh.comm
        n = self.V.dofmap.index_map.size_local * self.n
        a = self.T.x.array[:n]
        return (comm.allreduce(float(a.min()), op=MPI.MIN), comm.allreduce(float(a.max()), op=MPI.MAX))

    def layer_ranges(self) -> list[tuple[float, float]]:
        return [field_range(self.layer(i)) for i in range(self.n)]

    # ------------------------------------------------------------------ forms
    def _source(self, value):
        if callable(value):
            f = fem.Function(self.Q)
            f.interpolate(lambda X: np.asarray(value(X[0], X[1]), float) * W_M2 + 0 * X[0])
            return f
        return float(value) * W_M2

    def _operator(self, T, w, phase: HeatingPhase):
        """Conduction + exchange operator K(T, w) (bilinear in T) and the source F(w)."""
        mesh = self.mesh
        dx0, dxv = dx_membrane(mesh), dx_vertex(mesh)
        ds = ufl.ds(domain=mesh, metadata={"quadrature_rule": "vertex", "quadrature_degree": 1})
        comp = self._comp
        t, kz = self.t, self.k_z
        K, F = 0, 0
        for i in range(self.n):
            Ti, wi = comp(T, i), comp(w, i)
            K += self.k_p * t[i] * ufl.dot(ufl.grad(Ti), ufl.grad(wi)) * dx0
            he = phase.h_edge_W_m2K * W_M2K
            if he > 0:
                K += he * t[i] * Ti * wi * ds
                F += he * t[i] * phase.T_edge_C * wi * ds
            for j in (i - 1, i + 1):
                if 0 <= j < self.n:
                    G = 1.0 / (t[i] / (2 * kz) + t[j] / (2 * kz))
                    K += G * (Ti - comp(T, j)) * wi * dxv
            faces = []
            if i == self.n - 1:
                faces.append((phase.h_top_W_m2K, phase.T_top_C, phase.flux_top_W_m2))
            if i == 0:
                faces.append((phase.h_bottom_W_m2K, phase.T_bottom_C, phase.flux_bottom_W_m2))
            for h, T_env, q in faces:
                if h > 0:
                    h_eff = 1.0 / (1.0 / (h * W_M2K) + t[i] / (2 * kz))
                    K += h_eff * Ti * wi * dxv
                    F += h_eff * T_env * wi * dxv
                src = self._source(q)
                if not (isinstance(src, float) and src == 0.0):
                    F += src * wi * dxv
        return K, F

    def _capacity(self, T, w):
        dxv = dx_vertex(self.mesh)
        return sum(self.rho_c * self.t[i] * self._comp(T, i) * self._comp(w, i) * dxv for i in range(self.n))

    def _comp(self, f, i):
        return f if self.n == 1 else f[i]

    def _solver(self, A):
        from petsc4py import PETSc

        ksp = PETSc.KSP().create(self.mesh.comm)
        ksp.setOperators(A)
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType(self.lu_solver)
        return ksp

    # ------------------------------------------------------------------ solves
    def run(self, phases, dt_s: float, record_every: int = 1):
        """Integrate through the phases with time step dt_s (s). Returns the history rows."""
        from dolfinx.fem import petsc as fp

        Tt, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        th = self.theta
        for phase in phases:
            steps = max(1, int(round(phase.duration_s / dt_s)))
            dt = phase.duration_s / steps
            K, F = self._operator(Tt, w, phase)
            M = self._capacity(Tt, w)
            a = fem.form((1.0 / dt) * M + th * K, jit_options=self.jit_options)
            rhs_bilinear = (1.0 / dt) * M - (1.0 - th) * K
            rhs = ufl.action(rhs_bilinear, self.T_n)
            L = fem.form(rhs + F if isinstance(F, ufl.Form) else rhs, jit_options=self.jit_options)
            A = fp.assemble_matrix(a)
            A.assemble()
            ksp = self._solver(A)
            b = fp.create_vector(self.V)
            for k in range(steps):
                self.T_n.x.array[:] = self.T.x.array
                with b.localForm() as loc:
                    loc.set(0.0)
                fp.assemble_vector(b, L)
                b.ghostUpdate(addv=_add(), mode=_rev())
                ksp.solve(b, self.T.x.petsc_vec)
                self.T.x.scatter_forward()
                self.time += dt
                if (k + 1) % record_every == 0 or k == steps - 1:
                    lo, hi = self.range()
                    self.history.append({"time_s": self.time, "phase": phase.name, "T_min_C": lo, "T_max_C": hi})
            ksp.destroy()
            A.destroy()
            b.destroy()
        return self.history

    def steady(self, phase: HeatingPhase):
        """Solve the steady state K T = F of one phase (checks, long holds)."""
        from dolfinx.fem import petsc as fp

        Tt, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        K, F = self._operator(Tt, w, phase)
        if not isinstance(F, ufl.Form):
            raise ValueError("steady state without any heat exchange or source is undefined")
        A = fp.assemble_matrix(fem.form(K, jit_options=self.jit_options))
        A.assemble()
        b = fp.assemble_vector(fem.form(F, jit_options=self.jit_options))
        b.ghostUpdate(addv=_add(), mode=_rev())
        ksp = self._solver(A)
        ksp.solve(b, self.T.x.petsc_vec)
        self.T.x.scatter_forward()
        ksp.destroy()
        A.destroy()
        b.destroy()
        return self.T


def ir_heating_and_transfer_phases(half_size_mm: float, heating_s: float = 90.0, transfer_s: float = 8.0,
                        peak_flux_W_m2: float = 1.0e4, flux_drop: float = 0.1, centre=(0.0, 0.0)):
    """An illustrative preheating of a carbon/PEEK stack (the thermoforming paper sec. 4 gives no inputs).

    IR heating from both sides with an emitter profile q = q0 (1 - drop * s^2) (s: normalised
    distance to the centre, 1 on the edge, as ``centre_to_edge``), free convection (10
    W/(m^2 K)); then a transfer to the press in air (15 W/(m^2 K) on all faces), which
    cools the surfaces and the edges first. Every number is a placeholder of the right order.
    """
    a = float(half_size_mm)

    def profile(x, y):
        s = np.maximum(np.abs(x - centre[0]), np.abs(y - centre[1])) / a
        return peak_flux_W_m2 * (1.0 - flux_drop * np.clip(s, 0, 1) ** 2)

    return [HeatingPhase(heating_s, h_top_W_m2K=10.0, h_bottom_W_m2K=10.0, h_edge_W_m2K=10.0,
                         flux_top_W_m2=profile, flux_bottom_W_m2=profile, name="IR heating"),
            HeatingPhase(transfer_s, h_top_W_m2K=15.0, h_bottom_W_m2K=15.0, h_edge_W_m2K=15.0, name="transfer")]


def _add():
    from petsc4py import PETSc

    return PETSc.InsertMode.ADD


def _rev():
    from petsc4py import PETSc

    return PETSc.ScatterMode.REVERSE
