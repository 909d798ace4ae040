"""The forming model of a blank on rigid tools: a list of residual terms, the Dirichlet
conditions, the increment and the outputs.

Incremental potential of the blank per step (per unit reference area):

    Pi = int W_membrane + [eta/(2dt)|E - E_n|^2] + [-m_A g.u] + [c/(2dt)|u - u_n|^2] + E_bending
    R  = dPi/du - sum_tools int (p n + t_friction) . v + [int p_load (g1 x g2) . v] + [R_ply-ply]

Each bracket is one term of ``model.terms`` (``drape_fenicsx.terms``): ``MembraneTerm``,
``GravityTerm``, ``DampingTerm``, ``InertiaTerm``, ``PseudoTimeTerm`` (``pseudo_time=True``),
``StageHoldTerm``, one ``ToolContact`` per tool, ``FollowerPressureTerm``, the ``BendingOperator``, ``PlyContact`` and the process add-ons
(``extras``). ``model.residual`` is the sum of the terms' UFL residuals (ply-ply contact is
assembled by the solver, outside UFL); every term owns its state and its increment hooks.

Contact penalty (N/mm^3), when not given: k_n = alpha * K_max / h^2, with K_max the
largest membrane (fibre) stiffness (N/mm), h the mean edge length (mm) and alpha = 0.1
by default. The contact stiffness of one node, k_n h^2, is then a fixed fraction of the
membrane stiffness: Newton stays well conditioned and, for the pressures of forming
(< 1 MPa), the penetration stays a small fraction of the thickness; every run reports
its maximum penetration / thickness so this can be checked.

Friction regularisation: a slip per increment eps (mm), or a slip rate v_eps (mm/s, eps = v_eps
dt). With a fixed eps the stick force tau |s|/eps of a node that slides at speed v is
tau v dt / eps: it fades when the step is cut back, so the friction changes with dt. With the
rate form, full friction above v_eps at every dt (a rate-dependent Coulomb law).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from drape_fenicsx.bending_operator import BendingOperator
from drape_fenicsx.forms import contact
from drape_fenicsx.terms import (DampingTerm, FollowerPressureTerm, GravityTerm, InertiaTerm, MembraneTerm,
                                 PseudoTimeTerm, StageHoldTerm, State, ToolContact)


@dataclass
class DirichletCondition:
    """Prescribed displacement of the selected nodes: value(t) per component.

    marker: callable x (3, N) -> bool on reference coordinates, or None with ``select``:
    callable ply -> local node indices (e.g. the nodes of one layer of a stack).
    """

    marker: object = None
    components: tuple = (0, 1, 2)
    value: object = None  # callable t -> sequence (one per component) or None for zero
    name: str = "bc"
    select: object = None
    # per-node values instead of ``value``: callable (t, X) -> (n, 3) displacements of the
    # selected nodes, X (n, 3) their reference positions (e.g. a frame rotating about a hinge)
    nodal_value: object = None


DEFAULT_JIT_OPTIONS = {"cffi_extra_compile_args": ["-O3", "-march=native", "-g0"]}


class FormingModel:
    """The terms of a forming run on ``ply`` (the blank: one ply or a stack) and ``tools``.

    Keywords: gravity (mm/s^2 vector, None: none), damping (N s/mm^3), friction_regularisation
    (mm) or friction_regularisation_rate (mm/s), penalty_factor (alpha of k_n), pressure
    (callable t -> MPa, a follower pressure on the blank), clamp_tag (facet tag of clamped
    edges for bending), dirichlet (``DirichletCondition`` s), bending (use the materials'
    bending laws), predictor (extrapolate the last velocity), ply_ply_law / ply_ply_friction
    (interfaces of a stack), friction_model ("regularised" | "return_mapping"), extras (process
    add-ons: terms with ``build(model)``), mass_scaling (inertia of the scaled areal mass).
    """

    def __init__(self, ply, tools, *, gravity=None, damping=1e-6, friction_regularisation=0.01,
                 penalty_factor=0.1, pressure=None, clamp_tag=None, dirichlet=(), bending=True,
                 predictor=True, ply_ply_law=None, ply_ply_friction=0.2, friction_model="regularised",
                 jit_options=None, extras=(), friction_regularisation_rate=None, mass_scaling=0.0,
                 pseudo_time=False):
        if friction_model not in ("return_mapping", "regularised"):
            raise ValueError("friction_model must be 'return_mapping' or 'regularised'")
        self.ply, self.tools = ply, list(tools)
        self.comm = ply.mesh.comm
        # generated kernels at -O3 for this CPU: membrane/contact Jacobians assemble ~1.5x faster
        self.jit_options = DEFAULT_JIT_OPTIONS if jit_options is None else jit_options
        jit = self.jit_options
        mesh, V = ply.mesh, ply.V
        self.V = V
        self.v, self.du = ufl.TestFunction(V), ufl.TrialFunction(V)
        self.time = 0.0
        self.t_new = 0.0
        self.dt = fem.Constant(mesh, 1.0)
        self.predictor = predictor
        self.velocity = None  # nodal velocity of the last accepted step (None before the first)
        self.u_accepted = None  # displacement of the last accepted state (None: the current one)
        self.h = ply.mean_edge_length()
        self.friction_regularisation = float(friction_regularisation)
        self.friction_regularisation_rate = (None if friction_regularisation_rate is None
                                             else float(friction_regularisation_rate))
        self.friction_eps = (self.friction_regularisation if self.friction_regularisation_rate is None
                             else self.friction_regularisation_rate * self.dt)
        self.friction_model = friction_model
        # plies of later sequential-forming stages are held flat and do not touch the tools
        staged = len(ply.layers) > 1

        v, dt = self.v, self.dt
        self.membrane = MembraneTerm(ply, v, dt, jit)
        terms = [self.membrane]
        self.gravity_term = GravityTerm(ply, gravity, v) if gravity is not None and ply.has_mass else None
        self.damping_term = DampingTerm(ply, damping, dt, v, jit) if damping > 0 else None
        self.inertia_term = (InertiaTerm(ply, mass_scaling, dt, v, lambda: self.velocity, jit)
                             if mass_scaling > 0 and ply.has_mass else None)
        # springs to the last pseudo-time state (zero stiffness unless a continuation to
        # equilibrium sets it: explicit/equilibrium.py)
        self.pseudo_time_term = PseudoTimeTerm(ply, v) if pseudo_time else None
        terms += [t for t in (self.gravity_term, self.damping_term, self.inertia_term, self.pseudo_time_term)
                  if t is not None]
        if staged:
            terms.append(StageHoldTerm(ply, self.auto_penalty(1.0), v))
        self.tool_terms = [ToolContact(t, ply, v, dt, k_n=t.penalty if t.penalty is not None
                                       else self.auto_penalty(penalty_factor), friction_eps=self.friction_eps,
                                       friction_model=friction_model, predictor=predictor,
                                       stage_activity=ply.activity if staged else None, jit_options=jit)
                           for t in self.tools]
        terms += self.tool_terms
        self.pressure_term = FollowerPressureTerm(ply, pressure, v) if pressure is not None else None
        if self.pressure_term is not None:
            terms.append(self.pressure_term)
        self.bending = None
        self.clamp_tag = clamp_tag  # (the explicit driver finds the clamped edges by it)
        bend_law, D = ply.bending_law_and_D()
        if bending and bend_law is not None:
            clamp_ds = None
            if clamp_tag is not None:
                clamp_ds = ufl.Measure("ds", domain=mesh, subdomain_data=ply.facet_tags,
                                       subdomain_id=clamp_tag, metadata={"quadrature_degree": 1})
            self.bending = BendingOperator(ply.kin, bend_law, D, clamp_ds, jit_options=jit)
            terms.append(self.bending)
        # ply-ply contact of a stack (assembled outside UFL, see drape_fenicsx/ply_contact.py)
        self.ply_contact = None
        if len(ply.layers) > 1:
            from drape_fenicsx.ply_contact import PlyContact

            law = ply_ply_law if ply_ply_law is not None else contact.Coulomb(ply_ply_friction)
            self.ply_contact = PlyContact(ply, law, self.auto_penalty(penalty_factor), self.friction_eps,
                                          self.dt, self.h, friction_model=friction_model, jit_options=jit)
            terms.append(self.ply_contact)
        # process add-ons (drape_fenicsx.processes): terms built on the model
        self.extras = list(extras)
        for ex in self.extras:
            ex.build(self)
        terms += self.extras
        names = [t.name for t in terms]
        for i, n in enumerate(names):
            if names.index(n) != i:
                raise ValueError(f"two terms of the model are named {n!r} (tool and add-on names must be unique)")
        self.terms = terms

        parts = [t.residual for t in terms if t.residual is not None]
        self.residual = sum(parts[1:], parts[0])
        self.jacobian = ufl.derivative(self.residual, ply.u, self.du)
        self.dirichlet = list(dirichlet)
        self._build_bcs()
        self._build_outputs()

    # ------------------------------------------------------------------ construction
    def term(self, name: str):
        """The term called ``name`` (``KeyError`` if there is none)."""
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"no term {name!r} (terms: {', '.join(t.name for t in self.terms)})")

    @property
    def gravity(self):
        """The gravity Constant (mm/s^2), or None without gravity."""
        return None if self.gravity_term is None else self.gravity_term.gravity

    @property
    def has_rate_terms(self) -> bool:
        return self.membrane.has_rate_terms

    def friction_eps_mm(self) -> float:
        """The friction regularisation width (mm) of the current increment."""
        if self.friction_regularisation_rate is None:
            return self.friction_regularisation
        return self.friction_regularisation_rate * float(self.dt.value)

    def auto_penalty(self, factor: float) -> float:
        K = self.ply.max_membrane_stiffness()
        return factor * K / self.h**2

    def _build_bcs(self):
        V = self.ply.V
        self.bcs = []
        self._bc_values = []
        self._bc_local_dofs = []  # dofs of each entry of _bc_values in its collapsed space
        for cond in self.dirichlet:
            if cond.select is not None:
                cond.nodes = np.asarray(cond.select(self.ply), dtype=np.int32)
            else:
                cond.nodes = np.flatnonzero(cond.marker(V.tabulate_dof_coordinates().T)).astype(np.int32)
            for j, comp in enumerate(cond.components):
                Vc, parent = V.sub(comp).collapse()
                parent = np.asarray(parent[0] if isinstance(parent, (list, tuple)) else parent)  # 0.11: [array]
                child = np.empty(V.dofmap.index_map_bs * (V.dofmap.index_map.size_local +
                                                         V.dofmap.index_map.num_ghosts), dtype=np.int32)
                child[parent] = np.arange(parent.size, dtype=np.int32)
                dofs_V = (3 * cond.nodes + comp).astype(np.int32)
                dofs = [dofs_V, child[dofs_V]]
                g = fem.Function(Vc)
                self.bcs.append(fem.dirichletbc(g, dofs, V.sub(comp)))
                self._bc_values.append((cond, j, g))
                self._bc_local_dofs.append(dofs[1])

    def _build_outputs(self):
        mesh = self.ply.mesh
        jit = self.jit_options
        DG0 = fem.functionspace(mesh, ("DG", 0))
        self.DG0 = DG0
        self.P1 = fem.functionspace(mesh, ("Lagrange", 1))
        self.shear_angle_deg = fem.Function(DG0, name="shear_angle_deg")
        kin = self.ply.kin
        self._shear_expr = None
        if kin.shear_angle is not None:
            self._shear_expr = fem.Expression(kin.shear_angle * 180.0 / math.pi,
                                              DG0.element.interpolation_points, jit_options=jit)
        self.contact_pressure = fem.Function(self.P1, name="contact_pressure_MPa")
        p_total = sum(tt.pressure for tt in self.tool_terms) if self.tool_terms else fem.Constant(mesh, 0.0)
        self._pressure_expr = fem.Expression(p_total, self.P1.element.interpolation_points, jit_options=jit)
        self._gap_exprs = [fem.Expression(tt.gap_expression, self.P1.element.interpolation_points, jit_options=jit)
                           for tt in self.tool_terms]

    # ------------------------------------------------------------------ stepping
    def set_active_layers(self, layers):
        """Sequential forming: only these plies of the stack take part from now on."""
        self.ply.set_active_layers(layers)

    def force_controlled(self):
        return [tt for tt in self.tool_terms if tt.force_controlled]

    def set_increment(self, t_new: float, dt: float):
        """Move tools / loads / BC values to time t_new (the step is t_new - dt -> t_new).

        ``ply.u_prev`` and each tool's ``s_prev`` hold the state at the start of the increment
        (the last accepted state) for the whole increment and after it is accepted, so rates,
        slips and friction forces of the last step can still be evaluated. The initial guess
        extrapolates the last converged velocity (a predictor): the blank moves smoothly with
        the punch, so Newton starts close to the solution.
        """
        if self.u_accepted is None:  # first increment: the current state is the start state
            self.u_accepted = self.ply.u.x.array.copy()
        self.t_new = t_new
        self.dt.value = dt
        self.ply.u_prev.x.array[:] = self.u_accepted
        self.ply.u.x.array[:] = self.u_accepted
        if self.predictor and self.velocity is not None:
            self.ply.u.x.array[:] += dt * self.velocity
        for term in self.terms:
            term.start_increment(t_new, dt)
        nodal = {}
        for (cond, j, g), dofs_c in zip(self._bc_values, self._bc_local_dofs):
            if cond.nodal_value is not None:
                if id(cond) not in nodal:
                    X = self.ply.reference_points()[cond.nodes]
                    nodal[id(cond)] = np.asarray(cond.nodal_value(t_new, X), dtype=float).reshape(len(cond.nodes), -1)
                g.x.array[dofs_c] = nodal[id(cond)][:, cond.components[j]]
                continue
            val = 0.0 if cond.value is None else float(np.atleast_1d(cond.value(t_new))[j])
            g.x.array[:] = val

    def accept(self):
        """Accept the converged increment (rates of this step stay evaluable until the next)."""
        dt = self.t_new - self.time
        self.velocity = (self.ply.u.x.array - self.u_accepted) / dt
        self.u_accepted = self.ply.u.x.array.copy()
        for term in self.terms:
            term.accept()
        self.time = self.t_new

    def reject(self):
        """Return to the last accepted state (the increment will be retried smaller)."""
        self.ply.u.x.array[:] = self.u_accepted
        for term in self.terms:
            term.reject()

    def start_from(self, u, velocity=None):
        """Make ``u`` (local nodal array) the accepted state, optionally moving with ``velocity``
        (primes the predictor), before the first increment."""
        self.ply.u.x.array[:] = u
        self.ply.u_prev.x.array[:] = u
        self.u_accepted = None
        self.velocity = None if velocity is None else np.asarray(velocity, dtype=float).ravel().copy()

    def state(self) -> State:
        """Nodal state and clock of the model itself (its terms give their own)."""
        V = self.ply.V
        st = State(scalars={"time": self.time, "t_new": self.t_new, "dt": float(self.dt.value),
                            "active_layers": sorted(int(k) for k in self.ply.active_layers)})
        st.add("u", self.ply.u).add("u_prev", self.ply.u_prev)
        acc = self.u_accepted if self.u_accepted is not None else self.ply.u.x.array
        st.nodal["u_accepted"] = (V, acc.reshape(-1, 3))
        st.nodal["velocity"] = (V, None if self.velocity is None else self.velocity.reshape(-1, 3))
        return st

    def restore(self, state: State):
        sc = state.scalars
        self.time, self.t_new = sc["time"], sc["t_new"]
        self.dt.value = sc["dt"]
        if sorted(self.ply.active_layers) != sc["active_layers"]:
            self.set_active_layers(sc["active_layers"])
        state.put("u", self.ply.u)
        state.put("u_prev", self.ply.u_prev)
        self.u_accepted = np.asarray(state.nodal["u_accepted"][1]).ravel().copy()
        vel = state.nodal["velocity"][1]
        self.velocity = None if vel is None else np.asarray(vel).ravel().copy()
        for f in (self.ply.u, self.ply.u_prev):
            f.x.scatter_forward()  # (ghost values came from their owners already; harmless)

    # ------------------------------------------------------------------ nonlinear callbacks
    def _sum(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def update_nonlinear_state(self):
        """Everything the residual needs besides u (each term's ``update``: closest points and
        travels of the tools, ply-ply projections, bending moments); sets ``domain_error``."""
        self.domain_error = None
        for term in self.terms:
            term.update()
            self.domain_error = self.domain_error or term.domain_error

    def update_tool_fields(self):
        """Refresh closest-point fields of triangulated tools at the current positions."""
        for tt in self.tool_terms:
            tt.update_fields()

    # ------------------------------------------------------------------ outputs
    def inertia_force(self) -> np.ndarray:
        """Net inertial force of the (scaled) mass over the last step (N)."""
        return np.zeros(3) if self.inertia_term is None else self.inertia_term.force()

    def damping_force(self) -> np.ndarray:
        """Net damping force over the last step (N)."""
        return np.zeros(3) if self.damping_term is None else self.damping_term.force()

    def update_output_fields(self):
        if self._shear_expr is not None:
            self.shear_angle_deg.interpolate(self._shear_expr)
        self.contact_pressure.interpolate(self._pressure_expr)

    def nodal_gaps(self) -> list[np.ndarray]:
        """Effective gap (gap - t/2) of each tool at the local nodes."""
        out = []
        f = fem.Function(self.P1)
        for e in self._gap_exprs:
            f.interpolate(e)
            out.append(f.x.array[: self.P1.dofmap.index_map.size_local].copy())
        return out

    def max_shear_angle_deg(self) -> float:
        if self._shear_expr is None:
            return 0.0
        self.shear_angle_deg.interpolate(self._shear_expr)
        n = self.DG0.dofmap.index_map.size_local
        local = np.abs(self.shear_angle_deg.x.array[:n]).max(initial=0.0)
        return self.comm.allreduce(local, op=MPI.MAX)
