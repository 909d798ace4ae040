"""Ply-ply contact: node-to-surface penalty contact with friction between the plies of a stack.

Every node of ply k (the slave) is paired with the closest point of the nearest ply below
it (the master surface: a triangle of ply j < k, the first lower ply found within reach,
so local patches are handled). The pairing follows the slip: it is refreshed by a
closest-point projection at the start of every increment (KD-tree on triangle centroids,
scipy), and within the increment the slave is projected onto the plane of its triangle
(barycentric coordinates xi may leave the triangle slightly), so the sparsity pattern is
fixed while Newton iterates.

On the slave side the master is represented by fields (P1 on the slave nodes): master
point x_m, unit normal n_m, its displacement over the increment dx_m, its thickness t_m.
The slave traction f (force per reference area) is then plain UFL, with the same interface
laws as tool contact (``forms/interface_laws.py``):

    g   = n_m . (x_s - x_m) - (t_s + t_m)/2          p = law.normal_pressure or k <-g>
    s   = (I - n_m n_m)(dx_s - dx_m)                 tau = law.critical_stress(p, |s|/dt, T, ...)
    f   = p n_m - tau s / sqrt(|s|^2 + eps^2)

It is evaluated at the nodes (vertex rule, lumped slave area m_s) with its derivative
D = df/du_s. Action and reaction: the slave gets m_s f, the master nodes -xi_j m_s f. With
the projection (xi, n_m) frozen in the linearisation, f depends on u_s - sum_j xi_j u_mj
only, which gives every Jacobian block from D:

    dR_s/du_s = -m D,  dR_s/du_mj = dR_mj/du_s = xi_j m D,  dR_mj/du_mk = -xi_j xi_k m D.

With the projection (xi, n_m) frozen, the Jacobian is not the derivative of the residual
wherever the master surface is curved or the slave slides within the increment (30 % off on
the curved, sliding state of the test below); Newton then converges linearly (a residual
ratio of 0.02-0.05 per iteration in the tail on a three-ply double dome). So the projection
is linearised too (``linearise_projection``, the default; 15 mm double dome: 55 increments /
629 Newton iterations instead of 77 / 801). UFL
gives the partial derivatives of f with respect to the master fields (F_x = df/dx_m,
F_n = df/dn_m, F_d = df/d(dx_m)), and the derivatives of the projection map
(x_s, P_1..3) -> (xi, n_m, x_m, dx_m), a few lines of vector algebra, are taken by central
differences in numpy (vectorised over all pairs). The chain rule then gives

    df/du_b = D delta_bs + F_x dx_m/du_b + F_n dn_m/du_b + F_d d(dx_m)/du_b,
    dR_s/du_b = -m df/du_b,      dR_mj/du_b = m (xi_j df/du_b + f (dxi_j/du_b)^T).

A finite-difference check of the assembled contact Jacobian is in tests/test_ply_contact.py.
"""

from __future__ import annotations

import numpy as np
import ufl
from ufl.core.expr import Expr
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc
from scipy.spatial import cKDTree

from drape_fenicsx.forms import contact
from drape_fenicsx.terms.base import State, Term


