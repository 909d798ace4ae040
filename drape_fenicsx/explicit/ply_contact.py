"""Ply-ply contact forces for the explicit driver.

The same node-to-surface contact as ``drape_fenicsx.ply_contact.PlyContact`` (whose pairing,
projection and UFL slave traction f are reused): every paired slave node s gets -m_s f and
the three nodes of its master triangle +xi_j m_s f. In the explicit scheme the "increment"
of the implicit contact is one time step: the master displacement dx_m and the slave slip
are taken over the last step, the master triangle of the previous step (P0) gives dx_m.

Pairing (closest master triangle of the nearest lower ply, KD-tree) is refreshed when the
largest nodal motion since the last pairing reaches ``repair_fraction`` of the element size,
and at least every ``repair_every`` steps. The accumulated inter-ply slip (``PlyContact.
slip_accumulated``, the path of the slave's projection over its master) is added up over these
pairing periods as chords |sum_j (xi_j - xi0_j) x_j| from the projection xi0 at the pairing or
the last booking, booked before each new pairing and before outputs (``sync_slip``). Each rank
exchanges with the others, once per step, only the positions of the master nodes its slaves
need and the reactions on them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drape_fenicsx.explicit.layout import NodalExpression


class ExplicitPlyContact:
    """Explicit evaluation of a ``PlyContact`` (module docstring)."""

    def __init__(self, pc, layout, X, repair_fraction=0.1, repair_every=200, check_every=10):
        self.pc = pc
        self.X = X  # reference positions of the local nodes
        self.layout = layout
        self.comm = layout.comm
        self.m = layout.lumped_area
        self._f = NodalExpression(pc.traction, layout)
        self.repair_distance = float(repair_fraction) * pc.h
        self.repair_every = int(repair_every)
        self.check_every = int(check_every)
        self._moved = np.inf  # this rank's largest motion since the last pairing (bound), mm
        self._steps = 0
        self._pair_now = True
        self.pairings = 0
        imap = pc.V.dofmap.index_map
        self.r0, self.r1 = imap.local_range
        self._owner_starts = np.array([r[0] for r in pc.ranges] + [pc.N])
        self.Xc_prev = None
        self.xi = None  # projection of the paired slaves at the last evaluation
        self._xi_start = None  # ... at the start of the open slip chord (None: no chord open)
        self._fields_key = None  # (pairing, active layers) the thickness and activity fields were set for

    def start(self, u_local):
        """Before the first step (and after a restore): pair at the state u_local (u_{n-1})."""
        self._u_prev_local = u_local.copy()
        self._pair_now = True
        self._xi_start = None  # (no slip period open: the restored accumulated slip is complete)

    def request_pairing(self):
        """Pair again before the next evaluation (the slip of the period so far is booked)."""
        self.sync_slip()
        self._pair_now = True

    def sync_slip(self):
        """Add the slip since the last booking to ``pc.slip_accumulated`` (up to the last
        evaluation) and start the next chord there: the path is a sum of chords, so it only grows."""
        if self._xi_start is None or self.xi is None:
            return
        Xc = self.Xc_prev  # master positions at the last evaluation
        step = np.einsum("nj,njk->nk", self.xi - self._xi_start, Xc[self.tri_c])
        self.pc.slip_accumulated[self.slaves] += np.linalg.norm(step, axis=1) * self.pc.active.x.array[self.slaves]
        self._xi_start = self.xi.copy()

    def note_motion(self, node_motion_max: float):
        """This rank's largest nodal motion of a step (mm)."""
        self._moved += node_motion_max
        self._steps += 1
        if self._steps % self.check_every == 0:  # the pairing decision is collective
            moved = self.comm.allreduce(self._moved, op=_max())
            if moved >= self.repair_distance or self._steps >= self.repair_every:
                self._pair_now = True

    # ------------------------------------------------------------------ pairing and exchange
    def _pair(self, u_prev_local):
        """Pair at the positions u_prev_local (the previous step) and build the exchange."""
        self.sync_slip()
        pc = self.pc
        n = self.layout.n_owned
        u_prev = pc.lam.u_prev.x.array.reshape(-1, 3)
        saved = u_prev.copy()
        u_prev[:n] = u_prev_local[:n]
        pc.new_increment()  # PlyContact pairs at the positions of its u_prev
        u_prev[:] = saved
        ok = pc.pairs >= 0
        self.slaves = pc.slaves[ok].astype(np.int64)
        tri_g = pc.tri[pc.pairs[ok]]  # (n, 3) global node ids
        self.master_thickness = pc.thick_layer[pc.tri_layer[pc.pairs[ok]]]
        self.master_layer = pc.tri_layer[pc.pairs[ok]]
        needed, tri_c = np.unique(tri_g, return_inverse=True)
        self.tri_c = tri_c.reshape(-1, 3).astype(np.int64)
        owner = np.searchsorted(self._owner_starts, needed, side="right") - 1
        me, size = self.comm.rank, self.comm.size
        self._own_c = np.flatnonzero(owner == me)  # compact entries owned here
        self._own_local = needed[self._own_c] - self.r0
        self._recv_c = [np.flatnonzero(owner == r) for r in range(size)]  # compact entries from rank r
        self._recv_c[me] = np.zeros(0, dtype=np.int64)
        requests = self.comm.alltoall([needed[c] for c in self._recv_c]) if size > 1 else [np.zeros(0, np.int64)]
        self._send_local = [np.asarray(g, dtype=np.int64) - self.r0 for g in requests]  # owned rows others need
        self._send_local[me] = np.zeros(0, dtype=np.int64)
        self._nc = needed.size
        self._counts_in = np.array([3 * c.size for c in self._recv_c], dtype=np.int64)  # gather: received
        self._counts_out = np.array([3 * c.size for c in self._send_local], dtype=np.int64)  # gather: sent
        x0 = self.X + u_prev_local
        self.Xc_prev = self._gather(x0)
        # the projection at the pairing: the start of this slip period
        self._xi_start = _project(x0, self.Xc_prev, self.Xc_prev, self.slaves, self.tri_c)[0]
        self.xi = None
        self._moved = 0.0
        self._steps = 0
        self._pair_now = False
        self.pairings += 1

    def _gather(self, x_local):
        """Positions (compact, n_needed x 3) of the master nodes from the local positions x_local."""
        out = np.empty((self._nc, 3))
        out[self._own_c] = x_local[self._own_local]
        if self.comm.size > 1:
            send = [x_local[idx] for idx in self._send_local]
            for r, vals in enumerate(_exchange(self.comm, send, self._counts_out, self._counts_in)):
                if self._recv_c[r].size:
                    out[self._recv_c[r]] = vals
        return out

    def _scatter_add(self, R, compact_forces):
        """R (owned rows) += forces on the compact master nodes, remote ones sent to their owners."""
        _add_rows(R, self._own_local, compact_forces[self._own_c])
        if self.comm.size > 1:
            send = [compact_forces[c] for c in self._recv_c]
            for r, vals in enumerate(_exchange(self.comm, send, self._counts_in, self._counts_out)):
                if self._send_local[r].size:
                    _add_rows(R, self._send_local[r], vals)

    # ------------------------------------------------------------------ residual
    def add_residual(self, R: np.ndarray, u_local: np.ndarray):
        """R (owned rows) += contact residual at displacement u_local; the previous step's
        positions give the master increment."""
        if self._pair_now:
            self._pair(self._u_prev_local)
        x = self.X + u_local
        Xc = self._gather(x)
        sl = self.slaves
        xi, n, xm, dxm = _project(x, Xc, self.Xc_prev, sl, self.tri_c)
        self._set_fields(sl, n, xm, dxm)
        f = self._f(sl) * self.m[sl, None]
        R[sl] -= f
        cf = np.zeros((self._nc, 3))
        _add_master(cf, self.tri_c, xi, f)
        self._scatter_add(R, cf)
        self.Xc_prev = Xc
        self._u_prev_local = u_local.copy()
        self.xi = xi
        return f

    def _set_fields(self, sl, n, xm, dxm):
        pc = self.pc
        for fn, vals in ((pc.xm, xm), (pc.dxm, dxm), (pc.nm, n)):
            arr = fn.x.array.reshape(-1, 3)
            arr[sl] = vals
        lam = pc.lam
        key = (self.pairings, tuple(sorted(lam.active_layers)))
        if key != self._fields_key:  # the master thickness and the activity change with a pairing or a stage
            pc.tm.x.array[sl] = self.master_thickness
            pc.active.x.array[:] = 0.0
            pc.active.x.array[sl] = pc.pair_activity(sl, self.master_layer)
            self._fields_key = key


