"""Diaphragm / vacuum forming (the membrane-preforming report sec. 2-4).

The process of the membrane-preforming report: a rubber membrane is spanned in a frame hinged on one side; the
tacky prepreg stack is laid on it, the frame turns about its hinge until the membrane lies
on the table over the tool, and vacuum under the membrane presses membrane and stack onto
the tool; foam blocks beside the tool guide the membrane only. Here:

* the membrane is the top layer of the ``Laminate`` (``diaphragm_layers``): a rubber
  membrane law (``drape_fenicsx.materials_rubber``) without bending, on the outline of the
  frame, with the plies below it on their own outlines. Ply-ply contact of the stack then
  handles membrane-ply (and ply-ply) contact; a tack law (``forms.interface_laws.Tack``)
  as the stack's interface law makes the plies stick to the membrane and to each other;
* the frame: the membrane's outline nodes are rigid and rotate about the hinge axis,
  a Dirichlet condition with per-node values (``FrameRotation``, ``frame_condition``).
  A run usually starts from the frame already tilted by the last few degrees (the membrane-preforming report
  rotates "another 11 and 18 degrees" in the simulation): ``start_tilted`` puts the whole
  stack in that rigid position and primes the model's predictor with the rigid rotation
  rate, so the first increment starts from the right velocity;
* vacuum: a follower pressure p(t) on the membrane layer only (``LayerPressure``), from a
  time table, by default the ramp of the membrane-preforming report Fig. 7 (``MEMBRANE_REPORT_VACUUM_RAMP``, up to
  0.048 MPa at 0.1 s; full vacuum is 0.1 MPa); p > 0 pushes the membrane against its
  reference normal (+z, away from the side the stack is on when the frame is closed);
* tools: the mould acts on every layer (plies and membrane where it reaches the tool),
  foam tooling on the membrane layer only (``Tool(..., layers=(membrane,))``).

Gravity is usually left out: the areal weight of a prepreg (~3e-6 MPa) is four orders
below the vacuum.
"""

from __future__ import annotations

import math

import numpy as np
import ufl
from dolfinx import fem

from drape_fenicsx.laminate import Layer
from drape_fenicsx.model import DirichletCondition
from drape_fenicsx.tables import Table1D
from drape_fenicsx.terms.body import FollowerPressureTerm

# the membrane-preforming report Fig. 7: time (s) -> vacuum pressure (MPa)
MEMBRANE_REPORT_VACUUM_RAMP = Table1D((0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.1),
                              (0.0, 0.000025, 0.000099, 0.000222, 0.000394, 0.0015, 0.004, 0.009, 0.018, 0.03,
                               0.048))


def vacuum_table(start_s: float = 0.0, duration_s: float = 0.1, p_max_MPa: float | None = None,
                 base: Table1D = MEMBRANE_REPORT_VACUUM_RAMP) -> Table1D:
    """The pressure curve ``base`` stretched to ``duration_s`` from ``start_s``, optionally scaled
    to end at ``p_max_MPa``, zero before and held after (a hold point far in time)."""
    x = np.asarray(base.x, float)
    y = np.asarray(base.y, float)
    t = start_s + (x - x[0]) * duration_s / (x[-1] - x[0])
    if p_max_MPa is not None:
        y = y * p_max_MPa / y[-1]
    xs, ys = list(t), list(y)
    if xs[0] > 0:
        xs, ys = [0.0] + xs, [0.0] + ys
    xs.append(xs[-1] + 1e9)
    ys.append(ys[-1])
    return Table1D(tuple(xs), tuple(ys))


