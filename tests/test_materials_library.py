"""Material library (rubber, NCF, UD prepreg) against closed forms.

* incompressible uniaxial (and Ogden equibiaxial) stress of rubber strips;
* a pressurised circular constant-tension membrane against the exact spherical cap;
* NCF area locking: off above A_min, on below, C1 energy; pseudo-invariants; stitch asymmetry;
* UD prepreg: Cross viscous shear force vs rate; viscous bending moment = eta dkappa/dt;
* case-file types of the library.
"""

import math

import numpy as np
import pytest
import ufl

import drape_fenicsx  # noqa: F401  (backend before dolfinx)
from dolfinx import fem
from mpi4py import MPI

from conftest import everywhere, solve_steps
from drape_fenicsx.materials import FibreTension, ShearLaw
from drape_fenicsx.materials_ncf import BDNCF, UDNCF, AreaLocking
from drape_fenicsx.materials_rubber import (ConstantTensionMembrane, MooneyRivlinMembrane, NeoHookeanMembrane,
                                            OgdenMembrane, ogden_preset)
from drape_fenicsx.materials_ud import CrossCarreauViscosity, UDPrepreg, ViscousBending
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.model import DirichletCondition, FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.solver import FormingSolver

COMM = MPI.COMM_WORLD
DX0 = ufl.dx(metadata={"quadrature_degree": 0})


def _integral(expr, mesh):
    return COMM.allreduce(fem.assemble_scalar(fem.form(expr * DX0(domain=mesh))))


# ----------------------------------------------------------------------------- rubber
# closed forms of the incompressible uniaxial nominal stress P = force / (t0 w0), written
# independently of the classes: lambda_2 = lambda_3 = lambda^-1/2
def _p_neo_hookean(lam, mu):
    return mu * (lam - lam**-2)


def _p_mooney_rivlin(lam, c10, c01):
    return 2.0 * (c10 + c01 / lam) * (lam - lam**-2)


def _p_ogden(lam, terms):
    # the membrane-preforming report section 3.2.1 gives sum mu_p (lam^a - lam^-a/2): the Cauchy stress = lam * P
    return sum(mu * (lam ** (a - 1) - lam ** (-a / 2 - 1)) for mu, a in terms)


T0 = 0.8  # mm, sheet thickness


def _strip(material, stretches, biaxial=False):
    """Stretch a 40 x 10 strip along x by the given stretches (ends: u_x only, sides free).

    Returns the x reaction at x = L and the lateral stretch, for each stretch.
    """
    L, W = 40.0, 10.0
    msh, _ = structured_rectangle(COMM, L, W, 4, 2, center=(L / 2, W / 2))
    ply = Ply(msh, material, T0)
    lam_of_t = lambda t: float(np.interp(t, np.arange(len(stretches) + 1), [1.0, *stretches]))  # noqa: E731
    bcs = [DirichletCondition(everywhere, (2,)),  # flat membrane: out-of-plane rigid modes held
           DirichletCondition(lambda x: np.isclose(x[0], 0.0), (0,)),
           DirichletCondition(lambda x: np.isclose(x[0], L), (0,), lambda t: ((lam_of_t(t) - 1.0) * L,))]
    if biaxial:
        bcs += [DirichletCondition(lambda x: np.isclose(x[1], 0.0), (1,)),
                DirichletCondition(lambda x: np.isclose(x[1], W), (1,), lambda t: ((lam_of_t(t) - 1.0) * W,))]
    else:  # one node holds the rigid y translation; the strip contracts freely
        bcs.append(DirichletCondition(lambda x: np.isclose(x[0], 0.0) & np.isclose(x[1], 0.0), (1,)))
    model = FormingModel(ply, [], dirichlet=bcs, damping=0.0, bending=False)
    solver = FormingSolver(model)
    reactions, lateral = [], []
    for k in range(1, len(stretches) + 1):
        solve_steps(model, solver, [float(k)])
        reactions.append(solver.reaction(2)[0])
        X = ply.V.tabulate_dof_coordinates()
        top = np.isclose(X[:, 1], W)
        uy = ply.u.x.array.reshape(-1, 3)[:, 1]
        lateral.append(COMM.allreduce(float(np.mean(uy[top])) if top.any() else -np.inf, op=MPI.MAX) / W + 1.0)
    return np.array(reactions), np.array(lateral), W


STRETCHES = [1.25, 1.5, 2.0, 2.5, 3.0]


