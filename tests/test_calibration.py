"""Calibration: fitting core, FE-in-the-loop recovery, uncertainty coverage, cards, CLI, real data.

Affordability of the coverage test: the FE bias-extension model (40 x 120 mm, 1.3k DOFs) is
run k + 2 = 4 times - the truth at p_true, and p0 plus one forward step per parameter for
the sensitivities; the 200 seeded repeats are then fitted to the ``LinearisedModel`` (the
FE response of a law whose energy is linear in its coefficients, measured to deviate from
the full FE model by < 0.1 % here, i.e. < 5 % of the 2 % noise).
"""

import numpy as np
import pytest
from scipy import stats

from drape_fenicsx.calibration.core import (CalibrationProblem, Dataset, LinearisedModel, Parameter, calibrate,
                                            relative_noise)
from drape_fenicsx.calibration.laws import ShearPolynomial, ShearTable, SofteningBendingLaw
from drape_fenicsx.calibration.models import BiasExtensionModel, IdealBiasExtensionModel, MomentCurvatureModel
from drape_fenicsx.calibration.card import card_from_woven, card_text, validate_card
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric

BASE = WovenFabric((FibreTension(2000.0), FibreTension(2000.0)), ShearLaw((0.01,)))
P_TRUE = np.array([0.03, 0.08])
D_MM = np.linspace(1.5, 22.0, 15)


def test_linear_least_squares_and_covariance_are_exact():
    """Straight line with known noise: estimate = normal equations, C = (J^T W J)^-1."""
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 10.0, 30)
    sigma = 0.1 + 0.02 * x
    y = 1.5 + 0.7 * x + sigma * rng.standard_normal(x.size)
    A = np.column_stack([np.ones_like(x), x])
    prob = CalibrationProblem([Parameter("a", 1.0), Parameter("b", 1.0)], [Dataset("line", x, y, sigma)],
                              lambda p: A @ p)
    res = calibrate(prob)
    Aw = A / sigma[:, None]
    expected = np.linalg.solve(Aw.T @ Aw, Aw.T @ (y / sigma))
    np.testing.assert_allclose(res.values, expected, rtol=1e-7)
    np.testing.assert_allclose(res.covariance, np.linalg.inv(Aw.T @ Aw), rtol=1e-5)
    assert res.noise == "given" and res.dof == 28
    # unknown noise: s^2 = chi^2 / dof scales the covariance
    res2 = calibrate(CalibrationProblem(prob.parameters, [Dataset("line", x, y, sigma)], lambda p: A @ p),
                     noise="residuals")
    np.testing.assert_allclose(res2.covariance, res.covariance * res.chi2 / 28, rtol=1e-5)


def test_bounds_are_respected_and_flagged():
    x = np.linspace(0, 1, 10)
    prob = CalibrationProblem([Parameter("a", 0.5, 0.0, 1.0)], [Dataset("d", x, -2.0 * x)], lambda p: p[0] * x)
    res = calibrate(prob)
    assert res.values[0] == pytest.approx(0.0, abs=1e-9) and res.at_bound == [True]


@pytest.fixture(scope="module")
def small_bias_model():
    shear = ShearPolynomial((1, 3), initial=(0.02, 0.05))
    model = BiasExtensionModel(BASE, shear, 40.0, 120.0, D_MM, element_size_mm=5.0)
    truth = model(P_TRUE)
    return shear, model, truth


def test_fe_in_the_loop_recovers_parameters(small_bias_model):
    """2 % noise: the FE-in-the-loop fit lands within 3 sigma and 5 % of the true law."""
    shear, model, truth = small_bias_model
    rng = np.random.default_rng(11)
    y = truth * (1.0 + 0.02 * rng.standard_normal(truth.size))
    prob = CalibrationProblem(shear.parameters, [Dataset("bias", D_MM, y, relative_noise(y, 0.02))], model,
                              rel_step=1e-3)
    res = calibrate(prob)
    err = res.values - P_TRUE
    assert np.all(np.abs(err) < 3.0 * res.std), (res.values, res.std)
    assert np.all(np.abs(err) < 0.05 * P_TRUE), res.values
    assert res.dataset_stats[0]["r2"] > 0.999
    assert res.optimizer["model_evaluations"] < 40


