"""The noise level of recordings that do not state one (no ``[noise]`` table, no sigma column).

Estimated without any model, so that a missing effect cannot hide in it: for each interior
point of a curve (sorted by its abscissa) the difference to the straight line through its two
neighbours,

    e_i = y_i - (w_l y_{i-1} + w_r y_{i+1}),   w_l = (x_{i+1} - x_i)/(x_{i+1} - x_{i-1}),  w_r = 1 - w_l,

has variance sigma_i^2 (1 + w_l^2 + w_r^2) for independent noise (plus the curve's own
curvature, small on densely sampled smooth curves). The recordings of one file share a noise
model sigma_i^2 = a^2 + (r y_i)^2, fitted to the scaled e_i^2 by non-negative least squares.
Fields use the differences between nearest neighbouring points (constant sigma). The result
is marked as estimated in the verdict: p-values are then approximate (the estimate has few
degrees of freedom and includes some curvature of the signal, which makes it conservative).
"""

from __future__ import annotations

import numpy as np


def _curve_pseudo_residuals(x, y):
    o = np.argsort(x)
    x, y = np.asarray(x, float)[o], np.asarray(y, float)[o]
    if x.size < 3:
        return np.zeros(0), np.zeros(0)
    dl, dr = x[1:-1] - x[:-2], x[2:] - x[1:-1]
    wl = dr / np.maximum(dl + dr, 1e-300)
    wr = 1.0 - wl
    e = y[1:-1] - (wl * y[:-2] + wr * y[2:])
    return e ** 2 / (1.0 + wl ** 2 + wr ** 2), y[1:-1]


def estimate(observations) -> dict:
    """{source: {"absolute": a, "relative": r, "points": n}} for recordings without a noise level."""
    from scipy.optimize import nnls
    from scipy.spatial import cKDTree

    groups: dict = {}
    for o in observations:
        if o.sigma is None:
            groups.setdefault(o.source or o.name, []).append(o)
    out = {}
    for src, obs in groups.items():
        if obs[0].kind == "field":
            vals = []
            for o in obs:
                if o.coords is None or o.size < 3:
                    continue
                d, idx = cKDTree(o.coords).query(o.coords, 2)
                vals.append(0.5 * (o.y - o.y[idx[:, 1]]) ** 2)
            v = np.concatenate(vals) if vals else np.zeros(1)
            out[src] = {"absolute": float(np.sqrt(np.mean(v))), "relative": 0.0, "points": int(v.size),
                        "method": "half mean squared difference of nearest neighbouring points"}
            continue
        e2, yy = zip(*[_curve_pseudo_residuals(o.x, o.y) for o in obs])
        e2, yy = np.concatenate(e2), np.concatenate(yy)
        if e2.size < 3:
            s = float(np.std(np.concatenate([o.y for o in obs]))) * 0.05 or 1.0
            out[src] = {"absolute": s, "relative": 0.0, "points": int(e2.size), "method": "too few points: 5 % of the spread"}
            continue
        A = np.column_stack([np.ones_like(yy), yy ** 2])
        coef, _ = nnls(A / np.maximum(A[:, :1], 1e-300), e2)
        a2, r2 = coef
        if a2 <= 0 and r2 <= 0:
            a2 = float(np.mean(e2))
        floor = 1e-6 * float(np.max(np.abs(yy))) if yy.size else 1e-12
        out[src] = {"absolute": float(np.sqrt(max(a2, floor ** 2))), "relative": float(np.sqrt(max(r2, 0.0))),
                    "points": int(e2.size), "method": "differences to the line through the neighbours (model-free)"}
    return out


def apply(observations, estimates: dict) -> list:
    """Observations with the estimated sigma filled in where none was given."""
    out = []
    for o in observations:
        if o.sigma is not None:
            out.append(o)
            continue
        e = estimates[o.source or o.name]
        s = np.sqrt(e["absolute"] ** 2 + (e["relative"] * o.y) ** 2)
        out.append(o.with_values(o.y, s))
    return out