class PlyContact(Term):
    """Contact between all plies of a ``Laminate``, a term of the ``FormingModel``.

    It is assembled outside UFL (``add_residual``, ``jacobian_values``), so its ``residual`` is
    None; the hooks re-pair slaves and masters at the start of every increment, project them
    before every residual evaluation and record pressure, gap and slip when a step is accepted.

    Args:
        laminate: the stack.
        law: interface law object (``critical_stress``, optional ``normal_pressure``), the
            same for every interface of the stack.
        k_n: penalty (N/mm^3); eps: friction regularisation (mm, or a UFL v_eps * dt); dt: the model's dt Constant.
        reach: a slave looks for a master within reach * (t_s + t_m) + h of its position.
    """

    name = "ply_contact"

    def __init__(self, laminate, law, k_n: float, eps: float, dt, h: float, reach: float = 3.0,
                 friction_model: str = "regularised", jit_options=None, edge_tolerance: float = 0.25,
                 linearise_projection: bool = True):
        self.lam = laminate
        self.comm = laminate.mesh.comm
        self.k_n, self.dt, self.h, self.reach = float(k_n), dt, float(h), float(reach)
        self.eps = eps if isinstance(eps, Expr) else float(eps)  # mm, or v_eps * dt (UFL)
        # a slave whose projection lies beyond a master triangle's edge by more than this
        # (barycentric coordinate < -edge_tolerance: off the edge of a smaller ply below, e.g.
        # a diaphragm or a ply beside a patch) is not paired with that ply
        self.edge_tolerance = float(edge_tolerance)
        V = laminate.V
        self.V = V
        self.friction_model = friction_model
        self._linearise = bool(linearise_projection)
        imap = V.dofmap.index_map
        self.n_owned = imap.size_local
        self.n_local = imap.size_local + imap.num_ghosts
        self.global_nodes = imap.local_to_global(np.arange(self.n_local, dtype=np.int32))
        self.ranges = self.comm.allgather(imap.local_range)
        self.N = imap.size_global
        self._gather_static()
        self._build_fields_and_expressions(law, jit_options)
        self.pairs = None
        self.stats = {}
        self.slip_accumulated = np.zeros(self.n_owned)
        self.pattern_version = 0

    # ------------------------------------------------------------------ term hooks
    def start_increment(self, t_new, dt):
        self.new_increment()  # re-pair slaves and masters where the plies are now

    def update(self):
        if self.pairs is not None:
            self.update_fields()

    def accept(self):
        self.update_fields()
        self.record()

    def state(self) -> State:
        slip = np.zeros(self.n_local)
        slip[: self.n_owned] = self.slip_accumulated
        st = State(nodal={"slip_accumulated": (self.V, slip.reshape(-1, 1))})
        return st.add("t_hist", self.t_hist) if self.t_hist is not None else st

    def restore(self, state: State):
        self.slip_accumulated = np.asarray(state.nodal["slip_accumulated"][1]).ravel()[: self.n_owned].copy()
        if self.t_hist is not None:
            state.put("t_hist", self.t_hist)

    # ------------------------------------------------------------------ static data
    def _gather_static(self):
        lam = self.lam
        n = self.n_owned
        X = lam.reference_points()
        Xg = np.empty((self.N, 3))
        layer_g = np.empty(self.N, dtype=np.int32)
        parts = self.comm.allgather((self.global_nodes[:n], X[:n], lam.node_layer[:n]))
        for g, x, l in parts:
            Xg[g] = x
            layer_g[g] = l
        self.X_ref = Xg
        self.node_layer_g = layer_g
        # triangles (global node ids) with their layer; owned cells of every rank
        tdim = lam.mesh.topology.dim
        nc = lam.mesh.topology.index_map(tdim).size_local
        cells = self.global_nodes[lam.V.dofmap.list[:nc]]
        lay = lam.cell_layer[:nc]
        parts = self.comm.allgather((cells, lay))
        self.tri = np.concatenate([c for c, _ in parts]).astype(np.int64)
        self.tri_layer = np.concatenate([l for _, l in parts])
        # orient every triangle so its reference normal is +z (the stack's up direction)
        P = Xg[self.tri]
        nz = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 2]
        flip = nz < 0
        self.tri[flip] = self.tri[flip][:, [0, 2, 1]]
        self.thick_layer = np.array([l.thickness for l in lam.layers])
        q = ufl.TestFunction(fem.functionspace(lam.mesh, ("Lagrange", 1)))
        from drape_fenicsx.forms.bending import lumped_area

        mvec = fem_petsc.assemble_vector(fem.form(lumped_area(q)))
        mvec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.m = mvec.array_r[:n].copy()
        mvec.destroy()
        self.slaves = np.flatnonzero(lam.node_layer[:n] > 0)  # bottom ply has nothing below

    # ------------------------------------------------------------------ UFL part
    def _build_fields_and_expressions(self, law, jit_options):
        lam = self.lam
        mesh, V = lam.mesh, self.V
        P1 = fem.functionspace(mesh, ("Lagrange", 1))
        self.xm = fem.Function(V, name="master_point")
        self.dxm = fem.Function(V, name="master_increment")
        self.nm = fem.Function(V, name="master_normal")
        self.tm = fem.Function(P1, name="master_thickness")
        self.active = fem.Function(P1, name="ply_contact_active")
        self.laws = {}
        self.law = law
        uv = ufl.variable(lam.u)
        # the master fields as variables: f is differentiated with respect to them too
        xm, nm, dxm = ufl.variable(self.xm), ufl.variable(self.nm), ufl.variable(self.dxm)
        xs = lam.kin.X3 + uv
        dxs = uv - lam.u_prev
        gap = ufl.dot(nm, xs - xm) - 0.5 * (lam.thickness + self.tm)
        gap_prev = ufl.dot(nm, (xs - dxs) - (xm - dxm)) - 0.5 * (lam.thickness + self.tm)
        law0 = law
        p = law0.normal_pressure(gap, self.k_n, gap_rate=(gap - gap_prev) / self.dt) \
            if hasattr(law0, "normal_pressure") else contact.contact_pressure(gap, self.k_n)
        slip = contact.slip_increment(dxs - dxm, nm)
        slip_rate = ufl.sqrt(ufl.dot(slip, slip) + self.eps**2) / self.dt
        tau = law0.critical_stress(ufl.max_value(p, 0.0), slip_rate=slip_rate, temperature=lam.temperature, gap=gap,
                                   dt=self.dt, slip=slip, normal_traction=p)
        self.t_hist = None
        if not law0.is_active():
            t_f = ufl.as_vector([0.0] * 3)
        elif self.friction_model == "return_mapping":
            # elastic predictor / return mapping with the slave's friction history (forms/contact.py)
            self.t_hist = fem.Function(V, name="ply_friction_history")
            k_t = getattr(law0, "tangential_penalty", None) or self.k_n
            t_f = contact.return_mapping_traction(self.t_hist, nm, slip, k_t, tau)
        else:
            t_f = contact.friction_traction(tau, slip, self.eps)
        f = self.active * (p * nm + t_f)
        self.traction = f  # slave traction (UFL), also evaluated node by node by the explicit driver
        D = ufl.diff(f, uv)
        T3 = fem.functionspace(mesh, ("Lagrange", 1, (3, 3)))
        pts = V.element.interpolation_points
        # dF/d(master fields), compiled only when the projection is linearised (see the setter)
        self._F_master = [(fem.Function(T3), fem.Expression(ufl.diff(f, var), T3.element.interpolation_points,
                                                            jit_options=jit_options))
                          for var in (xm, nm, dxm)] if self._linearise else []
        self._f = fem.Function(V)
        self._D = fem.Function(T3)
        self._p = fem.Function(P1, name="ply_contact_pressure_MPa")
        self._g = fem.Function(P1, name="ply_gap_mm")
        self._f_expr = fem.Expression(f, pts, jit_options=jit_options)
        self._D_expr = fem.Expression(D, T3.element.interpolation_points, jit_options=jit_options)
        self._p_expr = fem.Expression(self.active * p, P1.element.interpolation_points, jit_options=jit_options)
        self._g_expr = fem.Expression(gap, P1.element.interpolation_points, jit_options=jit_options)
        if self.t_hist is not None:
            self._tf_expr = fem.Expression(self.active * t_f, pts, jit_options=jit_options)
            self._tf_new = fem.Function(V)

    # ------------------------------------------------------------------ geometry
    def _positions(self, u: fem.Function) -> np.ndarray:
        """Current positions of all nodes of the stack (global numbering), on every rank."""
        n = self.n_owned
        parts = self.comm.allgather((self.global_nodes[:n], u.x.array.reshape(-1, 3)[:n]))
        U = np.empty((self.N, 3))
        for g, d in parts:
            U[g] = d
        return self.X_ref + U

    @property
    def linearise_projection(self) -> bool:
        """Whether the Jacobian differentiates the projection (xi, n_m); see the module docstring."""
        return self._linearise

    @linearise_projection.setter
    def linearise_projection(self, value: bool):
        # switching on needs the master-field derivative Expressions, compiled at construction
        if value and not self._F_master:
            raise ValueError("PlyContact was built with linearise_projection=False: "
                             "construct it with linearise_projection=True to switch it on")
        self._linearise = bool(value)

    def new_increment(self):
        """Pair every owned slave with a master triangle (closest point, nearest lower ply)."""
        lam = self.lam
        Xc = self._positions(lam.u_prev)  # state at the start of the increment
        self._x_start = Xc
        P = Xc[self.tri]
        centroids = P.mean(axis=1)
        n_s = self.slaves.size
        pair_tri = np.full(n_s, -1, dtype=np.int64)
        best = np.full(n_s, np.inf)
        xs = Xc[self.global_nodes[self.slaves]]
        s_layer = lam.node_layer[self.slaves]
        t_s = self.thick_layer[s_layer]
        for k in np.unique(s_layer):
            sel = np.flatnonzero(s_layer == k)
            for j in range(k - 1, -1, -1):  # nearest ply below first
                todo = sel[pair_tri[sel] < 0]
                if todo.size == 0:
                    break
                tids = np.flatnonzero(self.tri_layer == j)
                if tids.size == 0:
                    continue
                tree = cKDTree(centroids[tids])
                nn = min(6, tids.size)
                _, idx = tree.query(xs[todo], k=nn)
                idx = np.atleast_2d(idx).reshape(todo.size, nn)
                cand = tids[idx]  # (m, nn)
                cp, dist = _closest_points(xs[todo][:, None, :], P[cand])
                jbest = np.argmin(dist, axis=1)
                d = dist[np.arange(todo.size), jbest]
                reach = self.reach * (t_s[todo] + self.thick_layer[j]) + self.h
                ok = d <= reach
                Pb = P[cand[np.arange(todo.size), jbest]]
                nb = np.cross(Pb[:, 1] - Pb[:, 0], Pb[:, 2] - Pb[:, 0])
                nb /= np.linalg.norm(nb, axis=1)[:, None]
                ok &= _barycentric_in_plane(xs[todo], Pb, nb).min(axis=1) >= -self.edge_tolerance
                pair_tri[todo[ok]] = cand[np.arange(todo.size), jbest][ok]
                best[todo[ok]] = d[ok]
        self.pairs = pair_tri
        self._build_pattern()
        self.stats["paired_fraction"] = self.comm.allreduce(int((pair_tri >= 0).sum())) / max(
            self.comm.allreduce(n_s), 1)

    def _build_pattern(self):
        """COO pattern (global DOF indices) of all slave/master blocks of this increment."""
        ok = self.pairs >= 0
        s_glob = self.global_nodes[self.slaves[ok]]
        m_glob = self.tri[self.pairs[ok]]  # (n, 3)
        nodes = np.column_stack([s_glob, m_glob]).astype(np.int64)  # (n, 4): slave, m1, m2, m3
        comp = np.arange(3)
        shape = (nodes.shape[0], 4, 4, 3, 3)  # (pair, row node a, col node b, row comp, col comp)
        rows = 3 * nodes[:, :, None, None, None] + comp[None, None, None, :, None]
        cols = 3 * nodes[:, None, :, None, None] + comp[None, None, None, None, :]
        self.pattern_version += 1
        self.coo_rows = np.broadcast_to(rows, shape).reshape(-1).astype(PETSc.IntType)
        self.coo_cols = np.broadcast_to(cols, shape).reshape(-1).astype(PETSc.IntType)

    def update_fields(self):
        """Project every paired slave onto its master triangle at the current state."""
        lam = self.lam
        X = self._positions(lam.u)
        ok = self.pairs >= 0
        sl = self.slaves[ok]
        tri = self.tri[self.pairs[ok]]
        P = X[tri]
        P0 = self._x_start[tri]  # the master triangle at the start of the increment
        xs = X[self.global_nodes[sl]]
        xi, n, xm, dxm = _project(xs, P, P0)
        self.xi = xi
        self._geometry = (xs, P, P0)  # for the linearisation of the projection
        for f, vals in ((self.xm, xm), (self.dxm, dxm), (self.nm, n)):
            arr = f.x.array.reshape(-1, 3)
            arr[:] = 0.0
            arr[sl] = vals
            f.x.scatter_forward()
        tm = self.thick_layer[self.tri_layer[self.pairs[ok]]]
        self.tm.x.array[:] = 0.0
        self.tm.x.array[sl] = tm
        self.tm.x.scatter_forward()
        self.active.x.array[:] = 0.0
        self.active.x.array[sl] = self.pair_activity(sl, self.tri_layer[self.pairs[ok]])
        self.active.x.scatter_forward()

    def pair_activity(self, slaves, master_layers) -> np.ndarray:
        """1.0 for a slave-master pair whose two plies are both active (sequential forming), else 0.0."""
        lam = self.lam
        act = np.array(sorted(lam.active_layers))
        return (np.isin(lam.node_layer[slaves], act) & np.isin(master_layers, act)).astype(float)

    # ------------------------------------------------------------------ assembly
    def _nodal(self):
        self._f.interpolate(self._f_expr)
        ok = self.pairs >= 0
        sl = self.slaves[ok]
        f = self._f.x.array.reshape(-1, 3)[sl] * self.m[sl, None]
        return sl, f

    def add_residual(self, b: PETSc.Vec):
        """b += contact contributions (slave: -m f, masters: +xi_j m f); call before BCs."""
        sl, f = self._nodal()
        rows = np.concatenate([3 * self.global_nodes[sl][:, None] + np.arange(3)[None, :]] +
                              [3 * self.tri[self.pairs[self.pairs >= 0]][:, j][:, None] + np.arange(3)[None, :]
                               for j in range(3)]).reshape(-1).astype(PETSc.IntType)
        vals = np.concatenate([-f] + [self.xi[:, j][:, None] * f for j in range(3)]).reshape(-1)
        b.setValues(rows, vals, addv=PETSc.InsertMode.ADD_VALUES)
        b.assemblyBegin()
        b.assemblyEnd()

    def jacobian_values(self) -> np.ndarray:
        """Values for the COO pattern of this increment."""
        self._D.interpolate(self._D_expr)
        ok = self.pairs >= 0
        sl = self.slaves[ok]
        m = self.m[sl]
        D = self._D.x.array.reshape(-1, 3, 3)[sl]
        # R_a = w_a m f with w = (-1, xi_1, xi_2, xi_3)
        w = np.column_stack([-np.ones(sl.size), self.xi])
        if not self.linearise_projection:
            # f depends on y = u_s - sum xi_j u_mj only and dy/du_b = -w_b: dR_a/du_b = -w_a w_b m D
            coef = -(w[:, :, None] * w[:, None, :])
            return (coef[:, :, :, None, None] * (m[:, None, None] * D)[:, None, None, :, :]).reshape(-1)
        F = []
        for fn, expr in self._F_master:
            fn.interpolate(expr)
            F.append(fn.x.array.reshape(-1, 3, 3)[sl])
        dxi, dn, dxm, ddxm = _projection_derivatives(*self._geometry)  # (n, 3, 4, 3) each
        # df/du_b (n, b, 3, 3): the explicit slave dependence plus the chain through the projection
        dfdu = np.einsum("nik,nkbc->nbic", F[0], dxm) + np.einsum("nik,nkbc->nbic", F[1], dn) \
            + np.einsum("nik,nkbc->nbic", F[2], ddxm)
        dfdu[:, 0] += D
        blocks = w[:, :, None, None, None] * dfdu[:, None]  # (n, a, b, 3, 3)
        self._f.interpolate(self._f_expr)
        f = self._f.x.array.reshape(-1, 3)[sl]
        blocks[:, 1:] += np.einsum("ni,njbc->njbic", f, dxi)  # master weights xi_j move too
        return (m[:, None, None, None, None] * blocks).reshape(-1)

    # ------------------------------------------------------------------ outputs
    def record(self):
        """Contact pressure / gap / slip of the last converged state (owned slaves)."""
        self._p.interpolate(self._p_expr)
        self._g.interpolate(self._g_expr)
        if self.t_hist is not None:
            self._tf_new.interpolate(self._tf_expr)
            self.t_hist.x.array[:] = self._tf_new.x.array
        self.slip_accumulated[self.slaves[self.pairs >= 0]] += self.interface_slip_increment()
        return self._p, self._g

    def interface_slip_increment(self) -> np.ndarray:
        """Slip (mm) of the paired owned slaves over the increment, for the output.

        The path of the point under the slave over the master ply: the slave's projection on
        its master triangle moves from xi_0 (start of the increment) to xi (now), i.e. by
        |sum_j (xi_j - xi_0j) x_j| on the master's current surface. Not |dx_s - dx_m| (the
        increment the friction law works on): the mid-surfaces are h = (t_s + t_m)/2 apart, and
        where the stack turns by dtheta their offset h n turns with it, which moves x_s
        against x_m by h dtheta without any sliding (0.5 mm on a dome wall turned by 1 rad).
        """
        xs, P, P0 = self._geometry
        sl = self.slaves[self.pairs >= 0]
        n0 = np.cross(P0[:, 1] - P0[:, 0], P0[:, 2] - P0[:, 0])
        n0 /= np.linalg.norm(n0, axis=1)[:, None]
        xi0 = np.clip(_barycentric_in_plane(self._x_start[self.global_nodes[sl]], P0, n0), -0.5, 1.5)
        xi0 /= xi0.sum(axis=1)[:, None]  # as in _project
        step = np.einsum("ni,nij->nj", self.xi - xi0, P)
        return np.where(self.active.x.array[sl] > 0, np.linalg.norm(step, axis=1), 0.0)


