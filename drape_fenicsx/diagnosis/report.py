"""Diagnosis report: Markdown and HTML (same content), matplotlib figures, and the JSON verdict.

``write_report(diagnosis, directory)`` writes

* ``verdict.json``: the machine-readable verdict (level, message, findings with mechanism, law,
  sets and separating experiment, located regions, ranked candidates, refits, adequacy tests,
  GP discrepancy, held-out judgement, stated inputs, parameters with uncertainties);
* ``report.md`` and ``report.html``: the steps in words and tables (the HTML has real tables
  and the figures inline);
* ``fig_fit.png`` (recordings, baseline and final model, held-out marked),
  ``fig_residuals.png`` (normalised residuals with flagged windows shaded),
  ``fig_ranking.png`` (-log10 p per mechanism; test artefacts hatched),
  ``fig_discrepancy.png`` (final residuals with the GP discrepancy mean and 2 sd band: the shape
  of what no candidate explains), ``fig_order.png`` (when every curve states its measurement
  order: the recordings relative to the baseline against it, with the final model's drift),
  ``fig_map.png`` (residual map of field recordings).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from drape_fenicsx import jsonio


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _slices(obs):
    starts = np.cumsum([0] + [o.size for o in obs])
    return {o.name: slice(a, b) for o, a, b in zip(obs, starts[:-1], starts[1:])}


def _fig_fit(d, out, plt):
    curves = [o for o in d.observations if o.kind == "curve"]
    if not curves:
        return None
    sl = _slices(d.observations)
    n = len(curves)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False)
    for ax, o in zip(axs.flat, curves):
        ax.errorbar(o.x, o.y, yerr=o.sigma, fmt="o", ms=3, color="k", label="recorded", lw=0.8)
        ax.plot(o.x, d.predictions["before"][sl[o.name]], "-", color="tab:red", label="baseline")
        ax.plot(o.x, d.predictions["after"][sl[o.name]], "--", color="tab:blue", label="final model")
        ax.set_title(o.name + (" [held out]" if o.held_out else ""), fontsize=8)
        ax.set_xlabel(o.x_label, fontsize=8)
        ax.set_ylabel(o.y_label, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axs.flat)[n:]:
        ax.axis("off")
    axs.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_fit.png", dpi=110)
    plt.close(fig)
    return "fig_fit.png"


def _fig_residuals(d, out, plt, r, regions, name, title):
    fit_obs = [o for o in d.observations if not o.held_out]
    starts = np.cumsum([0] + [o.size for o in fit_obs])
    fig, axs = plt.subplots(len(fit_obs), 1, figsize=(7, 1.6 * len(fit_obs) + 0.6), squeeze=False)
    for ax, o, a, b in zip(axs[:, 0], fit_obs, starts[:-1], starts[1:]):
        ax.axhline(0, color="0.6", lw=0.6)
        ax.fill_between(o.x, -2, 2, color="0.9")
        ax.plot(o.x, r[a:b], "o-", ms=2.5, lw=0.7)
        for g in regions:
            if g.observation == o.name and o.kind == "curve":
                ax.axvspan(g.x_range[0], g.x_range[1], color="tab:red", alpha=0.2)
            elif g.observation == o.name:
                ax.plot(o.x[g.indices - a], r[g.indices], "o", ms=4, color="tab:red")
        ax.set_ylabel("r/sigma", fontsize=7)
        ax.set_title(o.name, fontsize=8)
        ax.tick_params(labelsize=7)
    axs[-1, 0].set_xlabel("abscissa (curves) / point index (fields)", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _fig_ranking(d, out, plt):
    rounds = d.verdict["rounds"]
    if not rounds or not rounds[0]["mechanisms"]:
        return None
    rows = rounds[0]["mechanisms"]
    kinds = {c["mechanism"]: c["kind"] for c in d.verdict["candidates"]}
    fig, ax = plt.subplots(figsize=(7, 0.35 * len(rows) + 1))
    vals = [-math.log10(max(m["p_bonferroni"], 1e-300)) for m in rows][::-1]
    bars = ax.barh([m["title"] for m in rows][::-1], vals,
                   color=["tab:gray" if kinds.get(m["mechanism"]) == "artefact" else "tab:blue" for m in rows][::-1])
    for b, m in zip(bars, rows[::-1]):
        if kinds.get(m["mechanism"]) == "artefact":
            b.set_hatch("//")
    ax.axvline(-math.log10(0.5 * d.verdict["alpha"]), color="tab:red", lw=1,
               label=f"alpha/2 = {0.5 * d.verdict['alpha']:g}")
    ax.set_xlabel("-log10 p (mechanism score test, Bonferroni); hatched: test artefacts")
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_ranking.png", dpi=110)
    plt.close(fig)
    return "fig_ranking.png"


def _fig_discrepancy(d, out, plt):
    gp = d.discrepancy
    if gp is None:
        return None
    fit_obs = [o for o in d.observations if not o.held_out and o.kind == "curve"]
    if not fit_obs:
        return None
    allfit = [o for o in d.observations if not o.held_out]
    sl = _slices(allfit)
    r = d.final.weighted_residuals
    along = _single_input(gp)
    n = len(fit_obs) + (along is not None)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.6 * rows), squeeze=False)
    if along is not None:  # a discrepancy that follows one input alone, drawn against it over all points
        name, u = along
        ax, k = axs.flat[len(fit_obs)], np.argsort(u, kind="stable")
        ax.plot(u, -r, "o", ms=3, color="k")
        ax.plot(u[k], -gp["mean"][k], "-", color="tab:purple")
        ax.fill_between(u[k], -gp["mean"][k] - 2 * gp["sd"][k], -gp["mean"][k] + 2 * gp["sd"][k],
                        color="tab:purple", alpha=0.2)
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_title(f"all recordings against {name}", fontsize=8)
        ax.set_xlabel(name, fontsize=8)
        ax.set_ylabel("data - model [noise sd]", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax, o in zip(axs.flat, fit_obs):
        s = sl[o.name]
        sig = o.sigma
        ax.plot(o.x, -r[s] * sig, "o", ms=3, color="k", label="data - final model")
        m, sd = -gp["mean"][s] * sig, gp["sd"][s] * sig
        ax.plot(o.x, m, "-", color="tab:purple", label="discrepancy (GP mean)")
        ax.fill_between(o.x, m - 2 * sd, m + 2 * sd, color="tab:purple", alpha=0.2, label="2 sd")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_title(o.name, fontsize=8)
        ax.set_xlabel(o.x_label, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axs.flat)[n:]:
        ax.axis("off")
    axs.flat[0].legend(fontsize=6)
    fig.suptitle(f"what no candidate explains (GP p = {gp['p']:.3g}, amplitude {gp['amplitude_sd']:.2g} noise sd)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig_discrepancy.png", dpi=110)
    plt.close(fig)
    return "fig_discrepancy.png"


def _single_input(gp):
    """(name, value per point) of the one input a significant discrepancy follows, unless it is
    the abscissa (already the x axis of every panel) or a field coordinate; else None."""
    from drape_fenicsx.diagnosis import discrepancy as _gp

    name = _gp.single_input(gp)
    if name is None or name in ("abscissa", "x_mm", "y_mm", "z_mm"):
        return None
    return name, np.asarray(gp["input_values"])[:, gp["input_columns"][0]]


def _fig_order(d, out, plt):
    """Every curve point against its measurement order, relative to the baseline: a drift or wear
    over the test sequence shows as a trend, and the final model's drift as a line through it."""
    curves = [o for o in d.observations if o.kind == "curve"]
    if not curves or any(o.order is None for o in curves):
        return None
    sl = _slices(d.observations)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ratio = []  # final model / baseline at every point
    for o in curves:
        f0 = d.predictions["before"][sl[o.name]]
        ax.plot(o.order, o.y / f0, "o", ms=3.5, mfc="none" if o.held_out else None,
                label=o.name + (" [held out]" if o.held_out else ""))
        ratio.append(d.predictions["after"][sl[o.name]] / f0)
    n, ratio = np.concatenate([o.order for o in curves]), np.concatenate(ratio)
    k = np.argsort(n, kind="stable")
    ax.plot(n[k], ratio[k], "-", color="k", lw=0.9, label="final model / baseline")
    ax.axhline(1.0, color="0.6", lw=0.6)
    ax.set_xlabel("measurement order (run index or time stamp)", fontsize=8)
    ax.set_ylabel("recorded / baseline", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("the recordings in the order they were measured", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "fig_order.png", dpi=110)
    plt.close(fig)
    return "fig_order.png"


def _fig_map(d, out, plt):
    fit_obs = [o for o in d.observations if not o.held_out]
    fobs = [o for o in fit_obs if o.kind == "field" and o.coords is not None]
    if not fobs:
        return None
    starts = dict(zip([o.name for o in fit_obs], np.cumsum([0] + [o.size for o in fit_obs])))
    r = d.baseline.weighted_residuals
    fig, axs = plt.subplots(1, len(fobs), figsize=(3.6 * len(fobs), 3.3), squeeze=False)
    for ax, o in zip(axs[0], fobs):
        a = starts[o.name]
        sc = ax.scatter(o.coords[:, 0], o.coords[:, 1], c=r[a:a + o.size], cmap="coolwarm", vmin=-4, vmax=4, s=18)
        ax.set_aspect("equal")
        ax.set_title(f"{o.name}: r/sigma", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.colorbar(sc, ax=axs[0].tolist(), shrink=0.8)
    fig.savefig(out / "fig_map.png", dpi=110)
    plt.close(fig)
    return "fig_map.png"


def figures(d, out: Path) -> dict:
    plt = _plt()
    figs = {"fit": _fig_fit(d, out, plt),
            "residuals": _fig_residuals(d, out, plt, d.baseline.weighted_residuals,
                                        [g for g in d.locate["flagged"] if g.kind != "condition"], "fig_residuals.png",
                                        "baseline: normalised residuals (flagged windows shaded)"),
            "ranking": _fig_ranking(d, out, plt), "discrepancy": _fig_discrepancy(d, out, plt),
            "order": _fig_order(d, out, plt), "map": _fig_map(d, out, plt)}
    return {k: v for k, v in figs.items() if v}


# ----------------------------------------------------------------------------- content
def _f(v, nd=4):
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.{nd}g}"
    return str(v)


def _param_table(params):
    return ["parameter", "value", "std", "95 % interval", "at bound"], [
        [f"{p['name']} [{p['unit']}]", _f(p["value"]), _f(p["std"]), f"{_f(p['ci95'][0])} .. {_f(p['ci95'][1])}",
         _f(p["at_bound"])] for p in params]


def blocks(d, figs: dict, title: str) -> list:
    """The report as blocks: ("h1"|"h2"|"p", text), ("table", header, rows), ("img", file, caption)."""
    v = d.verdict
    imp = v["improvement"]
    B = [("h1", title), ("p", f"**Verdict ({v['level']}):** {v['message']}")]
    if v["noise"]["estimated"]:
        B.append(("p", "Noise level: not stated by the recordings, " + v["noise"]["note"] + "."))
    for f in v["findings"]:
        B.append(("h2", f"Finding {f['round']}: {f['title']}"))
        law = f["law"]
        B.append(("p", f"Mechanism: {f['title']} (acts through {_acts(f['mechanism'])}); kind: {f['kind']}"
                       f"{' - a test artefact (decoy), not material physics' if f['kind'] == 'artefact' else ''}. "
                       f"Reported term: {f['term_title']}. {law['reason'].capitalize()}. Cross-validated error "
                       f"{f['cv_before']:.1f} -> {f['cv_after']:.1f}."))
        if law["forms"]:
            rows = [[r["title"], _f(r["chi2"]), _f(r["bic"]), _f(r["cv"]),
                     _f(r["vs_flexible"]["p"], 3) if "vs_flexible" in r else "-", "; ".join(r["flags"]) or "-"]
                    for r in law["forms"]]
            if law["flexible"]:
                fl = law["flexible"]
                rows.append(["shape-flexible term", _f(fl["chi2"]), _f(fl["bic"]), _f(fl["cv"]), "-", "-"])
            B.append(("table", ["law", "chi^2", "BIC", "CV error", "p vs flexible", "flags"], rows))
        if f["set"]:
            B.append(("p", "Cannot be told apart (fitted signatures nearly collinear): " +
                      ", ".join(f"{x['title']} (cosine {x['cosine']:.3f}, dBIC {x['delta_bic']:+.1f})" for x in f["set"])))
            exp = f.get("separating_experiment") or {}
            if exp.get("candidates"):
                B.append(("table", ["experiment to add", "smallest separation (noise sd)"],
                          [[c["description"], _f(c.get("min_separation_sd"), 3)] for c in exp["candidates"]]))
    for r in v["rejected"]:
        B.append(("p", f"Not reported as found: {r['mechanism']}: {r['reason']}"
                       + (f" ({'; '.join(r['flags'])})" if r.get("flags") else "")))
    B += [("h2", "1. Baseline calibration"), ("p", f"Forward model: {v['forward_model']}."),
          ("table", *_param_table(v["baseline"]["parameters"]))]
    g = v["located"]["global"]
    B += [("p", f"chi^2 = {g['chi2']:.1f} on {g['dof']} dof (reduced {g['reduced_chi2']:.2f}, p = {g['p']:.3g})."),
          ("h2", "2. Where the baseline misfits"), ("p", f"Test: {v['located']['test']}.")]
    if v["located"]["flagged"]:
        B.append(("table", ["kind", "recording", "range", "chi^2 / dof", "p (Holm)", "model vs data"],
                  [[x["kind"], x["observation"], f"{x['x_range'][0]:.3g} .. {x['x_range'][1]:.3g}"
                    if x["centre_mm"] is None else f"cluster at ({x['centre_mm'][0]:.0f}, {x['centre_mm'][1]:.0f}) mm",
                    f"{x['chi2']:.1f} / {x['dof']:.1f}", _f(x["p_holm"], 2), x["model_vs_data"]]
                   for x in v["located"]["flagged"]]))
    else:
        B.append(("p", f"No window or condition is significant ({v['located']['n_regions_tested']} tested)."))
    B.append(("h2", "3. Mechanisms and candidate terms (score tests, projected off the fitted parameters)"))
    if v["rounds"]:
        B.append(("table", ["mechanism", "p (Bonferroni)", "terms"],
                  [[m["title"], _f(m["p_bonferroni"], 3), ", ".join(m["terms"])] for m in v["rounds"][0]["mechanisms"]]))
    B.append(("table", ["rank", "candidate", "mechanism", "test artefact", "LM", "dof", "p", "p (corrected)", "reason"],
              [[str(i), s["title"], s["mechanism"], "yes" if s["decoy"] else "", f"{s['LM']:.2f}", str(s["dof"]),
                _f(s["p"], 2), _f(s["p_bonferroni"], 2), s["reason"] or s["note"]]
               for i, s in enumerate(v["ranking"], 1)]))
    for rd in v["rounds"]:
        if rd["refits"]:
            B.append(("p", f"Refits, round {rd['round']} (current cross-validated error {rd['cv_current']:.1f})"
                           + (f": stopped - {rd['stop']}" if rd.get("stop") else "") + ":"))
            B.append(("table", ["mechanism", "term", "chi^2", "BIC", "CV error", "LR", "LR p", "flags"],
                      [[x["mechanism"], x["term"] + (" (representative)" if x["representative"] else ""),
                        f"{x['chi2']:.1f}", f"{x['bic']:.1f}", f"{x['cv']:.1f}", f"{x['LR']:.1f}", _f(x["LR_p"], 2),
                        "; ".join(x["flags"]) or "-"] for x in rd["refits"]]))
    rows = [["residual RMS / noise", f"{imp['fit']['before']['rms_over_noise']:.3f}",
             f"{imp['fit']['after']['rms_over_noise']:.3f}"],
            ["chi^2 / dof", f"{imp['chi2_per_dof_before']:.3f}", f"{imp['chi2_per_dof_after']:.3f}"],
            ["BIC", f"{imp['bic_before']:.1f}", f"{imp['bic_after']:.1f} (dBIC {imp['delta_bic']:.1f})"]]
    h = v["held_out"]
    if h:
        rows += [["held-out chi^2 (points)", f"{h['chi2_before']:.1f} ({h['points']})", f"{h['chi2_after']:.1f}"],
                 ["held-out RMS error", _f(h["rms_before"]), _f(h["rms_after"])],
                 ["held-out error worse after the refit (z, p)", "", f"{h['worse_z']:.2f}, {_f(h['worse_p'], 2)}"]]
    B += [("h2", "4. Refit and the held-out recordings"), ("table", ["", "baseline", "final model"], rows)]
    if h and h["worse_after"]:
        B.append(("p", "**The refit worsens the held-out recordings beyond their noise: it is not reported as "
                       "an improvement.**"))
    a = v["adequacy_final"]
    B += [("h2", "5. Adequacy of the final model"),
          ("table", ["test", "p", "p (Holm)", "significant"],
           [[k, _f(t["p"], 3), _f(t["p_holm"], 3), _f(t["significant"])] for k, t in a["tests"].items()]
           + [[f"all four together ({a['combined']['rule']})", _f(a["combined"]["p_rule"], 3), "",
               _f(not a["adequate"])]])]
    if a["where"]:
        B.append(("p", "Remaining misfit: " + "; ".join(
            f"{w['observation']} x {w['x_range'][0]:.3g} .. {w['x_range'][1]:.3g} ({w.get('model_vs_data', '')})"
            for w in a["where"])))
    gp = v["discrepancy"]
    B.append(("p", f"Discrepancy (GP over {', '.join(gp['inputs'])}, the best of all inputs together and each "
                   f"alone): statistic {gp['statistic']:.2f}, p = {gp['p']:.3g}, "
                   f"amplitude {gp['amplitude_sd']:.3g} noise sd, length scale {gp['length_scale']:.2g} (scaled inputs)"
                   + (": unknown physics of this shape, see the figure" + (f"; {gp['follows']}" if gp.get("follows") else "")
                      + "." if gp["significant"] else ": not significant.")))
    if gp["regions"]:
        B.append(("table", ["recording", "range", "peak at", "data - model at the peak", "noise sd"],
                  [[x["observation"], f"{x['x_range'][0]:.3g} .. {x['x_range'][1]:.3g}", _f(x["peak_x"], 3),
                    _f(x["peak_discrepancy"], 3), _f(x["peak_in_noise_sd"], 3)] for x in gp["regions"]]))
    if v["stated_inputs"]:
        B += [("h2", "6. The inputs you stated"), ("table", ["input", "detectable", "statement"],
                                                   [[x["input"], _f(x.get("detectable")), x["sentence"]]
                                                    for x in v["stated_inputs"]])]
    B += [("h2", "7. Parameters of the final model"), ("table", *_param_table(v["final"]["parameters"]))]
    for k, f in figs.items():
        B.append(("img", f, k))
    return B


def _acts(mech):
    from drape_fenicsx.diagnosis.candidates import MECHANISMS

    return MECHANISMS[mech].acts_through if mech in MECHANISMS else mech


def to_markdown(B) -> str:
    L = []
    for b in B:
        if b[0] == "h1":
            L += [f"# {b[1]}", ""]
        elif b[0] == "h2":
            L += [f"## {b[1]}", ""]
        elif b[0] == "p":
            L += [b[1], ""]
        elif b[0] == "table":
            head, rows = b[1], b[2]
            L.append("| " + " | ".join(head) + " |")
            L.append("|" + "---|" * len(head))
            L += ["| " + " | ".join(str(c).replace("|", "/") for c in r) + " |" for r in rows]
            L.append("")
        elif b[0] == "img":
            L += [f"![{b[2]}]({b[1]})", ""]
    return "\n".join(L)


def write_report(d, directory, title: str = "Model discrepancy diagnosis", extra: dict | None = None) -> dict:
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figs = figures(d, out)
    v = dict(d.verdict)
    v["figures"] = {k: str(out / f) for k, f in figs.items()}
    if extra:
        v.update(extra)
    (out / "verdict.json").write_text(jsonio.dumps(v, indent=1))
    B = blocks(d, figs, title)
    (out / "report.md").write_text(to_markdown(B))
    from drape_fenicsx.postprocess.page import markdown_to_html  # the package's one HTML renderer

    (out / "report.html").write_text(markdown_to_html(to_markdown(B), title))
    return {"verdict": str(out / "verdict.json"), "markdown": str(out / "report.md"), "html": str(out / "report.html"),
            "figures": v["figures"]}
