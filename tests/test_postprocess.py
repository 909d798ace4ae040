"""Per-ply post-processing (drape_fenicsx.postprocess): analytic checks on imposed deformations.

Every test imposes a displacement field (no solve), so the expected values are closed forms:
trellis shear, uniaxial transverse stretch, isotropic area compaction, rigid inter-ply
slip, a ply wrapped on a cylinder, a sinusoidal wrinkle, a uniform shrink of the outline.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from drape_fenicsx import postprocess as pp
from drape_fenicsx.forms.contact import Coulomb
from drape_fenicsx.forms.interface_laws import PenaltyCoulomb, Tack
from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
from drape_fenicsx.model import FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.postprocess.draw_in import draw_in_values
from drape_fenicsx.postprocess.fields import thickness_vf_values
from drape_fenicsx.postprocess.layers import layers_of
from drape_fenicsx.postprocess.wrinkling import NodalCurvature
from drape_fenicsx.tools import Cylinder, Plane, Tool

T = 0.5  # ply thickness, mm


def _fabric(bending=False):
    return WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.05,)),
                       bending=OrthotropicBending(10.0, 10.0, 0.0, 2.5) if bending else None)


def _set_u(ply, F=None, uz=None):
    """u = (F - I) X (+ uz(X) e_z) on the 2D reference coordinates."""
    def f(X):
        out = np.zeros((3, X.shape[1]))
        if F is not None:
            out[0] = (F[0][0] - 1.0) * X[0] + F[0][1] * X[1]
            out[1] = F[1][0] * X[0] + (F[1][1] - 1.0) * X[1]
        if uz is not None:
            out[2] = uz(X)
        return out
    ply.u.interpolate(f)
    ply.u.x.scatter_forward()


def _owned(f, lv, kind="cell"):
    n = lv.n_cells if kind == "cell" else lv.n_nodes
    bs = f.function_space.dofmap.index_map_bs
    if kind == "cell":
        return f.x.array.reshape(-1, bs)[f.function_space.dofmap.list[:n, 0]].squeeze()
    return f.x.array.reshape(-1, bs)[:n].squeeze()


@pytest.fixture(scope="module")
def single():
    """A 0/90 ply on a flat plane tool (40 x 10 mm, 0.83 x 2.5 mm cells), lying on it at z0 = t/2."""
    msh, _ = structured_rectangle(MPI.COMM_WORLD, 40.0, 10.0, 48, 4)
    ply = Ply(msh, _fabric(), T, (0.0, 90.0), z0=0.5 * T)
    model = FormingModel(ply, [Tool("die", Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))], damping=0.0, bending=False)
    return model


# ----------------------------------------------------------------------------- fields
def test_trellis_shear_fields_and_export_angles(single):
    """Pin-jointed shear by gamma: shear = gamma, d1 = (c, s, 0), d2 = (s, c, 0), J = cos gamma,
    transverse strains 0, fibre angles gamma/2 and 90 - gamma/2 in the element frame."""
    model = single
    g = math.radians(50.0)
    c, s = math.cos(g / 2), math.sin(g / 2)
    _set_u(model.ply, F=[[c, s], [s, c]])
    lv = layers_of(model)
    f = pp.all_fields(model, vf0=0.6)
    np.testing.assert_allclose(_owned(f["shear_angle_deg"], lv), 50.0, atol=1e-10)
    np.testing.assert_allclose(_owned(f["fibre1_direction"], lv), np.tile([c, s, 0.0], (lv.n_cells, 1)), atol=1e-13)
    np.testing.assert_allclose(_owned(f["fibre2_direction"], lv), np.tile([s, c, 0.0], (lv.n_cells, 1)), atol=1e-13)
    np.testing.assert_allclose(_owned(f["area_ratio"], lv), math.cos(g), rtol=1e-13)
    for i in (1, 2):
        np.testing.assert_allclose(_owned(f[f"transverse_strain{i}"], lv), 0.0, atol=1e-14)
        assert not _owned(f[f"transverse_flag{i}"], lv).any()
    # J = 0.643 packs Vf0 = 0.6 beyond 0.907: capped, the ply thickens
    J = math.cos(g)
    np.testing.assert_allclose(_owned(f["fibre_volume_fraction"], lv), 0.907, rtol=1e-13)
    np.testing.assert_allclose(_owned(f["thickness_mm"], lv), T * 0.6 / (J * 0.907), rtol=1e-13)
    table = pp.element_table(model)
    if table is not None:
        np.testing.assert_allclose(table.normal, np.tile([0.0, 0.0, 1.0], (table.element_id.size, 1)), atol=1e-14)
        np.testing.assert_allclose(table.angle1, 25.0, atol=1e-10)
        np.testing.assert_allclose(table.angle2, 65.0, atol=1e-10)
        np.testing.assert_allclose(table.shear, 50.0, atol=1e-10)


def test_transverse_stretch_flags_gap_and_compression(single):
    """u = (0, (lam - 1) y): E_t of the x fibres = (lam^2 - 1)/2, of the y fibres 0."""
    model = single
    lv = layers_of(model)
    for lam, flag in ((1.3, 1.0), (0.85, -1.0), (1.2, 0.0)):
        _set_u(model.ply, F=[[1.0, 0.0], [0.0, lam]])
        ts = pp.transverse_strain(model)
        np.testing.assert_allclose(_owned(ts.strain[0], lv), 0.5 * (lam**2 - 1.0), rtol=1e-13)
        np.testing.assert_allclose(_owned(ts.strain[1], lv), 0.0, atol=1e-14)
        assert np.all(_owned(ts.flag[0], lv) == flag) and not _owned(ts.flag[1], lv).any()
        assert np.all(_owned(ts.combined, lv) == flag)
        row = pp.layer_statistics(model)[0]
        assert row["gap_area_percent"] == pytest.approx(100.0 if flag > 0 else 0.0)
        assert row["compression_area_percent"] == pytest.approx(100.0 if flag < 0 else 0.0)
    # thresholds are parameters: 0.345 is not a gap above 40 %
    _set_u(model.ply, F=[[1.0, 0.0], [0.0, 1.3]])
    assert not _owned(pp.transverse_strain(model, gap_threshold=0.4).combined, lv).any()


def test_area_compaction_thickness_and_vf_laws(single):
    """Isotropic shrink s: J = s^2; fibre volume Vf t J = Vf0 t0 conserved by both laws."""
    model = single
    lv = layers_of(model)
    for s in (0.95, 0.8):
        _set_u(model.ply, F=[[s, 0.0], [0.0, s]])
        J = s * s
        t, vf = (_owned(f, lv) for f in pp.thickness_and_vf(model, vf0=0.6, law="compaction"))
        vf_exp = min(0.6 / J, 0.907)
        np.testing.assert_allclose(vf, vf_exp, rtol=1e-12)
        np.testing.assert_allclose(t, T if vf_exp < 0.907 else T * 0.6 / (J * 0.907), rtol=1e-12)
        np.testing.assert_allclose(t * vf * J, T * 0.6, rtol=1e-12)
        t, vf = (_owned(f, lv) for f in pp.thickness_and_vf(model, vf0=0.5, law="volume"))
        np.testing.assert_allclose(t, T / J, rtol=1e-12)
        np.testing.assert_allclose(vf, 0.5, rtol=1e-14)
    with pytest.raises(ValueError):
        thickness_vf_values(np.ones(2), T, 0.95, 0.907)


# ----------------------------------------------------------------------------- wrinkling
def test_zeta_zero_on_plane_and_grows_with_wrinkle_amplitude(single):
    """Flat ply on the plane: zeta = 0 exactly. Wrinkle w = a sin(2 pi x / lambda): zeta ~ a,
    close to the continuum value a k^2 / pi (k = 2 pi / lambda; mean |sin| = 2/pi, K = |w''|/2)."""
    model = single
    _set_u(model.ply)
    for ref in ("discrete", "analytic"):
        assert pp.wrinkling_parameter(model, reference=ref)[0] == 0.0
    lam = 10.0
    k = 2 * math.pi / lam
    zetas = []
    for a in (0.05, 0.1, 0.2):
        _set_u(model.ply, uz=lambda X, a=a: a * np.sin(k * X[0]))
        zetas.append(pp.wrinkling_parameter(model)[0])
    zetas = np.array(zetas)
    assert np.all(np.diff(zetas) > 0)
    np.testing.assert_allclose(zetas[1:] / zetas[:-1], 2.0, rtol=0.03)  # linear in a (small slopes)
    h = 40.0 / 48  # the nodal operator sees the second difference: k^2 (sin(kh/2)/(kh/2))^2
    discrete_k2 = k * k * (math.sin(k * h / 2) / (k * h / 2)) ** 2
    assert zetas[0] == pytest.approx(0.05 * discrete_k2 / math.pi, rel=0.05), zetas
    # crests lifted off the plane: excluding free nodes drops them, "flat" = "nearest" on a plane
    # a region average of a uniform wrinkle is close to the whole ply's; an empty region gives 0
    assert pp.wrinkling_parameter(model, region=lambda c: c[:, 0] < 0.0)[0] == pytest.approx(zetas[-1], rel=0.1)
    assert pp.wrinkling_parameter(model, region=lambda c: c[:, 0] > 1e3)[0] == 0.0
    w_ex = pp.evaluate_wrinkling(model, free_nodes="exclude").zeta[0]
    w_flat = pp.evaluate_wrinkling(model, free_nodes="flat").zeta[0]
    assert 0.0 < w_ex < zetas[-1]
    assert w_flat == pytest.approx(zetas[-1], rel=1e-12)


def test_zeta_zero_on_cylinder_and_analytic_tool_curvature():
    """Ply wrapped exactly on a cylinder (mid-surface radius R, tool radius R - t/2): the
    discrete reference gives zeta = 0 to round-off; the SDF Hessian gives k = (0, 1/R); the
    ply's interior nodes have the operator's polyhedral value cos(theta/2)/R, and the analytic
    zeta is exactly their difference (1 - cos(theta/2)) / (2R)."""
    L, R, n = 40.0, 20.0, 16
    msh, _ = structured_rectangle(MPI.COMM_WORLD, L, L / 2, n, n // 2)
    ply = Ply(msh, _fabric(bending=True), T, (0.0, 90.0))
    tool = Tool("mandrel", Cylinder((0.0, 0.0, -R), (0.0, 1.0, 0.0), R - 0.5 * T))
    model = FormingModel(ply, [tool], damping=0.0)
    ply.u.interpolate(lambda X: np.vstack([R * np.sin(X[0] / R) - X[0], 0 * X[0], R * np.cos(X[0] / R) - R]))
    w = pp.evaluate_wrinkling(model)
    assert abs(w.zeta[0]) < 1e-14, w.zeta
    assert np.all(w.in_contact)
    # same nodal operator as the model's bending (no clamp here)
    model.bending.update()
    lv = layers_of(model)
    kap, _ = NodalCurvature(lv).evaluate(ply.u.x.array.reshape(-1, 3))
    np.testing.assert_allclose(kap, model.bending.kappa.x.array.reshape(-1, 3)[: lv.n_nodes_local], atol=1e-14)
    wa = pp.evaluate_wrinkling(model, reference="analytic")
    np.testing.assert_allclose(np.sort(np.abs(wa.k_tool), axis=1), np.tile([0.0, 1.0 / R], (lv.n_nodes, 1)),
                               atol=1e-12)
    theta = (L / n) / R
    interior = ~lv.boundary_node[: lv.n_nodes]
    np.testing.assert_allclose(np.sort(np.abs(wa.k_ply[interior]), axis=1)[:, 1], math.cos(theta / 2) / R,
                               rtol=1e-12)
    assert wa.zeta[0] == pytest.approx((1.0 - math.cos(theta / 2)) / (2 * R), rel=1e-9)


# ----------------------------------------------------------------------------- stacks
def _stack(comm, top_outline=None, law=None):
    layers = [Layer("bottom", _fabric(), T, (0.0, 90.0)),
              Layer("top", _fabric(), T, (45.0, -45.0), outline=top_outline)]
    msh, cells, facets, _ = stack_mesh(comm, layers, rectangle_outline(40.0, 20.0), 5.0)
    lam = Laminate(msh, cells, layers, facet_tags=facets)
    die = Tool("die", Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))  # the stack lies on it
    return FormingModel(lam, [die], damping=0.0, ply_ply_law=law or Coulomb(0.2))


def _impose_top(model, d, prev=None):
    """Top ply moved rigidly by d (bottom fixed); one increment of the ply contact."""
    lam, pc = model.ply, model.ply_contact
    top = lam.node_layer == 1
    for f, v in ((lam.u_prev, prev), (lam.u, d)):
        arr = f.x.array.reshape(-1, 3)
        arr[:] = 0.0
        if v is not None:
            arr[top] = v
        f.x.scatter_forward()
    pc.new_increment()
    pc.update_fields()
    pc.record()


def test_interply_slip_accumulated_net_and_contact_state():
    """Top patch slid 3 mm (6 increments) and back: accumulated 3 then 6 mm, net 3 then 0 mm.
    Pressed 1e-3 mm into the bottom ply: state -1 (pressure); lifted 1 mm: 0; bonded by a
    tack law: +1."""
    model = _stack(MPI.COMM_WORLD, top_outline=rectangle_outline(20.0, 10.0))
    lv = layers_of(model)
    top = lv.owned_nodes(1)
    steps = np.linspace(0.0, 3.0, 7)
    for a, b in zip(steps[:-1], steps[1:]):
        _impose_top(model, (b, 0.0, -1e-3), prev=(a, 0.0, -1e-3))
    s = pp.interply_slip(model)
    np.testing.assert_allclose(_owned(s.accumulated, lv, "node")[top], 3.0, rtol=1e-9)
    np.testing.assert_allclose(_owned(s.net, lv, "node")[top], 3.0, rtol=1e-9)
    assert np.all(_owned(s.defined, lv, "node")[top] == 1.0)
    cs = pp.contact_state(model)
    assert np.all(_owned(cs.state, lv, "node")[top] == -1.0)
    np.testing.assert_allclose(_owned(cs.pressure, lv, "node")[top], model.ply_contact.k_n * 1e-3, rtol=1e-6)
    assert not _owned(cs.state, lv, "node")[lv.owned_nodes(0)].any()  # bottom ply: masters only
    _impose_top(model, (3.0, 0.0, 1.0), prev=(3.0, 0.0, -1e-3))  # lift: no tangential slip
    for a, b in zip(steps[::-1][:-1], steps[::-1][1:]):
        _impose_top(model, (b, 0.0, 1.0), prev=(a, 0.0, 1.0))
    s = pp.interply_slip(model)
    np.testing.assert_allclose(_owned(s.accumulated, lv, "node")[top], 6.0, rtol=1e-9)
    np.testing.assert_allclose(_owned(s.net, lv, "node")[top], 0.0, atol=1e-12)
    assert not _owned(pp.contact_state(model).state, lv, "node")[top].any()
    row = pp.layer_statistics(model)[1]
    assert row["slip_accumulated_max_mm"] == pytest.approx(6.0) and row["slip_net_max_mm"] < 1e-12
    assert pp.layer_statistics(model)[0]["slip_accumulated_max_mm"] is None

    tack = _stack(MPI.COMM_WORLD, top_outline=rectangle_outline(20.0, 10.0),
                  law=Tack(base=PenaltyCoulomb(0.2), strength_MPa=5e-3, opening_mm=0.1))
    _impose_top(tack, (0.0, 0.0, 5e-4))  # within the bonded range strength / k_n
    lv_t = layers_of(tack)
    assert np.all(_owned(pp.contact_state(tack).state, lv_t, "node")[lv_t.owned_nodes(1)] == 1.0)


def _bend_and_slide(model, kappa_end, slide_end, steps=24):
    """Both plies bent about the y axis to curvature kappa (the top one kept radially over the
    bottom one, i.e. no sliding of the faces) while the top ply slides by ``slide`` along the
    arc; ``steps`` increments of the ply contact. Returns the slave-node mask of the top ply."""
    lam, pc = model.ply, model.ply_contact
    lv = layers_of(model)
    X = lv.X[:, 0]
    z0 = lv.X[:, 2]
    zb = lv.X[lv.node_layer == 0, 2].max()
    top = lv.node_layer == 1

    def state(tau):
        k = max(tau * kappa_end, 1e-9)
        R = 1.0 / k
        phi = (X + np.where(top, tau * slide_end, 0.0)) / R
        r = R + (z0 - zb)  # mid-surface radius of each ply
        x = np.column_stack([r * np.sin(phi), lv.X[:, 1], zb - R + r * np.cos(phi)])
        return x - lv.X

    prev = state(0.0)
    for tau in np.linspace(0.0, 1.0, steps + 1)[1:]:
        for f, v in ((lam.u_prev, prev), (lam.u, state(tau))):
            f.x.array.reshape(-1, 3)[: lv.n_nodes_local] = v
            f.x.scatter_forward()
        pc.new_increment()
        pc.update_fields()
        pc.record()
        prev = state(tau)
    return top[: lv.n_nodes]


def test_explicit_driver_accumulates_the_interply_slip_over_its_pairing_periods():
    """The explicit ply contact books the slip path per pairing period: the top patch slid 3 mm
    in 30 steps (re-paired every 4 steps, booked at 3 mm) and back gives accumulated 3 then
    6 mm, net 3 then 0 mm, as the increments of the implicit contact do; booking twice adds
    nothing."""
    from drape_fenicsx.explicit.forces import ExplicitForces

    model = _stack(MPI.COMM_WORLD, top_outline=rectangle_outline(20.0, 10.0))
    lam = model.ply
    topn = lam.node_layer == 1
    u = lam.u.x.array.reshape(-1, 3)
    u[topn, 2] = -1e-3  # pressed onto the bottom ply: in contact
    lam.u_prev.x.array[:] = lam.u.x.array
    lam.u.x.scatter_forward()
    lam.u_prev.x.scatter_forward()
    forces = ExplicitForces(model)
    epc = forces.ply_contact
    epc.start(u.copy())
    lv = layers_of(model)
    top = lv.owned_nodes(1)
    for k, x in enumerate(list(np.linspace(0.1, 3.0, 30)) + list(np.linspace(2.9, 0.0, 30))):
        u[topn, 0] = x
        lam.u.x.scatter_forward()
        forces.evaluate()
        if k % 4 == 3:
            epc.request_pairing()
        if k == 29:
            epc.sync_slip()
            s = pp.interply_slip(model)
            np.testing.assert_allclose(_owned(s.accumulated, lv, "node")[top], 3.0, rtol=1e-9)
            np.testing.assert_allclose(_owned(s.net, lv, "node")[top], 3.0, rtol=1e-9)
    epc.sync_slip()
    s = pp.interply_slip(model)
    np.testing.assert_allclose(_owned(s.accumulated, lv, "node")[top], 6.0, rtol=1e-9)
    np.testing.assert_allclose(_owned(s.net, lv, "node")[top], 0.0, atol=1e-9)
    epc.sync_slip()  # idempotent
    np.testing.assert_allclose(_owned(pp.interply_slip(model).accumulated, lv, "node")[top], 6.0, rtol=1e-9)


@pytest.mark.mpi
def test_explicit_slip_accumulation_on_two_ranks():
    test_explicit_driver_accumulates_the_interply_slip_over_its_pairing_periods()


@pytest.mark.parametrize("slide", [0.0, 1.0])
def test_slip_of_a_bending_stack_accumulated_at_least_net(slide):
    """Two plies bent over R = 20 mm (the normal turns by up to 1 rad at the strip ends) while
    the top one slides by 0 or 1 mm along the arc. The accumulated slip is the sliding of the
    faces - 0 without sliding, although the mid-surfaces, h = 0.5 mm apart, move against each
    other by up to h * 1 rad = 0.5 mm - and the net slip never exceeds it (path >= distance)."""
    model = _stack(MPI.COMM_WORLD)
    top = _bend_and_slide(model, 1.0 / 20.0, slide)
    lv = layers_of(model)
    s = pp.interply_slip(model)
    acc = _owned(s.accumulated, lv, "node")[top]
    net = _owned(s.net, lv, "node")[top]
    inner = np.abs(lv.X[: lv.n_nodes][top, 0]) < 15.0  # nodes that stay over the bottom ply
    # the 5 mm facets of the bottom ply inscribed in the arc shift the point under a node by
    # up to ~0.07 mm (|dx_s - dx_m| would count the offset's turn: up to 0.5 mm)
    if slide == 0.0:
        assert acc[inner].max() < 0.08 and net[inner].max() < 0.08
    else:
        assert np.all(acc[inner] >= net[inner]), (acc[inner] - net[inner]).min()
        np.testing.assert_allclose(acc[inner], slide, atol=0.1)
        np.testing.assert_allclose(net[inner], slide, atol=0.1)
        row = pp.layer_statistics(model)[1]
        assert row["slip_accumulated_max_mm"] >= row["slip_net_max_mm"]


def test_draw_in_of_a_uniform_shrink():
    """Shrink by s = 0.9 about the centre (40 x 20 mm, two plies): a boundary node at (x, y)
    ends at distance min(20 - s|x|, 10 - s|y|) inside the outline."""
    model = _stack(MPI.COMM_WORLD)
    s = 0.9
    model.ply.u.interpolate(lambda X: np.vstack([(s - 1.0) * X[0], (s - 1.0) * X[1], 0.0 * X[0]]))
    lv = layers_of(model)
    bn, d = draw_in_values(model)
    X = lv.X[bn]
    np.testing.assert_allclose(d, np.minimum(20.0 - s * np.abs(X[:, 0]), 10.0 - s * np.abs(X[:, 1])), atol=1e-12)
    res, field = pp.measure_draw_in(model)
    np.testing.assert_allclose(_owned(field, lv, "node")[bn], d, atol=0)
    for r in res:
        assert r.max_mm == pytest.approx(2.0) and r.min_mm == pytest.approx(1.0)
        assert len(r.edges) == 4
        for e in r.edges:
            horizontal = abs(e.start_mm[1] - e.end_mm[1]) < 1e-9
            P = e.points_mm[:-1] if np.allclose(e.points_mm[0], e.points_mm[-1]) else e.points_mm
            expected = np.minimum(20.0 - s * np.abs(P[:, 0]), 10.0 - s * np.abs(P[:, 1]))
            # long edges: every node 1 mm in; short edges: 2 mm, less near the corners
            assert e.max_mm == pytest.approx(1.0 if horizontal else 2.0)
            assert e.mean_mm == pytest.approx(expected.mean()) and e.n_nodes == P.shape[0]
        init, dfm = r.initial_contours[0], r.deformed_contours[0]
        np.testing.assert_allclose(dfm[:, :2], s * init, atol=1e-12)
        assert np.allclose(init[0], init[-1])


# ----------------------------------------------------------------------------- export / report
def _formed_stack(comm):
    """Two-ply stack with a smooth imposed 'forming' deformation (shear + dome + shrink)."""
    model = _stack(comm)

    def f(X):
        x, y = X[0], X[1]
        return np.vstack([0.1 * y + 0.02 * x * np.exp(-(x * x + y * y) / 200.0), -0.05 * y,
                          4.0 * np.exp(-(x * x + y * y) / 150.0)])
    model.ply.u.interpolate(f)
    model.ply.u.x.scatter_forward()
    return model


def test_export_round_trip_csv_and_abaqus(tmp_path):
    model = _formed_stack(MPI.COMM_WORLD)
    paths = pp.export_structural(model, tmp_path, section="composite")
    table = pp.element_table(model)
    if table is None:
        return
    for read in (pp.read_csv(paths["csv"]), pp.read_abaqus(paths["inp"])):
        np.testing.assert_array_equal(read.element_id, table.element_id)
        np.testing.assert_array_equal(read.ply, table.ply)
        for key in ("centroid", "normal", "angle1", "angle2", "thickness"):
            np.testing.assert_allclose(getattr(read, key), getattr(table, key), atol=1e-9, rtol=0, err_msg=key)
    ab = pp.read_abaqus(paths["inp"])
    np.testing.assert_array_equal(ab.connectivity, table.connectivity)
    np.testing.assert_allclose(ab.node_xyz, table.node_xyz, atol=1e-12)
    assert ab.ply_names == ["PLY_BOTTOM", "PLY_TOP"]
    text = Path(paths["inp"]).read_text()
    for kw in ("*NODE", "*ELEMENT, TYPE=S3", "*ELSET, ELSET=PLY_TOP", "*ORIENTATION, NAME=PLY_TOP_F2",
               "*DISTRIBUTION, NAME=PLY_BOTTOM_THICKNESS", "*SHELL SECTION, ELSET=PLY_TOP, COMPOSITE"):
        assert kw in text
    # the formed shape is not flat: the angles really come from 3D element frames
    assert np.ptp(table.normal[:, 2]) > 0.05 and np.ptp(table.angle1) > 1.0


def test_report_and_ply_series_for_two_ply_stack(tmp_path):
    """The per-ply series (PVD + VTU on the formed geometry), the report page and figures."""
    import json

    import meshio
    import pyvista as pv

    model = _formed_stack(MPI.COMM_WORLD)
    history = [{"time_s": 0.1 * i, "stroke_mm": 2.0 * i, "punch_force_N": 5.0 * i * i} for i in range(6)]
    series = pp.write_ply_fields(model, tmp_path / "plies", 0.0)
    model.ply.u.x.array[:] *= 1.1
    pp.write_ply_fields(model, tmp_path / "plies", 1.0)
    pp.close_ply_fields(model)
    paths = pp.write_report(model, tmp_path, history=history, title="two-ply test")
    lv = layers_of(model)
    x_now = lv.current_points()[: lv.n_nodes]
    z_max = lv.max(x_now[:, 2].max())
    if MPI.COMM_WORLD.rank == 0:
        assert [p.name for p in series] == ["ply_bottom.pvd", "ply_top.pvd"]
        reader = pv.get_reader(str(series[1]))
        assert list(reader.time_values) == [0.0, 1.0]
        reader.set_active_time_value(1.0)
        top = reader.read()[0]
        # the VTU holds the formed geometry itself (no warp): the dome top 4.0 * 1.1 above z0
        assert top.points[:, 2].max() == pytest.approx(z_max, rel=1e-12)
        assert {"shear_angle_deg", "thickness_mm", "transverse_flag"} <= set(top.cell_data.keys())
        assert {"displacement_mm", "slip_accumulated_mm", "draw_in_mm"} <= set(top.point_data.keys())
        m = meshio.read(tmp_path / "plies" / "ply_top" / "00001.vtu")
        np.testing.assert_allclose(m.points, top.points, rtol=0, atol=0)
        for key in ("markdown", "html", "json", "force_stroke", "formed_3d", "shear", "transverse", "flags",
                    "thickness", "slip", "draw_in"):
            assert paths[key].is_file() and paths[key].stat().st_size > 500, key
        md = paths["markdown"].read_text()
        assert "| quantity | unit | bottom | top |" in md and "wrinkling parameter zeta" in md
        assert "seed" not in md.lower() and "issue" not in md.lower()
        page = paths["html"].read_text()
        assert "<table>" in page and "<pre>" not in page
        for name in ("shear_angle.png", "transverse_flags.png", "force_stroke.png", "formed_3d.png"):
            assert f'src="{name}"' in page and (tmp_path / name).is_file()
        rows = json.loads(paths["json"].read_text())["plies"]
        assert rows[0]["shear_max_deg"] > 1.0 and rows[1]["zeta_per_mm"] > 0.0


def test_formed_shape_vtu_and_stl(tmp_path):
    """export_structural writes every formed ply as VTU (all fields) and STL, readable by meshio
    and pyvista, with partition-independent ids and the formed positions."""
    import meshio
    import pyvista as pv

    model = _formed_stack(MPI.COMM_WORLD)
    paths = pp.export_structural(model, tmp_path)
    table = pp.element_table(model)
    if MPI.COMM_WORLD.rank != 0:
        return
    for k, name in enumerate(("bottom", "top")):
        vtu, stl = paths["formed"][name]["vtu"], paths["formed"][name]["stl"]
        m = meshio.read(vtu)
        sel = table.ply == k
        np.testing.assert_array_equal(m.cell_data["element_id"][0], table.element_id[sel])
        ids = m.point_data["node_id"]
        xyz = dict(zip(table.node_id, table.node_xyz))
        np.testing.assert_allclose(m.points, np.array([xyz[i] for i in ids]), atol=1e-12)
        np.testing.assert_allclose(m.cell_data["shear_angle_deg"][0], table.shear[sel], atol=1e-12)
        s = pv.read(stl)
        assert s.n_cells == sel.sum() and s.n_points == ids.size
        order = lambda P: P[np.lexsort(np.round(P, 4).T)]  # noqa: E731  (readers renumber STL points)
        np.testing.assert_allclose(order(np.asarray(s.points)), order(m.points), atol=1e-4)  # STL: float32


@pytest.mark.mpi
def test_parallel_export_equals_serial():
    """2 ranks: the CSV / Abaqus export and the per-ply summary equal a serial run's."""
    import tempfile

    comm = MPI.COMM_WORLD
    root = Path(comm.bcast(tempfile.mkdtemp(prefix="pp_mpi_") if comm.rank == 0 else None, root=0))
    model = _formed_stack(comm)
    par = pp.export_structural(model, root / "par")
    summary = pp.ply_summary(model)
    if comm.rank == 0:
        serial_model = _formed_stack(MPI.COMM_SELF)
        ser = pp.export_structural(serial_model, root / "ser")
        s_summary = pp.ply_summary(serial_model)
        for read, kind in ((pp.read_csv, "csv"), (pp.read_abaqus, "inp")):
            a, b = read(par[kind]), read(ser[kind])
            np.testing.assert_array_equal(a.element_id, b.element_id)
            for key in ("centroid", "normal", "angle1", "angle2", "thickness"):
                np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=1e-9, rtol=0, err_msg=key)
        for p, s in zip(summary, s_summary):
            for key in ("shear_max_deg", "shear_mean_deg", "zeta_per_mm", "draw_in_max_mm", "draw_in_mean_mm",
                        "thickness_max_mm"):
                assert p[key] == pytest.approx(s[key], rel=1e-10, abs=1e-14), key
        import meshio

        for name in ("bottom", "top"):  # the formed VTU: same nodes and cells in the same order
            a, b = meshio.read(par["formed"][name]["vtu"]), meshio.read(ser["formed"][name]["vtu"])
            np.testing.assert_array_equal(a.point_data["node_id"], b.point_data["node_id"])
            np.testing.assert_array_equal(a.cells[0].data, b.cells[0].data)
            np.testing.assert_allclose(a.points, b.points, atol=1e-12)
            for key in ("shear_angle_deg", "thickness_mm"):
                np.testing.assert_allclose(a.cell_data[key][0], b.cell_data[key][0], atol=1e-10)
    comm.barrier()


