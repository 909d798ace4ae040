"""PETSc assembly of the nodal-curvature bending energy (see forms/bending.py).

Per Newton iterate:
  h   = <b(u), psi>        assembled vector (one Voigt curvature integral per node),
  kappa_a = h_a / m_a,     mu_a = dW/dkappa (nodal moments, a Function in the residual),
  B   = dh/du              rectangular matrix (curvature DOFs x displacement DOFs),
  C   = B^T diag(d2W/dkappa2 / m_a) B   via MatPtAP (pattern reused),
and the full Jacobian is C + A, A holding every UFL term (incl. the geometric part of
bending). The operator is the bending term of a ``FormingModel`` (``drape_fenicsx.terms``): its
``residual`` is the UFL pairing of the frozen moments with the curvature variation. B is assembled into the one-ring pattern of a cell form: the facet kernels also
produce exact zeros for the two apex nodes of each edge, which are dropped, so C has the
two-ring stencil rather than a four-ring one.
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc

from drape_fenicsx.forms.bending import curvature_pairing, lumped_area
from drape_fenicsx.terms.base import State, Term


def _ghost_update_add(vec):
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)


class BendingOperator(Term):
    """Nodal-curvature bending of the plies carried by displacement ``kin.u``.

    Attributes: ``law``, ``D`` (per node), ``m`` (lumped nodal areas), ``kappa`` / ``mu``
    (nodal curvature and moment Functions), ``kappa_prev`` (curvature at the start of the
    increment, for rate and history laws), ``clamp_ds`` (measure of the clamped edges or None),
    ``dt`` (increment length, s).

    Args:
        kin: PlyKinematics of the displacement field.
        law: object with ``evaluate(kappa (N,3), D) -> (W (N,), mu (N,3), H (N,3,3))``
            and attribute ``is_linear``.
        D_nodes: Voigt stiffness per local node (N_local+ghost, 3, 3) in reference axes.
        clamp_ds: ds measure on clamped edges, or None.
    """

    name = "bending"

    def __init__(self, kin, law, D_nodes, clamp_ds=None, jit_options=None):
        u = kin.u
        self.clamp_ds = clamp_ds
        V = u.function_space
        mesh = V.mesh
        self.law = law
        self.T = fem.functionspace(mesh, ("Lagrange", 1, (3,)))
        self.kappa = fem.Function(self.T, name="curvature")
        self.mu = fem.Function(self.T, name="bending_moment")
        tau = ufl.TestFunction(self.T)
        v, du = ufl.TestFunction(V), ufl.TrialFunction(V)

        pairing_tau = curvature_pairing(kin, tau, clamp_ds)
        self._h_form = fem.form(pairing_tau, jit_options=jit_options)
        self._B_form = fem.form(ufl.derivative(pairing_tau, u, du), jit_options=jit_options)
        pairing_mu = curvature_pairing(kin, self.mu, clamp_ds)
        # UFL pieces for the global residual / Jacobian (moments frozen as a coefficient)
        self.residual = ufl.derivative(pairing_mu, u, v)
        self.geometric_jacobian = ufl.derivative(self.residual, u, du)

        q = ufl.TestFunction(fem.functionspace(mesh, ("Lagrange", 1)))
        m_vec = fem_petsc.assemble_vector(fem.form(lumped_area(q), jit_options=jit_options))
        _ghost_update_add(m_vec)
        with m_vec.localForm() as loc:
            self.m = loc.array.copy()
        m_vec.destroy()

        self.D = np.broadcast_to(np.asarray(D_nodes, dtype=float), (self.m.size, 3, 3))
        self._h = fem_petsc.create_vector(self.T)
        # B in the one-ring pattern (see module docstring)
        pattern = ufl.inner(du, tau) * ufl.dx
        self.B = fem_petsc.create_matrix(fem.form(pattern, jit_options=jit_options))
        zero = fem.form(fem.Constant(mesh, 0.0) * pattern, jit_options=jit_options)
        fem_petsc.assemble_matrix(self.B, zero)
        self.B.assemble()
        self.B.setOption(PETSc.Mat.Option.NEW_NONZERO_LOCATION_ERR, False)
        self.B.setOption(PETSc.Mat.Option.NEW_NONZERO_LOCATIONS, False)
        self._W = None
        self.C = None
        self._W_fresh = False
        self.energy_density = np.zeros(self.m.size)
        # state for rate-dependent / history laws: nodal curvature at the start of the increment
        self.kappa_prev = np.zeros((self.m.size, 3))
        self._kappa_accepted = self.kappa_prev.copy()
        self.dt = 1.0

    # ------------------------------------------------------------------ term hooks
    def start_increment(self, t_new, dt):
        self.dt = dt
        self.kappa_prev = self._kappa_accepted.copy()

    def accept(self):
        """Curvatures of the converged state become the accepted ones."""
        self.update()
        self._kappa_accepted = self.kappa.x.array.reshape(-1, 3).copy()

    def state(self) -> State:
        st = State(nodal={"kappa_accepted": (self.T, self._kappa_accepted.reshape(-1, 3)),
                          "kappa_prev": (self.T, self.kappa_prev.reshape(-1, 3))},
                   scalars={"dt": float(self.dt)})
        return st.add("kappa", self.kappa).add("mu", self.mu)

    def restore(self, state: State):
        self._kappa_accepted = np.asarray(state.nodal["kappa_accepted"][1]).reshape(-1, 3).copy()
        self.kappa_prev = np.asarray(state.nodal["kappa_prev"][1]).reshape(-1, 3).copy()
        state.put("kappa", self.kappa)
        state.put("mu", self.mu)
        self.dt = state.scalars["dt"]

    # ------------------------------------------------------------------ residual side
    def update(self):
        """Recompute nodal curvatures and moments from the current displacement."""
        with self._h.localForm() as loc:
            loc.set(0.0)
        fem_petsc.assemble_vector(self._h, self._h_form)
        _ghost_update_add(self._h)
        with self._h.localForm() as loc:
            kappa = loc.array.reshape(-1, 3) / self.m[:, None]
        W, mu, H = self.law.evaluate(kappa, self.D, kappa_prev=self.kappa_prev, dt=self.dt)
        self.kappa.x.array[:] = kappa.ravel()
        self.mu.x.array[:] = mu.ravel()
        self.energy_density = W
        self._tangent = H
        self._W_fresh = False

    def energy(self, comm) -> float:
        n_owned = self.T.dofmap.index_map.size_local
        return comm.allreduce(float(np.dot(self.m[:n_owned], self.energy_density[:n_owned])))

    # ------------------------------------------------------------------ Jacobian side
    def _assemble_W(self):
        imap = self.T.dofmap.index_map
        n = imap.size_local
        r0 = imap.local_range[0]
        blocks = (self._tangent[:n] / self.m[:n, None, None]).reshape(-1)
        if self._W is None:
            self._W_indptr = (np.arange(3 * n + 1) * 3).astype(PETSc.IntType)
            node = np.repeat(np.arange(r0, r0 + n), 9).reshape(n, 3, 3)
            self._W_cols = (3 * node + np.arange(3)[None, None, :]).reshape(-1).astype(PETSc.IntType)
            size = (3 * n, 3 * imap.size_global)
            self._W = PETSc.Mat().createAIJ(size=(size, size), csr=(self._W_indptr, self._W_cols, blocks),
                                            comm=imap.comm)
        else:  # nonlinear laws: same pattern, new values
            self._W.setValuesCSR(self._W_indptr, self._W_cols, blocks)
            self._W.assemble()

    def assemble_stiffness(self):
        """C = B^T (H/m) B at the current state (call after ``update``)."""
        self.B.zeroEntries()
        fem_petsc.assemble_matrix(self.B, self._B_form)
        self.B.assemble()
        if self._W is None or not self.law.is_linear:
            self._assemble_W()
        if self.C is None:
            self.C = self._W.PtAP(self.B)
        else:
            self._W.PtAP(self.B, result=self.C)
        return self.C

    def destroy(self):
        for obj in (self.B, self._W, self.C, self._h):
            if obj is not None:
                obj.destroy()
