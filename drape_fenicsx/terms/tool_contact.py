"""Contact and friction between one rigid tool and the blank (a penalty term per tool).

The tool is a signed distance g(x) of the deformed position x, moved by its travel s along its
unit direction m (``drape_fenicsx.tools``). With the effective gap g_eff = g(x - s m) - t/2 and
the outward normal n = dg/dx / |dg/dx|, per unit reference area (vertex rule):

    p = k_n <-g_eff>                     (default penalty law: the variation of 1/2 k_n <-g_eff>^2)
        or the interface law's normal traction (adhesion, damping; forms/interface_laws.py)
    s_t = (I - n n)((u - u_n) - (s - s_n) m)        tangential slip over the increment
    tau = law.critical_stress(<p>, slip rate, T, ...)
    t_f = -tau s_t / sqrt(|s_t|^2 + eps^2)   (regularised)  or the return mapping on a history
    traction = a c (p n + t_f)          (a: ply activity, c: the tool's layer mask)
    R_tool = -int traction . v

``traction`` is the force per reference area of the tool on the ply. Force control (blank
holders): the travel s is solved in ``update()`` so that the normal force int p n . m equals the
target; the solver adds the exact rank-one correction with ``G_form``, ``dG_form``, ``c_form``
and ``b_form`` (``drape_fenicsx.solver``).
"""

from __future__ import annotations

import math

import numpy as np
import ufl
from dolfinx import fem

from drape_fenicsx.forms import contact
from drape_fenicsx.forms.quadrature import dx_vertex
from drape_fenicsx.terms.base import State, Term, assemble_sum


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
    elif hasattr(shape, "update_fields"):  # triangulated (STL) tools
        yield shape, offset


def layer_mask(blank, layers):
    """P1 indicator of the nodes of the given layers of the blank (None: every node)."""
    if layers is None:
        return None
    P1 = fem.functionspace(blank.mesh, ("Lagrange", 1))
    mask = fem.Function(P1, name="layer_mask")
    mask.x.array[:] = np.isin(blank.node_layer, list(layers)).astype(float)
    return mask


