"""What no candidate explains: a non-parametric discrepancy term, in the spirit of Kennedy and O'Hagan.

Kennedy and O'Hagan (2001, J. R. Stat. Soc. B 63) write a measurement as model + discrepancy
+ noise, with the discrepancy a Gaussian process over the inputs. Here the GP is fitted to
the noise-normalised residuals r of the final model, over the inputs of every point: the
abscissa of its recording (stroke, displacement, speed, arc length; or the coordinates of a
field point), the recording's conditions and, when recorded, the measurement order of each
point, each scaled to [0, 1] over the data (on a log scale when it is positive and spans a
decade or more, as speeds and rates usually do):

    r = delta(u) + e,   delta ~ GP(0, s^2 k_l),   k_l(u, u') = exp(-|u - u'|^2 / (2 l^2)),   e ~ N(0, I).

The amplitude s and the length scale l (one for all scaled inputs, from a grid) are fitted by
maximum marginal likelihood; the statistic is T = 2 (log L(s, l) - log L(0)). Its null
distribution (no discrepancy) is simulated with residuals of the same fit, r0 = (I - H) e
(H the hat matrix of the final model, so the fit's own reduction of the residuals is
included), which gives a calibrated p-value with eigen-decompositions computed once per l.

When the discrepancy is significant the posterior mean of delta and its standard deviation
locate and size it ("unknown physics of this shape"); ``regions`` lists the stretches where
|mean| > 2 sd, with the discrepancy in the units of the recording (data - model = -r sigma).
"""

from __future__ import annotations

import numpy as np

LENGTH_SCALES = (0.08, 0.15, 0.3, 0.6, 1.2)
MEASUREMENT_ORDER = "measurement_order"


def single_input(gp: dict) -> str | None:
    """Name of the one input a significant discrepancy follows alone (None: it follows them all,
    or is not significant). ``gp``: ``fit``'s result with the ``input_names`` of its inputs."""
    cols, names = gp.get("input_columns", []), gp.get("input_names", [])
    if not gp.get("significant") or len(cols) != 1 or len(names) < 2:
        return None
    return names[cols[0]]


def follows(gp: dict) -> str:
    """Words for the input a significant discrepancy follows alone ('' when it follows all of them)."""
    name = single_input(gp)
    if name is None:
        return ""
    if name == MEASUREMENT_ORDER:
        return "it follows the measurement order alone: a drift or wear over the test sequence"
    return f"it follows {name} alone"


def raw_inputs(observations, conditions=None) -> tuple[np.ndarray, list[str]]:
    """(n, d) unscaled inputs of the points (constant ones left out) and the name of each column.

    conditions: the conditions of each observation as the forward model uses them (its defaults
    filled in, ``ForwardModel.conditions_of``); without them a condition a recording does not
    state is taken at the mean of the others.
    """
    conds = [dict(o.conditions) for o in observations] if conditions is None else [dict(c) for c in conditions]
    cond_keys = sorted({k for c in conds for k in c})
    cols, names = [], []
    xs = np.concatenate([o.x if o.kind == "curve" else np.zeros(o.size) for o in observations])
    if any(o.kind == "curve" for o in observations):
        cols.append(xs)
        names.append("abscissa")
    if any(o.kind == "field" and o.coords is not None for o in observations):
        P = np.concatenate([o.coords if (o.kind == "field" and o.coords is not None) else np.zeros((o.size, 3))
                            for o in observations])
        for j, c in enumerate("xyz"):
            cols.append(P[:, j])
            names.append(f"{c}_mm")
    for k in cond_keys:
        cols.append(np.concatenate([np.full(o.size, float(c.get(k, np.nan))) for o, c in zip(observations, conds)]))
        names.append(k)
    if any(o.order is not None for o in observations):  # when each point was measured: drift, wear
        cols.append(np.concatenate([o.order if o.order is not None else np.full(o.size, np.nan)
                                    for o in observations]))
        names.append(MEASUREMENT_ORDER)
    U = np.column_stack(cols) if cols else np.zeros((sum(o.size for o in observations), 1))
    keep = []
    for j in range(U.shape[1]):
        c = U[:, j]
        U[:, j] = np.where(np.isfinite(c), c, np.nanmean(c) if np.isfinite(c).any() else 0.0)
        if np.ptp(U[:, j]) > 0:
            keep.append(j)
    if not keep:
        return np.zeros((U.shape[0], 1)), ["constant"]
    return U[:, keep], [names[j] for j in keep]


def scaled(R) -> np.ndarray:
    """Each column of ``raw_inputs`` mapped onto [0, 1] (a constant column onto 0)."""
    U = np.array(R, float)
    for j in range(U.shape[1]):
        c = U[:, j]
        if c.min() > 0 and c.max() >= 10.0 * c.min():   # rates, pressures over decades: designed on a log scale
            c = np.log(c)
        U[:, j] = (c - c.min()) / (np.ptp(c) or 1.0)
    return U


def inputs(observations, conditions=None, raw: bool = False) -> tuple[np.ndarray, list[str]]:
    """(n, d) scaled inputs of the points and the name of each input column (``raw_inputs``,
    then ``scaled`` unless ``raw``)."""
    R, names = raw_inputs(observations, conditions)
    return (R if raw else scaled(R)), names


def _kernel(U, length):
    d2 = np.sum((U[:, None, :] - U[None, :, :]) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / length ** 2)


_S2 = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 61)])


