"""The explicit driver: energy conservation, stable step, contact at rest, a clamped cantilever
at rest, agreement with the implicit reference (partitions and restarts: ``test_explicit_checkpoint``)."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from conftest import REPO
from drape_fenicsx.case import load_case
from drape_fenicsx.explicit.driver import ExplicitDriver, ExplicitSettings, StableStepError
from drape_fenicsx.explicit.stable_step import power_iteration
from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
from drape_fenicsx.model import FormingModel
from drape_fenicsx.case.build import build_simulation
from drape_fenicsx.tools import Plane, Tool


def _ply(comm, size=(60.0, 40.0), h=10.0, angles=(0.0, 90.0), z_bottom=-0.25, weight=700.0, bending=None):
    mat = WovenFabric((FibreTension(500.0, compression_factor=1.0), FibreTension(500.0, compression_factor=1.0)),
                      ShearLaw((0.5,)), bending=bending or OrthotropicBending(5.0, 5.0))
    layers = [Layer("ply", mat, 0.5, angles, areal_weight_g_m2=weight)]
    msh, cells, facets, _ = stack_mesh(comm, layers, rectangle_outline(*size), h)
    return Laminate(msh, cells, layers, z_bottom=z_bottom, facet_tags=facets)


def test_free_vibration_conserves_energy():
    """An undamped, unloaded ply released from a smooth stretched and bent shape: kinetic +
    stored energy at the full steps (v_n the mean of the half-step velocities) stays constant
    to 1e-3 over 1000 steps while energy moves between the two. The step is a tenth of the
    stable one: central differences conserve a shadow energy that differs from this one by
    O((omega dt)^2)."""
    ply = _ply(MPI.COMM_WORLD)
    model = FormingModel(ply, [], damping=0.0, mass_scaling=0.0)
    drv = ExplicitDriver(model, ExplicitSettings(mass_scaling=100.0, time_step_safety=0.9))
    X = ply.reference_points()
    u = ply.u.x.array.reshape(-1, 3)
    u[:, 0] = 0.05 * np.sin(np.pi * X[:, 0] / 60.0)
    u[:, 2] = 0.5 * np.cos(np.pi * X[:, 0] / 60.0)
    ply.u.x.scatter_forward()
    drv.start()
    n = drv.layout.n_owned
    e0 = drv.forces.internal_energy()
    assert e0 > 0
    totals, kinetic = [], []
    for _ in range(1000):
        v_before = drv.v[:n].copy()
        stored = drv.forces.internal_energy()  # at u_n
        drv.step(0.1 * drv.dt_stable)
        v_n = 0.5 * (v_before + drv.v[:n])
        ke = drv.layout.sum(0.5 * (drv.mass[:n, None] * v_n**2).sum())
        totals.append(ke + stored)
        kinetic.append(ke)
    assert max(abs(t - e0) for t in totals) / e0 < 1e-3
    assert max(kinetic) > 0.2 * e0  # it vibrates: energy moves between the two


def test_work_balance_holds_with_bending_viscosity():
    """The ply of the free-vibration test with a bending viscosity (the viscous bending of the UD
    preform law): the vibration decays, and stored + kinetic + dissipated energy stays at the
    initial energy (to 1e-3 of it over 10,000 steps), with the viscous work booked as dissipation
    (the viscous moment is not stored energy). Booked as stored energy, as it was before, the
    viscous work is missing from the balance: an error of 10 % here."""
    from drape_fenicsx.materials_ud import ViscousBending

    ply = _ply(MPI.COMM_WORLD, bending=ViscousBending(5.0, 5.0, viscosity=0.5))
    model = FormingModel(ply, [], damping=0.0, mass_scaling=0.0)
    drv = ExplicitDriver(model, ExplicitSettings(mass_scaling=100.0, time_step_safety=0.9))
    assert drv.forces.bending.rate_dependent
    X = ply.reference_points()
    u = ply.u.x.array.reshape(-1, 3)
    u[:, 2] = 0.5 * np.cos(np.pi * X[:, 0] / 60.0)
    ply.u.x.scatter_forward()
    drv.start()
    e0 = drv.forces.internal_energy()
    n = drv.layout.n_owned
    dt = 0.05 * drv.dt_stable  # (the integrator's own energy error is O(dt^2): 7e-4 at 0.1 dt_stable)
    for _ in range(9999):
        drv.step(dt)
    stored = drv.forces.internal_energy()  # at u_n; the last step books the work centred at t_n
    v_before = drv.v[:n].copy()
    drv.step(dt)
    v_n = 0.5 * (v_before + drv.v[:n])  # (as in the free-vibration test)
    kinetic = drv.layout.sum(0.5 * (drv.mass[:n, None] * v_n**2).sum())
    eb = drv.energy_balance()
    dissipated = -eb["external_work_Nmm"]  # the viscous work is booked with the body terms
    print(f"e0 {e0:.4g}, stored {stored:.4g}, kinetic {kinetic:.4g}, viscous {dissipated:.4g} N mm")
    assert dissipated > 0.1 * e0  # the viscosity acts
    assert abs(stored + kinetic + dissipated - e0) < 1e-3 * e0


def test_step_above_the_stable_limit_is_refused():
    ply = _ply(MPI.COMM_WORLD)
    drv = ExplicitDriver(FormingModel(ply, [], damping=0.0), ExplicitSettings(mass_scaling=100.0))
    drv.start()
    with pytest.raises(StableStepError):
        drv.step(1.01 * drv.dt_stable)


def test_stable_step_bound_against_the_exact_limit():
    """The nodal (Gershgorin) bound is safe and not far off: the highest frequency of M^-1 K,
    by power iteration on the explicit forces and by Lanczos on the implicit Jacobian, allows
    1-2x the bound's step (the bound takes the full fibre stiffness, the flat state's tangent
    is half of it at the tension/compression switch)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    from drape_fenicsx.solver import FormingSolver

    comm = MPI.COMM_SELF
    ply = _ply(comm, size=(80.0, 60.0), h=8.0, angles=(30.0, 120.0))
    model = FormingModel(ply, [Tool("die", Plane((0.0, 0.0, -0.25), (0.0, 0.0, 1.0)))], damping=0.0)
    drv = ExplicitDriver(model, ExplicitSettings(mass_scaling=100.0, time_step_safety=1.0))
    drv.start()
    model.dt.value = 1e-3
    lam_power = power_iteration(drv.forces, drv.mass, drv.free, iterations=100)
    solver = FormingSolver(model)
    model.set_increment(1e-3, 1e-3)
    solver._jacobian(None, solver.problem.x, solver.J, solver.J)
    ai, aj, av = solver.J.getValuesCSR()
    K = sp.csr_matrix((av, aj, ai), shape=solver.J.getSize())
    Mi = sp.diags(1.0 / np.sqrt(np.repeat(drv.mass, 3)))
    lam_exact = sla.eigsh(Mi @ (0.5 * (K + K.T)) @ Mi, k=1, which="LA", return_eigenvectors=False)[0]
    assert lam_power == pytest.approx(lam_exact, rel=0.02)
    dt_exact = 2.0 / math.sqrt(lam_exact)
    assert drv.dt_stable <= dt_exact
    assert drv.dt_stable > 0.5 * dt_exact


