"""The fitting core: parameters, measured curves, weighted residuals, Jacobian and uncertainties.

Everything a calibration needs is expressed through one *model*: a callable mapping the
parameter vector p (k,) to the predicted observables on the measurement points of every
dataset, concatenated in dataset order (n,). The model may be a closed form, a material law
or a whole FE virtual test; the core never looks inside it, so the same machinery serves
model-discrepancy diagnosis: ``CalibrationProblem.residuals`` (weighted),
``CalibrationProblem.jacobian`` and the per-point results of ``CalibrationResult`` are public.

Weighted least squares. With measured y_i and noise standard deviations sigma_i the
residuals are r_i = (f_i(p) - y_i) / sigma_i and the fit minimises 1/2 |r|^2 with
``scipy.optimize.least_squares`` (trust-region reflective, box bounds). Without a noise
level (sigma = None) the weights are 1 and the noise is estimated from the residuals.

Jacobian. J_ij = dr_i/dp_j by finite differences (forward by default; step
h_j = rel_step * typical_j, reversed at an upper bound), with a cache so that the model is
evaluated once per distinct parameter vector (an FE run is the expensive part).

Uncertainties (linearised, Gaussian noise). The covariance of the estimate is

    C = s^2 (J^T J)^-1,

with J the weighted Jacobian at the optimum and s^2 = 1 when the given sigma_i are trusted
(``noise = "given"``) or s^2 = |r|^2 / (n - k) (the reduced chi^2) when the noise level is
estimated from the residuals (``noise = "residuals"``: sigma_i then only set relative
weights). Standard uncertainties are sqrt(C_jj), correlations C_ij / sqrt(C_ii C_jj), and the
95 % intervals use Student's t with n - k degrees of freedom ("residuals") or the normal
quantile ("given"). A parameter that ends on a bound is flagged: its interval is then only
the one-sided, conditional linearisation and should be read as such.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter. ``typical`` sets the finite-difference step and the scaling."""

    name: str
    initial: float
    lower: float = -math.inf
    upper: float = math.inf
    unit: str = ""
    typical: float | None = None
    description: str = ""

    def __post_init__(self):
        if not self.lower <= self.initial <= self.upper:
            raise ValueError(f"parameter {self.name}: initial value {self.initial} outside [{self.lower}, {self.upper}]")

    @property
    def scale(self) -> float:
        if self.typical is not None:
            return abs(float(self.typical))
        return max(abs(self.initial), 1e-12)


@dataclass
class Dataset:
    """A measured curve: y at the measurement points x, with optional noise levels sigma.

    sigma: None (unknown: unit weights, level from the residuals), a float (same for every
    point) or an array (one per point), in the units of y.
    """

    name: str
    x: np.ndarray
    y: np.ndarray
    sigma: object = None
    x_label: str = "x"
    y_label: str = "y"
    source: str = ""

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        if self.x.shape != self.y.shape or self.x.ndim != 1:
            raise ValueError(f"dataset {self.name}: x and y must be 1D arrays of equal length")
        if self.sigma is not None:
            s = np.broadcast_to(np.asarray(self.sigma, dtype=float), self.y.shape).copy()
            if np.any(s <= 0):
                raise ValueError(f"dataset {self.name}: noise levels must be > 0")
            self.sigma = s

    @property
    def size(self) -> int:
        return self.y.size


def relative_noise(y, relative: float, absolute: float = 0.0) -> np.ndarray:
    """Noise model sigma_i = sqrt(absolute^2 + (relative y_i)^2)."""
    y = np.asarray(y, dtype=float)
    return np.sqrt(absolute**2 + (relative * y) ** 2)


class CachedModel:
    """Memoise a model by its parameter vector and count the distinct evaluations."""

    def __init__(self, model, max_entries: int = 256):
        self.model = model
        self.cache: OrderedDict = OrderedDict()
        self.max_entries = max_entries
        self.evaluations = 0
        self.time_s = 0.0

    def __call__(self, p) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        key = p.tobytes()
        hit = self.cache.get(key)
        if hit is not None:
            self.cache.move_to_end(key)
            return hit
        t0 = time.perf_counter()
        out = np.asarray(self.model(p.copy()), dtype=float).ravel()
        self.time_s += time.perf_counter() - t0
        self.evaluations += 1
        self.cache[key] = out
        if len(self.cache) > self.max_entries:
            self.cache.popitem(last=False)
        return out


