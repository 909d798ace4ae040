"""Nodal bookkeeping shared by the explicit force kernels.

The displacement is P1 with one node per mesh vertex. The explicit driver works on the
local nodes of a rank (owned first, then ghosts, DOLFINx order) and on plain numpy arrays
(n_local, 3). This module holds what every kernel needs once per mesh:

* the lumped (vertex-rule) area m_a = int psi_a of every local node (ghosts included),
* for every owned node one *representative cell* and the node's vertex slot in it, so that
  a UFL expression of nodal quantities (a contact traction, say) is evaluated exactly once
  per node by an FFCx-generated kernel (``NodalExpression``), instead of once per cell and
  vertex as the vertex-rule residual does (about six times per node),
* the ghost exchange of nodal arrays (``add_ghosts_to_owners``, ``owners_to_ghosts``).
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem, la

from drape_fenicsx.forms.quadrature import dx_vertex

# reference coordinates of the three vertices of the reference triangle (basix order)
_VERTICES = (np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]))


class NodalLayout:
    """Local nodes of the P1 vector space ``V`` of a blank."""

    def __init__(self, V, jit_options=None):
        self.V = V
        self.mesh = V.mesh
        self.comm = self.mesh.comm
        self.jit_options = jit_options
        imap = V.dofmap.index_map
        self.n_owned = imap.size_local
        self.n_local = imap.size_local + imap.num_ghosts
        self.cell_nodes = np.asarray(V.dofmap.list, dtype=np.int32)
        tdim = self.mesh.topology.dim
        cmap = self.mesh.topology.index_map(tdim)
        self.n_cells_owned = cmap.size_local
        self.n_cells_local = cmap.size_local + cmap.num_ghosts
        # representative (cell, vertex slot) of every owned node: the first cell that has it
        rep_cell = np.full(self.n_local, -1, dtype=np.int32)
        rep_slot = np.full(self.n_local, -1, dtype=np.int8)
        for k in range(3):
            col = self.cell_nodes[:, k]
            free = rep_cell[col] < 0
            rep_cell[col[free]] = np.flatnonzero(free).astype(np.int32)
            rep_slot[col[free]] = k
        if (rep_cell[: self.n_owned] < 0).any():
            raise RuntimeError("an owned node belongs to no local cell")
        self.rep_cell, self.rep_slot = rep_cell, rep_slot
        P1 = fem.functionspace(self.mesh, ("Lagrange", 1))
        q = ufl.TestFunction(P1)
        area = fem.assemble_vector(fem.form(q * dx_vertex(self.mesh), jit_options=jit_options))
        area.scatter_reverse(la.InsertMode.add)
        area.scatter_forward()
        self.lumped_area = area.array.copy()
        self._work = fem.Function(V)

    # ------------------------------------------------------------------ ghost exchange
    def add_ghosts_to_owners(self, a: np.ndarray):
        """Sum the ghost rows of a nodal (n_local, 3) array into their owners (in place);
        the ghost rows are left as they were."""
        w = self._work.x
        w.array[:] = a.reshape(-1)
        w.scatter_reverse(la.InsertMode.add)
        a.reshape(-1)[: 3 * self.n_owned] = w.array[: 3 * self.n_owned]

    def owners_to_ghosts(self, a: np.ndarray):
        """Copy the owners' rows of a nodal (n_local, 3) array to the ghost rows (in place)."""
        w = self._work.x
        w.array[:] = a.reshape(-1)
        w.scatter_forward()
        a.reshape(-1)[3 * self.n_owned:] = w.array[3 * self.n_owned:]

    def sum(self, value: float) -> float:
        from mpi4py import MPI

        return self.comm.allreduce(float(value), op=MPI.SUM)


class NodalExpression:
    """A UFL expression of nodal quantities, evaluated once per owned node.

    The expression is compiled three times, at each vertex of the reference triangle, and
    each node is evaluated in its representative cell at its own vertex. For an expression
    built from P1 fields (u, u_prev, temperature, thickness ...), constants and the
    position, this equals the value the vertex-rule quadrature uses at that node in every
    cell around it, to round-off.
    """

    def __init__(self, expr, layout: NodalLayout):
        self.layout = layout
        self.shape = tuple(expr.ufl_shape)
        self.size = int(np.prod(self.shape)) if self.shape else 1
        self._exprs = [fem.Expression(expr, X, jit_options=layout.jit_options) for X in _VERTICES]

    def __call__(self, nodes: np.ndarray) -> np.ndarray:
        """Values at the given owned nodes, shape (len(nodes), size)."""
        lay = self.layout
        nodes = np.asarray(nodes, dtype=np.int64)
        out = np.empty((nodes.size, self.size))
        if nodes.size == 0:
            return out
        slot = lay.rep_slot[nodes]
        for k, expr in enumerate(self._exprs):
            sel = np.flatnonzero(slot == k)
            if sel.size:
                vals = expr.eval(lay.mesh, lay.rep_cell[nodes[sel]])
                out[sel] = vals.reshape(sel.size, self.size)
        return out