def test_dropped_ply_comes_to_rest_at_the_penalty_penetration():
    """A ply falls 0.3 mm onto a rigid plane under gravity: with contact damping it comes to rest
    on its penalty springs, at the penetration m_A g / k_n of a uniform load."""
    ply = _ply(MPI.COMM_WORLD, z_bottom=0.05)
    die = Tool("die", Plane((0.0, 0.0, -0.25), (0.0, 0.0, 1.0)))
    model = FormingModel(ply, [die], gravity=(0.0, 0.0, -9810.0), damping=0.0, mass_scaling=0.0,
                         friction_regularisation_rate=0.5)
    drv = ExplicitDriver(model, ExplicitSettings(mass_scaling=1e4, contact_damping_ratio=0.5))
    drv.start()
    for _ in range(4000):
        drv.step(drv.dt_stable)
    k_n = model.tool_terms[0].k_n
    rho = 700.0e-9 * 1e-3 * 1e-0  # 700 g/m^2 in t/mm^2
    expected = rho * 9810.0 / k_n
    gap = model.nodal_gaps()[0]
    assert np.median(-gap) == pytest.approx(expected, rel=0.02)
    assert drv.kinetic_energy() < 1e-6 * rho * 9810.0 * 2400.0 * 0.3  # rest: KE << the drop energy


