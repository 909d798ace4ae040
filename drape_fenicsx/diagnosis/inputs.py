"""Identifiability of the inputs the user states: could an error in them be seen in these recordings?

Every forward model takes some numbers as given rather than fitted: an areal weight, a
specimen size, an overhang (clamp) length, a strip area or normal load. For each stated input
u (``forward.stated_inputs()``) the diagnosis perturbs it by a relative 1 % and measures, on
the fitted recordings, the weighted change of the prediction g = d r / d ln u. Projected off
the directions the fitted parameters already explain (P = I - J J^+):

* |P g| small against |g| (ratio < 0.05): an error in u is **not detectable**: the fitted
  parameters absorb it, and the least-squares map d theta = -J^+ g d ln u says how they
  scale with it (e.g. a bending stiffness fitted from a cantilever scales 1:1 with the stated
  areal weight, d ln D / d ln w = 1);
* otherwise it is detectable: the smallest relative error seen with 80 % power at the 5 %
  level is about 2.8 / |P g| (for a one-parameter score test), and the parameters still move
  by the same map until the misfit shows.
"""

from __future__ import annotations

import numpy as np

from drape_fenicsx.diagnosis.rank import project_off

RATIO_UNDETECTABLE = 0.05
POWER_80_AT_5PCT = 2.8  # (z_0.975 + z_0.8) for a one-parameter test


def report(forward, predict_with, p, fit_mask, sigma_fit, J_fit, parameter_names, rel_step: float = 0.01) -> list[dict]:
    """One row per stated input: detectable?, minimum detectable relative error, parameter scaling.

    predict_with(forward, p): the final model's prediction (all points) with a given forward
    model; p: its parameter vector (names ``parameter_names``); J_fit: its weighted Jacobian.
    """
    stated = forward.stated_inputs() if hasattr(forward, "stated_inputs") else {}
    if not stated:
        return []
    p = np.asarray(p, float)
    f0 = np.asarray(predict_with(forward, p), float)[fit_mask]
    rows = []
    for name, (value, unit, what) in stated.items():
        if value is None or value == 0:
            continue
        other = forward.with_inputs(**{name: value * (1.0 + rel_step)})
        g = (np.asarray(predict_with(other, p), float)[fit_mask] - f0) / (sigma_fit * np.log1p(rel_step))
        raw = float(np.linalg.norm(g))
        shown = "" if unit == "-" else f" ({value:g} {unit})"
        if raw == 0 or not np.isfinite(raw):
            rows.append({"input": name, "value": value, "unit": unit, "what": what, "effect": "none",
                         "detectable": False, "sentence": f"{what}{shown} has no effect on these recordings"})
            continue
        Pg = project_off(J_fit, g[:, None])[:, 0]
        ratio = float(np.linalg.norm(Pg) / raw)
        dtheta = -np.linalg.lstsq(J_fit, g, rcond=None)[0]  # d theta / d ln u (absolute units per unit ln u)
        scal = []
        for pn, dv, v in zip(parameter_names, dtheta, p):
            if v != 0 and abs(dv / v) > 0.02:
                scal.append({"parameter": pn, "dlnp_dlnu": float(dv / v)})
        detectable = ratio >= RATIO_UNDETECTABLE
        if detectable:
            mde = POWER_80_AT_5PCT / float(np.linalg.norm(Pg))
            sentence = (f"an error in {what}{shown} is detectable from these recordings: about "
                        f"{100 * mde:.2g} % shows with 80 % power")
        else:
            mde = float("inf")
            sentence = (f"an error in {what}{shown} is NOT detectable from these recordings: the fitted "
                        f"parameters absorb it")
        if scal:
            sentence += "; with an error in it the fitted parameters scale as " + ", ".join(
                f"{s['parameter']} ~ u^{s['dlnp_dlnu']:.2f}" for s in scal) + " (u: the true / stated ratio)"
        rows.append({"input": name, "value": value, "unit": unit, "what": what, "detectable": detectable,
                     "projected_ratio": ratio, "min_detectable_relative_error": mde, "parameter_scaling": scal,
                     "sentence": sentence})
    return rows