def _exchange(comm, send, counts, rcounts):
    """All-to-all of (rows, 3) float arrays: send[r] (counts[r] values) goes to rank r; returns
    what each rank sent here (rcounts[r] values from rank r)."""
    sbuf = np.concatenate([a.reshape(-1) for a in send]) if counts.sum() else np.zeros(0)
    rbuf = np.empty(int(rcounts.sum()))
    comm.Alltoallv([sbuf, counts], [rbuf, rcounts])
    out, k = [], 0
    for c in rcounts:
        out.append(rbuf[k:k + c].reshape(-1, 3))
        k += c
    return out


def _max():
    from mpi4py import MPI

    return MPI.MAX


@njit(cache=True)
def _add_master(cf, tri_c, xi, f):
    for k in range(tri_c.shape[0]):
        for j in range(3):
            for i in range(3):
                cf[tri_c[k, j], i] += xi[k, j] * f[k, i]


@njit(cache=True)
def _add_rows(R, rows, vals):
    for k in range(rows.size):
        for i in range(3):
            R[rows[k], i] += vals[k, i]


@njit(cache=True)
def _project(Xs, X, X0, slaves, tri):
    """``drape_fenicsx.ply_contact._project`` for slaves ``Xs[slaves]`` on triangles ``X[tri]``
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
            dist += (Xs[s, i] - X[a, i]) * nv[i]
        d00 = d01 = d11 = d20 = d21 = 0.0
        for i in range(3):
            v2[i] = Xs[s, i] - dist * nv[i] - X[a, i]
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
