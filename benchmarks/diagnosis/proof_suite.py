"""Proof suite of the model-discrepancy diagnosis, free of the inverse crime, plus the real data.

    .venv/bin/python benchmarks/diagnosis/proof_suite.py                  # everything (~30 min on 1 core)
    .venv/bin/python benchmarks/diagnosis/proof_suite.py --tests friction_rig --seeds 2 --noises 0.03
    .venv/bin/python benchmarks/diagnosis/proof_suite.py --parts real     # Twintex, two specimen sizes

Synthetic recordings come from ``twin_generators`` (a discrete pin-joint net, a discrete heavy
chain, a friction bench with its own laws: nothing of the diagnosis forward models), for the
cases of ``cases.py`` (law shapes other than the library's, effects outside the library, two
effects at once, aliased inputs, several designs), ``--seeds`` noise draws at each of
``--noises`` relative levels. The diagnosis is given the recordings and their noise level.

Metrics (``RESULTS.md`` explains them): top-1 correct and correct set (cases with one concealed
library mechanism), both named (two at once), extra-term rate (a term beyond the concealed
ones), false alarms on nulls (any verdict but "no discrepancy"), out-of-library cases reported
unexplained or partly explained, aliased inputs reported not detectable without a finding,
findings with a parameter at a bound (must be 0), refit RMS / noise and the held-out error
against the noise-free truth (in noise sd) before and after. For the out-of-library cases the
"oracle z" says how far the effect stands out of the noise at all (``oracle_snr``): the share
reported not explained is given over all runs and per noise level, with the median oracle z.
Writes ``results.json``, ``results.md`` under ``--out`` and, with ``--write-results``,
``benchmarks/diagnosis/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import zlib
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import drape_fenicsx  # noqa: E402,F401  (dolfinx import handling)
import cases as C  # noqa: E402
from twin_generators.noise import add_noise  # noqa: E402

from drape_fenicsx import jsonio  # noqa: E402
from drape_fenicsx.diagnosis.engine import diagnose  # noqa: E402

ROOT = HERE.parents[1]
NOISES = (0.01, 0.03, 0.05)


def bound_violations(v) -> list[str]:
    """Findings reported with a parameter at a bound or an uncertainty larger than its value."""
    bad = []
    params = {p["name"]: p for p in v["final"]["parameters"]}
    for f in v["findings"]:
        if f["flexible"] or v["level"] not in ("explained", "partly"):
            continue
        for name, p in params.items():
            if name.startswith(f["term"] + "."):
                near = p["at_bound"]
                unsure = not np.isfinite(p["std"]) or p["std"] > abs(p["value"])
                if near or unsure:
                    bad.append(f"{name} = {p['value']:.3g} (std {p['std']:.3g}, at bound {p['at_bound']})")
    return bad


def evaluate(case, d, truth_obs, noisy, t_run) -> dict:
    v = d.verdict
    named = [f["mechanism"] for f in v["findings"]] if v["level"] in ("explained", "partly") else []
    sets = set(named)
    for f in v["findings"]:
        sets |= {x["mechanism"] for x in f["set"]}
    truth = set(case.get("truth", ()))
    cat = case["category"]
    row = {"case": case["id"], "category": cat, "level": v["level"], "named": named, "set": sorted(sets),
           "message": v["message"], "time_s": t_run, "bound_violations": bound_violations(v),
           "rms_over_noise_before": v["improvement"]["fit"]["before"]["rms_over_noise"],
           "rms_over_noise_after": v["improvement"]["fit"]["after"]["rms_over_noise"]}
    if cat in ("shape", "artefact"):
        row["top1"] = bool(named and named[0] in truth)
        row["correct_set"] = bool(truth & sets) and bool(named)
        row["extra_term"] = len(named) > 1
    elif cat == "two":
        row["top1"] = bool(named and named[0] in truth)
        row["correct_set"] = truth <= sets
        row["extra_term"] = len(named) > 2
    elif cat == "null":
        row["false_alarm"] = v["level"] != "none"
    elif cat in ("outside", "confounded"):
        row["not_explained"] = v["level"] in ("unexplained", "partly")
    elif cat == "aliased":
        rows = {r["input"]: r for r in v["stated_inputs"]}
        r = rows.get(case["input"], {})
        row["aliased_ok"] = v["level"] == "none" and r.get("detectable") is False
        row["input_sentence"] = r.get("sentence")
    fit = d.fit_mask
    if (~fit).any():
        y = np.concatenate([o.y for o in truth_obs])
        s = np.concatenate([o.sigma for o in noisy])
        e0 = (d.predictions["before"] - y)[~fit] / s[~fit]
        e1 = (d.predictions["after"] - y)[~fit] / s[~fit]
        row["heldout_before"] = float(np.sqrt(np.mean(e0 ** 2)))
        row["heldout_after"] = float(np.sqrt(np.mean(e1 ** 2)))
    return row


def oracle_snr(test, case, truth, noisy) -> float:
    """How far the concealed effect stands out of the noise for an oracle that knows it exactly:
    the norm, in noise sd, of the calibrated baseline's residuals on the noise-free recordings
    (fitted ones). A matched filter for that exact shape detects it at z = this value; below
    about 2 no test can tell it from the noise (a limit of the design, not of the diagnosis)."""
    from drape_fenicsx.diagnosis.engine import _Spec, _fit

    obs = [t.with_values(t.y, o.sigma) for t, o in zip(truth, noisy)]
    fw = C.forward(test, obs, case)
    fit = np.array([not o.held_out for o in obs for _ in range(o.size)])
    obs_fit = [o for o in obs if not o.held_out]
    res = _fit(_Spec(fw, []), obs_fit, fit, np.concatenate([o.sigma for o in obs_fit]), None, 200)
    return float(np.linalg.norm(res.weighted_residuals))


def run_synthetic(tests, seeds, noises, log) -> list[dict]:
    rows = []
    for test in tests:
        for case in C.ALL[test]:
            t0 = time.perf_counter()
            truth = case["make"]()
            t_gen = time.perf_counter() - t0
            for noise in noises:
                for seed in range(seeds):
                    rng = np.random.default_rng([zlib.crc32(case["id"].encode()), seed, int(round(noise * 1000))])
                    obs = add_noise(truth, noise, rng)
                    t1 = time.perf_counter()
                    d = diagnose(C.forward(test, obs, case))
                    row = evaluate(case, d, truth, obs, time.perf_counter() - t1)
                    row.update(test=test, noise=noise, seed=seed, generate_s=t_gen)
                    if case["category"] in ("outside", "confounded", "null"):
                        row["oracle_snr"] = oracle_snr(test, case, truth, obs)
                    rows.append(row)
                done = [r for r in rows if r["case"] == case["id"] and r["noise"] == noise]
                log(f"{test:15s} {case['id']:34s} {noise:4.0%}: " + ", ".join(
                    f"{r['level']}:{'+'.join(r['named']) or '-'}" for r in done)
                    + f"  ({np.mean([r['time_s'] for r in done]):.1f} s/run)")
    return rows


def _rate(rows, key):
    vals = [float(r[key]) for r in rows if r.get(key) is not None]
    return (sum(vals), len(vals))


def _fmt_rate(t):
    k, n = t
    return f"{k:.0f}/{n} ({100 * k / n:.0f} %)" if n else "-"


def summary(rows) -> dict:
    le3 = [r for r in rows if r["noise"] <= 0.03 + 1e-12]
    single = [r for r in le3 if r["category"] in ("shape", "artefact")]
    return {
        "top1_le3pct": _rate(single, "top1"),
        "correct_set_le3pct": _rate(single, "correct_set"),
        "top1_or_set_le3pct": (sum(bool(r["top1"] or r["correct_set"]) for r in single), len(single)),
        "top1_5pct": _rate([r for r in rows if r["noise"] > 0.03 and r["category"] in ("shape", "artefact")], "top1"),
        "two_at_once_both_named_le3pct": _rate([r for r in le3 if r["category"] == "two"], "correct_set"),
        "extra_term_rate": _rate([r for r in rows if r["category"] in ("shape", "artefact", "two")], "extra_term"),
        "false_alarms_nulls": _rate([r for r in rows if r["category"] == "null"], "false_alarm"),
        "outside_not_explained": _rate([r for r in rows if r["category"] == "outside"], "not_explained"),
        # the same per noise level, with how far the effects stand out of the noise (oracle z, median)
        "outside_not_explained_by_noise": {
            f"{100 * nz:g}%": {"rate": _rate(g, "not_explained"),
                               "oracle_z_median": float(np.median([r["oracle_snr"] for r in g]))}
            for nz in sorted({r["noise"] for r in rows}) if (g := [r for r in rows if r["category"] == "outside"
                                                                  and r["noise"] == nz])},
        "confounded_not_explained": _rate([r for r in rows if r["category"] == "confounded"], "not_explained"),
        "aliased_ok": _rate([r for r in rows if r["category"] == "aliased"], "aliased_ok"),
        "findings_with_parameter_at_bound": sum(bool(r["bound_violations"]) for r in rows),
        "runs": len(rows),
        "median_refit_rms_over_noise_found": float(np.median([r["rms_over_noise_after"] for r in rows
                                                               if r.get("top1")] or [np.nan])),
    }


def table(rows) -> str:
    lines = ["| test | case | category | noise | runs | verdicts (level: mechanisms) | metric | RMS/noise before -> after "
             "| held-out err./noise before -> after | s/run |", "|---|---|---|---|---|---|---|---|---|---|"]
    keys = []
    for r in rows:
        k = (r["test"], r["case"], r["noise"])
        if k not in keys:
            keys.append(k)
    for k in keys:
        g = [r for r in rows if (r["test"], r["case"], r["noise"]) == k]
        cat = g[0]["category"]
        if cat in ("shape", "artefact", "two"):
            metric = f"top-1 {sum(r['top1'] for r in g)}/{len(g)}, set {sum(r['correct_set'] for r in g)}/{len(g)}, " \
                     f"extra {sum(r['extra_term'] for r in g)}"
        elif cat == "null":
            metric = f"false alarms {sum(r['false_alarm'] for r in g)}/{len(g)}"
        elif cat in ("outside", "confounded"):
            metric = f"not explained {sum(r['not_explained'] for r in g)}/{len(g)}" \
                     f" (oracle z {np.median([r['oracle_snr'] for r in g]):.1f})"
        else:
            metric = f"aliased ok {sum(r['aliased_ok'] for r in g)}/{len(g)}"
        if any(r["bound_violations"] for r in g):
            metric += f", AT BOUND {sum(bool(r['bound_violations']) for r in g)}"
        verdicts = {}
        for r in g:
            s = f"{r['level']}: {'+'.join(r['named']) or '-'}"
            verdicts[s] = verdicts.get(s, 0) + 1
        ho = [r for r in g if "heldout_before" in r]
        hos = (f"{np.median([r['heldout_before'] for r in ho]):.2f} -> {np.median([r['heldout_after'] for r in ho]):.2f}"
               if ho else "-")
        lines.append(f"| {k[0]} | {k[1]} | {cat} | {k[2]:.0%} | {len(g)} | "
                     + "; ".join(f"{s} x{n}" for s, n in verdicts.items()) + f" | {metric} | "
                     f"{np.median([r['rms_over_noise_before'] for r in g]):.2f} -> "
                     f"{np.median([r['rms_over_noise_after'] for r in g]):.2f} | {hos} | "
                     f"{np.mean([r['time_s'] for r in g]):.1f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="synthetic,real", help="synthetic, real (comma separated)")
    ap.add_argument("--tests", default="friction_rig,bias_extension,cantilever")
    ap.add_argument("--seeds", type=int, default=4, help="noise draws per case and noise level (default 4)")
    ap.add_argument("--noises", default=",".join(str(n) for n in NOISES), help="relative noise levels")
    ap.add_argument("--out", default=str(ROOT / "results" / "diagnosis"))
    ap.add_argument("--write-results", action="store_true", help="also write benchmarks/diagnosis/RESULTS.md")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    logf = open(out / "proof_suite.log", "a")

    def log(msg):
        print(msg, flush=True)
        logf.write(msg + "\n")
        logf.flush()

    results = {}
    t0 = time.perf_counter()
    if "synthetic" in a.parts:
        rows = run_synthetic(a.tests.split(","), a.seeds, [float(v) for v in a.noises.split(",")], log)
        results["synthetic"] = rows
        results["summary"] = summary(rows)
        log(table(rows))
        log(jsonio.dumps(results["summary"], indent=1))
    if "real" in a.parts:
        import real_data

        results["real"] = real_data.run(out / "real", log)
    results["wall_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(jsonio.dumps(results, indent=1))
    md = ["# Diagnosis proof suite (generated by proof_suite.py)", ""]
    if "synthetic" in results:
        md += [table(results["synthetic"]), "", "```", jsonio.dumps(results["summary"], indent=1), "```"]
    if "real" in results:
        md += ["", "## Real data", "", "```", jsonio.dumps(results["real"], indent=1), "```"]
    md.append(f"\nSettings: seeds {a.seeds}, noises {a.noises}, tests {a.tests}; wall {results['wall_s']:.0f} s.")
    (out / "results.md").write_text("\n".join(md) + "\n")
    if a.write_results:
        (HERE / "RESULTS.md").write_text("\n".join(md) + "\n")
    log(f"total {results['wall_s']:.0f} s; results in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
