"""Wrinkling parameter zeta: the ply's curvature against the tool's.

The study of UD prepreg preforming under a vacuum membrane (report "Preforming process
simulation", sec. 6.2.1, after Haanappel and Dong & Wang) compares the local curvature of
the formed composite with the curvature of the tooling at every node, averages the nodal
differences over each element and weights the elements with their area:

    zeta = (1/A) sum_i A_i K_i^E,     K_i^E = mean over the element's nodes of |K_ply - K_tool|,

with the *modified mean curvature* K = (|k_I| + |k_II|)/2 (non-zero at a saddle, where the
mean curvature vanishes). zeta has units 1/mm; that report's Fig. 24 reads 0.0068 for a wrinkled
and 0.0003 for a well-draped blank. A_i is the deformed element area by default.

Ply principal curvatures. The nodal curvature tensor b_ab (second fundamental form in the
reference coordinates X, Voigt (b_xx, b_yy, b_xy) with b_xy the tensor component) is the
discrete shape operator of ``forms/bending.py`` (the operator behind ``model.bending.kappa``,
here evaluated without a clamp term, for any displacement), and the metric is C = F^T F
(lumped to the nodes with the vertex rule). The principal curvatures solve the generalised
eigenproblem

    det(b - k C) = 0      (k = eigenvalues of L^-1 b L^-T, C = L L^T),

which for an inextensible ply (C ~ I) is the plain eigenvalue problem of b.

Tool curvature. Every node is referred to one tool: a node is "in contact" with a tool when
its effective gap g_eff = sdf(x - s m) - t/2 is below ``contact_tolerance``; the reference
tool of a node is the one with the smallest |g_eff| (with several tools, the one it touches).
Nodes in contact with no tool are handled by ``free_nodes``:

* ``"nearest"`` (default): compared with the nearest tool anyway (a wrinkle lifting off the
  tool counts against the tool it lifts off);
* ``"exclude"``: left out of the average (elements without any included node drop out of
  both sums);
* ``"flat"``: compared with zero curvature (K_tool = 0), i.e. their own K is counted.

Two evaluations of K_tool (``reference``):

* ``"discrete"`` (default): each node is projected onto the surface parallel to its tool at
  the ply's mid-surface offset, y = x - (sdf(x) - t/2) grad sdf (the closest point, exact for
  true signed distances), and the *same* discrete curvature operator is applied to the
  projected node positions. The discretisation error of the operator then cancels: on a P1
  surface inscribed in a cylinder of radius R with an angle theta = h/R between neighbouring
  nodes the operator returns cos(theta/2)/R (0.35 % low at h = 5 mm, R = 30 mm), and at the
  ply's free edge the nodal star is cut in half, so a perfectly draped ply would otherwise
  show a spurious zeta. With this reference zeta = 0 to round-off for a ply lying exactly on
  any tool, and a wrinkle counts as its deviation from the tool shape.
* ``"analytic"``: principal curvatures of the tool surface from the signed distance function:
  the Hessian H of sdf at y (UFL ``diff`` twice of ``tool.shape.sdf``), restricted to the
  tangent plane, k = eig(T^T H T) / |grad sdf| (T an orthonormal tangent basis). For a ply
  draped on a cylinder of radius R_tool this gives 1/(R_tool + t/2) at the mid-surface
  offset (= 1/R for the ply's own radius R). The ply side keeps the operator's O(h^2/R^2)
  and free-edge errors, so boundary nodes are excluded by default (``exclude_boundary``).
  Triangulated (STL) tools have piecewise flat facets: use ``"discrete"`` for them.

Sign convention of the reported principal curvatures: ply k from b with the normal g1 x g2
(+z for the flat reference), tool k positive for a convex tool (SDF Hessian). zeta uses
absolute values only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem, la

from drape_fenicsx.forms.bending import curvature_pairing, lumped_area
from drape_fenicsx.forms.quadrature import dx_vertex
from drape_fenicsx.kinematics import PlyKinematics
from drape_fenicsx.postprocess.layers import cache, function, layers_of, set_cell_values, set_node_values

REFERENCES = ("discrete", "analytic")
FREE_NODES = ("nearest", "exclude", "flat")


# ============================================================================ curvature operator
class NodalCurvature:
    """Nodal curvature b (Voigt) and metric C (Voigt C_xx, C_yy, C_xy) of a displacement ``w``.

    kappa_a = <b(w), psi_a> / m_a (forms/bending.py, no clamp term), C_a = int C psi_a / m_a
    (vertex rule). Values at all local nodes (ghosts updated).
    """

    def __init__(self, lv, jit_options=None):
        mesh = lv.mesh
        self.lv = lv
        self.w = fem.Function(lv.V, name="curvature_displacement")
        kin = PlyKinematics(self.w, lv.kin.a, 0.0)
        T = fem.functionspace(mesh, ("Lagrange", 1, (3,)))
        tau = ufl.TestFunction(T)
        self._h = fem.form(curvature_pairing(kin, tau), jit_options=jit_options)
        C = kin.C
        self._c = fem.form(ufl.inner(ufl.as_vector([C[0, 0], C[1, 1], C[0, 1]]), tau) * dx_vertex(mesh),
                           jit_options=jit_options)
        q = ufl.TestFunction(fem.functionspace(mesh, ("Lagrange", 1)))
        m = fem.assemble_vector(fem.form(lumped_area(q), jit_options=jit_options))
        m.scatter_reverse(la.InsertMode.add)
        m.scatter_forward()
        self.m = m.array[: lv.n_nodes_local].copy()

    def _nodal(self, form) -> np.ndarray:
        b = fem.assemble_vector(form)
        b.scatter_reverse(la.InsertMode.add)
        b.scatter_forward()
        return b.array.reshape(-1, 3)[: self.lv.n_nodes_local] / self.m[:, None]

    def evaluate(self, w_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(kappa, C) at all local nodes for the displacement values w (local nodes, 3)."""
        self.w.x.array[:] = np.asarray(w_values, dtype=float).ravel()
        self.w.x.scatter_forward()
        return self._nodal(self._h), self._nodal(self._c)


