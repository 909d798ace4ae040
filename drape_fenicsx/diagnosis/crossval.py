"""Cross-validated prediction error of a fitted model, for deciding whether a further term helps.

A term that only compensates for a shape mismatch lowers the chi-square of the fit (and often
the BIC) but does not predict data it was not fitted to. The diagnosis therefore adds a term
only if it lowers the *cross-validated* error: leave one block of points out, refit, predict
the block. For a least-squares fit the refit is linearised around the optimum (exact for a
model linear in its parameters): with the weighted Jacobian J and the hat matrix
H = J (J^T J)^+ J^T, the residuals of block B predicted without B are

    e_B = (I - H_BB)^{-1} r_B                    (the block form of the PRESS residuals),

so ``cv_score = sum_B |e_B|^2`` costs one SVD. Blocks are whole recordings when at least four
are fitted (the prediction of an unseen condition), else contiguous windows of
``window`` points of each recording (the prediction of an unseen range).
"""

from __future__ import annotations

import numpy as np


def blocks(observations, window: int = 6) -> list[np.ndarray]:
    """Index blocks (into the concatenated fitted points) for block cross-validation."""
    out, start = [], 0
    by_recording = len(observations) >= 4
    for o in observations:
        idx = np.arange(start, start + o.size)
        if by_recording:
            out.append(idx)
        else:
            nw = max(1, int(round(o.size / window)))
            out += [b for b in np.array_split(idx, nw) if b.size]
        start += o.size
    return out


def cv_score(r, J, index_blocks) -> float:
    """Sum of squared block-PRESS residuals (noise-normalised units; ~ n for a correct model)."""
    r = np.asarray(r, dtype=float)
    J = np.asarray(J, dtype=float)
    if J.size == 0:
        return float(r @ r)
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    Q = U[:, s > s.max() * max(J.shape) * 1e-12]
    total = 0.0
    for b in index_blocks:
        Qb = Q[b]
        M = np.eye(b.size) - Qb @ Qb.T
        e = np.linalg.lstsq(M, r[b], rcond=1e-8)[0]
        total += float(e @ e)
    return total