# ----------------------------------------------------------------------------- pages and comparison
def _chromium():
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser")


def _render_page(html_file: Path, png: Path, tmp: Path) -> dict:
    """Load a page in headless Chromium; screenshot it and report what the browser saw."""
    import json
    import subprocess

    probe = html_file.with_name("probe_" + html_file.name)
    script = ("<script>window.addEventListener('load', () => { const i = [...document.images];"
              "document.body.dataset.probe = JSON.stringify({images: i.length,"
              "loaded: i.filter(x => x.complete && x.naturalWidth > 0).length,"
              "tables: document.querySelectorAll('table').length, cells: document.querySelectorAll('td').length,"
              "overflow: document.documentElement.scrollWidth > window.innerWidth + 1}); });</script>")
    probe.write_text(html_file.read_text().replace("</body>", script + "</body>"))
    base = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
            "--window-size=1280,2400", "--virtual-time-budget=10000"]
    run = lambda extra, name: subprocess.run(  # noqa: E731
        base + [f"--user-data-dir={tmp / name}"] + extra + [probe.as_uri()], capture_output=True, text=True,
        timeout=120)
    dom = run(["--dump-dom"], "profile_dom").stdout
    run([f"--screenshot={png}"], "profile_png")
    probe.unlink()
    start = dom.index("data-probe=") + len("data-probe=") + 1
    quote = dom[start - 1]
    import html as _html

    return json.loads(_html.unescape(dom[start:dom.index(quote, start)]))


