# # Double-dome forming of a [0/90/0] woven stack
#
# The double dome is the forming benchmark users judge a code by: two spherical domes
# joined by a saddle, so the part has double-curved, anticlastic and single-curved regions.
# This demo forms a 400 x 250 mm stack of three woven glass/PP plies (0, 90, 0 degrees)
# between the double-dome punch and die while a force-controlled blank holder presses the
# flange, with penalty contact and Coulomb friction tool-ply (0.3) and ply-ply (0.2).
#
# ## What is solved
#
# Every ply is a membrane with decoupled bending on its own flat reference mesh; the
# displacement u (P1, 3 components) minimises, per increment t_n -> t_{n+1}, the incremental
# potential
#
# $$ \Pi(u) = \int_{\Omega_0} W(E) + \frac{c}{2\Delta t}|u - u_n|^2 - m_A g\cdot u
#     \,\mathrm{d}A + E_\text{bend}(\kappa(u)) $$
#
# with W the woven-fabric energy (fibre tension per family, in-plane shear tau(gamma)),
# E = (F^T F - I)/2 the membrane strain of the 3x2 tangent map F, c a small numerical damping
# and m_A g the weight. Each tool is a signed distance g(x - s(t) m) of the deformed position;
# it presses with p = k_n <-(g - t/2)> along its normal and rubs with Coulomb friction
# tau = mu p against the incremental slip (regularised). Plies touch each other through
# node-to-surface penalty contact with friction. The blank holder's travel s is solved so
# that its contact force is 60 N. Newton (PETSc SNES, MUMPS LU) solves R(u) = dPi/du - f = 0.
#
# The case is the file `demos/double_dome.toml` (run it with `drape run`); here we read it,
# look at what it builds and run it, so every ingredient is visible. Run in parallel with
#
# ```bash
# mpirun -n 2 python demos/double_dome.py            # 5 mm elements, the benchmark case
# mpirun -n 2 python demos/double_dome.py 20         # coarse: `make demo-implicit`, about a minute
# DRAPE_DEMO_QUICK=1 python demos/double_dome.py     # 25 mm, first 15 mm of the stroke (tests)
# ```
#
# Meshes of 20, 15 and 10 mm form the full stroke (10 mm in 10-14 min); 5 mm is slow (README,
# "Double dome: known limits"). If a run stops early (Newton fails at the smallest increment)
# the demo says how far it got, still writes the report of the last converged state, and
# exits with code 3 like `drape run`.
#
# Units throughout: mm, N, s, MPa, degrees Celsius.

# +
import os
import sys
from pathlib import Path

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
from mpi4py import MPI

from drape_fenicsx.case import load_case
from drape_fenicsx.case.build import build_simulation
from drape_fenicsx.errors import ConvergenceError
from drape_fenicsx.tooling import DoubleDomeGeometry

comm = MPI.COMM_WORLD
out = Path("results").resolve() / "double_dome_demo"
case = load_case(Path(__file__).resolve().parent / "double_dome.toml")
changes = {"output.directory": str(out)}
if os.environ.get("DRAPE_DEMO_QUICK") == "1":  # reduced size: coarse mesh, part of the stroke
    changes.update({"mesh.element_size_mm": 25.0, "process.end_time_s": 1.5})
if len(sys.argv) > 1:
    changes["mesh.element_size_mm"] = float(sys.argv[1])
case = case.updated(changes)  # typed overrides, validated like the file
# -

# ## The tools
#
# The punch, die and blank holder come from `DoubleDomeGeometry`: its dimensions (dome
# radius 50 mm, dome spacing 150 mm, saddle radius 145 mm, die fillet 10 mm, clearance =
# stack thickness + 0.2 mm) are our approximation of the benchmark inside the public
# 270 x 470 x 60 mm die envelope; the case file holds exactly the shape tables it returns.
# Each tool is a signed-distance function (UFL) of the deformed position, so the contact
# gap, its normal and their derivatives enter the weak form exactly.

geometry = DoubleDomeGeometry()
stack_thickness = sum(p.thickness_mm for p in case.plies)
if comm.rank == 0:
    for key, value in geometry.summary(stack_thickness).items():
        print(f"  {key:20s} {value}")

# ## The stack
#
# Each `[[plies]]` entry is one ply, listed from the die side up, with its own material,
# thickness and fibre angles. Every ply gets its own fibre-aligned triangulation (edges
# along both fibre families, against tension locking) and all plies live in one DOLFINx
# mesh, one cell tag per ply, at their through-thickness offsets. Neighbouring plies touch
# through node-to-surface penalty contact with Coulomb friction, re-paired every
# increment by closest-point projection, so large inter-ply slip stays correct.

simulation = build_simulation(case, comm)
lam = simulation.model.ply
if comm.rank == 0:
    print(f"{len(lam.layers)} plies, {lam.V.dofmap.index_map.size_global * 3} displacement DOFs")

# ## Run
#
# Newton (PETSc SNES, MUMPS LU) per increment in physical time; the punch closes at 10
# mm/s, the holder's travel is solved so that its force is 60 N, increments are cut back
# and retried when Newton fails. Results go to `results/double_dome_demo/`:
#
# * `report.md` / `report.html`: one page with the per-ply figures and a summary table;
# * `plies/<name>/*.bp`: per-ply VTX series (shear angle, fibre directions, transverse
#   strain with gap/compression flags, thickness, inter-ply slip, contact state) for ParaView;
# * `structural/`: per-element fibre angles and thickness as CSV and as an Abaqus include;
# * `history.csv` (punch force vs stroke) and `summary.json`.

try:
    summary = simulation.run()
except ConvergenceError as err:  # raised on every rank; the report of the last state is written
    if comm.rank == 0:
        print(f"stopped at {simulation.stroke():.1f} of {case.process.stroke_mm:.1f} mm stroke: {err}")
    sys.exit(3)
if comm.rank == 0:
    print(f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, max draw-in {summary['draw_in_max_mm']:.1f} mm, "
          f"peak punch force {summary['peak_tool_forces_N']['punch']:.1f} N")
    for row in summary.get("plies", []):  # one row per ply, as in the report's table
        print("  " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                               for k, v in row.items() if not isinstance(v, (dict, list))))
    print(f"{summary['increments']} increments, {summary['newton_iterations']} Newton iterations, "
          f"{summary['wall_time_s']:.1f} s on {comm.size} rank(s)")
    print(f"results in {out}")
