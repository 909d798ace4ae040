# # Diaphragm (vacuum) forming of a UD 0/90 stack, with and without foam tooling
#
# Diaphragm forming presses a tacky prepreg stack onto a mould with a rubber membrane under
# vacuum. In the membrane-preforming report the stack is laid on a membrane spanned in a
# frame, the frame turns 180 degrees about its hinge onto the table, and vacuum under the
# membrane presses membrane and stack onto the steel tool. Wrinkles appear in the 0/90 stack;
# "foam" blocks placed beside the tool, which only guide the membrane, suppress them (its
# Figs. 15/16 and 20/21). This demo simulates the last part of that process on a coarse model:
#
# * the stack: two UD prepreg plies (0 under 90, 40 x 40 mm, `materials_ud.UDPrepreg` with
#   Cross viscous shear and viscous bending) under an Ogden silicone membrane (1 mm, the
#   silicone of the report's Table 1) on an 80 x 80 mm frame, all layers of one `Laminate`;
#   a tack law between the layers keeps the plies stuck to the membrane and to each other;
# * the frame: the membrane's outline nodes turn rigidly about the hinge (x = -40 mm, axis
#   y) from 4 degrees to 0 in 0.5 s (the report rotates the last 11-18 degrees in its
#   simulation), the membrane pre-stretched 5 % in the frame;
# * vacuum: the ramp of the report's Fig. 7, stretched over 0.5 s and scaled to 0.01 MPa (the
#   report stops once the membrane has closed the mould: full vacuum is not needed), on the
#   membrane only;
# * tooling: a spherical mould (R 60 mm, 8 mm high, base radius 30 mm) on the table, and
#   optionally a foam ring around it (a torus, 34 mm major / 5 mm minor radius) that acts on
#   the membrane layer only (`Tool(..., layers=(membrane,))`).
#
# ## What is solved
#
# The membrane's Ogden energy per unit reference area (thickness t, principal in-plane
# stretches l1, l2, incompressible: l3 = 1/(l1 l2)), the frame as a prescribed rigid motion of
# the outline and the vacuum as a follower pressure on the membrane cells:
#
# $$ W = t\sum_p \frac{\mu_p}{\alpha_p}\left(\lambda_1^{\alpha_p} + \lambda_2^{\alpha_p}
#      + (\lambda_1\lambda_2)^{-\alpha_p} - 3\right), \qquad
#    u_\text{frame}(t, X) = R(\theta(t))\,(S X - P) + P - X, \qquad
#    R_p = p(t)\,(g_1\times g_2)\cdot v, $$
#
# with S the in-frame pre-stretch and P the hinge. Membrane, plies and tools interact by
# penalty contact; the tack law limits the tension between layers to a strength and then
# debonds.
#
# The two runs (without / with foam) are independent: on 2 ranks they run side by side
# (`parameter_sweep` on sub-communicators).
#
# ```bash
# mpirun -n 2 python demos/diaphragm_forming.py        # 8 mm elements
# DRAPE_DEMO_QUICK=1 python demos/diaphragm_forming.py # 10 mm elements (tests)
# ```
#
# Units: mm, N, s, MPa.

# +
import json
import os
import sys
from pathlib import Path

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
import numpy as np
from mpi4py import MPI

from drape_fenicsx.laminate import Layer
from drape_fenicsx.materials_rubber import ogden_preset
from drape_fenicsx.materials_ud import UDPrepreg
from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
from drape_fenicsx.postprocess.wrinkling import wrinkling_parameter
from drape_fenicsx.processes import diaphragm as dia
from drape_fenicsx.processes.sweep import parameter_sweep
from drape_fenicsx.simulation import Simulation
from drape_fenicsx.solver import FormingSolver
from drape_fenicsx.stepping import IncrementControl
from drape_fenicsx.tools import Plane, Sphere, Tool, Torus

comm = MPI.COMM_WORLD
H = float(sys.argv[1]) if len(sys.argv) > 1 else (10.0 if os.environ.get("DRAPE_DEMO_QUICK") == "1" else 8.0)  # mm
out = Path("results").resolve() / "diaphragm_forming"
T_PLY, T_MEM, P_MAX = 0.25, 1.0, 0.01
TILT = 4.0  # deg, frame angle at the start
RUBBER = ogden_preset("meunier_silicone", T_MEM)  # the silicone of the membrane-preforming report, Table 1
# -

