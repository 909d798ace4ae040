"""The diagnosis: calibrate, locate, name the mechanism, choose its law, check what is left.

``diagnose(forward)`` runs these steps on a forward model (``candidates.ForwardModel``) and
returns a ``Diagnosis`` (JSON-able verdict + arrays for the report):

1. **Noise.** Recordings without a noise level get a model-free estimate (``noise``).
2. **Baseline.** Weighted least squares of the baseline parameters; its misfit is located
   globally, per recording and per window (``locate``).
3. **Mechanisms** (stepwise, up to ``max_terms``). Every candidate term of the forward model
   (library laws and the shape-flexible term of each mechanism) gets a score test projected
   off the fitted parameters (``rank``). A mechanism's p-value is the smallest of its terms'
   times their number; mechanisms are Bonferroni-corrected at alpha/2 (the other half of the
   false-alarm budget belongs to the adequacy tests). Each significant mechanism is refitted
   with its flexible term and with each of its library laws; its representative is the refit of
   lowest BIC among them whose parameters are not at a bound nor uncertain (the flexible term,
   which follows the signature whatever the law's shape, unless a law of the same mechanism
   fits better than the flexible term's spline can). A representative counts only if it
   lowers the cross-validated prediction error (``crossval``): a term is added only if it
   improves the prediction of data it was not fitted to, not only the BIC; among those the
   lowest BIC wins.
4. **Sets.** Significant mechanisms whose fitted signatures are nearly collinear (cosine above
   ``set_cos``, projected off the fitted parameters) are reported together, whatever their
   BIC gap, with the experiment that would separate them (``design``).
5. **Law.** Within the chosen mechanism, every library law is fitted and compared with the
   flexible term by a likelihood ratio: if the best law is significantly worse the library
   form is reported inadequate and the flexible term is kept. A law whose parameters end at a
   bound or have an uncertainty larger than their value is not reported as found; so is a term
   chosen in an earlier round whose parameters end there in the joint refit with the later
   terms (it is dropped and the model refitted without it).
6. **Adequacy of the final model.** Chi-square, located windows (Holm), lag-one structure of
   the residuals along each curve and a Gaussian-process discrepancy (``discrepancy``,
   Kennedy-O'Hagan), combined by their smallest p-value against simulated null residuals
   (Westfall-Young min-p; the baseline's discrepancy test keeps the more conservative Holm
   bound): a significant combination means a misfit is left.
7. **Held-out recordings judge.** A refit that worsens the held-out prediction is reported as
   such and its terms are not reported as found.
8. **Inputs.** For each input the user states, whether an error in it is detectable and how
   the fitted parameters scale with it (``inputs``).

Verdict levels: *no discrepancy*, *explained*, *partly explained* (a remaining misfit located
at ..., or a mechanism that only its shape-flexible term fits), *unexplained discrepancy*
(located at ...).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from drape_fenicsx.calibration.core import CalibrationProblem, Dataset, calibrate, finite_difference_jacobian
from drape_fenicsx.diagnosis import crossval as _cv
from drape_fenicsx.diagnosis import discrepancy as _gp
from drape_fenicsx.diagnosis import improve as _improve
from drape_fenicsx.diagnosis import locate as _locate
from drape_fenicsx.diagnosis import rank as _rank
from drape_fenicsx.diagnosis.candidates import MECHANISMS


@dataclass
class Diagnosis:
    verdict: dict
    baseline: object
    final: object
    locate: dict
    scores: list
    refits: list
    improvement: dict
    predictions: dict = field(default_factory=dict)   # name -> predictions on all observations
    observations: list = field(default_factory=list)
    fit_mask: np.ndarray | None = None
    discrepancy: dict | None = None                   # GP of the final residuals (fitted points)
    final_locate: dict | None = None

    @property
    def detected(self) -> bool:
        return bool(self.verdict["missing_physics_detected"])

    @property
    def chosen(self) -> list:
        return list(self.verdict["chosen_terms"])

    @property
    def level(self) -> str:
        return self.verdict["level"]


class _Spec:
    """Baseline + a list of switched-on candidate terms as one parameter vector."""

    def __init__(self, forward, keys):
        self.forward, self.keys = forward, list(keys)
        self.cands = [forward.candidate(k) for k in self.keys]
        self.parameters = list(forward.parameters)
        for c in self.cands:
            self.parameters += [p.__class__(f"{c.key}.{p.name}", p.initial, p.lower, p.upper, p.unit, p.typical,
                                            p.description) for p in (*c.parameters, *c.nuisance)]
        self.k0 = len(forward.parameters)

    def split(self, p):
        p = np.asarray(p, float)
        theta, terms, i = p[: self.k0], {}, self.k0
        for c in self.cands:
            m = c.q + len(c.nuisance)
            terms[c.key] = p[i: i + m]
            i += m
        return theta, terms

    def predict(self, p, extra=None, forward=None):
        theta, terms = self.split(p)
        if extra:
            terms = {**terms, **extra}
        return np.asarray((forward or self.forward).predict(theta, terms), float)


def _fit(spec, obs_fit, fit, sigma_fit, x0, max_nfev):
    ds = [Dataset(o.name, o.x, o.y, o.sigma) for o in obs_fit]
    prob = CalibrationProblem(spec.parameters, ds, lambda p: spec.predict(p)[fit],
                              rel_step=getattr(spec.forward, "fd_rel_step", 1e-6))
    return calibrate(prob, noise="given", x0=x0, max_nfev=max_nfev)


@dataclass
class _Refit:
    key: str                # candidate key
    spec: _Spec
    result: object
    cv: float
    signature: np.ndarray   # weighted change of the prediction, projected off the current parameters
    lr: float
    lr_dof: int
    lr_p: float
    flags: list

    @property
    def bic(self) -> float:
        return self.result.chi2 + len(self.spec.parameters) * math.log(max(self.result.predictions.size, 2))


def _parameter_flags(cand, result, names) -> list[str]:
    """A term's parameters at (or near) a bound or with an uncertainty larger than their value."""
    flags = []
    if cand.flexible:
        return flags  # a spline's coefficients are judged together (likelihood ratio), not one by one
    for p in (*cand.parameters, *cand.nuisance):
        name = f"{cand.key}.{p.name}"
        if name not in names:
            continue
        j = names.index(name)
        v, s = float(result.values[j]), float(result.std[j])
        span = p.upper - p.lower if math.isfinite(p.upper - p.lower) else max(abs(v), p.scale) * 10.0
        near = min(abs(v - p.lower), abs(p.upper - v)) <= 1e-3 * span
        if near:
            flags.append(f"{name} = {v:.4g} at its bound [{p.lower:g}, {p.upper:g}]")
        elif not math.isfinite(s) or s > abs(v):
            flags.append(f"{name} = {v:.4g} with an uncertainty larger than its value (std {s:.3g})")
    return flags


