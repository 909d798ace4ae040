"""gmsh builders for flat blanks (reference meshes, mm, gdim 2).

``rectangle_blank`` builds a structured, fibre-aligned triangulation of a rectangle whose
sides follow the fibre directions 0/90: a transfinite grid with every cell split by the
same diagonal ("Right"). Element edges then follow both fibre families, which avoids
tension locking (the membrane-preforming report section 4.1, the NCF paper), and the nodal-curvature bending model
is exact for constant curvature on this pattern.

Meshes are created on rank 0 and distributed with ghosting of shared facets (needed by
the interior-facet bending terms).
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI

BOUNDARY_TAGS = {"left": 1, "right": 2, "bottom": 3, "top": 4}


def shared_facet_partitioner():
    """Cell partitioner ghosting shared facets (the interior-facet bending terms need them)."""
    from dolfinx.mesh import GhostMode, create_cell_partitioner

    return create_cell_partitioner(GhostMode.shared_facet, 2)


def rectangle_blank(comm: MPI.Comm, length_x: float, length_y: float, element_size: float,
                    center=(0.0, 0.0), diagonal: str = "Right"):
    """Structured triangulated rectangle (mm). Returns (mesh, facet_tags).

    Facet tags: 1 left (x min), 2 right (x max), 3 bottom (y min), 4 top (y max).
    """
    import gmsh
    from dolfinx.io import gmsh as gmshio

    if not (length_x > 0 and length_y > 0 and element_size > 0):
        raise ValueError("rectangle_blank: lengths and element size must be positive")
    nx = max(1, int(round(length_x / element_size)))
    ny = max(1, int(round(length_y / element_size)))
    initialized = gmsh.isInitialized()
    if not initialized:
        gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("blank")
    if comm.rank == 0:
        x0, y0 = center[0] - 0.5 * length_x, center[1] - 0.5 * length_y
        occ = gmsh.model.occ
        surf = occ.addRectangle(x0, y0, 0.0, length_x, length_y)
        occ.synchronize()
        curves = gmsh.model.getBoundary([(2, surf)], oriented=False)
        named = {}
        for _, c in curves:
            cx, cy, _ = gmsh.model.occ.getCenterOfMass(1, c)
            if math.isclose(cx, x0, abs_tol=1e-9):
                named[c] = ("left", ny)
            elif math.isclose(cx, x0 + length_x, abs_tol=1e-9):
                named[c] = ("right", ny)
            elif math.isclose(cy, y0, abs_tol=1e-9):
                named[c] = ("bottom", nx)
            else:
                named[c] = ("top", nx)
        for c, (_, n) in named.items():
            gmsh.model.mesh.setTransfiniteCurve(c, n + 1)
        gmsh.model.mesh.setTransfiniteSurface(surf, arrangement=diagonal)
        gmsh.model.addPhysicalGroup(2, [surf], tag=1, name="blank")
        for c, (name, _) in named.items():
            gmsh.model.addPhysicalGroup(1, [c], tag=BOUNDARY_TAGS[name], name=name)
        gmsh.model.mesh.generate(2)
    data = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=2, partitioner=shared_facet_partitioner())
    gmsh.model.remove()
    if not initialized:
        gmsh.finalize()
    return data.mesh, data.facet_tags


def structured_rectangle(comm: MPI.Comm, length_x: float, length_y: float, nx: int, ny: int,
                         center=(0.0, 0.0)):
    """Same pattern as ``rectangle_blank`` without gmsh (DOLFINx built-in), for tests."""
    from dolfinx import mesh as dmesh

    x0 = (center[0] - 0.5 * length_x, center[1] - 0.5 * length_y)
    x1 = (center[0] + 0.5 * length_x, center[1] + 0.5 * length_y)
    msh = dmesh.create_rectangle(comm, [x0, x1], [nx, ny], diagonal=dmesh.DiagonalType.right,
                                 ghost_mode=dmesh.GhostMode.shared_facet)
    msh.topology.create_connectivity(1, 2)
    tags = []
    facets_all = []
    for name, tag in BOUNDARY_TAGS.items():
        axis = 0 if name in ("left", "right") else 1
        value = x0[axis] if name in ("left", "bottom") else x1[axis]
        f = dmesh.locate_entities_boundary(msh, 1, lambda x, a=axis, v=value: np.isclose(x[a], v))
        facets_all.append(f)
        tags.append(np.full(f.size, tag, dtype=np.int32))
    facets = np.concatenate(facets_all)
    values = np.concatenate(tags)
    facets, idx = np.unique(facets, return_index=True)
    return msh, dmesh.meshtags(msh, 1, facets, values[idx])
