"""Nodal-curvature bending evaluated in numpy (the same discrete energy as forms/bending.py).

For the P1 polyhedral surface the curvature pairing of ``forms.bending.curvature_pairing``,
integrated with the facet midpoint rule, is a sum over interior edges e (reference length
|e|, reference normal nu outward from cell '+'):

    h_k = sum_{e at node k} |e|/2 c(e),   c = (nu_0 s_0, nu_1 s_1, (nu_1 s_0 + nu_0 s_1)/2),
    s_a = 1/2 (g_a^+ + g_a^-) . (n^+ - n^-),

with g_a the deformed tangents (columns of F) and n the unit normal of each cell. Nodal
curvatures kappa_k = h_k / m_k, moments mu = dW/dkappa from the bending law, and the force
is R = sum_k mu_k . dh_k/du. Per edge, with beta_a = |e|/2 (M_a nu_a + M_2 nu_(1-a) / 2)
and M the sum of the moments of the two edge nodes, Phi_e = sum_a beta_a s_a and

    dPhi/dg_a^{+-} = 1/2 beta_a (n^+ - n^-) +- dn/dg_a^T w,     w = sum_b beta_b {g_b},
    d(w . n)/dg_1 = g_2 x q,   d(w . n)/dg_2 = q x g_1,   q = (I - n n) w / |g_1 x g_2|,

and the nodal force f_j = sum_cells sum_a dPhi/dg_a dpsi_j/dX_a. Edges are those owned by
the rank (as DOLFINx integrates interior facets), ghost contributions are added to their
owners. A clamped boundary edge (rotation held) pairs its cell with the clamp plane: the
same formulas with a fixed virtual cell on the '-' side, g_1 = e_x, g_2 = e_y, n = e_z (the
``ds`` term of ``curvature_pairing``), which takes no force. ``tests/test_explicit_forces.py`` checks h and R against the UFL forms of
``BendingOperator`` to round-off.
"""

from __future__ import annotations

import numpy as np
from numba import njit


