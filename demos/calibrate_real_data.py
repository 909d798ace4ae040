# # Calibrating material cards to measured curves, with the virtual tests in the loop
#
# A forming simulation is only as good as its material card. This demo fits two cards to
# curves measured by others (none of the data was produced by this project) and checks each
# against an independent result:
#
# 1. the **in-plane shear law** of a woven fabric from a bias-extension test, with the FE
#    bias-extension test in the loop;
# 2. the **central-zone shear angle** of the bias-extension simulation against the ideal
#    pin-joint kinematics;
# 3. a **nonlinear bending law** from a moment-curvature curve, then a cantilever under its
#    own weight with the fitted law, compared with the heavy elastica of the same law and
#    evaluated as a camera would (the image-based bending test).
#
# ## The data
#
# From `../shared/data/real/` (its README gives the sources; the demo stops with a message
# when the folder is absent):
#
# * `bias_extension_twintex_150x450.csv`: bias-extension test of the plain-weave glass/PP
#   Twintex (743 g/m^2, 1.2 mm), specimen 150 x 450 mm, crosshead displacement (mm) vs force
#   (N); digitised by E. Guzman-Maldonado (repository guzmalalo/bias_test) from Fig. 38 of
#   Cao et al., "Characterization of mechanical behavior of woven fabrics: experimental
#   methods and benchmark results", Composites Part A 39 (2008) 1037-1053.
# * `bending_moment_curvature_binder_fabric.csv`: moment per unit width (N m/m) vs curvature
#   (1/m) of a binder-stabilised biaxial fabric ply (about 1 mm thick); repository
#   CraCS-research-group/nonlinear-preform-model (MIT), file
#   parameter_identification/characterised_properties/moment_curv.csv; Broberg, Lindgaard,
#   Thompson, Belnoue, Hallett, Bak (Aalborg University / University of Bristol). The
#   cantilever uses the specimen of that repository's examples/model_cantilever.inp: 250 mm
#   overhang, 50 mm wide, 1 mm thick, 1385 g/m^2.
#
# ```bash
# python demos/calibrate_real_data.py               # 10 mm bias-extension mesh, about 1 min
# mpirun -n 2 python demos/calibrate_real_data.py   # FE Jacobian columns on both ranks
# DRAPE_DEMO_QUICK=1 python demos/calibrate_real_data.py   # 20 mm mesh, 2 FE corrections (tests)
# ```
#
# Results (cards, JSON reports, PNG figures) go to `results/calibration/` under the working
# directory. Units: mm, N, s, MPa, degrees Celsius; curvature in 1/mm, moment per width in
# N mm/mm (= N).

# +
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
from mpi4py import MPI

from drape_fenicsx.bending_laws import LinearMoment, NonlinearBending, TabulatedMoment
from drape_fenicsx.calibration.card import card_from_woven, card_text, validate_card
from drape_fenicsx.calibration.core import CalibrationProblem, Dataset, calibrate, relative_noise
from drape_fenicsx.calibration.fe_refine import fe_refine
from drape_fenicsx.calibration.laws import ShearTable, SofteningBendingLaw
from drape_fenicsx.calibration.models import BiasExtensionModel, IdealBiasExtensionModel, MomentCurvatureModel
from drape_fenicsx.calibration.report import plot_correlation, plot_fit, plot_shear_law, write_json
from drape_fenicsx.characterisation import bias_extension as be
from drape_fenicsx.characterisation import cantilever as cl
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric

comm = MPI.COMM_WORLD
root = comm.rank == 0
REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "real"
OUT = Path("results").resolve() / "calibration"
quick = os.environ.get("DRAPE_DEMO_QUICK") == "1" or "--quick" in sys.argv[1:]
if not SHARED.is_dir():
    if root:
        print(f"{SHARED} is not available: this demo needs the measured curves of ../shared/data/real")
    sys.exit(4)
if root:
    OUT.mkdir(parents=True, exist_ok=True)
BIAS_SOURCE = ("Cao et al., Composites A 39 (2008) 1037-1053, Fig. 38, digitised by E. Guzman-Maldonado "
               "(guzmalalo/bias_test, test_data/glass_plain_150_450.csv)")
BEND_SOURCE = ("Broberg et al., Aalborg University / University of Bristol; CraCS-research-group/"
               "nonlinear-preform-model (MIT), parameter_identification/characterised_properties/moment_curv.csv")
t_start = time.perf_counter()


def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as p

    return p
# -

