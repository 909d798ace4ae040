"""The explicit driver's force kernels equal the UFL residual of every term, to round-off.

A two-ply stack (0/90 on +-45, each on its own fibre-aligned mesh) is deformed into a bumpy,
sheared, partly penetrating state with a different previous state (so that slips, velocities
and rates are non-zero) under a spherical punch, a flat die and a force-controlled holder,
with gravity, damping, a follower pressure and a process add-on (corner forces). Each term's
explicit evaluation is compared with its UFL residual assembled by DOLFINx.
"""

import numpy as np
import pytest
import ufl
from dolfinx import fem, la
from mpi4py import MPI

from drape_fenicsx.explicit.forces import ExplicitForces
from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
from drape_fenicsx.model import FormingModel
from drape_fenicsx.tools import Plane, PlateWithHole, Sphere, Tool, constant_speed_travel
from drape_fenicsx.tables import Table1D

ROUND_OFF = 1e-11  # relative to the largest nodal force of the term


def _model(comm, gravity=True, woven_table=False):
    shear = ShearLaw((0.02, 0.0, 0.05), locking_angle_deg=40.0, locking_stiffness=2.0)
    tension = FibreTension(800.0, compression_factor=0.02)
    if woven_table:  # a tabulated tension: assembled from UFL, not the compiled kernel
        tension = FibreTension(800.0, table=Table1D((-0.01, 0.0, 0.02), (-0.1, 0.0, 20.0)))
    mat = WovenFabric((tension, FibreTension(900.0)), shear, bending=OrthotropicBending(3.0, 2.0))
    layers = [Layer("bottom", mat, 0.6, (0.0, 90.0), areal_weight_g_m2=600.0),
              Layer("top", mat, 0.6, (45.0, -45.0), areal_weight_g_m2=600.0)]
    msh, cells, facets, _ = stack_mesh(comm, layers, rectangle_outline(120.0, 80.0), 10.0)
    lam = Laminate(msh, cells, layers, z_bottom=-0.6, facet_tags=facets)
    tools = [Tool("punch", Sphere((0.0, 0.0, 40.6), 40.0), (0.0, 0.0, -1.0), "displacement",
                  constant_speed_travel(10.0, 0.0, 20.0), friction=0.3),
             Tool("die", Plane((0.0, 0.0, -0.7), (0.0, 0.0, 1.0)), friction=0.2),
             Tool("holder", PlateWithHole((0.0, 0.0, 0.7), (0.0, 0.0, -1.0), 45.0, 3.0), (0.0, 0.0, -1.0), "force",
                  force=Table1D((0.0, 10.0), (50.0, 50.0)), friction=0.25)]
    from drape_fenicsx.processes.wrinkle_control import NodalForces

    x = lam.reference_points()
    corner = np.flatnonzero((lam.node_layer == 1) & (np.abs(x[:, 0]) > 55.0) & (np.abs(x[:, 1]) > 35.0))
    pull = NodalForces([corner], [(1.0, 0.5, 0.0)], 5.0)  # a process add-on: assembled from its UFL residual
    model = FormingModel(lam, tools, gravity=(0.0, 0.0, -9810.0) if gravity else None, damping=1e-5,
                         pressure=lambda t: 1e-3, friction_regularisation_rate=0.5, mass_scaling=0.0,
                         extras=[pull])
    return model


def _deform(model):
    ply = model.ply
    X = ply.reference_points()
    r2 = X[:, 0] ** 2 + X[:, 1] ** 2
    u = np.zeros_like(X)
    u[:, 2] = -8.0 * np.exp(-r2 / 30.0**2) + 0.05 * np.sin(X[:, 0] / 7.0) * np.cos(X[:, 1] / 5.0)
    u[:, 0] = 0.01 * X[:, 1] * np.exp(-r2 / 50.0**2) + 0.02 * np.cos(X[:, 1] / 9.0)
    u[:, 1] = -0.008 * X[:, 0] * np.exp(-r2 / 50.0**2)
    up = 0.97 * u
    up[:, 0] -= 0.01
    model.set_increment(0.3, 0.01)
    ply.u_prev.x.array[:] = up.ravel()
    ply.u.x.array[:] = u.ravel()
    for tt in model.tool_terms:
        if tt.tool.name == "punch":
            tt.s_prev.value, tt.s.value = 8.4, 8.5
        if tt.tool.name == "holder":
            tt.s_prev.value, tt.s.value = 0.55, 0.6
    model.dt.value = 0.01
    return up