@pytest.mark.parametrize("case", ["neo_hookean", "mooney_rivlin", "ogden", "ogden_x20"])
def test_incompressible_uniaxial_stress(case):
    if case == "neo_hookean":
        mat, P = NeoHookeanMembrane(0.35, T0), lambda lam: _p_neo_hookean(lam, 0.35)
    elif case == "mooney_rivlin":
        mat, P = MooneyRivlinMembrane(0.15, 0.04, T0), lambda lam: _p_mooney_rivlin(lam, 0.15, 0.04)
    else:
        table1 = ((0.46, 1.4), (0.00027, 10.0), (-0.0074, -3.3))  # the membrane-preforming report Table 1
        scale = 20.0 if case == "ogden_x20" else 1.0
        mat = ogden_preset("meunier_silicone_x20" if scale > 1 else "meunier_silicone", T0)
        P = lambda lam: _p_ogden(lam, [(scale * m, a) for m, a in table1])  # noqa: E731
    reactions, lateral, W = _strip(mat, STRETCHES)
    lam = np.array(STRETCHES)
    expected = np.array([P(s) for s in lam]) * W * T0
    assert reactions == pytest.approx(expected, rel=1e-9)
    assert lateral == pytest.approx(lam**-0.5, rel=1e-9)  # free incompressible contraction


def test_ogden_equibiaxial_equal_eigenvalues():
    """Equal principal stretches all along (the regularised eigenvalue branch point)."""
    terms = ((0.46, 1.4), (0.00027, 10.0), (-0.0074, -3.3))
    mat = OgdenMembrane(terms, T0)
    stretches = [1.2, 1.5, 1.8]
    reactions, _, W = _strip(mat, stretches, biaxial=True)
    lam = np.array(stretches)
    # equibiaxial: lambda_3 = lambda^-2, P = sum mu_p (lam^(a-1) - lam^(-2a-1))
    P = sum(mu * (lam ** (a - 1) - lam ** (-2 * a - 1)) for mu, a in terms)
    assert reactions == pytest.approx(P * W * T0, rel=1e-8)
    assert mat.shear_modulus() == pytest.approx(0.5 * (0.46 * 1.4 + 0.0027 + 0.0074 * 3.3))


def _disc_mesh(n, radius):
    """Structured square [-1, 1]^2 mapped onto a disc (boundary nodes exactly on the circle)."""
    msh, _ = structured_rectangle(COMM, 2.0, 2.0, n, n)
    g = msh.geometry.x
    x, y = g[:, 0].copy(), g[:, 1].copy()
    g[:, 0] = radius * x * np.sqrt(1.0 - 0.5 * y * y)
    g[:, 1] = radius * y * np.sqrt(1.0 - 0.5 * x * x)
    return msh


def _cap(n, a, T, h_final, loads):
    msh = _disc_mesh(n, a)
    ply = Ply(msh, ConstantTensionMembrane(T), 0.5)
    R = (a * a + h_final**2) / (2 * h_final)
    p_final = 2.0 * T / R
    rim = lambda x: np.hypot(x[0], x[1]) > a * (1 - 1e-9)  # noqa: E731
    # nodes move vertically only (the cap is a graph over the disc): the constant-tension
    # membrane has no in-plane stiffness, and the exact solution is a graph
    bcs = [DirichletCondition(everywhere, (0, 1)), DirichletCondition(rim, (2,))]
    model = FormingModel(ply, [], dirichlet=bcs, damping=0.0, pressure=lambda t: p_final * t)
    solver = FormingSolver(model)
    X = ply.V.tabulate_dof_coordinates()
    r = np.hypot(X[:, 0], X[:, 1])
    out = []
    for t in loads:
        solve_steps(model, solver, [t])
        p = p_final * t
        Rt = 2.0 * T / p  # Laplace: p = 2 T / R
        h = Rt - math.sqrt(Rt * Rt - a * a)
        w = -ply.u.x.array.reshape(-1, 3)[:, 2]  # the pressure pushes against g1 x g2 = +z
        exact = np.sqrt(Rt * Rt - r * r) - (Rt - h)
        err = COMM.allreduce(float(np.abs(w - exact).max(initial=0.0)), op=MPI.MAX)
        apex = COMM.allreduce(float(w[r < 1e-9].max(initial=-np.inf)), op=MPI.MAX)
        out.append((h, apex, err))
    return out


