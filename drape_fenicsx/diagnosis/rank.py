"""Step 3, name the missing physics: score (Lagrange-multiplier) tests, nested refits, BIC.

Score test. With r the noise-normalised residuals of the calibrated model, J_theta its
weighted Jacobian and J_c = d r / d phi_c the weighted sensitivities to candidate c's q
parameters at their null value (finite differences), the sensitivities are first projected off
the directions the calibrated parameters already explain,

    P = I - J_theta J_theta^+,     A_c = P J_c,

and the Lagrange-multiplier statistic is

    LM_c = r^T A_c (A_c^T A_c)^+ A_c^T r   ~   chi^2(q)  under the null (Gaussian noise of the
                                                          given level, linearised model).

LM_c is the drop of chi^2 that one Gauss-Newton step in (theta, phi_c) from the baseline
optimum would give, so it equals the nested-refit likelihood ratio LR = chi^2_0 - chi^2_1
to first order (exactly for a model linear in its parameters). For a single parameter whose
null value is a bound (phi >= 0: a viscosity, an adhesion stress) only one sign is admissible:
when the score points the other way LM = 0, otherwise p = 1/2 P(chi^2_1 > LM) (the
chi-bar-square mixture of a boundary null). A candidate whose projected sensitivity is below
``identifiable_ratio`` of its raw sensitivity is reported as *not identifiable* (its signature
is a combination of the baseline parameters: e.g. a weight error against a linear bending
stiffness) and is not tested.

Decision. Missing physics is *detected* when the smallest Bonferroni-adjusted score p-value
(m = number of testable candidates) is below alpha, and its nested refit improves the BIC.
This bounds the family-wise false-positive rate on a correct model by alpha (asymptotically).

Nested refits. The significant candidates with the smallest p-values (``n_refit``) are refitted
with theta (and their nuisance parameters) free: LR = chi^2_0 - chi^2_1 with q + nuisance
degrees of freedom, BIC = chi^2 + k ln n (Gaussian, known sigma). The winner is the lowest BIC.

Confounding. If the runner-up's projected signature is nearly collinear with the winner's
(largest canonical cosine between span A_w and span A_u above ``confound_cos``) and its BIC is
within ``confound_dbic`` of the winner's, the two are reported as *confounded*: the data cannot
tell them apart, and the verdict names both instead of picking one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def orthonormal_basis(J) -> np.ndarray:
    J = np.asarray(J, float)
    if J.size == 0 or J.shape[1] == 0:
        return np.zeros((J.shape[0], 0))
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    keep = s > (s.max() if s.size else 0) * max(J.shape) * 1e-12
    return U[:, keep]


def project_off(Jtheta, Jc) -> np.ndarray:
    Q = orthonormal_basis(Jtheta)
    Jc = np.asarray(Jc, float)
    return Jc - Q @ (Q.T @ Jc)


def canonical_cosine(A, B) -> float:
    """Largest canonical cosine between the column spaces of A and B."""
    Qa, Qb = orthonormal_basis(A), orthonormal_basis(B)
    if Qa.shape[1] == 0 or Qb.shape[1] == 0:
        return 0.0
    return float(np.linalg.svd(Qa.T @ Qb, compute_uv=False).max())


@dataclass
class ScoreResult:
    key: str
    statistic: float
    dof: int
    p: float
    p_adjusted: float = 1.0
    identifiable: bool = True
    admissible_sign: bool = True
    sensitivity_norm: float = 0.0
    projected_ratio: float = 0.0
    step_estimate: np.ndarray | None = None   # Gauss-Newton estimate of phi - phi_null
    explained: np.ndarray | None = None       # part of r explained by the candidate (A_c delta)
    A: np.ndarray | None = None
    note: str = ""

    def to_dict(self) -> dict:
        return {"key": self.key, "LM": self.statistic, "dof": self.dof, "p": self.p, "p_bonferroni": self.p_adjusted,
                "identifiable": self.identifiable, "admissible_sign": self.admissible_sign,
                "sensitivity_norm": self.sensitivity_norm, "projected_fraction": self.projected_ratio,
                "gauss_newton_estimate": None if self.step_estimate is None else self.step_estimate.tolist(),
                "note": self.note}


def score_test(r, Jtheta, Jc, *, one_sided=None, identifiable_ratio: float = 1e-3, key: str = "") -> ScoreResult:
    """LM statistic of one candidate (see module docstring). r, J: weighted (noise-normalised)."""
    from scipy import stats

    r = np.asarray(r, float)
    Jc = np.atleast_2d(np.asarray(Jc, float).T).T
    raw = float(np.linalg.norm(Jc))
    if raw == 0 or not np.isfinite(raw):
        return ScoreResult(key, 0.0, 0, 1.0, 1.0, False, True, raw, 0.0, note="no effect on these observables")
    A = project_off(Jtheta, Jc)
    ratio = float(np.linalg.norm(A) / raw)
    if ratio < identifiable_ratio:
        return ScoreResult(key, 0.0, 0, 1.0, 1.0, False, True, raw, ratio, A=A,
                           note="not identifiable: its signature is explained by the baseline parameters")
    Qa = orthonormal_basis(A)
    q = Qa.shape[1]
    pr = project_off(Jtheta, r[:, None])[:, 0]
    proj = Qa @ (Qa.T @ pr)
    LM = float(proj @ proj)
    delta = np.linalg.lstsq(A, -pr, rcond=None)[0]   # step that reduces chi^2: r + A delta ~ P r - proj
    admissible = True
    sides = [x for x in (one_sided or []) if x is not None]
    if one_sided is not None and len(sides) == len(one_sided) == Jc.shape[1] and len(set(sides)) == 1 and q >= 1:
        # every parameter one-sided with the same sign (a viscosity, the coefficients of a monotone
        # spline): the statistic over the admissible cone, LM = |P r|^2 - min_{s delta >= 0} |P r + A delta|^2
        from scipy.optimize import nnls

        sgn = sides[0]
        d_cone, res = nnls(sgn * A, -pr)
        delta = sgn * d_cone
        LM = float(pr @ pr - res ** 2)
        admissible = bool(np.any(d_cone > 0))
        if q == 1:
            p = 0.5 * float(stats.chi2.sf(LM, 1)) if admissible else 1.0   # chi-bar-square of a boundary null
        else:
            p = float(stats.chi2.sf(LM, q)) if admissible else 1.0         # conservative for the cone
        proj = -(A @ delta)
        LM_reported = LM if admissible else 0.0
    else:
        p = float(stats.chi2.sf(LM, q))
        LM_reported = LM
    return ScoreResult(key, LM_reported, q, p, p, True, admissible, raw, ratio, delta, -proj, A,
                       note="" if admissible else "the data ask for the inadmissible sign of this term")


@dataclass
class RefitResult:
    keys: tuple
    chi2: float
    k: int
    n: int
    result: object                      # calibration.CalibrationResult
    lr: float = 0.0
    lr_dof: int = 0
    lr_p: float = 1.0

    @property
    def bic(self) -> float:
        return self.chi2 + self.k * math.log(self.n)

    @property
    def aic(self) -> float:
        return self.chi2 + 2 * self.k


def likelihood_ratio(chi2_0: float, chi2_1: float, dof: int, boundary: bool = False) -> tuple[float, float]:
    from scipy import stats

    lr = max(chi2_0 - chi2_1, 0.0)
    p = float(stats.chi2.sf(lr, dof))
    if boundary and dof == 1:
        p *= 0.5
    return lr, p


def bonferroni(results: list[ScoreResult]) -> None:
    m = max(1, sum(1 for s in results if s.identifiable))
    for s in results:
        s.p_adjusted = min(1.0, s.p * m) if s.identifiable else 1.0


def reason(candidate, score: ScoreResult, observations, fit_index) -> str:
    """Plain-language account of where the mismatch a candidate explains lives."""
    from scipy.stats import spearmanr

    if score.explained is None or not score.identifiable:
        return score.note or "no signature on these observables"
    e2 = score.explained ** 2
    tot = float(e2.sum()) or 1.0
    parts, start = [], 0
    for o in observations:
        sl = slice(start, start + o.size)
        parts.append((float(e2[sl].sum()) / tot, o, sl))
        start += o.size
    parts.sort(key=lambda t: -t[0])
    words = []
    cum, names = 0.0, []
    for share, o, _ in parts:
        names.append(f"{o.name} ({', '.join(f'{k}={v:g}' for k, v in o.conditions.items())})" if o.conditions
                     else o.name)
        cum += share
        if cum >= 0.6:
            break
    if len(names) < len(parts):
        words.append(f"{100 * cum:.0f} % of the mismatch it explains lies in {', '.join(names)}")
    else:
        words.append("the mismatch it explains is spread over all recordings")
    # trend along the abscissa (curves)
    xs, es = [], []
    for share, o, sl in parts:
        if o.kind == "curve" and o.size > 2:
            xs.append(o.x)
            es.append(np.abs(score.explained[sl]))
    if xs:
        xa, ea = np.concatenate(xs), np.concatenate(es)
        rho = spearmanr(xa, ea).statistic if np.ptp(xa) > 0 and np.ptp(ea) > 0 else np.nan
        if np.isfinite(rho) and abs(rho) > 0.3:
            words.append(f"it {'grows' if rho > 0 else 'decreases'} with {observations[0].x_label} "
                         f"(Spearman {rho:+.2f})")
    # trend across conditions
    keys = sorted({k for o in observations for k in o.conditions})
    rms = np.array([math.sqrt(float(np.mean(score.explained[sl] ** 2))) for _, o, sl in
                    sorted(parts, key=lambda t: observations.index(t[1]))])
    for k in keys:
        vals = np.array([o.conditions.get(k, np.nan) for o in observations], float)
        ok = np.isfinite(vals)
        if ok.sum() >= 3 and np.ptp(vals[ok]) > 0 and np.ptp(rms[ok]) > 0:
            rho = spearmanr(vals[ok], rms[ok]).statistic
            if np.isfinite(rho) and abs(rho) > 0.5:
                words.append(f"{'larger' if rho > 0 else 'smaller'} at higher {k} (Spearman {rho:+.2f})")
        elif ok.sum() == 2 and np.ptp(vals[ok]) > 0:
            hi = int(np.argmax(np.where(ok, vals, -np.inf)))
            lo = int(np.argmin(np.where(ok, vals, np.inf)))
            if rms[hi] > 1.5 * rms[lo]:
                words.append(f"larger at higher {k}")
            elif rms[lo] > 1.5 * rms[hi]:
                words.append(f"larger at lower {k}")
    # field location
    for share, o, sl in parts[:1]:
        if o.kind == "field" and o.coords is not None and share > 0.3:
            w = score.explained[sl] ** 2
            c = (o.coords * w[:, None]).sum(axis=0) / max(w.sum(), 1e-300)
            rad = float(np.sqrt(((o.coords[:, :2] ** 2).sum(axis=1) * w).sum() / max(w.sum(), 1e-300)))
            words.append(f"on {o.name} it is centred at ({c[0]:.0f}, {c[1]:.0f}) mm, weighted radius {rad:.0f} mm")
    if candidate is not None and candidate.signature:
        words.append(f"signature of the term: {candidate.signature}")
    return "; ".join(words)
