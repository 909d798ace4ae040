"""Ply-ply contact forces for the explicit driver.

The same node-to-surface contact as ``drape_fenicsx.ply_contact.PlyContact`` (whose pairing,
projection and UFL slave traction f are reused): every paired slave node s gets -m_s f and
the three nodes of its master triangle +xi_j m_s f. In the explicit scheme the "increment"
of the implicit contact is one time step: the master displacement dx_m and the slave slip
are taken over the last step, the master triangle of the previous step (P0) gives dx_m.

Pairing (closest master triangle of the nearest lower ply, KD-tree) is refreshed when the
largest nodal motion since the last pairing reaches ``repair_fraction`` of the element size,
and at least every ``repair_every`` steps. Master nodes owned by another rank get their
reaction through one all-to-all exchange per step.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drape_fenicsx.explicit.layout import NodalExpression


class ExplicitPlyContact:
    def __init__(self, pc, layout, repair_fraction=0.1, repair_every=200):
        self.pc = pc
        self.layout = layout
        self.comm = layout.comm
        self.m = layout.lumped_area
        self._f = NodalExpression(pc.traction, layout)
        self.repair_distance = float(repair_fraction) * pc.h
        self.repair_every = int(repair_every)
        self._moved = np.inf
        self._steps = 0
        self.pairings = 0
        imap = pc.V.dofmap.index_map
        self.r0 = imap.local_range[0]
        starts = np.array([r[0] for r in pc.ranges] + [pc.N])
        self._owner_starts = starts
        self.X_prev = None
        self.force_local = 0.0

    def positions(self, u_local: np.ndarray) -> np.ndarray:
        """Current positions of every node of the stack (global numbering) on every rank."""
        n = self.layout.n_owned
        parts = self.comm.allgather(u_local[:n])
        U = np.empty((self.pc.N, 3))
        for (g, _), d in zip(self._global_parts, parts):
            U[g] = d
        return self.pc.X_ref + U

    def start(self, u_local):
        """Call once before the first step (state at rest)."""
        n = self.layout.n_owned
        self._global_parts = self.comm.allgather((self.pc.global_nodes[:n], None))
        self.X_prev = self.positions(u_local)
        self._moved = np.inf

    def request_pairing(self):
        """Pair again before the next evaluation."""
        self._moved = np.inf

    def note_motion(self, node_motion_max: float):
        self._moved += node_motion_max
        self._steps += 1

    def add_residual(self, R: np.ndarray, u_local: np.ndarray):
        """R (owned rows) += contact residual at displacement u_local (remote masters exchanged).
        The previous step's positions (start() / last call) give the master increment."""
        pc = self.pc
        X = self.positions(u_local)
        if self._moved >= self.repair_distance or self._steps >= self.repair_every:
            self._pair(self.X_prev)
        ok = pc.pairs >= 0
        sl = pc.slaves[ok]
        tri = pc.tri[pc.pairs[ok]]
        xi, n, xm, dxm = _project(X, self.X_prev, pc.global_nodes[sl], tri)
        self._set_fields(sl, xi, n, xm, dxm, tri)
        f = self._f(sl) * self.m[sl, None]
        R[sl] -= f
        # masters: +xi_j m f, added locally when owned, else sent to the owner
        rows = tri.reshape(-1)
        vals = (xi[:, :, None] * f[:, None, :]).reshape(-1, 3)
        self._add_global(R, rows, vals)
        self.X_prev = X
        self.slaves_paired = sl
        self.xi = xi
        return f

    def _pair(self, X_start):
        pc = self.pc
        # PlyContact pairs at the positions of u_prev (the start of its increment)
        U = X_start - pc.X_ref
        n = self.layout.n_owned
        u_prev = pc.lam.u_prev.x.array.reshape(-1, 3)
        saved = u_prev.copy()
        u_prev[:n] = U[pc.global_nodes[:n]]
        pc.new_increment()
        u_prev[:] = saved
        self._moved = 0.0
        self._steps = 0
        self.pairings += 1

    def _set_fields(self, sl, xi, n, xm, dxm, tri):
        pc = self.pc
        for fn, vals in ((pc.xm, xm), (pc.dxm, dxm), (pc.nm, n)):
            arr = fn.x.array.reshape(-1, 3)
            arr[:] = 0.0
            arr[sl] = vals
        pc.tm.x.array[:] = 0.0
        pc.tm.x.array[sl] = pc.thick_layer[pc.tri_layer[pc.pairs[pc.pairs >= 0]]]
        pc.active.x.array[:] = 0.0
        on = np.ones(sl.size)
        lam = pc.lam
        if lam.activity is not None:
            act = np.array(sorted(lam.active_layers))
            on = (np.isin(lam.node_layer[sl], act) & np.isin(pc.tri_layer[pc.pairs[pc.pairs >= 0]], act)).astype(float)
        pc.active.x.array[sl] = on

    def _add_global(self, R, rows, vals):
        owner = np.searchsorted(self._owner_starts, rows, side="right") - 1
        me = self.comm.rank
        mine = owner == me
        _add_rows(R, rows[mine] - self.r0, vals[mine])
        if self.comm.size == 1:
            return
        send = [(rows[owner == r], vals[owner == r]) for r in range(self.comm.size)]
        for r, (g, v) in enumerate(self.comm.alltoall(send)):
            if r != me and g.size:
                _add_rows(R, g - self.r0, v)