def test_pressurised_membrane_spherical_cap():
    """Constant-tension circular membrane under follower pressure: exact cap R = 2T/p.

    The discrete (P1) surface converges to the cap at second order in the mesh size.
    """
    a, T = 50.0, 1.2
    fine = _cap(16, a, T, 20.0, [0.25, 0.5, 0.75, 1.0])
    coarse = _cap(8, a, T, 20.0, [1.0])
    for h, apex, err in fine:
        assert apex == pytest.approx(h, rel=5e-3)
        assert err < 0.005 * a
    h, apex, _ = fine[-1]
    e_fine, e_coarse = abs(apex - h), abs(coarse[0][1] - h)
    assert e_coarse / e_fine > 3.5  # second-order convergence (ratio 4 for h -> h/2)


# ----------------------------------------------------------------------------- NCF
def _pure_shear(ply, gamma, rate=False):
    """Pin-jointed-net shear of 0/90 rovings (warp +g/2, weft -g/2); J = cos(gamma).

    rate=True: interpolate d u / d gamma instead (the direction of the path).
    """
    g = gamma
    if rate:
        F = 0.5 * np.array([[-math.sin(g / 2), math.cos(g / 2)], [math.cos(g / 2), -math.sin(g / 2)]])
    else:
        F = np.array([[math.cos(g / 2), math.sin(g / 2)], [math.sin(g / 2), math.cos(g / 2)]]) - np.eye(2)
    f = fem.Function(ply.V)
    f.interpolate(lambda X: np.vstack([F[0, 0] * X[0] + F[0, 1] * X[1], F[1, 0] * X[0] + F[1, 1] * X[1], 0 * X[0]]))
    return f


def _locking_closed_form(J, E, j_on, d):
    """W_lock = E d^2 Phi(x), x = (J_on - J)/d, written out piecewise."""
    x = (j_on - J) / d
    if x <= 0:
        return 0.0, 0.0
    if x <= 1:
        return E * d * d * (x**4 / 4 - x**5 / 10), -E * d * (x**3 - x**4 / 2)
    return E * d * d * (0.15 + (x - 1) / 2 + (x - 1) ** 2 / 2), -E * d * (0.5 + (x - 1))


def test_ncf_area_locking_off_above_amin_on_below_c1():
    lock = AreaLocking(stiffness=5.0, transition=0.02)
    j_min = 0.6 / 0.907
    assert lock.j_min == pytest.approx(j_min)
    a = 20.0
    msh, _ = structured_rectangle(COMM, a, a, 2, 2)
    plain = BDNCF(area_locking=None)
    locked = BDNCF(area_locking=lock)
    ply = Ply(msh, plain, 0.3, (0.0, 90.0))
    W_plain = plain.energy_density(ply.kin) * DX0(domain=msh)
    W_lock = locked.energy_density(ply.kin) * DX0(domain=msh)
    f_diff = fem.form(W_lock - W_plain)
    direction = fem.Function(ply.V)
    f_dgamma = fem.form(ufl.derivative(W_lock - W_plain, ply.u, direction))

    def lock_energy_and_stress(J):
        gamma = math.acos(J)
        ply.u.x.array[:] = _pure_shear(ply, gamma).x.array
        direction.x.array[:] = _pure_shear(ply, gamma, rate=True).x.array
        w = COMM.allreduce(fem.assemble_scalar(f_diff)) / a**2
        dw_dgamma = COMM.allreduce(fem.assemble_scalar(f_dgamma)) / a**2
        return w, dw_dgamma / (-math.sin(gamma))  # dJ/dgamma = -sin(gamma)

    # inactive above A_min: exactly zero energy and force
    for J in (0.99, 0.9, 0.75, j_min + 1e-6):
        w, s = lock_energy_and_stress(J)
        assert abs(w) < 1e-15 and abs(s) < 1e-15
    # active below A_min: the closed form; the locking stress resists further area loss
    for J in (j_min - 0.005, j_min - 0.015, j_min - 0.03, j_min - 0.08):
        w, s = lock_energy_and_stress(J)
        w_ref, s_ref = _locking_closed_form(J, 5.0, j_min, 0.02)
        assert w == pytest.approx(w_ref, rel=1e-9) and w > 0
        assert s == pytest.approx(s_ref, rel=1e-7) and s < 0
    # C1 at both ends of the smooth step (J_on and J_on - delta), full stiffness beyond
    eps = 1e-7
    for Jc in (j_min, j_min - 0.02):
        (w1, s1), (w2, s2) = lock_energy_and_stress(Jc + eps), lock_energy_and_stress(Jc - eps)
        assert abs(w1 - w2 - 0.5 * (s1 + s2) * 2 * eps) < 1e-13  # no jump in the energy
        assert abs(s1 - s2) <= 5.0 * 2 * eps * (1 + 1e-3)  # nor in the stress (|dS/dJ| <= E_loc)
    (_, s1), (_, s2) = lock_energy_and_stress(j_min - 0.05), lock_energy_and_stress(j_min - 0.06)
    assert (s1 - s2) / 0.01 == pytest.approx(5.0, rel=1e-4)


