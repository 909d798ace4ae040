"""Interface laws (fibre-placement, thermoforming and wet-moulding papers), virtual friction rig,
slip-rate report, temperature fields.

* presets and closed forms: UFL critical stress == numpy closed form; the papers' numbers;
* virtual pull-through rig (the fibre-placement paper sec. 3, same contact code as forming): for every law,
  tau = F_pull / (2 A) reproduces the law's value within 2 % over its parameter range;
* normal laws (adhesion, tack, damping) through a prescribed-gap rig;
* slip-rate report vs the fitted range; temperature fields (uniform, analytic, CSV,
  preheating against closed forms); case-file tables.
"""

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

import drape_fenicsx  # noqa: F401
from drape_fenicsx.forms import interface_laws as il
from drape_fenicsx.tables import Table1D

TOL = 0.02  # the acceptance: rig within 2 % of the law


# ----------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def tiny_mesh():
    from dolfinx import mesh

    return mesh.create_unit_square(MPI.COMM_SELF, 1, 1)


def ufl_stress(mesh, law, p, v, T, gap=-1e-3, slip=None, dt=1.0):
    """Evaluate law.critical_stress at numbers (Constants replaced by literals, no JIT)."""
    from ufl.algorithms import replace

    cp, cv, cT, cg = (fem.Constant(mesh, float(x)) for x in (p, v, T, gap))
    kw = {}
    mapping = {cp: ufl.as_ufl(float(p)), cv: ufl.as_ufl(float(v)), cT: ufl.as_ufl(float(T)),
               cg: ufl.as_ufl(float(gap))}
    if slip is not None:
        cs = fem.Constant(mesh, np.asarray(slip, float))
        cdt = fem.Constant(mesh, float(dt))
        mapping[cs] = ufl.as_vector([float(c) for c in slip])
        mapping[cdt] = ufl.as_ufl(float(dt))
        kw = {"slip": cs, "dt": cdt}
    expr = law.critical_stress(cp, slip_rate=cv, temperature=cT, gap=cg, **kw)
    return float(replace(ufl.as_ufl(expr), mapping))


ALL_PRESETS = ([(il.TableCoulomb, n) for n in il.TableCoulomb.PRESETS]
               + [(il.PenaltyCoulombPolymer, n) for n in il.PenaltyCoulombPolymer.PRESETS]
               + [(il.PenaltyPolymer, n) for n in il.PenaltyPolymer.PRESETS]
               + [(il.HerseyLubricated, n) for n in il.HerseyLubricated.PRESETS]
               + [(il.CrossCoulombAdhesion, n) for n in il.CrossCoulombAdhesion.PRESETS])


# ----------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("cls,preset", ALL_PRESETS)
def test_ufl_matches_closed_form(tiny_mesh, cls, preset):
    law = cls.preset(preset)
    for p, v, T in [(0.002, 0.7, 120.0), (0.03, 5.0, 150.0), (0.1, 40.0, 360.0)]:
        assert ufl_stress(tiny_mesh, law, p, v, T) == pytest.approx(float(law.analytic_stress(p, v, T)), rel=1e-12)


def test_wet_moulding_table1_presets_and_units():
    """Table 1 values; the MPa s/mm reading makes 'dry' Coulomb and the oils lower mu."""
    expect = {"dry": (0.290, 1e-7, 1e-7, 1.0, 1.0), "20 mPas": (0.223, 1e-4, 2e-6, 0.01, -5.0),
              "135 mPas": (0.203, 9e-5, 3e-6, 0.01, -5.0), "250 mPas": (0.185, 7e-5, 5e-6, 0.01, -5.0)}
    for name, (mu, e0, ei, m, n) in expect.items():
        law = il.CrossCoulombAdhesion.preset(name)
        assert (law.mu, law.eta0, law.eta_inf, law.m, law.n) == (mu, e0, ei, m, n)
        lo, hi = law.fitted_rate_range
        assert (lo, hi) == pytest.approx((100 / 60, 700 / 60))
        assert law.fitted_pressure_range == pytest.approx((718 * 9.81e-3 / 3600, 1218 * 9.81e-3 / 3600))
        # eta(0) = eta0, eta(inf) = eta_inf (Cross)
        assert law.eta_np(0.0, 20.0) == pytest.approx(e0 if n < 1 else ei)
        assert law.eta_np(1e3, 20.0) == pytest.approx(ei, rel=1e-3)
    p, v = law.fitted_pressure_range[0], 10.0
    dry = il.CrossCoulombAdhesion.preset("dry")
    assert dry.analytic_stress(p, v) - dry.mu * p < 0.01 * dry.mu * p  # dry: viscous part negligible
    for name in ("20 mPas", "135 mPas", "250 mPas"):  # infiltrated: lower stress than dry at the fitted rates
        assert il.CrossCoulombAdhesion.preset(name).analytic_stress(p, 700 / 60) < dry.analytic_stress(p, 700 / 60)
    # regimes of eq. (3): no contact beyond xi3_max, viscous only in the adhesion gap
    law = il.CrossCoulombAdhesion.preset("20 mPas")
    assert law.analytic_stress(p, v, gap=2 * law.xi3_max) == 0.0
    assert law.analytic_stress(p, v, gap=0.5 * law.xi3_max) == pytest.approx(law.eta_np(v, 20.0) * v)