class ToolContact(Term):
    """Contact of ``tool`` with ``blank`` (module docstring).

    Args:
        tool: the ``Tool`` (shape, motion, interface law, layers).
        blank: the blank (``Laminate``).
        v: the model's test function; dt: its time-step Constant.
        k_n: contact penalty (N/mm^3).
        friction_eps: regularisation width (mm, or a UFL expression v_eps * dt).
        friction_model: "regularised" or "return_mapping".
        predictor: extrapolate the travel of a force-controlled tool at the start of an increment.
        stage_activity: the blank's activity field when plies can be held back (None: all active).

    State: ``s`` / ``s_prev`` (Constants: travel now / at the start of the increment, mm),
    ``s_accepted``, ``velocity`` (mm/s), ``target_force`` (N), ``time`` (s, of the accepted
    state) and the return-mapping ``friction_history``.
    UFL: ``traction``, ``pressure`` (compressive normal pressure, masked), ``gap_eff``, ``normal``,
    ``slip_rate``, ``residual``; with force control ``normal_force_density`` (p n . m) and its
    derivative with respect to the travel, ``normal_force_density_ds``.
    """

    def __init__(self, tool, blank, v, dt, *, k_n: float, friction_eps, friction_model: str = "regularised",
                 predictor: bool = True, stage_activity=None, jit_options=None):
        self.tool, self.blank = tool, blank
        self.name = f"tool.{tool.name}"
        self.predictor = predictor
        self.comm = blank.mesh.comm
        mesh, u = blank.mesh, blank.u
        self.s = fem.Constant(mesh, 0.0)
        self.s_prev = fem.Constant(mesh, 0.0)
        self.s_accepted = 0.0
        self.velocity = 0.0
        self.target_force = 0.0
        self.time = 0.0
        self._t_new = 0.0
        s_var = ufl.variable(self.s)
        m = ufl.as_vector(tool.direction)
        for shape, _ in field_shapes(tool.shape):  # triangulated (STL) tools hold nodal fields
            shape.bind(blank.V)
        x = ufl.variable(blank.kin.position)
        gap = tool.shape.sdf(x - s_var * m)
        grad = ufl.diff(gap, x)
        normal = grad / ufl.sqrt(ufl.dot(grad, grad))
        self.k_n = float(k_n)
        gap_eff = contact.effective_gap(gap, blank.thickness)
        gap_prev = contact.effective_gap(tool.shape.sdf(blank.kin_prev.position - self.s_prev * m), blank.thickness)
        law = tool.interface if tool.interface is not None else contact.Coulomb(tool.friction)
        # normal traction (MPa, > 0 pushes the ply away from the tool; < 0 = adhesion)
        p = law.normal_pressure(gap_eff, self.k_n, gap_rate=(gap_eff - gap_prev) / dt) \
            if hasattr(law, "normal_pressure") else contact.contact_pressure(gap_eff, self.k_n)
        p_compressive = ufl.max_value(p, 0.0)
        dx_rel = (u - blank.u_prev) - (s_var - self.s_prev) * m
        slip = contact.slip_increment(dx_rel, normal)
        slip_rate = ufl.sqrt(ufl.dot(slip, slip) + friction_eps**2) / dt
        tau = law.critical_stress(p_compressive, slip_rate=slip_rate, temperature=blank.temperature, gap=gap_eff,
                                  dt=dt, slip=slip, normal_traction=p)
        self.friction_history = None
        if not law.is_active():
            t_f = ufl.as_vector([0.0, 0.0, 0.0])
        elif friction_model == "return_mapping":
            self.friction_history = fem.Function(blank.V, name=f"{tool.name}_friction_history")
            k_t = getattr(law, "tangential_penalty", None) or self.k_n
            t_f = contact.return_mapping_traction(self.friction_history, normal, slip, k_t, tau)
        else:
            t_f = contact.friction_traction(tau, slip, friction_eps)
        dxv = dx_vertex(mesh)
        traction = p * normal + t_f  # force per reference area of the tool on the ply
        mask = layer_mask(blank, tool.layers)
        if mask is not None:  # a tool acting on some layers only (e.g. foam guiding a diaphragm)
            traction = mask * traction
            p = mask * p
            p_compressive = mask * p_compressive
        if stage_activity is not None:  # held plies of a later stage do not touch the tools
            traction = stage_activity * traction
            p = stage_activity * p
            p_compressive = stage_activity * p_compressive
        self.law, self.normal, self.gap_eff, self.slip_rate = law, normal, gap_eff, slip_rate
        self.traction, self.pressure = traction, p_compressive
        self.layer_mask = mask
        self.residual = -ufl.inner(traction, v) * dxv
        # output gap: nodes the tool does not act on are far away
        self.gap_expression = gap_eff if mask is None else gap_eff + (1.0 - mask) * 1e6
        jit = jit_options
        if self.friction_history is not None:
            self._friction_expr = fem.Expression(t_f, blank.V.element.interpolation_points, jit_options=jit)
            self._friction_new = fem.Function(blank.V)
        self.force_forms = [fem.form(traction[i] * dxv, jit_options=jit) for i in range(3)]
        self.press_force_form = fem.form(ufl.dot(traction, m) * dxv, jit_options=jit)
        self.G_form = self.dG_form = self.c_form = self.b_form = None
        # force control: the normal force density along the motion and its travel derivative
        # (UFL; the explicit driver evaluates them node by node)
        self.normal_force_density = self.normal_force_density_ds = None
        if tool.control == "force":
            G = p * ufl.dot(normal, m)
            self.normal_force_density, self.normal_force_density_ds = G, ufl.diff(G, s_var)
            self.G_form = fem.form(G * dxv, jit_options=jit)
            self.dG_form = fem.form(ufl.diff(G, s_var) * dxv, jit_options=jit)
            self.c_form = fem.form(-ufl.inner(ufl.diff(traction, s_var), v) * dxv, jit_options=jit)
            self.b_form = fem.form(ufl.derivative(G * dxv, u, v), jit_options=jit)

    @property
    def force_controlled(self) -> bool:
        return self.tool.control == "force"

    # ------------------------------------------------------------------ increment
    def start_increment(self, t_new, dt):
        self.s_prev.value = self.s_accepted
        self.s.value = self.s_accepted
        if self.predictor and self.force_controlled:
            self.s.value = self.s_accepted + dt * self.velocity
        if self.tool.control == "displacement":
            self.s.value = self.tool.travel_at(t_new)
        self.target_force = self.tool.force_at(t_new)
        self._t_new = t_new

    def update(self):
        self.domain_error = None
        self.update_fields()
        if self.force_controlled:
            self.solve_force_control()

    def accept(self):
        dt = self._t_new - self.time
        self.velocity = (float(self.s.value) - self.s_accepted) / dt
        self.s_accepted = float(self.s.value)
        self.time = self._t_new
        if self.friction_history is not None:  # history of the return mapping
            self._friction_new.interpolate(self._friction_expr)
            self.friction_history.x.array[:] = self._friction_new.x.array

    def reject(self):
        self.s.value = self.s_accepted

    def state(self) -> State:
        st = State(scalars={"s": float(self.s.value), "s_prev": float(self.s_prev.value),
                            "s_accepted": self.s_accepted, "velocity": self.velocity,
                            "target_force": self.target_force, "time": self.time,
                            "t_new": self._t_new})
        if self.friction_history is not None:
            st.add("friction_history", self.friction_history)
        return st

    def restore(self, state: State):
        sc = state.scalars
        self.s.value, self.s_prev.value = sc["s"], sc["s_prev"]
        self.s_accepted, self.velocity, self.target_force = sc["s_accepted"], sc["velocity"], sc["target_force"]
        self.time, self._t_new = sc["time"], sc["t_new"]
        if self.friction_history is not None:
            state.put("friction_history", self.friction_history)

    # ------------------------------------------------------------------ nonlinear state
    def update_fields(self):
        """Refresh the closest-point fields of triangulated tools at the current positions."""
        x = None
        for shape, offset in field_shapes(self.tool.shape):
            if x is None:
                x = self.blank.current_points()
            shape.update_fields(x - float(self.s.value) * np.asarray(self.tool.direction) - offset)

    def solve_force_control(self, tol_rel=1e-12, max_iter=100):
        """Find the travel at which the tool's normal force equals the target (safeguarded Newton)."""
        target = self.target_force
        tol = tol_rel * max(abs(target), 1.0)
        probe = 0.5 * self.blank.thickness_max
        s = float(self.s.value)
        lo, hi = -math.inf, math.inf
        for _ in range(max_iter):
            self.s.value = s
            r = assemble_sum(self.G_form, self.comm) - target
            if abs(r) <= tol:
                break
            s, lo, hi = safeguarded_travel_step(s, r, assemble_sum(self.dG_form, self.comm), lo, hi, probe)
            if abs(s) > self.tool.max_travel:
                # usually a wild Newton trial point; reported as a domain error so the line
                # search backtracks, and named in the message if the run has to stop
                self.domain_error = (f"force-controlled tool {self.tool.name!r} would travel beyond "
                                     f"max_travel_mm = {self.tool.max_travel:g} mm to reach its target "
                                     f"force {target:g} N (nothing under it to press on?)")
                s = math.copysign(self.tool.max_travel, s)
                break
        self.s.value = s

    # ------------------------------------------------------------------ outputs
    def force(self) -> np.ndarray:
        """Force of the tool on the ply (N), summed over the ranks."""
        return np.array([assemble_sum(f, self.comm) for f in self.force_forms])

    def press_force(self) -> float:
        """Force along the tool's motion direction (what the press measures), N."""
        return assemble_sum(self.press_force_form, self.comm)


def safeguarded_travel_step(s, r, dG, lo, hi, probe):
    """One step of the safeguarded Newton iteration on a force-controlled tool's travel s for the
    force residual r = G(s) - target (G grows with s): Newton where it stays inside the bracket
    [lo, hi] of travels known to be below / above the target, bisection of the bracket otherwise,
    a step of ``probe`` (mm) while one side is still open. Returns (s_new, lo, hi)."""
    if r < 0:
        lo = max(lo, s)
    else:
        hi = min(hi, s)
    s_new = s - r / dG if dG > 0 else (s + probe if r < 0 else s - probe)
    if not (lo < s_new < hi):
        if math.isfinite(lo) and math.isfinite(hi):
            s_new = 0.5 * (lo + hi)
        else:
            s_new = s + probe if r < 0 else s - probe
    return s_new, lo, hi
