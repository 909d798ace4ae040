# # Hemisphere forming of a woven fabric
#
# This demo forms a 200 x 200 mm woven 0/90 glass/PP blank (Twintex-like) over a
# hemispherical punch of radius 50 mm, through a die opening of radius 55 mm with a 5 mm
# fillet, while a blank holder presses the flange with a *prescribed force* of 200 N.
# It is the same case as `demos/hemisphere.toml` (run with `drape run`), written with the
# Python API so that each ingredient is visible.
#
# ## What is solved
#
# The ply is a membrane with decoupled bending on its flat reference mesh; per increment
# t_n -> t_{n+1} the displacement u (P1, 3 components) makes the incremental potential
#
# $$ \Pi(u) = \int_{\Omega_0} W(E) + \frac{c}{2\Delta t}|u - u_n|^2 - m_A g\cdot u
#     \,\mathrm{d}A + E_\text{bend}(\kappa(u)) $$
#
# stationary together with the contact and friction of the tools: each tool is a signed
# distance g(x - s(t) m) of the deformed position x, pressing with p = k_n <t/2 - g> along its
# normal and rubbing with Coulomb friction mu p against the incremental slip. W is the woven
# fabric's energy (fibre tension per family, in-plane shear tau(gamma)), E = (F^T F - I)/2 the
# membrane strain, E_bend the nodal-curvature bending energy. The blank holder's travel s is an
# unknown: it is solved so that the holder's contact force is 200 N.
#
# Run it in parallel with
#
# ```bash
# mpirun -n 2 python demos/hemisphere.py             # 5 mm elements, full stroke
# mpirun -n 2 python demos/hemisphere.py 10          # any element size (mm)
# DRAPE_DEMO_QUICK=1 python demos/hemisphere.py      # 20 mm elements, 15 mm stroke (tests)
# ```
#
# Units throughout: mm, N, s, MPa.

# +
import os
import sys
from pathlib import Path

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
from mpi4py import MPI

from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import rectangle_blank
from drape_fenicsx.model import FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.simulation import Simulation
from drape_fenicsx.solver import FormingSolver
from drape_fenicsx.stepping import IncrementControl
from drape_fenicsx.tables import Table1D
from drape_fenicsx.tools import PlateWithHole, Sphere, Tool, constant_speed_travel
from drape_fenicsx.units import STANDARD_GRAVITY_MM_S2

comm = MPI.COMM_WORLD
quick = os.environ.get("DRAPE_DEMO_QUICK") == "1"
element_size = float(sys.argv[1]) if len(sys.argv) > 1 else (20.0 if quick else 5.0)
out = Path("results").resolve() / "hemisphere_demo"
# -

# ## The blank
#
# gmsh builds a structured triangulation whose edges follow both fibre directions
# (0 and 90 degrees) and one diagonal. Fibre-aligned edges avoid tension locking, and the
# rotation-free bending model is exact for constant curvature on this pattern.

mesh, facet_tags = rectangle_blank(comm, 200.0, 200.0, element_size)

# ## The fabric
#
# Per-family tension (N/mm per unit strain), weak in compression; the in-plane shear
# stress resultant tau(gamma) (N/mm) as an odd polynomial in the shear angle (rad), with
# locking stiffening beyond 50 degrees; bending stiffness per unit width along each
# fibre family (N mm), decoupled from the membrane.

fabric = WovenFabric(
    tension=(FibreTension(2000.0, compression_factor=0.01), FibreTension(2000.0, compression_factor=0.01)),
    shear=ShearLaw(polynomial=(0.012, 0.0, 0.03, 0.0, 0.02), locking_angle_deg=50.0, locking_stiffness=1.0),
    bending=OrthotropicBending(D1=5.0, D2=5.0),
)
thickness = 1.2
ply = Ply(mesh, fabric, thickness, fibre_angles_deg=(0.0, 90.0), areal_weight_g_m2=743.0, facet_tags=facet_tags)

# ## The tools
#
# Tools are signed-distance functions of the deformed position, so contact is a UFL
# expression. The punch starts 0.5 mm above the ply and moves down at 10 mm/s; the die is
# fixed; the blank holder's vertical position is an unknown solved so that its contact
# force equals 200 N at every increment (force control, not a prescribed gap).

stroke, speed = (15.0 if quick else 40.5), 10.0
punch = Tool("punch", Sphere((0.0, 0.0, thickness / 2 + 50.0 + 0.5), 50.0), (0.0, 0.0, -1.0),
             "displacement", constant_speed_travel(speed, 0.0, stroke), friction=0.2)
die = Tool("die", PlateWithHole((0.0, 0.0, -thickness / 2), (0.0, 0.0, 1.0), 55.0, 5.0), friction=0.2)
holder = Tool("holder", PlateWithHole((0.0, 0.0, thickness / 2 + 0.5), (0.0, 0.0, -1.0), 65.0, 2.0),
              (0.0, 0.0, -1.0), "force", force=Table1D((0.0, 1e9), (200.0, 200.0)), friction=0.2,
              max_travel=20.0)

# ## Model, solver and load stepping
#
# The model assembles the incremental potential (membrane, bending, gravity, a small
# numerical damping c/(2 dt)|u - u_n|^2 that regularises the free-floating blank before
# friction engages) and the contact/friction residuals, with explicit quadrature degrees.
# The solver is PETSc SNES (Newton, backtracking line search, MUMPS LU). Increments grow
# after easy steps and are cut back and retried after a failed one.

model = FormingModel(ply, [punch, die, holder], gravity=(0.0, 0.0, -STANDARD_GRAVITY_MM_S2), damping=1e-6)
solver = FormingSolver(model)
control = IncrementControl(t_end=stroke / speed, dt_initial=0.1, dt_min=1e-4, dt_max=0.25)
simulation = Simulation(model, solver, control, output_dir=out, stroke_tool="punch", title="hemisphere")

# ## Run
#
# Results go to `results/hemisphere_demo/`: `fields_nodes.bp` and `fields_cells.bp` (open
# in ParaView with the ADIOS2VTXReader, then *Warp By Vector* with `displacement`),
# `history.csv` (punch force vs stroke), `shear_angle.png` and `summary.json`.

summary = simulation.run()
if comm.rank == 0:
    print(f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, max draw-in {summary['draw_in_max_mm']:.1f} mm, "
          f"peak punch force {summary['peak_tool_forces_N']['punch']:.1f} N")
    print(f"{summary['increments']} increments, {summary['newton_iterations']} Newton iterations, "
          f"{summary['wall_time_s']:.1f} s on {comm.size} rank(s)")
    print(f"results in {out}")