def finite_difference_jacobian(func, p, steps, lower=None, upper=None, scheme: str = "forward", f0=None):
    """d func / d p (n, k) by forward or central differences; steps reversed at upper bounds."""
    p = np.asarray(p, dtype=float)
    f0 = func(p) if f0 is None else f0
    J = np.empty((f0.size, p.size))
    for j in range(p.size):
        h = float(steps[j])
        if scheme == "central":
            lo = -h if lower is None or p[j] - h >= lower[j] else lower[j] - p[j]
            hi = h if upper is None or p[j] + h <= upper[j] else upper[j] - p[j]
            pp, pm = p.copy(), p.copy()
            pp[j] += hi
            pm[j] += lo
            J[:, j] = (func(pp) - func(pm)) / (hi - lo)
        else:
            if upper is not None and p[j] + h > upper[j]:
                h = -h
            pp = p.copy()
            pp[j] += h
            J[:, j] = (func(pp) - f0) / h
    return J


class LinearisedModel:
    """f(p) ~ f(p0) + J0 (p - p0): the sensitivities of an expensive model computed once.

    For laws whose energy is linear in the parameters (shear polynomials and tables) and
    tests whose kinematics hardly depends on the law (stiff fibres), the FE response is close
    to linear in p, and this surrogate reproduces the FE model to a fraction of the noise
    for the cost of k + 1 FE runs. Use ``max_error`` against the full model to check.
    """

    def __init__(self, model, p0, steps, lower=None, upper=None, scheme: str = "forward"):
        self.p0 = np.asarray(p0, dtype=float)
        self.f0 = np.asarray(model(self.p0), dtype=float).ravel()
        self.J0 = finite_difference_jacobian(model, self.p0, steps, lower, upper, scheme, f0=self.f0)

    def __call__(self, p):
        return self.f0 + self.J0 @ (np.asarray(p, dtype=float) - self.p0)

    def jacobian(self, p=None):
        return self.J0


class CalibrationProblem:
    """Parameters + datasets + model (see module docstring).

    Args:
        parameters: list of ``Parameter``.
        datasets: list of ``Dataset`` (the model's output is their concatenation).
        model: callable p (k,) -> predictions (n,) on the measurement points.
        rel_step: finite-difference step relative to each parameter's ``typical`` size.
        fd_scheme: "forward" (k model runs per Jacobian) or "central" (2k).
        model_jacobian: optional callable p -> d f / d p (n, k) (analytic / adjoint).
    """

    def __init__(self, parameters, datasets, model, *, rel_step: float = 1e-4, fd_scheme: str = "forward",
                 model_jacobian=None, progress=None):
        self.parameters = list(parameters)
        self.progress = progress      # callable(evaluations, cost, best_cost) after every new model run
        self.best_cost = math.inf
        self.datasets = list(datasets)
        if not self.parameters or not self.datasets:
            raise ValueError("a calibration needs at least one parameter and one dataset")
        self.model = CachedModel(model)
        self.rel_step = float(rel_step)
        self.fd_scheme = fd_scheme
        self._model_jacobian = model_jacobian
        self.y = np.concatenate([d.y for d in self.datasets])
        self.slices = []
        start = 0
        for d in self.datasets:
            self.slices.append(slice(start, start + d.size))
            start += d.size
        self.has_noise = all(d.sigma is not None for d in self.datasets)
        self.sigma = np.concatenate([d.sigma if d.sigma is not None else np.ones(d.size) for d in self.datasets])
        self.lower = np.array([q.lower for q in self.parameters], dtype=float)
        self.upper = np.array([q.upper for q in self.parameters], dtype=float)
        self.p0 = np.array([q.initial for q in self.parameters], dtype=float)
        self.scales = np.array([q.scale for q in self.parameters], dtype=float)
        self.jacobian_evaluations = 0

    @property
    def names(self) -> list[str]:
        return [q.name for q in self.parameters]

    # -- the three callables an optimiser (or a diagnosis) needs --------------------------
    def predict(self, p) -> np.ndarray:
        before = self.model.evaluations
        f = self.model(p)
        if f.size != self.y.size:
            raise ValueError(f"the model returned {f.size} values for {self.y.size} measurement points")
        if self.model.evaluations > before:
            cost = 0.5 * float(np.sum(((f - self.y) / self.sigma) ** 2))
            self.best_cost = min(self.best_cost, cost) if np.isfinite(cost) else self.best_cost
            if self.progress is not None:
                self.progress(self.model.evaluations, cost, self.best_cost)
        return f

    def residuals(self, p) -> np.ndarray:
        """Weighted residuals (f(p) - y) / sigma."""
        return (self.predict(p) - self.y) / self.sigma

    def model_jacobian(self, p) -> np.ndarray:
        """d f / d p (n, k), unweighted."""
        self.jacobian_evaluations += 1
        if self._model_jacobian is not None:
            return np.asarray(self._model_jacobian(np.asarray(p, float)), dtype=float)
        return finite_difference_jacobian(self.predict, p, self.rel_step * self.scales, self.lower, self.upper,
                                          self.fd_scheme, f0=self.predict(p))

    def jacobian(self, p) -> np.ndarray:
        """d r / d p (n, k) of the weighted residuals."""
        return self.model_jacobian(p) / self.sigma[:, None]

    def split(self, values) -> list[np.ndarray]:
        return [np.asarray(values)[s] for s in self.slices]