def _where(regions: list, limit: int = 3) -> str:
    """Plain-language location of flagged regions (windows first)."""
    parts = []
    for g in regions[:limit]:
        cond = ", ".join(f"{k} = {v:g}" for k, v in (g.get("conditions") or {}).items())
        if g.get("centre_mm") is not None:
            loc = f"cluster at ({g['centre_mm'][0]:.0f}, {g['centre_mm'][1]:.0f}) mm"
        else:
            loc = f"x {g['x_range'][0]:.3g} .. {g['x_range'][1]:.3g}"
        weak = " (the strongest window; not significant on its own)" if g.get("strongest_not_flagged") else ""
        parts.append(f"{g['observation']}{f' ({cond})' if cond else ''} {loc}, {g.get('model_vs_data', '')}{weak}".strip())
    more = len(regions) - limit
    return "; ".join(parts) + (f" (+{more} more)" if more > 0 else "")


def adequacy(observations, r, J, *, alpha: float, window: int, n_null: int = 200, seed: int = 0,
              combine: str = "holm", conditions=None) -> dict:
    """The tests of a fitted model's residuals, combined into one family-wise test at ``alpha``.

    The four tests (chi-square, located windows, lag-one structure, GP discrepancy) look at
    the same residuals, so they are strongly dependent and Holm's bound is conservative.
    ``combine = "holm"`` (the baseline: a discrepancy is claimed only on strong evidence) uses
    that bound; ``combine = "min-p"`` (a refit: it is called adequate only if the most powerful
    combination finds nothing left) uses their smallest p-value calibrated on simulated null
    residuals (I - H) e of the same fit (the min-p method of Westfall and Young, 1993):
    p = P(min p_null <= min p_observed); when no draw is as extreme, the Holm bound (which holds
    whatever the dependence) carries the resolution beyond the number of draws.
    ``conditions``: each observation's conditions with the model's defaults (GP inputs).
    """
    from scipy import stats

    loc = _locate.locate(observations, r, J, alpha=alpha, window=window)
    lag = _locate.structure_test(observations, r)
    R, names = _gp.raw_inputs(observations, conditions)
    E = _gp.null_residuals(np.size(r), J, n_null, seed)
    gp = _gp.fit(r, _gp.scaled(R), J, alpha=alpha, null=E)
    gp["input_names"], gp["input_values"] = names, R
    region_p = min([g.p_adjusted for g in loc["regions"]] or [1.0])
    tests = {"chi_square": loc["global"]["p"], "located_windows": region_p, "lag1_structure": lag["p"],
             "gp_discrepancy": gp["p"]}
    keys = list(tests)
    adj = _locate.holm([tests[k] for k in keys])
    raw = [tests["chi_square"], min([g.p for g in loc["regions"]] or [1.0]), lag["p"], gp["p"]]
    combined = _min_p_combined(observations, E, loc, gp, min(raw), float(min(adj)))
    combined["rule"] = combine
    out = {"tests": {k: {"p": tests[k], "p_holm": float(a), "significant": bool(a < alpha)} for k, a in zip(keys, adj)},
           "combined": combined, "alpha": alpha, "locate": loc, "lag1": lag, "gp": gp, "gp_inputs": names}
    combined["p_rule"] = {"holm": float(min(adj)), "min-p": combined["p"]}[combine]
    out["adequate"] = combined["p_rule"] >= alpha
    regs = [g.to_dict() for g in loc["flagged"] if g.kind != "condition"] or [g.to_dict() for g in loc["flagged"]]
    if not regs and gp["significant"]:
        regs = _gp.regions(observations, gp)
    if not regs and not out["adequate"]:  # significant together, no single window on its own: the strongest
        strongest = sorted((g for g in loc["regions"] if g.kind != "condition"), key=lambda g: g.p)[:3]
        regs = [dict(g.to_dict(), strongest_not_flagged=True) for g in strongest]
    out["where"] = regs
    out["chi2_p"] = float(stats.chi2.sf(loc["global"]["chi2"], max(loc["global"]["dof"], 1)))
    return out


def _min_p_combined(observations, E, loc, gp, m_obs: float, holm_bound: float) -> dict:
    """Westfall-Young min-p of the four adequacy tests over the null draws E (columns); m_obs:
    the smallest unadjusted p-value of the four on the residuals themselves."""
    from scipy import stats

    n_null = E.shape[1]
    p_chi = stats.chi2.sf(np.sum(E ** 2, axis=0), loc["global"]["dof"])
    p_win = np.ones(n_null)
    for g in loc["regions"]:  # the same statistics as ``locate`` and ``structure_test``, per draw
        p_win = np.minimum(p_win, stats.chi2.sf(np.sum(E[g.indices] ** 2, axis=0), max(g.dof, 1e-6)))
    a, b, _ = _locate.neighbour_pairs(observations)
    p_lag = stats.norm.sf(_locate.lag1_z(E, a, b)) if a.size else np.ones(n_null)
    Tn = np.asarray(gp["null_statistics"])
    p_gp = np.sum(Tn[None, :] >= Tn[:, None], axis=1) / n_null   # each draw against the others (and itself)
    m_null = np.min(np.vstack([p_chi, p_win, p_lag, p_gp]), axis=0)
    below = int(np.sum(m_null <= m_obs))
    p_wy = float((1 + below) / (n_null + 1))
    # beyond the draws' resolution (none as extreme) the Holm bound, which holds for any dependence
    p = min(p_wy, holm_bound) if below == 0 else p_wy
    return {"p": p, "p_min_p": p_wy, "p_holm_bound": holm_bound, "smallest_p": m_obs,
            "null_draws": n_null, "method": "smallest p of the four tests, calibrated on simulated null residuals "
            "(I - H) e (Westfall-Young min-p); the Holm bound beyond the draws' resolution"}


