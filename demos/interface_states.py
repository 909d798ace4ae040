# # Interface physics on part level: infiltration state and temperature
#
# How much do the plies of a formed part slide over each other, and does it matter what is
# between them? This demo forms the same two-ply woven stack four times over the hemisphere
# tools of `demos/hemisphere.toml`, changing only the ply-ply interface law, and compares
# inter-ply slip, draw-in and punch force. The wet-moulding paper shows that the infiltration
# state of the interface (dry, or wetted by resin of 20 to 250 mPas) changes the relative
# slip; the fibre-placement paper that the ply-ply friction of a thermoplastic stack depends
# on temperature.
#
# | run | ply-ply interface |
# |---|---|
# | `dry` | penalty + Cross-Coulomb law of the wet-moulding paper, preset "dry" |
# | `250 mPas` | the same law, preset "250 mPas" (fully wetted) |
# | `160 C` | Coulomb mu(T, v) table of the fibre-placement paper at a uniform 160 C |
# | `120 C` | the same table at 120 C (higher, rate-dependent friction) |
#
# ## The interface laws
#
# A slave node of the upper ply at gap g above the lower ply's surface (normal n_m) slides by
# s over the increment (tangential part of the relative motion). The Cross-Coulomb law has an
# adhesive normal traction and a critical shear stress with a rate term,
#
# $$ p = -c_n g - d_n \dot g \;(g < 0), \qquad
#    \tau_c = \mu\,\langle p\rangle + \eta(r)\,r, \qquad
#    \eta(r) = \eta_\infty + \frac{\eta_0 - \eta_\infty}{1 + m\,r^{1-n}}, \quad r = |s|/\Delta t, $$
#
# the table law tau_c = mu(T, r) p interpolates measured friction coefficients over
# temperature and slip rate. Either gives the traction p n_m - tau_c s/sqrt(|s|^2 + eps^2)
# on the slave and its reaction on the master triangle (node-to-surface contact,
# `drape_fenicsx.ply_contact`).
#
# The mu(T, v) table is a documented placeholder (the paper's figure's numbers are not in its
# text), so the 160 C / 120 C difference shows the mechanism, not a measurement. The hemisphere
# (10 mm mesh, two 0.6 mm plies) stands in for the double dome to keep the four runs short.
#
# ```bash
# mpirun -n 2 python demos/interface_states.py [element_size_mm]
# DRAPE_DEMO_QUICK=1 python demos/interface_states.py     # 20 mm mesh, 15 mm stroke (tests)
# ```
#
# Units: mm, N, s, MPa, degrees Celsius.

# +
import json
import os
import sys
import time
from pathlib import Path

import drape_fenicsx  # noqa: F401
from mpi4py import MPI

from drape_fenicsx.case import load_case
from drape_fenicsx.case.build import build_simulation
from drape_fenicsx.errors import ConvergenceError

comm = MPI.COMM_WORLD
quick = os.environ.get("DRAPE_DEMO_QUICK") == "1"  # reduced size (tests): 20 mm mesh, 15 mm stroke
h = float(sys.argv[1]) if len(sys.argv) > 1 else (20.0 if quick else 10.0)
out = Path("results").resolve() / "interface_states"
base = load_case(Path(__file__).resolve().parent / "hemisphere.toml")
ply = base.plies[0]
base = base.updated({"mesh.element_size_mm": h,
                     "plies": [ply.model_copy(update={"name": "bottom", "thickness_mm": 0.6}),
                               ply.model_copy(update={"name": "top", "thickness_mm": 0.6,
                                                      "fibre_angles_deg": [90.0, 180.0]})],
                     # see demos/double_dome.toml: 0.01 mm made Newton crawl
                     "solver.friction_regularisation_mm": 0.05})
if quick:
    base = base.updated({"process.stroke_mm": 15.0, "tools.punch.motion.travel_mm": 15.0})
# -

# ## The four interface variants
#
# Only `[interfaces] ply_ply` and `[temperature]` change between the runs.

variants = {
    "dry": {"ply_ply": {"law": "cross_coulomb", "preset": "dry"}},
    "250 mPas": {"ply_ply": {"law": "cross_coulomb", "preset": "250 mPas"}},
    "160 C": {"ply_ply": {"law": "coulomb_table", "preset": "fibre_placement_placeholder"},
              "temperature": {"kind": "uniform", "value_C": 160.0}},
    "120 C": {"ply_ply": {"law": "coulomb_table", "preset": "fibre_placement_placeholder"},
              "temperature": {"kind": "uniform", "value_C": 120.0}},
}

# ## Run them and collect the per-ply figures

rows = []
for label, v in variants.items():
    folder = out / label.replace(" ", "_")
    case = base.updated({"name": "interface_" + label.replace(" ", "_"), "interfaces.ply_ply": v["ply_ply"],
                         "temperature": v.get("temperature"),
                         "output": {"directory": str(folder), "png": False, "vtx": False}})
    sim = build_simulation(case, comm, progress=False)
    t0 = time.perf_counter()
    try:
        summary = sim.run()
        status = "complete"
    except ConvergenceError:  # keep the variant in the table with the stroke it reached
        summary = sim.summary(time.perf_counter() - t0)  # its wall time, not 0
        summary["plies"] = []
        status = f"stopped at {summary['stroke_mm']:.1f} mm"
    # the upper ply carries the contact (slave) nodes, so its rows hold the inter-ply slip
    top = next((p for p in reversed(summary.get("plies", [])) if p.get("slip_net_max_mm") is not None), {})
    rows.append({"variant": label, "status": status, "peak_punch_force_N": summary["peak_tool_forces_N"]["punch"],
                 "draw_in_max_mm": summary["draw_in_max_mm"], "max_shear_deg": summary["max_shear_angle_deg"],
                 "slip_accumulated_max_mm": top.get("slip_accumulated_max_mm"), "slip_net_max_mm": top.get("slip_net_max_mm"),
                 "increments": summary["increments"], "wall_s": summary["wall_time_s"]})
    if comm.rank == 0:
        print(json.dumps(rows[-1]), flush=True)

# ## Report
#
# A markdown table and a bar chart of inter-ply slip and draw-in per variant (in the style of
# Fig. 5 of the wet-moulding paper), in `results/interface_states/report.md`.

if comm.rank == 0:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["peak_punch_force_N", "draw_in_max_mm", "max_shear_deg", "slip_accumulated_max_mm", "slip_net_max_mm"]
    lines = ["# Interface state and temperature: two-ply hemisphere", "",
             f"Element size {h:g} mm, {comm.size} rank(s). Slip figures are for the top ply against the bottom one.", "",
             "| variant | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    for r in rows:
        lines.append(f"| {r['variant']} ({r['status']}) | " + " | ".join("-" if r[k] is None else f"{r[k]:.3g}" for k in keys) + " |")
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    names = [r["variant"] for r in rows]
    ax[0].bar(names, [r["slip_net_max_mm"] or 0.0 for r in rows])
    ax[0].set_ylabel("max net inter-ply slip [mm]")
    ax[1].bar(names, [r["draw_in_max_mm"] for r in rows])
    ax[1].set_ylabel("max draw-in [mm]")
    fig.tight_layout()
    fig.savefig(out / "interface_states.png", dpi=120)
    lines += ["", "![slip and draw-in](interface_states.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))