def test_fibre_placement_tables_and_split():
    law = il.TableCoulomb.preset("fibre_placement_placeholder")
    v = np.array([0.5, 2.0, 8.0, 32.0])
    mu160, mu120 = law.mu_np(v, 160.0), law.mu_np(v, 120.0)
    assert mu160.max() / mu160.min() < 1.1  # nearly rate-independent at 160 C (Fig. 2b)
    assert mu120.min() > mu160.max() and mu120.max() / mu120.min() > 1.2  # higher, rate-dependent below
    assert law.mu_np(1e3, 200.0) == pytest.approx(law.mu_np(32.0, 160.0))  # held at the table's edges
    assert il.TableCoulomb.preset("fibre_placement_placeholder_calibrated").mu_np(2.0, 160.0) == pytest.approx(
        0.8 * law.mu_np(2.0, 160.0))
    # eqs. (3)-(6) written out, with the equal pressure split of sec. 4
    b = il.PenaltyCoulombPolymer.preset("fibre_placement_placeholder")
    c, q = b.coulomb, b.polymer
    p, vel = 0.04, 3.0
    gd = vel / q.h
    eta = q.eta0 / (1 + (q.C * gd) ** (1 - q.n))
    expected = c.mu * p / 2 + q.tau0 + q.a * (p / 2 + q.p0) ** q.b * gd * eta
    assert b.analytic_stress(p, vel) == pytest.approx(expected, rel=1e-12)
    full = il.PenaltyCoulombPolymer.preset("fibre_placement_placeholder_full_pressure")
    assert full.analytic_stress(p, vel) == pytest.approx(c.mu * p + q.analytic_stress(p, vel), rel=1e-12)


def test_hersey_stress_form_is_the_thermoforming_force_form():
    law = il.HerseyLubricated.preset("thermoforming_peek_placeholder")
    A = law.test_area_mm2
    for p, V, T in [(0.01, 1.0, 320.0), (0.05, 20.0, 375.0)]:
        eta = law.eta_ref_MPa_s + law.deta_dT_MPa_s_per_C * (T - law.T_ref_C)
        F_N = p * A
        assert law.analytic_stress(p, V, T) * A == pytest.approx(law.C1_mm2 * eta * V + law.C2 * F_N)  # eq. (11)
        assert law.analytic_stress(p, V, T) / p == pytest.approx(law.mu_eff(F_N, V, T))  # eq. (10)
    assert law.eta_np(320.0) > law.eta_np(375.0)  # viscosity falls linearly with T