def diagnose(forward, *, alpha: float = 0.05, max_terms: int = 2, n_refit: int = 6, window: int = 6,
             fd_rel_step: float = 1e-2, set_cos: float = 0.9, cv_margin: float = 2.0, max_nfev: int = 200,
             n_null: int | None = None, verbose: bool = False) -> Diagnosis:
    from drape_fenicsx.diagnosis import design as _design
    from drape_fenicsx.diagnosis import inputs as _inputs
    from drape_fenicsx.diagnosis import noise as _noise

    t0 = time.perf_counter()
    say = print if verbose else (lambda *a: None)
    obs = list(forward.observations)
    noise_estimate = None
    if any(o.sigma is None for o in obs):
        noise_estimate = _noise.estimate(obs)
        obs = _noise.apply(obs, noise_estimate)
    model_error = getattr(forward, "model_error", None)
    noise_only = np.concatenate([o.sigma for o in obs])
    if model_error is not None:  # a known model-error floor (e.g. discretisation), added in quadrature
        k = 0
        for i, o in enumerate(obs):
            obs[i] = o.with_values(o.y, np.sqrt(o.sigma ** 2 + model_error[k:k + o.size] ** 2))
            k += o.size
    forward.observations = obs
    fit = np.concatenate([np.full(o.size, not o.held_out) for o in obs])
    obs_fit = [o for o in obs if not o.held_out]
    y_all = np.concatenate([o.y for o in obs])
    s_all = np.concatenate([o.sigma for o in obs])
    y_fit, s_fit = y_all[fit], s_all[fit]
    a_terms, a_adeq = 0.5 * alpha, 0.5 * alpha
    if n_null is None:  # null draws of the adequacy tests: resolution of p ~ 1e-3 where affordable
        n_null = 1000 if sum(o.size for o in obs_fit) <= 1500 else 200
    cv_blocks = _cv.blocks(obs_fit, window)

    # 2. baseline
    spec0 = _Spec(forward, [])
    base = _fit(spec0, obs_fit, fit, s_fit, None, max_nfev)
    f_base_all = spec0.predict(base.values)
    gp_conditions = [forward.conditions_of(o) for o in obs_fit]
    adq0 = adequacy(obs_fit, base.weighted_residuals, base.jacobian, alpha=a_adeq, window=window, n_null=n_null,
                    conditions=gp_conditions)
    loc = adq0["locate"]

    # 3.-5. mechanisms, stepwise
    chosen, chosen_mechs, current, cur_spec = [], [], base, spec0
    cur_cv = _cv.cv_score(base.weighted_residuals, base.jacobian, cv_blocks)
    rounds, all_refits, sets, findings, rejected = [], [], [], [], []
    scores_first = None
    consent = set(getattr(forward, "consent", ()) or ())
    remaining = [c for c in forward.candidates if not c.consent or c.consent in consent]
    withheld = [c for c in forward.candidates if c.consent and c.consent not in consent]
    for rnd in range(1, max_terms + 1):
        r, Jth = current.weighted_residuals, current.jacobian
        f0 = cur_spec.predict(current.values)[fit]
        scores = []
        for c in remaining:
            s = _score(c, cur_spec, current, fit, f0, s_fit, r, Jth, fd_rel_step)
            if s.identifiable and not s.admissible_sign and not c.flexible:
                s = _screen_by_refit(c, s, cur_spec, current, chosen, obs_fit, fit, f0, s_fit, max_nfev, forward)
            scores.append(s)
        for s, c in zip(scores, remaining):
            s.reason = _rank.reason(c, s, obs_fit, fit)
        by_mech: dict = {}
        for s, c in zip(scores, remaining):
            by_mech.setdefault(c.mechanism or c.key, []).append((s, c))
        mech_rows = []
        for mk, members in by_mech.items():
            testable = [(s, c) for s, c in members if s.identifiable]
            if not testable:
                mech_rows.append({"mechanism": mk, "p": 1.0, "testable": False, "members": members})
                continue
            pm = min(1.0, min(s.p for s, _ in testable) * len(testable))
            mech_rows.append({"mechanism": mk, "p": pm, "testable": True, "members": members})
        m_test = max(1, sum(1 for m in mech_rows if m["testable"]))
        for m in mech_rows:
            m["p_adjusted"] = min(1.0, m["p"] * m_test) if m["testable"] else 1.0
            for s, _ in m["members"]:
                s.p_adjusted = min(1.0, s.p * len(m["members"]) * m_test) if s.identifiable else 1.0
        mech_rows.sort(key=lambda m: m["p_adjusted"])
        scores.sort(key=lambda s: (s.p_adjusted, -s.statistic))
        if scores_first is None:
            scores_first = scores
        sig = [m for m in mech_rows if m["p_adjusted"] < a_terms]
        say(f"round {rnd}: significant mechanisms " + ", ".join(f"{m['mechanism']} ({m['p_adjusted']:.2g})" for m in sig))
        reps = []
        for m in sig[:n_refit]:
            rep = _represent(m, cur_spec, current, chosen, obs_fit, fit, s_fit, max_nfev, cv_blocks, forward)
            all_refits += m["refits"]
            if rep is not None:
                reps.append((m, rep))
            else:
                rejected.append({"mechanism": m["mechanism"], "round": rnd,
                                 "reason": "every refit has parameters at a bound or uncertain: not reported as found",
                                 "flags": [f for rf in m["refits"] for f in rf.flags]})
        rd = {"round": rnd, "cv_current": cur_cv,
              "mechanisms": [{"mechanism": m["mechanism"], "title": _mtitle(m["mechanism"]), "p_bonferroni": m["p_adjusted"],
                              "terms": [s.key for s, _ in m["members"]]} for m in mech_rows],
              "scores": [dict(s.to_dict(), reason=s.reason) for s in scores],
              "refits": [{"mechanism": m["mechanism"], "term": rf.key, "chi2": rf.result.chi2, "bic": rf.bic,
                          "cv": rf.cv, "LR": rf.lr, "LR_dof": rf.lr_dof, "LR_p": rf.lr_p, "flags": rf.flags,
                          "representative": rf is rep} for m, rep in reps for rf in m["refits"]]}
        rounds.append(rd)
        # the gate: the mechanism's best cross-validated error over its forms (a many-coefficient
        # flexible term can predict an unseen recording worse than a law of the same mechanism)
        good = [(m, rep) for m, rep in reps if _mechanism_cv(m) < cur_cv - cv_margin]
        if not good:
            if reps:
                rd["stop"] = "no significant mechanism lowers the cross-validated prediction error by more than " \
                             f"{cv_margin:g} (a compensating term)"
            break
        good.sort(key=lambda t: t[1].bic)
        wm, wrep = good[0]
        # 4. sets: mechanisms the data cannot tell apart from the winner
        members = []
        for m, rep in reps:
            if m is wm:
                continue
            cosv = _cos(wrep.signature, rep.signature)
            if cosv > set_cos:
                members.append({"mechanism": m["mechanism"], "title": _mtitle(m["mechanism"]), "cosine": cosv,
                                "term": rep.key, "delta_cv": rep.cv - wrep.cv,
                                "delta_bic": rep.bic - wrep.bic})
        # 5. the law within the winning mechanism
        law = _choose_law(wm, wrep, forward, alpha)
        if law["term"] is None:
            rejected.append({"mechanism": wm["mechanism"], "reason": law["reason"]})
            rd["stop"] = f"{wm['mechanism']}: {law['reason']}"
            break
        if (~fit).any() and law["term"] is not None and not forward.candidate(law["term"]).flexible \
                and law.get("flexible") is not None:
            _held_out_law_check(law, wm, forward, obs, fit, y_all, s_all, a_adeq)
        term_rep = law["refit"]
        kind = MECHANISMS[wm["mechanism"]].kind if wm["mechanism"] in MECHANISMS else "physics"
        if kind == "physics" and forward.candidate(law["term"]).decoy:
            kind = "artefact"  # a decoy law of a physical mechanism (drag of the rig for the speed dependence)
        finding = {"round": rnd, "mechanism": wm["mechanism"], "title": _mtitle(wm["mechanism"]), "kind": kind,
                   "term": law["term"], "term_title": forward.candidate(law["term"]).title,
                   "flexible": forward.candidate(law["term"]).flexible, "law": law, "set": members,
                   "p_bonferroni": wm["p_adjusted"], "cv_before": cur_cv, "cv_after": min(term_rep.cv, _mechanism_cv(wm))}
        if members:
            finding["separating_experiment"] = _design.separating_experiment(
                forward, cur_spec, current, wrep, [rep for m, rep in reps if m["mechanism"] in
                                                   {x["mechanism"] for x in members}], fit, set_cos)
            sets.append({"winner": wm["mechanism"], "members": members,
                         "experiment": finding["separating_experiment"]})
        findings.append(finding)
        chosen.append(law["term"])
        chosen_mechs.append(wm["mechanism"])
        remaining = [c for c in remaining if (c.mechanism or c.key) != wm["mechanism"]]
        current, cur_spec = term_rep.result, term_rep.spec
        cur_cv = min(term_rep.cv, _mechanism_cv(wm))
        say(f"round {rnd}: chose {wm['mechanism']} as {law['term']} (CV {finding['cv_before']:.1f} -> {cur_cv:.1f})")

    # a term chosen in an early round can lose its identity when a later one takes over its effect
    # (a force offset absorbed by crossover friction): in the joint refit its parameters sit at a
    # bound or are uncertain; it is then not reported as found and the model is refitted without it
    current, cur_spec = _drop_unidentified(findings, chosen, chosen_mechs, rejected, current, cur_spec,
                                           forward, obs_fit, fit, s_fit, max_nfev, say)

    # 6. adequacy of the final model
    f_final_all = cur_spec.predict(current.values)
    adq = adequacy(obs_fit, current.weighted_residuals, current.jacobian, alpha=a_adeq, window=window,
                   n_null=n_null, seed=1, combine="min-p", conditions=gp_conditions) if chosen else adq0
    out = ~fit
    imp = _improve.compare(y_fit, s_fit, f_base_all[fit], f_final_all[fit], len(spec0.parameters),
                           len(cur_spec.parameters), y_all[out], s_all[out], f_base_all[out], f_final_all[out])
    # 7. the held-out recordings judge
    held = _held_out(obs, fit, y_all, s_all, f_base_all, f_final_all, a_adeq,
                     _heldout_jacobian(spec0, base, fit, s_all), _heldout_jacobian(cur_spec, current, fit, s_all),
                     base.covariance, current.covariance)
    worse_held_out = bool(chosen and held and held["worse_after"])
    # 8. stated inputs
    try:
        stated = _inputs.report(forward, lambda fw, p: cur_spec.predict(p, forward=fw), current.values, fit, s_fit,
                                current.jacobian, [p.name for p in cur_spec.parameters])
    except Exception as err:  # a model that cannot be rebuilt with other inputs: say so, do not fail
        stated = [{"input": "-", "sentence": f"identifiability of the stated inputs not evaluated ({err})"}]
    verdict = _verdict(forward, findings, rejected, adq0, adq, held, worse_held_out, chosen)
    if withheld and verdict["level"] in ("unexplained", "partly"):
        verdict["message"] += "; not tried, as they contradict a declared test condition: " + ", ".join(
            f"{c.title} (allow it with [diagnosis] consent = [\"{c.consent}\"])" for c in withheld)
    verdict.update({
        "forward_model": forward.name,
        "chosen_terms": [] if worse_held_out else chosen,
        "refit_terms": chosen,
        "chosen_mechanisms": [] if worse_held_out else chosen_mechs,
        "findings": findings, "rejected": rejected, "sets": sets,
        "withheld_without_consent": [{"term": c.key, "title": c.title, "consent": c.consent} for c in withheld],
        "confounded": [{"winner": s["winner"], "confounded_with": s["members"]} for s in sets],
        "alpha": alpha,
        "decision_rule": "mechanisms: score tests (smallest p of a mechanism's terms x their number), Bonferroni over "
                         "mechanisms at alpha/2; a term is added only if it lowers the block cross-validated error by "
                         f"> {cv_margin:g}; sets: fitted signatures with cosine > {set_cos:g}; law: likelihood ratio "
                         "against the shape-flexible term; adequacy: chi-square, located windows, lag-1 structure and "
                         "GP discrepancy at alpha/2, Holm for the baseline, min-p on simulated null residuals for the "
                         "refit; held-out recordings judge the refit",
        "noise": {"estimated": noise_estimate is not None, "estimate": noise_estimate,
                  "note": "recordings without a noise level: estimated without a model (differences to the line "
                          "through the neighbours); p-values approximate" if noise_estimate else "as stated"},
        "baseline": base.to_dict(), "final": current.to_dict(),
        "final_parameter_names": [p.name for p in cur_spec.parameters],
        "located": {"global": loc["global"], "test": loc["test"], "flagged": [g.to_dict() for g in loc["flagged"]],
                    "n_regions_tested": len(loc["regions"])},
        "adequacy_baseline": _adq_summary(adq0), "adequacy_final": _adq_summary(adq),
        "discrepancy": _gp_summary(adq["gp"], obs_fit, adq["gp_inputs"]),
        "held_out": held, "stated_inputs": stated,
        "ranking": [dict(s.to_dict(), title=forward.candidate(s.key).title, decoy=forward.candidate(s.key).decoy,
                         mechanism=forward.candidate(s.key).mechanism, flexible=forward.candidate(s.key).flexible,
                         reason=s.reason) for s in (scores_first or [])],
        "rounds": rounds, "improvement": imp,
        "candidates": [c.describe() for c in forward.candidates],
        "wall_time_s": time.perf_counter() - t0,
        "model_error_floor": None if model_error is None else {
            "method": getattr(forward, "model_error_method", "given by the forward model"),
            "rms": float(np.sqrt(np.mean(model_error ** 2))),
            "rms_over_noise_vs_measurement_noise_only":
                _improve.rms((f_final_all - y_all)[fit]) / _improve.rms(noise_only[fit])},
    })
    preds = {"before": f_base_all, "after": f_final_all}
    return Diagnosis(verdict, base, current, loc, scores_first or [], all_refits, imp, preds, obs, fit,
                     adq["gp"], adq["locate"])


