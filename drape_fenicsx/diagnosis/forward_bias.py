"""Forward model of the bias-extension test (ideal pin-joint kinematics, closed form).

Recordings: curves (``test = "bias_extension"``), x = crosshead displacement (mm, >= 0 and
below the displacement that closes zone A), y = force (N). Conditions (``CONDITIONS``):
``speed_mm_s`` (crosshead speed, default 1), ``temperature_C`` (default T_ref), ``width_mm``
and ``height_mm`` (specimen size, default the [model] size; height > width).

Power balance of the ideal kinematics (``characterisation.bias_extension``): zone A shears by
gamma(d), zone B by gamma/2, so F = (A_A tau_A + A_B tau_B / 2) dgamma/dd with

    tau(gamma, gdot, T) = (1 + beta_T (T - T_ref)) [tau_0(gamma) + c5 g^5
                          + k_lock (g - g_lock)_+^2 + k_area (cos g_a - cos g)_+^2
                          + tau_f tanh(g / g_f)] + eta_s gdot,

tau_0 the baseline law: the odd polynomial with the chosen exponents (c1, c3 by default), or a
calibrated card (``[model] card``: its table or polynomial times a fitted scale, with the
card's force offset and clamp slip; optionally the FE correction of that card at each
specimen size, ``fe_correction``). Further terms of the force:

* force offset F0 (a tare; an artefact, i.e. a decoy);
* clamp slip (``characterisation.specimen_slip``): d = d_specimen + c_w F / W, evaluated by
  inverting the specimen curve on a grid;
* zone-boundary bending (second-gradient boundary layers): the yarns bend where the shear
  angle jumps by gamma/2 between zones C, B and A; an energy beta_b per length of boundary and
  rad^2 gives F_b = beta_b L_b (gamma/2) dgamma/dd, L_b = 2 sqrt(2) (W + min(W, H - W)).

Shape-flexible terms: hinges (g - g_j)_+^2 beyond onsets at 35/55/75 % of the largest recorded
angle (large-shear stiffening), saturating 1 - exp(-g/g_j) with g_j = 2, 5, 12 deg (small-shear
rigidity), ramps in log(shear rate) (viscous shear), in T (temperature), and a clamp slip that
is any monotone function of the line load F/W (specimen size). The curve is evaluated on a grid
of ``increments`` zone-A angles and interpolated (PCHIP) onto the measured displacements.
Stated input: the specimen size (``size_scale`` multiplies every width and height).
"""

from __future__ import annotations

import math

import numpy as np

from drape_fenicsx.calibration.core import Parameter
from drape_fenicsx.characterisation.bias_extension import (ZONE_A, ZONE_B, ideal_shear_angle, ideal_shear_rate,
                                                           locking_displacement, zone_areas)
from drape_fenicsx.diagnosis.candidates import (ForwardModel, candidate, flex_coefficients, flexible, hinges,
                                                monotone_pair, ramps)
from drape_fenicsx.diagnosis.recordings import ConditionSpec, Observation
from drape_fenicsx.errors import CaseError

KEYS = ("nonlinear_shear", "shear_locking", "area_locking", "crossover_friction", "rate_shear", "temperature_shear",
        "force_offset", "specimen_slip", "boundary_bending", "gravity")
CONDITIONS = {"speed_mm_s": ConditionSpec("mm/s", "crosshead speed", 1e-9, 1e5),
              "temperature_C": ConditionSpec("deg C", "specimen temperature", -100.0, 600.0),
              "width_mm": ConditionSpec("mm", "specimen width W", 1e-6, 1e5),
              "height_mm": ConditionSpec("mm", "specimen height H (> W)", 1e-6, 1e5)}
SMALL_SHEAR_DEG = (2.0, 5.0, 12.0)


