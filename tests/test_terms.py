"""The forming model as a list of terms: the residual is the sum of the terms' own residuals (each
compiles and assembles alone), every term's state survives state()/restore(), and the solver tells a
failure inside a callback (raised as it is, on every rank, at once) from non-convergence (cut back)."""

import faulthandler

import numpy as np
import pytest
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
from drape_fenicsx.model import FormingModel
from drape_fenicsx.processes.wrinkle_control import corner_forces
from drape_fenicsx.solver import FormingSolver
from drape_fenicsx.tables import Table1D
from drape_fenicsx.terms import State, Term
from drape_fenicsx.tools import Plane, RoundedBox, Sphere, Tool, constant_speed_travel

T = 0.5


def _stack(comm):
    mat = WovenFabric((FibreTension(500.0), FibreTension(500.0)), ShearLaw((0.05, 0.0, 0.02)),
                      viscosity=0.01, bending=OrthotropicBending(1.0, 1.0))
    layers = [Layer("bottom", mat, T, (0.0, 90.0), 743.0), Layer("top", mat, T, (45.0, -45.0), 743.0)]
    msh, cells, facets, _ = stack_mesh(comm, layers, rectangle_outline(60.0, 40.0), 10.0)
    return Laminate(msh, cells, layers, z_bottom=-T, facet_tags=facets)


def _model(comm, extras=()):
    """Every kind of term: membrane (+ viscosity), gravity, damping, inertia, stage hold, three tools
    (one force-controlled), follower pressure, bending, ply contact and a process add-on."""
    lam = _stack(comm)
    tools = [Tool("die", Plane((0.0, 0.0, -T), (0.0, 0.0, 1.0)), friction=0.2),
             Tool("punch", Sphere((0.0, 0.0, T + 20.5), 20.0), (0.0, 0.0, -1.0), "displacement",
                  constant_speed_travel(5.0, 0.0, 10.0), friction=0.3),
             Tool("holder", RoundedBox((25.0, 0.0, T + 2.5), (5.0, 20.0, 2.0), 1.0), (0.0, 0.0, -1.0), "force",
                  force=Table1D((0.0, 1e9), (5.0, 5.0)), friction=0.1, max_travel=20.0)]
    forces = corner_forces(lam, [(-30.0, -20.0), (30.0, 20.0)], 1.0)
    model = FormingModel(lam, tools, gravity=(0.0, 0.0, -9810.0), damping=1e-5, mass_scaling=100.0,
                         pressure=lambda t: 1e-3 * t, extras=[forces, *extras])
    return model


def _assemble(form):
    b = fem_petsc.assemble_vector(fem.form(form))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    out = b.array_r.copy()
    b.destroy()
    return out


@pytest.mark.parametrize("comm", [MPI.COMM_WORLD], ids=["world"])
def test_residual_is_the_sum_of_the_terms(comm):
    model = _model(comm)
    names = [t.name for t in model.terms]
    assert names == ["membrane", "gravity", "damping", "inertia", "stage_hold", "tool.die", "tool.punch",
                     "tool.holder", "pressure", "bending", "ply_contact", "corner_force"]
    model.set_active_layers([0])  # the top ply held back: the stage-hold springs act
    model.set_increment(0.4, 0.4)
    rng = np.random.default_rng(3)
    model.ply.u.x.array[:] += rng.uniform(-0.2, 0.2, model.ply.u.x.array.size)
    model.ply.u.x.scatter_forward()
    model.update_nonlinear_state()
    full = _assemble(model.residual)
    parts = {t.name: _assemble(t.residual) for t in model.terms if t.residual is not None}
    assert model.ply_contact.residual is None  # (assembled by the solver, outside UFL)
    scale = np.abs(full).max()
    zero = [n for n, p in parts.items() if comm.allreduce(np.abs(p).max(initial=0.0), op=MPI.MAX) == 0]
    assert scale > 0 and not zero, zero
    parts = list(parts.values())
    np.testing.assert_allclose(sum(parts), full, rtol=0, atol=1e-12 * scale)
    # the attributes the explicit driver reads
    punch = model.term("tool.punch")
    assert punch.s.value == pytest.approx(2.0) and punch.k_n > 0 and punch.law.is_active()
    assert float(fem.assemble_scalar(fem.form(ufl.dot(punch.traction, punch.traction) * ufl.dx))) >= 0.0
    assert model.membrane.sections and model.membrane.viscous_potential is not None
    assert model.term("gravity").gravity.value[2] == -9810.0 and model.term("damping").coefficient == 1e-5
    assert model.term("inertia").mass_scaling == 100.0 and model.term("stage_hold").stiffness > 0
    assert model.bending.law is not None and model.bending.D.shape[-2:] == (3, 3)