@njit(cache=True)
def _add_rows(R, rows, vals):
    for k in range(rows.size):
        for i in range(3):
            R[rows[k], i] += vals[k, i]


@njit(cache=True)
def _project(X, X0, slaves, tri):
    """``drape_fenicsx.ply_contact._project`` for slaves ``X[slaves]`` on triangles ``X[tri]``
    (the master increment from ``X0[tri]``), compiled: same arithmetic, one pass per pair."""
    npair = slaves.size
    xi = np.empty((npair, 3))
    nrm = np.empty((npair, 3))
    xm = np.empty((npair, 3))
    dxm = np.empty((npair, 3))
    v0 = np.empty(3)
    v1 = np.empty(3)
    v2 = np.empty(3)
    nv = np.empty(3)
    w = np.empty(3)
    for k in range(npair):
        a, b, c = tri[k, 0], tri[k, 1], tri[k, 2]
        for i in range(3):
            v0[i] = X[b, i] - X[a, i]
            v1[i] = X[c, i] - X[a, i]
        nv[0] = v0[1] * v1[2] - v0[2] * v1[1]
        nv[1] = v0[2] * v1[0] - v0[0] * v1[2]
        nv[2] = v0[0] * v1[1] - v0[1] * v1[0]
        ln = np.sqrt(nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2])
        s = slaves[k]
        dist = 0.0
        for i in range(3):
            nv[i] /= ln
            dist += (X[s, i] - X[a, i]) * nv[i]
        d00 = d01 = d11 = d20 = d21 = 0.0
        for i in range(3):
            v2[i] = X[s, i] - dist * nv[i] - X[a, i]
            d00 += v0[i] * v0[i]
            d01 += v0[i] * v1[i]
            d11 += v1[i] * v1[i]
            d20 += v2[i] * v0[i]
            d21 += v2[i] * v1[i]
        den = d00 * d11 - d01 * d01
        l1 = (d11 * d20 - d01 * d21) / den
        l2 = (d00 * d21 - d01 * d20) / den
        w[0] = 1.0 - l1 - l2
        w[1] = l1
        w[2] = l2
        tot = 0.0
        for j in range(3):
            w[j] = min(max(w[j], -0.5), 1.5)
            tot += w[j]
        for j in range(3):
            xi[k, j] = w[j] / tot
        for i in range(3):
            nrm[k, i] = nv[i]
            xm[k, i] = xi[k, 0] * X[a, i] + xi[k, 1] * X[b, i] + xi[k, 2] * X[c, i]
            dxm[k, i] = xm[k, i] - (xi[k, 0] * X0[a, i] + xi[k, 1] * X0[b, i] + xi[k, 2] * X0[c, i])
    return xi, nrm, xm, dxm
