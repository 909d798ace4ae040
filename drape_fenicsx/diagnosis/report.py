"""Diagnosis report: markdown + HTML with matplotlib figures, and the JSON verdict.

``write_report(diagnosis, directory)`` writes

* ``verdict.json``: machine-readable verdict (detected?, chosen terms, confounded sets, located
  regions with their tests, ranked candidates with LM statistic, p-values and reasons, refits
  with LR/BIC, improvement metrics, parameters with uncertainties, figure paths);
* ``report.md`` and ``report.html``: the four steps in words and tables;
* ``fig_fit.png`` (recordings, baseline and improved model, held-out marked), ``fig_residuals.png``
  (normalised residuals with flagged windows shaded, per recording), ``fig_ranking.png``
  (-log10 p of every candidate, decoys hatched), ``fig_map.png`` (field recordings: residual
  map over the part, when there are fields).
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    return str(o)


def _figures(d, out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}
    obs = d.observations
    curves = [o for o in obs if o.kind == "curve"]
    fields = [o for o in obs if o.kind == "field"]
    before, after = d.predictions["before"], d.predictions["after"]
    starts = np.cumsum([0] + [o.size for o in obs])
    sl = {o.name: slice(a, b) for o, a, b in zip(obs, starts[:-1], starts[1:])}
    if curves:
        n = len(curves)
        cols = min(n, 4)
        rows = math.ceil(n / cols)
        fig, axs = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False)
        for ax, o in zip(axs.flat, curves):
            ax.errorbar(o.x, o.y, yerr=o.sigma, fmt="o", ms=3, color="k", label="recorded", lw=0.8)
            ax.plot(o.x, before[sl[o.name]], "-", color="tab:red", label="baseline")
            ax.plot(o.x, after[sl[o.name]], "--", color="tab:blue", label="improved")
            ttl = o.name + (" [held out]" if o.held_out else "")
            ax.set_title(ttl, fontsize=8)
            ax.set_xlabel(o.x_label, fontsize=8)
            ax.set_ylabel(o.y_label, fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in list(axs.flat)[n:]:
            ax.axis("off")
        axs.flat[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "fig_fit.png", dpi=110)
        plt.close(fig)
        figs["fit"] = "fig_fit.png"
    # residuals with flagged windows
    fit_obs = [o for o in obs if not o.held_out]
    r = d.baseline.weighted_residuals
    fstarts = np.cumsum([0] + [o.size for o in fit_obs])
    flagged = [g for g in d.locate["flagged"] if g.kind != "condition"]
    fig, axs = plt.subplots(len(fit_obs), 1, figsize=(7, 1.6 * len(fit_obs) + 0.6), squeeze=False)
    for ax, o, a, b in zip(axs[:, 0], fit_obs, fstarts[:-1], fstarts[1:]):
        xs = o.x
        ax.axhline(0, color="0.6", lw=0.6)
        ax.fill_between(xs, -2, 2, color="0.9")
        ax.plot(xs, r[a:b], "o-", ms=2.5, lw=0.7)
        for g in flagged:
            if g.observation == o.name and o.kind == "curve":
                ax.axvspan(g.x_range[0], g.x_range[1], color="tab:red", alpha=0.2)
            elif g.observation == o.name:
                loc = g.indices - a
                ax.plot(xs[loc], r[g.indices], "o", ms=4, color="tab:red")
        ax.set_ylabel("r/sigma", fontsize=7)
        ax.set_title(o.name + ("  (flagged)" if any(g.observation == o.name for g in d.locate["flagged"]) else ""),
                     fontsize=8)
        ax.tick_params(labelsize=7)
    axs[-1, 0].set_xlabel("abscissa (curves) / point index (fields)", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_residuals.png", dpi=110)
    plt.close(fig)
    figs["residuals"] = "fig_residuals.png"
    # ranking
    rk = d.verdict["ranking"]
    if rk:
        fig, ax = plt.subplots(figsize=(7, 0.35 * len(rk) + 1))
        vals = [-math.log10(max(x["p_bonferroni"], 1e-300)) for x in rk]
        bars = ax.barh([x["key"] for x in rk][::-1], vals[::-1], color=["tab:gray" if x["decoy"] else "tab:blue"
                                                                        for x in rk][::-1])
        for b, x in zip(bars, rk[::-1]):
            if x["decoy"]:
                b.set_hatch("//")
        ax.axvline(-math.log10(d.verdict["alpha"]), color="tab:red", lw=1, label=f"alpha = {d.verdict['alpha']}")
        ax.set_xlabel("-log10 p (score test, Bonferroni)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "fig_ranking.png", dpi=110)
        plt.close(fig)
        figs["ranking"] = "fig_ranking.png"
    fobs = [o for o in fit_obs if o.kind == "field" and o.coords is not None]
    if fobs:
        fig, axs = plt.subplots(1, len(fobs), figsize=(3.6 * len(fobs), 3.3), squeeze=False)
        for ax, o in zip(axs[0], fobs):
            a = fstarts[fit_obs.index(o)]
            sc = ax.scatter(o.coords[:, 0], o.coords[:, 1], c=r[a:a + o.size], cmap="coolwarm", vmin=-4, vmax=4, s=18)
            ax.set_aspect("equal")
            ax.set_title(f"{o.name}: r/sigma", fontsize=8)
            ax.tick_params(labelsize=7)
        fig.colorbar(sc, ax=axs[0].tolist(), shrink=0.8)
        fig.savefig(out / "fig_map.png", dpi=110)
        plt.close(fig)
        figs["map"] = "fig_map.png"
    return figs


def _fmt(v, nd=4):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def markdown(d, figs: dict, title: str) -> str:
    v = d.verdict
    imp = v["improvement"]
    L = [f"# {title}", "", f"**Verdict:** {v['message']}", ""]
    if v["confounded"]:
        for c in v["confounded"]:
            L.append(f"**Confounded:** {c['winner']} cannot be told apart from "
                     + ", ".join(f"{x['key']} (canonical cosine {x['canonical_cosine']:.3f}, dBIC "
                                 f"{x['delta_bic_to_winner']:.1f})" for x in c["confounded_with"]))
        L.append("")
    L += ["## 1. Baseline calibration", "", f"Forward model: {v['forward_model']}.", "",
          "| parameter | value | std | 95 % interval | at bound |", "|---|---|---|---|---|"]
    for p in v["baseline"]["parameters"]:
        L.append(f"| {p['name']} [{p['unit']}] | {_fmt(p['value'])} | {_fmt(p['std'])} | "
                 f"{_fmt(p['ci95'][0])} .. {_fmt(p['ci95'][1])} | {p['at_bound']} |")
    g = v["located"]["global"]
    L += ["", f"chi^2 = {g['chi2']:.1f} on {g['dof']} dof (reduced {g['reduced_chi2']:.2f}, p = {g['p']:.3g}).", "",
          "## 2. Where the mismatch is", "", f"Test: {v['located']['test']}.", ""]
    if v["located"]["flagged"]:
        L += ["| kind | recording | range | chi^2 / dof | p (Holm) | model vs data |", "|---|---|---|---|---|---|"]
        for f in v["located"]["flagged"]:
            where = f"{f['x_range'][0]:.3g} .. {f['x_range'][1]:.3g}" if f["centre_mm"] is None else \
                f"cluster at ({f['centre_mm'][0]:.0f}, {f['centre_mm'][1]:.0f}) mm"
            L.append(f"| {f['kind']} | {f['observation']} | {where} | {f['chi2']:.1f} / {f['dof']:.1f} | "
                     f"{f['p_holm']:.2g} | {f['model_vs_data']} |")
    else:
        L.append(f"No window or condition is significant ({v['located']['n_regions_tested']} tested).")
    L += ["", "## 3. Candidate terms (score test, projected off the calibrated parameters)", "",
          "| rank | candidate | LM | dof | p | p (Bonferroni) | reason |", "|---|---|---|---|---|---|---|"]
    for i, s in enumerate(v["ranking"], 1):
        L.append(f"| {i} | {s['title']}{' (control term)' if s['decoy'] else ''} | {s['LM']:.2f} | {s['dof']} | "
                 f"{s['p']:.2g} | {s['p_bonferroni']:.2g} | {html.escape(s['reason'] or s['note'])} |")
    for rd in v["rounds"]:
        if rd["refits"]:
            L += ["", f"Nested refits, round {rd['round']}:", "", "| terms | chi^2 | k | LR | LR p | dBIC |",
                  "|---|---|---|---|---|---|"]
            for rf in rd["refits"]:
                L.append(f"| {', '.join(rf['terms'])} | {rf['chi2']:.1f} | {rf['k']} | {rf['LR']:.1f} | "
                         f"{rf['LR_p']:.2g} | {rf['delta_bic']:.1f} |")
    L += ["", "## 4. Improvement", "",
          "| | before | after |", "|---|---|---|",
          f"| residual RMS / noise floor | {imp['fit']['before']['rms_over_noise']:.3f} | "
          f"{imp['fit']['after']['rms_over_noise']:.3f} |",
          f"| chi^2 / dof | {imp['chi2_per_dof_before']:.3f} | {imp['chi2_per_dof_after']:.3f} |",
          f"| BIC | {imp['bic_before']:.1f} | {imp['bic_after']:.1f} (dBIC {imp['delta_bic']:.1f}) |"]
    if "held_out" in imp:
        h = imp["held_out"]
        L.append(f"| held-out RMS error | {h['before']['rms']:.4g} | {h['after']['rms']:.4g} "
                 f"(ratio {h['error_ratio']:.2f}; noise RMS {h['before']['noise_rms']:.3g}) |")
    L += ["", "Parameters of the improved model:", "", "| parameter | value | std | 95 % interval |", "|---|---|---|---|"]
    for p in v["final"]["parameters"]:
        L.append(f"| {p['name']} [{p['unit']}] | {_fmt(p['value'])} | {_fmt(p['std'])} | "
                 f"{_fmt(p['ci95'][0])} .. {_fmt(p['ci95'][1])} |")
    L.append("")
    for k, f in figs.items():
        L += [f"![{k}]({f})", ""]
    return "\n".join(L)


def write_report(d, directory, title: str = "Model discrepancy diagnosis", extra: dict | None = None) -> dict:
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figs = _figures(d, out)
    v = dict(d.verdict)
    v["figures"] = {k: str(out / f) for k, f in figs.items()}
    if extra:
        v.update(extra)
    (out / "verdict.json").write_text(json.dumps(v, indent=1, default=_json_default))
    md = markdown(d, figs, title)
    (out / "report.md").write_text(md)
    from drape_fenicsx.postprocess.page import markdown_to_html  # the package's one HTML renderer

    (out / "report.html").write_text(markdown_to_html(md, title))
    return {"verdict": str(out / "verdict.json"), "markdown": str(out / "report.md"), "html": str(out / "report.html"),
            "figures": v["figures"]}
