"""The forming model of one ply on rigid tools: UFL residual, Jacobian and outputs.

Incremental potential of the ply per step (per unit reference area, over the blank):

    Pi = int W_membrane + [eta/(2dt)|E - E_n|^2] + [-m_A g.u] + [c/(2dt)|u - u_n|^2] + E_bending
    R  = dPi/du - sum_tools int (p n + t_friction) . v + [int p_load (g1 x g2) . v]

Tool contact is written as a residual: p = k_n <-g_eff> for the default penalty law (the
variation of 1/2 k_n <-g_eff>^2, since n = dg/dx), or the interface law's own normal
traction (adhesion, damping; forms/interface_laws.py), and t_friction from its critical
shear stress.

Quadrature: membrane/viscosity 1 point (exact for P1), gravity/pressure degree 1,
contact, friction and damping the vertex rule (see forms/quadrature.py).

Contact penalty (N/mm^3), when not given: k_n = alpha * K_max / h^2, with K_max the
largest membrane (fibre) stiffness (N/mm), h the mean edge length (mm) and alpha = 0.1
by default. The contact stiffness of one node, k_n h^2, is then a fixed fraction of the
membrane stiffness: Newton stays well conditioned and, for the pressures of forming
(< 1 MPa), the penetration stays a small fraction of the thickness; every run reports
its maximum penetration / thickness so this can be checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from drape_fenicsx.bending_operator import BendingOperator
from drape_fenicsx.errors import CaseError
from drape_fenicsx.forms import body, contact
from drape_fenicsx.forms.membrane import membrane_energy, viscous_rate_potential
from drape_fenicsx.forms.quadrature import dx_linear, dx_membrane, dx_vertex


def field_shapes(shape, offset=None):
    """(shape, offset) of every sub-shape that needs nodal fields (``update_fields``)."""
    from drape_fenicsx import tools

    offset = np.zeros(3) if offset is None else offset
    if isinstance(shape, tools.Translated):
        yield from field_shapes(shape.child, offset + np.asarray(shape.offset, dtype=float))
    elif isinstance(shape, (tools.Union, tools.Intersection)):
        for c in shape.children:
            yield from field_shapes(c, offset)
    elif isinstance(shape, tools.Difference):
        yield from field_shapes(shape.base, offset)
        yield from field_shapes(shape.cut, offset)
    elif hasattr(shape, "update_fields"):
        yield shape, offset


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


@dataclass
class ToolTerms:
    """UFL pieces and compiled forms of one tool."""

    tool: object
    s: fem.Constant
    s_prev: fem.Constant
    k_n: float
    pressure: object
    gap_eff: object
    residual: object
    force_forms: list = field(default_factory=list)
    press_force_form: object = None
    # force control
    G_form: object = None
    dG_form: object = None
    c_form: object = None
    b_form: object = None
    target_force: float = 0.0
    velocity: float = 0.0
    s_accepted: float = 0.0


DEFAULT_JIT_OPTIONS = {"cffi_extra_compile_args": ["-O3", "-march=native", "-g0"]}


class FormingModel:
    def __init__(self, ply, tools, *, gravity=None, damping=1e-6, friction_regularisation=0.01,
                 penalty_factor=0.1, pressure=None, clamp_tag=None, dirichlet=(), bending=True,
                 predictor=True, ply_ply_law=None, ply_ply_friction=0.2, friction_model="regularised",
                 jit_options=None, extras=(), friction_regularisation_rate=None, mass_scaling=0.0):
        self.ply, self.tools = ply, list(tools)
        self.clamp_tag = clamp_tag
        self.comm = ply.mesh.comm
        # generated kernels at -O3 for this CPU: membrane/contact Jacobians assemble ~1.5x faster
        self.jit_options = DEFAULT_JIT_OPTIONS if jit_options is None else jit_options
        jit_options = self.jit_options
        mesh, kin, u = ply.mesh, ply.kin, ply.u
        V = ply.V
        v, du = ufl.TestFunction(V), ufl.TrialFunction(V)
        self.v, self.du = v, du
        self.time = 0.0
        self.dt = fem.Constant(mesh, 1.0)
        self.predictor = predictor
        self._velocity = None
        self._u_accepted = None
        self.h = ply.mean_edge_length()
        self.damping = float(damping)
        self.friction_regularisation = float(friction_regularisation)
        # friction regularisation width: a slip per increment eps (mm), or a slip rate v_eps
        # (mm/s, eps = v_eps dt). With a fixed eps the stick force tau |s|/eps of a node that
        # slides at speed v is tau v dt / eps: it fades when the step is cut back, so the
        # friction (the physics) changes with dt. With the rate form, full friction above
        # v_eps at every dt (a rate-dependent Coulomb law, the same at any step size).
        self.friction_regularisation_rate = (None if friction_regularisation_rate is None
                                             else float(friction_regularisation_rate))
        self.friction_eps = (self.friction_regularisation if self.friction_regularisation_rate is None
                             else self.friction_regularisation_rate * self.dt)
        if friction_model not in ("return_mapping", "regularised"):
            raise ValueError("friction_model must be 'return_mapping' or 'regularised'")
        self.friction_model = friction_model
        dx0, dx1, dxv = dx_membrane(mesh), dx_linear(mesh), dx_vertex(mesh)
        self.dxv = dxv

        # membrane (and its viscosity) of every section: the whole ply, or each layer of a stack
        sections = [(mat, dx0 if sub is None else
                     ufl.dx(domain=mesh, subdomain_data=ply.cell_tags, subdomain_id=sub,
                            metadata={"quadrature_degree": 0}))
                    for mat, sub in ply.sections]
        self.sections = sections
        Pi = sum(membrane_energy(kin, mat) * dxs for mat, dxs in sections)
        for mat, dxs in sections:
            if getattr(mat, "viscosity", 0.0) > 0:
                Pi += viscous_rate_potential(kin, ply.kin_prev.E, mat.viscosity, self.dt) * dxs
        self.gravity = None
        if gravity is not None and ply.has_mass:
            self.gravity = fem.Constant(mesh, np.asarray(gravity, dtype=float))
            Pi += body.gravity_potential(u, ply.areal_mass, self.gravity) * dx1
        if self.damping > 0:
            Pi += body.damping_potential(u, ply.u_prev, self.damping, self.dt) * dxv
        # inertia of the (scaled) areal mass: a regularisation of limit points, see forms/body.py
        self.mass_scaling = float(mass_scaling)
        self.v_prev = None
        if self.mass_scaling > 0 and ply.has_mass:
            self.v_prev = fem.Function(V, name="velocity_previous")
            self.inertial_mass = self.mass_scaling * ply.areal_mass
            Pi += body.inertia_potential(u, ply.u_prev, self.v_prev, self.inertial_mass, self.dt) * dxv
        self.activity = getattr(ply, "activity", None)
        if self.activity is not None:  # plies of later stages are held flat by stiff springs
            k_hold = self.auto_penalty(1.0)
            Pi += 0.5 * k_hold * (1.0 - self.activity) * ufl.dot(u, u) * dxv
        self.membrane_energy_form = fem.form(sum(membrane_energy(kin, mat) * dxs for mat, dxs in sections),
                                             jit_options=jit_options)

        self.tool_terms = [self._tool_terms(t, penalty_factor) for t in self.tools]
        R = ufl.derivative(Pi, u, v)
        # rate-dependent materials without a closed-form incremental potential (UD Cross shear)
        self.has_rate_terms = False
        for mat, dxs in sections:
            rate_residual = getattr(mat, "rate_residual", None)
            term = rate_residual(kin, ply.kin_prev, self.dt, v) if rate_residual is not None else None
            if term is not None:
                R += term * dxs
                self.has_rate_terms = True
        for tt in self.tool_terms:
            R += tt.residual

        self.pressure = None
        if pressure is not None:
            self.pressure_fn = pressure
            self.pressure = fem.Constant(mesh, 0.0)
            R += body.follower_pressure_residual(kin, self.pressure, v) * dx1

        self.bending = None
        bend_law, D = ply.bending_law_and_D()
        if bending and bend_law is not None:
            clamp_ds = None
            if clamp_tag is not None:
                clamp_ds = ufl.Measure("ds", domain=mesh, subdomain_data=ply.facet_tags,
                                       subdomain_id=clamp_tag, metadata={"quadrature_degree": 1})
            self.bending = BendingOperator(kin, bend_law, D, clamp_ds, jit_options=jit_options)
            R += self.bending.residual

        # ply-ply contact of a stack (assembled outside UFL, see drape_fenicsx/ply_contact.py)
        self.ply_contact = None
        if len(getattr(ply, "layers", ())) > 1:
            from drape_fenicsx.ply_contact import PlyContact

            law = ply_ply_law if ply_ply_law is not None else contact.Coulomb(ply_ply_friction)
            self.ply_contact = PlyContact(ply, law, self.auto_penalty(penalty_factor), self.friction_eps,
                                          self.dt, self.h, friction_model=friction_model, jit_options=jit_options)

        # process add-ons (drape_fenicsx.processes): build(model) -> residual term or None,
        # set_time(t) at every increment (corner springs/forces, vacuum on one layer ...)
        self.extras = list(extras)
        for ex in self.extras:
            term = ex.build(self)
            if term is not None:
                R += term

        self.residual = R
        self.jacobian = ufl.derivative(R, u, du)
        self.dirichlet = list(dirichlet)
        self._build_bcs()
        self._build_outputs()

    # ------------------------------------------------------------------ construction
    def friction_eps_mm(self) -> float:
        """The friction regularisation width (mm) of the current increment."""
        if self.friction_regularisation_rate is None:
            return self.friction_regularisation
        return self.friction_regularisation_rate * float(self.dt.value)

    def auto_penalty(self, factor: float) -> float:
        K = self.ply.max_membrane_stiffness()
        return factor * K / self.h**2

    def _tool_terms(self, tool, penalty_factor) -> ToolTerms:
        ply, mesh, u, v = self.ply, self.ply.mesh, self.ply.u, self.v
        s = fem.Constant(mesh, 0.0)
        s_prev = fem.Constant(mesh, 0.0)
        s_var = ufl.variable(s)
        m = ufl.as_vector(tool.direction)
        for shape, _ in field_shapes(tool.shape):  # triangulated (STL) tools hold nodal fields
            shape.bind(ply.V)
        x = ufl.variable(ply.kin.position)
        gap = tool.shape.sdf(x - s_var * m)
        grad = ufl.diff(gap, x)
        normal = grad / ufl.sqrt(ufl.dot(grad, grad))
        k_n = tool.penalty if tool.penalty is not None else self.auto_penalty(penalty_factor)
        gap_eff = contact.effective_gap(gap, ply.thickness)
        gap_prev = contact.effective_gap(tool.shape.sdf(ply.kin_prev.position - s_prev * m), ply.thickness)
        law = tool.interface if tool.interface is not None else contact.Coulomb(tool.friction)
        # normal traction (MPa, > 0 pushes the ply away from the tool; < 0 = adhesion)
        p = law.normal_pressure(gap_eff, k_n, gap_rate=(gap_eff - gap_prev) / self.dt) \
            if hasattr(law, "normal_pressure") else contact.contact_pressure(gap_eff, k_n)
        p_compressive = ufl.max_value(p, 0.0)
        dx_rel = (u - ply.u_prev) - (s_var - s_prev) * m
        eps = self.friction_eps
        has_friction = law.is_active()
        slip = contact.slip_increment(dx_rel, normal)
        slip_rate = ufl.sqrt(ufl.dot(slip, slip) + eps**2) / self.dt
        tau = law.critical_stress(p_compressive, slip_rate=slip_rate, temperature=ply.temperature, gap=gap_eff,
                                  dt=self.dt, slip=slip, normal_traction=p)
        t_hist = None
        if not has_friction:
            t_f = ufl.as_vector([0.0, 0.0, 0.0])
        elif self.friction_model == "return_mapping":
            t_hist = fem.Function(ply.V, name=f"{tool.name}_friction_history")
            k_t = getattr(law, "tangential_penalty", None) or k_n
            t_f = contact.return_mapping_traction(t_hist, normal, slip, k_t, tau)
        else:
            t_f = contact.friction_traction(tau, slip, eps)
        dxv = self.dxv
        traction = p * normal + t_f  # force per reference area of the tool on the ply
        layer_mask = self.layer_mask(getattr(tool, "layers", None))
        if layer_mask is not None:  # a tool acting on some layers only (e.g. foam guiding a diaphragm)
            traction = layer_mask * traction
            p = layer_mask * p
            p_compressive = layer_mask * p_compressive
        if self.activity is not None:  # held plies of a later stage do not touch the tools
            traction = self.activity * traction
            p = self.activity * p
            p_compressive = self.activity * p_compressive
        residual = -ufl.inner(traction, v) * dxv
        jit = self.jit_options
        tt = ToolTerms(tool=tool, s=s, s_prev=s_prev, k_n=k_n, pressure=p_compressive, gap_eff=gap_eff,
                       residual=residual)
        tt.law = law
        tt.traction = traction
        tt.normal = normal
        tt.slip_rate = slip_rate
        tt.friction_history = t_hist
        if t_hist is not None:
            tt.friction_expr = fem.Expression(t_f, ply.V.element.interpolation_points, jit_options=jit)
            tt.friction_new = fem.Function(ply.V)
        tt.force_forms = [fem.form(traction[i] * dxv, jit_options=jit) for i in range(3)]
        tt.press_force_form = fem.form(ufl.dot(traction, m) * dxv, jit_options=jit)
        if tool.control == "force":
            G = p * ufl.dot(normal, m)
            tt.G_expr, tt.dG_expr = G, ufl.diff(G, s_var)  # normal force density and its travel derivative
            tt.G_form = fem.form(G * dxv, jit_options=jit)
            tt.dG_form = fem.form(ufl.diff(G, s_var) * dxv, jit_options=jit)
            tt.c_form = fem.form(-ufl.inner(ufl.diff(traction, s_var), v) * dxv, jit_options=jit)
            tt.b_form = fem.form(ufl.derivative(G * dxv, u, v), jit_options=jit)
        tt.gap_expression = gap_eff if layer_mask is None else gap_eff + (1.0 - layer_mask) * 1e6
        return tt

    def layer_mask(self, layers):
        """P1 indicator of the nodes of the given layers of a stack (None: every node)."""
        if layers is None:
            return None
        node_layer = getattr(self.ply, "node_layer", None)
        P1 = fem.functionspace(self.ply.mesh, ("Lagrange", 1))
        mask = fem.Function(P1, name="layer_mask")
        if node_layer is None:  # a single ply is layer 0
            mask.x.array[:] = 1.0 if 0 in tuple(layers) else 0.0
        else:
            mask.x.array[:] = np.isin(node_layer, list(layers)).astype(float)
        return mask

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
        self.damping_force_forms = []
        if self.damping > 0:
            vel = (self.ply.u - self.ply.u_prev) / self.dt
            self.damping_force_forms = [fem.form(self.damping * vel[i] * self.dxv, jit_options=jit) for i in range(3)]
        self.inertia_force_forms = []
        if self.v_prev is not None:
            acc = body.velocity_change_increment(self.ply.u, self.ply.u_prev, self.v_prev, self.dt) / self.dt**2
            self.inertia_force_forms = [fem.form(self.inertial_mass * acc[i] * self.dxv, jit_options=jit)
                                        for i in range(3)]

    # ------------------------------------------------------------------ stepping
    def set_active_layers(self, layers):
        """Sequential forming: only these plies of the stack take part from now on."""
        self.ply.set_active_layers(layers)

    def force_controlled(self):
        return [tt for tt in self.tool_terms if tt.tool.control == "force"]

    def set_increment(self, t_new: float, dt: float):
        """Move tools / loads / BC values to time t_new (the step is t_new - dt -> t_new).

        ``ply.u_prev`` and each tool's ``s_prev`` hold the state at the start of the increment
        (the last accepted state) for the whole increment and after it is accepted, so rates,
        slips and friction forces of the last step can still be evaluated. The initial guess
        extrapolates the last converged velocity (a predictor): the blank moves smoothly with
        the punch, so Newton starts close to the solution.
        """
        if self._u_accepted is None:  # first increment: the current state is the start state
            self._u_accepted = self.ply.u.x.array.copy()
        self.t_new = t_new
        self.dt.value = dt
        self.ply.u_prev.x.array[:] = self._u_accepted
        self.ply.u.x.array[:] = self._u_accepted
        for tt in self.tool_terms:
            tt.s_prev.value = tt.s_accepted
            tt.s.value = tt.s_accepted
        if self.bending is not None:
            self.bending.dt = dt
            self.bending.start_increment()
        if self.ply_contact is not None:  # re-pair slaves and masters where the plies are now
            self.ply_contact.new_increment()
        if self.v_prev is not None:  # v_n of the inertia term (0 at the start or after a restart from rest)
            self.v_prev.x.array[:] = 0.0 if self._velocity is None else self._velocity
        if self.predictor and self._velocity is not None:
            self.ply.u.x.array[:] += dt * self._velocity
            for tt in self.force_controlled():
                tt.s.value = tt.s_accepted + dt * tt.velocity
        for tt in self.tool_terms:
            if tt.tool.control == "displacement":
                tt.s.value = tt.tool.travel_at(t_new)
            tt.target_force = tt.tool.force_at(t_new)
        if self.pressure is not None:
            self.pressure.value = float(self.pressure_fn(t_new))
        for ex in self.extras:
            ex.set_time(t_new)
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
        self._velocity = (self.ply.u.x.array - self._u_accepted) / dt
        self._u_accepted = self.ply.u.x.array.copy()
        for tt in self.tool_terms:
            tt.velocity = (float(tt.s.value) - tt.s_accepted) / dt
            tt.s_accepted = float(tt.s.value)
        self.time = self.t_new
        for tt in self.tool_terms:  # friction history of the return mapping
            if tt.friction_history is not None:
                tt.friction_new.interpolate(tt.friction_expr)
                tt.friction_history.x.array[:] = tt.friction_new.x.array
        if self.bending is not None:
            self.bending.update()
            self.bending.accept()
        if self.ply_contact is not None:
            self.ply_contact.update_fields()
            self.ply_contact.record()

    def reject(self):
        """Return to the last accepted state (the increment will be retried smaller)."""
        self.ply.u.x.array[:] = self._u_accepted
        for tt in self.tool_terms:
            tt.s.value = tt.s_accepted

    # ------------------------------------------------------------------ nonlinear callbacks
    def _sum(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def solve_force_control(self, tol_rel=1e-12, max_iter=100):
        """Find each force-controlled tool's travel so its normal force equals the target."""
        for tt in self.force_controlled():
            target = tt.target_force
            tol = tol_rel * max(abs(target), 1.0)
            probe = 0.5 * self.ply.thickness_max
            s = float(tt.s.value)
            lo, hi = -math.inf, math.inf
            for _ in range(max_iter):
                tt.s.value = s
                r = self._sum(tt.G_form) - target
                if abs(r) <= tol:
                    break
                if r < 0:
                    lo = max(lo, s)
                else:
                    hi = min(hi, s)
                dG = self._sum(tt.dG_form)
                s_new = s - r / dG if dG > 0 else (s + probe if r < 0 else s - probe)
                if not (lo < s_new < hi):
                    if math.isfinite(lo) and math.isfinite(hi):
                        s_new = 0.5 * (lo + hi)
                    else:
                        s_new = s + probe if r < 0 else s - probe
                s = s_new
                if abs(s) > tt.tool.max_travel:
                    # usually a wild Newton trial point; reported as a domain error so the line
                    # search backtracks, and named in the message if the run has to stop
                    self.domain_error = (f"force-controlled tool {tt.tool.name!r} would travel beyond "
                                         f"max_travel_mm = {tt.tool.max_travel:g} mm to reach its target "
                                         f"force {target:g} N (nothing under it to press on?)")
                    s = math.copysign(tt.tool.max_travel, s)
                    break
            tt.s.value = s

    def update_nonlinear_state(self):
        """Everything the residual needs besides u: tool travels under force control, moments."""
        self.domain_error = None
        self.update_tool_fields()
        if self.ply_contact is not None and self.ply_contact.pairs is not None:
            self.ply_contact.update_fields()
        if self.force_controlled():
            self.solve_force_control()
        if self.bending is not None:
            self.bending.update()

    def update_tool_fields(self):
        """Refresh closest-point fields of triangulated tools at the current positions."""
        x = None
        for tt in self.tool_terms:
            for shape, offset in field_shapes(tt.tool.shape):
                if x is None:
                    x = self.ply.current_points()
                local = x - float(tt.s.value) * np.asarray(tt.tool.direction) - offset
                shape.update_fields(local)

    # ------------------------------------------------------------------ outputs
    def tool_force(self, tt) -> np.ndarray:
        """Force of the tool on the ply (N), global."""
        return np.array([self._sum(f) for f in tt.force_forms])

    def press_force(self, tt) -> float:
        """Force along the tool's motion direction (what the press measures), N."""
        return self._sum(tt.press_force_form)

    def inertia_force(self) -> np.ndarray:
        """Net inertial force of the (scaled) mass over the last step (N)."""
        return np.array([self._sum(f) for f in self.inertia_force_forms]) if self.inertia_force_forms else np.zeros(3)

    def damping_force(self) -> np.ndarray:
        return np.array([self._sum(f) for f in self.damping_force_forms]) if self.damping_force_forms else np.zeros(3)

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