def test_state_restore_round_trip():
    """A model advanced two increments, saved, advanced again and restored is where it was saved
    (the two-ply hemisphere with inertia and an add-on: every kind of state)."""
    from conftest import demo_case
    from drape_fenicsx.case.build import build_blank, build_simulation

    case = demo_case({"mesh.element_size_mm": 20.0, "solver.mass_scaling": 10.0})
    ply = case.plies[0].model_copy(update={"thickness_mm": 0.6})
    case = case.updated({"plies": [ply, ply.model_copy(update={"name": "top", "fibre_angles_deg": [45.0, -45.0]})]})
    blank = build_blank(case, MPI.COMM_SELF)
    sim = build_simulation(case, MPI.COMM_SELF, blank=blank, write=False, progress=False,
                           extras=[corner_forces(blank, [(-100.0, -100.0), (100.0, 100.0)], 0.05)])
    model, solver = sim.model, sim.solver
    assert {"inertia", "stage_hold", "ply_contact", "bending", "corner_force"} <= {t.name for t in model.terms}
    t = 0.0
    for dt in (0.1, 0.1):
        model.set_increment(t + dt, dt)
        ok, _, _ = solver.solve()
        assert ok
        model.accept()
        t += dt
    owners = [model, *model.terms, solver]
    saved = []
    for obj in owners:
        st = obj.state()
        saved.append(State({k: (sp, None if a is None else np.array(a, copy=True)) for k, (sp, a) in st.nodal.items()},
                           dict(st.scalars)))
    ref_u = model.ply.u.x.array.copy()
    model.set_increment(t + 0.1, 0.1)
    assert solver.solve()[0]
    model.accept()
    assert not np.array_equal(model.ply.u.x.array, ref_u)
    for obj, st in zip(owners, saved):
        obj.restore(st)
    np.testing.assert_array_equal(model.ply.u.x.array, ref_u)
    for obj, st in zip(owners, saved):
        now = obj.state()
        assert now.scalars == st.scalars, obj
        for k, (_, a) in st.nodal.items():
            b = now.nodal[k][1]
            assert (a is None and b is None) or np.array_equal(np.asarray(a), np.asarray(b)), (obj, k)


class _Broken(Term):
    """An add-on with a coding error in its update (on ``rank`` only, or everywhere)."""

    name = "broken"

    def __init__(self, rank=None):
        self.rank, self.calls = rank, 0

    def build(self, model):
        self.residual = None
        self.comm = model.comm

    def update(self):
        self.calls += 1
        if self.calls > 1 and (self.rank is None or self.comm.rank == self.rank):
            raise ZeroDivisionError("a bug in an add-on")


def _sim(comm, extra):
    from drape_fenicsx.simulation import Simulation
    from drape_fenicsx.stepping import IncrementControl

    model = _model(comm, extras=[extra])
    return Simulation(model, FormingSolver(model), IncrementControl(1.0, 0.1, 1e-3, 0.1), progress=False)


def test_a_bug_in_a_callback_is_raised_as_itself_not_cut_back():
    sim = _sim(MPI.COMM_SELF, _Broken())
    with pytest.raises(ZeroDivisionError, match="a bug in an add-on"):
        sim.run()
    assert sim.control.total_cutbacks == 0 and sim.increments == 0


def test_non_convergence_is_still_cut_back():
    """Newton capped at one iteration cannot converge: solve() says so (no exception) and the
    stepping cuts back until it gives up with a ConvergenceError."""
    from drape_fenicsx.errors import ConvergenceError
    from drape_fenicsx.simulation import Simulation
    from drape_fenicsx.stepping import IncrementControl

    model = _model(MPI.COMM_SELF)
    solver = FormingSolver(model, {"snes_max_it": 1})
    sim = Simulation(model, solver, IncrementControl(1.0, 0.1, 0.02, 0.1), progress=False)
    with pytest.raises(ConvergenceError):
        sim.run()
    assert sim.control.total_cutbacks >= 3


@pytest.mark.mpi
@pytest.mark.parametrize("rank", [None, 0])
def test_a_bug_on_one_rank_is_raised_on_every_rank_without_hanging(rank):
    comm = MPI.COMM_WORLD
    faulthandler.dump_traceback_later(240, exit=True)
    try:
        sim = _sim(comm, _Broken(rank))
        with pytest.raises((ZeroDivisionError, RuntimeError)) as info:
            sim.run()
        if rank is None or comm.rank == rank:
            assert isinstance(info.value, ZeroDivisionError)
        else:
            assert "another rank" in str(info.value)
        comm.barrier()  # every rank got here: nobody is left in a collective
    finally:
        faulthandler.cancel_dump_traceback_later()


@pytest.mark.mpi
def test_residual_is_the_sum_of_the_terms_on_two_ranks():
    test_residual_is_the_sum_of_the_terms(MPI.COMM_WORLD)
