"""Newton solver: PETSc SNES (Newton + backtracking line search) with MUMPS by default.

Built on ``dolfinx.fem.petsc.NonlinearProblem`` (which owns the SNES, the compiled forms
and the vectors). Two things a plain UFL Jacobian cannot hold are added here:

* the nodal-curvature bending stiffness B^T (H/m) B (``BendingOperator``), summed into a
  Jacobian with the wider two-ring pattern;
* force-controlled tools (blank holders): the tool travel s_k is eliminated exactly in
  every residual evaluation (its contact force equals the target), which adds the
  rank-one term -c_k b_k^T / d_k per tool to the Jacobian (c = dR/ds, b = dG/du,
  d = dG/ds). It is applied by a Woodbury correction around the LU factorisation, so
  Newton stays exact and the sparse matrix keeps its pattern.

PETSc options (prefix ``drape_``) can be overridden from the case file
(``[solver.petsc_options]``). MUMPS factorises in parallel with dynamic scheduling, so on
several ranks two runs of one case differ at round-off (and a forming run, with its contact
changes, then takes another path); ``[solver] reproducible = true`` selects SuperLU_DIST
(``lu_options``), whose results are identical run to run.

Failures: ``solve()`` returns ``ok = False`` only when Newton does not converge (SNES
divergence, a non-finite iterate, a singular linearisation, a term's domain error); the
stepping then cuts the increment back. An exception raised inside a callback (residual,
Jacobian, the model's ``update_nonlinear_state``) is a bug or a bad set-up, not a convergence
problem: it is raised from ``solve()`` as what it is, on every rank (the residual callback
checks collectively whether any rank failed before it assembles).
"""

from __future__ import annotations

import weakref

import numpy as np
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc

DEFAULT_PETSC_OPTIONS = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "snes_rtol": 1e-9,
    "snes_atol": 1e-8,
    "snes_stol": 1e-14,
    "snes_max_it": 25,
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    "mat_mumps_icntl_14": 80,  # extra workspace: contact changes the fill-in
}

# the LU package of ``[solver] reproducible = true``: same results run to run on any number of
# ranks (MUMPS's parallel factorisation is not bitwise reproducible); about 1.4x the time of
# MUMPS per Newton iteration on the 5 mm double dome (2 ranks)
REPRODUCIBLE_LU = "superlu_dist"


def lu_options(reproducible: bool, petsc_options: dict | None = None) -> dict:
    """PETSc options of a forming solve: the user's ``[solver.petsc_options]`` on top of the LU
    package (MUMPS, or SuperLU_DIST when ``reproducible``)."""
    base = {"pc_factor_mat_solver_type": REPRODUCIBLE_LU} if reproducible else {}
    return {**base, **(petsc_options or {})}


def lu_package(petsc_options: dict | None = None) -> str:
    """The LU package these options select (MUMPS unless they say otherwise)."""
    return str((petsc_options or {}).get("pc_factor_mat_solver_type",
                                         DEFAULT_PETSC_OPTIONS["pc_factor_mat_solver_type"]))