# ----------------------------------------------------------------------------- steps
def _mtitle(key):
    return MECHANISMS[key].title if key in MECHANISMS else key


def _cos(a, b) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(abs(a @ b) / (na * nb)) if na > 0 and nb > 0 else 0.0


def _score(c, cur_spec, current, fit, f0, s_fit, r, Jth, fd_rel_step):
    """Score test of one candidate (max over its nuisance grid, Bonferroni over the grid)."""
    grid = list(c.grid) if (c.grid and c.nuisance) else [None]
    best = None
    for gval in grid:
        nz = c.nuisance_values.copy()
        if gval is not None:
            nz[0] = gval

        def fc(phi, nz=nz):
            return cur_spec.predict(current.values, {c.key: np.concatenate([phi, nz])})[fit]

        steps = np.array([fd_rel_step * p.scale for p in c.parameters])
        Jc = finite_difference_jacobian(fc, c.null, steps, np.array([p.lower for p in c.parameters]),
                                        np.array([p.upper for p in c.parameters]), f0=f0) / s_fit[:, None]
        sides = [(+1 if p.initial == p.lower else -1) if p.initial in (p.lower, p.upper) else None
                 for p in c.parameters]
        s = _rank.score_test(r, Jth, Jc, one_sided=sides, key=c.key)
        s.nuisance_at = nz
        if best is None or s.statistic > best.statistic:
            best = s
    if len(grid) > 1:
        best.p = min(1.0, best.p * len(grid))
        best.note = (best.note + "; " if best.note else "") + (
            f"max over {len(grid)} trial values of {c.nuisance[0].name} (best {best.nuisance_at[0]:g}), p x {len(grid)}")
    return best


