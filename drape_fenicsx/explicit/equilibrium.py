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
  increment cut to a quarter (twice by default), and then followed by a continuation in pseudo
  time (below) at the full increment; if that does not reach equilibrium either, the explicit
  state stays the result and the report says so.

Continuation in pseudo time (pseudo-transient continuation, Kelley & Keyes 1998, with the
switched evolution relaxation of Mulder & van Leer 1985): the same increment, but each pseudo
step solves R(u) + k (u - u_a) = 0 by Newton, u_a the state of the step before (the
``PseudoTimeTerm`` of the model). A stiff k makes each step a small, well-posed move (the
proximal point of backward Euler in pseudo time); k follows the static residual, k_n+1 = k_n
|R_n| / |R_n-1|, and is at least halved after a step that lowered |R| and took Newton at most 5
iterations, so that it vanishes as the state comes to rest; below 1e-6 of its start value the
step is plain Newton. The continuation ends at rest: when a plain Newton step converges or the
static residual |R| is below the residual the implicit solver accepts for an increment
(``[solver] relaxed_residual_N``). A step that fails is retried with 10 k, unless its last
iterate lowered the static residual by 10 % (then it is kept, the next step starts there with 2
k). At most 400 Newton iterations in all (``pseudo_iterations``: ``[solver.explicit]
equilibrium_continuation_iterations``), which is what the continuation costs, and as many
steps (``pseudo_steps``; an earlier limit of 60 steps ended three woven double-dome checks
before their Newton budget, one of them, [0/90/0] at 7.5 mm, with its residual still falling
steadily). When the continuation ends without reaching rest, the explicit state is restored
and stays the result; the report gives the lowest static residual the continuation reached,
and ``final_check`` adds what that state changes against the explicit one (largest nodal move,
max shear angle, draw-in) and where its residual sits, so that a check that stalls close to
rest still says how far the explicit result is from a nearly static one. There is no stop on
stagnation: a check that did converge (the 20 mm [+-45/90/+-45] double dome) held its lowest
residual within 10 % for 20 steps, while its residual rose 4.6-fold, before it fell to rest.
Friction keeps its history through the steps: the slip of the increment is measured from the
explicit state in all of them.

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


TOP_NODES = 10  # the residual's share on this many of the largest nodal forces is reported
SHARE_KEY = f"share_of_residual_squared_on_{TOP_NODES}_largest_nodes"


