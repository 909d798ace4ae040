"""Forward model of the pull-through friction rig: pull force vs speed at several conditions.

Recordings: curves (``test = "friction_rig"``), x = pull speed (mm/s, > 0), y = pull force (N)
of the pull-through bench (``friction_rig.PullThroughRig``: strip of L x W between two plates,
friction on both faces: F = 2 A tau). Conditions (``CONDITIONS``): ``pressure_MPa`` (required),
``temperature_C`` and ``relative_angle_deg`` (fibre angle across the interface, 0 .. 90).

Diagnosing model: the closed form of the steady-sliding stress of the project's interface laws,
which ``friction_rig`` verifies against the FE contact code (``verify_against_fe_rig`` repeats
that check for the laws used here). Baseline: Coulomb tau = mu p (one parameter). Library laws:

    tau = f_orient * (mu + dmu_dT (T - T_ref) + mu_p p) p            (temperature, pressure, orientation)
          + c_visc v                                                  (Hersey)
          + a_eta (p + p0)^b (v/h) / (1 + (C v/h)^(1-n))              (polymer-film law, Cross viscosity)
          + tau0                                                      (adhesion)
    F   = 2 A tau + c_v2 v^2 + mu w_rel W_strip                      (decoys: drag, weight)

with f_orient = 1 - r sin^2(2 dtheta) (``OrientationDependent``) and the polymer constants of
``PenaltyPolymer`` (p0 = 0.01 MPa, b = 0.5, h = 0.02 mm, C = 0.05 s, n = 0.4).

Shape-flexible terms (``candidates.flexible``), smooth monotone ramps between knots at the
recorded values of their variable: a stress g(log v) (p / p_mean)^beta added to tau (rate; its
first ramp rises from a tenth of the lowest speed, as a rate effect vanishes at rest;
beta from 0, a pressure-independent film, to 1, a friction coefficient mu(v)), a friction
change dmu(p) (pressure) and dmu(T) (temperature) multiplying p. Stated inputs: the contact area L W
(as ``area_scale``) and the stated pressures (as ``pressure_scale``, a normal-load calibration).

When every fitted recording states its measurement order n (the ``order`` column: run index or
time stamp), the friction stress may also drift over the test sequence (a test artefact: wear
of the strip or plates, run-in): tau scaled by 1 - w u, u = (n - n_first) / (n_last - n_first)
(``friction_drift``), and its shape-flexible version, a relative change g(n) of tau.
"""

from __future__ import annotations

import math

import numpy as np

from drape_fenicsx.calibration.core import Parameter
from drape_fenicsx.diagnosis.candidates import ForwardModel, candidate, flex_coefficients, monotone_pair, ramps
from drape_fenicsx.diagnosis.recordings import ConditionSpec, Observation

POLY = {"p0": 0.01, "b": 0.5, "h": 0.02, "C": 0.05, "n": 0.4}
KEYS = ("rate_friction", "hydrodynamic_pressure", "temperature_friction", "adhesion", "orientation_friction",
        "pressure_friction", "velocity_squared_drag", "gravity")
CONDITIONS = {"pressure_MPa": ConditionSpec("MPa", "contact pressure", 1e-9, 1e3, required=True),
              "temperature_C": ConditionSpec("deg C", "interface temperature", -100.0, 600.0),
              "relative_angle_deg": ConditionSpec("deg", "fibre angle across the interface", -90.0, 90.0)}


def strip_weight_N(length_mm=40.0, width_mm=12.0, areal_weight_g_m2=743.0) -> float:
    return areal_weight_g_m2 * 1e-6 * length_mm * width_mm * 9.81e-3


def _knots(values, q_max=5):
    u = np.unique(np.round(np.asarray(values, float), 12))
    if u.size < 2:
        return None
    q = min(q_max, u.size - 1)
    return np.quantile(u, np.linspace(0.0, 1.0, q + 1))