def rotation_matrix(axis, angle_rad: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * K @ K


class FrameRotation:
    """Rigid rotation of the frame about its hinge: u(t, X) = R(theta(t)) (S(X) - P) + P - X.

    hinge_point (mm), hinge_axis (direction, right-hand rule for positive angles); angle:
    a ``Table1D`` time (s) -> degrees, or a callable t -> degrees. S is the in-plane
    pre-stretch of the membrane spanned in the frame, S(X) = c + prestretch (X - c) in x and
    y about ``centre`` (1: none); a spanned diaphragm has out-of-plane stiffness from the
    start, which the vacuum loading needs (a slack rubber sheet has none).
    """

    def __init__(self, hinge_point, hinge_axis, angle_deg, prestretch: float = 1.0, centre=(0.0, 0.0)):
        self.P = np.asarray(hinge_point, float)
        self.axis = np.asarray(hinge_axis, float) / np.linalg.norm(hinge_axis)
        self.angle = angle_deg
        self.prestretch = float(prestretch)
        self.centre = np.array([centre[0], centre[1], 0.0], dtype=float)

    def spanned(self, X: np.ndarray) -> np.ndarray:
        """S(X): reference points of the membrane stretched in its frame."""
        X = np.asarray(X, float).reshape(-1, 3)
        Y = X.copy()
        Y[:, :2] = self.centre[:2] + self.prestretch * (X[:, :2] - self.centre[:2])
        return Y

    def angle_at(self, t: float) -> float:
        return float(self.angle(t))

    def positions(self, t: float, X: np.ndarray, spanned: bool = True) -> np.ndarray:
        R = rotation_matrix(self.axis, math.radians(self.angle_at(t)))
        Y = self.spanned(X) if spanned else np.asarray(X, float).reshape(-1, 3)
        return (Y - self.P) @ R.T + self.P

    def __call__(self, t: float, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, float).reshape(-1, 3)
        return self.positions(t, X) - X

    def velocity(self, t: float, X: np.ndarray, dt: float = 1e-6) -> np.ndarray:
        return (self(t + dt, X) - self(t, X)) / dt


def outline_nodes(ply, layer: int, tol: float = 1e-6) -> np.ndarray:
    """Local nodes (owned and ghost) of a rectangular layer's outline (its bounding box edges)."""
    X = ply.reference_points()
    on = ply.node_layer == layer
    comm = ply.mesh.comm
    from mpi4py import MPI

    lo = [comm.allreduce(X[on, i].min(initial=np.inf), op=MPI.MIN) for i in (0, 1)]
    hi = [comm.allreduce(X[on, i].max(initial=-np.inf), op=MPI.MAX) for i in (0, 1)]
    size = max(hi[0] - lo[0], hi[1] - lo[1])
    edge = np.zeros(X.shape[0], dtype=bool)
    for i in (0, 1):
        edge |= np.abs(X[:, i] - lo[i]) <= tol * size
        edge |= np.abs(X[:, i] - hi[i]) <= tol * size
    return np.flatnonzero(on & edge)


def frame_condition(ply, membrane_layer: int, rotation: FrameRotation, name: str = "frame") -> DirichletCondition:
    """The membrane's outline held by the rotating frame (all three components)."""
    return DirichletCondition(select=lambda p: outline_nodes(p, membrane_layer), components=(0, 1, 2),
                              nodal_value=rotation, name=name)


class LayerPressure(FollowerPressureTerm):
    """Follower pressure p(t) (MPa) on the cells of some layers (``FormingModel(extras=[...])``).

    Residual p (g1 x g2) . v over the layer's reference area (force -p n dA): p > 0 pushes
    against the layer's normal. pressure: ``Table1D`` or callable t -> MPa. layers: layer
    indices of a stack (None: the whole mesh).
    """

    def __init__(self, pressure, layers=None, name: str = "vacuum"):
        self.pressure_fn = pressure
        self.layers = None if layers is None else tuple(int(k) for k in layers)
        self.name = name

    def build(self, model):
        ply = model.ply
        mesh = ply.mesh
        md = {"quadrature_degree": 1}
        if self.layers is None:
            dxs = ufl.dx(domain=mesh, metadata=md)
        else:
            dxs = ufl.dx(domain=mesh, subdomain_data=ply.cell_tags, metadata=md)
            dxs = sum((dxs(k + 1) for k in self.layers[1:]), dxs(self.layers[0] + 1))
        FollowerPressureTerm.__init__(self, ply, self.pressure_fn, model.v, dxs, self.name)
        n = ufl.cross(ply.kin.g1, ply.kin.g2)
        self.force_forms = [fem.form(-self.pressure * n[i] * dxs) for i in range(3)]
        return self.residual

    def total_force(self, model) -> np.ndarray:
        """Resultant of the pressure on the layers (N), -p int n dA."""
        return np.array([model._sum(f) for f in self.force_forms])


def diaphragm_layers(plies, membrane_material, membrane_thickness: float, name: str = "diaphragm"):
    """Layers bottom to top: the plies (with their own outlines, under the membrane), then the
    rubber membrane on the frame outline (the laminate's blank outline)."""
    if getattr(membrane_material, "bending", None) is not None:
        raise ValueError("the diaphragm is a membrane: use a rubber law without bending")
    return list(plies) + [Layer(name, membrane_material, membrane_thickness, (0.0, 90.0))]


def start_tilted(model, rotation: FrameRotation, t0: float = 0.0, membrane_layer: int | None = None):
    """Put the stack in the frame's position at t0 (the membrane layer spanned, the plies
    rigidly rotated with it: an equilibrium state, the membrane's homogeneous pre-stretch
    needs no load) and prime the predictor with the rigid rotation rate (call before the
    first increment)."""
    X = model.ply.reference_points()
    node_layer = model.ply.node_layer
    mem = node_layer == (node_layer.max() if membrane_layer is None else membrane_layer)
    x = rotation.positions(t0, X, spanned=False)
    x[mem] = rotation.positions(t0, X[mem])
    dt = 1e-6
    x1 = rotation.positions(t0 + dt, X, spanned=False)
    x1[mem] = rotation.positions(t0 + dt, X[mem])
    model.start_from((x - X).ravel(), velocity=(x1 - x) / dt)


def conformity(model, tool_index: int, layers, tolerance_mm: float, region=None) -> dict:
    """Fraction of the nodes of ``layers`` within ``tolerance_mm`` of tool ``tool_index``
    (effective gap), and the largest gap (bridging) over the nodes selected by ``region``
    (callable on reference (x, y) -> bool, default all nodes of the layers)."""
    from mpi4py import MPI

    gaps = model.nodal_gaps()[tool_index]
    n = gaps.size
    X = model.ply.reference_points()[:n]
    node_layer = model.ply.node_layer[:n]
    sel = np.isin(node_layer, list(layers))
    if region is not None:
        sel &= np.asarray(region(X[:, :2]), dtype=bool)
    comm = model.comm
    count = comm.allreduce(int(sel.sum()))
    touching = comm.allreduce(int((gaps[sel] <= tolerance_mm).sum()))
    return {"fraction_in_contact": touching / max(count, 1),
            "max_gap_mm": comm.allreduce(gaps[sel].max(initial=-np.inf), op=MPI.MAX),
            "nodes": count}


def build_diaphragm_model(comm, plies, membrane_material, membrane_thickness: float, frame_size_mm,
                          element_size_mm: float, tools, *, hinge_x_mm: float | None = None,
                          tilt_deg: float = 0.0, rotation_end_s: float = 0.5, vacuum=None, prestretch: float = 1.05,
                          interface=None, damping: float = 1e-5, penalty_factor: float = 0.1, **model_options):
    """A complete diaphragm-forming model (module docstring).

    plies: ``Layer`` s bottom to top (their ``outline`` inside the frame); the membrane is
    added on top on the rectangular frame outline ``frame_size_mm`` = (Lx, Ly) centred at
    the origin. The frame is hinged at x = ``hinge_x_mm`` (default its -x edge), axis +y, at
    the membrane's mid-surface height, and turns from ``tilt_deg`` (the far edge raised) to
    0 between t = 0 and ``rotation_end_s``, the membrane pre-stretched by ``prestretch``
    in its frame (``FrameRotation``). vacuum: pressure table (MPa) on the membrane
    (default the membrane-preforming report Fig. 7 from ``rotation_end_s`` over 0.5 s). interface: the stack's
    interface law (default ``Tack`` on Coulomb 0.3). Returns (model, info dict).
    """
    from drape_fenicsx.forms.contact import Coulomb
    from drape_fenicsx.forms.interface_laws import Tack
    from drape_fenicsx.laminate import Laminate, stack_mesh
    from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
    from drape_fenicsx.model import FormingModel

    layers = diaphragm_layers(plies, membrane_material, membrane_thickness)
    lx, ly = frame_size_mm
    msh, cells, facets, reports = stack_mesh(comm, layers, rectangle_outline(lx, ly, (0.0, 0.0)), element_size_mm)
    lam = Laminate(msh, cells, layers, z_bottom=0.0, facet_tags=facets, reports=reports)
    membrane = len(layers) - 1
    hinge = (-0.5 * lx if hinge_x_mm is None else hinge_x_mm, 0.0, float(lam.z_mid[membrane]))
    angle = Table1D((0.0, rotation_end_s, rotation_end_s + 1e9), (-tilt_deg, 0.0, 0.0))
    rotation = FrameRotation(hinge, (0.0, 1.0, 0.0), angle, prestretch=prestretch)
    vac = LayerPressure(vacuum if vacuum is not None else vacuum_table(rotation_end_s, 0.5), layers=(membrane,))
    law = interface if interface is not None else Tack(base=Coulomb(0.3), strength_MPa=5e-3, opening_mm=0.1)
    model = FormingModel(lam, tools, dirichlet=[frame_condition(lam, membrane, rotation)], damping=damping,
                         ply_ply_law=law, penalty_factor=penalty_factor, extras=[vac], **model_options)
    if tilt_deg or prestretch != 1.0:
        start_tilted(model, rotation, 0.0, membrane)
    return model, {"rotation": rotation, "vacuum": vac, "membrane_layer": membrane, "laminate": lam}