@pytest.mark.skipif(_chromium() is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_report_renders_in_chromium(tmp_path):
    """The report is real HTML: Chromium loads every figure, shows tables, nothing overflows
    the page width, and the screenshot is not blank."""
    model = _formed_stack(MPI.COMM_WORLD)
    history = [{"time_s": 0.1 * i, "stroke_mm": 2.0 * i, "punch_force_N": 5.0 * i * i} for i in range(6)]
    paths = pp.write_report(model, tmp_path, history=history, title="two-ply test")
    if MPI.COMM_WORLD.rank != 0:
        return
    import matplotlib.image as mpimg

    seen = _render_page(paths["html"], tmp_path / "page.png", tmp_path)
    assert seen["images"] >= 8 and seen["loaded"] == seen["images"], seen
    assert seen["tables"] == 2 and seen["cells"] > 30 and not seen["overflow"], seen
    img = mpimg.imread(tmp_path / "page.png")
    assert img.shape[1] == 1280 and img[..., :3].std() > 0.05  # a page with content, not a blank one


def _fake_run(model, root: Path, name: str, scale: float) -> Path:
    """A results folder as a run leaves it (history, summary, report, structural) at u * scale."""
    import json

    out = root / name
    model.ply.u.x.array[:] *= scale
    history = [{"time_s": 0.1 * i, "stroke_mm": 2.0 * i, "punch_force_N": 5.0 * i * i * scale,
                "max_shear_angle_deg": 3.0 * i * scale} for i in range(6)]
    rows = pp.ply_summary(model)
    pp.write_report(model, out, history=history, title=name, pngs=False, rows=rows)
    pp.export_structural(model, out / "structural")
    model.ply.u.x.array[:] /= scale
    if MPI.COMM_WORLD.rank == 0:
        with open(out / "history.csv", "w") as fh:
            fh.write(",".join(history[0]) + "\n" + "\n".join(",".join(str(v) for v in r.values()) for r in history))
        (out / "summary.json").write_text(json.dumps({"max_shear_angle_deg": max(r["shear_max_deg"] for r in rows),
                                                      "increments": 5, "plies": rows, "versions": {"x": name}}))
        (out / "status.json").write_text(json.dumps({"status": "complete"}))
    MPI.COMM_WORLD.barrier()
    return out


def test_compare_two_runs(tmp_path, capsys):
    """drape compare: the differing summary keys with B - A, overlays and outlines, one page."""
    from drape_fenicsx.cli import main

    model = _formed_stack(MPI.COMM_WORLD)
    a = _fake_run(model, tmp_path, "run_a", 1.0)
    b = _fake_run(model, tmp_path, "run_b", 1.2)
    assert main(["compare", str(a), str(b), "-o", str(tmp_path / "cmp")]) == 0
    if MPI.COMM_WORLD.rank != 0:
        return
    from drape_fenicsx.postprocess.compare import compare_runs

    out = compare_runs(a, b, tmp_path / "cmp")
    keys = {r["key"]: r for r in out["differences"]}
    assert "increments" not in keys and "versions.x" not in keys  # equal / bookkeeping
    r = keys["plies.top.shear_max_deg"]
    assert r["b"] > r["a"] and r["diff"] == pytest.approx(r["b"] - r["a"])
    assert "plies.top.draw_in_max_mm" in keys
    for f in ("force_stroke.png", "shear_stroke.png", "draw_in.png", "shear_distribution.png", "compare.html"):
        assert (tmp_path / "cmp" / f).stat().st_size > 1000, f
    printed = capsys.readouterr().out
    assert "plies.top.shear_max_deg" in printed and "%" in printed
    page = (tmp_path / "cmp" / "compare.html").read_text()
    assert "<table>" in page and 'src="draw_in.png"' in page
