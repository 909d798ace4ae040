# # Double dome with explicit dynamics: full stroke at production mesh size
#
# The implicit solve (Newton per increment, `demos/double_dome.py`) is the reference, but on
# fine meshes and real layups it crawls: every contact change and every fold that snaps through
# cuts the increment back, and each Newton iteration factorises the whole stiffness matrix.
# Industry forms such parts with explicit dynamics (PAM-FORM, LS-DYNA, Abaqus/Explicit); this
# demo runs the same case file with `[solver] scheme = "explicit"`: the same UFL energies,
# tools, friction and ply-ply contact, integrated in time by central differences.
#
# ## What is solved
#
# With the lumped (vertex-rule) mass $M_a = s_m \int_{\Omega_0} \rho_A \psi_a \,\mathrm{d}A$
# ($\rho_A$ the areal mass, $s_m$ the mass scaling) and $R(u)$ the residual of the implicit model
# without its inertia term (membrane, bending, tool contact with friction, ply-ply contact,
# damping), every step is
#
# $$ M a_n = -R(u_n), \qquad v_{n+1/2} = v_{n-1/2} + \Delta t\, a_n, \qquad
#    u_{n+1} = u_n + \Delta t\, v_{n+1/2}. $$
#
# The forces $R$ are the derivative of the same UFL energy; compiled kernels (numba) evaluate
# membrane, bending, contact and ply-ply contact per node, and the tests check each against
# the UFL residual to round-off. The step is limited by the highest frequency,
# $\Delta t \le 2/\omega_\max$, with $\omega^2_\max$ bounded per node from the element
# stiffness (fibre tension over the element size) and the contact penalty; mass scaling
# $s_m$ makes the step $\sqrt{s_m}$ times longer. That is only right while the run stays
# quasi-static, so the run checks it:
#
# * kinetic / internal energy over the stroke (warning above 5 %);
# * the work balance: external work = internal + kinetic + dissipated energy;
# * the tool forces averaged over each output interval (dynamic noise filtered);
# * an implicit equilibrium check at the end: Newton from the explicit state, with the tools
#   closed; its converged state is the result, and the report says what it changed.
#
# ```bash
# mpirun -n 2 python demos/double_dome_explicit.py                # 10 mm: `make demo`
# mpirun -n 2 python demos/double_dome_explicit.py 5              # the 5 mm benchmark mesh
# mpirun -n 2 python demos/double_dome_explicit.py 10 demos/double_dome_45_90_45.toml
# DRAPE_DEMO_QUICK=1 python demos/double_dome_explicit.py         # 25 mm, part of the stroke (tests)
# ```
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

comm = MPI.COMM_WORLD
here = Path(__file__).resolve().parent
case_file = Path(sys.argv[2]) if len(sys.argv) > 2 else here / "double_dome.toml"
case = load_case(case_file)
out = Path("results").resolve() / f"{case.name}_explicit_demo"
changes = {"output.directory": str(out), "solver.scheme": "explicit", "mesh.element_size_mm": 10.0}
if case.solver.explicit.mass_scaling is None:
    changes["solver.explicit.mass_scaling"] = 1000.0
if os.environ.get("DRAPE_DEMO_QUICK") == "1":  # reduced size: coarse mesh, part of the stroke
    changes.update({"mesh.element_size_mm": 25.0, "process.end_time_s": 1.0, "solver.explicit.output_rows": 10})
if len(sys.argv) > 1:
    changes["mesh.element_size_mm"] = float(sys.argv[1])
case = case.updated(changes)  # typed overrides, validated like the file
# -

# ## The driver
#
# `build_simulation` reads `[solver] scheme` and builds an `ExplicitSimulation`: the model
# (the same terms as the implicit run, without its inertia term), the `ExplicitDriver` with the
# lumped mass and the stable step, and the output clock (`[solver.explicit] output_rows`
# rows of history, every `[output] every` rows the fields).

simulation = build_simulation(case, comm)
driver = simulation.driver
if comm.rank == 0:
    ply = simulation.model.ply
    print(f"{len(ply.layers)} plies, {ply.V.dofmap.index_map.size_global * 3} displacement DOFs, "
          f"mass scaling x{driver.settings.mass_scaling:g}, stable step {driver.dt_stable:.3g} s, "
          f"about {simulation.control.t_end / driver.dt_stable:.0f} steps")

# ## Run
#
# A step whose state is not finite (an instability) is not left to crash: the run returns to
# the last output row with half the time-step safety factor. Results go to
# `results/<case>_explicit_demo/` with the same files as an implicit run; `summary.json` has
# an `explicit` section with the trust checks, and `report.html` lists them.

try:
    summary = simulation.run()
except ConvergenceError as err:
    if comm.rank == 0:
        print(f"stopped at {simulation.stroke():.1f} of {case.process.stroke_mm:.1f} mm stroke: {err}")
    sys.exit(3)
if comm.rank == 0:
    e = summary["explicit"]
    eq = e["equilibrium_check"] or {}
    print(f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, max draw-in {summary['draw_in_max_mm']:.1f} mm, "
          f"peak punch force {summary['peak_tool_forces_N']['punch']:.1f} N")
    print(f"{e['steps']} steps ({e['ms_per_step']['step']:.2f} ms each), kinetic/internal energy max "
          f"{e['kinetic_to_internal_max']:.3f}, work balance error {e['energy']['balance_error']:.2e}")
    if eq:
        print(f"equilibrium check: converged {eq['converged']}, residual {eq['residual_before_N']:.3g} -> "
              f"{eq.get('residual_after_N', float('nan')):.3g} N, max shear change "
              f"{eq.get('max_shear_change_deg', float('nan')):+.3f} deg")
    print(f"{summary['stroke_mm']:.1f} mm stroke in {summary['wall_time_s']:.1f} s on {comm.size} rank(s)")
    print(f"results in {out}")
