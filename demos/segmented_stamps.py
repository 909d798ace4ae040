# # Segmented stamps on a BD-NCF stack
#
# A stamp press forms a non-crimp-fabric preform into a hat channel with seven independently
# moving stamps. The NCF paper does this on a 16-layer preform with eight stamps: the two
# blank-holder stamps move first and fix the stack, three stamps then start together with
# different displacement profiles (one of them a wedge), and the slanted stamps follow, so
# that the stamps build a *continuous forming slope* that drives the material outwards
# from the critical radius instead of trapping it (fewer wrinkles and shear bands, its
# Fig. 6). This demo runs the same kind of sequence on a two-ply BD-NCF stack (0/90 under +-45).
#
# ## What is solved
#
# Each stamp k is a rigid box moved by d_k(t) = s_k(t) m_k along its own unit direction m_k
# (slanted stamps have a sideways component), with the travel s_k(t) a profile in the stamp's
# own clock, delayed by its `start_s` and held after its last point. The plies are
# bidirectional NCF: per unit reference area, with the pseudo-invariants of the roving
# directions a1, a2 and the stitch direction s of C = F^T F,
#
# $$ W = W_4(\sqrt{a_1\cdot C a_1}) + W_8(\sqrt{a_2\cdot C a_2}) + W_6(\gamma)
#      + \tfrac12 K_s \langle \sqrt{s\cdot C s} - 1\rangle^2 + W_\text{lock}(\sqrt{\det C}) $$
#
# (roving tension, in-plane shear, tension-only stitching, and area locking once the fibre
# volume fraction Vf0 A0/A reaches Vf_max), `drape_fenicsx.materials_ncf`. Contact with
# the stamps and the die, and between the plies, is penalty contact with Coulomb friction.
#
# Everything is in the case file `demos/segmented_stamps.toml` (run it with `drape run` as
# well); every stamp is an ordinary tool with a `travel_table`, a `start_s` and a `direction`.
#
# ```bash
# mpirun -n 2 python demos/segmented_stamps.py
# DRAPE_DEMO_QUICK=1 python demos/segmented_stamps.py     # 12 mm mesh, first half (tests)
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
# and friction 0.2; the BD-NCF law has the stitch and the area-locking term.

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