def _closest_points(p, tris):
    """Closest points on triangles. p (n, 1, 3) or (n, m, 3), tris (n, m, 3, 3) -> (cp, dist)."""
    a, b, c = tris[..., 0, :], tris[..., 1, :], tris[..., 2, :]
    p = np.broadcast_to(p, a.shape)
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cpv = p - c
    d5, d6 = (ab * cpv).sum(-1), (ac * cpv).sum(-1)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / denom
        w = vc / denom
        res = a + ab * v[..., None] + ac * w[..., None]  # interior
        # edge and vertex regions (Ericson, Real-Time Collision Detection 5.1.5)
        t_ab = d1 / (d1 - d3)
        e_ab = a + ab * t_ab[..., None]
        t_ac = d2 / (d2 - d6)
        e_ac = a + ac * t_ac[..., None]
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        e_bc = b + (c - b) * t_bc[..., None]
    res = np.where(((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[..., None], e_bc, res)
    res = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[..., None], e_ac, res)
    res = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[..., None], e_ab, res)
    res = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, res)
    res = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, res)
    res = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, res)
    dist = np.linalg.norm(p - res, axis=-1)
    return res, dist


def _project(xs, P, P0):
    """Projection of slaves xs (n, 3) onto the planes of their master triangles P (n, 3, 3).

    Returns xi (barycentric coordinates, clipped to [-0.5, 1.5] and renormalised so x_m stays
    on the master plane), the unit normal n, the master point x_m = sum xi_j P_j and its
    displacement over the increment dx_m = sum xi_j (P_j - P0_j) (P0: the triangle at the
    start of the increment).
    """
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    xi = np.clip(_barycentric_in_plane(xs, P, n), -0.5, 1.5)
    xi /= xi.sum(axis=1)[:, None]
    xm = np.einsum("ni,nij->nj", xi, P)
    dxm = xm - np.einsum("ni,nij->nj", xi, P0)
    return xi, n, xm, dxm


