"""The hemisphere demo case: mesh sensitivity and 1-rank vs 2-rank agreement."""

import numpy as np
import pytest
from mpi4py import MPI

from conftest import demo_case
from drape_fenicsx.case.build import build_simulation


def hemisphere_case(element_size, stroke=None, output=None):
    changes = {"mesh.element_size_mm": element_size,
               "output": {"directory": str(output), "png": False, "vtx": False} if output else {"png": False}}
    if stroke is not None:
        changes.update({"process.stroke_mm": stroke, "tools.punch.motion.travel_mm": stroke})
    return demo_case(changes)


def run(element_size, comm, tmp_path, stroke=None):
    case = hemisphere_case(element_size, stroke, tmp_path / f"h{element_size}_{comm.size}")
    sim = build_simulation(case, comm, progress=False)
    summary = sim.run()
    return sim, summary


def test_max_shear_angle_is_mesh_converged(tmp_path):
    """Maximum shear angle at full stroke differs by < 2 deg between 6.67 mm and 5 mm elements."""
    _, coarse = run(200 / 30, MPI.COMM_SELF, tmp_path)
    _, fine = run(5.0, MPI.COMM_SELF, tmp_path)
    assert 25.0 < fine["max_shear_angle_deg"] < 45.0
    assert abs(fine["max_shear_angle_deg"] - coarse["max_shear_angle_deg"]) < 2.0
    assert fine["max_penetration_over_thickness"] < 0.05
    assert fine["peak_tool_forces_N"]["holder"] == pytest.approx(200.0, rel=1e-3)
    assert fine["damping_to_punch_force_ratio"] < 0.01  # the numerical damping is negligible


def _gathered_field(sim, comm):
    ply = sim.model.ply
    n = ply.V.dofmap.index_map.size_local
    X = ply.reference_points()[:n, :2]
    U = ply.u.x.array.reshape(-1, 3)[:n]
    X = np.concatenate(comm.allgather(X))
    U = np.concatenate(comm.allgather(U))
    order = np.lexsort((np.round(X[:, 1], 6), np.round(X[:, 0], 6)))
    return X[order], U[order]


@pytest.mark.mpi
def test_one_and_two_ranks_give_the_same_displacement(tmp_path_factory):
    comm = MPI.COMM_WORLD
    assert comm.size == 2
    tmp = tmp_path_factory.mktemp("hemi") if comm.rank == 0 else None
    tmp = comm.bcast(tmp, root=0)
    serial = None
    if comm.rank == 0:
        sim1, s1 = run(200 / 30, MPI.COMM_SELF, tmp, stroke=20.0)
        serial = _gathered_field(sim1, MPI.COMM_SELF)
    serial = comm.bcast(serial, root=0)
    sim2, s2 = run(200 / 30, comm, tmp, stroke=20.0)
    X2, U2 = _gathered_field(sim2, comm)
    X1, U1 = serial
    np.testing.assert_allclose(X1, X2, atol=1e-9)
    rel = np.abs(U1 - U2).max() / np.abs(U1).max()
    assert rel < 1e-6, rel
