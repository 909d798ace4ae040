"""Calibrating material cards to measured curves with the virtual tests in the loop.

Run:  .venv/bin/python demos/calibrate_real_data.py  [--quick]
Writes results/calibration/ (cards, JSON reports, PNG plots); about 6 min serial (measured;
longer on a loaded 2-core machine; ``--quick``: 15 mm bias-extension mesh, about 2x faster).

Data (../shared/data/real, see ../shared/README.md; none of it produced by this project):

* ``bias_extension_twintex_150x450.csv`` - bias-extension test of the plain-weave glass/PP
  Twintex (743 g/m^2, 1.2 mm), specimen 150 x 450 mm, crosshead displacement [mm] vs force
  [N]; digitised by E. Guzman-Maldonado (repository guzmalalo/bias_test) from Fig. 38 of
  Cao et al., "Characterization of mechanical behavior of woven fabrics: experimental methods
  and benchmark results", Composites Part A 39 (2008) 1037-1053.
* ``bending_moment_curvature_binder_fabric.csv`` - moment per unit width [N m/m] vs curvature
  [1/m] of a binder-stabilised biaxial fabric ply (about 1 mm thick); repository
  CraCS-research-group/nonlinear-preform-model (MIT), file
  parameter_identification/characterised_properties/moment_curv.csv; Broberg, Lindgaard,
  Thompson, Belnoue, Hallett, Bak (Aalborg University / University of Bristol).
  The cantilever below uses the specimen of that repository's examples/model_cantilever.inp:
  250 mm overhang, 50 mm wide, 1 mm thick, density 1385 kg/m^3 (1385 g/m^2).

The three steps:

1. Woven shear law from the bias-extension curve. The model is the FE bias-extension test
   (``characterisation.BiasExtensionTest`` through ``calibration.BiasExtensionModel``): the
   Twintex card's fibre tension, a piecewise-linear shear table tau(gamma) with monotone
   increments as parameters, plus a constant force offset (the curve starts at 0.2 N at zero
   displacement, which no shear law can produce). The start point comes from the closed-form
   pin-joint model (microseconds per evaluation); the FE fit then corrects it.
2. Nonlinear bending law from the moment-curvature curve (the law itself is the model; the
   curve is already material-level), then a cantilever under its own weight with the fitted
   law, checked against the heavy elastica of the same law and evaluated like an image
   (the fibre-placement paper, section 3.3).
3. The central-zone shear angle of the bias-extension simulation against the ideal pin-joint
   kinematics (Cao et al.: the kinematic angle agrees with optical measurements within 5 deg
   up to about 30 deg).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import drape_fenicsx  # noqa: F401  (backend before dolfinx)
from drape_fenicsx.bending_laws import LinearMoment, NonlinearBending, TabulatedMoment
from drape_fenicsx.calibration.core import CalibrationProblem, Dataset, calibrate, relative_noise
from drape_fenicsx.calibration.laws import ShearTable, SofteningBendingLaw
from drape_fenicsx.calibration.models import BiasExtensionModel, IdealBiasExtensionModel, MomentCurvatureModel
from drape_fenicsx.calibration.card import card_from_woven, card_text, validate_card
from drape_fenicsx.calibration.report import plot_correlation, plot_fit, plot_shear_law, write_json
from drape_fenicsx.characterisation import bias_extension as be
from drape_fenicsx.characterisation import cantilever as cl
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "real"
OUT = REPO / "results" / "calibration"
BIAS_SOURCE = ("Cao et al., Composites A 39 (2008) 1037-1053, Fig. 38, digitised by E. Guzman-Maldonado "
               "(guzmalalo/bias_test, test_data/glass_plain_150_450.csv)")
BEND_SOURCE = ("Broberg et al., Aalborg University / University of Bristol; CraCS-research-group/"
               "nonlinear-preform-model (MIT), parameter_identification/characterised_properties/moment_curv.csv")


def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as p

    return p


# =============================================================================== 1. shear law
def twintex_base() -> WovenFabric:
    """Fibre tension of the Twintex card of demos/hemisphere.toml (2000 N/mm, yarns buckle)."""
    return WovenFabric((FibreTension(2000.0, 0.01), FibreTension(2000.0, 0.01)), ShearLaw((0.01,)), name="twintex")


def calibrate_shear(quick: bool) -> dict:
    W, H = 150.0, 450.0
    d, F = np.loadtxt(SHARED / "bias_extension_twintex_150x450.csv", delimiter=",", skiprows=1).T
    # Noise model: digitising a figure (about 0.05 N) plus 2 % of the force for specimen
    # scatter; these set relative weights, the level is estimated from the residuals.
    data = Dataset("Twintex 150 x 450 bias extension", d, F, sigma=relative_noise(F, 0.02, 0.05),
                   x_label="crosshead displacement (mm)", y_label="force (N)", source=BIAS_SOURCE)
    # Knots: dense at small angles (steep initial rise, then a plateau), up to the largest
    # ideal angle of the test (56 deg; locking of this weave starts near 45 deg).
    g_max = math.degrees(float(be.ideal_shear_angle(d.max(), W, H)))
    knots = [3.0, 6.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, round(g_max, 1)]
    shear = ShearTable(knots, initial_tau=np.linspace(0.002, 0.05, len(knots)), monotone=True)

    t0 = time.perf_counter()
    ideal = IdealBiasExtensionModel(shear, W, H, d, force_offset=True, offset_initial=0.2)
    res_ideal = calibrate(CalibrationProblem(ideal.parameters, [data], ideal, rel_step=1e-4), noise="residuals")
    t_ideal = time.perf_counter() - t0

    h = 15.0 if quick else 10.0
    fe = BiasExtensionModel(twintex_base(), shear, W, H, d, element_size_mm=h, force_offset=True,
                            thickness_mm=1.2)
    problem = CalibrationProblem(fe.parameters, [data], fe, rel_step=1e-3)
    t0 = time.perf_counter()
    res = calibrate(problem, noise="residuals", x0=res_ideal.values, max_nfev=8)
    t_fe = time.perf_counter() - t0

    # fit quality over the whole curve and per range of the (ideal) shear angle
    gam = np.degrees(be.ideal_shear_angle(d, W, H))
    ranges = {}
    for lo, hi in ((0, 12), (12, 30), (30, 45), (45, 90)):
        sel = (gam >= lo) & (gam < hi)
        e = res.predictions[sel] - F[sel]
        ranges[f"{lo}-{hi} deg"] = {"points": int(sel.sum()), "rms_N": float(np.sqrt(np.mean(e**2))),
                                    "mean_rel_error": float(np.mean(e / F[sel])),
                                    "max_rel_error": float(np.max(np.abs(e / F[sel])))}
    k = len(shear.parameters)
    tau, tau_std, _ = res.propagate(lambda p: shear.tau(np.asarray(p)[:k]))

    # the FE test at the fitted law, with shear maps, for the kinematics comparison (step 3)
    final = fe.run(res.values, snapshots_mm=[float(d[np.argmin(np.abs(gam - 30.0))])])
    OUT.mkdir(parents=True, exist_ok=True)
    plot_fit(problem, res, OUT / "twintex_bias_fit.png", title="Twintex bias extension (FE in the loop)")
    plot_correlation(res, OUT / "twintex_bias_correlation.png")
    plot_shear_law(shear, res, OUT / "twintex_shear_law.png", g_max,
                   reference=("closed-form pin-joint fit", np.linspace(0, g_max, 200),
                              shear.stress(res_ideal.values[:k], np.radians(np.linspace(0, g_max, 200)))),
                   title="Twintex shear law tau(gamma) (95 % band)")
    be.plot_bias_extension(final, OUT / "twintex_bias_zones.png", title="Twintex 150 x 450: FE at the fitted law")

    base = twintex_base()
    card = card_from_woven(base, shear_card=shear.card(res.values[:k]))
    card["bending"] = {"D1_Nmm": 5.0, "D2_Nmm": 5.0}  # not calibrated here: the hemisphere card's value
    text = card_text("twintex", card, [
        "Twintex shear law fitted to the bias-extension curve of " + BIAS_SOURCE,
        f"FE bias-extension test in the loop ({h:g} mm crossed mesh); R^2 = {res.dataset_stats[0]['r2']:.5f}, "
        f"RMS = {res.dataset_stats[0]['rms']:.3f} N over {F.size} points",
        "fibre tension and bending: the values of demos/hemisphere.toml (not calibrated here)",
        "a fitted force offset of %.3f N (preload) is not part of the card" % res.values[k]])
    validate_card(text)
    (OUT / "twintex_card.toml").write_text(text)
    report = {"source": BIAS_SOURCE, "specimen_mm": [W, H], "mesh_mm": h, "law": "monotone shear table",
              "knots_deg": knots, "tau_N_per_mm": tau, "tau_std_N_per_mm": tau_std,
              "fe_fit": res.to_dict(), "closed_form_fit": res_ideal.to_dict(), "fit_by_shear_range": ranges,
              "time_s": {"closed_form_fit": t_ideal, "fe_fit": t_fe,
                         "fe_runs": fe.runs, "fe_run_mean_s": res.optimizer["model_time_s"] / max(res.optimizer["model_evaluations"], 1)},
              "kinematics": kinematics_comparison(final)}
    write_json(OUT / "twintex_bias_report.json", report)
    return report


def kinematics_comparison(result) -> dict:
    """Step 3: FE zone-A mean and centre vs the ideal pin-joint angle, and the zone pattern."""
    kin = result.ideal_shear_deg
    A, B, C = (result.zone_mean_deg[z] for z in (be.ZONE_A, be.ZONE_B, be.ZONE_C))
    rows = []
    for target in (5.0, 10.0, 20.0, 30.0, 40.0, 50.0):
        i = int(np.argmin(np.abs(kin - target)))
        rows.append({"displacement_mm": float(result.displacement_mm[i]), "ideal_deg": float(kin[i]),
                     "zone_A_mean_deg": float(A[i]), "centre_deg": float(result.centre_deg[i]),
                     "zone_B_mean_deg": float(B[i]), "zone_C_mean_deg": float(C[i]),
                     "centre_minus_ideal_deg": float(result.centre_deg[i] - kin[i])})
    upto30 = kin <= 30.5
    return {"table": rows,
            "max_abs_centre_minus_ideal_deg_up_to_30": float(np.max(np.abs(result.centre_deg - kin)[upto30])),
            "max_abs_zoneA_minus_ideal_deg_up_to_30": float(np.max(np.abs(A - kin)[upto30])),
            "centre_window_mm": result.centre_window_mm,
            "note": "Cao et al. (2008): optical shear angles agree with the kinematic angle within 5 deg up to "
                    "about 30 deg. In this first-gradient model zone A is not uniform (less shear at its centre, "
                    "more at its apexes), see characterisation/bias_extension.py."}


# =============================================================================== 2. bending law
def calibrate_bending() -> dict:
    raw = np.loadtxt(SHARED / "bending_moment_curvature_binder_fabric.csv", delimiter=",", skiprows=1)
    kappa = raw[:, 0] * 1e-3   # 1/m -> 1/mm
    M = raw[:, 1] * 1.0        # N m/m = N = N mm/mm
    data = Dataset("binder fabric moment-curvature", kappa, M, x_label="curvature (1/mm)",
                   y_label="moment per unit width (N mm/mm)", source=BEND_SOURCE)
    law = SofteningBendingLaw(D0=100.0, D_inf=5.0, kappa_c=2e-3, n=4.0)
    problem = CalibrationProblem(law.parameters, [data], MomentCurvatureModel(law, kappa))
    t0 = time.perf_counter()
    res = calibrate(problem)
    t_fit = time.perf_counter() - t0
    plot_fit(problem, res, OUT / "binder_bending_fit.png", title="binder fabric bending")
    plot_correlation(res, OUT / "binder_bending_correlation.png")
    soft = law.law(res.values)
    table = TabulatedMoment(tuple(kappa), tuple(M))  # the characterised curve itself, as a table law

    # cantilever of the CraCS example: 250 x 50 mm, 1385 g/m^2, clamped, own weight
    L, b, aw = 250.0, 50.0, 1385.0
    w = cl.weight_per_area(aw)
    shapes, runs = {}, {}
    laws = {"fitted softening law": soft, "characterised table": table, "linear, D0 of the fit": LinearMoment(soft.D0)}
    for name, mlaw in laws.items():
        mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.01,)),
                          bending=NonlinearBending(mlaw, mlaw))
        t0 = time.perf_counter()
        r = cl.CantileverTest(mat, L, b, aw, thickness_mm=1.0, element_size_mm=5.0, increments=12).run()
        ref = cl.heavy_elastica(L, w, mlaw, n_nodes=401)
        z_ref = np.interp(r.midline_x, ref["x"], ref["z"])
        runs[name] = {"tip_deflection_mm": float(r.tip_deflection_mm[-1]), "tip_x_mm": float(r.midline_x[-1]),
                      "chord_angle_deg": float(r.chord_angle_deg[-1]),
                      "elastica_tip_deflection_mm": float(-ref["z"][-1]),
                      "max_midline_difference_to_elastica_mm": float(np.abs(r.midline_z - z_ref).max()),
                      "peirce_flexural_rigidity_Nmm": r.peirce_flexural_rigidity_Nmm,
                      "image_based_stiffness_Nmm_10_60pct": r.image_based_stiffness_Nmm,
                      "clamp_moment_Nmm_per_mm": float(ref["M"][0]), "clamp_curvature_per_mm": float(ref["kappa"][0]),
                      "midline": {"x_mm": r.midline_x, "z_mm": r.midline_z},
                      "time_s": time.perf_counter() - t0, "stats": r.stats}
        shapes[name] = (r, ref)
    # the image-based evaluation of the FE midline (what a camera would see) vs the data
    r_soft = shapes["fitted softening law"][0]
    mc = cl.moment_curvature_from_midline(r_soft.midline_x, r_soft.midline_z, w)

    p = plt()
    fig, ax = p.subplots(1, 2, figsize=(12, 4.5))
    for j, (name, (r, ref)) in enumerate(shapes.items()):
        ax[0].plot(r.midline_x, r.midline_z, "-", color=f"C{j}", label=f"FE, {name}")
        ax[0].plot(ref["x"], ref["z"], ":", color=f"C{j}", lw=2)
    ax[0].plot([], [], "k:", label="heavy elastica (same law)")
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("x (mm)")
    ax[0].set_ylabel("z (mm)")
    ax[0].set_title("cantilever 250 x 50 mm, 1385 g/m$^2$, own weight", fontsize=10)
    ax[0].legend(fontsize=7)
    sel = (mc["s"] > 0.02 * L) & (mc["s"] < 0.9 * L)
    ax[1].plot(kappa, M, "o", ms=3, color="0.5", label="characterised (data)")
    kk = np.linspace(0, kappa.max(), 300)
    ax[1].plot(kk, soft.moment(kk), "C0", label="fitted softening law")
    ax[1].plot(mc["kappa"][sel], mc["M"][sel], "C3.", ms=3, label="image-based, from the FE midline")
    ax[1].set_xlabel("curvature (1/mm)")
    ax[1].set_ylabel("moment per unit width (N mm/mm)")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "binder_cantilever.png", dpi=110)
    p.close(fig)

    bend_card = {"warp": law.card(res.values), "weft": law.card(res.values)}
    card = {"type": "woven_nonlinear_bending",
            "tension_warp": {"stiffness_N_per_mm": 1000.0, "compression_factor": 0.01},
            "tension_weft": {"stiffness_N_per_mm": 1000.0, "compression_factor": 0.01},
            "shear": {"polynomial_N_per_mm": [0.01]}, "bending": bend_card}
    text = card_text("binder_fabric", card, [
        "softening bending law fitted to the moment-curvature curve of " + BEND_SOURCE,
        f"R^2 = {res.dataset_stats[0]['r2']:.5f}, RMS = {res.dataset_stats[0]['rms']:.4f} N mm/mm over {M.size} points",
        "tension and shear are placeholders (not characterised here); one measured direction -> warp = weft",
        "loads when drape_fenicsx.bending_laws is imported (registers type woven_nonlinear_bending)"])
    validate_card(text)
    (OUT / "binder_fabric_card.toml").write_text(text)
    report = {"source": BEND_SOURCE, "units": "kappa 1/mm (data 1/m x 1e-3), M N mm/mm (data N m/m x 1)",
              "fit": res.to_dict(), "fit_time_s": t_fit,
              "cantilever": {"length_mm": L, "width_mm": b, "areal_weight_g_m2": aw, "weight_N_mm2": w,
                             "specimen_source": "CraCS-research-group/nonlinear-preform-model examples/"
                                                "model_cantilever.inp (250 x 50 x 1 mm, 1385 kg/m^3)",
                             "runs": runs}}
    write_json(OUT / "binder_bending_report.json", report)
    return report


def engine_version() -> dict:
    """Commit of the engine these numbers came from (the working tree may hold edits)."""
    import subprocess

    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=30).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"commit": git("rev-parse", "HEAD"), "modified_files": git("status", "--short", "--untracked-files=no")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="coarser bias-extension mesh (15 mm)")
    args = ap.parse_args()
    if not SHARED.is_dir():
        raise SystemExit(f"{SHARED} is not available")
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bending = calibrate_bending()
    shear = calibrate_shear(args.quick)
    summary = {
        "twintex_shear": {"R2": shear["fe_fit"]["datasets"][0]["r2"], "rms_N": shear["fe_fit"]["datasets"][0]["rms"],
                          "parameters": shear["fe_fit"]["parameters"], "by_range": shear["fit_by_shear_range"],
                          "kinematics": shear["kinematics"], "time_s": shear["time_s"]},
        "binder_bending": {"R2": bending["fit"]["datasets"][0]["r2"], "rms": bending["fit"]["datasets"][0]["rms"],
                           "parameters": bending["fit"]["parameters"],
                           "cantilever": {k: {kk: v for kk, v in r.items() if kk != "midline"}
                                          for k, r in bending["cantilever"]["runs"].items()}},
        "wall_time_s": time.perf_counter() - t0, "engine": engine_version()}
    write_json(OUT / "summary.json", summary)
    print(json.dumps({"twintex R2": summary["twintex_shear"]["R2"], "binder R2": summary["binder_bending"]["R2"],
                      "wall_time_s": summary["wall_time_s"]}, indent=1))
    print(f"results in {OUT}")


if __name__ == "__main__":
    main()