def _screen_by_refit(c, score, cur_spec, current, chosen, obs_fit, fit, f0, s_fit, max_nfev, forward):
    """A one-sided term whose local score asks for the inadmissible sign, tested by a refit.

    The score test is local: a term may lower the misfit only once the other parameters move
    with it (a clamp slip lets the shear law stiffen where, without the slip, the ideal
    kinematics' force would run away near locking), and its score at the null value then
    points the wrong way. Such a term is refitted from one typical step inside its admissible
    side; the likelihood ratio of that refit (chi-bar-square for one one-sided parameter without
    nuisance parameters, chi-square with the nuisance parameters counted otherwise,
    conservative) replaces the score's p = 1 when it is smaller. Only library laws are screened
    (a spline's refit costs up to seconds, and a mechanism found by its law is refitted with
    its flexible term as well)."""
    nz = getattr(score, "nuisance_at", c.nuisance_values)
    start = np.array([p.initial + (p.scale if p.initial == p.lower else -p.scale if p.initial == p.upper else 0.0)
                      for p in c.parameters])
    start = np.clip(start, [p.lower for p in c.parameters], [p.upper for p in c.parameters])
    spec = _Spec(forward, chosen + [c.key])
    try:
        res = _fit(spec, obs_fit, fit, s_fit, np.concatenate([current.values, start, nz]), max_nfev)
    except Exception:  # a refit that fails leaves the score as it was
        return score
    if not np.isfinite(res.chi2):
        return score
    # the nuisance parameters were free in the refit: they count, as in ``_refit_term``
    lr, p = _rank.likelihood_ratio(current.chi2, res.chi2, c.q + len(c.nuisance),
                                   boundary=c.q == 1 and not c.nuisance and c.one_sided[0])
    if lr <= 0.0 or p >= score.p:
        return score
    k = len(current.values)
    score.p = p
    score.statistic = lr
    score.admissible_sign = True
    score.step_estimate = np.asarray(res.values[k:k + c.q], float) - c.null
    score.nuisance_at = np.asarray(res.values[k + c.q:], float) if c.nuisance else nz
    score.explained = (spec.predict(res.values)[fit] - f0) / s_fit
    score.note = (score.note + "; " if score.note else "") + (
        f"the local score asks for the inadmissible sign; a refit with the other parameters free lowers chi2 by "
        f"{lr:.4g} (likelihood ratio replaces the score test)")
    return score