def test_uncertainty_covers_truth_in_seeded_repeats(small_bias_model):
    """>= 90 % of 200 seeded 2 %-noise repeats have the truth inside the reported 95 % intervals."""
    shear, model, truth = small_bias_model
    p0 = np.array([0.02, 0.05])
    lin = LinearisedModel(model, p0, steps=[2e-4, 5e-4])
    assert np.abs(lin(P_TRUE) / truth - 1.0).max() < 1e-3  # the surrogate is the FE model
    rng = np.random.default_rng(2024)
    n_rep, covered, joint, errors = 200, np.zeros(2), 0, []
    for _ in range(n_rep):
        y = truth * (1.0 + 0.02 * rng.standard_normal(truth.size))
        prob = CalibrationProblem(shear.parameters, [Dataset("bias", D_MM, y, relative_noise(y, 0.02))], lin,
                                  model_jacobian=lin.jacobian)
        res = calibrate(prob)
        covered += (res.ci95[:, 0] <= P_TRUE) & (P_TRUE <= res.ci95[:, 1])
        e = res.values - P_TRUE
        joint += e @ np.linalg.solve(res.covariance, e) <= stats.chi2.ppf(0.95, 2)
        errors.append(e / P_TRUE)
    rate = covered / n_rep
    assert np.all(rate >= 0.90), rate
    assert joint / n_rep >= 0.90
    assert np.abs(np.mean(errors, axis=0)).max() < 0.01  # no bias beyond 1 %


def test_ideal_model_matches_fe_model_for_stiff_fibres(small_bias_model):
    """The closed-form pin-joint model (start of FE fits) is above the FE force by 1-2 %
    (measured 1.2 % at 2 deg, 1.7 % at 39 deg): the FE net finds a lower-energy, non-uniform
    zone A (characterisation.bias_extension docstring)."""
    shear, model, truth = small_bias_model
    ideal = IdealBiasExtensionModel(shear, 40.0, 120.0, D_MM)(P_TRUE)
    assert np.all(ideal > truth)
    np.testing.assert_allclose(ideal, truth, rtol=0.025)


def test_constant_backed_laws_equal_their_cards():
    """The UFL law used in the FE loop has the energy of the float ShearLaw of its card."""
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI

    msh = mesh.create_unit_square(MPI.COMM_WORLD, 2, 2)
    V = fem.functionspace(msh, ("DG", 0))
    gam = fem.Function(V)
    dx = ufl.dx(metadata={"quadrature_degree": 0})
    for law, p in ((ShearTable([5.0, 15.0, 30.0, 50.0]), np.array([0.002, 0.001, 0.004, 0.02])),
                   (ShearTable([10.0, 40.0], monotone=False), np.array([0.004, 0.03])),
                   (ShearPolynomial((1, 3, 5)), np.array([0.01, 0.02, 0.05]))):
        ufl_law, setter = law.ufl_law(msh)
        setter(p)
        card_law = validate_card(card_text("m", card_from_woven(BASE, shear_card=law.card(p))))["m"].shear
        for g in (0.02, 0.3, 0.7, 1.1):  # rad; 1.1 is beyond the last knot (extrapolated)
            gam.x.array[:] = g
            e_ufl = fem.assemble_scalar(fem.form(ufl_law.energy(gam) * dx))
            assert e_ufl == pytest.approx(float(card_law.energy_np(g)), rel=1e-10)
            assert float(card_law.stress(g)) == pytest.approx(float(law.stress(p, g)), rel=1e-12)


