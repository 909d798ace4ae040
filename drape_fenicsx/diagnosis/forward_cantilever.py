"""Forward model of the cantilever (Peirce / image-based) bending test: the heavy elastica.

Recordings: curves (``test = "cantilever"``), x = **arc length** s from the clamp (mm, 0 <= s <=
overhang), y = downward deflection -z(s) (mm) of the midline (image-based cantilever).
Conditions (``CONDITIONS``): ``overhang_mm`` (L; default the largest recorded s),
``temperature_C`` (default T_ref), ``areal_weight_g_m2`` (default the [model] value).

Model: the inextensible cantilever under its own weight w (N/mm^2) with the moment law per
unit width

    M(kappa) = D(T) g(kappa),   g = (1 - s) kappa + s kappa / (1 + (kappa/kappa_c)^n)^(1/n)   (n = 4)
    D(T)     = D exp(-b_T (T - T_ref))

i.e. linear (s = 0, baseline: D only) or ``bending_laws.SofteningMoment`` with D0 = D,
D_inf = (1 - s) D. theta' = kappa(M), M' = -w (L - s) cos(theta), x' = cos(theta),
z' = -sin(theta), theta(0) = 0, M(L) = 0: solved by shooting on the clamp moment M0 with a
fixed-step RK4 integration (``stations`` steps) of all recordings and a batch of trial M0 at
once, bracketing twice and interpolating (``characterisation.cantilever.heavy_elastica`` is
the adaptive reference; the two agree to < 1e-4 of the tip deflection at 100 stations).

Shape-flexible terms: the tangent stiffness reduced by ramps in the curvature, dM/dkappa =
D (1 - sum a_j S_j(kappa)) (softening), and D(T) = D (1 + sum a_j R_j(T)). Decoys: a
self-weight error w (1 + w_rel) (for a linear law exactly collinear with D: not identifiable)
and clamp compliance (a rigid rotation c M(0)), which needs the user's consent when the clamp
is declared rigid (``[model] clamp = "rigid"``, the default). Stated inputs: the areal weight
and the overhang (clamp) length.
"""

from __future__ import annotations

import numpy as np

from drape_fenicsx.calibration.core import Parameter
from drape_fenicsx.diagnosis.candidates import ForwardModel, candidate, flex_coefficients, flexible, monotone_pair, ramps
from drape_fenicsx.diagnosis.recordings import ConditionSpec, Observation
from drape_fenicsx.errors import CaseError
from drape_fenicsx.units import STANDARD_GRAVITY_MM_S2 as G_MM_S2

KEYS = ("nonlinear_bending", "temperature_bending", "gravity", "clamp_rotation")
CONDITIONS = {"overhang_mm": ConditionSpec("mm", "overhang length L", 1e-6, 1e5),
              "temperature_C": ConditionSpec("deg C", "specimen temperature", -100.0, 600.0),
              "areal_weight_g_m2": ConditionSpec("g/m^2", "areal weight", 1e-6, 1e6)}


def check_abscissae(observations) -> None:
    """CaseError when an arc length lies outside 0 .. overhang."""
    for o in observations:
        L = float(o.conditions.get("overhang_mm", o.x.max()))
        if np.any(o.x < 0) or np.any(o.x > L * (1 + 1e-9)):
            where = f"{o.entry}.conditions" if o.entry else "conditions"
            raise CaseError(o.source or o.name, f"{where}.overhang_mm",
                            f"arc lengths {o.x.min():.4g} .. {o.x.max():.4g} mm outside the overhang of {L:g} mm "
                            "(the abscissa of a cantilever recording is the arc length from the clamp)",
                            f"0 <= s <= overhang_mm = {L:g}")


def _law_table(s, kc, flex, knots, n=4.0, k_hi=1.0, points=4000):
    """(kappa, g(kappa)) of the unit-stiffness moment law, tabulated densely (monotone)."""
    kk = np.concatenate([[0.0], np.geomspace(1e-9, k_hi, points)])
    g = kk.copy()
    if s:
        g = (1 - s) * kk + s * kk / (1 + (kk / kc) ** n) ** (1 / n)
    if flex is not None:
        # dM/dkappa = 1 - sum a_j S_j(kappa): integrate the smooth ramps numerically
        slope = 1.0 - ramps(kk, knots) @ np.asarray(flex, float)
        slope = np.maximum(slope, 0.02)
        g = g - kk + np.concatenate([[0.0], np.cumsum(0.5 * (slope[1:] + slope[:-1]) * np.diff(kk))])
    return kk, g


