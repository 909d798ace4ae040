"""Ply-ply contact in a stack: friction under large slip, action/reaction, pairing."""

import numpy as np
import pytest
from mpi4py import MPI

from drape_fenicsx.forms.contact import Coulomb
from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric
from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
from drape_fenicsx.model import DirichletCondition, FormingModel
from drape_fenicsx.solver import FormingSolver

T = 0.5


def _two_ply_drag(comm, mu, top_angles=(0.0, 90.0), steps=12, shear=0.05):
    mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((shear,)))
    layers = [Layer("bottom", mat, T, (0.0, 90.0), outline=rectangle_outline(100.0, 20.0, (0.0, 0.0))),
              Layer("top", mat, T, top_angles, outline=rectangle_outline(40.0, 20.0, (-30.0, 0.0)))]
    msh, cells, facets, _ = stack_mesh(comm, layers, rectangle_outline(100.0, 20.0), 5.0)
    lam = Laminate(msh, cells, layers, facet_tags=facets)
    x = lam.V.tabulate_dof_coordinates()
    lead = lambda ply: np.flatnonzero((ply.node_layer == 1) & np.isclose(x[:, 0], -10.0))  # noqa: E731  (top ply's leading edge)
    bcs = [DirichletCondition(select=lambda ply: ply.layer_nodes(0, owned_only=False), components=(0, 1, 2)),
           DirichletCondition(select=lead, components=(0,), value=lambda t: (30.0 * t,))]
    p = 0.02
    model = FormingModel(lam, [], pressure=lambda t: p, dirichlet=bcs, damping=1e-8, ply_ply_law=Coulomb(mu))
    solver = FormingSolver(model)
    forces, t_prev = [], 0.0
    for t in np.linspace(1.0 / steps, 1.0, steps):
        model.set_increment(t, t - t_prev)
        ok, its, reason = solver.solve()
        assert ok, (t, reason)
        model.accept()
        t_prev = t
        forces.append((30.0 * t, solver.reaction(1)[0]))
    area = comm.allreduce(model.ply_contact.m[model.ply_contact.slaves].sum())
    return np.array(forces), mu * p * area, model


@pytest.mark.parametrize("mu", [0.2, 0.4])
def test_two_plies_dragged_take_mu_N_independent_of_slip(mu):
    """Top ply pulled 30 mm over the bottom one (5 mm mesh): pull force = mu N (2 %) all along."""
    forces, muN, model = _two_ply_drag(MPI.COMM_WORLD, mu)
    assert np.all(np.abs(forces[:, 1] / muN - 1.0) < 0.02), forces[:, 1] / muN
    assert forces[-1, 0] == pytest.approx(30.0)
    assert model.ply_contact.stats["paired_fraction"] == pytest.approx(1.0)
    # accumulated relative slip of the top ply = the pulled distance (rigid sliding)
    acc = model.ply_contact.slip_accumulated[model.ply_contact.slaves]
    assert np.median(acc) == pytest.approx(30.0, rel=0.02)


def test_rotated_top_ply_on_its_own_mesh_slides_the_same():
    """A +-45 top ply (its own fibre-aligned mesh, nodes not on the bottom's) gives the same mu N.

    The ply is made shear-stiff (10 N/mm) so that it slides as a body instead of trellising
    like a bias-extension specimen under the pull.
    """
    forces, muN, _ = _two_ply_drag(MPI.COMM_WORLD, 0.3, top_angles=(45.0, -45.0), steps=8, shear=10.0)
    assert np.all(np.abs(forces[2:, 1] / muN - 1.0) < 0.02), forces[:, 1] / muN


@pytest.mark.mpi
def test_two_ply_drag_on_two_ranks():
    forces, muN, _ = _two_ply_drag(MPI.COMM_WORLD, 0.3, steps=6)
    assert np.all(np.abs(forces[:, 1] / muN - 1.0) < 0.02)


def _contact_jacobian_error(linearise):
    """|K_c d - FD(R_c, d)| / |FD| for the ply-ply contact alone, at a curved, sliding state."""
    from dolfinx.fem import petsc as fem_petsc
    from petsc4py import PETSc

    comm = MPI.COMM_WORLD
    _, _, model = _two_ply_drag(comm, 0.3, steps=2)
    pc = model.ply_contact
    pc.linearise_projection = linearise
    lam = model.ply
    model.set_increment(1.5, 0.5)  # pairs from the converged state
    X = lam.reference_points()
    top = lam.node_layer == 1
    u0 = lam.u_prev.x.array.reshape(-1, 3).copy()
    # curve the whole stack (a bump rotates the master normals), stretch the bottom ply in
    # plane (its increment varies along a triangle), press the top in and slide it by 1 mm
    u0[:, 2] += 3.0 * np.sin(np.pi * X[:, 0] / 60.0) * np.cos(np.pi * X[:, 1] / 40.0)
    u0[~top, 0] += 0.01 * X[~top, 0] + 0.004 * X[~top, 1]
    u0[top, 0] += 1.0
    u0[top, 2] -= 0.05
    u0 = u0.reshape(-1)
    gdof = np.repeat(3 * pc.global_nodes, 3) + np.tile(np.arange(3), pc.n_local)
    d = np.sin(12.9898 * gdof) + 0.5 * np.cos(4.1414 * gdof)  # same on every rank (ghosts)

    def residual(u):
        lam.u.x.array[:] = u
        pc.update_fields()
        b = fem_petsc.create_vector(lam.V)
        b.set(0.0)
        pc.add_residual(b)
        r = b.array_r.copy()
        b.destroy()
        return r

    h = 1e-6
    fd = (residual(u0 + h * d) - residual(u0 - h * d)) / (2.0 * h)
    residual(u0)  # the state of the linearisation
    n = 3 * pc.n_owned
    K = PETSc.Mat().create(comm=comm)
    K.setSizes(((n, 3 * pc.N), (n, 3 * pc.N)))
    K.setType(PETSc.Mat.Type.AIJ)
    K.setPreallocationCOO(pc.coo_rows, pc.coo_cols)
    K.setValuesCOO(pc.jacobian_values(), addv=PETSc.InsertMode.INSERT_VALUES)
    K.assemble()
    dv, y = K.createVecs()
    dv.array[:] = d[:n]
    K.mult(dv, y)
    err = comm.allreduce(float(np.sum((y.array_r - fd) ** 2)))
    ref = comm.allreduce(float(np.sum(fd**2)))
    for obj in (K, dv, y):
        obj.destroy()
    assert ref > 0 and comm.allreduce(int((pc.pairs >= 0).sum())) > 0  # slaves are paired
    return np.sqrt(err / ref)


def test_ply_contact_jacobian_matches_finite_differences():
    """The contact Jacobian with the projection linearised is the derivative of the residual.

    On a curved stack with 1 mm of slip in the increment the frozen projection (xi, n_m) is 30 %
    off (Newton then converges linearly); the linearised one matches central differences.
    """
    exact = _contact_jacobian_error(True)
    frozen = _contact_jacobian_error(False)
    assert exact < 1e-5, exact
    assert frozen > 100 * exact, (frozen, exact)


@pytest.mark.mpi
def test_ply_contact_jacobian_matches_finite_differences_on_two_ranks():
    """The same check with masters and slaves split over ranks (pairs cross the partition)."""
    assert _contact_jacobian_error(True) < 1e-5
