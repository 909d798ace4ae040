"""Wrinkle control at the blank corners (the membrane-preforming report sec. 6.2): forces, springs, blank holders.

The membrane-preforming report pulls the corners of a [0, 90] blank outwards during press forming in three ways
(its Fig. 23): a force applied directly (Fig. 25), springs attached to the corners with a
free length of 50 mm and no pretension (Fig. 26), and blank holders on the corners whose
normal force gives a Coulomb friction force with mu = 0.3 (Fig. 28).

Nodal loads enter the UFL residual exactly at the selected nodes: with the vertex
quadrature rule, int w f dx_v = sum_i w_i f(x_i) m_i, so the weight field w = 1/m_i on the
selected nodes (m_i their lumped area, zero elsewhere) turns an integrand into a sum of
nodal values. Hence

* ``NodalForces``: dead load F(t) d on each selected node, residual -F(t) d . v;
* ``NodalSprings``: a linear spring from each node x to its anchor a with stiffness k,
  free length l0 and pretension T0, energy k/2 (l - l0)^2 + T0 l, l = |x - a|: the spring
  pulls the node towards a with the force k (l - l0) + T0 (a compressed spring, l < l0,
  pushes unless ``tension_only``, where the force is max(k (l - l0) + T0, 0) smoothed
  over 1e-3 N). Newton gets the exact spring stiffness from ``ufl.derivative``.

The membrane-preforming report stiffens the corner elements ten times for stability; here the load is spread
over the ``radius_mm`` neighbourhood of the corner instead (``corner_nodes``), which
serves the same purpose without changing the material.

Blank holders at the corners are force-controlled tools (the engine's force control): a
small pad over each corner pressed with the normal force onto the die.
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc

from drape_fenicsx.forms.quadrature import dx_vertex
from drape_fenicsx.tables import Table1D
from drape_fenicsx.terms.base import Term
from drape_fenicsx.tools import RoundedBox, Tool


def _weights(model, nodes) -> fem.Function:
    """P1 weight 1/m_i on the (local) nodes, 0 elsewhere, consistent across ranks."""
    from drape_fenicsx.forms.bending import lumped_area

    P1 = fem.functionspace(model.ply.mesh, ("Lagrange", 1))
    q = ufl.TestFunction(P1)
    m = fem_petsc.assemble_vector(fem.form(lumped_area(q)))
    m.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    m.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    with m.localForm() as loc:
        area = loc.array.copy()
    m.destroy()
    w = fem.Function(P1, name="nodal_weight")
    nodes = np.asarray(nodes, dtype=np.int64)
    w.x.array[nodes] = 1.0 / area[nodes]
    return w


def corner_nodes(ply, corners_xy, radius_mm: float = 0.0, layers=None) -> list[np.ndarray]:
    """Local node indices (owned and ghost) near each reference corner (x, y).

    radius 0: the single closest node of each layer (per corner); radius > 0: every node
    within that distance. ``layers``: layer indices of a stack (default all).
    """
    X = ply.reference_points()
    node_layer = ply.node_layer
    # every layer of the stack, not the layers this rank happens to hold: the loop below is collective
    layers = list(range(len(ply.layers))) if layers is None else list(layers)
    comm = ply.mesh.comm
    out = []
    for c in corners_xy:
        d = np.hypot(X[:, 0] - c[0], X[:, 1] - c[1])
        sel = []
        for k in layers:
            on = node_layer == k
            if radius_mm > 0:
                sel.append(np.flatnonzero(on & (d <= radius_mm + 1e-9)))
            else:  # the globally closest node of the layer (all ranks agree on the distance)
                dmin = comm.allreduce(d[on].min(initial=np.inf), op=_min())
                sel.append(np.flatnonzero(on & (d <= dmin + 1e-9)))
        out.append(np.unique(np.concatenate(sel)) if sel else np.zeros(0, dtype=np.int64))
    return out


def _min():
    from mpi4py import MPI

    return MPI.MIN


def _as_table(value) -> Table1D:
    if isinstance(value, Table1D):
        return value
    return Table1D((0.0, 1e12), (float(value), float(value)))


class NodalForces(Term):
    """Dead nodal loads: F(t) * direction on every node of each group (N per node group).

    groups: list of local node arrays; directions: one unit vector per group; force: a number
    or a ``Table1D`` over time (N). Each group's total force is spread evenly over its
    nodes (F / n_nodes each; the count is global).
    """

    def __init__(self, groups, directions, force, name: str = "corner_force"):
        self.groups = [np.asarray(g, dtype=np.int64) for g in groups]
        self.directions = [np.asarray(d, float) / np.linalg.norm(d) for d in directions]
        self.force = _as_table(force)
        self.name = name

    def build(self, model):
        V = model.ply.V
        comm = model.comm
        n_owned = V.dofmap.index_map.size_local
        nodes = np.unique(np.concatenate(self.groups)) if self.groups else np.zeros(0, np.int64)
        self.weight = _weights(model, nodes)
        self.dirfield = fem.Function(V, name=f"{self.name}_direction")  # direction / nodes per group
        arr = self.dirfield.x.array.reshape(-1, 3)
        for g, d in zip(self.groups, self.directions):
            n = comm.allreduce(int((g < n_owned).sum()))
            arr[g] += d / max(n, 1)
        self.F = fem.Constant(model.ply.mesh, 0.0)
        dxv = dx_vertex(model.ply.mesh)
        self.total_form = [fem.form(self.F * self.weight * self.dirfield[i] * dxv) for i in range(3)]
        self.residual = -self.F * self.weight * ufl.dot(self.dirfield, model.v) * dxv
        return self.residual

    def start_increment(self, t_new, dt):
        self.F.value = float(self.force(t_new))

    def total_force(self, model) -> np.ndarray:
        """Sum of the applied nodal forces (N)."""
        return np.array([model._sum(f) for f in self.total_form])


class NodalSprings(Term):
    """Linear springs from nodes to fixed anchors (module docstring).

    nodes: local node indices (owned and ghost); anchors: (n, 3) anchor points (mm), one per
    node; stiffness (N/mm), free_length (mm), pretension (N) per spring (numbers or arrays).
    A spring spread over several nodes (a corner patch) is several parallel springs: give
    each node stiffness k / n and pretension T0 / n (``corner_springs`` does).
    """

    def __init__(self, nodes, anchors, stiffness, free_length, pretension=0.0, tension_only: bool = False,
                 name: str = "corner_spring"):
        self.nodes = np.asarray(nodes, dtype=np.int64)
        n = self.nodes.size
        self.anchors = np.asarray(anchors, float).reshape(n, 3)
        self.k = np.broadcast_to(np.asarray(stiffness, float), (n,)).copy()
        self.l0 = np.broadcast_to(np.asarray(free_length, float), (n,)).copy()
        self.T0 = np.broadcast_to(np.asarray(pretension, float), (n,)).copy()
        self.tension_only = tension_only
        self.name = name

    def build(self, model):
        mesh, V = model.ply.mesh, model.ply.V
        P1 = fem.functionspace(mesh, ("Lagrange", 1))
        self.weight = _weights(model, self.nodes)
        fields = {}
        for key, vals in (("k", self.k), ("l0", self.l0), ("T0", self.T0)):
            f = fem.Function(P1, name=f"{self.name}_{key}")
            f.x.array[self.nodes] = vals
            fields[key] = f
        self.anchor = fem.Function(V, name=f"{self.name}_anchor")
        self.anchor.x.array.reshape(-1, 3)[self.nodes] = self.anchors
        x = model.ply.kin.position
        r = x - self.anchor
        on = ufl.conditional(ufl.gt(self.weight, 0.0), 1.0, 0.0)
        # off the spring nodes r may vanish: guard the length there (weight 0 anyway)
        length = ufl.sqrt(ufl.dot(r, r) + (1.0 - on) + 1e-12)
        k, l0, T0 = fields["k"], fields["l0"], fields["T0"]
        tension = k * (length - l0) + T0
        if self.tension_only:
            eps = 1e-3
            tension = 0.5 * (tension + ufl.sqrt(tension**2 + eps**2))
        self.length_expr, self.tension_expr = length, tension
        # residual: force on the node is -tension * r/length (towards the anchor)
        f_node = tension * r / length
        dxv = dx_vertex(mesh)
        self.force_forms = [fem.form(self.weight * f_node[i] * dxv) for i in range(3)]
        self._fields = fields
        self.residual = self.weight * ufl.dot(f_node, model.v) * dxv
        return self.residual

    def spring_state(self, model):
        """(length mm, tension N) of every local spring node (evaluated at the current state)."""
        X = model.ply.reference_points()[self.nodes] + model.ply.u.x.array.reshape(-1, 3)[self.nodes]
        length = np.linalg.norm(X - self.anchors, axis=1)
        tension = self.k * (length - self.l0) + self.T0
        if self.tension_only:
            tension = np.maximum(tension, 0.0)
        return length, tension

    def total_force(self, model) -> np.ndarray:
        """Sum over all springs of the force they exert on the blank (N)."""
        return -np.array([model._sum(f) for f in self.force_forms])


def _outward(ply, corners_xy):
    X = ply.reference_points()
    comm = ply.mesh.comm
    c0 = np.array([comm.allreduce(X[:, 0].sum()) / comm.allreduce(X.shape[0]),
                   comm.allreduce(X[:, 1].sum()) / comm.allreduce(X.shape[0])])
    out = []
    for c in corners_xy:
        d = np.asarray(c, float) - c0
        out.append(np.array([d[0], d[1], 0.0]) / np.linalg.norm(d))
    return out


def corner_springs(ply, corners_xy, stiffness, free_length=50.0, pretension=0.0, radius_mm=0.0, layers=None,
                   directions=None, tension_only=False) -> NodalSprings:
    """One spring per corner (the membrane-preforming report Fig. 23b), anchored ``free_length`` mm outwards.

    The anchor lies in the blank plane along the outward diagonal (or ``directions``) so the
    spring is exactly at its free length at the start (tension = pretension). A corner's
    spring is shared by its nodes (stiffness and pretension split evenly).
    """
    groups = corner_nodes(ply, corners_xy, radius_mm, layers)
    dirs = directions if directions is not None else _outward(ply, corners_xy)
    X = ply.reference_points()
    comm = ply.mesh.comm
    n_owned = ply.V.dofmap.index_map.size_local
    nodes, anchors, k, T0 = [], [], [], []
    for g, d in zip(groups, dirs):
        n = max(comm.allreduce(int((g < n_owned).sum())), 1)
        d = np.asarray(d, float) / np.linalg.norm(d)
        nodes.append(g)
        anchors.append(X[g] + free_length * d)
        k.append(np.full(g.size, stiffness / n))
        T0.append(np.full(g.size, pretension / n))
    return NodalSprings(np.concatenate(nodes), np.concatenate(anchors), np.concatenate(k), free_length,
                        np.concatenate(T0), tension_only=tension_only)


def corner_forces(ply, corners_xy, force, radius_mm=0.0, layers=None, directions=None) -> NodalForces:
    """Outward in-plane force at each corner (the membrane-preforming report Fig. 23a); force: N or
    Table1D over time."""
    groups = corner_nodes(ply, corners_xy, radius_mm, layers)
    dirs = directions if directions is not None else _outward(ply, corners_xy)
    return NodalForces(groups, dirs, force)


def corner_blank_holders(corners_xy, half_size_mm, top_z_mm, normal_force_N, friction=0.3, gap_mm=0.2,
                         max_travel_mm=10.0, direction=(0.0, 0.0, -1.0)) -> list[Tool]:
    """Blank holders on the corners (the membrane-preforming report Fig. 27): per corner a square pad (half size
    ``half_size_mm``) above the ply, its underside ``gap_mm`` above ``top_z_mm`` (the ply's
    upper surface), pressed along ``direction`` with ``normal_force_N`` (number or Table1D
    over time, > 0) onto the die under the blank (the counter surface, a tool of its own),
    with Coulomb ``friction`` (the membrane-preforming report: 0.3; give the die the same).
    """
    force = _as_table(normal_force_N)
    tools = []
    h = 5.0  # pad half height, mm
    for i, (x, y) in enumerate(corners_xy):
        pad = RoundedBox((float(x), float(y), top_z_mm + gap_mm + h), (half_size_mm, half_size_mm, h), 1.0)
        tools.append(Tool(f"corner_holder{i}", pad, (0.0, 0.0, -1.0), "force", force=force, friction=friction,
                          max_travel=max_travel_mm))
    return tools
