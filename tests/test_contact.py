"""Penalty contact, Coulomb friction and the force-controlled blank holder."""

import numpy as np
import pytest
from mpi4py import MPI

from conftest import solve_steps
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.model import DirichletCondition, FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.solver import FormingSolver
from drape_fenicsx.tables import Table1D
from drape_fenicsx.tools import Plane, Tool

T = 0.5  # ply thickness, mm


def _ply(size=40.0, n=8):
    msh, tags = structured_rectangle(MPI.COMM_WORLD, size, size, n, n)
    mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.05,)))
    return Ply(msh, mat, T, (0.0, 90.0), facet_tags=tags), size * size


def _die(mu):
    return Tool("die", Plane((0.0, 0.0, -T / 2), (0.0, 0.0, 1.0)), friction=mu)


def test_ply_pressed_flat_contact_force_equals_load():
    p = 0.01  # MPa, pressing down (force -p n with the reference normal +z)
    ply, area = _ply()
    # a touching ply has no in-plane stiffness before pressure builds up: a trace of damping
    model = FormingModel(ply, [_die(0.3)], pressure=lambda t: p * t, damping=1e-8)
    solver = FormingSolver(model)
    solve_steps(model, solver, [0.5, 1.0])
    tt = model.tool_terms[0]
    force = tt.force()
    assert force[2] == pytest.approx(p * area, rel=1e-8)
    assert abs(force[0]) < 1e-8 and abs(force[1]) < 1e-8
    penetration = p / tt.k_n
    gap_min = MPI.COMM_WORLD.allreduce(model.nodal_gaps()[0].min(), op=MPI.MIN)
    assert -gap_min == pytest.approx(penetration, rel=1e-6)
    assert -gap_min < 0.05 * T  # stated bound: penetration below 5 % of the thickness


@pytest.mark.parametrize("mu", [0.2, 0.45])
def test_sliding_block_takes_mu_N(mu):
    """Pull a ply over the die by one edge under a normal load N: pull force = mu N (2 %)."""
    p = 0.02
    ply, area = _ply(20.0, 4)
    N = p * area
    pull = DirichletCondition(lambda x: np.isclose(x[0], 10.0), (0,), lambda t: (6.0 * t,))  # leading edge
    model = FormingModel(ply, [_die(mu)], pressure=lambda t: p, dirichlet=[pull], damping=1e-8)
    solver = FormingSolver(model)
    solve_steps(model, solver, [0.1, 0.25, 0.5, 0.75, 1.0])  # up to 6 mm of slip
    pull_force = solver.reaction(0)[0]
    assert pull_force == pytest.approx(mu * N, rel=0.02)
    friction = model.tool_terms[0].force()
    assert -friction[0] == pytest.approx(mu * N, rel=0.02)



def _pulled_block_friction(dt, **reg):
    """Friction force (N) on a ply pulled at 6 mm/s over the die under 0.02 MPa, last step dt."""
    p = 0.02
    ply, area = _ply(20.0, 4)
    pull = DirichletCondition(lambda x: np.isclose(x[0], 10.0), (0,), lambda t: (6.0 * t,))
    model = FormingModel(ply, [_die(0.3)], pressure=lambda t: p, dirichlet=[pull], damping=1e-8, **reg)
    solver = FormingSolver(model)
    solve_steps(model, solver, [0.1, 0.25, 0.5, 0.5 + dt])  # slides first, then one step of dt
    return -model.tool_terms[0].force()[0], 0.3 * p * area


def test_rate_form_friction_regularisation_is_independent_of_the_step():
    """eps = v_eps dt: full Coulomb friction at small and large steps (fixed eps loses it)."""
    for dt in (0.005, 0.1):  # 0.03 mm and 0.6 mm of slip in the last step
        f, muN = _pulled_block_friction(dt, friction_regularisation_rate=0.1)  # v / v_eps = 60
        assert f == pytest.approx(muN, rel=0.02)
    # the fixed slip-per-step form with eps = 0.05 mm: s/sqrt(s^2 + eps^2) = 0.51 at 0.03 mm
    f, muN = _pulled_block_friction(0.005, friction_regularisation=0.05)
    assert f == pytest.approx(0.03 / np.hypot(0.03, 0.05) * muN, rel=0.05)

def test_blank_holder_force_control_tracks_the_target():
    """A holder pressed with a prescribed force ramp: measured force = target within 1 %."""
    ply, area = _ply()
    holder = Tool("holder", Plane((0.0, 0.0, T / 2 + 0.3), (0.0, 0.0, -1.0)), (0.0, 0.0, -1.0), "force",
                  force=Table1D((0.0, 1.0), (50.0, 250.0)), friction=0.2, max_travel=5.0)
    model = FormingModel(ply, [_die(0.2), holder], damping=1e-6)
    solver = FormingSolver(model)
    for t in (0.25, 0.5, 1.0):
        solve_steps(model, solver, [t])
        target = 50.0 + 200.0 * t
        holder_terms = model.tool_terms[1]
        assert holder_terms.press_force() == pytest.approx(target, rel=1e-2)
        # equilibrium: the die carries the holder force
        assert -model.tool_terms[0].press_force() == pytest.approx(target, rel=1e-2)