def _profile(z2, lam):
    """max over s^2 >= 0 of 2 (log L(s) - log L(0)), for the columns of z2 = (V^T r)^2 (eigenbasis of K).

    Returns (gain per column, best s^2 per column); s^2 on a log grid (0 included).
    """
    z2 = np.atleast_2d(np.asarray(z2, dtype=float).T).T           # (n, m)
    d = 1.0 + _S2[:, None] * lam[None, :]                          # (g, n)
    gains = (1.0 - 1.0 / d) @ z2 - np.sum(np.log(d), axis=1)[:, None]   # (g, m)
    i = np.argmax(gains, axis=0)
    return gains[i, np.arange(z2.shape[1])], _S2[i]


def null_residuals(n: int, J=None, n_null: int = 200, seed: int = 0) -> np.ndarray:
    """(n, n_null) residual vectors of the fit under the null: (I - H) e, e ~ N(0, I)."""
    rng = np.random.default_rng(seed)
    E = rng.standard_normal((n, n_null))
    if J is not None and np.asarray(J).size:
        U_, s, _ = np.linalg.svd(np.asarray(J, float), full_matrices=False)
        Q = U_[:, s > s.max() * max(np.shape(J)) * 1e-12]
        E = E - Q @ (Q.T @ E)
    return E


def kernel_inputs(d: int) -> list[tuple[int, ...]]:
    """The input sets the discrepancy may follow: all inputs together and, with more than one
    input, each input alone (a misfit that follows the speed only, the same under every
    condition, is smooth along the speed but flat across the conditions, which one length scale
    for all inputs cannot express)."""
    full = tuple(range(d))
    return [full] + ([(j,) for j in range(d)] if d > 1 else [])


def fit(r, U, J=None, *, n_null: int = 200, seed: int = 0, alpha: float = 0.05, null=None,
        per_input: bool = True) -> dict:
    """GP discrepancy of the normalised residuals r over inputs U; J: weighted Jacobian of the fit.

    The statistic is the largest likelihood-ratio gain over the length scales and the input
    sets of ``kernel_inputs`` (only all inputs together when ``per_input`` is false); the same
    maximum is taken on every null draw, so the p-value pays for the choice.
    ``null``: the null residual draws (``null_residuals``) when the caller shares them with
    other tests; their statistics are returned as ``null_statistics``.
    """
    r = np.asarray(r, dtype=float)
    n = r.size
    E = null_residuals(n, J, n_null, seed) if null is None else np.asarray(null, float)
    n_null = E.shape[1]
    U = np.asarray(U, float)
    sets = kernel_inputs(U.shape[1]) if per_input else [tuple(range(U.shape[1]))]
    kernels = [(cols, ell) for cols in sets for ell in LENGTH_SCALES]
    best = (-np.inf, 0.0, kernels[0])
    null_T = np.full(n_null, -np.inf)
    for cols, ell in kernels:
        lam, V = np.linalg.eigh(_kernel(U[:, cols], ell))
        lam = np.maximum(lam, 0.0)
        g, s2 = _profile((V.T @ r) ** 2, lam)
        if g[0] > best[0]:
            best = (float(g[0]), float(s2[0]), (cols, ell))
        null_T = np.maximum(null_T, _profile((V.T @ E) ** 2, lam)[0])
    T, s2, (cols, ell) = best
    p = float((1 + np.sum(null_T >= T)) / (n_null + 1))
    out = {"statistic": float(T), "p": p, "amplitude_sd": float(np.sqrt(s2)), "length_scale": float(ell),
           "input_columns": list(cols),
           "significant": bool(p < alpha and s2 > 0), "method": "GP on the normalised residuals, squared-"
           "exponential kernel over scaled inputs (all together or one alone), marginal-likelihood ratio "
           "with a simulated null (I - H) e",
           "null_draws": n_null, "null_statistics": null_T}
    if s2 > 0:
        K = s2 * _kernel(U[:, cols], ell)
        A = np.linalg.solve(K + np.eye(n), np.column_stack([r, K]))
        mean = K @ A[:, 0]
        var = np.maximum(np.diag(K) - np.einsum("ij,ji->i", K, A[:, 1:]), 0.0)
        out["mean"], out["sd"] = mean, np.sqrt(var)
    else:
        out["mean"], out["sd"] = np.zeros(n), np.zeros(n)
    return out


def regions(observations, gp: dict, min_points: int = 2) -> list[dict]:
    """Stretches of each recording where the posterior mean of the discrepancy exceeds 2 sd."""
    out, start = [], 0
    mean, sd = gp["mean"], gp["sd"]
    for o in observations:
        sl = slice(start, start + o.size)
        m, s = mean[sl], sd[sl]
        flag = np.abs(m) > 2.0 * np.maximum(s, 1e-12)
        sigma = o.sigma if o.sigma is not None else np.ones(o.size)
        i = 0
        while i < o.size:
            if not flag[i]:
                i += 1
                continue
            j = i
            while j + 1 < o.size and flag[j + 1]:
                j += 1
            if j - i + 1 >= min_points or o.kind == "field":
                seg = slice(i, j + 1)
                peak = int(i + np.argmax(np.abs(m[seg])))
                # discrepancy = data - model = -r sigma (what the model is missing)
                out.append({"observation": o.name, "x_range": [float(o.x[i]), float(o.x[j])], "points": j - i + 1,
                            "conditions": dict(o.conditions), "peak_x": float(o.x[peak]),
                            "peak_discrepancy": float(-m[peak] * sigma[peak]),
                            "peak_in_noise_sd": float(-m[peak]),
                            "model_vs_data": "model above data" if m[peak] > 0 else "model below data"})
            i = j + 1
        start += o.size
    return out