def _assembled(form, lay):
    b = fem.assemble_vector(fem.form(form))
    b.scatter_reverse(la.InsertMode.add)
    return b.array.reshape(-1, 3)[: lay.n_owned]


def _check(name, explicit, ufl_residual, comm):
    scale = comm.allreduce(float(np.abs(ufl_residual).max(initial=0.0)), op=MPI.MAX)
    err = comm.allreduce(float(np.abs(explicit - ufl_residual).max(initial=0.0)), op=MPI.MAX)
    assert scale > 0, f"{name}: the test state gives no force"
    assert err <= ROUND_OFF * scale, f"{name}: max error {err:.3g} against a largest force {scale:.3g}"


@pytest.fixture(scope="module")
def deformed():
    comm = MPI.COMM_WORLD
    model = _model(comm)
    up = _deform(model)
    model.ply_contact.new_increment()  # pairs at u_prev, as the explicit driver's first step
    forces = ExplicitForces(model)
    forces.ply_contact.start(up.reshape(-1, 3))
    forces.evaluate()
    return model, forces


def test_membrane_kernel_equals_the_ufl_residual(deformed):
    model, forces = deformed
    lay = forces.layout
    E = np.zeros((lay.n_local, 3))
    forces.woven.add_residual(E, forces.positions())
    lay.add_ghosts_to_owners(E)
    ref = _assembled(ufl.derivative(model.membrane.energy, model.ply.u, model.v), lay)
    _check("membrane", E[: lay.n_owned], ref, model.comm)


def _check_bending(name, model, forces):
    """Nodal curvatures and bending forces of the kernel against the UFL bending operator."""
    lay = forces.layout
    model.bending.update()
    np.testing.assert_allclose(forces.bending.kappa[: lay.n_owned],
                               model.bending.kappa.x.array.reshape(-1, 3)[: lay.n_owned], rtol=0, atol=1e-14)
    E = np.zeros((lay.n_local, 3))
    forces.bending.add_force(E)
    lay.add_ghosts_to_owners(E)
    _check(name, E[: lay.n_owned], _assembled(model.bending.residual, lay), model.comm)


def test_bending_equals_the_ufl_residual(deformed):
    _check_bending("bending", *deformed)


@pytest.mark.parametrize("tool", ["punch", "die", "holder"])
def test_tool_contact_equals_the_ufl_residual(deformed, tool):
    model, forces = deformed
    lay = forces.layout
    k = [tt.tool.name for tt in model.tool_terms].index(tool)
    tc, tt = forces.tools[k], model.tool_terms[k]
    tc.screen(forces.positions())
    R = np.zeros((lay.n_owned, 3))
    tc.add_residual(R, forces.positions())
    assert tc.candidates.size < lay.n_owned  # screening leaves nodes out
    _check(tool, R, _assembled(tt.residual, lay), model.comm)


def test_force_control_density_equals_the_ufl_form(deformed):
    model, forces = deformed
    tt = model.term("tool.holder")
    tc = forces.tools[[t.tool.name for t in model.tool_terms].index("holder")]
    vals = tc._G(tc.candidates)
    G = model.comm.allreduce(float(np.dot(tc.m[tc.candidates], vals[:, 0])))
    G_ufl = model.comm.allreduce(fem.assemble_scalar(tt.G_form))
    assert G_ufl > 0
    assert G == pytest.approx(G_ufl, rel=1e-12)


def test_ply_contact_equals_its_assembled_residual(deformed):
    from dolfinx.fem import petsc as fem_petsc

    model, forces = deformed
    lay = forces.layout
    pc = model.ply_contact
    pc.update_fields()
    b = fem_petsc.create_vector(model.ply.V)
    pc.add_residual(b)
    ref = b.array_r.reshape(-1, 3)[: lay.n_owned].copy()
    b.destroy()
    _check("ply contact", forces.parts["ply_contact"], ref, model.comm)