def test_damped_clamped_cantilever_settles_at_the_implicit_equilibrium():
    """A 40 x 10 mm strip clamped at x = 0 (displacements and rotation held: the bending clamp)
    hangs under its own weight; with mass-proportional damping at the first mode's critical
    value the explicit run comes to rest at the static state of the implicit cantilever test
    (the same discrete energy), tip deflection within 1e-6 (measured: 3e-13 after 22,000 steps;
    3.76 mm, a moderately large deflection)."""
    from drape_fenicsx.characterisation.cantilever import CantileverTest
    from drape_fenicsx.meshes.blank import BOUNDARY_TAGS, structured_rectangle
    from drape_fenicsx.model import DirichletCondition
    from drape_fenicsx.ply import Ply
    from drape_fenicsx.units import STANDARD_GRAVITY_MM_S2

    comm = MPI.COMM_WORLD
    L, b, aw, h, D = 40.0, 10.0, 600.0, 5.0, 0.5
    # soft fibres (2 N/mm, the strip hardly stretches) keep the stable step large
    mat = WovenFabric((FibreTension(2.0), FibreTension(2.0)), ShearLaw((0.05,)), bending=OrthotropicBending(D, D))
    implicit = CantileverTest(mat, L, b, aw, thickness_mm=1.0, element_size_mm=h, increments=8, comm=comm).run()

    mesh, tags = structured_rectangle(comm, L, b, int(L / h), int(b / h), center=(0.5 * L, 0.5 * b))
    ply = Ply(mesh, mat, 1.0, (0.0, 90.0), areal_weight_g_m2=aw, facet_tags=tags, name="strip")
    clamp = DirichletCondition(lambda x: np.abs(x[0]) < 1e-9 * L, (0, 1, 2), name="clamp")
    rho = aw * 1e-12  # t/mm^2
    omega1 = 3.516 * math.sqrt(D / (rho * L**4))  # first mode of the linear cantilever
    model = FormingModel(ply, [], gravity=(0.0, 0.0, -STANDARD_GRAVITY_MM_S2), dirichlet=[clamp],
                         damping=2.0 * omega1 * rho, mass_scaling=0.0, clamp_tag=BOUNDARY_TAGS["left"])
    drv = ExplicitDriver(model, ExplicitSettings(mass_scaling=1.0))
    assert drv.forces.bending.clamped
    drv.start()
    while drv.time < 8 * 2 * math.pi / omega1:
        drv.step(drv.dt_stable)
    n = drv.layout.n_owned
    tip = np.abs(ply.reference_points()[:n, 0] - L) < 1e-9
    z = comm.allreduce(float(drv.u[:n][tip, 2].sum()), op=MPI.SUM) / comm.allreduce(int(tip.sum()), op=MPI.SUM)
    print(f"cantilever tip: explicit {-z:.12g} mm, implicit {implicit.tip_deflection_mm[-1]:.12g} mm, "
          f"{drv.steps} steps")
    assert -z == pytest.approx(implicit.tip_deflection_mm[-1], rel=1e-6)
    assert implicit.tip_deflection_mm[-1] > 3.0  # beyond the small-deflection range of the strip


@pytest.mark.mpi
def test_damped_clamped_cantilever_on_two_ranks():
    test_damped_clamped_cantilever_settles_at_the_implicit_equilibrium()


def _hemisphere(element_mm, scheme, tmp, ms=2000.0):
    case = load_case(REPO / "demos" / "hemisphere.toml").updated({
        "mesh.element_size_mm": element_mm, "solver.scheme": scheme,
        "solver.friction_regularisation_mm_s": 0.1, "solver.explicit.mass_scaling": ms,
        "solver.explicit.output_rows": 40, "output.directory": str(tmp), "output.png": False, "output.vtx": False})
    sim = build_simulation(case, MPI.COMM_WORLD, progress=False)
    return sim, sim.run()


def test_explicit_agrees_with_the_implicit_hemisphere(tmp_path):
    """20 mm hemisphere (coarse, so the tolerances are wider than the 10 mm benchmark's): max
    shear within 2 deg, draw-in within 1.5 mm, punch force at half stroke within 10 %; the
    energy balance closes to 1 % and the final equilibrium check converges."""
    _, imp = _hemisphere(20.0, "implicit", tmp_path / "imp")
    sim, exp = _hemisphere(20.0, "explicit", tmp_path / "exp")
    assert exp["scheme"] == "explicit"
    assert abs(exp["max_shear_angle_deg"] - imp["max_shear_angle_deg"]) < 2.0
    assert abs(exp["draw_in_max_mm"] - imp["draw_in_max_mm"]) < 1.5
    strokes, forces = zip(*[(r["stroke_mm"], r["punch_force_N"]) for r in sim_history(tmp_path / "imp")])
    half_imp = np.interp(0.5 * strokes[-1], strokes, forces)
    assert exp["explicit"]["punch_force_at_half_stroke_N"] == pytest.approx(half_imp, rel=0.10)
    assert abs(exp["explicit"]["energy"]["balance_error"]) < 0.01
    assert exp["explicit"]["equilibrium_check"]["converged"]
    # where the kinetic / internal energy ratio peaks, recomputed from the history
    rows = sim_history(tmp_path / "exp")
    ie_end = rows[-1]["internal_energy_Nmm"]
    kept = [(r["stroke_mm"], r["kinetic_energy_Nmm"] / r["internal_energy_Nmm"]) for r in rows
            if r["internal_energy_Nmm"] > 0.05 * ie_end]
    prof = exp["explicit"]["kinetic_to_internal"]
    assert exp["explicit"]["kinetic_to_internal_max"] == pytest.approx(max(q for _, q in kept), rel=1e-12)
    assert prof["at_stroke_mm"] == max(kept, key=lambda t: t[1])[0]
    assert prof["final"] == pytest.approx(kept[-1][1], rel=1e-12) and prof["from_stroke_mm"] == kept[0][0]
    assert 0.0 <= prof["stroke_share_above_5_percent"] <= 1.0


def sim_history(directory):
    import csv

    with open(directory / "history.csv") as f:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(f)]