# ## 1. The woven shear law from the bias-extension curve
#
# The model is the FE bias-extension test (`characterisation.BiasExtensionTest` through
# `calibration.BiasExtensionModel`): the fibre tension of the Twintex card of
# `demos/hemisphere.toml` (2000 N/mm, yarns buckle in compression), a piecewise-linear shear
# table tau(gamma) whose monotone increments are the parameters, and a constant force offset
# (the curve starts at 0.2 N at zero displacement, which no shear law can produce).
#
# The noise model is digitising a figure (about 0.05 N) plus 2 % of the force for specimen
# scatter; it sets the relative weights, the level is estimated from the residuals. The
# knots are dense at small angles (steep initial rise, then a plateau) and reach the largest
# ideal angle of the test (56 deg; locking of this weave starts near 45 deg).

# +
W, H = 150.0, 450.0
d, F = np.loadtxt(SHARED / "bias_extension_twintex_150x450.csv", delimiter=",", skiprows=1).T
data = Dataset("Twintex 150 x 450 bias extension", d, F, sigma=relative_noise(F, 0.02, 0.05),
               x_label="crosshead displacement (mm)", y_label="force (N)", source=BIAS_SOURCE)
g_max = math.degrees(float(be.ideal_shear_angle(d.max(), W, H)))
knots = [3.0, 6.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, round(g_max, 1)]
shear = ShearTable(knots, initial_tau=np.linspace(0.002, 0.05, len(knots)), monotone=True)
base = WovenFabric((FibreTension(2000.0, 0.01), FibreTension(2000.0, 0.01)), ShearLaw((0.01,)), name="twintex")
# -

# The start point is the closed-form pin-joint model of the same test (microseconds per
# evaluation). The FE test differs from it by a small, slowly varying correction (the FE
# net's zone A is not uniform), so the FE fit is a defect correction: one FE run gives the
# correction, a closed-form fit with that correction gives the next point, until the
# parameters move by less than 0.1 of their standard uncertainty (`calibration.fe_refine`).
# The uncertainties come from the FE Jacobian at the optimum; under `mpirun` its columns run
# on all ranks at once, each rank with its own serial copy of the test.

# +
t0 = time.perf_counter()
ideal = IdealBiasExtensionModel(shear, W, H, d, force_offset=True, offset_initial=0.2)
res_ideal = calibrate(CalibrationProblem(ideal.parameters, [data], ideal, rel_step=1e-4), noise="residuals")
t_ideal = time.perf_counter() - t0

h = 20.0 if quick else 10.0
fe = BiasExtensionModel(base, shear, W, H, d, element_size_mm=h, force_offset=True, thickness_mm=1.2, comm=comm)
problem = CalibrationProblem(fe.parameters, [data], fe, rel_step=1e-3)
t0 = time.perf_counter()
res = fe_refine(problem, ideal, res_ideal.values, noise="residuals", max_fe_runs=2 if quick else 8, comm=comm,
                free_columns=fe.fe_free_columns, log=print if root else None)
t_fe = time.perf_counter() - t0
# -

# How good is the fit, over the whole curve and per range of the (ideal) shear angle? The
# fitted law with its 95 % band is propagated from the parameter covariance.

# +
gam = np.degrees(be.ideal_shear_angle(d, W, H))
by_range = {}
for lo, hi in ((0, 12), (12, 30), (30, 45), (45, 90)):
    sel = (gam >= lo) & (gam < hi)
    e = res.predictions[sel] - F[sel]
    by_range[f"{lo}-{hi} deg"] = {"points": int(sel.sum()), "rms_N": float(np.sqrt(np.mean(e**2))),
                                  "mean_rel_error": float(np.mean(e / F[sel])),
                                  "max_rel_error": float(np.max(np.abs(e / F[sel])))}
k = len(shear.parameters)
tau, tau_std, _ = res.propagate(lambda p: shear.tau(np.asarray(p)[:k]))
# the FE test at the fitted law, with a shear map near 30 deg, for step 2
final = fe.run(res.values, snapshots_mm=[float(d[np.argmin(np.abs(gam - 30.0))])])
# -

# ## 2. Kinematics: the central zone against the pin-joint angle
#
# Cao et al. report that optical shear angles in zone A agree with the ideal kinematic angle
# within 5 deg up to about 30 deg. In this first-gradient model zone A is not uniform (less
# shear at its centre, more at its apexes), so the table lists the centre and the zone mean.