class FrictionRigModel(ForwardModel):
    """Closed-form pull-through rig (see module docstring)."""

    INPUTS = {"area_scale": ("-", "the contact area L x W"), "pressure_scale": ("-", "the stated contact pressures")}

    def __init__(self, observations, *, length_mm=40.0, width_mm=12.0, T_ref_C=20.0, mu_initial=0.2,
                 areal_weight_g_m2=743.0):
        super().__init__("friction_rig (closed-form interface laws)")
        self.observations = list(observations)
        self.A = length_mm * width_mm
        self.T_ref = float(T_ref_C)
        self.W = strip_weight_N(length_mm, width_mm, areal_weight_g_m2)
        self.inputs = {"area_scale": 1.0, "pressure_scale": 1.0}
        self.parameters = [Parameter("mu", float(mu_initial), 0.0, 2.0, "-", typical=0.1,
                                     description="Coulomb coefficient of the baseline")]
        self.candidates = [candidate(k) for k in KEYS]
        obs = [o for o in self.observations if not o.held_out] or self.observations
        p = [self._cond(o)[0] for o in obs]
        T = [self._cond(o)[1] for o in obs]
        v = np.concatenate([o.x for o in obs])
        tau_typ = 0.05 * float(mu_initial) * float(np.mean(p))
        self.knots = {"rate": _knots(np.log(v)), "pressure": _knots(p), "temperature": _knots(T)}
        if self.knots["rate"] is not None:
            # a rate effect vanishes at rest: the first ramp rises from a tenth of the lowest speed
            self.knots["rate"] = np.concatenate([[self.knots["rate"][0] - math.log(10.0)], self.knots["rate"]])
        self.p_mean = float(np.mean(p))
        if self.knots["rate"] is not None:
            beta = Parameter("beta", 0.0, 0.0, 1.0, "-", typical=0.1,
                             description="pressure exponent of the rate effect (0: Hersey film, 1: mu(v))")
            self.candidates += monotone_pair("rate", len(self.knots["rate"]) - 1, "MPa", tau_typ,
                                             what="an added stress g(log v) (p / p_mean)^beta",
                                             nuisance=(beta,), grid=(0.0, 0.5, 1.0))
        if self.knots["pressure"] is not None:
            self.candidates += monotone_pair("pressure", len(self.knots["pressure"]) - 1, "-", 0.01,
                                             what="a friction change dmu(p)")
        if self.knots["temperature"] is not None:
            self.candidates += monotone_pair("temperature", len(self.knots["temperature"]) - 1, "-", 0.01,
                                             what="a friction change dmu(T)")
        # drift over the test sequence: only when every fitted recording says when it was measured
        orders = [o.order for o in obs]
        n = np.concatenate(orders) if all(k is not None for k in orders) else None
        self.order_range = None
        if n is not None and np.ptp(n) > 0:
            self.order_range = (float(n.min()), float(n.max()))
            self.knots["sequence"] = _knots(n)
            self.candidates.append(candidate("friction_drift"))
            self.candidates += monotone_pair("sequence", len(self.knots["sequence"]) - 1, "-", 0.01,
                                             what="a relative change g(n) of the friction stress")

    def conditions_of(self, o) -> dict:
        p, T, ang = self._cond(o)
        return {"pressure_MPa": p, "temperature_C": T, "relative_angle_deg": ang}

    def _cond(self, o):
        c = o.conditions
        return float(c["pressure_MPa"]), float(c.get("temperature_C", self.T_ref)), float(c.get("relative_angle_deg", 0.0))

    @staticmethod
    def polymer(p, v, a_eta):
        gd = np.asarray(v, float) / POLY["h"]
        return a_eta * (p + POLY["p0"]) ** POLY["b"] * gd / (1.0 + (POLY["C"] * gd) ** (1.0 - POLY["n"]))

    def stress(self, theta, terms, p, v, T, ang):
        t = lambda k: float(terms[k][0]) if k in terms else 0.0  # noqa: E731
        mu = theta[0] + t("temperature_friction") * (T - self.T_ref) + t("pressure_friction") * p
        a = flex_coefficients(terms, "pressure")
        if a is not None:
            mu = mu + float(ramps(p, self.knots["pressure"]) @ a)
        a = flex_coefficients(terms, "temperature")
        if a is not None:
            mu = mu + float(ramps(T, self.knots["temperature"]) @ a)
        f_or = 1.0 - t("orientation_friction") * math.sin(2.0 * math.radians(ang)) ** 2
        tau = f_or * mu * p + t("rate_friction") * v + self.polymer(p, v, t("hydrodynamic_pressure")) + t("adhesion")
        a = flex_coefficients(terms, "rate")
        if a is not None:
            q = len(self.knots["rate"]) - 1
            tau = tau + (ramps(np.log(v), self.knots["rate"]) @ a[:q]) * (p / self.p_mean) ** a[q]
        return tau

    def sequence_factor(self, terms, order):
        """The drift of the friction stress over the test sequence at the orders ``order`` (1: none)."""
        if self.order_range is None or order is None:
            return 1.0
        f = 1.0
        if "friction_drift" in terms:
            n0, n1 = self.order_range
            f = f - float(terms["friction_drift"][0]) * (np.asarray(order, float) - n0) / (n1 - n0)
        a = flex_coefficients(terms, "sequence")
        if a is not None:
            f = f + ramps(order, self.knots["sequence"]) @ a
        return f

    def predict(self, theta, terms=None):
        terms = terms or {}
        out = []
        A = self.A * self.inputs["area_scale"]
        for o in self.observations:
            p, T, ang = self._cond(o)
            tau = self.stress(theta, terms, p * self.inputs["pressure_scale"], o.x, T, ang)
            F = 2.0 * A * tau * self.sequence_factor(terms, o.order)
            if "velocity_squared_drag" in terms:
                F = F + float(terms["velocity_squared_drag"][0]) * o.x ** 2
            if "gravity" in terms:
                F = F + theta[0] * float(terms["gravity"][0]) * self.W
            out.append(F)
        return np.concatenate(out)

    def design_changes(self) -> list[dict]:
        """Curves that could be added: other pressures, temperatures, an orientation (``design``)."""
        obs = [o for o in self.observations if not o.held_out]
        base = obs[0]
        p = [self._cond(o)[0] for o in obs]
        T = [self._cond(o)[1] for o in obs]
        out = []

        # a new curve is measured after the series (its order follows the last one, when known)
        after = None if self.order_range is None else self.order_range[1] + 1.0 + np.arange(base.size)

        def curve(desc, **cond):
            c = {**base.conditions, **cond}
            return {"description": desc, "conditions": c,
                    "observations": [Observation("design", base.x, base.y, base.sigma, c, "curve", base.quantity,
                                                 base.test, base.x_label, base.y_label, order=after)]}
        if after is not None:
            out.append(curve("the first curve measured again at the end of the series"))
        out.append(curve(f"a curve at a higher contact pressure ({2 * max(p):.3g} MPa)", pressure_MPa=2 * max(p)))
        out.append(curve(f"a curve at a lower contact pressure ({0.5 * min(p):.3g} MPa)", pressure_MPa=0.5 * min(p)))
        out.append(curve(f"a curve at a higher temperature ({max(T) + 40:.0f} C)", temperature_C=max(T) + 40.0))
        out.append(curve("a curve at +-45 deg relative fibre angle", relative_angle_deg=45.0))
        fast = {"description": f"a curve to higher speeds (up to {4 * base.x.max():g} mm/s)"}
        x = base.x * 4.0
        fast["observations"] = [Observation("design", x, base.y, base.sigma, dict(base.conditions), "curve",
                                            base.quantity, base.test, base.x_label, base.y_label, order=after)]
        out.append(fast)
        return out


