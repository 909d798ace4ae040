"""Real data of the diagnosis proof suite: Twintex bias extension at two specimen sizes.

Data. The 150 x 450 mm curve of the shared real data (``../shared/data/real/
bias_extension_twintex_150x450.csv``; skipped, with a message, when absent) and the 115 x 230 mm
curve of the same fabric (``demos/data/twintex_bias_115x230.csv``; both from Cao et al., Composites
Part A 39 (2008) 1037-1053, digitised by E. Guzman-Maldonado). Crosshead displacement (mm),
force (N). No noise level is given: the diagnosis estimates it.

What is measured (every number printed and returned):

1. **Carry-over of one card.** The baseline (ideal pin-joint kinematics, odd polynomial c1, c3,
   c5, i.e. what a user calibrates on one curve) is fitted to the 150 x 450 curve
   and predicts the 115 x 230 curve; relative error at zone-A shear angles of 20 / 30 / 40 / 50 deg.
2. **Diagnosis with the other size held out.** ``diagnose`` on 150 x 450 (fitted) + 115 x 230
   (held out): verdict line, held-out RMS error before and after, whether the refit is reported as
   an improvement.
3. **Specimen-size physics.** The size terms of the library (yarn slip at the clamps,
   ``specimen_slip``; fibre bending at the zone boundaries, ``boundary_bending``) need two sizes
   to be identified. The 150 x 450 curve is fitted whole and the 115 x 230 curve up to a zone-A
   shear angle of 30 deg (where the two sizes already differ by about 10 %); the rest of the
   115 x 230 curve (30 deg to its end) is held out. Reported: the
   verdict, the named term, the held-out error before/after and the relative error of the
   prediction at 40 and 50 deg, against the 15 % target.
4. **Both sizes fitted.** Both curves whole, nothing held out: the verdict (does it name the
   specimen-size mechanism?) and the relative error of the refit on each curve at 20-50 deg.
   This shows whether one card with the size physics describes both sizes; it is not a
   prediction (no third size of this fabric is at hand).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import drape_fenicsx  # noqa: F401  (backend before dolfinx)
from drape_fenicsx.characterisation.bias_extension import ideal_shear_angle
from drape_fenicsx.diagnosis.engine import diagnose
from drape_fenicsx.diagnosis.forward_bias import BiasExtensionIdealModel
from drape_fenicsx.diagnosis.recordings import Observation

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data" / "real" / "bias_extension_twintex_150x450.csv"
SMALL = ROOT / "demos" / "data" / "twintex_bias_115x230.csv"
ANGLES_DEG = (20.0, 30.0, 40.0, 50.0)


def _curve(path):
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    head = [h.strip() for h in lines[0].split(",")]
    a = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    return a[:, head.index("displacement_mm")], a[:, head.index("force_N")]


def _obs(name, d, F, W, H, held_out=False):
    return Observation(name, d, F, None, {"width_mm": W, "height_mm": H}, "curve", "force_N", "bias_extension",
                       "displacement_mm", "force [N]", held_out=held_out, source=name)


def _errors_at_angles(d, F_meas, F_pred, W, H) -> dict:
    g = np.degrees(ideal_shear_angle(d, W, H))
    out = {}
    for a in ANGLES_DEG:
        if g.max() < a:
            continue
        Fm, Fp = np.interp(a, g, F_meas), np.interp(a, g, F_pred)
        out[f"{a:g}deg"] = float(Fp / Fm - 1.0)
    return out


def _fmt(errors: dict) -> str:
    """Relative errors by angle as one line: '20deg -10 %, 30deg +9 %, ...'."""
    return ", ".join(f"{a} {100 * e:+.0f} %" for a, e in errors.items())


def _model(obs, exponents=(1, 3, 5)):
    return BiasExtensionIdealModel(obs, width_mm=150.0, height_mm=450.0, exponents=exponents,
                                   initial=[0.01] * len(exponents), increments=None)


def run(out_dir, log=print) -> dict:
    if not SHARED.is_file():
        log(f"real data: {SHARED} not found: skipped")
        return {"skipped": f"{SHARED} not found"}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dL, FL = _curve(SHARED)
    dS, FS = _curve(SMALL)
    res = {}

    # 1.-2. one size fitted, the other held out
    obs = [_obs("twintex_150x450", dL, FL, 150.0, 450.0), _obs("twintex_115x230", dS, FS, 115.0, 230.0, True)]
    d = diagnose(_model(obs))
    v = d.verdict
    n = len(dL)
    pred0 = d.predictions["before"][n:]
    pred1 = d.predictions["after"][n:]
    res["one_card_carry_over"] = {
        "fitted": "150 x 450 (baseline: c1, c3, c5 polynomial, ideal kinematics)",
        "relative_error_115x230_at": _errors_at_angles(dS, FS, pred0, 115.0, 230.0),
        "baseline_chi2_per_dof_150x450": v["improvement"]["chi2_per_dof_before"]}
    res["diagnosis_other_size_held_out"] = {
        "level": v["level"], "message": v["message"], "refit_terms": v["refit_terms"],
        "chosen_terms": v["chosen_terms"], "chi2_per_dof_fit": [v["improvement"]["chi2_per_dof_before"],
                                                                 v["improvement"]["chi2_per_dof_after"]],
        "held_out_rms_N": [v["held_out"]["rms_before"], v["held_out"]["rms_after"]],
        "held_out_worse_after": v["held_out"]["worse_after"],
        "relative_error_115x230_after_at": _errors_at_angles(dS, FS, pred1, 115.0, 230.0),
        "noise_estimated": v["noise"]["estimated"]}
    log("real: one card (150 x 450) predicts 115 x 230 with relative errors "
        + _fmt(res["one_card_carry_over"]["relative_error_115x230_at"]))
    log(f"real: diagnosis, 115 x 230 held out: {v['message']}")
    log(f"real:   held-out RMS {v['held_out']['rms_before']:.2f} -> {v['held_out']['rms_after']:.2f} N")

    # 3. the large specimen and the small one up to 30 deg fitted, the rest of the small one held out
    g_cut = 30.0
    gS = np.degrees(ideal_shear_angle(dS, 115.0, 230.0))
    lo = gS <= g_cut
    obs = [_obs("twintex_150x450", dL, FL, 150.0, 450.0),
           _obs("twintex_115x230:to30deg", dS[lo], FS[lo], 115.0, 230.0),
           _obs("twintex_115x230:beyond30deg", dS[~lo], FS[~lo], 115.0, 230.0, True)]
    d = diagnose(_model(obs))
    v = d.verdict
    n0 = len(dL)
    errs = {tag: _errors_at_angles(dS, FS, d.predictions[tag][n0:], 115.0, 230.0) for tag in ("before", "after")}
    target = all(abs(e) <= 0.15 for e in errs["after"].values())
    res["size_physics_small_to_30deg"] = {
        "fitted": f"150 x 450 whole, 115 x 230 up to {g_cut:g} deg (d <= {dS[lo].max():.1f} mm); held out: the rest",
        "level": v["level"], "message": v["message"], "refit_terms": v["refit_terms"],
        "chosen_terms": v["chosen_terms"],
        "held_out_rms_N": [v["held_out"]["rms_before"], v["held_out"]["rms_after"]],
        "held_out_worse_after": v["held_out"]["worse_after"],
        "relative_error_115x230_at": errs, "within_15_percent_to_50deg_after": bool(target)}
    log(f"real: 150 x 450 + 115 x 230 to {g_cut:g} deg fitted: {v['message']}")
    log(f"real:   held-out RMS {v['held_out']['rms_before']:.2f} -> {v['held_out']['rms_after']:.2f} N; 115 x 230 "
        "relative error before " + _fmt(errs["before"]) + "; after " + _fmt(errs["after"])
        + f"; within 15 % to 50 deg: {target}")

    # 4. both sizes fitted whole: does the diagnosis name the size physics, and does one card then fit both?
    obs = [_obs("twintex_150x450", dL, FL, 150.0, 450.0), _obs("twintex_115x230", dS, FS, 115.0, 230.0)]
    d = diagnose(_model(obs))
    v = d.verdict
    errs = {tag: {"150x450": _errors_at_angles(dL, FL, d.predictions[tag][:n0], 150.0, 450.0),
                  "115x230": _errors_at_angles(dS, FS, d.predictions[tag][n0:], 115.0, 230.0)}
            for tag in ("before", "after")}
    both = all(abs(e) <= 0.15 for sz in errs["after"].values() for e in sz.values())
    res["both_sizes_fitted"] = {
        "fitted": "150 x 450 and 115 x 230, both whole (no held-out recording)",
        "level": v["level"], "message": v["message"], "chosen_terms": v["chosen_terms"],
        "chosen_mechanisms": v["chosen_mechanisms"],
        "chi2_per_dof_fit": [v["improvement"]["chi2_per_dof_before"], v["improvement"]["chi2_per_dof_after"]],
        "relative_error_at": errs, "both_within_15_percent_to_50deg_after": bool(both)}
    log(f"real: both sizes fitted: {v['message']}")
    log(f"real:   chi2/dof {v['improvement']['chi2_per_dof_before']:.1f} -> {v['improvement']['chi2_per_dof_after']:.2f}; "
        + "; ".join(f"{sz} after " + _fmt(errs["after"][sz]) for sz in ("150x450", "115x230")) + f"; both within 15 % to 50 deg: {both}")
    return res


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(sys.argv[1] if len(sys.argv) > 1 else ROOT / "results" / "diagnosis" / "real"),
                     indent=1, default=float))