# +
kin = final.ideal_shear_deg
A, B, C = (final.zone_mean_deg[z] for z in (be.ZONE_A, be.ZONE_B, be.ZONE_C))
rows = []
for target in (5.0, 10.0, 20.0, 30.0, 40.0, 50.0):
    i = int(np.argmin(np.abs(kin - target)))
    rows.append({"displacement_mm": float(final.displacement_mm[i]), "ideal_deg": float(kin[i]),
                 "zone_A_mean_deg": float(A[i]), "centre_deg": float(final.centre_deg[i]),
                 "zone_B_mean_deg": float(B[i]), "zone_C_mean_deg": float(C[i]),
                 "centre_minus_ideal_deg": float(final.centre_deg[i] - kin[i])})
upto30 = kin <= 30.5
kinematics = {"table": rows,
              "max_abs_centre_minus_ideal_deg_up_to_30": float(np.max(np.abs(final.centre_deg - kin)[upto30])),
              "max_abs_zoneA_minus_ideal_deg_up_to_30": float(np.max(np.abs(A - kin)[upto30])),
              "centre_window_mm": final.centre_window_mm}
# -

# The card: the Twintex card with the fitted shear table; fibre tension and bending are the
# values of the hemisphere demo, not calibrated here, and the card says so. Rank 0 writes.

# +
card = card_from_woven(base, shear_card=shear.card(res.values[:k]))
card["bending"] = {"D1_Nmm": 5.0, "D2_Nmm": 5.0}
text = card_text("twintex", card, [
    "Twintex shear law fitted to the bias-extension curve of " + BIAS_SOURCE,
    f"FE bias-extension test in the loop ({h:g} mm crossed mesh); R^2 = {res.dataset_stats[0]['r2']:.5f}, "
    f"RMS = {res.dataset_stats[0]['rms']:.3f} N over {F.size} points",
    "fibre tension and bending: the values of demos/hemisphere.toml (not calibrated here)",
    "a fitted force offset of %.3f N (preload) is not part of the card" % res.values[k]])
validate_card(text)
shear_report = {"source": BIAS_SOURCE, "specimen_mm": [W, H], "mesh_mm": h, "law": "monotone shear table",
                "knots_deg": knots, "tau_N_per_mm": tau, "tau_std_N_per_mm": tau_std,
                "fe_fit": res.to_dict(), "closed_form_fit": res_ideal.to_dict(), "fit_by_shear_range": by_range,
                "time_s": {"closed_form_fit": t_ideal, "fe_fit": t_fe, "fe_runs": res.optimizer["fe_runs"]},
                "kinematics": kinematics}
if root:
    (OUT / "twintex_card.toml").write_text(text)
    write_json(OUT / "twintex_bias_report.json", shear_report)
    plot_fit(problem, res, OUT / "twintex_bias_fit.png", title="Twintex bias extension (FE in the loop)")
    plot_correlation(res, OUT / "twintex_bias_correlation.png")
    gg = np.linspace(0, g_max, 200)
    plot_shear_law(shear, res, OUT / "twintex_shear_law.png", g_max,
                   reference=("closed-form pin-joint fit", gg, shear.stress(res_ideal.values[:k], np.radians(gg))),
                   title="Twintex shear law tau(gamma) (95 % band)")
    be.plot_bias_extension(final, OUT / "twintex_bias_zones.png", title="Twintex 150 x 450: FE at the fitted law")
# -

# ## 3. The nonlinear bending law from the moment-curvature curve
#
# Here the curve is already material-level, so the law itself is the model: a softening
# law M(kappa) whose stiffness falls from D0 to D_inf around a critical curvature kappa_c
# (fibre-placement and preform papers use this shape for binder-stabilised fabrics).

# +
raw = np.loadtxt(SHARED / "bending_moment_curvature_binder_fabric.csv", delimiter=",", skiprows=1)
kappa = raw[:, 0] * 1e-3   # 1/m -> 1/mm
M = raw[:, 1] * 1.0        # N m/m = N = N mm/mm
bdata = Dataset("binder fabric moment-curvature", kappa, M, x_label="curvature (1/mm)",
                y_label="moment per unit width (N mm/mm)", source=BEND_SOURCE)
law = SofteningBendingLaw(D0=100.0, D_inf=5.0, kappa_c=2e-3, n=4.0)
bproblem = CalibrationProblem(law.parameters, [bdata], MomentCurvatureModel(law, kappa))
t0 = time.perf_counter()
bres = calibrate(bproblem)
t_bfit = time.perf_counter() - t0
soft = law.law(bres.values)
# -

# The independent check: the 250 x 50 mm cantilever of the CraCS example, clamped, under
# its own weight, with three laws: the fitted softening law, the characterised curve
# itself as a table, and a linear law with the initial stiffness D0 (what a linear card
# would predict: too stiff). Each FE shape is compared with the heavy elastica of the same
# law (an ODE solution, a different discretisation); the FE midline is then evaluated as a
# camera would see it (curvature and moment from the shape), which recovers the law.