class ImplicitEquilibrium:
    """Quasi-static increments with the tools at rest, by the implicit solver of ``model``."""

    def __init__(self, model, petsc_options=None, dt: float = 0.01, relaxed_residual: float = 1e-3,
                 cutbacks: int = 2, pseudo_steps: int = 400, pseudo_iterations: int = 400):
        self.model = model
        self.dt = float(dt)
        self.cutbacks = int(cutbacks)  # retries of the final check at dt / 4, dt / 16, ...
        self.pseudo_steps = int(pseudo_steps)  # most pseudo-time steps of the final check ...
        self.pseudo_iterations = int(pseudo_iterations)  # ... and most Newton iterations in them
        self.petsc_options = dict(petsc_options or {})
        self.relaxed_residual = float(relaxed_residual)
        self.lowest_state = None  # of the last continuation (``solve_by_continuation``)
        self._solver = None

    @property
    def solver(self):
        if self._solver is None:  # compiled on first use (the Jacobian forms)
            from drape_fenicsx.solver import FormingSolver

            self._solver = FormingSolver(self.model, self.petsc_options, relaxed_residual=self.relaxed_residual)
        return self._solver

    def _static_residual(self):
        """The residual at the model's current state with the prescribed DOFs' rows set to the
        error of their condition (a new PETSc vector the caller destroys; collective)."""
        solver, model = self.solver, self.model
        b = solver.residual_vector()
        fem_petsc.set_bc(b, model.bcs, x0=solver.problem.x, alpha=-1.0)
        return b

    def residual_norm(self) -> float:
        """2-norm of the residual at the model's current state (N; collective)."""
        b = self._static_residual()
        norm = b.norm()
        b.destroy()
        return float(norm)

    def residual_where(self) -> dict:
        """Where the static residual of the current state sits (collective): the largest nodal
        out-of-balance force (N), its node (ply, reference and current position, mm) and the
        share of |R|^2 on the ``TOP_NODES`` largest nodes; a residual on a few nodes is a local
        obstacle (a fold, a node between stick and slip), one spread over the blank is not."""
        from drape_fenicsx.postprocess.layers import layers_of

        model, comm = self.model, self.model.comm
        b = self._static_residual()
        f = np.linalg.norm(b.array_r.reshape(-1, 3), axis=1)
        b.destroy()
        total2 = comm.allreduce(float(f @ f), op=MPI.SUM)
        largest = np.sort(np.concatenate(comm.allgather(np.sort(f)[-TOP_NODES:])))[-TOP_NODES:]
        mine = (-1.0, None, None, None)
        if f.size:
            i = int(np.argmax(f))
            X = model.ply.reference_points()[i]
            x = X + model.ply.u.x.array.reshape(-1, 3)[i]
            layers = layers_of(model)
            mine = (float(f[i]), layers.names[layers.node_layer[i]], X.tolist(), x.tolist())
        f_max, ply, X, x = max(comm.allgather(mine), key=lambda m: m[0])
        return {"largest_nodal_N": f_max, "ply": ply, "at_reference_mm": X, "at_current_mm": x,
                SHARE_KEY: float(largest @ largest / total2) if total2 > 0 else None}

    def _hold(self, t: float):
        """One increment ending at t from the current state, at rest, tools held at their
        travel (force-controlled ones solved): the increment of both checks."""
        model = self.model
        model.start_from(model.ply.u.x.array.copy())  # at rest: no predictor, no velocity
        travel = {tt.name: float(tt.s.value) for tt in model.tool_terms}
        for tt in model.tool_terms:
            tt.s_accepted, tt.velocity, tt.time = float(tt.s.value), 0.0, t - self.dt
        model.time = t - self.dt
        model.set_increment(t, self.dt)
        for tt in model.tool_terms:  # held where they are (the start of the increment)
            if tt.tool.control == "displacement":
                tt.s.value = travel[tt.name]
        return travel

    def _put(self, u, travel):
        """Back to nodal state u and tool travels ``travel`` (a force-controlled travel is a
        Newton unknown too)."""
        model = self.model
        model.ply.u.x.array[:] = u
        model.ply.u.x.scatter_forward()
        for tt in model.tool_terms:
            tt.s.value = travel[tt.name]

    def _end(self, t: float, u0, report: dict, t0: float) -> dict:
        model = self.model
        if report["converged"]:
            report["residual_after_N"] = self.residual_norm()
            report["max_displacement_change_mm"] = self._largest_move(model.ply.u.x.array, u0)
        else:  # back at the start state: its residual is that of the state the check leaves
            report["residual_after_N"] = report["residual_before_N"]
        model.ply.u_prev.x.array[:] = model.ply.u.x.array
        model.time = t
        report["wall_time_s"] = time.perf_counter() - t0
        return report

    def solve_at_rest(self, t: float) -> dict:
        """Newton for one increment at time t from the current state, tools held at their
        travel (force-controlled ones solved); the state is left converged (or restored)."""
        t0 = time.perf_counter()
        u0 = self.model.ply.u.x.array.copy()
        travel = self._hold(t)
        before = self.residual_norm()
        ok, its, reason = self.solver.solve()
        report = {"converged": bool(ok), "newton_iterations": int(its), "reason": int(reason),
                  "increment_s": self.dt, "residual_before_N": before}
        if not ok:
            self._put(u0, travel)
        return self._end(t, u0, report, t0)

    def solve_by_continuation(self, t: float) -> dict:
        """The increment of ``solve_at_rest`` reached by continuation in pseudo time (module
        docstring); the state is left at equilibrium, or restored when it is not reached."""
        model, solver = self.model, self.solver
        pt = model.pseudo_time_term
        t0 = time.perf_counter()
        u0 = model.ply.u.x.array.copy()
        travel0 = self._hold(t)
        r_prev = r_best = before = self.residual_norm()
        where_before = self.residual_where()
        self.lowest_state = None  # (static residual, nodal state, travels) of the lowest residual reached
        k = k0 = model.auto_penalty(1.0)  # as stiff as the tool contact: the first moves are small
        k_last, steps, ok = k, [], False
        try:
            for _ in range(self.pseudo_steps):
                if sum(st["newton_iterations"] for st in steps) >= self.pseudo_iterations:
                    break
                anchor = model.ply.u.x.array.copy()
                travel = {tt.name: float(tt.s.value) for tt in model.tool_terms}
                pt.anchor.x.array[:] = anchor
                pt.stiffness.value = k
                ok_k, its, _ = solver.solve()
                pt.stiffness.value = 0.0
                if not ok_k:
                    # an unconverged step that still lowered the static residual is kept (the
                    # next step starts from it); otherwise back, with a stiffer k
                    finite = model.comm.allreduce(bool(np.all(np.isfinite(model.ply.u.x.array))), op=MPI.LAND)
                    r = self.residual_norm() if finite and solver.last_domain_error is None else math.nan
                    kept = bool(r < 0.9 * r_prev)
                    steps.append({"stiffness_N_mm3": k, "newton_iterations": int(its), "converged": False,
                                  "kept": kept, "residual_N": r if kept else None})
                    if kept:  # and a stiffer k for the next step, which was hard
                        self._note_lowest(r, r_best)
                        r_prev = r_best = min(r_best, r)
                        k = 2.0 * (k if k > 0 else k_last)
                    else:
                        self._put(anchor, travel)
                        k = 10.0 * (k if k > 0 else k_last)
                    continue
                r = self.residual_norm()
                self._note_lowest(r, r_best)
                r_best = min(r_best, r)
                steps.append({"stiffness_N_mm3": k, "newton_iterations": int(its), "converged": True,
                              "residual_N": r})
                # at rest: a plain Newton step converged, or the static residual is as small as
                # the implicit solver accepts at the end of an increment
                if k == 0.0 or r <= max(self.relaxed_residual, solver.atol):
                    ok = True
                    break
                # SER, and at least halved after an easy step (a slowly creeping soft mode
                # would otherwise keep k, and the steps short, for ever)
                ratio = min(max(r / r_prev, 0.1), 10.0)
                k_last = k
                k *= min(ratio, 0.5) if (its <= 5 and ratio < 1.0) else ratio
                if k < 1e-6 * k0:
                    k = 0.0
                r_prev = r
        finally:
            pt.stiffness.value = 0.0
        report = {"converged": ok, "newton_iterations": sum(st["newton_iterations"] for st in steps),
                  "pseudo_time_steps": steps, "increment_s": self.dt, "residual_before_N": before,
                  "lowest_residual_N": r_best, "residual_where_before": where_before}
        if not ok:
            if self.lowest_state is not None:
                report["lowest_residual_state"] = {"residual_N": self.lowest_state[0]}
            self._put(u0, travel0)
        return self._end(t, u0, report, t0)

    def _largest_move(self, u, u0) -> float:
        """Largest nodal distance (mm) between the nodal states u and u0 (collective)."""
        model = self.model
        du = (u - u0).reshape(-1, 3)[: model.ply.V.dofmap.index_map.size_local]
        return model.comm.allreduce(float(np.linalg.norm(du, axis=1).max(initial=0.0)), op=MPI.MAX)

    def _note_lowest(self, r: float, r_best: float):
        """Keep the current state if its static residual r is the lowest of the continuation."""
        if r < r_best:
            self.lowest_state = (r, self.model.ply.u.x.array.copy(),
                                 {tt.name: float(tt.s.value) for tt in self.model.tool_terms})

    def _describe_lowest_state(self, report: dict, before: dict, sim):
        """The continuation's lowest-residual state against the explicit one, the current state
        (``before``: its max shear and draw-in): largest nodal move, changes of max shear and
        draw-in, where its residual sits. The explicit state is put back."""
        model = self.model
        u_explicit = model.ply.u.x.array.copy()
        travel = {tt.name: float(tt.s.value) for tt in model.tool_terms}
        self._put(self.lowest_state[1], self.lowest_state[2])  # in the increment the check held
        low = report["lowest_residual_state"]
        low["max_displacement_change_mm"] = self._largest_move(self.lowest_state[1], u_explicit)
        low["max_shear_change_deg"] = model.max_shear_angle_deg() - before["max_shear_angle_deg"]
        low["draw_in_max_change_mm"] = sim.draw_in.update()["max_mm"] - before["draw_in"]["max_mm"]
        low["residual_where"] = self.residual_where()
        self._put(u_explicit, travel)
        model.ply.u_prev.x.array[:] = model.ply.u.x.array

    def final_check(self, sim) -> dict:
        """The end-of-run check of an ``ExplicitSimulation`` (module docstring)."""
        model, driver = self.model, sim.driver
        before = {"max_shear_angle_deg": model.max_shear_angle_deg(), "draw_in": sim.draw_in.update()}
        # a Newton that fails is cut back like an implicit increment: a shorter increment makes
        # the regularised stick stiffer, which Newton from a dynamic state may need; then the
        # continuation in pseudo time, at the full increment
        dt0, attempts, t_start = self.dt, [], time.perf_counter()
        try:
            for k in range(self.cutbacks + 1):
                self.dt = dt0 / 4**k
                report = self.solve_at_rest(driver.time)
                attempts.append({"method": "Newton", "increment_s": self.dt, "converged": report["converged"],
                                 "newton_iterations": report["newton_iterations"]})
                if report["converged"]:
                    break
        finally:
            self.dt = dt0
        if not report["converged"] and model.pseudo_time_term is not None and self.pseudo_iterations > 0:
            report = self.solve_by_continuation(driver.time)
            attempts.append({"method": "pseudo-time continuation", "increment_s": self.dt,
                             "converged": report["converged"], "newton_iterations": report["newton_iterations"],
                             "steps": len(report["pseudo_time_steps"])})
        report["attempts"] = attempts
        report["wall_time_s"] = time.perf_counter() - t_start
        if report["converged"]:
            after = {"max_shear_angle_deg": model.max_shear_angle_deg(), "draw_in": sim.draw_in.update()}
            report["max_shear_change_deg"] = after["max_shear_angle_deg"] - before["max_shear_angle_deg"]
            report["draw_in_max_change_mm"] = after["draw_in"]["max_mm"] - before["draw_in"]["max_mm"]
            report["result"] = "equilibrated state" + (
                f" (pseudo-time continuation, {len(report['pseudo_time_steps'])} steps)"
                if "pseudo_time_steps" in report else "")
        else:
            report["result"] = "explicit state (neither Newton nor the continuation reached equilibrium)"
            if "lowest_residual_state" in report:
                self._describe_lowest_state(report, before, sim)
        return report

    def destroy(self):
        if self._solver is not None:
            self._solver.destroy()
            self._solver = None
