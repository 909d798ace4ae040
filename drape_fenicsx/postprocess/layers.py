"""The plies of a model seen as layers: one bookkeeping object shared by the post-processors.

A ``FormingModel`` carries a ``Laminate`` (one ply, or a stack of plies, each a disjoint
component of one DOLFINx mesh, cell tag = layer + 1). Every post-processing function works per
layer, so this module keeps the per-layer view:

* ``cell_layer`` / ``node_layer``: layer index of every local cell / P1 node (owned first,
  then ghosts); all zeros for a single ply;
* ``names``, ``thickness0`` (mm), ``angles_deg``, ``dirs`` (reference unit fibre directions
  a1, a2 per layer; a UD ply gets its in-plane perpendicular as second direction, as
  ``Layer.directions`` does), ``families`` (1 for UD, 2 otherwise);
* ``kin``: ``PlyKinematics`` with two fibre families (the model's own when it has two);
* ``boundary_node`` mask, reference cell areas, the P1 node of every cell vertex, and
  partition-independent ids (``original_cell_index`` / ``input_global_indices`` + 1) used by
  the export so that a run on 1 or 2 ranks writes the same element and node numbers.

Counts follow DOLFINx: "owned" entities come first in every local array; reductions over the
communicator only ever sum owned entities.

Post-processors keep compiled expressions and output Functions per model in ``cache(model)``
(a weak-key dictionary), so repeated calls after every increment compile nothing new.
"""

from __future__ import annotations

import numpy as np
from dolfinx import fem, la
from dolfinx.mesh import exterior_facet_indices

from drape_fenicsx.kinematics import PlyKinematics

def cache(model) -> dict:
    """Per-model store of compiled post-processing objects, kept on the model (dropped with it).
    Not a WeakKeyDictionary: its values refer back to the model, which would keep every model
    and its meshes alive for the whole process."""
    c = getattr(model, "_postprocess_cache", None)
    if c is None:
        c = model._postprocess_cache = {}
    return c


def layers_of(model) -> "PlyLayers":
    c = cache(model)
    if "layers" not in c:
        c["layers"] = PlyLayers(model.ply)
    return c["layers"]


def safe_name(name: str) -> str:
    """A file / Abaqus-safe version of a ply name (letters, digits, underscore)."""
    out = "".join(ch if ch.isalnum() else "_" for ch in str(name))
    return out or "ply"