def test_orientation_factor_and_tack_continuity():
    base = il.PenaltyCoulomb(0.3)
    o = il.OrientationDependent(base, relative_angle_deg=45.0)
    assert o.factor_np([0.0, 45.0, 90.0, 135.0]) == pytest.approx([1.0, 0.7, 1.0, 0.7])
    assert o.analytic_stress(0.01, 1.0) == pytest.approx(0.7 * 0.3 * 0.01)
    ud = il.OrientationDependent(base, relative_angle_deg=90.0, period_deg=180.0,
                                 factor_table=Table1D((0.0, 45.0, 90.0), (1.0, 0.8, 0.8)))
    assert ud.factor_np([90.0, 45.0, 135.0, 0.0]) == pytest.approx([0.8, 0.8, 0.8, 1.0])
    t = il.Tack.preset("fibre_placement_binder_placeholder", base=base)
    k = 50.0
    g1 = t.strength_MPa / k
    p = t.normal_traction_np(np.array([-1e-3, g1 * (1 - 1e-9), g1, 0.5 * (g1 + t.opening_mm), t.opening_mm]), k_n=k)
    assert p[0] == pytest.approx(k * 1e-3) and p[1] == pytest.approx(-t.strength_MPa)
    assert p[2] == pytest.approx(-t.strength_MPa) and p[3] == pytest.approx(-0.5 * t.strength_MPa) and p[4] == 0.0


def test_penalty_regularised_stick_slip(tiny_mesh):
    """The wet-moulding paper eq. (2): stick stiffness c_T below tau/c_T of slip, tau_crit in sliding."""
    law = il.CrossCoulombAdhesion.preset("dry", c_T=2.0)
    p, dt, eps = 0.003, 0.1, 1e-4
    tau_c = law.analytic_stress(p, 1.0)
    for s in (1e-6, 1e-5, 0.05):
        rate = math.sqrt(s * s + eps * eps) / dt
        tau = ufl_stress(tiny_mesh, law, p, rate, 20.0, slip=(s, 0.0, 0.0), dt=dt)
        traction = tau * s / math.sqrt(s * s + eps * eps)  # what the model applies
        tau_c = law.analytic_stress(p, rate)
        assert traction == pytest.approx(tau_c * s / math.sqrt(s * s + (tau_c / 2.0) ** 2), rel=1e-9)
    assert traction == pytest.approx(tau_c, rel=1e-4)  # sliding


# ----------------------------------------------------------------------------- virtual rig
def _check(rig, points):
    errs = []
    for p, v, T in points:
        r = rig.run(p, v, T)
        assert r.contact_pressure_MPa == pytest.approx(p, rel=1e-6)  # force control = the bench's weights
        assert r.friction_force_tools_N == pytest.approx(r.pull_force_N, rel=1e-6)  # reaction = tool friction
        assert abs(r.rel_error) < TOL, (p, v, T, r.tau_MPa, r.tau_law_MPa)
        errs.append(abs(r.rel_error))
    return max(errs)


def test_rig_tool_ply_coulomb_table(tmp_path):
    from drape_fenicsx.friction_rig import PullThroughRig, write_csv

    rig = PullThroughRig(il.TableCoulomb.preset("fibre_placement_placeholder"), interface="tool-ply")
    _check(rig, [(0.02, 0.5, 120.0), (0.05, 5.0, 135.0), (0.01, 32.0, 150.0), (0.03, 2.0, 160.0)])
    r = rig.run(0.02, 4.0, 140.0)
    assert r.mu == pytest.approx(float(rig.law.mu_np(4.0, 140.0)), rel=TOL)  # the fibre-placement paper eq. (1)
    pts = rig.sweep([0.02], [1.0, 10.0], [125.0])  # mu vs v at one (p, T): the bench's output
    text = write_csv(pts, tmp_path / "mu_v.csv").read_text().splitlines()
    assert len(text) == 3 and "mu_law" in text[0]
    assert pts[1].mu > pts[0].mu  # rate-dependent at 125 C
    rig.destroy()


def test_rig_ply_ply_binder_and_temperature_table():
    from drape_fenicsx.friction_rig import PullThroughRig

    law = il.PenaltyCoulombPolymer(il.PenaltyCoulomb(Table1D((120.0, 160.0), (0.3, 0.2))),
                                   il.PenaltyPolymer(eta0=Table1D((120.0, 160.0), (2e-4, 5e-5))))
    rig = PullThroughRig(law, interface="ply-ply")
    _check(rig, [(0.01, 0.5, 160.0), (0.05, 5.0, 140.0), (0.1, 20.0, 120.0)])
    rig.destroy()