# ----------------------------------------------------------------------------- twin-experiment truth
def true_law(effect: str, mu: float = 0.25, angle_deg: float = 0.0, T_ref: float = 20.0, strength: float = 1.0):
    """Interface law (forms/interface_laws.py) of a concealed effect, for the FE rig."""
    from drape_fenicsx.forms.interface_laws import (HerseyLubricated, OrientationDependent, PenaltyCoulomb,
                                                    PenaltyCoulombPolymer, PenaltyPolymer)
    from drape_fenicsx.tables import Table1D

    s = float(strength)
    if effect == "none":
        return PenaltyCoulomb(mu=mu)
    if effect == "rate_friction":
        c_visc = 2.0e-4 * s  # MPa s/mm
        return HerseyLubricated(C1_mm2=c_visc * 480.0 / 5e-4, C2=mu, test_area_mm2=480.0, eta_ref_MPa_s=5e-4,
                                deta_dT_MPa_s_per_C=0.0)
    if effect == "hydrodynamic_pressure":
        return PenaltyCoulombPolymer(PenaltyCoulomb(mu=mu), PenaltyPolymer(tau0=0.0, a=4.0, eta0=4.0e-5 * s,
                                                                         **{k: POLY[k] for k in ("p0", "b", "h", "C", "n")}),
                                     shares=(1.0, 1.0))
    if effect == "temperature_friction":
        return PenaltyCoulomb(mu=Table1D((T_ref, T_ref + 100.0), (mu, mu * (1 - 0.3 * s))))
    if effect == "adhesion":
        return PenaltyCoulombPolymer(PenaltyCoulomb(mu=mu), PenaltyPolymer(tau0=1.5e-3 * s, a=0.0, eta0=0.0),
                                     shares=(1.0, 1.0))
    if effect == "orientation_friction":
        return OrientationDependent(PenaltyCoulomb(mu=mu), relative_angle_deg=float(angle_deg), reduction=0.3 * s)
    raise KeyError(effect)