def test_ncf_pseudo_invariants_and_stitch_asymmetry():
    a = 20.0
    msh, _ = structured_rectangle(COMM, a, a, 2, 2)
    # UD-NCF, simple shear along the rovings: u_x = k y -> I4 = 1, I8 = 1 + k^2, I11 = 1,
    # I6 = sin(gamma) = k / sqrt(1 + k^2)
    ud = UDNCF()
    ply = Ply(msh, ud, 0.3, (0.0,))
    k = 0.4
    ply.u.interpolate(lambda X: np.vstack([k * X[1], 0 * X[0], 0 * X[0]]))
    inv = {n: _integral(e, msh) / a**2 for n, e in ud.invariants(ply.kin).items()}
    assert inv["I4"] == pytest.approx(1.0) and inv["I11"] == pytest.approx(1.0)
    assert inv["I8"] == pytest.approx(1 + k * k) and inv["I6"] == pytest.approx(k / math.sqrt(1 + k * k))
    w = _integral(ud.energy_density(ply.kin), msh) / a**2
    gamma = math.atan(k)
    w_ref = 0.02 * gamma**2 / 2 + 0.05 * gamma**4 / 4 + 0.5 * 0.5 * (math.sqrt(1 + k * k) - 1) ** 2
    assert w == pytest.approx(w_ref, rel=1e-10)
    # transverse compression: the stitch softens by exp(-beta (1 - s)^2), compression energy
    k, s_t = 0.6, 0.9
    ply.u.interpolate(lambda X: np.vstack([k * X[1], (s_t - 1) * X[1], 0 * X[0]]))
    w = _integral(ud.energy_density(ply.kin), msh) / a**2
    lam8 = math.hypot(k, s_t)  # > 1: the stitch is in tension
    gamma = math.atan2(k, s_t)
    w_ref = (0.02 * gamma**2 / 2 + 0.05 * gamma**4 / 4
             + 0.5 * 0.5 * math.exp(-100 * (1 - s_t) ** 2) * (lam8 - 1) ** 2 + 0.5 * 0.5 * (1 - s_t) ** 2)
    assert w == pytest.approx(w_ref, rel=1e-10)

    # BD-NCF +45/-45 stitched along 0 deg (phi = -45 deg from roving 1): positive shear
    # (rovings close about the 0 deg axis) stretches the stitch, negative shear does not
    bd = BDNCF(stitch_angle_deg=-45.0, area_locking=None)
    ply = Ply(msh, bd, 0.3, (45.0, -45.0))
    energies = {}
    for g in (0.3, -0.3):
        # pure shear with the principal stretch axes on the bisectors: rovings at +-(45 - g/2)
        c = math.cos(math.radians(45) - g / 2) / math.cos(math.radians(45))
        s = math.sin(math.radians(45) - g / 2) / math.sin(math.radians(45))
        ply.u.interpolate(lambda X: np.vstack([(c - 1) * X[0], (s - 1) * X[1], 0 * X[0]]))
        assert _integral(ply.kin.shear_angle, msh) / a**2 == pytest.approx(g, abs=1e-12)
        energies[g] = (_integral(bd.energy_density(ply.kin), msh) / a**2, c)
    shear_w = 0.02 * 0.3**2 / 2 + 0.05 * 0.3**4 / 4
    w_pos, c_pos = energies[0.3]
    assert w_pos == pytest.approx(shear_w + 0.5 * 1.0 * (c_pos - 1) ** 2, rel=1e-10)  # stitch = x stretch
    assert energies[-0.3][0] == pytest.approx(shear_w, rel=1e-10)  # stitch shortened: slack


# ----------------------------------------------------------------------------- UD prepreg
def _eta_closed_form(law, rate, eta0=0.02, C=3.0, n=0.3):
    if law == "cross":  # the fibre-placement paper eq. 6
        return eta0 / (1.0 + (C * rate) ** (1.0 - n))
    return eta0 * (1.0 + (C * rate) ** 2) ** ((n - 1.0) / 2.0)