def test_rig_hersey_reproduces_mu_eff():
    from drape_fenicsx.friction_rig import PullThroughRig

    law = il.HerseyLubricated.preset("thermoforming_peek_placeholder")
    side = math.sqrt(law.test_area_mm2)  # the rig is the pull-out specimen of C1, C2
    rig = PullThroughRig(law, interface="tool-ply", length_mm=side, width_mm=side, cells=(5, 5))
    _check(rig, [(0.01, 1.0, 320.0), (0.05, 10.0, 350.0), (0.02, 30.0, 375.0)])
    r = rig.run(0.03, 5.0, 330.0)
    assert r.mu == pytest.approx(law.mu_eff(r.normal_force_N, 5.0, 330.0), rel=TOL)  # eq. (10)
    rig.destroy()


@pytest.mark.parametrize("preset", list(il.CrossCoulombAdhesion.PRESETS))
def test_rig_wet_moulding_presets_over_fitted_range(preset):
    from drape_fenicsx.friction_rig import PullThroughRig

    law = il.CrossCoulombAdhesion.preset(preset)
    (p0, p1), (v0, v1) = law.fitted_pressure_range, law.fitted_rate_range
    rig = PullThroughRig(law, interface="ply-ply")
    _check(rig, [(p0, v0, 20.0), (p1, 350 / 60, 20.0), (p0, v1, 20.0)])
    rig.destroy()


def test_rig_orientation_current_fibres_and_stick_penalty():
    """A 45 deg middle ply between 0 deg clamped plies: tau = 0.7 tau (the wet-moulding paper)."""
    from drape_fenicsx.friction_rig import PullThroughRig

    base = il.CrossCoulombAdhesion.preset("135 mPas", c_T=5.0)
    law = il.OrientationDependent(base, relative_angle_deg=45.0)
    rig = PullThroughRig(law, interface="ply-ply", fibre_angles_deg=(45.0, -45.0), other_fibre_angle_deg=0.0)
    assert rig.law.ply_fibre is not None  # bound to the strip's current fibre direction
    p, v = 0.003, 5.0
    r = rig.run(p, v, 20.0)
    assert r.tau_MPa == pytest.approx(0.7 * base.analytic_stress(p, v), rel=TOL)
    assert abs(r.rel_error) < TOL
    rig.destroy()


def test_normal_rig_adhesion_damping_and_tack():
    from drape_fenicsx.friction_rig import normal_rig

    law = il.CrossCoulombAdhesion.preset("20 mPas", c_n_penetration=40.0, d_n=0.5)
    # penetration, adhesion (tension), beyond xi3_max (free), back in adhesion
    pts, _ = normal_rig(law, [-2e-3, -1e-3, 0.02, 0.04, 0.08, 0.03], dt=0.1)
    for q in pts:
        assert q.traction_MPa == pytest.approx(q.traction_law_MPa, rel=TOL, abs=1e-12)
    assert pts[0].traction_MPa > 0 and pts[2].traction_MPa < 0 and pts[4].traction_MPa == 0.0
    tack = il.Tack(il.PenaltyCoulomb(0.2), strength_MPa=2e-3, opening_mm=0.05, stiffness_N_mm3=1.0)
    pts, k_n = normal_rig(tack, [-1e-3, 1e-3, 2e-3, 4e-3, 0.03, 0.06])
    for q in pts:
        assert q.traction_MPa == pytest.approx(q.traction_law_MPa, rel=TOL, abs=1e-12)
    assert min(q.traction_MPa for q in pts) == pytest.approx(-2e-3, rel=TOL)  # tension limited to the strength


def test_slip_rate_report_against_fitted_range():
    from drape_fenicsx.friction_rig import PullThroughRig
    from drape_fenicsx.rates import SlipRateMonitor

    law = il.CrossCoulombAdhesion.preset("250 mPas")
    rig = PullThroughRig(law, interface="ply-ply", cells=(4, 1), steps=2)
    mon = SlipRateMonitor(rig.model).attach(rig)
    rig.run(0.003, 5.0, 20.0)  # inside 1.67-11.7 mm/s
    rig.run(0.003, 30.0, 20.0)  # above
    rep = mon.report()["lower"]
    assert rep["fitted_range_mm_s"] == pytest.approx(law.fitted_rate_range)
    assert rep["max_mm_s"] == pytest.approx(30.0, rel=1e-3)
    assert rep["p50_mm_s"] <= 30.0 and rep["min_mm_s"] > 0
    assert rep["above_fraction"] > 0.3 and rep["within_fraction"] > 0.3
    assert "fitted 1.67-11.7" in mon.format_report()
    mon.detach()
    rig.destroy()


