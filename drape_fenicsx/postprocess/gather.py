"""The one path from distributed DOLFINx arrays to a triangle mesh on one rank.

Every output that needs the whole formed part in one place - the VTU / STL files, the
figures, the structural export - gathers it here:

    stack = gather_stack(model, cell_fields={...}, node_fields={...})   # collective
    if stack is not None:                                               # on the root rank
        ply = stack.ply(0)                                              # one ply, compact

Ordering is partition-independent: nodes sorted by their mesh-input index, cells by their
original cell index (both + 1, as in the Abaqus export), so a run on 1 rank and on N ranks
writes the same files. Triangles are ordered counterclockwise in the flat reference, so
their right-hand normal is the ply normal g1 x g2 (+z for the flat blank).

Field values are taken from the owned entities of every rank only: ``cell_fields`` maps a
name to an array over the local cells (owned first; shape (Nc,) or (Nc, k)),
``node_fields`` a name to an array over the local P1 nodes of the blank (same numbering as
``ply.V``). ``cell_values`` / ``node_values`` turn DG0 / P1 Functions into such arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drape_fenicsx.postprocess.layers import layers_of


@dataclass
class PlyMesh:
    """One ply (or the whole stack) as a triangle mesh on the root rank (mm)."""

    name: str
    file_name: str
    points: np.ndarray  # (N, 3) formed (current) positions
    reference: np.ndarray  # (N, 3) positions in the flat reference stack
    triangles: np.ndarray  # (M, 3) indices into points, counterclockwise in the reference
    node_ids: np.ndarray  # (N,) partition-independent node ids
    cell_ids: np.ndarray  # (M,) partition-independent element ids
    cell_ply: np.ndarray  # (M,) ply index of every triangle
    point_data: dict = field(default_factory=dict)
    cell_data: dict = field(default_factory=dict)

    def polydata(self, reference: bool = False):
        """A pyvista PolyData of the formed (or reference) ply with all its data."""
        import pyvista as pv

        tri = self.triangles
        faces = np.hstack([np.full((tri.shape[0], 1), 3), tri]).ravel()
        poly = pv.PolyData(self.reference if reference else self.points, faces)
        for k, v in self.point_data.items():
            poly.point_data[k] = v
        for k, v in self.cell_data.items():
            poly.cell_data[k] = v
        return poly

    def boundary_loops(self) -> list[np.ndarray]:
        """Closed outline loops (point indices) from the edges used by one triangle only."""
        e = np.sort(np.concatenate([self.triangles[:, [0, 1]], self.triangles[:, [1, 2]],
                                    self.triangles[:, [2, 0]]]), axis=1)
        uniq, count = np.unique(e, axis=0, return_counts=True)
        nbr: dict[int, list[int]] = {}
        for a, b in uniq[count == 1]:
            nbr.setdefault(int(a), []).append(int(b))
            nbr.setdefault(int(b), []).append(int(a))
        loops, seen = [], set()
        for start in sorted(nbr):
            if start in seen:
                continue
            loop, prev, cur = [start], start, nbr[start][0]
            seen.add(start)
            while cur != start and cur not in seen:
                loop.append(cur)
                seen.add(cur)
                a = nbr[cur]
                prev, cur = cur, (a[1] if a[0] == prev and len(a) > 1 else a[0])
            loops.append(np.array(loop + [start]))
        return loops


@dataclass
class StackMesh(PlyMesh):
    """All plies in one mesh; ``ply(k)`` cuts out ply k with its own compact point numbering."""

    names: list = field(default_factory=list)
    file_names: list = field(default_factory=list)

    def ply(self, k: int) -> PlyMesh:
        sel = np.flatnonzero(self.cell_ply == k)
        used, local = np.unique(self.triangles[sel], return_inverse=True)
        return PlyMesh(name=self.names[k], file_name=self.file_names[k], points=self.points[used],
                       reference=self.reference[used], triangles=local.reshape(-1, 3), node_ids=self.node_ids[used],
                       cell_ids=self.cell_ids[sel], cell_ply=self.cell_ply[sel],
                       point_data={n: v[used] for n, v in self.point_data.items()},
                       cell_data={n: v[sel] for n, v in self.cell_data.items()})

    def plies(self) -> list[PlyMesh]:
        return [self.ply(k) for k in range(len(self.names))]


def gather_stack(model, cell_fields: dict | None = None, node_fields: dict | None = None,
                 root: int = 0) -> StackMesh | None:
    """Gather the formed stack with the given fields on ``root`` (collective; None elsewhere)."""
    lv = layers_of(model)
    nc, nn = lv.n_cells, lv.n_nodes
    cell_ids, node_ids = lv.ids()
    local = {"cid": cell_ids[:nc], "ply": lv.cell_layer[:nc], "conn": node_ids[lv.cell_nodes_ccw[:nc]],
             "nid": node_ids[:nn], "x": lv.current_points()[:nn], "X": lv.X[:nn],
             "cells": {k: np.asarray(v)[:nc] for k, v in (cell_fields or {}).items()},
             "nodes": {k: np.asarray(v)[:nn] for k, v in (node_fields or {}).items()}}
    parts = lv.comm.gather(local, root=root)
    if lv.comm.rank != root:
        return None
    cat = {k: np.concatenate([p[k] for p in parts]) for k in ("cid", "ply", "conn", "nid", "x", "X")}
    corder = np.argsort(cat["cid"], kind="stable")
    nid, first = np.unique(cat["nid"], return_index=True)  # sorted node ids, one owner each
    tri = np.searchsorted(nid, cat["conn"][corder])
    return StackMesh(name="stack", file_name="stack", points=cat["x"][first], reference=cat["X"][first],
                     triangles=tri, node_ids=nid, cell_ids=cat["cid"][corder],
                     cell_ply=cat["ply"][corder].astype(np.int64),
                     point_data={k: np.concatenate([p["nodes"][k] for p in parts])[first] for k in local["nodes"]},
                     cell_data={k: np.concatenate([p["cells"][k] for p in parts])[corder] for k in local["cells"]},
                     names=list(lv.names), file_names=list(lv.file_names))


def cell_values(f) -> np.ndarray:
    """Values of a DG0 Function per local cell, (Nc,) or (Nc, bs)."""
    bs = f.function_space.dofmap.index_map_bs
    vals = f.x.array.reshape(-1, bs)[f.function_space.dofmap.list[:, 0]]
    return vals[:, 0] if bs == 1 else vals


def node_values(model, f) -> np.ndarray:
    """Values of a P1 Function at the local P1 nodes of the blank (``ply.V`` numbering)."""
    lv = layers_of(model)
    space = f.function_space
    bs = space.dofmap.index_map_bs
    dof = np.empty(lv.n_nodes_local, dtype=np.int64)  # blank node -> dof of f, through the cells
    dof[lv.cell_nodes.ravel()] = space.dofmap.list[: lv.cell_nodes.shape[0]].ravel()
    vals = f.x.array.reshape(-1, bs)[dof]
    return vals[:, 0] if bs == 1 else vals
