"""Implicit equilibrium of the blank at the start and the end of an explicit run.

The explicit state is dynamic: inertia, damping and the interval-averaged contact forces carry
it. Newton (the implicit ``FormingSolver`` of the same model, SNES) is used twice, each time for
one quasi-static increment with the tools at rest:

* at the start, so that the run does not begin with an impulse: the blank settles under
  gravity and the force-controlled holders before anything moves (the implicit path does the
  same in its first increment), and the explicit integration starts from that state at rest;
* at the end of the stroke (the trust check): Newton from the explicit state. The report gives
  the residual before (the out-of-balance force of the explicit state, N) and after, the change
  of the maximum shear angle and of the draw-in the equilibration causes, and the equilibrated
  state becomes the result of the run. A Newton that does not converge is retried with the
  increment cut to a quarter (twice by default); if none converges the explicit state stays the
  result and the report says so.

Friction in such an increment: the slip starts at zero, so the friction forces of the explicit
state (which slid) first vanish and are rebuilt as stick forces from the small slips Newton
finds; the increment is short (``dt``) so that the regularised stick is stiff.
"""

from __future__ import annotations

import math
import time

import numpy as np
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI


class ImplicitEquilibrium:
    """Quasi-static increments with the tools at rest, by the implicit solver of ``model``."""

    def __init__(self, model, petsc_options=None, dt: float = 0.01, relaxed_residual: float = 1e-3,
                 cutbacks: int = 2):
        self.model = model
        self.dt = float(dt)
        self.cutbacks = int(cutbacks)  # retries of the final check at dt / 4, dt / 16, ...
        self.petsc_options = dict(petsc_options or {})
        self.relaxed_residual = float(relaxed_residual)
        self._solver = None

    @property
    def solver(self):
        if self._solver is None:  # compiled on first use (the Jacobian forms)
            from drape_fenicsx.solver import FormingSolver

            self._solver = FormingSolver(self.model, self.petsc_options, relaxed_residual=self.relaxed_residual)
        return self._solver

    def residual_norm(self) -> float:
        """2-norm of the residual at the model's current state (N; collective)."""
        solver, model = self.solver, self.model
        b = solver.residual_vector()
        fem_petsc.set_bc(b, model.bcs, x0=solver.problem.x, alpha=-1.0)
        norm = b.norm()
        b.destroy()
        return float(norm)

    def solve_at_rest(self, t: float) -> dict:
        """Newton for one increment at time t from the current state, tools held at their
        travel (force-controlled ones solved); the state is left converged (or restored)."""
        model = self.model
        t0 = time.perf_counter()
        u0 = model.ply.u.x.array.copy()
        model.start_from(u0)  # at rest: no predictor, no velocity
        travel = {tt.name: float(tt.s.value) for tt in model.tool_terms}
        for tt in model.tool_terms:
            tt.s_accepted, tt.velocity, tt.time = float(tt.s.value), 0.0, t - self.dt
        model.time = t - self.dt
        solver = self.solver
        model.set_increment(t, self.dt)
        for tt in model.tool_terms:  # held where they are (the start of the increment)
            if tt.tool.control == "displacement":
                tt.s.value = travel[tt.name]
        before = self.residual_norm()
        ok, its, reason = solver.solve()
        report = {"converged": bool(ok), "newton_iterations": int(its), "reason": int(reason),
                  "increment_s": self.dt, "residual_before_N": before}
        if ok:
            report["residual_after_N"] = self.residual_norm()
            du = (model.ply.u.x.array - u0).reshape(-1, 3)[: model.ply.V.dofmap.index_map.size_local]
            report["max_displacement_change_mm"] = model.comm.allreduce(
                float(np.linalg.norm(du, axis=1).max(initial=0.0)), op=MPI.MAX)
        else:
            model.ply.u.x.array[:] = u0
            model.ply.u.x.scatter_forward()
            for tt in model.tool_terms:  # (a force-controlled travel is a Newton unknown too)
                tt.s.value = travel[tt.name]
            report["residual_after_N"] = math.nan
        model.ply.u_prev.x.array[:] = model.ply.u.x.array
        model.time = t
        report["wall_time_s"] = time.perf_counter() - t0
        return report

    def final_check(self, sim) -> dict:
        """The end-of-run check of an ``ExplicitSimulation`` (module docstring)."""
        model, driver = self.model, sim.driver
        before = {"max_shear_angle_deg": model.max_shear_angle_deg(), "draw_in": sim.draw_in.update()}
        # a Newton that fails is cut back like an implicit increment: a shorter increment makes
        # the regularised stick and the inertia stiffer, which Newton from a dynamic state needs
        dt0, attempts, t_start = self.dt, [], time.perf_counter()
        try:
            for k in range(self.cutbacks + 1):
                self.dt = dt0 / 4**k
                report = self.solve_at_rest(driver.time)
                attempts.append({"increment_s": self.dt, "converged": report["converged"],
                                 "newton_iterations": report["newton_iterations"]})
                if report["converged"]:
                    break
        finally:
            self.dt = dt0
        report["attempts"] = attempts
        report["wall_time_s"] = time.perf_counter() - t_start
        if report["converged"]:
            after = {"max_shear_angle_deg": model.max_shear_angle_deg(), "draw_in": sim.draw_in.update()}
            report["max_shear_change_deg"] = after["max_shear_angle_deg"] - before["max_shear_angle_deg"]
            report["draw_in_max_change_mm"] = after["draw_in"]["max_mm"] - before["draw_in"]["max_mm"]
            report["result"] = "equilibrated state"
        else:
            report["result"] = "explicit state (Newton did not converge)"
        return report

    def destroy(self):
        if self._solver is not None:
            self._solver.destroy()
            self._solver = None