class NumpyBending:
    """Bending forces of the blank ``V`` (P1 vector space) with the bending law ``law``.

    Args:
        layout: ``NodalLayout`` of V.
        law: bending law with ``evaluate(kappa, D, kappa_prev=, dt=) -> (W, mu, H)``.
        D: Voigt stiffness per local node (n_local, 3, 3) or one (3, 3).
        X: reference coordinates of the local nodes (n_local, 3) (z ignored).
        clamped_facets: local indices of the clamped boundary facets (edges), or None.
    """

    def __init__(self, layout, law, D, X, clamped_facets=None):
        self.layout = layout
        self.law = law
        n = layout.n_local
        self.D = np.broadcast_to(np.asarray(D, dtype=float), (n, 3, 3))
        mesh = layout.mesh
        topo = mesh.topology
        topo.create_connectivity(1, 2)
        topo.create_connectivity(2, 0)
        topo.create_connectivity(1, 0)
        f2c = topo.connectivity(1, 2)
        f2v = topo.connectivity(1, 0)
        c2v = topo.connectivity(2, 0)
        cells = layout.cell_nodes
        n_cells = cells.shape[0]
        # topology vertex -> P1 node (for P1 the k-th dof of a cell sits at its k-th vertex)
        c2v_arr = np.asarray(c2v.array, dtype=np.int64).reshape(n_cells, 3)
        vnode = np.empty(int(c2v_arr.max()) + 1, dtype=np.int64)
        vnode[c2v_arr.ravel()] = cells.ravel()
        n_facets_owned = topo.index_map(1).size_local
        off = np.asarray(f2c.offsets)
        counts = np.diff(off)[:n_facets_owned]
        interior = np.flatnonzero(counts == 2)
        fc = np.asarray(f2c.array)[off[interior][:, None] + np.arange(2)]  # (ne, 2) cells
        self.clamped = clamped_facets is not None
        if self.clamped:  # owned boundary edges, paired with the virtual clamp cell n_cells
            cf = np.asarray(clamped_facets, dtype=np.int64)
            cf = cf[cf < n_facets_owned]
            cf = cf[np.diff(off)[cf] == 1]
            cc = np.column_stack([np.asarray(f2c.array)[off[cf]], np.full(cf.size, n_cells)])
            interior, fc = np.concatenate([interior, cf]), np.concatenate([fc, cc])
        fv_off = np.asarray(f2v.offsets)
        fv = np.asarray(f2v.array)[fv_off[interior][:, None] + np.arange(2)]
        self.edge_nodes = vnode[fv]  # (ne, 2)
        self.edge_cells = fc.astype(np.int64)
        X2 = np.asarray(X, dtype=float)[:, :2]
        p0, p1 = X2[self.edge_nodes[:, 0]], X2[self.edge_nodes[:, 1]]
        t = p1 - p0
        self.edge_length = np.linalg.norm(t, axis=1)
        nu = np.column_stack([t[:, 1], -t[:, 0]]) / self.edge_length[:, None]
        # orient nu outward from cell '+' (= edge_cells[:, 0]): away from its centroid
        cp = X2[cells[self.edge_cells[:, 0]]].mean(axis=1)
        flip = ((cp - p0) * nu).sum(axis=1) > 0
        nu[flip] *= -1.0
        self.nu = nu
        # reference gradients of the P1 shape functions of every local cell (n_cells, 3, 2)
        P = X2[cells]
        J = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=2)  # (nc, 2, 2): columns dX/dxi
        Jinv = np.linalg.inv(J)
        dN_ref = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
        self.grad_N = np.einsum("kr,crx->ckx", dN_ref, Jinv)  # dpsi_k/dX_x
        self.m = layout.lumped_area
        self.kappa = np.zeros((n, 3))
        self.kappa_prev = np.zeros((n, 3))
        self.energy_density = np.zeros(n)
        self.mu = np.zeros((n, 3))
        self.dt = 1.0
        self.rate_dependent = bool(getattr(law, "rate_dependent", False))
        self.mu_rate = np.zeros((n, 3))
        # scatter helpers: edge -> its two nodes, cell -> its three nodes
        self._n_cells = n_cells

    # ------------------------------------------------------------------ kernels
    def curvatures(self, x):
        """Nodal curvatures (n_local, 3) at the nodal positions x (n_local, 3); ghosts updated."""
        self._frames = _cell_frames(self.layout.cell_nodes, self.grad_N, x)
        if self.clamped:  # the virtual clamp cell: the reference frame, normal +z
            g1, g2, n, J = self._frames
            self._frames = (np.vstack([g1, [1.0, 0.0, 0.0]]), np.vstack([g2, [0.0, 1.0, 0.0]]),
                            np.vstack([n, [0.0, 0.0, 1.0]]), np.append(J, 1.0))
        h = np.zeros((self.layout.n_local, 3))
        _edge_pairing(self.edge_nodes, self.edge_cells, self.nu, self.edge_length, *self._frames, h)
        self.layout.add_ghosts_to_owners(h)
        self.layout.owners_to_ghosts(h)
        return h / self.m[:, None]

    def update(self, x):
        """Curvatures, energy density and moments at positions x. A rate-dependent law (bending
        viscosity) is split: ``energy_density`` is the stored (elastic) part, ``mu_rate`` the
        moment beyond the elastic one, whose work is dissipated (the driver books it apart)."""
        self.kappa = self.curvatures(x)
        W, mu, _ = self.law.evaluate(self.kappa, self.D, kappa_prev=self.kappa_prev, dt=self.dt)
        self.mu = np.ascontiguousarray(mu)
        if self.rate_dependent:
            W, mu_elastic, _ = self.law.evaluate(self.kappa, self.D)
            self.mu_rate = self.mu - mu_elastic
        self.energy_density = W

    def add_rate_force(self, f):
        """f += the part of the last ``add_force`` that comes from ``mu_rate`` (rate-dependent
        laws only; ghost rows as in ``add_force``)."""
        self._add_moment_force(np.ascontiguousarray(self.mu_rate), f)

    def energy(self) -> float:
        n = self.layout.n_owned
        return self.layout.sum(np.dot(self.m[:n], self.energy_density[:n]))

    def add_force(self, f):
        """f += R (n_local, 3) of the last ``update``; contributions to ghost rows are left in
        the ghost rows (the caller adds them to their owners)."""
        self._add_moment_force(self.mu, f)

    def _add_moment_force(self, mu, f):
        """f += the nodal forces of the nodal moments mu at the frames of the last ``update``
        (linear in mu)."""
        G = np.zeros((self._n_cells + int(self.clamped), 3, 2))  # (the clamp cell's row is dropped)
        _edge_force(self.edge_nodes, self.edge_cells, self.nu, self.edge_length, *self._frames, mu, G)
        _cell_force(self.layout.cell_nodes, self.grad_N, G, f)