# ## One run
#
# `build_diaphragm_model` stacks the plies and the membrane (membrane on top: after the
# frame has turned, the stack hangs under it, facing the tool), adds the frame condition,
# the vacuum on the membrane layer and the tack interface, and puts the stack in the frame's
# tilted start position.


def run_one(foam, subcomm):
    plies = [Layer("ud_0", UDPrepreg(), T_PLY, (0.0,), outline=rectangle_outline(40.0, 40.0, (0.0, 0.0))),
             Layer("ud_90", UDPrepreg(), T_PLY, (90.0,), outline=rectangle_outline(40.0, 40.0, (0.0, 0.0)))]
    tools = [Tool("mould", Sphere((0.0, 0.0, -60.0), 60.0), friction=0.3),
             Tool("table", Plane((0.0, 0.0, -8.0), (0.0, 0.0, 1.0)), friction=0.3)]
    membrane = len(plies)
    if foam:  # guides the membrane only: the plies never feel it
        tools.append(Tool("foam", Torus((0.0, 0.0, -8.0), (0.0, 0.0, 1.0), 34.0, 5.0), friction=0.3,
                          layers=(membrane,)))
    model, info = dia.build_diaphragm_model(subcomm, plies, RUBBER, T_MEM,
                                            (80.0, 80.0), H, tools, tilt_deg=TILT, rotation_end_s=0.5,
                                            vacuum=dia.vacuum_table(0.5, 0.5, P_MAX))
    sim = Simulation(model, FormingSolver(model), IncrementControl(1.0, 0.02, 1e-4, 0.05), progress=False)
    summary = sim.run()
    zeta = wrinkling_parameter(model)
    over_mould = lambda xy: np.hypot(xy[:, 0], xy[:, 1]) < 15.0  # noqa: E731  (central part of the cap)
    bottom = dia.conformity(model, 0, [0], 0.05)
    central = dia.conformity(model, 0, [0], 0.05, region=over_mould)
    from drape_fenicsx import postprocess as pp

    per_ply = pp.ply_summary(model)
    return {"foam": bool(foam), "zeta_per_mm": [float(z) for z in zeta[:membrane]],
            "max_shear_deg": [p["shear_max_deg"] for p in per_ply[:membrane]],
            "bottom_ply_in_contact": bottom["fraction_in_contact"], "bridging_gap_mm": bottom["max_gap_mm"],
            "central_gap_mm": central["max_gap_mm"], "increments": summary["increments"],
            "newton": summary["newton_iterations"], "wall_time_s": summary["wall_time_s"]}


results = parameter_sweep(run_one, [False, True], comm)

# ## Without vs with foam
#
# zeta per ply (1/mm, ply curvature against the mould's), the largest intra-ply shear, the
# fraction of the bottom ply touching the mould and its largest gap to it (bridging).

if comm.rank == 0:
    out.mkdir(parents=True, exist_ok=True)
    (out / "comparison.json").write_text(json.dumps(results, indent=2, default=float))
    for r in results:
        if "error" in r:
            print(f"foam={r['value']}: failed: {r['error']}")
            continue
        print(f"{'with foam   ' if r['foam'] else 'without foam'}: zeta {np.round(r['zeta_per_mm'], 5)} 1/mm, "
              f"max shear {np.round(r['max_shear_deg'], 1)} deg, bottom ply on the mould "
              f"{100 * r['bottom_ply_in_contact']:.0f} %, bridging gap {r['bridging_gap_mm']:.2f} mm "
              f"({r['increments']} increments, {r['wall_time_s']:.0f} s)")
    if all("error" not in r for r in results):
        a, b = results
        print("difference (with - without foam): zeta "
              f"{np.round(np.subtract(b['zeta_per_mm'], a['zeta_per_mm']), 5)} 1/mm, max shear "
              f"{np.round(np.subtract(b['max_shear_deg'], a['max_shear_deg']), 2)} deg, bridging gap "
              f"{b['bridging_gap_mm'] - a['bridging_gap_mm']:+.2f} mm")
