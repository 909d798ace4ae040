# # Wrinkle control: the wrinkling parameter against the corner-spring stiffness
#
# A woven blank pressed over a double-curved tool without a blank holder wrinkles in its
# flange; pulling the blank corners outwards suppresses it. The membrane-preforming report
# tries three ways (sec. 6.2): a force at each corner (its Fig. 25), springs attached to the
# corners (Fig. 26: free length 50 mm, no pretension, stiffness swept; the wrinkling falls
# with the stiffness and levels off) and blank holders on the corners (Fig. 28). This demo
# repeats the spring sweep: a woven 0/90 blank (160 x 160 mm) formed by a hemispherical punch
# (R 50 mm, stroke 35.5 mm, measured at 85 % of it as in the report) through a die opening
# (R 55 mm), corner springs of stiffness k (N/mm) holding the corners.
#
# ## What is measured and what is added
#
# The wrinkling parameter is the area-weighted difference between the ply's and the tool's
# modified mean curvature over the triangles i of the ply (`drape_fenicsx.postprocess.wrinkling`),
#
# $$ \zeta = \frac{1}{A}\sum_i A_i\, K^E_i \quad [1/\text{mm}]. $$
#
# A corner spring from node x to its anchor a adds the energy (shared by the nodes within
# 24 mm of the corner, so a single node is not torn out)
#
# $$ \Pi_k = \tfrac12 k\,(|x - a| - l_0)^2, \qquad l_0 = 50\ \text{mm}, $$
#
# a process add-on term of the model (`drape_fenicsx.processes.wrinkle_control`). The case is
# `demos/hemisphere.toml` changed by typed overrides (a 160 mm blank on 8 mm elements, no blank
# holder); the springs are passed to the builder. The sweep runs the independent forming runs
# side by side on sub-communicators: on 2 ranks two runs at a time
# (`drape_fenicsx.processes.sweep.parameter_sweep`), and plots zeta against k.
#
# ```bash
# mpirun -n 2 python demos/zeta_sweep.py            # k = 0, 5, 20, 50 N/mm
# mpirun -n 2 python demos/zeta_sweep.py 0 20       # any stiffness values
# DRAPE_DEMO_QUICK=1 python demos/zeta_sweep.py     # k = 0, 50 on 16 mm elements (tests)
# ```
#
# Units: mm, N, s, MPa.

# +
import json
import os
import sys
from pathlib import Path

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
from mpi4py import MPI

from drape_fenicsx.case import load_case
from drape_fenicsx.case.build import build_blank, build_simulation
from drape_fenicsx.postprocess.wrinkling import wrinkling_parameter
from drape_fenicsx.processes.sweep import parameter_sweep, plot_sweep
from drape_fenicsx.processes.wrinkle_control import corner_springs

comm = MPI.COMM_WORLD
quick = os.environ.get("DRAPE_DEMO_QUICK") == "1"
stiffness_values = [float(v) for v in sys.argv[1:]] or ([0.0, 50.0] if quick else [0.0, 5.0, 20.0, 50.0])
out = Path("results").resolve() / "zeta_sweep"
SIZE, H, STROKE, SPEED = 160.0, 16.0 if quick else 8.0, 35.5, 10.0
CORNER_RADIUS = 24.0  # mm: the nodes a corner spring is attached to
FORMED = 0.85  # zeta at 85 % of the stroke, as in the membrane-preforming report (sec. 6.2.1)
hemisphere = load_case(Path(__file__).resolve().parent / "hemisphere.toml")
case = hemisphere.updated({
    "mesh": {"size_x_mm": SIZE, "size_y_mm": SIZE, "element_size_mm": H},
    "tools": [hemisphere.tool("punch"), hemisphere.tool("die")],  # no blank holder: the flange wrinkles
    "process.stroke_mm": STROKE, "tools.punch.motion.travel_mm": STROKE, "tools.punch.motion.speed_mm_s": SPEED,
    "process.end_time_s": FORMED * STROKE / SPEED,
    "solver": {"initial_increment_s": 0.05, "min_increment_s": 1e-4, "max_increment_s": 0.1,
               "damping_Ns_per_mm3": 1e-6, "relaxed_residual_N": 0.0}})
# -

# ## One forming run
#
# The corner springs (`corner_springs`) act on the nodes within 24 mm of each blank corner
# (the report stiffens its corner elements ten times for the same reason) and are anchored
# 50 mm further out along the diagonal, in the blank plane: at the start they are at their
# free length, and the spring force k (l - 50) grows as the corner is drawn in.


def run_one(k, subcomm):
    blank = build_blank(case, subcomm)
    c = SIZE / 2
    corners = [(-c, -c), (c, -c), (c, c), (-c, c)]
    extras = [corner_springs(blank, corners, k, free_length=50.0, radius_mm=CORNER_RADIUS)] if k > 0 else []
    sim = build_simulation(case, subcomm, blank=blank, extras=extras, write=False, progress=False)
    summary = sim.run()
    model, ply = sim.model, blank
    zeta = wrinkling_parameter(model)  # per ply (one here), 1/mm
    res = {"zeta_per_mm": [float(z) for z in zeta], "max_shear_angle_deg": summary["max_shear_angle_deg"],
           "draw_in_max_mm": summary["draw_in_max_mm"], "punch_force_N": summary["peak_tool_forces_N"]["punch"],
           "wall_time_s": summary["wall_time_s"], "increments": summary["increments"]}
    if extras:
        length, tension = extras[0].spring_state(model)
        n_owned = ply.V.dofmap.index_map.size_local
        own = extras[0].nodes < n_owned
        # force of one corner's spring (the sum over its nodes), averaged over the 4 corners
        res["corner_spring_force_N"] = subcomm.allreduce(float(tension[own].sum())) / 4
    return res


# ## The sweep
#
# Every value is an independent run; `parameter_sweep` splits the ranks into groups and
# gathers the results on every rank in the order of the values.

results = parameter_sweep(run_one, stiffness_values, comm)

if comm.rank == 0:
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(results, indent=2))
    plot_sweep(results, out / "zeta_vs_spring_stiffness.png", "corner spring stiffness k [N/mm]",
               title="zeta vs corner-spring stiffness (l0 = 50 mm, T0 = 0)")
    print(" k [N/mm]   zeta [1/mm]   max shear [deg]   max draw-in [mm]   corner spring [N]   wall [s]")
    for r in results:
        if "error" in r:
            print(f" {r['value']:8.1f}   failed: {r['error'][:80]}")
            continue
        print(f" {r['value']:8.1f}   {r['zeta_per_mm'][0]:11.5f}   {r['max_shear_angle_deg']:15.1f}   "
              f"{r['draw_in_max_mm']:16.1f}   {r.get('corner_spring_force_N', 0.0):16.1f}   {r['wall_time_s']:8.1f}")
    print(f"plot and table in {out.resolve()}")
