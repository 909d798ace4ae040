"""Inertia of the scaled areal mass (forms/body.py inertia_potential, [solver] mass_scaling)."""

import numpy as np
import pytest
from mpi4py import MPI

from conftest import solve_steps
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.model import FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.solver import FormingSolver

G = 9810.0  # mm/s^2


def _free_fall(mass_scaling, steps=5, dt=0.01):
    msh, _ = structured_rectangle(MPI.COMM_WORLD, 40.0, 20.0, 4, 2)
    mat = WovenFabric((FibreTension(100.0), FibreTension(100.0)), ShearLaw((0.05,)))
    ply = Ply(msh, mat, 0.5, areal_weight_g_m2=743.0)
    model = FormingModel(ply, [], gravity=(0.0, 0.0, -G), damping=0.0, bending=False, mass_scaling=mass_scaling)
    solver = FormingSolver(model)
    solve_steps(model, solver, dt * np.arange(1, steps + 1))
    return model, ply


def test_free_fall_under_scaled_inertia_follows_backward_euler():
    """A free blank under gravity: backward Euler gives u_N = (g / s) dt^2 N (N + 1) / 2 exactly.

    The weight is the real mass, the inertia the mass times s, so the fall is s times slower;
    without the inertia term this blank has no solution (a free body under a net force).
    """
    s, steps, dt = 10.0, 5, 0.01
    model, ply = _free_fall(s, steps, dt)
    uz = ply.u.x.array.reshape(-1, 3)[:, 2]
    expected = -(G / s) * dt**2 * steps * (steps + 1) / 2.0
    assert np.allclose(uz, expected, rtol=1e-8), (uz.min(), uz.max(), expected)
    # the net inertial force balances the weight
    area = 40.0 * 20.0
    assert model.inertia_force()[2] == pytest.approx(-ply.areal_mass * area * G, rel=1e-8)


def test_no_inertia_term_without_mass_scaling():
    msh, _ = structured_rectangle(MPI.COMM_WORLD, 10.0, 10.0, 2, 2)
    mat = WovenFabric((FibreTension(100.0), FibreTension(100.0)), ShearLaw((0.05,)))
    model = FormingModel(Ply(msh, mat, 0.5, areal_weight_g_m2=743.0), [], bending=False)
    assert model.inertia_term is None and not any(t.name == "inertia" for t in model.terms)
    assert np.all(model.inertia_force() == 0.0)
