"""Tool-ply contact forces for the explicit driver: the UFL traction, evaluated at the nodes.

The implicit residual of one tool is R = -int t(x) . v with the vertex rule, t the traction
of its interface law (normal pressure, friction). With the vertex rule the force at node a
is exactly m_a t(x_a), m_a the lumped area, so ``NodalExpression`` evaluates the same UFL
traction once per node; and only at *candidate* nodes: those whose gap to the tool (numpy
signed distance of the same shape) was below a margin at the last screening. A node can only
close a gap by moving relative to the tool, so the candidates are screened again once the
largest relative motion since the last screening reaches half the margin.

Force control (blank holders) keeps the implicit semantics: at every step the tool travel s
solves G(s) = F_target (G = int p n . m, the normal force along the motion) with the blank
held, by the same safeguarded Newton iteration as ``FormingModel.solve_force_control``,
evaluated at the candidate nodes only.

Contact damping (explicit only, against chatter of the penalty springs): a viscous normal
traction -c (w . n) n on nodes in contact, w the velocity of the node relative to the tool,
c = zeta 2 sqrt(k_n rho_A) a fraction zeta of the critical damping of one node on its
penalty spring (rho_A its scaled mass per area). Its work is reported as dissipation.
"""

from __future__ import annotations

import math

import numpy as np
import ufl
from mpi4py import MPI

from drape_fenicsx.explicit.layout import NodalExpression
from drape_fenicsx.terms.tool_contact import safeguarded_travel_step


class ExplicitToolContact:
    """Nodal contact forces of one tool.

    Args:
        tt: the tool's contact term of the model (``tool``, ``s``, ``s_prev``, ``traction``,
            ``pressure``, ``normal``, ``k_n``, ``law``; force control: ``normal_force_density``, ``normal_force_density_ds``).
        layout: ``NodalLayout``; thickness: nodal ply thickness (n_local,) mm.
        margin_mm: screening margin beyond the law's own contact range.
    """

    def __init__(self, tt, layout, thickness, margin_mm=0.25, damping_ratio=0.0, areal_density=None):
        self.tt = tt
        self.tool = tt.tool
        self.layout = layout
        self.m = layout.lumped_area
        self.direction = np.asarray(self.tool.direction, dtype=float)
        self.direction /= np.linalg.norm(self.direction)
        self.thickness = np.broadcast_to(np.asarray(thickness, dtype=float), (layout.n_local,))
        law_range = float(getattr(tt.law, "contact_range_mm", 0.0) or 0.0)
        self.margin = float(margin_mm) + law_range
        vec = ufl.as_vector([tt.traction[i] for i in range(3)] + [tt.pressure] + [tt.normal[i] for i in range(3)])
        self._eval = NodalExpression(vec, layout)
        self.force_control = self.tool.control == "force"
        if self.force_control:
            self._G = NodalExpression(ufl.as_vector([tt.normal_force_density, tt.normal_force_density_ds]), layout)
        self.candidates = np.zeros(0, dtype=np.int64)
        self._s_screen = None
        self._moved = math.inf  # relative motion since the last screening (bound), mm
        self.damping_ratio = float(damping_ratio)
        self.damping_coefficient = None
        if self.damping_ratio > 0:
            rho = np.broadcast_to(np.asarray(areal_density, dtype=float), (layout.n_local,))
            self.damping_coefficient = self.damping_ratio * 2.0 * np.sqrt(float(tt.k_n) * rho)
        self.last = {"pressure": np.zeros(0), "nodes": np.zeros(0, dtype=np.int64)}
        self.force_local = np.zeros(3)
        self.screenings = 0

    # ------------------------------------------------------------------ screening
    def screen(self, x):
        """Candidate owned nodes at positions x (n_local, 3) and the current travel."""
        n = self.layout.n_owned
        s = float(self.tt.s.value)
        local = x[:n] - s * self.direction
        gap = self.tool.shape.sdf_numpy(local) - 0.5 * self.thickness[:n]
        self.candidates = np.flatnonzero(gap < self.margin).astype(np.int64)
        self._s_screen = s
        self._moved = 0.0
        self.screenings += 1

    def note_motion(self, node_motion_max: float):
        """Record this rank's largest nodal motion of a step (mm) for the screening bound (the
        candidates are this rank's nodes: the decision to screen again is local)."""
        self._moved += node_motion_max

    def _needs_screen(self):
        ds = 0.0 if self._s_screen is None else abs(float(self.tt.s.value) - self._s_screen)
        return self._moved + ds >= 0.5 * self.margin

    def refresh(self, x):
        if self._needs_screen():
            self.screen(x)

    # ------------------------------------------------------------------ force control
    def solve_travel(self, x, tol_rel=1e-10, max_iter=60):
        """Travel s with G(s) = target at the current blank state (the blank held)."""
        tt, comm = self.tt, self.layout.comm
        target = float(tt.target_force)
        tol = tol_rel * max(abs(target), 1.0)
        probe = 0.5 * float(np.max(self.thickness)) if self.thickness.size else 0.5
        s = float(tt.s.value)
        lo, hi = -math.inf, math.inf
        for _ in range(max_iter):
            tt.s.value = s
            self.refresh(x)
            vals = self._G(self.candidates)
            G, dG = comm.allreduce(self.m[self.candidates] @ vals, op=MPI.SUM)  # one reduction
            r = G - target
            if abs(r) <= tol:
                break
            s_new, lo, hi = safeguarded_travel_step(s, r, dG, lo, hi, probe)
            if abs(s_new) > tt.tool.max_travel:
                raise RuntimeError(
                    f"force-controlled tool {tt.tool.name!r} would travel beyond max_travel_mm = "
                    f"{tt.tool.max_travel:g} mm to reach its target force {target:g} N (nothing under it to press on?)")
            s = s_new
        tt.s.value = s
        return s

    # ------------------------------------------------------------------ forces
    def add_residual(self, R, x, velocity=None, tool_velocity=0.0):
        """R (owned rows) += residual of this tool at the current state.

        velocity: nodal velocity (n_local, 3) for the contact damping, tool_velocity its
        travel rate (mm/s). Returns the damping power (N mm/s, this rank).
        """
        self.refresh(x)
        nodes = self.candidates
        vals = self._eval(nodes)
        t, p, nrm = vals[:, 0:3], vals[:, 3], vals[:, 4:7]
        m = self.m[nodes]
        force = m[:, None] * t
        R[nodes] -= force
        self.force_local = force.sum(axis=0)  # force of the tool on the ply, this rank (N)
        self.last = {"pressure": p, "nodes": nodes}
        power = 0.0
        if self.damping_coefficient is not None and velocity is not None:
            on = p > 0
            nd = nodes[on]
            w = velocity[nd] - tool_velocity * self.direction
            wn = (w * nrm[on]).sum(axis=1)
            fd = (self.damping_coefficient[nd] * m[on] * wn)[:, None] * nrm[on]  # drag force = -fd on the ply
            R[nd] += fd
            power = float((fd * w).sum())
        return power

    def press_force(self) -> float:
        """Force along the motion direction at the last evaluation (N, global; collective):
        what ``FormingModel.press_force`` assembles, sum_a m_a t_a . m."""
        return self.layout.comm.allreduce(float(np.dot(self.force_local, self.direction)), op=MPI.SUM)