def _refit_term(key, score, cur_spec, current, chosen, obs_fit, fit, s_fit, max_nfev, cv_blocks, forward):
    c = forward.candidate(key)
    spec = _Spec(forward, chosen + [key])
    nz = getattr(score, "nuisance_at", c.nuisance_values) if score is not None else c.nuisance_values
    x0 = np.concatenate([current.values, c.null, nz])
    if score is not None and score.step_estimate is not None and score.identifiable:
        lo = np.array([p.lower for p in c.parameters])
        hi = np.array([p.upper for p in c.parameters])
        x0[len(current.values): len(current.values) + c.q] = np.clip(c.null + score.step_estimate, lo, hi)
    try:
        res = _fit(spec, obs_fit, fit, s_fit, x0, max_nfev)
    except Exception:  # a refit that fails is reported by its absence, not fatal
        res = None
    # the current model is the term at its null value: a refit worse than it is an optimiser
    # failure (e.g. a score-test step along a direction collinear with the baseline), so it is
    # restarted from the null value and the better of the two kept
    if res is None or not np.isfinite(res.chi2) or res.chi2 > current.chi2 + 1e-6 * max(current.chi2, 1.0):
        x_null = np.concatenate([current.values, c.null, nz])
        try:
            res2 = _fit(spec, obs_fit, fit, s_fit, x_null, max_nfev)
        except Exception:
            res2 = None
        if res2 is not None and (res is None or not np.isfinite(res.chi2) or res2.chi2 < res.chi2):
            res = res2
    if res is None:
        return None
    dof = c.q + len(c.nuisance)
    lr, p_lr = _rank.likelihood_ratio(current.chi2, res.chi2, dof, boundary=c.q == 1 and not c.nuisance and
                                      c.one_sided[0])
    f_new = spec.predict(res.values)[fit]
    f_cur = cur_spec.predict(current.values)[fit]
    sig = _rank.project_off(current.jacobian, ((f_new - f_cur) / s_fit)[:, None])[:, 0]
    cv = _cv.cv_score(res.weighted_residuals, res.jacobian, cv_blocks)
    return _Refit(key, spec, res, cv, sig, lr, dof, p_lr, _parameter_flags(c, res, [p.name for p in spec.parameters]))


def _drop_unidentified(findings, chosen, chosen_mechs, rejected, current, cur_spec, forward, obs_fit, fit, s_fit,
                       max_nfev, say):
    """Remove (one at a time, refitting after each) the chosen terms whose parameters in the joint
    refit of all chosen terms are at a bound or uncertain; returns the final (result, spec)."""
    while chosen:
        names = [p.name for p in cur_spec.parameters]
        weak = [(i, flags) for i, f in enumerate(findings)
                if (flags := _parameter_flags(forward.candidate(f["term"]), current, names))]
        if not weak:
            break
        i, flags = weak[0]
        f = findings.pop(i)
        chosen.pop(i)
        chosen_mechs.pop(i)
        rejected.append({"mechanism": f["mechanism"], "round": f["round"], "term": f["term"], "flags": flags,
                         "reason": "in the joint refit with the later terms its parameters are at a bound or "
                                   "uncertain: not reported as found"})
        say(f"dropped {f['term']}: " + "; ".join(flags))
        values = dict(zip(names, current.values))
        cur_spec = _Spec(forward, chosen)
        x0 = np.array([values.get(p.name, p.initial) for p in cur_spec.parameters], float)
        current = _fit(cur_spec, obs_fit, fit, s_fit, x0, max_nfev)
    return current, cur_spec


def _represent(m, cur_spec, current, chosen, obs_fit, fit, s_fit, max_nfev, cv_blocks, forward):
    """Refits of a mechanism's terms (its flexible term and every library law); the representative
    is the lowest-BIC refit without flagged parameters (``m["refits"]`` keeps them all). A flexible
    term spans only the shapes of its own spline (a clamp slip in the line load cannot take the
    form of a zone-boundary bending energy), so a law of the same mechanism that fits better
    stands for the mechanism; which law is reported is decided afterwards (``_choose_law``)."""
    refits = []
    for s, c in m["members"]:
        if not s.identifiable:
            continue
        rf = _refit_term(c.key, s, cur_spec, current, chosen, obs_fit, fit, s_fit, max_nfev, cv_blocks, forward)
        if rf is not None:
            refits.append(rf)
    m["refits"] = refits
    ok = [rf for rf in refits if not rf.flags]   # a flexible term is never flagged (judged as a whole)
    return min(ok, key=lambda rf: rf.bic) if ok else None