@njit(cache=True)
def _cell_frames(cells, grad_N, x):
    nc = cells.shape[0]
    g1 = np.empty((nc, 3))
    g2 = np.empty((nc, 3))
    n = np.empty((nc, 3))
    J = np.empty(nc)
    for c in range(nc):
        for i in range(3):
            a = 0.0
            b = 0.0
            for k in range(3):
                xi = x[cells[c, k], i]
                a += grad_N[c, k, 0] * xi
                b += grad_N[c, k, 1] * xi
            g1[c, i] = a
            g2[c, i] = b
        c0 = g1[c, 1] * g2[c, 2] - g1[c, 2] * g2[c, 1]
        c1 = g1[c, 2] * g2[c, 0] - g1[c, 0] * g2[c, 2]
        c2 = g1[c, 0] * g2[c, 1] - g1[c, 1] * g2[c, 0]
        jc = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        J[c] = jc
        n[c, 0] = c0 / jc
        n[c, 1] = c1 / jc
        n[c, 2] = c2 / jc
    return g1, g2, n, J


@njit(cache=True)
def _edge_pairing(edge_nodes, edge_cells, nu, length, g1, g2, n, J, h):
    for e in range(edge_nodes.shape[0]):
        cp = edge_cells[e, 0]
        cm = edge_cells[e, 1]
        s0 = 0.0
        s1 = 0.0
        for i in range(3):
            jn = n[cp, i] - n[cm, i]
            s0 += 0.5 * (g1[cp, i] + g1[cm, i]) * jn
            s1 += 0.5 * (g2[cp, i] + g2[cm, i]) * jn
        w = 0.5 * length[e]
        c0 = w * nu[e, 0] * s0
        c1 = w * nu[e, 1] * s1
        c2 = w * 0.5 * (nu[e, 1] * s0 + nu[e, 0] * s1)
        for k in range(2):
            a = edge_nodes[e, k]
            h[a, 0] += c0
            h[a, 1] += c1
            h[a, 2] += c2


@njit(cache=True)
def _edge_force(edge_nodes, edge_cells, nu, length, g1, g2, n, J, mu, G):
    wv = np.empty(3)
    jn = np.empty(3)
    q = np.empty(3)
    for e in range(edge_nodes.shape[0]):
        a0 = edge_nodes[e, 0]
        a1 = edge_nodes[e, 1]
        M0 = mu[a0, 0] + mu[a1, 0]
        M1 = mu[a0, 1] + mu[a1, 1]
        M2 = mu[a0, 2] + mu[a1, 2]
        w = 0.5 * length[e]
        beta0 = w * (M0 * nu[e, 0] + 0.5 * M2 * nu[e, 1])
        beta1 = w * (M1 * nu[e, 1] + 0.5 * M2 * nu[e, 0])
        cp = edge_cells[e, 0]
        cm = edge_cells[e, 1]
        for i in range(3):
            jn[i] = n[cp, i] - n[cm, i]
            wv[i] = 0.5 * (beta0 * (g1[cp, i] + g1[cm, i]) + beta1 * (g2[cp, i] + g2[cm, i]))
        for side in range(2):
            c = cp if side == 0 else cm
            sign = 1.0 if side == 0 else -1.0
            wn = wv[0] * n[c, 0] + wv[1] * n[c, 1] + wv[2] * n[c, 2]
            for i in range(3):
                q[i] = (wv[i] - wn * n[c, i]) / J[c]
            # g2 x q and q x g1
            d10 = g2[c, 1] * q[2] - g2[c, 2] * q[1]
            d11 = g2[c, 2] * q[0] - g2[c, 0] * q[2]
            d12 = g2[c, 0] * q[1] - g2[c, 1] * q[0]
            d20 = q[1] * g1[c, 2] - q[2] * g1[c, 1]
            d21 = q[2] * g1[c, 0] - q[0] * g1[c, 2]
            d22 = q[0] * g1[c, 1] - q[1] * g1[c, 0]
            G[c, 0, 0] += 0.5 * beta0 * jn[0] + sign * d10
            G[c, 1, 0] += 0.5 * beta0 * jn[1] + sign * d11
            G[c, 2, 0] += 0.5 * beta0 * jn[2] + sign * d12
            G[c, 0, 1] += 0.5 * beta1 * jn[0] + sign * d20
            G[c, 1, 1] += 0.5 * beta1 * jn[1] + sign * d21
            G[c, 2, 1] += 0.5 * beta1 * jn[2] + sign * d22


@njit(cache=True)
def _cell_force(cells, grad_N, G, f):
    for c in range(cells.shape[0]):
        for k in range(3):
            a = cells[c, k]
            for i in range(3):
                f[a, i] += G[c, i, 0] * grad_N[c, k, 0] + G[c, i, 1] * grad_N[c, k, 1]