# +
L, b, aw = 250.0, 50.0, 1385.0
w = cl.weight_per_area(aw)
laws = {"fitted softening law": soft, "characterised table": TabulatedMoment(tuple(kappa), tuple(M)),
        "linear, D0 of the fit": LinearMoment(soft.D0)}
shapes, runs = {}, {}
for name, mlaw in laws.items():
    mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.01,)),
                      bending=NonlinearBending(mlaw, mlaw))
    t0 = time.perf_counter()
    r = cl.CantileverTest(mat, L, b, aw, thickness_mm=1.0, element_size_mm=10.0 if quick else 5.0,
                          increments=8 if quick else 12, comm=comm).run()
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
r_soft = shapes["fitted softening law"][0]
mc = cl.moment_curvature_from_midline(r_soft.midline_x, r_soft.midline_z, w)
# -

# The figure: the shapes (FE solid, elastica dotted) and the moment-curvature curve of the
# data, of the fitted law, and as read off the FE midline. Then the bending card (tension and
# shear are placeholders and the card says so).

# +
if root:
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
    plot_fit(bproblem, bres, OUT / "binder_bending_fit.png", title="binder fabric bending")
    plot_correlation(bres, OUT / "binder_bending_correlation.png")

bend_card = {"warp": law.card(bres.values), "weft": law.card(bres.values)}
bcard = {"type": "woven_nonlinear_bending",
         "tension_warp": {"stiffness_N_per_mm": 1000.0, "compression_factor": 0.01},
         "tension_weft": {"stiffness_N_per_mm": 1000.0, "compression_factor": 0.01},
         "shear": {"polynomial_N_per_mm": [0.01]}, "bending": bend_card}
btext = card_text("binder_fabric", bcard, [
    "softening bending law fitted to the moment-curvature curve of " + BEND_SOURCE,
    f"R^2 = {bres.dataset_stats[0]['r2']:.5f}, RMS = {bres.dataset_stats[0]['rms']:.4f} N mm/mm over {M.size} points",
    "tension and shear are placeholders (not characterised here); one measured direction -> warp = weft",
    "loads when drape_fenicsx.bending_laws is imported (registers type woven_nonlinear_bending)"])
validate_card(btext)
bend_report = {"source": BEND_SOURCE, "units": "kappa 1/mm (data 1/m x 1e-3), M N mm/mm (data N m/m x 1)",
               "fit": bres.to_dict(), "fit_time_s": t_bfit,
               "cantilever": {"length_mm": L, "width_mm": b, "areal_weight_g_m2": aw, "weight_N_mm2": w,
                              "specimen_source": "CraCS-research-group/nonlinear-preform-model examples/"
                                                 "model_cantilever.inp (250 x 50 x 1 mm, 1385 kg/m^3)",
                              "runs": runs}}
if root:
    (OUT / "binder_fabric_card.toml").write_text(btext)
    write_json(OUT / "binder_bending_report.json", bend_report)
# -

# ## Summary
#
# One JSON with the figures a user checks first, and the commit of the engine that made
# them. The last line is what the tests read.

# +
def engine_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


summary = {
    "twintex_shear": {"R2": res.dataset_stats[0]["r2"], "rms_N": res.dataset_stats[0]["rms"],
                      "parameters": res.to_dict()["parameters"], "by_range": by_range, "kinematics": kinematics,
                      "time_s": shear_report["time_s"]},
    "binder_bending": {"R2": bres.dataset_stats[0]["r2"], "rms": bres.dataset_stats[0]["rms"],
                       "parameters": bres.to_dict()["parameters"],
                       "cantilever": {n: {kk: v for kk, v in r.items() if kk != "midline"} for n, r in runs.items()}},
    "wall_time_s": time.perf_counter() - t_start, "ranks": comm.size, "engine_commit": engine_commit()}
if root:
    write_json(OUT / "summary.json", summary)
    soft_run = runs["fitted softening law"]
    print(f"twintex R2 {summary['twintex_shear']['R2']:.5f}, binder R2 {summary['binder_bending']['R2']:.5f}, "
          f"centre - ideal up to 30 deg {kinematics['max_abs_centre_minus_ideal_deg_up_to_30']:.2f} deg, "
          f"cantilever tip {soft_run['tip_deflection_mm']:.2f} mm (elastica "
          f"{soft_run['elastica_tip_deflection_mm']:.2f} mm), {summary['wall_time_s']:.0f} s on {comm.size} rank(s)")
    print(f"results in {OUT}")
# -
