# # Segmented stamps on a BD-NCF stack (seed 004)
#
# Seed 004 forms a 16-layer NCF preform with eight independently moving stamps: the two
# blank-holder stamps move first and fix the stack, three stamps then start together with
# different displacement profiles (one of them a wedge), and the slanted stamps follow, so
# that the stamps build a *continuous forming slope* that drives the material outwards
# from the critical radius instead of trapping it (fewer wrinkles and shear bands, its
# Fig. 6).
#
# This demo runs the same kind of sequence on a two-ply BD-NCF stack (0/90 under +-45)
# pressed into a hat channel by seven stamps. Everything is in the case file
# `demos/segmented_stamps.toml` (run it with `drape run` as well); every stamp is an
# ordinary tool with a `travel_table` (its profile in its own clock), a `start_s` (when it
# starts) and its own `direction` (slanted stamps have a sideways component).
#
# ```bash
# mpirun -n 2 python demos/segmented_stamps.py
# ```
#
# Units: mm, N, s, MPa.

# +
import os
from pathlib import Path

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
from mpi4py import MPI

from drape_fenicsx.case import load_case
from drape_fenicsx.case.build import build_simulation
from drape_fenicsx.processes.stamps import start_order, start_time, stamp_positions

comm = MPI.COMM_WORLD
case = load_case(Path(__file__).with_name("segmented_stamps.toml"))
if os.environ.get("DRAPE_DEMO_QUICK") == "1":  # reduced size (tests): coarser mesh, first half of the sequence
    case = case.updated({"mesh.element_size_mm": 12.0, "process.end_time_s": 0.5})
# -

# ## The sequence
#
# `start_s` delays each profile; after its last point a stamp holds its position. The
# offsets d(t) = s(t) m along each stamp's unit direction m:

sim = build_simulation(case, comm, progress=False)
tools = [tt.tool for tt in sim.model.tool_terms]
if comm.rank == 0:
    print("stamps in order of their start:",
          ", ".join(f"{n} ({start_time(t):.2f} s)" for n, t in
                    ((n, next(t for t in tools if t.name == n)) for n in start_order(tools))))
    times = [0.1, 0.3, 0.5, 0.7, 0.95]
    pos = stamp_positions([t for t in tools if t.control == "displacement"], times)
    print("offset z (mm) at t =", times)
    for name, d in pos.items():
        print(f"  {name}: " + "  ".join(f"{v:6.2f}" for v in d[:, 2]) + f"   (y {d[-1, 1]:+.2f} mm at the end)")

# ## Run
#
# The stack is a `Laminate` (each ply on its own fibre-aligned mesh) with ply-ply contact
# and friction 0.2; the BD-NCF law has the stitch and the area-locking term of seed 004.

summary = sim.run()

# ## Outcome
#
# Per-ply shear and the stamp forces at the end (the per-ply report, fields and the
# structural export are in `results/segmented_stamps/`).

if comm.rank == 0:
    print(f"{summary['increments']} increments, {summary['newton_iterations']} Newton iterations, "
          f"{summary['cutbacks']} cut-backs, {summary['wall_time_s']:.1f} s on {comm.size} rank(s)")
    print(f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, "
          f"max draw-in {summary['draw_in_max_mm']:.1f} mm, "
          f"max penetration / thickness {summary['max_penetration_over_thickness']:.3f}")
    for ply in summary.get("plies", []):
        keys = [k for k in ply if "shear" in k or k in ("ply", "zeta_per_mm")]
        print("  ", {k: (round(ply[k], 2) if isinstance(ply[k], float) else ply[k]) for k in keys})
    print("peak stamp forces (N):", {k: round(v, 1) for k, v in summary["peak_tool_forces_N"].items()})
    print(f"results in {Path(sim.writer.dir).resolve()}")