def _projection_derivatives(xs, P, P0, h=1e-5):
    """d(xi, n, x_m, dx_m)/d(node b, component c) for b = slave, master 1..3, by central differences.

    Each output has shape (n, 3, 4, 3): (pair, output component, node b, coordinate c). The
    map is a few products and one normalisation, smooth away from the clip of xi; h in mm
    (positions are O(100 mm): the round-off error is ~1e-9 relative).
    """
    Y = np.concatenate([xs[:, None, :], P], axis=1)  # (n, 4, 3)
    out = [np.empty((xs.shape[0], 3, 4, 3)) for _ in range(4)]
    for b in range(4):
        for c in range(3):
            Yp, Ym = Y.copy(), Y.copy()
            Yp[:, b, c] += h
            Ym[:, b, c] -= h
            for o, vp, vm in zip(out, _project(Yp[:, 0], Yp[:, 1:], P0), _project(Ym[:, 0], Ym[:, 1:], P0)):
                o[:, :, b, c] = (vp - vm) / (2.0 * h)
    return out


def _barycentric_in_plane(x, P, n):
    """Barycentric coordinates of the projection of x onto the plane of triangle P (n, 3, 3)."""
    q = x - ((x - P[:, 0]) * n).sum(1)[:, None] * n
    v0, v1, v2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], q - P[:, 0]
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    l1 = (d11 * d20 - d01 * d21) / den
    l2 = (d00 * d21 - d01 * d20) / den
    return np.column_stack([1.0 - l1 - l2, l1, l2])