@pytest.mark.parametrize("law", ["cross", "carreau"])
def test_ud_viscous_shear_force_follows_cross_carreau_law(law):
    """Simple shear along the fibres at three rates: F = L (tau_e + tau_v(gdot)) dgamma/dk."""
    L, H, nx, ny = 20.0, 10.0, 4, 2
    msh, _ = structured_rectangle(COMM, L, H, nx, ny, center=(L / 2, H / 2))
    visc = CrossCarreauViscosity(eta0=0.02, time_constant=3.0, n=0.3, law=law)
    shear = ShearLaw((0.05,))
    mat = UDPrepreg(FibreTension(2.0e3), 2.0, shear, visc, bending=None)
    ply = Ply(msh, mat, 0.2, (0.0,))
    dgamma = 0.05
    dts = [5.0, 0.5, 0.05]  # rates 0.01, 0.1, 1 1/s
    times = np.cumsum([0.0, *dts])
    ks = np.tan(dgamma * np.arange(len(times)))  # gamma = atan(k) steps by dgamma
    k_of_t = lambda t: float(np.interp(t, times, ks))  # noqa: E731
    rows = [j * H / ny for j in range(ny + 1)]
    # every node prescribed (homogeneous simple shear, one condition per row of nodes): the
    # summed nodal force of the top row is then exactly L times the nominal shear traction
    bcs = [DirichletCondition(lambda x, y=y: np.isclose(x[1], y), (0, 1, 2),
                              lambda t, y=y: (k_of_t(t) * y, 0.0, 0.0)) for y in rows]
    model = FormingModel(ply, [], dirichlet=bcs, damping=0.0)
    assert model.has_rate_terms  # the Cross-Carreau viscous residual is part of the model
    solver = FormingSolver(model)
    viscous = []
    for i, t in enumerate(times[1:], start=1):
        solve_steps(model, solver, [t])
        fx = solver.reaction(ny)[0]
        k = ks[i]
        gamma = math.atan(k)
        rate = dgamma / dts[i - 1]
        eta = _eta_closed_form(law, rate)
        expected = L * (0.05 * gamma + eta * rate) / (1 + k * k)
        assert fx == pytest.approx(expected, rel=1e-7)
        viscous.append(fx * (1 + k * k) / L - 0.05 * gamma)
    rates = dgamma / np.array(dts)
    # shear thinning: the viscous force grows less than the rate, by the ratio of viscosities
    ratios = np.array(viscous[1:]) / np.array(viscous[:-1])
    eta = np.array([_eta_closed_form(law, r) for r in rates])
    assert ratios == pytest.approx((rates[1:] / rates[:-1]) * eta[1:] / eta[:-1], rel=1e-6)
    assert np.all(ratios < 10.0)