@dataclass
class CalibrationResult:
    names: list
    units: list
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    ci95: np.ndarray                 # (k, 2)
    at_bound: list
    noise: str                       # "given" | "residuals"
    noise_scale: float               # s (1 for "given")
    dof: int
    chi2: float
    predictions: np.ndarray          # f(p_hat) on the measurement points
    weighted_residuals: np.ndarray
    jacobian: np.ndarray             # weighted, at p_hat
    model_jacobian: np.ndarray       # unweighted d f / d p at p_hat
    dataset_stats: list
    optimizer: dict
    initial: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    derived: dict = field(default_factory=dict)

    def parameter_table(self) -> list[dict]:
        return [{"name": n, "unit": u, "value": float(v), "std": float(s), "ci95": [float(a), float(b)],
                 "at_bound": bool(ab), "initial": float(i), "bounds": [float(lo), float(hi)]}
                for n, u, v, s, (a, b), ab, i, lo, hi in zip(self.names, self.units, self.values, self.std, self.ci95,
                                                             self.at_bound, self.initial, self.lower, self.upper)]

    def prediction_std(self, model_jacobian=None) -> np.ndarray:
        """Standard uncertainty of the fitted curve: sqrt(diag(J C J^T)) (unweighted J)."""
        J = self.model_jacobian if model_jacobian is None else model_jacobian
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, self.covariance, J), 0.0))

    def propagate(self, func):
        """Value, standard uncertainty and covariance of derived quantities func(p) (linearised).

        The sensitivities are central differences with steps of 1e-3 standard uncertainties
        (exact for quantities linear in p, such as a shear table built from increments).
        """
        p = self.values
        f0 = np.atleast_1d(np.asarray(func(p), dtype=float))
        steps = np.where(np.isfinite(self.std) & (self.std > 0), 1e-3 * self.std, 1e-6 * np.maximum(np.abs(p), 1e-12))
        G = finite_difference_jacobian(lambda q: np.atleast_1d(np.asarray(func(q), dtype=float)), p, steps,
                                       None, None, "central")
        C = G @ self.covariance @ G.T
        return f0, np.sqrt(np.maximum(np.diag(C), 0.0)), C

    def to_dict(self) -> dict:
        return {
            "parameters": self.parameter_table(),
            "covariance": self.covariance.tolist(),
            "correlation": self.correlation.tolist(),
            "noise": self.noise, "noise_scale": self.noise_scale, "dof": self.dof, "chi2": self.chi2,
            "reduced_chi2": self.chi2 / self.dof if self.dof > 0 else None,
            "datasets": self.dataset_stats,
            "optimizer": self.optimizer,
            "derived": self.derived,
        }


def fit_statistics(y, f, sigma=None) -> dict:
    """RMS, normalised RMS, R^2 and maximum error of a fitted curve (units of y)."""
    y, f = np.asarray(y, float), np.asarray(f, float)
    e = f - y
    ss_res = float(np.sum(e * e))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    out = {"points": int(y.size), "rms": math.sqrt(ss_res / y.size), "max_abs_error": float(np.abs(e).max()),
           "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
           "nrmse_range": math.sqrt(ss_res / y.size) / float(np.ptp(y)) if np.ptp(y) > 0 else float("nan")}
    if sigma is not None:
        out["chi2"] = float(np.sum((e / sigma) ** 2))
    # systematic misfit shows as correlated neighbouring residuals (white noise: ~0)
    if y.size > 2 and np.std(e) > 0:
        out["residual_lag1_autocorrelation"] = float(np.corrcoef(e[:-1], e[1:])[0, 1])
    return out