# ----------------------------------------------------------------------------- temperature
def _ply(nx=4, ny=4, size=(40.0, 20.0)):
    from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric
    from drape_fenicsx.meshes.blank import structured_rectangle
    from drape_fenicsx.ply import Ply

    msh, _ = structured_rectangle(MPI.COMM_WORLD, size[0], size[1], nx, ny)
    return Ply(msh, WovenFabric((FibreTension(100.0), FibreTension(100.0)), ShearLaw((0.01,))), 0.3)


def test_temperature_fields_uniform_analytic_csv(tmp_path):
    from drape_fenicsx import thermal

    ply = _ply()
    thermal.set_temperature(ply, 160.0)
    assert thermal.field_range(ply.temperature) == (160.0, 160.0)
    T = thermal.set_temperature(ply, thermal.centre_to_edge(ply, 375.0, 320.0))
    assert thermal.field_range(T) == pytest.approx((320.0, 375.0))
    f = tmp_path / "T.csv"
    f.write_text("x_mm,y_mm,T_C\n-30,-30,300\n30,-30,340\n-30,30,300\n30,30,340\n")
    T = thermal.set_temperature(ply, thermal.from_csv(ply, f))  # linear in x: exact on P1
    x = T.function_space.tabulate_dof_coordinates()[:, 0]
    assert T.x.array == pytest.approx(320.0 + x * 40.0 / 60.0)
    assert ply.temperature is T


def test_preheat_closed_forms():
    """Lumped cooling, in-plane conduction of a cosine, through-thickness exchange."""
    from drape_fenicsx.meshes.blank import structured_rectangle
    from drape_fenicsx.thermal import HeatingPhase, Preheat, W_M2K

    comm = MPI.COMM_WORLD
    msh, _ = structured_rectangle(comm, 20.0, 20.0, 2, 2)
    heat = Preheat(msh, 1, 2.0, T_initial_C=300.0)
    heat.run([HeatingPhase(60.0, h_top_W_m2K=20.0, h_bottom_W_m2K=20.0, h_edge_W_m2K=0.0)], dt_s=0.5)
    h_eff = 1.0 / (1.0 / (20.0 * W_M2K) + 2.0 / (2 * heat.k_z))
    exact = 20.0 + 280.0 * math.exp(-2 * h_eff * 60.0 / (heat.rho_c * 2.0))
    assert heat.range() == pytest.approx((exact, exact), rel=1e-5)
    # in-plane: T = 100 + 50 cos(pi x / a) decays with k pi^2 / (rho c a^2) (insulated)
    a = 40.0
    msh, _ = structured_rectangle(comm, a, 4.0, 40, 1, center=(a / 2, 2.0))
    heat = Preheat(msh, 1, 1.0, k_inplane_W_mK=3.5, T_initial_C=lambda x, y: 100 + 50 * np.cos(np.pi * x / a))
    t_end = 60.0
    heat.run([HeatingPhase(t_end, h_top_W_m2K=0, h_bottom_W_m2K=0, h_edge_W_m2K=0)], dt_s=1.0)
    decay = math.exp(-3.5 * math.pi**2 / (heat.rho_c * a * a) * t_end)
    lo, hi = heat.range()
    assert 0.5 * (hi - lo) == pytest.approx(50.0 * decay, rel=5e-3)
    # two layers at 300 / 100 C exchange through G = 1/(t/(2k) + t/(2k)), no faces
    msh, _ = structured_rectangle(comm, 10.0, 10.0, 1, 1)
    heat = Preheat(msh, 2, 0.5, T_initial_C=100.0)
    heat.T.x.array.reshape(-1, 2)[:, 1] = 300.0
    heat.run([HeatingPhase(1.0, h_top_W_m2K=0, h_bottom_W_m2K=0, h_edge_W_m2K=0)], dt_s=0.01)
    G = 1.0 / (0.5 / heat.k_z)
    diff = 200.0 * math.exp(-2 * G / (heat.rho_c * 0.5) * 1.0)
    (l0, h0), (l1, h1) = heat.layer_ranges()
    assert h1 - l0 == pytest.approx(diff, rel=1e-3)