def test_cli_calibrate_writes_card_report_and_plots(tmp_path):
    """`drape calibrate` on a synthetic moment-curvature curve: files written, card loads, law recovered."""
    import json

    from drape_fenicsx.cli import main

    true = np.array([120.0, 4.0, 2.4e-3, 6.0])
    kappa_m = np.linspace(0.0, 20.0, 60)  # 1/m, as characterisation data usually come
    M = SofteningBendingLaw.moment(true, kappa_m * 1e-3) * (1.0 + 0.005 * np.random.default_rng(5).standard_normal(60))
    csv = tmp_path / "mk.csv"
    np.savetxt(csv, np.column_stack([kappa_m, M]), delimiter=",", header="curvature_per_m,moment_N_m_per_m",
               comments="")
    test = tmp_path / "mk.toml"
    test.write_text('name = "synthetic_bending"\n[test]\ntype = "moment_curvature"\n'
                    '[data]\nx_column = "curvature_per_m"\ny_column = "moment_N_m_per_m"\nx_factor = 1e-3\n'
                    '[fit]\nlaw = "softening_bending"\nD0_Nmm = 80.0\nD_inf_Nmm = 8.0\nkappa_c_per_mm = 3e-3\n')
    out = tmp_path / "out"
    assert main(["calibrate", str(test), "--data", str(csv), "-o", str(out)]) == 0
    for f in ("card.toml", "report.json", "fit.png", "correlation.png", "law.png"):
        assert (out / f).is_file(), f
    mat = validate_card((out / "card.toml").read_text())["synthetic_bending"]
    assert mat.bending.warp.D0 == pytest.approx(120.0, rel=0.01)
    report = json.loads((out / "report.json").read_text())
    par = {p["name"]: p for p in report["result"]["parameters"]}
    assert par["kappa_c"]["ci95"][0] < 2.4e-3 < par["kappa_c"]["ci95"][1]
    # a wrong column name is an input error (exit status 2), not a traceback
    test.write_text(test.read_text().replace('y_column = "moment_N_m_per_m"', 'y_column = "moment"'))
    assert main(["calibrate", str(test), "--data", str(csv), "-o", str(out)]) == 2


# ----------------------------------------------------------------------------- real data
def test_real_binder_fabric_moment_curvature(shared_dir):
    """Broberg et al. binder fabric (shared/data/real): the softening law fits the whole curve."""
    data = np.loadtxt(shared_dir / "data/real/bending_moment_curvature_binder_fabric.csv", delimiter=",", skiprows=1)
    kappa, M = data[:, 0] * 1e-3, data[:, 1]  # 1/m -> 1/mm; N m/m = N mm/mm
    law = SofteningBendingLaw(100.0, 5.0, 2e-3, 4.0)
    res = calibrate(CalibrationProblem(law.parameters, [Dataset("binder", kappa, M)], MomentCurvatureModel(law, kappa)))
    assert res.dataset_stats[0]["r2"] > 0.999
    assert res.values[0] == pytest.approx(M[1] / kappa[1], rel=0.02)  # initial slope of the data
    assert res.values[1] < 0.1 * res.values[0]                        # it softens


def test_real_twintex_bias_extension_fe_reproduces_curve(shared_dir):
    """Cao et al. (2008) Twintex 150 x 450 mm: a table law pre-fitted with the ideal kinematics,
    run through the FE test (coarse 15 mm mesh), reproduces the measured curve (R^2 > 0.995)."""
    d, F = np.loadtxt(shared_dir / "data/real/bias_extension_twintex_150x450.csv", delimiter=",", skiprows=1).T
    shear = ShearTable([3, 6, 10, 15, 20, 25, 30, 35, 40, 45, 50, 56], initial_tau=np.linspace(0.002, 0.05, 12))
    ideal = IdealBiasExtensionModel(shear, 150.0, 450.0, d, force_offset=True)
    res = calibrate(CalibrationProblem(ideal.parameters, [Dataset("twintex", d, F, relative_noise(F, 0.02, 0.05))],
                                       ideal), noise="residuals")
    assert res.dataset_stats[0]["r2"] > 0.999
    fe = BiasExtensionModel(BASE, shear, 150.0, 450.0, d, element_size_mm=15.0, increments=16, force_offset=True)
    f = fe(res.values)
    r2 = 1.0 - np.sum((f - F) ** 2) / np.sum((F - F.mean()) ** 2)
    assert r2 > 0.995