def fe_rig_curves(effect: str, conditions: list[dict], speeds, *, cells=(16, 4), steps=4, mu=0.25,
                  strength: float = 1.0) -> list[np.ndarray]:
    """Pull force (N) vs speed of the FE rig (finer mesh and more increments than the defaults)."""
    from drape_fenicsx.friction_rig import PullThroughRig

    rigs, out = {}, []
    for c in conditions:
        ang = float(c.get("relative_angle_deg", 0.0)) if effect == "orientation_friction" else 0.0
        key = round(ang, 6)
        if key not in rigs:
            rigs[key] = PullThroughRig(true_law(effect, mu, ang, strength=strength), cells=cells, steps=steps,
                                       slip_per_step_mm=0.05)
        rig = rigs[key]
        F = [rig.run(float(c["pressure_MPa"]), float(v), float(c.get("temperature_C", 20.0))).pull_force_N
             for v in speeds]
        out.append(np.array(F))
    for r in rigs.values():
        r.destroy()
    return out


TRUE_EFFECTS = ("none", "rate_friction", "hydrodynamic_pressure", "temperature_friction", "adhesion",
                "orientation_friction")


def closed_form_curves(effect: str, conditions: list[dict], speeds, mu=0.25) -> list[np.ndarray]:
    """Pull force 2 A tau of the same laws from their closed forms (``analytic_stress``)."""
    out = []
    for c in conditions:
        ang = float(c.get("relative_angle_deg", 0.0)) if effect == "orientation_friction" else 0.0
        law = true_law(effect, mu, ang)
        out.append(np.array([2 * 480.0 * float(law.analytic_stress(c["pressure_MPa"], v, c.get("temperature_C", 20.0)))
                             for v in speeds]))
    return out


def verify_against_fe_rig(fe_curves: dict, conditions, speeds) -> list[dict]:
    """FE rig curves ({effect: curves}) vs the closed form of the same law: relative errors."""
    rows = []
    for e, F in fe_curves.items():
        ref = closed_form_curves(e, conditions, speeds)
        rel = max(float(np.max(np.abs(a - b) / np.abs(b))) for a, b in zip(F, ref))
        rows.append({"effect": e, "max_rel_error": rel})
    return rows