def test_preheat_ir_heating_and_transfer_gradients():
    """The illustrative IR preheat: centre hotter than edges, core hotter than the faces."""
    from drape_fenicsx.meshes.blank import structured_rectangle
    from drape_fenicsx.thermal import Preheat, ir_heating_and_transfer_phases

    msh, _ = structured_rectangle(MPI.COMM_WORLD, 200.0, 200.0, 10, 10)
    heat = Preheat(msh, 7, 0.31)
    heat.run(ir_heating_and_transfer_phases(100.0), dt_s=2.0)
    ranges = heat.layer_ranges()
    lo, hi = heat.range()
    assert 300.0 < lo < hi < 400.0 and hi - lo > 30.0  # the thermoforming paper: 320-375 C
    assert ranges[3][1] > ranges[0][1] and ranges[3][1] > ranges[6][1]  # middle ply hottest
    T = heat.layer(3)
    x = T.function_space.tabulate_dof_coordinates()
    centre = np.argmin(np.linalg.norm(x[:, :2], axis=1))
    assert T.x.array[centre] == pytest.approx(ranges[3][1], abs=0.5)


# ----------------------------------------------------------------------------- case files
def _case_dict():
    return {
        "mesh": {"size_x_mm": 20.0, "size_y_mm": 20.0, "element_size_mm": 5.0},
        "materials": {"m": {"type": "woven", "tension_warp": {"stiffness_N_per_mm": 100.0},
                            "tension_weft": {"stiffness_N_per_mm": 100.0},
                            "shear": {"polynomial_N_per_mm": [0.01]}}},
        "plies": [{"material": "m", "thickness_mm": 0.3}],
        "tools": [{"name": "punch", "shape": {"type": "plane", "point_mm": [0, 0, 0.2], "normal": [0, 0, -1]},
                   "motion": {"control": "displacement", "speed_mm_s": 1.0},
                   "interface": {"law": "cross_coulomb", "preset": "135 mPas",
                                 "orientation": {"relative_angle_deg": 45.0}}},
                  {"name": "die", "shape": {"type": "plane", "point_mm": [0, 0, -0.2], "normal": [0, 0, 1]},
                   "interface": {"law": "coulomb_table", "preset": "fibre_placement_placeholder",
                                 "tack": {"strength_MPa": 0.002, "opening_mm": 0.05}}}],
        "process": {"stroke_mm": 1.0, "stroke_tool": "punch"},
        "temperature": {"kind": "centre_to_edge", "centre_C": 160.0, "edge_C": 120.0},
    }


def test_case_interface_and_temperature_tables():
    from drape_fenicsx import thermal
    from drape_fenicsx.case import parse_case
    from drape_fenicsx.case.build import build_tools
    from drape_fenicsx.case.temperature import apply
    from drape_fenicsx.errors import CaseError

    case = parse_case(_case_dict(), "case.toml")
    punch, die = build_tools(case)
    assert isinstance(punch.interface, il.OrientationDependent)
    assert isinstance(punch.interface.base, il.CrossCoulombAdhesion) and punch.interface.base.mu == 0.203
    assert isinstance(die.interface, il.Tack) and isinstance(die.interface.base, il.TableCoulomb)
    ply = _ply()
    apply(case.temperature, ply)
    assert thermal.field_range(ply.temperature) == pytest.approx((120.0, 160.0))
    bad = _case_dict()
    bad["tools"][0]["friction"] = 0.2
    with pytest.raises(CaseError, match=r"tools\[0\].interface.*either friction or interface"):
        parse_case(bad, "case.toml")
    bad = _case_dict()
    bad["tools"][1]["interface"] = {"law": "cross_coulomb", "preset": "wet"}
    with pytest.raises(CaseError, match=r"tools\[1\].interface.*unknown preset 'wet'"):
        parse_case(bad, "case.toml")
    bad = _case_dict()
    bad["temperature"] = {"kind": "preheat", "layers": 3, "ply_layer": 5, "example": "ir_heating_and_transfer"}
    with pytest.raises(CaseError, match=r"\[temperature\] ply_layer must be < layers"):
        parse_case(bad, "case.toml")
