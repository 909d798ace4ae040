"""The implicit equilibrium check of explicit runs: Newton, then continuation in pseudo time.

A heavy strip clamped at one end is released flat under its own weight: far from its hanging
equilibrium, where plain Newton for one increment at rest does not converge. The continuation
in pseudo time must reach the static state that the implicit cantilever test finds by load
increments (the same discrete energy), and leave the residual of the quasi-static model (the
pseudo-time springs at zero) below the solver's tolerance.
"""

import numpy as np
import pytest
from mpi4py import MPI

from drape_fenicsx.characterisation.cantilever import CantileverTest
from drape_fenicsx.explicit.equilibrium import ImplicitEquilibrium
from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import BOUNDARY_TAGS, structured_rectangle
from drape_fenicsx.model import DirichletCondition, FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.units import STANDARD_GRAVITY_MM_S2

L, B, H, D = 60.0, 10.0, 5.0, 0.5  # strip length, width, element size (mm), bending (N mm)
WEIGHT = 600.0  # g/m^2: a large deflection, about 30 % of the length


def _strip_model(comm, pseudo_time=True):
    mat = WovenFabric((FibreTension(2.0), FibreTension(2.0)), ShearLaw((0.05,)), bending=OrthotropicBending(D, D))
    mesh, tags = structured_rectangle(comm, L, B, int(L / H), int(B / H), center=(0.5 * L, 0.5 * B))
    ply = Ply(mesh, mat, 1.0, (0.0, 90.0), areal_weight_g_m2=WEIGHT, facet_tags=tags, name="strip")
    clamp = DirichletCondition(lambda x: np.abs(x[0]) < 1e-9 * L, (0, 1, 2), name="clamp")
    model = FormingModel(ply, [], gravity=(0.0, 0.0, -STANDARD_GRAVITY_MM_S2), dirichlet=[clamp],
                         mass_scaling=0.0, damping=0.0, clamp_tag=BOUNDARY_TAGS["left"], pseudo_time=pseudo_time)
    return mat, ply, model


def _tip_deflection(ply, model) -> float:
    comm = model.comm
    n = ply.V.dofmap.index_map.size_local
    tip = np.abs(ply.reference_points()[:n, 0] - L) < 1e-9
    z = ply.u.x.array.reshape(-1, 3)[:n][tip, 2]
    return -comm.allreduce(float(z.sum()), op=MPI.SUM) / comm.allreduce(int(tip.sum()), op=MPI.SUM)


def test_pseudo_time_continuation_reaches_the_static_state_newton_misses():
    comm = MPI.COMM_WORLD
    mat, ply, model = _strip_model(comm)
    reference = CantileverTest(mat, L, B, WEIGHT, thickness_mm=1.0, element_size_mm=H, increments=16,
                               comm=comm).run().tip_deflection_mm[-1]
    eq = ImplicitEquilibrium(model, dt=0.01, relaxed_residual=0.0)
    newton = eq.solve_at_rest(0.01)
    assert not newton["converged"]  # released flat, too far from rest for one Newton
    assert np.all(ply.u.x.array == 0.0)  # and the state was restored
    # the residual "after" is that of the state left (the start state), a number, not NaN
    assert newton["residual_after_N"] == newton["residual_before_N"] > 1e-4
    report = eq.solve_by_continuation(0.01)
    tip = _tip_deflection(ply, model)
    print(f"strip tip: continuation {tip:.10g} mm, load increments {reference:.10g} mm; "
          f"{len(report['pseudo_time_steps'])} pseudo steps, {report['newton_iterations']} Newton iterations")
    assert report["converged"]
    assert reference > 0.25 * L
    assert tip == pytest.approx(reference, rel=1e-5)
    assert report["residual_after_N"] <= 1e-8 < 1e-4 < report["residual_before_N"]
    assert model.pseudo_time_term.stiffness.value == 0.0  # the model is quasi-static again


def test_a_stalled_check_reports_its_lowest_residual_state_and_keeps_the_explicit_one():
    """A continuation stopped by its Newton budget before rest: the result stays the start (the
    "explicit") state, and the report gives the lowest static residual reached with what that
    state changes (largest nodal move, max shear, draw-in), all measured on the state kept."""
    from types import SimpleNamespace

    from drape_fenicsx.simulation import DrawIn

    comm = MPI.COMM_WORLD
    _, ply, model = _strip_model(comm)
    eq = ImplicitEquilibrium(model, dt=0.01, relaxed_residual=0.0, cutbacks=0, pseudo_iterations=200)
    sim = SimpleNamespace(driver=SimpleNamespace(time=0.01), draw_in=DrawIn(model))
    report = eq.final_check(sim)
    assert not report["converged"] and report["result"].startswith("explicit state")
    assert np.all(ply.u.x.array == 0.0) and np.all(ply.u_prev.x.array == 0.0)  # the start state is kept
    low = report["lowest_residual_state"]
    assert low["residual_N"] == report["lowest_residual_N"] < 0.5 * report["residual_before_N"]
    assert report["residual_after_N"] == report["residual_before_N"]
    # the stored state is the one whose residual was reported; its move is the sag towards rest
    ply.u.x.array[:] = eq.lowest_state[1]
    ply.u.x.scatter_forward()
    assert eq.residual_norm() == pytest.approx(low["residual_N"], rel=1e-10)
    n = ply.V.dofmap.index_map.size_local
    move = comm.allreduce(float(np.linalg.norm(ply.u.x.array.reshape(-1, 3)[:n], axis=1).max()), op=MPI.MAX)
    assert low["max_displacement_change_mm"] == pytest.approx(move, rel=1e-12) and 0.0 < move < 0.5 * L
    assert low["max_shear_change_deg"] == pytest.approx(model.max_shear_angle_deg(), abs=1e-12)
    assert np.isfinite(low["draw_in_max_change_mm"])
    # where the residual sits: the largest nodal force is part of the residual norm
    for where, norm in ((low["residual_where"], low["residual_N"]),
                        (report["residual_where_before"], report["residual_before_N"])):
        assert where["ply"] == "strip"
        assert norm / np.sqrt(ply.V.dofmap.index_map.size_global) <= where["largest_nodal_N"] <= norm * (1 + 1e-12)
        assert 0.0 < where["share_of_residual_squared_on_10_largest_nodes"] <= 1.0
        assert 0.0 <= where["at_reference_mm"][0] <= L and 0.0 <= where["at_reference_mm"][1] <= B