class CantileverModel(ForwardModel):
    fd_rel_step = 1e-3  # relative FD step of the fits
    INPUTS = {"areal_weight_scale": ("-", "the stated areal weight"), "overhang_scale": ("-", "the overhang length")}

    def __init__(self, observations, *, D_initial=20.0, T_ref_C=20.0, areal_weight_g_m2=743.0, stations=100,
                 clamp: str = "rigid", consent=()):
        super().__init__("cantilever (heavy elastica)")
        self.observations = list(observations)
        self.T_ref, self.aw = float(T_ref_C), float(areal_weight_g_m2)
        self.stations = int(stations)
        self.inputs = {"areal_weight_scale": 1.0, "overhang_scale": 1.0}
        self.clamp = clamp
        self.consent = tuple(consent) + (("clamp_rotation",) if clamp == "compliant" else ())
        self.parameters = [Parameter("D", float(D_initial), 1e-6, 1e6, "N mm", typical=float(D_initial),
                                     description="bending stiffness per unit width")]
        self.candidates = [candidate("nonlinear_bending"), candidate("temperature_bending"),
                           candidate("gravity", decoy=True), candidate("clamp_rotation")]
        fit = [o for o in self.observations if not o.held_out] or self.observations
        # curvature range of the data: the clamp curvature of a linear elastica is about w L^2 / (2 D)
        k_top = max((self._w(o) * self._L(o) ** 2 / (2.0 * D_initial) for o in fit), default=1e-2)
        self.kappa_knots = np.array([0.0, 0.15, 0.4, 1.0]) * 2.0 * k_top
        self.candidates.append(flexible("bending_curvature", 3, "-", 0.05, sign=+1,
                                        what="tangent-stiffness loss as ramps in the curvature"))
        T = np.unique([self._T(o) for o in fit])
        if T.size >= 2:
            self.T_knots = np.quantile(T, np.linspace(0, 1, min(3, T.size - 1) + 1))
            self.candidates += monotone_pair("temperature", self.T_knots.size - 1, "-", 0.05,
                                             what="relative change of D with temperature")

    def conditions_of(self, o) -> dict:
        return {"overhang_mm": float(o.conditions.get("overhang_mm", o.x.max())), "temperature_C": self._T(o),
                "areal_weight_g_m2": float(o.conditions.get("areal_weight_g_m2", self.aw))}

    def _L(self, o):
        return float(o.conditions.get("overhang_mm", o.x.max())) * self.inputs.get("overhang_scale", 1.0)

    def _T(self, o):
        return float(o.conditions.get("temperature_C", self.T_ref))

    def _w(self, o):
        aw = float(o.conditions.get("areal_weight_g_m2", self.aw)) * self.inputs.get("areal_weight_scale", 1.0)
        return aw * 1e-12 * G_MM_S2

    def solve(self, L, w, D, s, kc, flex):
        """Shooting for all recordings at once: arrays (C,) of L, w, D -> stations s, x, z (C, N+1), M0 (C,)."""
        L, w, D = (np.asarray(v, float) for v in (L, w, D))
        C, N = L.size, self.stations
        k_hi = float(np.max(w * L ** 2 / 2.0 / (D * 0.02))) * 2.0 + 1e-9
        kk, gk = _law_table(s, kc, flex, getattr(self, "kappa_knots", None), k_hi=k_hi)

        def kappa(M):
            return np.interp(M / D[:, None], gk, kk) if M.ndim == 2 else np.interp(M / D, gk, kk)

        def integrate(M0, keep=False):
            # M0: (C, K); state theta, M, x, z over s in [0, L] with N RK4 steps
            h = (L / N)[:, None]
            th = np.zeros_like(M0)
            M = M0.copy()
            X = np.zeros_like(M0)
            Z = np.zeros_like(M0)
            hist = [(X.copy(), Z.copy())] if keep else None
            for i in range(N):
                s0 = (L / N * i)[:, None]

                def f(sv, th_, M_):
                    return kappa(M_), -w[:, None] * (L[:, None] - sv) * np.cos(th_)

                k1t, k1m = f(s0, th, M)
                k2t, k2m = f(s0 + 0.5 * h, th + 0.5 * h * k1t, M + 0.5 * h * k1m)
                k3t, k3m = f(s0 + 0.5 * h, th + 0.5 * h * k2t, M + 0.5 * h * k2m)
                k4t, k4m = f(s0 + h, th + h * k3t, M + h * k3m)
                dth = h / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
                # positions by Simpson's rule on the slope over the step
                X = X + h / 6.0 * (np.cos(th) + 4 * np.cos(th + 0.5 * dth) + np.cos(th + dth))
                Z = Z - h / 6.0 * (np.sin(th) + 4 * np.sin(th + 0.5 * dth) + np.sin(th + dth))
                th = th + dth
                M = M + h / 6.0 * (k1m + 2 * k2m + 2 * k3m + k4m)
                if keep:
                    hist.append((X.copy(), Z.copy()))
            return M, hist

        M_max = 0.5 * w * L ** 2
        lo, hi = np.zeros(C), M_max.copy()
        K = 16
        for _ in range(2):  # bracket M(L; M0) = 0 twice on a batch of K trial values
            trial = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, K)[None, :]
            ML, _ = integrate(trial)
            j = np.argmax(ML >= 0.0, axis=1)  # first trial with a non-negative tip moment
            j = np.clip(j, 1, K - 1)
            rows = np.arange(C)
            a, b = trial[rows, j - 1], trial[rows, j]
            fa, fb = ML[rows, j - 1], ML[rows, j]
            lo, hi = a, b
        M0 = a - fa * (b - a) / np.where(fb - fa != 0, fb - fa, 1.0)
        _, hist = integrate(M0[:, None], keep=True)
        X = np.stack([x[:, 0] for x, _ in hist], axis=1)
        Z = np.stack([z[:, 0] for _, z in hist], axis=1)
        S = (L / N)[:, None] * np.arange(N + 1)[None, :]
        return S, X, Z, M0

    def predict(self, theta, terms=None):
        terms = terms or {}
        t = lambda k, i=0: float(terms[k][i]) if k in terms else 0.0  # noqa: E731
        obs = self.observations
        L = np.array([self._L(o) for o in obs])
        w = np.array([self._w(o) for o in obs]) * (1.0 + t("gravity"))
        T = np.array([self._T(o) for o in obs])
        D = float(theta[0]) * np.exp(-t("temperature_bending") * (T - self.T_ref))
        a = flex_coefficients(terms, "temperature")
        if a is not None:
            D = D * np.maximum(1.0 + ramps(T, self.T_knots) @ a, 1e-3)
        s = t("nonlinear_bending")
        kc = t("nonlinear_bending", 1) if "nonlinear_bending" in terms else 1.0
        S, X, Z, M0 = self.solve(L, w, D, s, kc, terms.get("flex:bending_curvature"))
        out = []
        for i, o in enumerate(obs):
            z = np.interp(o.x * (L[i] / max(self._L(o), 1e-300)), S[i], -Z[i])
            if "clamp_rotation" in terms:
                z = z + t("clamp_rotation") * M0[i] * np.interp(o.x, S[i], X[i])
            out.append(z)
        return np.concatenate(out)

    def design_changes(self) -> list[dict]:
        fit = [o for o in self.observations if not o.held_out]
        base = fit[0]
        L = self._L(base)
        out = []

        def curve(desc, **cond):
            c = {**base.conditions, **cond}
            Ln = float(c.get("overhang_mm", L))
            x = np.linspace(Ln / base.size, Ln, base.size)
            sig = np.interp(x / Ln, base.x / base.x.max(), base.sigma)
            return {"description": desc, "conditions": c,
                    "observations": [Observation("design", x, np.zeros_like(x), sig, c, "curve", base.quantity,
                                                 base.test, base.x_label, base.y_label)]}
        out.append(curve(f"a shorter overhang ({0.6 * L:.0f} mm)", overhang_mm=0.6 * L))
        out.append(curve(f"a longer overhang ({1.3 * L:.0f} mm)", overhang_mm=1.3 * L))
        T = max(self._T(o) for o in fit)
        out.append(curve(f"a curve at a higher temperature ({T + 30:.0f} C)", temperature_C=T + 30.0))
        return out