def test_ud_viscous_bending_moment():
    """Cylindrical bending along the fibres: m = D1 kappa + eta_b dkappa/dt at the nodes."""
    L, W = 40.0, 10.0
    msh, _ = structured_rectangle(COMM, L, W, 16, 4, center=(L / 2, W / 2))
    D1, eta_b = 2.0, 3.0
    law = ViscousBending(D1, 0.02, viscosity=eta_b)
    assert not law.is_linear
    mat = UDPrepreg(FibreTension(2.0e3), 2.0, ShearLaw((0.05,)), None, bending=law)
    ply = Ply(msh, mat, 0.2, (0.0,))
    model = FormingModel(ply, [], damping=0.0)

    def cylinder(kappa):
        R = 1.0 / kappa
        ply.u.interpolate(lambda X: np.vstack([R * np.sin(X[0] / R) - X[0], 0 * X[0], R * (1 - np.cos(X[0] / R))]))

    k1, k2, dt = 0.01, 0.016, 0.2
    model.set_increment(1.0, 1.0)
    cylinder(k1)
    model.update_nonlinear_state()
    model.accept()
    model.set_increment(1.0 + dt, dt)
    cylinder(k2)  # after set_increment, which resets u to the start state (+ predictor)
    model.update_nonlinear_state()
    kappa = model.bending.kappa.x.array.reshape(-1, 3)
    mu = model.bending.mu.x.array.reshape(-1, 3)
    X = model.bending.T.tabulate_dof_coordinates()
    interior = (X[:, 0] > 1e-6) & (X[:, 0] < L - 1e-6) & (X[:, 1] > 1e-6) & (X[:, 1] < W - 1e-6)
    n_owned = model.bending.T.dofmap.index_map.size_local
    interior[n_owned:] = False
    sign = np.sign(kappa[interior, 0])
    # the discrete curvature of the polygonal cylinder (chord vs arc: O((kappa h)^2))
    assert np.abs(kappa[interior, 0]) == pytest.approx(k2, rel=1e-3)
    expected = sign * (D1 * k2 + eta_b * (k2 - k1) / dt)
    assert mu[interior, 0] == pytest.approx(expected, rel=2e-3)
    # exactly the law: m - D kappa = eta_b (kappa - kappa_n)/dt with the operator's curvatures
    kp = model.bending.kappa_prev
    m_visc = mu[interior] - np.einsum("nij,nj->ni", model.bending.D[interior], kappa[interior])
    assert m_visc == pytest.approx(eta_b * (kappa[interior] - kp[interior]) * np.array([1, 1, 2]) / dt,
                                   rel=1e-12, abs=1e-14)

    # evaluate(): moments and tangent are the derivatives of the incremental energy
    rng = np.random.default_rng(0)
    kap, kprev = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    D = law.voigt_reference((1.0, 0.0), (0.0, 1.0))
    Wv, m, Hm = law.evaluate(kap, D, kappa_prev=kprev, dt=dt)
    eps = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = eps
        Wp, mp, _ = law.evaluate(kap + e, D, kappa_prev=kprev, dt=dt)
        Wm, mm, _ = law.evaluate(kap - e, D, kappa_prev=kprev, dt=dt)
        assert (Wp - Wm) / (2 * eps) == pytest.approx(m[:, j], rel=1e-7)
        assert (mp - mm) / (2 * eps) == pytest.approx(Hm[:, :, j], rel=1e-7, abs=1e-9)


# ----------------------------------------------------------------------------- case files
def test_case_file_material_types():
    from drape_fenicsx.case import MATERIAL_SPECS, _validate
    from drape_fenicsx.errors import CaseError

    tension = {"stiffness_N_per_mm": 1.0e4}
    shear = {"polynomial_N_per_mm": [0.02, 0.0, 0.05]}
    tables = {
        "ud": {"type": "ud", "fibre_tension": tension, "transverse_stiffness_N_per_mm": 2.0, "shear": shear,
               "shear_viscosity": {"eta0_Ns_per_mm": 0.01, "law": "carreau"},
               "bending": {"D1_Nmm": 2.0, "D2_Nmm": 0.02, "viscosity_Nmm_s": 1.0}},
        "ncf_ud": {"type": "ncf_ud", "roving_tension": tension, "shear": shear, "area_locking": {}},
        "ncf_bd": {"type": "ncf_bd", "tension_1": tension, "tension_2": tension, "shear": shear,
                   "stitch_angle_deg": -45.0},
        "neo_hookean": {"type": "neo_hookean", "shear_modulus_MPa": 0.3, "thickness_mm": 1.0},
        "mooney_rivlin": {"type": "mooney_rivlin", "C10_MPa": 0.15, "C01_MPa": 0.02, "thickness_mm": 1.0},
        "ogden": {"type": "ogden", "preset": "meunier_silicone_x20", "thickness_mm": 1.0},
    }
    built = {k: _validate(MATERIAL_SPECS[k], d, f"materials.{k}", "c.toml").build(k) for k, d in tables.items()}
    assert isinstance(built["ud"], UDPrepreg) and built["ud"].shear_viscosity.law == "carreau"
    assert isinstance(built["ud"].bending, ViscousBending) and built["ud"].bending.viscosity == 1.0
    assert built["ncf_ud"].area_locking.j_min == pytest.approx(0.6 / 0.907)
    assert built["ncf_bd"].area_locking is not None and built["ncf_bd"].stitch_angle_deg == -45.0
    assert built["ogden"].terms[0] == pytest.approx((20 * 0.46, 1.4))
    assert built["mooney_rivlin"].shear_modulus() == pytest.approx(0.34)
    with pytest.raises(CaseError, match="materials.ogden"):
        _validate(MATERIAL_SPECS["ogden"], {"type": "ogden", "thickness_mm": 1.0}, "materials.ogden", "c.toml")
    with pytest.raises(CaseError, match="n"):
        bad = dict(tables["ud"], shear_viscosity={"eta0_Ns_per_mm": 0.01, "n": 2.0})
        _validate(MATERIAL_SPECS["ud"], bad, "materials.ud", "c.toml")