def calibrate(problem: CalibrationProblem, *, noise: str | None = None, x0=None, max_nfev: int = 100,
              ftol: float = 1e-10, xtol: float = 1e-10, gtol: float = 1e-10, verbose: int = 0) -> CalibrationResult:
    """Fit the problem's parameters; returns values, uncertainties, correlations and statistics.

    noise: "given" (trust the datasets' sigma) or "residuals" (estimate the level from the
    fit); default "given" when every dataset has sigma, else "residuals".
    """
    from scipy.optimize import least_squares

    if noise is None:
        noise = "given" if problem.has_noise else "residuals"
    if noise not in ("given", "residuals"):
        raise ValueError("noise must be 'given' or 'residuals'")
    if noise == "given" and not problem.has_noise:
        raise ValueError("noise='given' needs a sigma on every dataset")
    t0 = time.perf_counter()
    p_start = problem.p0 if x0 is None else np.clip(np.asarray(x0, float), problem.lower, problem.upper)
    sol = least_squares(problem.residuals, p_start, jac=problem.jacobian, bounds=(problem.lower, problem.upper),
                        x_scale=problem.scales, method="trf", max_nfev=max_nfev, ftol=ftol, xtol=xtol, gtol=gtol,
                        verbose=verbose)
    optimizer = {"method": "scipy.optimize.least_squares (trf, box bounds)", "status": int(sol.status),
                 "message": str(sol.message), "nfev": int(sol.nfev), "njev": int(sol.njev or 0), "cost": float(sol.cost)}
    return summarise(problem, sol.x, noise, optimizer, p_start, t0)


def summarise(problem: CalibrationProblem, p, noise: str, optimizer: dict, p_start=None, t0=None,
              model_jacobian=None) -> CalibrationResult:
    """Uncertainties and statistics of the estimate p (see the module docstring).

    model_jacobian: d f / d p at p if already known (e.g. finite differences evaluated in
    parallel); default: the problem's Jacobian.
    """
    from scipy import stats

    t0 = time.perf_counter() if t0 is None else t0
    p = np.asarray(p, dtype=float)
    p_start = p if p_start is None else p_start
    r = problem.residuals(p)
    Jm = problem.model_jacobian(p) if model_jacobian is None else np.asarray(model_jacobian, dtype=float)
    J = Jm / problem.sigma[:, None]
    n, k = r.size, p.size
    dof = n - k
    chi2 = float(r @ r)
    s2 = 1.0 if noise == "given" else (chi2 / dof if dof > 0 else float("nan"))
    # pseudo-inverse through the SVD: a rank-deficient J gives infinite variances, not garbage
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    tol = sv.max() * max(J.shape) * np.finfo(float).eps if sv.size else 0.0
    inv = np.full(sv.shape, np.inf)
    inv[sv > tol] = 1.0 / sv[sv > tol] ** 2
    with np.errstate(invalid="ignore"):
        cov = s2 * (Vt.T * inv) @ Vt if np.all(np.isfinite(inv)) else np.full((k, k), np.inf)
    std = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    q = stats.t.ppf(0.975, dof) if noise == "residuals" and dof > 0 else stats.norm.ppf(0.975)
    ci = np.column_stack([p - q * std, p + q * std])
    span = problem.scales
    at_bound = [bool(abs(v - lo) <= 1e-6 * s or abs(v - hi) <= 1e-6 * s)
                for v, lo, hi, s in zip(p, problem.lower, problem.upper, span)]
    f = problem.predict(p)
    ds_stats = []
    for d, sl in zip(problem.datasets, problem.slices):
        st = fit_statistics(d.y, f[sl], d.sigma)
        st.update({"name": d.name, "source": d.source, "x_label": d.x_label, "y_label": d.y_label})
        ds_stats.append(st)
    optimizer = dict(optimizer)
    optimizer.setdefault("jacobian", "analytic" if problem._model_jacobian is not None else
                         f"finite differences ({problem.fd_scheme}, rel_step {problem.rel_step:g})")
    optimizer.update({"model_evaluations": problem.model.evaluations, "model_time_s": problem.model.time_s,
                      "wall_time_s": time.perf_counter() - t0,
                      "jacobian_condition_number": float(sv.max() / sv.min()) if sv.size and sv.min() > 0
                      else float("inf")})
    return CalibrationResult(
        names=problem.names, units=[q.unit for q in problem.parameters], values=p, std=std, covariance=cov,
        correlation=corr, ci95=ci, at_bound=at_bound, noise=noise, noise_scale=math.sqrt(s2), dof=dof, chi2=chi2,
        predictions=f, weighted_residuals=r, jacobian=J, model_jacobian=Jm, dataset_stats=ds_stats,
        optimizer=optimizer, initial=np.array(p_start), lower=problem.lower, upper=problem.upper)
