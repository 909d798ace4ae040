"""Step 2, locate: where, when and under which conditions the calibrated baseline misfits.

Input: the noise-normalised residuals r_i = (f_i - y_i) / sigma_i of the calibrated baseline
and its weighted Jacobian J (n x k). Under the null (model right, Gaussian noise of the given
level, linearised), r = (I - H) e with H = J (J^T J)^+ J^T and e ~ N(0, I), so

    E[r_i^2] = 1 - h_ii      (h_ii: leverage of point i).

Tests (all stated in the report):

* global:     X^2 = sum r_i^2 against chi^2(n - k);
* condition:  per recorded curve/field c, X_c^2 = sum_{i in c} r_i^2 against chi^2 with
              nu_c = sum_{i in c} (1 - h_ii) degrees of freedom (Satterthwaite-style; exact
              in expectation);
* window:     contiguous windows of the abscissa (stroke, time, displacement; ``window``
              points) of each curve, and spatial clusters (k-means on the coordinates, about
              ``window`` points each) of each field, same statistic;

with the Holm step-down correction over all condition and window tests together (family-wise
error rate alpha). A window or condition is *flagged* when its Holm-adjusted p-value < alpha.
Flags are reported with the sign of the mean residual (model above / below the data).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def leverage(J) -> np.ndarray:
    """Diagonal of the hat matrix J (J^T J)^+ J^T (via a thin QR / SVD)."""
    J = np.asarray(J, float)
    if J.size == 0:
        return np.zeros(J.shape[0])
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    keep = s > s.max() * max(J.shape) * np.finfo(float).eps
    return np.sum(U[:, keep] ** 2, axis=1)


def holm(p) -> np.ndarray:
    """Holm step-down adjusted p-values."""
    p = np.asarray(p, float)
    m = p.size
    order = np.argsort(p)
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adj[i] = running
    return adj


@dataclass
class Region:
    kind: str            # condition | window | cluster
    observation: str
    indices: np.ndarray  # global indices
    x_range: tuple
    chi2: float
    dof: float
    p: float
    p_adjusted: float = 1.0
    mean_residual: float = 0.0
    conditions: dict | None = None
    centre: tuple | None = None

    @property
    def flagged(self) -> bool:
        return self.p_adjusted < self._alpha

    _alpha = 0.05

    def to_dict(self) -> dict:
        return {"kind": self.kind, "observation": self.observation, "points": int(self.indices.size),
                "x_range": [float(v) for v in self.x_range], "chi2": self.chi2, "dof": self.dof, "p": self.p,
                "p_holm": self.p_adjusted, "flagged": bool(self.flagged),
                "mean_normalised_residual": self.mean_residual,
                "model_vs_data": "model above data" if self.mean_residual > 0 else "model below data",
                "conditions": self.conditions, "centre_mm": None if self.centre is None else list(self.centre)}


def _windows(obs, start: int, window: int, seed: int = 0):
    n = obs.size
    if obs.kind == "field" and obs.coords is not None:
        from scipy.cluster.vq import kmeans2

        k = max(1, int(round(n / window)))
        if k == 1:
            return [("cluster", np.arange(n), None)]
        X = obs.coords
        scale = X.std(axis=0)
        scale[scale == 0] = 1.0
        _, lab = kmeans2(X / scale, k, seed=seed, minit="++")
        return [("cluster", np.flatnonzero(lab == j), tuple(float(v) for v in X[lab == j].mean(axis=0)))
                for j in range(k) if np.any(lab == j)]
    nw = max(2 if n >= 6 else 1, int(round(n / window)))
    edges = np.linspace(0, n, nw + 1).astype(int)
    return [("window", np.arange(a, b), None) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def locate(observations, r, J, *, alpha: float = 0.05, window: int = 6, fit_mask=None) -> dict:
    """Significance of the misfit globally, per condition and per window (see module docstring).

    observations: the fitted observations (order of r); r: normalised residuals; J: weighted
    Jacobian of the baseline parameters on the same points.
    """
    from scipy import stats

    r = np.asarray(r, float)
    h = leverage(J)
    n, k = J.shape
    X2 = float(r @ r)
    dof = n - np.linalg.matrix_rank(J) if J.size else n
    out = {"test": "chi-square of noise-normalised residuals; per condition/window dof = sum(1 - leverage); "
                   f"Holm correction over all condition and window tests, alpha = {alpha}",
           "global": {"chi2": X2, "dof": int(dof), "reduced_chi2": X2 / max(dof, 1), "p": float(stats.chi2.sf(X2, dof))}}
    regions: list[Region] = []
    start = 0
    for o in observations:
        idx = np.arange(start, start + o.size)
        nu = float(np.sum(1 - h[idx]))
        c2 = float(np.sum(r[idx] ** 2))
        regions.append(Region("condition", o.name, idx, (float(o.x.min()), float(o.x.max())), c2, nu,
                              float(stats.chi2.sf(c2, max(nu, 1e-6))), mean_residual=float(r[idx].mean()),
                              conditions=dict(o.conditions)))
        for kind, loc, centre in _windows(o, start, window):
            gi = idx[loc]
            nu = float(np.sum(1 - h[gi]))
            c2 = float(np.sum(r[gi] ** 2))
            regions.append(Region(kind, o.name, gi, (float(o.x[loc].min()), float(o.x[loc].max())), c2, nu,
                                  float(stats.chi2.sf(c2, max(nu, 1e-6))), mean_residual=float(r[gi].mean()),
                                  conditions=dict(o.conditions), centre=centre))
        start += o.size
    adj = holm([g.p for g in regions]) if regions else []
    for g, a in zip(regions, adj):
        g.p_adjusted = float(a)
        g._alpha = alpha
    flagged = [g for g in regions if g.flagged]
    mask = np.zeros(n, bool)
    for g in flagged:
        if g.kind != "condition":
            mask[g.indices] = True
    for g in flagged:  # a flagged condition without a flagged window: the whole curve
        if g.kind == "condition" and not mask[g.indices].any():
            mask[g.indices] = True
    out["regions"] = regions
    out["flagged"] = flagged
    out["flagged_mask"] = mask
    out["significant"] = bool(flagged) or out["global"]["p"] < alpha
    out["leverage"] = h
    return out


def overlap(flagged_mask, true_mask) -> dict:
    """Jaccard overlap, precision and recall of a flagged point set against the true region."""
    a, b = np.asarray(flagged_mask, bool), np.asarray(true_mask, bool)
    inter, union = int(np.sum(a & b)), int(np.sum(a | b))
    return {"jaccard": inter / union if union else 1.0, "precision": inter / a.sum() if a.sum() else float("nan"),
            "recall": inter / b.sum() if b.sum() else float("nan")}


def neighbour_pairs(observations) -> tuple[np.ndarray, np.ndarray, list]:
    """Index pairs (a, b) of neighbouring points: consecutive points of a curve (sorted by
    abscissa), nearest points of a field; plus (name, slice of the pair arrays) per recording."""
    from scipy.spatial import cKDTree

    A, B, per, start, k = [], [], [], 0, 0
    for o in observations:
        idx = np.arange(start, start + o.size)
        if o.kind == "field" and o.coords is not None and o.size > 2:
            _, nn = cKDTree(o.coords).query(o.coords, 2)
            a, b = idx, idx[nn[:, 1]]
        elif o.size > 2:
            order = idx[np.argsort(o.x, kind="stable")]
            a, b = order[:-1], order[1:]
        else:
            start += o.size
            continue
        A.append(a)
        B.append(b)
        per.append((o.name, slice(k, k + a.size)))
        k += a.size
        start += o.size
    if not A:
        return np.zeros(0, int), np.zeros(0, int), per
    return np.concatenate(A), np.concatenate(B), per


def lag1_z(R, a, b) -> np.ndarray:
    """Z of the lag-one structure test for each column of R (residual vectors)."""
    R = np.asarray(R, float)
    R = R[:, None] if R.ndim == 1 else R
    prod = R[a] * R[b]
    den = np.sqrt(np.sum(prod ** 2, axis=0))
    return np.where(den > 0, np.sum(prod, axis=0) / np.where(den > 0, den, 1.0), 0.0)


def structure_test(observations, r) -> dict:
    """Lag-one structure of the residuals: a smooth systematic misfit makes neighbours agree.

    Neighbours are consecutive points of a curve (sorted by abscissa) and nearest points of a
    field. Z = sum r_i r_j / sqrt(sum r_i^2 r_j^2) over the neighbour pairs is ~ N(0, 1) for
    independent residuals; the test is one-sided (a misfit gives Z > 0).
    """
    from scipy import stats

    r = np.asarray(r, float)
    a, b, per = neighbour_pairs(observations)
    z = float(lag1_z(r, a, b)[0]) if a.size else 0.0
    return {"z": z, "p": float(stats.norm.sf(z)),
            "per_observation": {name: float(lag1_z(r, a[sl], b[sl])[0]) for name, sl in per},
            "test": "lag-one products of neighbouring residuals (one-sided)"}