def check_geometry(observations, width_mm, height_mm) -> None:
    """CaseError when a specimen is not H > W or a curve runs beyond the closing of zone A."""
    for o in observations:
        W = float(o.conditions.get("width_mm", width_mm))
        H = float(o.conditions.get("height_mm", height_mm))
        where = f"{o.entry}.conditions" if o.entry else "conditions"
        if not H > W:
            raise CaseError(o.source or o.name, f"{where}.height_mm", f"specimen {W:g} x {H:g} mm: height <= width",
                            "height_mm > width_mm (H/W >= 2 is the standard)")
        lock = locking_displacement(W, H)
        if np.any(o.x < 0) or o.x.max() >= lock:
            raise CaseError(o.source or o.name, f"{where}.width_mm",
                            f"displacements up to {o.x.max():.4g} mm do not fit a {W:g} x {H:g} mm specimen: zone A "
                            f"closes completely at {lock:.4g} mm (wrong size or wrong column?)",
                            f"0 <= displacement < {lock:.4g} mm for this size")


def boundary_length(W, H) -> float:
    """Total length of the zone boundaries C|B and B|A of the ideal kinematics (mm)."""
    return 2.0 * math.sqrt(2.0) * (W + min(W, H - W))


class BiasExtensionIdealModel(ForwardModel):
    INPUTS = {"size_scale": ("-", "the stated specimen size")}

    def __init__(self, observations, *, width_mm=150.0, height_mm=450.0, exponents=(1, 3), initial=None,
                 T_ref_C=20.0, increments: int | None = 16, card=None):
        super().__init__("bias_extension (ideal pin-joint kinematics)")
        self.observations = list(observations)
        self.W, self.H, self.T_ref = float(width_mm), float(height_mm), float(T_ref_C)
        self.inputs = {"size_scale": 1.0}
        self.increments = increments
        self.card = card           # {"law": ShearLaw, "offset": F0, "slip": c_w, "fe": {(W, H): (d, dF)}} or None
        if card is None:
            self.exponents = tuple(exponents)
            init = initial or [0.01] * len(self.exponents)
            self.parameters = [Parameter(f"c{e}", float(v), 0.0, math.inf, "N/mm", typical=max(float(v), 1e-3),
                                         description=f"coefficient of |gamma|^{e}")
                               for e, v in zip(self.exponents, init)]
            self.name = "bias_extension (ideal pin-joint kinematics, polynomial baseline)"
        else:
            self.exponents = ()
            self.parameters = [Parameter("shear_scale", 1.0, 1e-3, 1e3, "-", typical=0.05,
                                         description="scale of the card's shear law")]
            self.name = "bias_extension (calibrated card as baseline" + (" + FE correction)" if card.get("fe") else ")")
        self.candidates = [candidate(k, decoy=True if k == "gravity" else None) for k in KEYS]
        fit = [o for o in self.observations if not o.held_out] or self.observations
        gmax = max(float(ideal_shear_angle(o.x.max(), *self._size(o))) for o in fit) if fit else math.radians(50.0)
        self.onsets = tuple(f * gmax for f in (0.35, 0.55, 0.75))
        self.gmax = gmax
        tau_typ = 1e-3
        self.candidates.append(flexible("large_shear", 3, "N/mm", tau_typ, sign=+1,
                                        what="tau added beyond onsets at 35/55/75 % of the largest angle"))
        self.candidates.append(flexible("small_shear", 3, "N/mm", tau_typ, sign=+1,
                                        what="saturating tau 1 - exp(-g/g_j), g_j = 2, 5, 12 deg"))
        rates = np.concatenate([ideal_shear_rate(np.maximum(o.x, 1e-6), *self._size(o)) * self._speed(o) for o in fit]) \
            if fit else np.ones(2)
        self.rate_knots = np.quantile(np.log(np.maximum(rates, 1e-12)), [0.0, 0.5, 1.0])
        if np.ptp(self.rate_knots) > math.log(3.0):
            self.candidates.append(flexible("shear_rate", 2, "N/mm", tau_typ, sign=+1,
                                            what="tau added as ramps in log(shear rate)"))
        T = np.unique([self._temp(o) for o in fit])
        if T.size >= 2:
            self.T_knots = np.quantile(T, np.linspace(0, 1, min(3, T.size - 1) + 1))
            self.candidates += monotone_pair("temperature", self.T_knots.size - 1, "-", 0.01,
                                             what="relative change of tau with temperature")
        loads = [0.0] + [2.0 * float(np.max(o.y)) / self._size(o)[0] for o in fit]
        self.load_knots = np.linspace(0.0, max(max(loads), 1e-9), 4)
        self.candidates.append(flexible("specimen_size", 3, "mm", 1.0, sign=+1,
                                        what="clamp slip as ramps in the line load F/W"))

    # -- conditions of a recording
    def conditions_of(self, o) -> dict:
        return {"width_mm": float(o.conditions.get("width_mm", self.W)),
                "height_mm": float(o.conditions.get("height_mm", self.H)),
                "speed_mm_s": self._speed(o), "temperature_C": self._temp(o)}

    def _size(self, o):
        s = self.inputs.get("size_scale", 1.0)
        return float(o.conditions.get("width_mm", self.W)) * s, float(o.conditions.get("height_mm", self.H)) * s

    def _speed(self, o):
        return float(o.conditions.get("speed_mm_s", 1.0))

    def _temp(self, o):
        return float(o.conditions.get("temperature_C", self.T_ref))

    # -- the law
    def shear_stress(self, g, gdot, T, theta, terms):
        t = lambda k, i=0: float(terms[k][i]) if k in terms else 0.0  # noqa: E731
        g = np.asarray(g, float)
        if self.card is None:
            tau = sum(c * g ** e for e, c in zip(self.exponents, theta))
        else:
            tau = float(theta[0]) * np.asarray(self.card["law"].stress(g), float)
        tau = tau + t("nonlinear_shear") * g ** 5
        if "shear_locking" in terms:
            tau = tau + t("shear_locking") * np.maximum(g - math.radians(t("shear_locking", 1)), 0.0) ** 2
        if "area_locking" in terms:
            tau = tau + t("area_locking") * np.maximum(math.cos(math.radians(t("area_locking", 1))) - np.cos(g), 0.0) ** 2
        if "crossover_friction" in terms:
            tau = tau + t("crossover_friction") * np.tanh(g / math.radians(max(t("crossover_friction", 1), 1e-3)))
        if "flex:large_shear" in terms:
            tau = tau + hinges(g, self.onsets, self.gmax) @ np.asarray(terms["flex:large_shear"], float)
        if "flex:small_shear" in terms:
            sat = np.stack([1.0 - np.exp(-g / math.radians(a)) for a in SMALL_SHEAR_DEG], axis=-1)
            tau = tau + sat @ np.asarray(terms["flex:small_shear"], float)
        scale = 1.0 + t("temperature_shear") * (T - self.T_ref)
        a = flex_coefficients(terms, "temperature")
        if a is not None:
            scale = scale + float(ramps(T, self.T_knots) @ a)
        tau = tau * scale + t("rate_shear") * gdot
        if "flex:shear_rate" in terms:
            tau = tau + ramps(np.log(np.maximum(gdot, 1e-12)), self.rate_knots) @ np.asarray(terms["flex:shear_rate"], float)
        return tau

    def specimen_force(self, d, W, H, speed, T, theta, terms):
        """Grip force of the specimen (no slip, no offset) at specimen displacements d."""
        d = np.asarray(d, float)
        g = ideal_shear_angle(d, W, H)
        rate = ideal_shear_rate(np.maximum(d, 1e-9), W, H)
        areas = zone_areas(W, H)
        tA = self.shear_stress(g, rate * speed, T, theta, terms)
        tB = self.shear_stress(0.5 * g, 0.5 * rate * speed, T, theta, terms)
        F = (areas[ZONE_A] * tA + 0.5 * areas[ZONE_B] * tB) * rate
        if "boundary_bending" in terms:
            F = F + float(terms["boundary_bending"][0]) * boundary_length(W, H) * 0.5 * g * rate
        return F

    def slip(self, F, W, terms, theta):
        """Clamp slip (mm) at the grip force F of a specimen of width W."""
        s = np.zeros_like(np.asarray(F, float))
        c = 0.0 if self.card is None else float(self.card.get("slip", 0.0))
        if "specimen_slip" in terms:
            c += float(terms["specimen_slip"][0])
        s = s + c * F / W
        if "flex:specimen_size" in terms:
            s = s + ramps(F / W, self.load_knots) @ np.asarray(terms["flex:specimen_size"], float)
        return s

    def force(self, o, theta, terms):
        from scipy.interpolate import PchipInterpolator

        W, H = self._size(o)
        speed, T = self._speed(o), self._temp(o)
        x = np.asarray(o.x, float)
        x_max = float(x.max())
        lock = locking_displacement(W, H)
        with_slip = "specimen_slip" in terms or "flex:specimen_size" in terms or \
            (self.card is not None and self.card.get("slip", 0.0) > 0)
        n = self.increments or max(x.size, 16)
        top = min(x_max, 0.999 * lock)
        gg = np.linspace(0.0, float(ideal_shear_angle(top, W, H)), n + 1)
        D = H - W
        ds = math.sqrt(2.0) * D * np.cos(0.25 * math.pi - 0.5 * gg) - D
        ds[0], ds[-1] = 0.0, top
        F = self.specimen_force(ds, W, H, speed, T, theta, terms)
        if self.card is not None and self.card.get("fe"):
            fe = self.card["fe"].get((round(W, 6), round(H, 6)))
            if fe is not None:
                F = F + np.interp(ds, fe[0], fe[1])
        if with_slip:
            xc = ds + self.slip(F, W, terms, theta)
            keep = np.concatenate([[True], np.diff(xc) > 0])
            f = PchipInterpolator(xc[keep], F[keep], extrapolate=True)(x)
        elif self.increments is None:
            f = self.specimen_force(x, W, H, speed, T, theta, terms)
        else:
            f = PchipInterpolator(ds, F)(x)
        offset = 0.0 if self.card is None else float(self.card.get("offset", 0.0))
        if "force_offset" in terms:
            offset += float(terms["force_offset"][0])
        return f + offset

    def predict(self, theta, terms=None):
        terms = terms or {}
        return np.concatenate([self.force(o, theta, terms) for o in self.observations])

    def design_changes(self) -> list[dict]:
        """Curves that could be added: other specimen sizes, speeds, temperatures (``design``)."""
        fit = [o for o in self.observations if not o.held_out]
        base = fit[0]
        W, H = float(base.conditions.get("width_mm", self.W)), float(base.conditions.get("height_mm", self.H))
        out = []

        def curve(desc, Wn=W, Hn=H, **cond):
            c = {**base.conditions, "width_mm": Wn, "height_mm": Hn, **cond}
            g_top = min(float(ideal_shear_angle(base.x.max(), W, H)), math.radians(60.0))
            D = Hn - Wn
            x_top = math.sqrt(2.0) * D * math.cos(0.25 * math.pi - 0.5 * g_top) - D
            x = np.linspace(x_top / base.size, x_top, base.size)
            sig = np.interp(x / x_top, base.x / base.x.max(), base.sigma)
            return {"description": desc, "conditions": c,
                    "observations": [Observation("design", x, np.zeros_like(x), sig, c, "curve", base.quantity,
                                                 base.test, base.x_label, base.y_label)]}
        out.append(curve(f"another specimen size ({0.6 * W:.0f} x {1.2 * W:.0f} mm, aspect 2)", 0.6 * W, 1.2 * W))
        out.append(curve(f"another specimen size ({1.5 * W:.0f} x {4.5 * W:.0f} mm, aspect 3)", 1.5 * W, 4.5 * W))
        out.append(curve(f"a curve at 10x the speed ({10 * self._speed(base):g} mm/s)",
                         speed_mm_s=10 * self._speed(base)))
        T = max(self._temp(o) for o in fit)
        out.append(curve(f"a curve at a higher temperature ({T + 30:.0f} C)", temperature_C=T + 30.0))
        return out