def principal_curvatures(kappa: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Solutions k of det(b - k C) = 0 per node, ascending: (N, 2). Voigt inputs (N, 3)."""
    n = kappa.shape[0]
    B = np.empty((n, 2, 2))
    G = np.empty((n, 2, 2))
    for M, v in ((B, kappa), (G, C)):
        M[:, 0, 0], M[:, 1, 1] = v[:, 0], v[:, 1]
        M[:, 0, 1] = M[:, 1, 0] = v[:, 2]
    Li = np.linalg.inv(np.linalg.cholesky(G))
    S = Li @ B @ np.swapaxes(Li, 1, 2)
    return np.linalg.eigvalsh(0.5 * (S + np.swapaxes(S, 1, 2)))


def modified_mean_curvature(k: np.ndarray) -> np.ndarray:
    """K = (|k_I| + |k_II|)/2 (after Dong and Wang)."""
    return 0.5 * np.abs(k).sum(axis=-1)


def tangent_principal_curvatures(H: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """Principal curvatures of the level set with gradient ``grad`` and Hessian ``H`` (N, 2)."""
    gn = np.linalg.norm(grad, axis=1)
    n = grad / gn[:, None]
    e = np.eye(3)[np.argmin(np.abs(n), axis=1)]  # the axis least aligned with n
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(n, t1)
    T = np.stack([t1, t2], axis=2)  # (N, 3, 2)
    M = np.swapaxes(T, 1, 2) @ H @ T / gn[:, None, None]
    return np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, 1, 2)))


# ============================================================================ tool geometry
def _tool_expression(model, tt, space):
    """UFL per node: y (closest point at the mid-surface offset, global), g_eff, grad sdf(y),
    Hessian sdf(y): 16 components."""
    ply = model.ply
    kin = layers_of(model).kin
    m = ufl.as_vector([float(c) for c in tt.tool.direction])
    shift = tt.s * m
    x = ufl.variable(kin.position - shift)
    g = tt.tool.shape.sdf(x)
    grad = ufl.diff(g, x)
    n = grad / ufl.sqrt(ufl.dot(grad, grad))
    g_eff = g - 0.5 * ply.thickness
    y = ufl.variable(x - g_eff * n)
    grad_y = ufl.diff(tt.tool.shape.sdf(y), y)
    H = ufl.diff(grad_y, y)
    comps = [y[i] + shift[i] for i in range(3)] + [g_eff] + [grad_y[i] for i in range(3)] + \
        [H[i, j] for i in range(3) for j in range(3)]
    return fem.Expression(ufl.as_vector(comps), space.element.interpolation_points,
                          jit_options=getattr(model, "jit_options", None))


@dataclass
class WrinklingResult:
    """zeta per ply (1/mm) and the nodal / cell fields behind it (owned nodes for arrays)."""

    zeta: np.ndarray
    K_ply: fem.Function
    K_tool: fem.Function
    dK: fem.Function
    K_cell: fem.Function
    included: fem.Function
    k_ply: np.ndarray
    k_tool: np.ndarray
    tool_index: np.ndarray
    in_contact: np.ndarray
    reference: str
    free_nodes: str


class Wrinkling:
    """Evaluator of zeta for one model (compiled once; call ``evaluate`` after each increment).

    Args:
        reference: "discrete" or "analytic" tool curvature (module docstring).
        free_nodes: "nearest", "exclude" or "flat" for nodes not in contact with any tool.
        contact_tolerance: g_eff (mm) below which a node touches a tool; default 10 % of the
            thickest ply.
        exclude_boundary: leave the nodes on the ply outline out; default True for the
            analytic reference (the nodal curvature is cut off at a free edge), else False.
        area: "deformed" (default) or "reference" element areas as weights.
    """

    def __init__(self, model, reference: str = "discrete", free_nodes: str = "nearest",
                 contact_tolerance: float | None = None, exclude_boundary: bool | None = None,
                 area: str = "deformed"):
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {REFERENCES}")
        if free_nodes not in FREE_NODES:
            raise ValueError(f"free_nodes must be one of {FREE_NODES}")
        if area not in ("deformed", "reference"):
            raise ValueError("area must be 'deformed' or 'reference'")
        self.model = model
        self.lv = lv = layers_of(model)
        self.reference, self.free_nodes, self.area = reference, free_nodes, area
        self.contact_tolerance = 0.1 * float(lv.thickness0.max()) if contact_tolerance is None \
            else float(contact_tolerance)
        self.exclude_boundary = (reference == "analytic") if exclude_boundary is None else bool(exclude_boundary)
        jit = getattr(model, "jit_options", None)
        c = cache(model)
        if "nodal_curvature" not in c:
            c["nodal_curvature"] = NodalCurvature(lv, jit)
        self.curv = c["nodal_curvature"]
        self.tool_terms = list(model.tool_terms)
        if self.tool_terms:
            if "tool_exprs" not in c:
                space = fem.functionspace(lv.mesh, ("Lagrange", 1, (16,)))
                c["tool_exprs"] = (space, [_tool_expression(model, tt, space) for tt in self.tool_terms])
            self._tspace, self._texprs = c["tool_exprs"]
            self._tf = fem.Function(self._tspace)

    # ------------------------------------------------------------------ pieces
    def tool_data(self):
        """Per tool at all local nodes: (Y (T, N, 3), g_eff (T, N), grad (T, N, 3), H (T, N, 3, 3))."""
        self.model.update_tool_fields()  # triangulated tools: closest points at the current state
        N = self.lv.n_nodes_local
        Y, G, D, H = [], [], [], []
        for e in self._texprs:
            self._tf.interpolate(e)
            a = self._tf.x.array.reshape(-1, 16)[:N]
            Y.append(a[:, :3])
            G.append(a[:, 3])
            D.append(a[:, 4:7])
            H.append(a[:, 7:].reshape(-1, 3, 3))
        return np.array(Y), np.array(G), np.array(D), np.array(H)

    def evaluate(self, region=None, state=None) -> WrinklingResult:
        """zeta per ply at the current state; ``region``: callable on reference cell centroids
        (n, 2) -> bool, or a boolean mask over the owned cells, restricting the average."""
        from drape_fenicsx.postprocess.fields import cell_state

        lv, model = self.lv, self.model
        model.ply.u.x.scatter_forward()
        N, n = lv.n_nodes_local, lv.n_nodes
        u = model.ply.u.x.array.reshape(-1, 3)[:N]
        kap, Cm = self.curv.evaluate(u)
        k_ply = principal_curvatures(kap, Cm)
        K_ply = modified_mean_curvature(k_ply)

        tool_index = np.full(N, -1, dtype=np.int64)
        in_contact = np.zeros(N, dtype=bool)
        k_tool = np.zeros((N, 2))
        if self.tool_terms:
            Y, G, D, H = self.tool_data()
            tool_index = np.argmin(np.abs(G), axis=0)
            rows = np.arange(N)
            g_sel = G[tool_index, rows]
            in_contact = g_sel <= self.contact_tolerance
            if self.reference == "discrete":
                w_tool = Y[tool_index, rows] - lv.X
                kt, Ct = self.curv.evaluate(w_tool)
                k_tool = principal_curvatures(kt, Ct)
            else:
                k_tool = tangent_principal_curvatures(H[tool_index, rows], D[tool_index, rows])
        K_tool = modified_mean_curvature(k_tool)
        included = np.ones(N, dtype=bool)
        if self.free_nodes == "flat":
            K_tool = np.where(in_contact, K_tool, 0.0)
        elif self.free_nodes == "exclude":
            included &= in_contact
        if self.exclude_boundary:
            included &= ~lv.boundary_node
        dK = np.abs(K_ply - K_tool)

        # element values: mean over the element's included nodes
        cn = lv.cell_nodes
        inc_c = included[cn]
        cnt = inc_c.sum(axis=1)
        KE = np.where(cnt > 0, (dK[cn] * inc_c).sum(axis=1) / np.maximum(cnt, 1), 0.0)
        state = state if state is not None else cell_state(model)
        A = state.area if self.area == "deformed" else lv.area_ref
        use = cnt[: lv.n_cells] > 0
        if region is not None:
            mask = region(lv.centroid_ref[: lv.n_cells]) if callable(region) else np.asarray(region, dtype=bool)
            use &= np.asarray(mask, dtype=bool)[: lv.n_cells]
        zeta = np.zeros(lv.n_layers)
        for k in range(lv.n_layers):
            cells = lv.owned_cells(k)
            cells = cells[use[cells]]
            a_sum = lv.sum(A[cells].sum())
            zeta[k] = lv.sum((A[cells] * KE[cells]).sum()) / a_sum if a_sum > 0 else 0.0

        fK, fT, fd, finc = (function(model, nm, "P1") for nm in
                            ("curvature_K_ply_per_mm", "curvature_K_tool_per_mm", "curvature_dK_per_mm",
                             "wrinkling_included"))
        for f, v in ((fK, K_ply), (fT, K_tool), (fd, dK), (finc, included.astype(float))):
            set_node_values(f, v[:n], n)
        fc = function(model, "wrinkling_K_element_per_mm")
        set_cell_values(fc, KE)
        return WrinklingResult(zeta=zeta, K_ply=fK, K_tool=fT, dK=fd, K_cell=fc, included=finc,
                               k_ply=k_ply[:n], k_tool=k_tool[:n], tool_index=tool_index[:n],
                               in_contact=in_contact[:n], reference=self.reference, free_nodes=self.free_nodes)


def evaluate_wrinkling(model, region=None, **options) -> WrinklingResult:
    """zeta per ply (and the fields behind it) with a cached evaluator; ``options`` go to
    ``Wrinkling`` (reference, free_nodes, contact_tolerance, exclude_boundary, area)."""
    c = cache(model).setdefault("wrinkling", {})
    key = tuple(sorted(options.items()))
    if key not in c:
        c[key] = Wrinkling(model, **options)
    return c[key].evaluate(region=region)


def wrinkling_parameter(model, region=None, **options) -> np.ndarray:
    """zeta (1/mm) of every ply, bottom to top."""
    return evaluate_wrinkling(model, region=region, **options).zeta
