"""The blank: a laminate of one or more plies, each on its own fibre-aligned mesh, in one DOLFINx mesh.

Every ply keeps its own reference triangulation (edges along *its* fibres, see
``drape_fenicsx.meshes.fibre_aligned``), its material, thickness and orientation. The plies
are disjoint components of a single 2D mesh (cell tag = ply index + 1), so membrane,
bending and tool-contact forms are assembled once for the whole stack, per-ply material
laws are integrated over their own cells, and ply-ply contact couples the components
(``drape_fenicsx.ply_contact``).

Stacking: plies are listed bottom to top; ply k's reference mid-surface lies at
z_k = z_bottom + sum_{j<k} t_j + t_k / 2. A local patch ply (smaller outline) takes its
place in the order like any other ply; plies above it start flat, with a gap beside it.

``Laminate`` is the one blank type of the engine: a single ply is a laminate of one layer
(``drape_fenicsx.ply.Ply`` builds one on any mesh). Every blank has the same attributes
(module ``Laminate`` docstring), so models, processes and post-processors never ask which kind
they hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from dolfinx import fem
from mpi4py import MPI

from drape_fenicsx.kinematics import PlyKinematics, direction_2d
from drape_fenicsx.units import areal_weight_g_m2_to_mass_t_mm2


@dataclass
class Layer:
    """One ply of a stack (bottom to top order is the list order)."""

    name: str
    material: object
    thickness: float
    fibre_angles_deg: tuple = (0.0, 90.0)
    areal_weight_g_m2: float = 0.0
    outline: np.ndarray | None = None  # None: the blank outline
    origin: tuple | None = None  # lattice origin (patches can share the blank's nodes)
    meta: dict = field(default_factory=dict)

    def directions(self):
        a = [np.array(direction_2d(t)) for t in self.fibre_angles_deg]
        if len(a) == 1:  # UD: fibre and its in-plane perpendicular
            a.append(np.array([-a[0][1], a[0][0]]))
        return a


def stack_mesh(comm: MPI.Comm, layers, blank_outline, element_size: float, root: int = 0):
    """Fibre-aligned triangulation of every layer, distributed as one mesh.

    Returns (mesh, cell_tags, facet_tags, reports): cell tag k+1 and facet tag k+1 mark the
    cells / boundary edges of layer k.
    """
    import gmsh

    from drape_fenicsx.meshes.fibre_aligned import build_triangulation, distribute_root_model, triangulation_report

    reports = []
    initialized = gmsh.isInitialized()
    model = None
    error = None
    if comm.rank == root:
        tris = []
        try:
            for layer in layers:
                outline = blank_outline if layer.outline is None else layer.outline
                tris.append(build_triangulation(outline, layer.fibre_angles_deg, element_size,
                                                origin_mm=layer.origin))
                reports.append(triangulation_report(tris[-1]))
        except Exception as err:  # noqa: BLE001  (re-raised on every rank below)
            error = err
    # the mesher runs on the root only: every rank fails together, none is left waiting
    from drape_fenicsx.errors import CaseError

    info = None
    if error is not None:
        info = ((error.file, error.key, error.message, error.allowed) if isinstance(error, CaseError)
                else f"{type(error).__name__}: {error}")
    info = comm.bcast(info, root=root)
    if info is not None:
        if comm.rank == root:
            raise error
        raise CaseError(*info) if isinstance(info, tuple) else RuntimeError(f"blank mesher (rank {root}): {info}")
    if comm.rank == root:
        if not initialized:
            gmsh.initialize(interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("laminate")
        offset = 0
        for k, tri in enumerate(tris):
            n = len(tri.points)
            surf = gmsh.model.addDiscreteEntity(2)
            tags = np.arange(offset + 1, offset + n + 1)
            gmsh.model.mesh.addNodes(2, surf, tags, np.column_stack([tri.points, np.zeros(n)]).ravel())
            gmsh.model.mesh.addElementsByType(surf, 2, [], (tri.cells + offset + 1).ravel())
            gmsh.model.addPhysicalGroup(2, [surf], tag=k + 1, name=layers[k].name)
            curve = gmsh.model.addDiscreteEntity(1)
            gmsh.model.mesh.addElementsByType(curve, 1, [], (tri.facets + offset + 1).ravel())
            gmsh.model.addPhysicalGroup(1, [curve], tag=k + 1, name=f"{layers[k].name}_boundary")
            offset += n
        model = gmsh.model
    data = distribute_root_model(comm, model, root, initialized)
    reports = comm.bcast(reports, root=root)
    return data.mesh, data.cell_tags, data.facet_tags, reports


class Laminate:
    """A stack of ``Layer`` s on one mesh (see the module docstring); the blank of every run.

    Args:
        mesh, cell_tags, facet_tags: from ``stack_mesh`` (cell tag k+1 = layer k); cell_tags None
            for a single layer on a mesh of its own (``Ply``).
        layers: bottom-to-top list of ``Layer``.
        z_bottom: reference height of the underside of the stack (mm).
        z_mid: reference mid-surface heights per layer (mm), instead of stacking from z_bottom.

    Attributes every blank has:

    * ``mesh``, ``V`` (P1, 3 components), ``u``, ``u_prev``, ``kin``, ``kin_prev``,
      ``temperature`` (deg C: a Constant or a P1 Function), ``facet_tags``, ``cell_tags``;
    * ``layers``, ``cell_layer`` / ``node_layer`` (layer index of every local cell / node),
      ``z_mid`` (per layer), ``fibre_dirs_layers`` (L, 2, 2: reference a1, a2 per layer; a UD
      ply gets its in-plane perpendicular as a2), ``sections`` [(material, cell tag or None)];
    * ``thickness`` / ``z0`` / ``areal_mass`` (a number for one layer on its own mesh, else P1 /
      P1 / DG0 fields), ``thickness_max``, ``thickness_total``, ``has_mass``;
    * ``activity`` (P1: 1 on plies taking part, 0 on plies of a later sequential-forming
      stage) and ``active_layers``.

    A single layer on its own mesh keeps its data as constants (the fibre directions it was
    given, one for UD), so its forms are those of a plain ply; a stack (or a single ply meshed as
    a stack) carries them as fields with two directions everywhere.
    """

    def __init__(self, mesh, cell_tags, layers, z_bottom: float = 0.0, facet_tags=None, reports=None,
                 z_mid=None):
        self.mesh, self.facet_tags = mesh, facet_tags
        self.layers = list(layers)
        self.reports = reports or []
        self.name = "+".join(l.name for l in self.layers)
        self.V = fem.functionspace(mesh, ("Lagrange", 1, (3,)))
        self.u = fem.Function(self.V, name="displacement")
        self.u_prev = fem.Function(self.V, name="displacement_previous")
        tdim = mesh.topology.dim
        cmap = mesh.topology.index_map(tdim)
        n_cells = cmap.size_local + cmap.num_ghosts
        uniform = cell_tags is None
        if uniform:
            if len(self.layers) != 1:
                raise ValueError("a laminate of several layers needs cell tags (layer k = tag k + 1)")
            from dolfinx.mesh import meshtags

            cell_tags = meshtags(mesh, tdim, np.arange(n_cells, dtype=np.int32), np.ones(n_cells, dtype=np.int32))
        self.cell_tags = cell_tags
        cell_layer = np.full(n_cells, -1, dtype=np.int32)
        cell_layer[cell_tags.indices] = cell_tags.values - 1
        if (cell_layer < 0).any():
            raise ValueError("every cell of a laminate mesh needs a layer tag")
        self.cell_layer = cell_layer
        # layer of every displacement node (nodes are never shared between plies)
        dofs = self.V.dofmap.list
        n_nodes = self.V.dofmap.index_map.size_local + self.V.dofmap.index_map.num_ghosts
        node_layer = np.full(n_nodes, -1, dtype=np.int32)
        node_layer[dofs.ravel()] = np.repeat(cell_layer[: dofs.shape[0]], dofs.shape[1])
        self.node_layer = node_layer

        if z_mid is None:
            z_mid, z = [], z_bottom
            for layer in self.layers:
                z_mid.append(z + 0.5 * layer.thickness)
                z += layer.thickness
        self.z_mid = np.array(z_mid, dtype=float)
        self.thickness_total = sum(l.thickness for l in self.layers)
        self.thickness_max = max(l.thickness for l in self.layers)

        DG0v = fem.functionspace(mesh, ("DG", 0, (2,)))
        P1 = fem.functionspace(mesh, ("Lagrange", 1))
        dirs = np.array([l.directions() for l in self.layers])  # (L, 2, 2)
        self.fibre_dirs_layers = dirs
        self.a1, self.a2 = fem.Function(DG0v, name="fibre1_reference"), fem.Function(DG0v, name="fibre2_reference")
        self.a1.x.array[:] = dirs[cell_layer, 0].ravel()
        self.a2.x.array[:] = dirs[cell_layer, 1].ravel()
        masses = np.array([areal_weight_g_m2_to_mass_t_mm2(l.areal_weight_g_m2) for l in self.layers])
        self.has_mass = bool((masses > 0).any())
        if uniform:  # one ply on its own mesh: constants (the forms of a plain ply)
            layer = self.layers[0]
            self.z0 = float(self.z_mid[0])
            self.thickness = float(layer.thickness)
            self.areal_mass = float(masses[0])
            given = [fem.Constant(mesh, np.array(direction_2d(a))) for a in layer.fibre_angles_deg]
            self.kin = PlyKinematics(self.u, given, self.z0)
            self.kin_prev = PlyKinematics(self.u_prev, given, self.z0)
            self.sections = [(layer.material, None)]
        else:
            self.z0 = fem.Function(P1, name="reference_height")
            self.z0.x.array[:] = self.z_mid[node_layer]
            self.thickness = fem.Function(P1, name="thickness_reference")
            self.thickness.x.array[:] = np.array([l.thickness for l in self.layers])[node_layer]
            self.areal_mass = fem.Function(fem.functionspace(mesh, ("DG", 0)), name="areal_mass")
            self.areal_mass.x.array[:] = masses[cell_layer]
            self.kin = PlyKinematics(self.u, [self.a1, self.a2], self.z0)
            self.kin_prev = PlyKinematics(self.u_prev, [self.a1, self.a2], self.z0)
            # membrane law per layer, integrated over its own cells
            self.sections = [(layer.material, k + 1) for k, layer in enumerate(self.layers)]
        self._uniform = uniform
        self.temperature = fem.Constant(mesh, 20.0)
        # 1 for plies taking part in the run, 0 for plies of a later sequential-forming stage
        self.activity = fem.Function(P1, name="ply_active")
        self.activity.x.array[:] = 1.0
        self.active_layers = set(range(len(self.layers)))

    @property
    def material(self):
        """The bottom layer's material (the material of a single ply)."""
        return self.layers[0].material

    def max_membrane_stiffness(self) -> float:
        return max(l.material.max_membrane_stiffness() for l in self.layers)

    def bending_law_and_D(self):
        """(law, D) for the nodal-curvature operator, or (None, None) without bending: one law and
        one Voigt matrix for a single ply on its own mesh, a per-node ``LayeredBending`` otherwise."""
        from drape_fenicsx.materials import LayeredBending

        laws = [getattr(l.material, "bending", None) for l in self.layers]
        if all(b is None for b in laws):
            return None, None
        if self._uniform:
            return laws[0], laws[0].voigt_reference(*self.fibre_dirs_layers[0])
        D = np.zeros((self.node_layer.size, 3, 3))
        for k, law in enumerate(laws):
            if law is not None:
                D[self.node_layer == k] = law.voigt_reference(*self.fibre_dirs_layers[k])
        return LayeredBending(laws, self.node_layer), D

    def reference_points(self) -> np.ndarray:
        """Reference positions (N_local+ghost, 3) of the displacement nodes."""
        x = self.V.tabulate_dof_coordinates().copy()
        x[:, 2] = self.z_mid[self.node_layer]
        return x

    def current_points(self) -> np.ndarray:
        return self.reference_points() + self.u.x.array.reshape(-1, 3)

    def mean_edge_length(self) -> float:
        return mean_edge_length(self.mesh)

    def set_active_layers(self, layers):
        """Plies in ``layers`` take part (contact, free motion); the others are held in place."""
        self.active_layers = set(int(k) for k in layers)
        self.activity.x.array[:] = np.isin(self.node_layer, list(self.active_layers)).astype(float)

    def layer_nodes(self, k: int, owned_only: bool = True) -> np.ndarray:
        n = self.V.dofmap.index_map.size_local if owned_only else self.node_layer.size
        return np.flatnonzero(self.node_layer[:n] == k)


def mean_edge_length(msh) -> float:
    """Mean reference edge length over the whole mesh (all ranks), mm."""
    from dolfinx.mesh import entities_to_geometry

    msh.topology.create_entities(1)
    msh.topology.create_connectivity(1, 2)
    n_owned = msh.topology.index_map(1).size_local
    nodes = entities_to_geometry(msh, 1, np.arange(n_owned, dtype=np.int32))
    g = msh.geometry.x
    lengths = np.linalg.norm(g[nodes[:, 0]] - g[nodes[:, 1]], axis=1)
    return msh.comm.allreduce(lengths.sum()) / msh.comm.allreduce(lengths.size)