def test_body_terms_equal_their_ufl_residuals(deformed):
    model, forces = deformed
    lay = forces.layout
    for name, group in (("damping", "damping"),):
        _check(name, forces.parts[group], _assembled(model.term(name).residual, lay), model.comm)
    body = sum(_assembled(model.term(n).residual, lay) for n in ("gravity", "pressure", "stage_hold", "corner_force"))
    _check("gravity + pressure + hold + add-on", forces.parts["body"], body, model.comm)


def test_total_equals_the_implicit_residual_without_inertia(deformed):
    model, forces = deformed
    lay = forces.layout
    model.bending.update()
    from dolfinx.fem import petsc as fem_petsc

    b = fem_petsc.create_vector(model.ply.V)
    model.ply_contact.update_fields()
    model.ply_contact.add_residual(b)
    pc = b.array_r.reshape(-1, 3)[: lay.n_owned].copy()
    b.destroy()
    ref = _assembled(model.residual, lay) + pc
    _check("total", forces.R, ref, model.comm)


def test_tabulated_tension_falls_back_to_the_ufl_residual():
    model = _model(MPI.COMM_WORLD, gravity=False, woven_table=True)
    _deform(model)
    forces = ExplicitForces(model)
    assert forces.woven is None and forces.membrane is not None


@pytest.mark.mpi
def test_explicit_forces_on_two_ranks(deformed):
    """The same checks on a partitioned mesh (ghost exchange, remote ply-contact masters)."""
    test_total_equals_the_implicit_residual_without_inertia(deformed)
    test_membrane_kernel_equals_the_ufl_residual(deformed)
    test_bending_equals_the_ufl_residual(deformed)


@pytest.fixture(scope="module")
def clamped():
    """A strip clamped at x = 0 (rotation held: the ``ds`` term of the bending pairing), bent,
    twisted and lifted at the clamp so that the clamped edges carry a normal jump."""
    from drape_fenicsx.meshes.blank import BOUNDARY_TAGS, structured_rectangle
    from drape_fenicsx.ply import Ply

    comm = MPI.COMM_WORLD
    mesh, tags = structured_rectangle(comm, 100.0, 30.0, 10, 3, center=(50.0, 15.0))
    mat = WovenFabric((FibreTension(800.0), FibreTension(900.0)), ShearLaw((0.02,)),
                      bending=OrthotropicBending(3.0, 2.0))
    ply = Ply(mesh, mat, 1.0, (0.0, 90.0), areal_weight_g_m2=600.0, facet_tags=tags, name="strip")
    model = FormingModel(ply, [], gravity=None, damping=0.0, clamp_tag=BOUNDARY_TAGS["left"])
    X = ply.reference_points()
    u = np.zeros_like(X)
    u[:, 2] = -4e-4 * X[:, 0] ** 2 + 0.02 * X[:, 0] * (X[:, 1] - 15.0) / 15.0 + 0.3 * np.sin(X[:, 1] / 6.0)
    u[:, 0] = 0.01 * X[:, 1]
    ply.u.x.array[:] = u.ravel()
    ply.u.x.scatter_forward()
    forces = ExplicitForces(model)
    forces.evaluate()
    return model, forces


def test_clamped_bending_equals_the_ufl_residual(clamped):
    model, forces = clamped
    lay = forces.layout
    assert forces.bending.clamped
    _check_bending("clamped bending", model, forces)
    # the clamp matters here: without its edges the pairing differs at the clamped nodes
    X = model.ply.reference_points()[: lay.n_owned]
    at_clamp = np.abs(X[:, 0]) < 1e-9
    k = model.comm.allreduce(float(np.abs(forces.bending.kappa[: lay.n_owned][at_clamp]).max(initial=0.0)), op=MPI.MAX)
    assert k > 1e-4, k


@pytest.mark.mpi
def test_clamped_bending_on_two_ranks(clamped):
    test_clamped_bending_equals_the_ufl_residual(clamped)
