"""``[solver] reproducible``: the same case gives identical results run to run on several ranks.

MUMPS factorises in parallel with dynamic scheduling: on two ranks two solves of the same system
differ at round-off, and a forming run with contact changes then takes another path (the 20 mm
double dome, implicit: 34 increments / 372 Newton iterations in one run, 51 / 500 in the next).
With ``reproducible = true`` every LU is SuperLU_DIST, whose results are bitwise repeatable.
"""

import numpy as np
import pytest
from mpi4py import MPI

from conftest import demo_case
from drape_fenicsx.case.build import build_simulation, solver_options
from drape_fenicsx.errors import CaseError


def test_reproducible_selects_superlu_dist_for_every_lu():
    from drape_fenicsx.solver import lu_options, lu_package

    assert lu_package(lu_options(False)) == "mumps"
    assert lu_package(lu_options(True)) == "superlu_dist"
    assert lu_options(True, {"snes_max_it": 5}) == {"pc_factor_mat_solver_type": "superlu_dist", "snes_max_it": 5}
    case = demo_case({"solver.reproducible": True})
    assert solver_options(case)["pc_factor_mat_solver_type"] == "superlu_dist"
    explicit = build_simulation(demo_case({"solver.reproducible": True, "solver.scheme": "explicit",
                                           "mesh.element_size_mm": 25.0, "output.png": False}),
                                MPI.COMM_SELF, write=False, progress=False)
    assert explicit.equilibrium.petsc_options["pc_factor_mat_solver_type"] == "superlu_dist"


def test_reproducible_conflicting_with_another_lu_package_is_a_case_error():
    with pytest.raises(CaseError, match=r"solver.*reproducible.*superlu_dist.*mumps"):
        demo_case({"solver.reproducible": True, "solver.petsc_options": {"pc_factor_mat_solver_type": "mumps"}})


def test_a_superlu_solver_carries_no_mumps_options():
    from drape_fenicsx.case.build import build_blank, build_model, build_solver

    case = demo_case({"solver.reproducible": True, "mesh.element_size_mm": 25.0})
    solver = build_solver(case, build_model(case, build_blank(case, MPI.COMM_SELF)))
    keys = [k[len(solver.prefix):] for k in solver._option_keys]
    assert "pc_factor_mat_solver_type" in keys and not any(k.startswith("mat_mumps_") for k in keys)
    from petsc4py import PETSc  # what the LU (and the Woodbury-corrected LU of the holder) reads

    assert PETSc.Options().getString(solver.prefix + "pc_factor_mat_solver_type") == "superlu_dist"


def test_preheat_with_superlu_dist_matches_mumps():
    from drape_fenicsx.meshes.blank import structured_rectangle
    from drape_fenicsx.thermal import HeatingPhase, Preheat

    msh, _ = structured_rectangle(MPI.COMM_SELF, 40.0, 20.0, 8, 4)
    fields = []
    for package in ("mumps", "superlu_dist"):
        heat = Preheat(msh, 3, 0.5, T_initial_C=lambda x, y: 300.0 + 0.5 * x, lu_solver=package)
        heat.run([HeatingPhase(20.0, h_top_W_m2K=15.0, h_bottom_W_m2K=10.0, h_edge_W_m2K=5.0)], dt_s=1.0)
        fields.append(heat.T.x.array.copy())
    np.testing.assert_allclose(fields[1], fields[0], rtol=1e-11)


@pytest.mark.mpi
def test_two_rank_runs_are_bitwise_identical_when_reproducible(tmp_path_factory):
    """Two runs of the hemisphere (force-controlled holder: the Woodbury-corrected LU) on two
    ranks with reproducible = true end at the same displacements, bit for bit."""
    comm = MPI.COMM_WORLD
    assert comm.size == 2
    tmp = comm.bcast(tmp_path_factory.mktemp("rep") if comm.rank == 0 else None, root=0)
    states, summaries = [], []
    for k in range(2):
        case = demo_case({"mesh.element_size_mm": 200 / 30, "process.stroke_mm": 15.0,
                          "tools.punch.motion.travel_mm": 15.0, "solver.reproducible": True,
                          "output": {"directory": str(tmp / f"run{k}"), "png": False, "vtx": False}})
        sim = build_simulation(case, comm, progress=False)
        summaries.append(sim.run())
        states.append(sim.model.ply.u.x.array.copy())
    assert summaries[0]["increments"] == summaries[1]["increments"]
    assert np.array_equal(states[0], states[1])
    assert summaries[0]["peak_tool_forces_N"] == summaries[1]["peak_tool_forces_N"]