class WoodburyLU:
    """Python PC: LU of the sparse Jacobian A plus rank-k corrections sum c_k v_k^T."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.C: list = []  # PETSc Vecs
        self.Vt: list = []
        self.inner = None

    def setUp(self, pc):
        A, P = pc.getOperators()
        if self.inner is None:
            self.inner = PETSc.KSP().create(pc.comm)
            self.inner.setOptionsPrefix(self.prefix)
            self.inner.setType("preonly")
            ipc = self.inner.getPC()
            ipc.setType("lu")
            ipc.setFactorSolverType("mumps")
            self.inner.setFromOptions()  # (the package of the options, if they name one)
        self.inner.setOperators(A, P)
        self.inner.setUp()
        self.Y = []
        for c in self.C:
            y = c.duplicate()
            self.inner.solve(c, y)
            self.Y.append(y)
        k = len(self.C)
        self.S = np.eye(k)
        for i in range(k):
            for j in range(k):
                self.S[i, j] += self.Vt[i].dot(self.Y[j])

    def apply(self, pc, x, y):
        self.inner.solve(x, y)
        if not self.C:
            return
        w = np.array([vt.dot(y) for vt in self.Vt])
        try:
            z = np.linalg.solve(self.S, w)
        except np.linalg.LinAlgError:  # singular linearisation: the Newton step fails, not the run
            y.set(np.nan)
            return
        for zj, yj in zip(z, self.Y):
            y.axpy(-zj, yj)


class FormingSolver:
    """SNES for a ``FormingModel``."""

    _count = 0

    def __init__(self, model, petsc_options: dict | None = None, prefix: str | None = None,
                 relaxed_residual: float = 0.0, relaxed_after: int = 8):
        """``relaxed_residual`` (N, 0 = off, the default here; forming runs from case files use
        ``[solver] relaxed_residual_N``, default 1e-3 N) / ``relaxed_after``: see
        ``_convergence_test``. Virtual tests and finite-difference calibration keep it off:
        their outputs must be converged to the tight tolerances."""
        self.model = model
        if prefix is None:  # unique per solver: options of one run never leak into the next
            FormingSolver._count += 1
            prefix = f"drape{FormingSolver._count}_"
        self.prefix = prefix
        merged = dict(DEFAULT_PETSC_OPTIONS)
        if lu_package(petsc_options) != "mumps":  # MUMPS's own settings mean nothing to another package
            merged = {k: v for k, v in merged.items() if not k.startswith("mat_mumps_")}
        merged.update(petsc_options or {})
        self._options = PETSc.Options()
        self._options["options_left"] = False  # options of finished solvers are not typos
        for k, val in merged.items():  # kept alive: MUMPS reads its options at factorisation
            self._options[prefix + k] = val
        self._option_keys = [prefix + k for k in merged]
        self.problem = fem_petsc.NonlinearProblem(
            model.residual, model.ply.u, bcs=model.bcs, J=model.jacobian,
            petsc_options_prefix=prefix, jit_options=model.jit_options)
        self.problem.solver.setFromOptions()
        self.snes = self.problem.solver
        self.A = self.problem.A
        self.b = self.problem.b
        self.bc_rows = self._bc_rows()
        self.has_bcs = len(model.bcs) > 0
        self.model.update_nonlinear_state()
        self._assemble_A(self.problem.x)  # (an assembled matrix is needed to build patterns from)
        if model.bending is not None:
            C = model.bending.assemble_stiffness()
            self.J = C.duplicate(copy=True)
            self.J.axpy(1.0, self.A, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        else:
            self.J = self.A
        self.J.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)  # zeroRows keeps the pattern
        self._base = self.J  # pattern without ply-ply contact
        self._contact_pattern = None  # pattern version of the ply-ply contact in self.J
        self.Kc = None
        self.snes.setFunction(_weak(self._residual), self.b)
        self.snes.setJacobian(_weak(self._jacobian), self.J, self.J)
        self.force_tools = model.force_controlled()
        self.woodbury = None
        if self.force_tools:
            pc = self.snes.getKSP().getPC()
            self.woodbury = WoodburyLU(prefix)  # inner LU reads the same (user) options
            pc.setType(PETSc.PC.Type.PYTHON)
            pc.setPythonContext(self.woodbury)
            self._c = [fem_petsc.create_vector(model.ply.V) for _ in self.force_tools]
            self._bvec = [fem_petsc.create_vector(model.ply.V) for _ in self.force_tools]
        self.total_iterations = 0
        self.rtol = float(merged["snes_rtol"])
        self.atol = float(merged["snes_atol"])
        self.max_it = int(merged["snes_max_it"])
        self.relaxed_residual, self.relaxed_after = float(relaxed_residual), int(relaxed_after)
        self.relaxed_increments = 0  # increments accepted by the relaxed criterion
        self._f0 = None
        self.snes.setConvergenceTest(_weak(self._convergence_test))
        self.last_domain_error = None
        self.timings = {"residual": 0.0, "jacobian": 0.0, "solve": 0.0}

    def _bc_rows(self):
        rows = []
        for bc in self.model.bcs:
            dofs, first_ghost = bc.dof_indices()
            rows.append(dofs[:first_ghost])
        if not rows:
            return np.zeros(0, dtype=PETSc.IntType)
        V = self.model.ply.V
        bs = V.dofmap.index_map_bs
        r0 = V.dofmap.index_map.local_range[0] * bs
        return (np.unique(np.concatenate(rows)) + r0).astype(PETSc.IntType)

    # ------------------------------------------------------------------ callbacks
    def _set_state(self, x):
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        fem_petsc.assign(x, self.model.ply.u)

    def _update_collectively(self, x, check_finite: bool):
        """Set the state and update the model; returns (domain error anywhere, non-finite state).

        An exception in the update is raised on every rank after one reduction (a rank that
        raised alone would leave the others waiting in the next collective)."""
        comm = self.model.comm
        self._set_state(x)
        finite = True
        if check_finite:  # a diverged iterate: no update on any rank, the residual is inf
            finite = comm.allreduce(bool(np.all(np.isfinite(self.model.ply.u.x.array))), op=_land())
            if not finite:
                return False, True
        failure = None
        try:
            self.model.update_nonlinear_state()
        except Exception as err:  # noqa: BLE001  (re-raised below, on every rank)
            failure = err
        flags = comm.allreduce((1 if self.model.domain_error else 0) | (2 if failure is not None else 0), op=_bor())
        if flags & 2:
            if failure is not None:
                raise failure
            raise RuntimeError("the model update failed on another rank (see its error)")
        return bool(flags & 1), False

    def _residual(self, snes, x, b):
        import time
        t0 = time.perf_counter()
        domain_error, nonfinite = self._update_collectively(x, check_finite=True)
        with b.localForm() as loc:
            loc.set(0.0)
        if domain_error or nonfinite:
            # outside the domain (e.g. a holder with nothing to press on): an infinite
            # residual makes the line search shorten the step, or Newton stop for a cut-back
            self.last_domain_error = (self.model.domain_error or "a domain error on another rank") if domain_error \
                else "a non-finite Newton iterate"
            with b.localForm() as loc:
                loc.set(np.inf)
            return
        fem_petsc.assemble_vector(b, self.problem.F)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.model.ply_contact is not None:
            self.model.ply_contact.add_residual(b)
        fem_petsc.set_bc(b, self.model.bcs, x0=x, alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        self.timings["residual"] += time.perf_counter() - t0

    def _assemble_A(self, x):
        self.A.zeroEntries()
        fem_petsc.assemble_matrix(self.A, self.problem.J)
        self.A.assemble()

    def _jacobian(self, snes, x, J, P):
        import time
        t0 = time.perf_counter()
        self._update_collectively(x, check_finite=False)
        self._assemble_A(x)
        pc = self.model.ply_contact
        if pc is None and self.model.bending is not None:  # J and C share their pattern
            C = self.model.bending.assemble_stiffness()
            C.copy(self.J, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
            self.J.axpy(1.0, self.A, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        elif pc is not None:  # J = [C] + A + K_contact on the union pattern of this increment
            self.J.zeroEntries()
            if self.model.bending is not None:
                self.J.axpy(1.0, self.model.bending.assemble_stiffness(),
                            structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
            self.J.axpy(1.0, self.A, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
            self.Kc.setValuesCOO(pc.jacobian_values(), addv=PETSc.InsertMode.INSERT_VALUES)
            self.J.axpy(1.0, self.Kc, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        if self.has_bcs:  # collective: every rank calls it, with its own (possibly empty) rows
            self.J.zeroRows(self.bc_rows, diag=1.0)
        if self.force_tools:
            self._force_control_terms()
        self.timings["jacobian"] += time.perf_counter() - t0

    def _force_control_terms(self):
        C, Vt = [], []
        for tt, c, bv in zip(self.force_tools, self._c, self._bvec):
            for vec, form in ((c, tt.c_form), (bv, tt.b_form)):
                with vec.localForm() as loc:
                    loc.set(0.0)
                fem_petsc.assemble_vector(vec, form)
                vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            if self.has_bcs:  # collective, as above
                c.setValues(self.bc_rows, np.zeros(self.bc_rows.size))
                c.assemble()
            d = self.model._sum(tt.dG_form)
            if d > 0:  # tool in contact: s depends on u
                v = bv.copy()
                v.scale(-1.0 / d)
                C.append(c)
                Vt.append(v)
        self.woodbury.C, self.woodbury.Vt = C, Vt

    def _contact_jacobian_pattern(self):
        """New Jacobian matrix for this increment's ply-ply pairing (union with the base pattern)."""
        pc = self.model.ply_contact
        key = pc.pattern_version  # (an id() of a freed array can be reused)
        if key == self._contact_pattern:
            return
        if self.Kc is not None:
            self.Kc.destroy()
        Kc = PETSc.Mat().create(comm=self.model.comm)
        Kc.setSizes(self._base.getSizes())
        Kc.setType(PETSc.Mat.Type.AIJ)
        Kc.setPreallocationCOO(pc.coo_rows, pc.coo_cols)
        Kc.setValuesCOO(np.zeros(pc.coo_rows.size), addv=PETSc.InsertMode.INSERT_VALUES)
        Kc.assemble()
        J = self._base.duplicate(copy=True)
        J.axpy(1.0, Kc, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        J.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        J.setOption(PETSc.Mat.Option.NEW_NONZERO_LOCATION_ERR, True)
        if self.J is not self._base:
            self.J.destroy()
        self.J, self.Kc = J, Kc
        self.snes.setJacobian(_weak(self._jacobian), self.J, self.J)
        self._contact_pattern = key

    def _convergence_test(self, snes, it, norms):
        """SNES's residual tests (atol, rtol x initial residual, max_it), plus a relaxed one.

        Near a contact or stick-slip switch Newton can stagnate with a residual far below any
        physical force (e.g. 1e-4 N against a 60 N holder) but above rtol x ||F0||; the
        line search then crawls with tiny steps. After ``relaxed_after`` iterations a residual
        2-norm below ``relaxed_residual`` (N) is accepted; such increments are counted and
        reported in the run summary.
        """
        fnorm = norms[2]
        R = PETSc.SNES.ConvergedReason
        if it == 0:
            self._f0 = fnorm
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        if fnorm <= self.atol:
            return R.CONVERGED_FNORM_ABS
        if it > 0 and fnorm <= self.rtol * self._f0:
            return R.CONVERGED_FNORM_RELATIVE
        if self.relaxed_residual > 0 and it >= self.relaxed_after and fnorm <= self.relaxed_residual:
            self._relaxed = True
            return R.CONVERGED_FNORM_ABS
        if it >= self.max_it:
            return R.DIVERGED_MAX_IT
        return R.ITERATING

    # ------------------------------------------------------------------ solve
    def solve(self):
        """One nonlinear solve at the current increment. Returns (converged, iterations)."""
        import time
        t0 = time.perf_counter()
        u = self.model.ply.u
        x = self.problem.x
        self.last_domain_error = None
        if self.model.ply_contact is not None:
            self._contact_jacobian_pattern()
        fem_petsc.assign(u, x)
        self._relaxed = False
        try:
            self.snes.solve(None, x)
        except PETSc.Error as err:  # a Python exception in a callback arrives as its cause
            raise (err.__cause__ if err.__cause__ is not None else err)
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        self.total_iterations += its
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        fem_petsc.assign(x, u)
        self.timings["solve"] += time.perf_counter() - t0
        ok = reason > 0 and np.all(np.isfinite(u.x.array))
        if ok:
            self.model.update_nonlinear_state()
            self.relaxed_increments += int(self._relaxed)
        return bool(self.model.comm.allreduce(ok, op=_land())), its, reason

    def state(self):
        """Newton totals (for checkpoints)."""
        from drape_fenicsx.terms import State

        return State(scalars={"total_iterations": self.total_iterations, "timings": dict(self.timings),
                              "relaxed_increments": self.relaxed_increments})

    def restore(self, state):
        self.total_iterations = state.scalars["total_iterations"]
        self.relaxed_increments = state.scalars["relaxed_increments"]
        self.timings.update(state.scalars["timings"])

    def residual_vector(self):
        """The residual at the model's current state, owned rows complete (ply-ply contact
        included, no boundary conditions applied); a new PETSc vector the caller destroys."""
        model = self.model
        b = fem_petsc.create_vector(model.ply.V)
        model.update_nonlinear_state()
        fem_petsc.assemble_vector(b, self.problem.F)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if model.ply_contact is not None:
            model.ply_contact.add_residual(b)
        return b

    def reaction(self, cond_index: int = None) -> np.ndarray:
        """Internal force summed over the Dirichlet nodes of a condition (N, 3 components)."""
        model = self.model
        b = self.residual_vector()
        n_owned = model.ply.V.dofmap.index_map.size_local
        arr = b.array_r.reshape(-1, 3)
        cond = model.dirichlet[cond_index if cond_index is not None else 0]
        nodes = cond.nodes[cond.nodes < n_owned]
        local = arr[nodes].sum(axis=0)
        b.destroy()
        return model.comm.allreduce(local)

    def destroy(self):
        for k in self._option_keys:
            self._options.delValue(k)
        for mat in {id(m): m for m in (self.J, self._base, self.Kc) if m is not None and m is not self.A}.values():
            mat.destroy()
        if self.model.bending is not None:
            self.model.bending.destroy()


def _weak(method):
    """A callback for PETSc that does not keep its solver alive. PETSc holds its callbacks from C,
    where Python's garbage collector cannot see them: a bound method there makes the solver, its
    model and every mesh of it immortal, and each DOLFINx mesh holds duplicated MPI communicators
    (MPICH has 2048 per process, so a long calibration or test session would run out)."""
    ref = weakref.WeakMethod(method)

    def call(*args):
        return ref()(*args)

    return call


def _lor():
    from mpi4py import MPI

    return MPI.LOR


def _land():
    from mpi4py import MPI

    return MPI.LAND


def _bor():
    from mpi4py import MPI

    return MPI.BOR