def _mechanism_cv(m) -> float:
    """The lowest cross-validated error of a mechanism's refits without flagged parameters."""
    cvs = [rf.cv for rf in m["refits"] if not rf.flags and np.isfinite(rf.cv)]
    return min(cvs) if cvs else math.inf


def _choose_law(m, rep, forward, alpha):
    """The mechanism's library laws against its flexible term: what is reported as found."""
    from scipy import stats

    flexes = [rf for rf in m["refits"] if forward.candidate(rf.key).flexible]
    flex = min(flexes, key=lambda rf: rf.bic) if flexes else None
    forms = [rf for rf in m["refits"] if not forward.candidate(rf.key).flexible]
    rows = []
    for rf in forms:
        row = {"term": rf.key, "title": forward.candidate(rf.key).title, "chi2": rf.result.chi2, "bic": rf.bic,
               "cv": rf.cv, "flags": rf.flags}
        if flex is not None:
            q_extra = max(len(flex.spec.parameters) - len(rf.spec.parameters), 1)
            lr = max(rf.result.chi2 - flex.result.chi2, 0.0)
            row["vs_flexible"] = {"LR": lr, "dof": q_extra, "p": float(stats.chi2.sf(lr, q_extra))}
        rows.append(row)
    rows.sort(key=lambda r: r["bic"])
    ok = [r for r in rows if not r["flags"]]
    best = ok[0] if ok else None
    out = {"forms": rows, "flexible": None if flex is None else {"term": flex.key, "chi2": flex.result.chi2,
                                                                 "bic": flex.bic, "cv": flex.cv}}
    if best is not None and (flex is None or best["vs_flexible"]["p"] >= alpha):
        out.update(term=best["term"], refit=next(f for f in forms if f.key == best["term"]),
                   library_form_adequate=True,
                   reason="library law as good as the shape-flexible term" if flex is not None else "best law")
        out["equally_compatible_laws"] = [r["term"] for r in ok[1:]
                                          if (flex is None or r["vs_flexible"]["p"] >= alpha)
                                          and r["bic"] - best["bic"] < 6.0]
        return out
    if flex is not None:
        why = ("no library law of this mechanism fits as well as the shape-flexible term" if rows else
               "the mechanism has no library law")
        if rows and not ok:
            why = "every library law of this mechanism has parameters at a bound or uncertain"
        out.update(term=flex.key, refit=flex, library_form_adequate=False, reason=why, equally_compatible_laws=[])
        return out
    out.update(term=None, refit=None, library_form_adequate=False,
               reason="the only laws of this mechanism have parameters at a bound or uncertain: not reported as found")
    return out


def _held_out_law_check(law, m, forward, obs, fit, y_all, s_all, alpha):
    """The held-out recordings choose between the library law and the flexible term: a law that
    predicts them worse than the flexible term beyond their noise (``_worse_test``, one-sided at
    ``alpha``) is not kept (the flexible term is)."""
    flex = next(rf for rf in m["refits"] if rf.key == law["flexible"]["term"])
    out = ~fit

    def errors(rf):
        return (rf.spec.predict(rf.result.values)[out] - y_all[out]) / s_all[out]

    r_law, r_flex = errors(law["refit"]), errors(flex)
    c_law, c_flex = float(r_law @ r_law), float(r_flex @ r_flex)
    z, p = _worse_test(r_law, r_flex)
    law["held_out_check"] = {"law": law["term"], "chi2_law": c_law, "flexible": flex.key, "chi2_flexible": c_flex,
                             "z_law_worse": z}
    if p < alpha:
        law.update(term=flex.key, refit=flex, library_form_adequate=False, equally_compatible_laws=[],
                   reason=f"the library law {law['term']} predicts the held-out recordings worse than the "
                          f"shape-flexible term beyond their noise (chi2 {c_law:.1f} vs {c_flex:.1f}, z = {z:.2g})")


def _worse_test(r_new, r_ref) -> tuple[float, float]:
    """(z, one-sided p) of "the prediction with normalised errors r_new is worse than the one with
    r_ref" beyond the noise of the held-out points: z = (|r_new|^2 - |r_ref|^2) / (2 |r_new - r_ref|)
    (``_held_out``)."""
    from scipy import stats

    sd = 2.0 * float(np.linalg.norm(r_new - r_ref))
    z = float(r_new @ r_new - r_ref @ r_ref) / sd if sd > 0 else 0.0
    return z, float(stats.norm.sf(z))


def _held_out_chi2(r, G, C):
    """r^T (I + G C G^T)^-1 r: held-out residuals against noise plus the fitted parameters' uncertainty."""
    S = np.eye(r.size)
    if G is not None and C is not None and np.all(np.isfinite(C)):
        S = S + G @ C @ G.T
    return float(r @ np.linalg.solve(S, r))


