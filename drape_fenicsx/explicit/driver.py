"""Central-difference time integration of a ``FormingModel`` (explicit dynamics).

    M a_n = -R(u_n),   v_{n+1/2} = v_{n-1/2} + dt a_n,   u_{n+1} = u_n + dt v_{n+1/2}

with the lumped (vertex-rule) mass M_a = s_m int rho_A psi_a (s_m the mass scaling, rho_A
the areal mass) and R the residual of the implicit model without its inertia term (the
same UFL terms, evaluated by ``ExplicitForces``). Rates inside R (friction slip, damping,
viscosity) are taken over the last step: the model's ``u_prev`` holds u_{n-1} and its
``dt`` the last step, so the slip-rate regularised friction -tau w/sqrt(|w|^2 + v_eps^2) acts
on the relative velocity w of the last step.

Tools move with their motion tables; force-controlled tools (blank holders) solve their
travel at every step so that their normal force equals the target (the implicit
semantics). Prescribed displacements (Dirichlet conditions) are imposed on u_{n+1}.

The step is dt = safety * 2 / omega_max from the element estimate of
``explicit/stable_step.py``, recomputed every ``stable_step_every`` steps; ``step()``
refuses a step above the estimate.

Energy bookkeeping (every step, local sums): kinetic energy, the work of every group of
forces on the blank over the step (-R_k . (u_{n+1} - u_{n-1})/2), and the work of the
tools' presses (F . m (s_{n+1} - s_{n-1})/2). ``energy_balance()`` combines them with the
stored elastic energy (membrane + bending, evaluated from the energy functionals).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from drape_fenicsx.explicit.forces import ExplicitForces
from drape_fenicsx.explicit.stable_step import nodal_omega2, shape_gradients, stable_time_step
from drape_fenicsx.forms.quadrature import dx_vertex


@dataclass
class ExplicitSettings:
    """Options of the explicit driver (``[solver.explicit]`` in a case file)."""

    mass_scaling: float = 1.0e4
    time_step_safety: float = 0.8
    contact_damping_ratio: float = 0.2
    screening_margin_mm: float = 0.25
    stable_step_every: int = 200
    ply_contact_repair_fraction: float = 0.1


class StableStepError(RuntimeError):
    """A requested step exceeds the stable limit."""


class ExplicitDriver:
    """Integrates ``model`` in time (see the module docstring)."""

    def __init__(self, model, settings: ExplicitSettings | None = None):
        self.model = model
        self.settings = s = settings or ExplicitSettings()
        ply = model.ply
        if not ply.has_mass:
            raise ValueError("the explicit scheme needs the areal weight of every ply (areal_weight_g_m2 > 0)")
        self.comm = model.comm
        # nodal areal density (scaled) and lumped mass
        P1 = fem.functionspace(ply.mesh, ("Lagrange", 1))
        q = ufl.TestFunction(P1)
        rho = ply.areal_mass
        mvec = fem.assemble_vector(fem.form(s.mass_scaling * rho * q * dx_vertex(ply.mesh),
                                            jit_options=model.jit_options))
        from dolfinx import la

        mvec.scatter_reverse(la.InsertMode.add)
        mvec.scatter_forward()
        self.mass = mvec.array.copy()
        self.forces = ExplicitForces(model, screening_margin_mm=s.screening_margin_mm,
                                     repair_fraction=s.ply_contact_repair_fraction)
        lay = self.layout = self.forces.layout
        rho_nodes = self.mass / lay.lumped_area
        if s.contact_damping_ratio > 0:
            for tc in self.forces.tools:
                tc.damping_ratio = s.contact_damping_ratio
                tc.damping_coefficient = s.contact_damping_ratio * 2.0 * np.sqrt(float(tc.tt.k_n) * rho_nodes)
        self.rho_nodes = rho_nodes
        n = lay.n_owned
        self.u = ply.u.x.array.reshape(-1, 3)
        self.u_prev = ply.u_prev.x.array.reshape(-1, 3)
        self.v = np.zeros((lay.n_local, 3))  # v_{n-1/2}
        self.free = np.ones((n, 3), dtype=bool)
        self._bc = self._dirichlet_dofs()
        for nodes, comp, _ in self._bc:
            own = nodes[nodes < n]
            self.free[own, comp] = False
        self.time = model.time
        self.steps = 0
        self.dt = None
        self.dt_prev = None
        self._dN = shape_gradients(lay, self.forces.X)
        self._fibre_dirs, self._stiffness = self._element_stiffness()
        self._contact_stiffness = max([float(tt.k_n) for tt in model.tool_terms] +
                                      ([model.ply_contact.k_n] if model.ply_contact is not None else []),
                                      default=0.0)
        self.dt_stable = None
        self.update_stable_step()
        # work done on the blank by each group of forces, by the tool presses, at prescribed DOFs (N mm, this rank)
        self.work = {k: 0.0 for k in (*ExplicitForces.GROUPS, "press", "bc", "contact_damping")}
        self.kinetic_local = 0.0
        self.internal_energy_start = 0.0  # (set by start(); restored on resume)
        self.timings = {"forces": 0.0, "force_control": 0.0, "step": 0.0}
        # what the implicit summary reads from its solver
        self.total_iterations = 0
        self.relaxed_increments = 0
        self.dt_first = self.dt_stable
        self.dt_min = self.dt_stable
        self._started = False

    # ------------------------------------------------------------------ set-up helpers
    def _element_stiffness(self):
        """(fibre directions per cell (nc, F, 2) or None, tension stiffness per cell (nc,))."""
        ply, lay = self.model.ply, self.layout
        nc = lay.n_cells_local
        layers = ply.layers
        stiff = np.array([l.material.max_membrane_stiffness() for l in layers])[ply.cell_layer[:nc]]
        dirs = np.asarray(ply.fibre_dirs_layers)[ply.cell_layer[:nc]]
        if not all(self._has_fibres(l.material) for l in layers):
            dirs = None
        return dirs, stiff

    def _nodal_omega2(self):
        x = self.forces.X + self.u
        return nodal_omega2(self.layout, self._dN, x, self._fibre_dirs, self._stiffness, self.mass,
                            self._contact_stiffness)

    @staticmethod
    def _has_fibres(material) -> bool:
        return hasattr(material, "tension") or hasattr(material, "fibre_stiffness")

    def _dirichlet_dofs(self):
        """[(local nodes, component, callable t -> values (len(nodes),))] of the prescribed DOFs."""
        out = []
        X = self.forces.X
        for cond in self.model.dirichlet:
            nodes = np.asarray(cond.nodes, dtype=np.int64)
            for j, comp in enumerate(cond.components):
                if cond.nodal_value is not None:
                    def f(t, cond=cond, nodes=nodes, j=j):
                        return np.asarray(cond.nodal_value(t, X[nodes]), float).reshape(len(nodes), -1)[:, cond.components[j]]
                else:
                    def f(t, cond=cond, nodes=nodes, j=j):
                        val = 0.0 if cond.value is None else float(np.atleast_1d(cond.value(t))[j])
                        return np.full(len(nodes), val)
                out.append((nodes, comp, f))
        return out

    def update_stable_step(self) -> float:
        """Stable step from the element estimate at the current state (collective)."""
        self.omega2_nodes = self._nodal_omega2()
        self.dt_stable = stable_time_step(self.omega2_nodes, self.layout, self.settings.time_step_safety)
        self.dt_min = min(getattr(self, "dt_min", self.dt_stable), self.dt_stable)
        return self.dt_stable

    # ------------------------------------------------------------------ stepping
    def _tools_at(self, t, dt=None):
        """Tool travels and target forces at time t, reached by a step of length dt."""
        for tt in self.model.tool_terms:
            if tt.tool.control == "displacement":
                tt.s.value = tt.tool.travel_at(t)
            tt.target_force = tt.tool.force_at(t)
        self.forces.start_step(t, (self.dt_prev or 0.0) if dt is None else dt)

    def start(self):
        """Initial state: at rest, u_{-1} = u_0 (call once, before the first step)."""
        m = self.model
        self.u_prev[:] = self.u
        self.internal_energy_start = self.forces.internal_energy()
        self._tools_at(self.time)
        for tt in m.tool_terms:
            tt.s_prev.value = float(tt.s.value)
        if self.forces.ply_contact is not None:
            self.forces.ply_contact.start(self.u)
        self._started = True

    def step(self, dt: float):
        """Advance one step of length dt from self.time (collective)."""
        if not self._started:
            self.start()
        if dt > self.dt_stable * (1 + 1e-12):
            raise StableStepError(f"time step {dt:.3g} s exceeds the stable limit {self.dt_stable:.3g} s")
        m, lay, fz = self.model, self.layout, self.forces
        n = lay.n_owned
        dt_prev = self.dt_prev if self.dt_prev is not None else dt
        m.dt.value = dt_prev
        t0 = time.perf_counter()
        x = fz.X + self.u
        for tc in fz.tools:  # force control: the holder's travel at t_n
            if tc.force_control:
                tc.solve_travel(x)
        t1 = time.perf_counter()
        R = fz.evaluate(velocity=self.v)
        t2 = time.perf_counter()
        a = -R / self.mass[:n, None]
        a *= self.free
        dt_avg = 0.5 * (dt_prev + dt)
        v_new = self.v[:n] + dt_avg * a
        u_new = self.u[:n] + dt * v_new
        t_new = self.time + dt
        for nodes, comp, f in self._bc:
            own = nodes < n
            u_new[nodes[own], comp] = f(t_new)[own]
            v_new[nodes[own], comp] = (u_new[nodes[own], comp] - self.u[nodes[own], comp]) / dt
        s_n = [float(tt.s.value) for tt in m.tool_terms]
        s_prev = [float(tt.s_prev.value) for tt in m.tool_terms]
        self._tools_at(t_new, dt)
        self._book_work(R, u_new, v_new, dt_avg, s_n, s_prev)
        # advance
        self.u_prev[:] = self.u
        self.u[:n] = u_new
        lay.owners_to_ghosts(self.u)
        self.v[:n] = v_new
        self.kinetic_local = 0.5 * float((self.mass[:n, None] * v_new**2).sum())
        for tt, s in zip(m.tool_terms, s_n):
            tt.s_prev.value = s
        self.time = t_new
        self.dt_prev = dt
        self.steps += 1
        motion = float(np.abs(u_new - self.u_prev[:n]).max(initial=0.0))  # this rank's
        for tc in fz.tools:
            tc.note_motion(motion)
        if fz.ply_contact is not None:
            fz.ply_contact.note_motion(motion)
        if self.steps % self.settings.stable_step_every == 0:
            self.update_stable_step()
        t3 = time.perf_counter()
        self.timings["force_control"] += t1 - t0
        self.timings["forces"] += t2 - t1
        self.timings["step"] += t3 - t0
        return motion

    def _book_work(self, R, u_new, v_new, dt_avg, s_n, s_prev):
        """Work of the step (forces at t_n on (u_{n+1} - u_{n-1})/2), this rank."""
        n = self.layout.n_owned
        du2 = 0.5 * (u_new - self.u_prev[:n])
        P = self.forces.parts
        for g, arr in P.items():
            self.work[g] -= float(np.vdot(arr, du2))
        # the presses: the force of each tool on the blank times the tool's travel
        for tc, tt, sn, sp in zip(self.forces.tools, self.model.tool_terms, s_n, s_prev):
            ds = 0.5 * (float(tt.s.value) - sp) if tt.tool.control == "displacement" else sn - sp
            self.work["press"] += float(np.dot(tc.force_local, tc.direction)) * ds
        # dissipated by the contact damping (part of the tools' interface energy), this rank
        self.work["contact_damping"] += self.forces.damping_power * dt_avg
        if self._bc:
            # reaction of the supports at prescribed DOFs: f = M a + R
            react = np.zeros((n, 3))
            acc = (v_new - self.v[:n]) / dt_avg
            for nodes, comp, _ in self._bc:
                own = nodes[nodes < n]
                react[own, comp] = self.mass[own] * acc[own, comp] + R[own, comp]
            self.work["bc"] += float(np.vdot(react, du2))

    def energy_balance(self) -> dict:
        """Energies and works since the start (N mm, global; collective)."""
        comm = self.comm
        w = {k: comm.allreduce(v, op=MPI.SUM) for k, v in self.work.items()}
        kinetic = self.kinetic_energy()
        internal = self.forces.internal_energy() - self.internal_energy_start
        external = w["press"] + w["body"] + w["bc"]
        # energy that went into the interfaces (friction, penalty springs, contact damping) and dampers
        tool_interfaces = w["press"] - w["tools"]
        ply_interfaces = -w["ply_contact"]
        damping = -w["damping"]
        dissipated = tool_interfaces + ply_interfaces + damping
        # body: gravity and pressure are external work; viscous/rate membrane terms dissipate
        # (their work is in w["body"] with the loads; see ExplicitForces.evaluate)
        balance = external - (internal + kinetic + dissipated)
        scale = max(abs(external), internal + kinetic + abs(dissipated), 1e-12)
        return {"external_work_Nmm": external, "internal_energy_Nmm": internal, "kinetic_energy_Nmm": kinetic,
                "dissipated_Nmm": dissipated, "tool_interfaces_Nmm": tool_interfaces,
                "ply_interfaces_Nmm": ply_interfaces, "damping_Nmm": damping,
                "elastic_work_Nmm": w["elastic"], "balance_error": balance / scale}

    def kinetic_energy(self) -> float:
        return self.layout.sum(self.kinetic_local)

    def finite(self) -> bool:
        """Whether the state is finite on every rank (collective)."""
        n = self.layout.n_owned
        ok = bool(np.isfinite(self.u[:n]).all() and np.isfinite(self.v[:n]).all())
        return bool(self.comm.allreduce(ok, op=MPI.LAND))

    def refresh(self):
        """Re-screen the tool candidates and re-pair the plies at the current state (a checkpoint
        is written right after, and a resumed run starts with the same refresh)."""
        x = self.forces.X + self.u
        for tc in self.forces.tools:
            tc.screen(x)
        if self.forces.ply_contact is not None:
            self.forces.ply_contact.request_pairing()

    # ------------------------------------------------------------------ state
    _SCALARS = ("time", "steps", "dt_prev", "dt_stable", "dt_first", "dt_min", "kinetic_local",
                "internal_energy_start")

    def state(self):
        from drape_fenicsx.terms import State

        st = State(scalars={k: getattr(self, k) for k in self._SCALARS})
        st.scalars["work"] = dict(self.work)
        st.scalars["timings"] = dict(self.timings)
        st.scalars["time_step_safety"] = self.settings.time_step_safety
        st.nodal["velocity_half_step"] = (self.model.ply.V, self.v)
        b = self.forces.bending
        if b is not None:  # a rate-dependent bending law needs the curvature of the last step
            st.nodal["bending_curvature_last_step"] = (self.model.ply.V, b.kappa_prev)
            st.scalars["bending_last_step_s"] = b.dt
        return st

    def restore(self, state):
        for k in self._SCALARS:
            setattr(self, k, state.scalars[k])
        self.work.update(state.scalars["work"])
        self.timings.update(state.scalars["timings"])
        self.settings.time_step_safety = state.scalars["time_step_safety"]
        self.v[:] = np.asarray(state.nodal["velocity_half_step"][1]).reshape(-1, 3)
        b = self.forces.bending
        if b is not None and "bending_curvature_last_step" in state.nodal:
            b.kappa_prev = np.asarray(state.nodal["bending_curvature_last_step"][1]).reshape(-1, 3).copy()
            b.dt = state.scalars["bending_last_step_s"]
        self._started = True
        if self.forces.ply_contact is not None:
            self.forces.ply_contact.start(self.u_prev)
        self.refresh()

    def snapshot(self):
        """In-memory copy of the state (to return to after an instability)."""
        tools = [(float(tt.s.value), float(tt.s_prev.value)) for tt in self.model.tool_terms]
        b = self.forces.bending
        bending = None if b is None else (b.kappa_prev.copy(), b.dt)
        return (self.u.copy(), self.u_prev.copy(), self.v.copy(), {k: getattr(self, k) for k in self._SCALARS},
                dict(self.work), tools, bending)

    def restore_snapshot(self, snap):
        u, up, v, scalars, work, tools, bending = snap
        if bending is not None:
            self.forces.bending.kappa_prev, self.forces.bending.dt = bending[0].copy(), bending[1]
        self.u[:] = u
        self.u_prev[:] = up
        self.v[:] = v
        for k, val in scalars.items():
            setattr(self, k, val)
        self.work = dict(work)
        for tt, (s, sp) in zip(self.model.tool_terms, tools):
            tt.s.value, tt.s_prev.value = s, sp
        if self.forces.ply_contact is not None:
            self.forces.ply_contact.start(self.u_prev)
        self.refresh()