class PlyLayers:
    """Per-layer bookkeeping of the blank (see the module docstring)."""

    def __init__(self, ply):
        self.ply = ply
        mesh, V = ply.mesh, ply.V
        self.mesh, self.V, self.comm = mesh, V, mesh.comm
        tdim = mesh.topology.dim
        cmap = mesh.topology.index_map(tdim)
        self.n_cells = cmap.size_local
        self.n_cells_local = cmap.size_local + cmap.num_ghosts
        imap = V.dofmap.index_map
        self.n_nodes = imap.size_local
        self.n_nodes_local = imap.size_local + imap.num_ghosts
        self.global_nodes = imap.local_to_global(np.arange(self.n_nodes_local, dtype=np.int32))
        self.cell_nodes = V.dofmap.list[: self.n_cells_local].astype(np.int64)

        self.names = [l.name for l in ply.layers]
        self.thickness0 = np.array([l.thickness for l in ply.layers], dtype=float)
        self.angles_deg = [tuple(l.fibre_angles_deg) for l in ply.layers]
        self.dirs = np.asarray(ply.fibre_dirs_layers, dtype=float)  # (L, 2, 2)
        self.cell_layer = np.asarray(ply.cell_layer[: self.n_cells_local], dtype=np.int32)
        self.node_layer = np.asarray(ply.node_layer[: self.n_nodes_local], dtype=np.int32)
        self.materials = [l.material for l in ply.layers]
        self.kin = ply.kin
        if len(ply.kin.a) < 2:  # a UD ply on its own mesh: add its transverse direction
            self.kin = PlyKinematics(ply.u, [fem.Constant(mesh, d) for d in self.dirs[0]], ply.z0)
        self.n_layers = len(self.names)
        # fibre families per layer (UD: 1; its second direction is the transverse material line)
        self.families = np.array([min(len(a), 2) for a in self.angles_deg], dtype=np.int32)
        self.cell_two_families = self.families[self.cell_layer] == 2
        self.file_names = [safe_name(n) for n in self.names]

        X = ply.reference_points()[: self.n_nodes_local]
        self.X = X
        P = X[self.cell_nodes][:, :, :2]
        e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
        cr = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        self.area_ref = 0.5 * np.abs(cr)
        # vertex order of every cell that is counterclockwise in the reference plane: the
        # right-hand rule then gives the same normal as g1 x g2 (used by the shell export)
        self.cell_nodes_ccw = self.cell_nodes.copy()
        cw = cr < 0
        self.cell_nodes_ccw[cw] = self.cell_nodes_ccw[cw][:, [0, 2, 1]]
        self.centroid_ref = P.mean(axis=1)
        self._boundary = None
        self._ids = None

    # ------------------------------------------------------------------ selections
    def owned_cells(self, k: int) -> np.ndarray:
        return np.flatnonzero(self.cell_layer[: self.n_cells] == k)

    def owned_nodes(self, k: int) -> np.ndarray:
        return np.flatnonzero(self.node_layer[: self.n_nodes] == k)

    def current_points(self) -> np.ndarray:
        return self.X + self.ply.u.x.array.reshape(-1, 3)[: self.n_nodes_local]

    def sum(self, value) -> float:
        from mpi4py import MPI

        return self.comm.allreduce(float(value), op=MPI.SUM)

    def max(self, value) -> float:
        from mpi4py import MPI

        return self.comm.allreduce(float(value), op=MPI.MAX)

    def min(self, value) -> float:
        from mpi4py import MPI

        return self.comm.allreduce(float(value), op=MPI.MIN)

    # ------------------------------------------------------------------ boundary
    def boundary_facets(self):
        """Owned exterior facets: (facet ids, (n, 2) local P1 nodes, layer of each facet)."""
        if self._boundary is None:
            mesh = self.mesh
            tdim = mesh.topology.dim
            mesh.topology.create_connectivity(tdim - 1, tdim)
            mesh.topology.create_connectivity(tdim - 1, 0)
            mesh.topology.create_connectivity(tdim, 0)
            facets = exterior_facet_indices(mesh.topology)
            nf = mesh.topology.index_map(tdim - 1).size_local
            facets = facets[facets < nf]
            # P1 node of every mesh vertex (P1 dofs follow the cell's vertex order)
            c2v = mesh.topology.connectivity(tdim, 0)
            v2n = np.full(mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts, -1,
                          dtype=np.int64)
            cv = c2v.array.reshape(-1, 3)[: self.n_cells_local]
            v2n[cv.ravel()] = self.cell_nodes.ravel()
            f2v = mesh.topology.connectivity(tdim - 1, 0)
            f2c = mesh.topology.connectivity(tdim - 1, tdim)
            fv = np.array([f2v.links(f) for f in facets], dtype=np.int64).reshape(-1, 2)
            fc = np.array([f2c.links(f)[0] for f in facets], dtype=np.int64)
            nodes = v2n[fv] if fv.size else np.zeros((0, 2), dtype=np.int64)
            layer = self.cell_layer[fc] if fc.size else np.zeros(0, dtype=np.int32)
            mask = fem.Function(fem.functionspace(mesh, ("Lagrange", 1)))
            mask.x.array[:] = 0.0
            mask.x.array[nodes.ravel()] = 1.0
            mask.x.scatter_reverse(la.InsertMode.add)  # a ghost node on an owned boundary facet
            mask.x.scatter_forward()
            self._boundary = (facets, nodes, layer, mask.x.array[: self.n_nodes_local] > 0.5)
        return self._boundary[:3]

    @property
    def boundary_node(self) -> np.ndarray:
        """Mask over local nodes: the node lies on the ply outline (an exterior facet)."""
        self.boundary_facets()
        return self._boundary[3]

    # ------------------------------------------------------------------ ids
    def ids(self):
        """(element ids of local cells, node ids of local P1 nodes), 1-based, partition-independent."""
        if self._ids is None:
            mesh = self.mesh
            cell_ids = np.asarray(mesh.topology.original_cell_index[: self.n_cells_local], dtype=np.int64) + 1
            geo = mesh.geometry.dofmap[: self.n_cells_local]
            node_ids = np.full(self.n_nodes_local, -1, dtype=np.int64)
            node_ids[self.cell_nodes.ravel()] = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[
                geo.ravel()] + 1
            self._ids = (cell_ids, node_ids)
        return self._ids


def dg0_dofs(space) -> np.ndarray:
    """Dof (block) index of every local cell in a DG0 space."""
    return space.dofmap.list[:, 0]


def set_cell_values(f: fem.Function, values: np.ndarray):
    """Fill a DG0 Function (scalar or blocked) from per-cell values over all local cells."""
    bs = f.function_space.dofmap.index_map_bs
    dofs = dg0_dofs(f.function_space)
    arr = f.x.array.reshape(-1, bs)
    arr[dofs] = np.asarray(values, dtype=float).reshape(dofs.size, bs)


def set_node_values(f: fem.Function, values: np.ndarray, n_owned: int):
    """Fill a P1 Function from values on the owned nodes, then update ghosts."""
    bs = f.function_space.dofmap.index_map_bs
    arr = f.x.array.reshape(-1, bs)
    arr[:n_owned] = np.asarray(values, dtype=float).reshape(n_owned, bs)
    f.x.scatter_forward()


def _space(model, kind: str, shape=None):
    """The model's cached DG0 or P1 space (scalar, or value ``shape``)."""
    c = cache(model)
    key = (kind, shape)
    if key not in c:
        family, degree = {"DG0": ("DG", 0), "P1": ("Lagrange", 1)}[kind]
        c[key] = fem.functionspace(model.ply.mesh, (family, degree) if shape is None else (family, degree, shape))
    return c[key]


def dg0_space(model, shape=None):
    return _space(model, "DG0", shape)


def p1_space(model, shape=None):
    return _space(model, "P1", shape)


def function(model, name: str, kind: str = "DG0", shape=None) -> fem.Function:
    """The model's post-processing Function ``name`` (created once, refilled by each call)."""
    c = cache(model).setdefault("functions", {})
    if name not in c:
        space = dg0_space(model, shape) if kind == "DG0" else p1_space(model, shape)
        c[name] = fem.Function(space, name=name)
    return c[name]