def _held_out(obs, fit, y, s, f0, f1, alpha, jac0=None, jac1=None, cov0=None, cov1=None):
    """The held-out recordings before and after the refit.

    chi2 = r^T (I + G C G^T)^-1 r with r the normalised prediction errors, G their weighted
    sensitivities to the fitted parameters and C the parameters' covariance: a prediction is
    judged against the noise and the uncertainty of the fit it comes from (chi2(m) if right).

    *Worse* means worse beyond the noise of the held-out points: with b0, b1 the true
    normalised errors of the two predictions and e the noise, the error sums differ by
    e1 - e0 = |b1|^2 - |b0|^2 - 2 e . delta, delta = (f1 - f0) / sigma known from the two fits,
    so its noise sd is 2 |delta|; the refit is worse when z = (e1 - e0) / (2 |delta|) exceeds
    the one-sided normal quantile at ``alpha`` (a test of |b1| <= |b0|, given the two fits).
    """
    from scipy import stats

    out = ~fit
    if not out.any():
        return None
    r0 = (f0[out] - y[out]) / s[out]
    r1 = (f1[out] - y[out]) / s[out]
    c0 = _held_out_chi2(r0, jac0, cov0)
    c1 = _held_out_chi2(r1, jac1, cov1)
    e0, e1 = float(r0 @ r0), float(r1 @ r1)
    z, p_worse = _worse_test(r1, r0)
    m = int(out.sum())
    p_after = float(stats.chi2.sf(c1, m))
    names = [o.name for o in obs if o.held_out]
    return {"recordings": names, "points": m, "chi2_before": c0, "chi2_after": c1,
            "error_chi2_before": e0, "error_chi2_after": e1,
            "p_before": float(stats.chi2.sf(c0, m)), "p_after": p_after,
            "rms_before": _improve.rms(f0[out] - y[out]), "rms_after": _improve.rms(f1[out] - y[out]),
            "test": "misfit: r^T (I + G C G^T)^-1 r against chi2(points) (noise and parameter uncertainty); "
                    "worse: the prediction error sum r^T r grows by more than its noise explains, "
                    "z = (e1 - e0) / (2 |delta|), delta the change of the normalised prediction, one-sided at alpha",
            "worse_z": z, "worse_p": p_worse, "worse_after": bool(p_worse < alpha),
            "misfit_after": bool(p_after < alpha)}


def _heldout_jacobian(spec, result, fit, s_all, fd_rel_step=1e-4):
    """Weighted sensitivities of the held-out predictions to the fitted parameters (or None)."""
    out = ~fit
    if not out.any():
        return None
    steps = np.array([fd_rel_step * max(p.scale, 1e-12) for p in spec.parameters])
    J = finite_difference_jacobian(lambda q: spec.predict(q)[out], result.values, steps,
                                   np.array([p.lower for p in spec.parameters]),
                                   np.array([p.upper for p in spec.parameters]))
    return J / s_all[out][:, None]


def _adq_summary(a) -> dict:
    return {"adequate": a["adequate"], "tests": a["tests"], "combined": a["combined"], "where": a["where"][:6],
            "lag1": {k: v for k, v in a["lag1"].items() if k != "per_observation"}}


def _gp_summary(gp, observations, names) -> dict:
    out = {k: gp[k] for k in ("statistic", "p", "amplitude_sd", "length_scale", "significant", "method", "null_draws")}
    out["inputs"] = [names[j] for j in gp.get("input_columns", range(len(names)))]
    out["all_inputs"] = names
    out["follows"] = _gp.follows(gp)
    out["regions"] = _gp.regions(observations, gp) if gp["significant"] else []
    return out


def _verdict(forward, findings, rejected, adq0, adq, held, worse_held_out, chosen) -> dict:
    def describe(f):
        s = f["title"]
        law = f["law"]
        if f["flexible"]:
            s += " (no library law fits its shape: modelled by a flexible law)"
        else:
            s += f" (law: {f['term_title']}"
            if law.get("equally_compatible_laws"):
                s += "; equally compatible: " + ", ".join(forward.candidate(k).title for k in law["equally_compatible_laws"])
            s += ")"
        if f["kind"] == "artefact":
            s += " [decoy: a test artefact, not material physics]"
        elif f["kind"] == "input":
            s += " [a stated input is wrong]"
        if f["set"]:
            s += "; cannot be told apart from " + ", ".join(x["title"] for x in f["set"])
            exp = f.get("separating_experiment") or {}
            if exp.get("best"):
                s += f" - {exp['best']['description']} would separate them"
        return s

    held_note = ""
    if held and worse_held_out:
        held_note = (f"; the refit worsens the held-out recordings (prediction error chi2 {held['error_chi2_before']:.1f}"
                     f" -> {held['error_chi2_after']:.1f} on {held['points']} points, RMS {held['rms_before']:.3g} -> "
                     f"{held['rms_after']:.3g}): not an improvement")
    elif held and held["misfit_after"]:
        held_note = (f"; the held-out recordings are still mispredicted (chi2 {held['chi2_after']:.1f} on "
                     f"{held['points']} points)")
    base_bad = not adq0["adequate"]
    if not findings:
        if base_bad or (held and held["misfit_after"]):
            level = "unexplained"
            where = _where(adq0["where"]) or (f"the held-out recordings {', '.join(held['recordings'])}" if held else "")
            msg = f"unexplained discrepancy located at {where}: no candidate explains it"
            if adq0["gp"]["significant"]:
                along = _gp.follows(adq0["gp"])
                msg += f" (unknown physics of this shape: see the discrepancy figure{'; ' + along if along else ''})"
            if rejected:
                msg += "; " + "; ".join(f"{_mtitle(r['mechanism'])}: {r['reason']}" for r in rejected)
        else:
            level, msg = "none", "no discrepancy: the residuals are consistent with the noise level"
        return {"level": level, "message": msg + held_note, "missing_physics_detected": False}
    found = "; ".join(describe(f) for f in findings)
    if worse_held_out:
        return {"level": "unexplained", "missing_physics_detected": False,
                "message": f"unexplained discrepancy: the candidate {found} improves the fit{held_note}"}
    # a mechanism whose library laws do not fit its shape is located and named, but the physics
    # behind it is not in the library: that is not a full explanation
    beyond = [f for f in findings if f["flexible"] and f["law"].get("forms")]
    beyond_note = ("; not fully explained: the library has no law of that shape for "
                   + ", ".join(f["title"] for f in beyond)) if beyond else ""
    if adq["adequate"] and not (held and held["misfit_after"]):
        if beyond:
            return {"level": "partly", "missing_physics_detected": True,
                    "message": f"partly explained: {found}{beyond_note}{held_note}"}
        return {"level": "explained", "missing_physics_detected": True, "message": f"explained: {found}{held_note}"}
    where = _where(adq["where"]) or (f"the held-out recordings {', '.join(held['recordings'])}" if held else "")
    return {"level": "partly", "missing_physics_detected": True,
            "message": f"partly explained: {found}; a remaining misfit located at {where}{beyond_note}{held_note}"}