@pytest.mark.mpi
def test_a_stalled_check_on_two_ranks():
    test_a_stalled_check_reports_its_lowest_residual_state_and_keeps_the_explicit_one()


@pytest.mark.mpi
def test_pseudo_time_continuation_on_two_ranks():
    test_pseudo_time_continuation_reaches_the_static_state_newton_misses()


def test_pseudo_time_springs_leave_the_quasi_static_residual_unchanged():
    """At zero stiffness the term adds nothing; at k it adds k (u - u_a) at the vertices."""
    from dolfinx import fem
    from dolfinx.fem import petsc as fem_petsc

    comm = MPI.COMM_WORLD
    _, ply, model = _strip_model(comm)
    _, ply0, model0 = _strip_model(comm, pseudo_time=False)
    rng = np.random.default_rng(3)
    u = 0.3 * rng.standard_normal(ply.u.x.array.shape)
    for p in (ply, ply0):
        p.u.x.array[:] = u
        p.u_prev.x.array[:] = 0.0
    pt = model.pseudo_time_term
    vectors = []
    for m, k in ((model, 0.0), (model0, 0.0), (model, 2.5)):
        pt.stiffness.value = k
        m.update_nonlinear_state()
        b = fem_petsc.assemble_vector(fem.form(m.residual))
        b.ghostUpdate()
        vectors.append(b.array.copy())
    pt.stiffness.value = 0.0
    assert np.allclose(vectors[0], vectors[1], rtol=0, atol=1e-12 * np.abs(vectors[1]).max())
    # the vertex rule: nodal area x k x (u - u_a), with u_a = 0 here
    area = fem_petsc.assemble_vector(fem.form(ufl_one(ply)))
    area.ghostUpdate()
    extra = (vectors[2] - vectors[0]).reshape(-1, 3)
    n = ply.V.dofmap.index_map.size_local
    expected = 2.5 * area.array[:n, None] * u.reshape(-1, 3)[:n]
    assert np.allclose(extra[:n], expected, rtol=1e-10, atol=1e-12)


def ufl_one(ply):
    """The lumped (vertex-rule) nodal area as a 1-form on the scalar P1 space."""
    import basix.ufl
    import ufl
    from dolfinx import fem as dfem

    from drape_fenicsx.forms.quadrature import dx_vertex

    Q = dfem.functionspace(ply.mesh, basix.ufl.element("Lagrange", ply.mesh.basix_cell(), 1))
    return ufl.TestFunction(Q) * dx_vertex(ply.mesh)


def test_bad_continuation_budget_names_the_key_and_range():
    import tomllib

    from conftest import REPO
    from drape_fenicsx.case import parse_case
    from drape_fenicsx.errors import CaseError

    data = tomllib.loads((REPO / "demos" / "hemisphere.toml").read_text())
    data["solver"].setdefault("explicit", {})["equilibrium_continuation_iterations"] = -1
    with pytest.raises(CaseError) as info:
        parse_case(data, "case.toml")
    text = str(info.value)
    assert "case.toml" in text and "[solver.explicit.equilibrium_continuation_iterations]" in text, text
    assert "0 to 100000 Newton iterations" in text, text


def test_trust_line_of_a_stalled_check_gives_the_lowest_residual_state():
    from drape_fenicsx.explicit.simulation import _lowest_state_text

    eq = {"converged": False, "lowest_residual_state": {"residual_N": 43.9, "max_shear_change_deg": 0.285,
                                                        "draw_in_max_change_mm": 0.0486,
                                                        "max_displacement_change_mm": 1.13}}
    text = _lowest_state_text(eq)
    assert "lowest residual 43.9 N" in text and "+0.285 deg" in text and "+0.0486 mm" in text and "1.13 mm" in text
    eq["lowest_residual_state"]["residual_where"] = {
        "largest_nodal_N": 12.5, "ply": "ud_45", "at_reference_mm": [-120.0, 80.5, 0.0],
        "at_current_mm": [-100.0, 70.0, -30.0], "share_of_residual_squared_on_10_largest_nodes": 0.42}
    text = _lowest_state_text(eq)
    assert "largest nodal force 12.5 N on ply ud_45 at (-120, 80.5) mm" in text and "42 % of |R|^2" in text, text
    assert _lowest_state_text(dict(eq, converged=True)) == ""  # a converged check's state is the result
    assert _lowest_state_text({"converged": False}) == ""  # no continuation step lowered the residual
