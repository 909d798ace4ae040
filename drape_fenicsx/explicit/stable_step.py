"""Stable time step of central differences: an element estimate and a power iteration.

Central differences are stable for dt <= 2 / omega_max, omega_max the highest frequency of
M^-1 K (lumped mass M, tangent stiffness K). Two estimates:

* per element, gathered at the nodes (cheap, every few hundred steps): a fibre family of
  tension stiffness K_f (N/mm) in a P1 triangle gives the element strain
  eps_f = sum_k (grad psi_k . a) f . u_k (a the reference, f the current unit fibre
  direction), so the element matrix is K_e = A K_f b b^T (x) f f^T with b_k = grad psi_k . a.
  Gershgorin's theorem for M^-1 K (M diagonal) bounds omega_max^2 by the largest row sum
  sum_j |K_ij| / M_i, assembled from the elements: for node a, component i,
  sum_e sum_f A K_f |b_af| ||b_f||_1 |f_fi| ||f_f||_1 / M_a, with K_f the largest tension
  stiffness of the material (not the tangent of the moment: it holds when the fibres tension
  up). The bound uses the current fibre directions and is recomputed as elements distort.
  For a chain of fibre-aligned elements it equals the exact 4 K / (rho h^2); a rotated
  fibre direction costs at most 20 % in omega^2. Materials without fibre families use the
  gradient norms. A node on a penalty spring (tool or ply contact, k_n N/mm^3) adds
  k_n m_a / M_a. dt = safety * 2 / omega_max.
* power iteration (matrix-free): omega_max^2 = max eigenvalue of M^-1 K with K v evaluated as
  the change of the residual for a perturbation of u and u_prev together (velocities, and so
  damping and friction, unchanged), using the explicit force kernels themselves.
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI


def shape_gradients(layout, X) -> np.ndarray:
    """Reference gradients dpsi_k/dX of the P1 shape functions of every local cell (nc, 3, 2)."""
    P = np.asarray(X, dtype=float)[layout.cell_nodes][:, :, :2]
    J = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=2)
    return np.einsum("kr,crx->ckx", np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]]), np.linalg.inv(J))


def nodal_omega2(layout, dN, x, fibre_dirs, stiffness, mass, contact_stiffness=0.0) -> np.ndarray:
    """Upper bound of omega^2 (1/s^2) at every owned node (see the module docstring).

    dN: shape gradients (nc, 3, 2); x: current nodal positions (n_local, 3); fibre_dirs:
    (nc, F, 2) reference fibre directions per cell (None: isotropic material); stiffness:
    (nc,) largest tension stiffness of the cell's material (N/mm); mass: nodal mass
    (n_local,) (t); contact_stiffness: largest penalty (N/mm^3).
    """
    cells = layout.cell_nodes
    nco = layout.n_cells_owned  # owned cells only; the ghost exchange completes the sums
    dN, cells = dN[:nco], cells[:nco]
    A = 0.5 / np.abs(dN[:, 1, 0] * dN[:, 2, 1] - dN[:, 1, 1] * dN[:, 2, 0])
    k = A * stiffness[:nco]
    if fibre_dirs is None:
        # isotropic: |K_e| row sums bounded with the gradient norms in every direction
        g = np.linalg.norm(dN, axis=2)  # (nc, 3)
        rows = k[:, None] * g * g.sum(axis=1)[:, None] * 3.0
        rows = np.repeat(rows[:, :, None], 3, axis=2)
    else:
        F = np.einsum("ckx,cki->cix", dN, x[cells])  # deformed tangents
        b = np.einsum("ckx,cfx->cfk", dN, fibre_dirs[:nco])  # (nc, F, 3)
        f = np.einsum("cix,cfx->cfi", F, fibre_dirs[:nco])
        f = np.abs(f / np.linalg.norm(f, axis=2)[:, :, None])  # (nc, F, 3)
        # sum_f A K |b_af| ||b_f||_1 |f_fi| ||f_f||_1 : (nc, node a, component i)
        rows = np.einsum("c,cfa,cf,cfi,cf->cai", k, np.abs(b), np.abs(b).sum(axis=2), f, f.sum(axis=2))
    acc = np.zeros((layout.n_local, 3))
    np.add.at(acc, cells.ravel(), rows.reshape(-1, 3))
    layout.add_ghosts_to_owners(acc)
    n = layout.n_owned
    membrane = acc[:n].max(axis=1) / mass[:n]
    return membrane + contact_stiffness * layout.lumped_area[:n] / mass[:n]


def stable_time_step(omega2_nodes, layout, safety: float) -> float:
    """dt = safety * 2 / omega_max over all ranks (collective)."""
    w2 = layout.comm.allreduce(float(np.max(omega2_nodes, initial=0.0)), op=MPI.MAX)
    return math.inf if w2 <= 0 else safety * 2.0 / math.sqrt(w2)


def power_iteration(forces, mass, free, iterations=30, eps=1e-6, seed=0) -> float:
    """Largest omega^2 of M^-1 K at the current state by power iteration (collective).

    forces: ``ExplicitForces`` at the model's state; mass: nodal mass (n_local,);
    free: boolean (n_owned, 3) mask of the unconstrained owned DOFs.
    """
    model, lay = forces.model, forces.layout
    n = lay.n_owned
    u = model.ply.u.x.array
    up = model.ply.u_prev.x.array
    u0, up0 = u.copy(), up.copy()
    R0 = forces.evaluate()[:n].copy()
    rng = np.random.default_rng(seed + lay.comm.rank)
    v = rng.standard_normal((n, 3)) * free
    lam = 0.0
    scale = 1.0 / math.sqrt(mass[:n].max())
    try:
        for _ in range(iterations):
            nv = math.sqrt(lay.sum((v * v).sum()))
            v /= nv
            # M^{-1/2} K M^{-1/2}: symmetric, the same eigenvalues as M^-1 K
            w = v / np.sqrt(mass[:n, None])
            d = np.zeros((lay.n_local, 3))
            d[:n] = eps * w / scale
            lay.owners_to_ghosts(d)
            u[:] = u0 + d.ravel()
            up[:] = up0 + d.ravel()
            Kw = (forces.evaluate()[:n] - R0) * scale / eps
            Kv = Kw / np.sqrt(mass[:n, None]) * free
            lam = lay.sum((v * Kv).sum())
            v = Kv
    finally:
        u[:] = u0
        up[:] = up0
        forces.evaluate()  # back to the state the caller had
    return lam
