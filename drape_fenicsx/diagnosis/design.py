"""The experiment that would separate explanations the recordings cannot tell apart.

When two mechanisms explain the recordings equally well (their fitted signatures are nearly
collinear), the diagnosis asks each forward model for the test conditions it could add
(``forward.design_changes()``: another pressure, another temperature, another specimen size,
another speed, ...; each a list of hypothetical recordings at that condition, with the noise
level of a similar recording) and predicts the new recordings with every competing refit.
The separation of two explanations at a new condition is the distance between their
predictions in noise standard deviations,

    d = | (f_w - f_u) / sigma |   on the new points,

and the recommended experiment is the condition with the largest smallest separation from the
winner. A separation of about 3 sd or more is needed for a clear verdict with one more curve.
"""

from __future__ import annotations

import numpy as np


def separating_experiment(forward, cur_spec, current, winner, others, fit, set_cos=0.9) -> dict:
    """{"candidates": [...], "best": {...} | None} for the winner refit against the other refits."""
    if not hasattr(forward, "design_changes") or not others:
        return {"candidates": [], "best": None, "note": "no design changes known to this forward model"}
    rows = []
    for change in forward.design_changes():
        new = change["observations"]
        if not new:
            continue
        fw = forward.with_observations(list(forward.observations) + list(new))
        sl = slice(sum(o.size for o in forward.observations), None)
        sigma = np.concatenate([o.sigma for o in new])
        try:
            fw_ = winner.spec.predict(winner.result.values, forward=fw)[sl]
            seps = []
            for rep in others:
                fu = rep.spec.predict(rep.result.values, forward=fw)[sl]
                seps.append((rep.key, float(np.linalg.norm((fw_ - fu) / sigma))))
        except Exception as err:  # a change the model cannot evaluate is skipped, with the reason
            rows.append({"description": change["description"], "error": str(err)})
            continue
        rows.append({"description": change["description"], "points": int(sigma.size),
                     "separation_sd": {k: v for k, v in seps}, "min_separation_sd": min(v for _, v in seps)})
    ok = [r for r in rows if "min_separation_sd" in r]
    best = max(ok, key=lambda r: r["min_separation_sd"]) if ok else None
    return {"candidates": rows, "best": best,
            "rule": "largest smallest distance (noise sd) between the competing refits' predictions at the new condition"}
