"""Tooling: new signed-distance shapes, the double-dome tools, triangulated (STL) tools.

* UFL and numpy distances agree for every new shape (1e-9 mm), the double-dome profile is
  an exact distance (brute force), and tessellated shapes stay within their chord error.
* The double-dome geometry fits the public 270 x 470 x 60 mm die envelope, keeps the
  punch-die clearance along the whole opening and no tool penetrates the flat blank at
  the start; its case tables validate and build the same tools.
* A triangulated tool is exact at its vertices' closest points (a cube against the box
  sdf), orients open and closed surfaces, and forms like the analytic tool: a 100 x 100 mm
  ply pushed by a sphere (R 25 mm, 15 mm stroke) through a die opening gives, with the
  sphere tessellated at chord error delta,
      |F_stl - F_analytic| <= (dF/ds) delta   and   max |u_stl - u_analytic| <= 2 delta,
  because the facets lie between the analytic sphere and the sphere shrunk by delta (a
  punch that is at most delta "smaller"); dF/ds is the punch-force slope of the analytic
  run at the end of the stroke.
"""

import math
import tomllib

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from conftest import REPO
from drape_fenicsx.errors import CaseError
from drape_fenicsx.materials import FibreTension, OrthotropicBending, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.model import FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.solver import FormingSolver
from drape_fenicsx.tables import Table1D
from drape_fenicsx.tooling import (Dilated, DoubleDome, DoubleDomeGeometry, PeanutProfile, RoundDifference,
                                   RoundIntersection, TriangulatedShape, chord_error, tessellate, write_stl)
from drape_fenicsx.tooling.primitives import NP
from drape_fenicsx.case.shapes import build_shape
from drape_fenicsx.tools import Cylinder, PlateWithHole, Plane, RoundedBox, Sphere, Tool, constant_speed_travel

SMALL_DOME = DoubleDome((2.0, -1.0, 4.0), 15.0, 12.0, 20.0, "up")
NEW_SHAPES = {
    "double_dome_up": SMALL_DOME,
    "double_dome_down": DoubleDome((0.0, 0.0, -3.0), 12.0, 10.0, 15.0, "down"),
    "double_dome_closed": DoubleDome((0.0, 3.0, 0.0), 15.0, 12.0, 20.0, "none"),
    "dilated": Dilated(Sphere((0.0, 0.0, 10.0), 8.0), 2.5),
    "round_difference": RoundDifference(RoundedBox((0, 0, -10.0), (28.0, 28.0, 10.0)),
                                        Dilated(SMALL_DOME, 1.5), 4.0),
    "round_intersection": RoundIntersection([Plane((0, 0, 1.0), (0, 0, 1.0)),
                                             Cylinder((0, 0, 0), (0, 0, 1), 15.0)], 3.0),
}


def _ufl_vs_numpy(shape, size=60.0, n=12, amplitude=(3.0, 3.0, 3.0), seed=1):
    msh, _ = structured_rectangle(MPI.COMM_WORLD, size, size, n, n)
    V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
    u = fem.Function(V)
    rng = np.random.default_rng(seed)
    u.x.array[:] = (rng.uniform(-1.0, 1.0, (u.x.array.size // 3, 3)) * np.asarray(amplitude)).ravel()
    X = ufl.SpatialCoordinate(msh)
    x = ufl.as_vector([X[0], X[1], 0.0]) + u
    pts = V.tabulate_dof_coordinates().copy()
    pts[:, 2] = 0.0
    pts += u.x.array.reshape(-1, 3)
    return V, x, pts


def _interpolate(V, expr):
    Q = fem.functionspace(V.mesh, ("Lagrange", 1))
    g = fem.Function(Q)
    g.interpolate(fem.Expression(expr, Q.element.interpolation_points))
    return g.x.array


@pytest.mark.parametrize("name", sorted(NEW_SHAPES))
def test_ufl_and_numpy_signed_distances_agree(name):
    shape = NEW_SHAPES[name]
    V, x, pts = _ufl_vs_numpy(shape, amplitude=(3.0, 3.0, 15.0))
    d = shape.sdf_numpy(pts)
    assert d.min() < 0 < d.max()  # the sample straddles the surface
    np.testing.assert_allclose(_interpolate(V, shape.sdf(x)), d, atol=1e-9)


def test_double_dome_tools_ufl_and_numpy_agree():
    geo = DoubleDomeGeometry()
    V, x, pts = _ufl_vs_numpy(None, size=400.0, n=16, amplitude=(10.0, 10.0, 60.0), seed=3)
    for name, shape in geo.shapes(1.2).items():
        d = shape.sdf_numpy(pts)
        np.testing.assert_allclose(_interpolate(V, shape.sdf(x)), d, atol=1e-9, err_msg=name)


def test_peanut_profile_is_an_exact_distance():
    """Brute force: distance to a dense sampling of the profile boundary (all quadrants)."""
    prof = PeanutProfile(75.0, 50.0, 145.0)
    a, R, Rs, yc = 75.0, 50.0, 145.0, prof.yc
    tx, ty = prof.tangent_point
    t1 = np.linspace(0.0, math.atan2(ty, tx - a), 20000)
    t2 = np.linspace(-math.pi / 2, math.atan2(ty - yc, tx), 20000)
    quad = np.r_[np.c_[a + R * np.cos(t1), R * np.sin(t1)], np.c_[Rs * np.cos(t2), yc + Rs * np.sin(t2)]]
    boundary = np.concatenate([quad * s for s in ([1, 1], [-1, 1], [1, -1], [-1, -1])])
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    p = rng.uniform([-200.0, -100.0], [200.0, 100.0], (20000, 2))
    dist, _ = cKDTree(boundary).query(p)
    d = prof.sdf(NP, np.abs(p[:, 0]), np.abs(p[:, 1]))
    assert np.abs(np.abs(d) - dist).max() < 1e-3  # sampling error of the brute force ~ 2e-4
    # inside: in a disc, or under the saddle arcs
    inside = (np.hypot(np.abs(p[:, 0]) - a, p[:, 1]) < R) | (
        (np.abs(p[:, 0]) < tx) & (np.abs(p[:, 1]) < yc - np.sqrt(np.maximum(Rs**2 - p[:, 0] ** 2, 0))))
    assert np.array_equal(d < 0, inside)
    assert prof.waist == pytest.approx(35.0)
    with pytest.raises(ValueError, match="saddle closes"):
        PeanutProfile(75.0, 50.0, 26.0)


def test_double_dome_surface_and_unit_gradient():
    geo = DoubleDomeGeometry()
    punch = DoubleDome((0.0, 0.0, 10.0), 75.0, 50.0, 145.0, "up")
    on = geo.punch_surface_points(10.0)
    assert np.abs(punch.sdf_numpy(on)).max() < 1e-9
    wall = on.copy()  # the vertical prism above the axis
    wall[:, 2] = 10.0 + np.abs(on[:, 2] - 10.0)
    wall[:, 1] = np.sign(on[:, 1] + 1e-300) * geo.profile_half_width(on[:, 0])
    assert np.abs(punch.sdf_numpy(wall)).max() < 1e-9
    rng = np.random.default_rng(2)
    x = rng.uniform([-180.0, -90.0, -60.0], [180.0, 90.0, 60.0], (4000, 3))
    e = 1e-5
    grad = np.stack([(punch.sdf_numpy(x + e * v) - punch.sdf_numpy(x - e * v)) / (2 * e) for v in np.eye(3)], 1)
    g = np.linalg.norm(grad, axis=1)
    # an exact distance has |grad| = 1 away from its medial set (a set of measure zero)
    assert np.mean(np.abs(g - 1.0) < 1e-6) > 0.99


# ----------------------------------------------------------------------------- double dome
T_STACK = 1.2


def test_double_dome_fits_the_public_die_envelope():
    geo = DoubleDomeGeometry()
    shapes = geo.shapes(T_STACK)
    die = shapes["die"]
    zf = -0.5 * T_STACK
    L, W, H = 470.0, 270.0, 60.0
    # outside the envelope faces: positive; just inside them (away from the opening): negative
    probes = np.array([[L / 2 + 0.5, 100.0, zf - 30], [-L / 2 - 0.5, 0.0, zf - 30], [200.0, W / 2 + 0.5, zf - 30],
                       [0.0, -W / 2 - 0.5, zf - 30], [200.0, 120.0, zf - H - 0.5], [200.0, 120.0, zf + 0.5]])
    assert (die.sdf_numpy(probes) > 0.49).all()
    inner = probes.copy()
    inner[:, :3] -= np.sign(probes) * np.array([[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 0], [0, 0, 0]])
    inner[4, 2], inner[5, 2] = zf - H + 0.5, zf - 0.5
    assert (die.sdf_numpy(inner) < -0.49).all()
    # plan and depth: opening inside the block with a flange, cavity above the floor
    length, width = geo.holder_opening_mm(T_STACK)
    assert length < L and width < W
    c = geo.clearance_mm(T_STACK)
    bottom = np.array([[75.0, 0.0, zf - geo.dome_depth_mm - c], [0.0, 0.0, zf - geo.saddle_depth_mm - c]])
    np.testing.assert_allclose(die.sdf_numpy(bottom), 0.0, atol=1e-9)
    assert geo.cavity_depth_mm(T_STACK) < H - 5.0  # at least a 5 mm floor
    s = geo.summary(T_STACK)
    assert s["punch_length_mm"] == 250.0 and s["saddle_depth_mm"] == pytest.approx(35.0 - geo.axis_height_mm)
    with pytest.raises(ValueError, match="does not fit"):
        DoubleDomeGeometry(dome_spacing_mm=360.0, saddle_radius_mm=400.0).shapes(T_STACK)
    with pytest.raises(ValueError, match="does not fit"):
        DoubleDomeGeometry(dome_radius_mm=60.0).shapes(T_STACK)


def test_punch_die_clearance_along_the_whole_opening():
    """At full stroke the die surface is exactly c from the punch (>= c in the fillet band)."""
    geo = DoubleDomeGeometry()
    zf = -0.5 * T_STACK
    za = zf + geo.axis_height_mm  # punch axis at full stroke
    c = geo.clearance_mm(T_STACK)
    die = geo.shapes(T_STACK)["die"]
    pts = geo.punch_surface_points(za, n_x=401, n_phi=121)
    d = die.sdf_numpy(pts)
    assert d.min() >= c - 1e-9
    below_fillet = pts[:, 2] < zf - geo.die_fillet_mm - 1e-6
    assert below_fillet.mean() > 0.5
    np.testing.assert_allclose(d[below_fillet], c, atol=1e-9)
    # the punch section at the flange plane, all along the opening: at least c from the die
    x = np.linspace(-125.0, 125.0, 501)
    half = geo.profile_half_width(x, za - zf)
    rim = np.c_[x, half, np.full_like(x, zf)][np.isfinite(half)]
    assert die.sdf_numpy(rim).min() >= c - 1e-9
    length, width = geo.opening_mm(T_STACK)  # where the die fillet meets the flange
    edge = np.array([[0.5 * length, 0.0, zf], [75.0, 0.5 * width, zf]])
    np.testing.assert_allclose(die.sdf_numpy(edge), 0.0, atol=1e-9)
    # the sampled points are the punch surface at full stroke
    punch_closed = build_shape(dict(geo.shape_tables(T_STACK)["punch"], center_mm=[0.0, 0.0, za]))
    assert np.abs(punch_closed.sdf_numpy(pts)).max() < 1e-9


def test_tools_do_not_penetrate_the_flat_blank_at_the_start():
    geo = DoubleDomeGeometry()
    x, y = np.meshgrid(np.linspace(-230, 230, 231), np.linspace(-130, 130, 131))
    blank = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]  # mid-surface of the flat stack
    d = {k: s.sdf_numpy(blank) for k, s in geo.shapes(T_STACK).items()}
    half = 0.5 * T_STACK
    assert d["die"].min() == pytest.approx(half, abs=1e-9)  # lies on the flange
    assert d["punch"].min() >= half + geo.punch_start_gap_mm - 1e-9
    assert d["holder"].min() >= half + geo.holder_start_gap_mm - 1e-9
    # the full stroke closes the punch exactly onto the stack (clearance gap left)
    tools = geo.tools(stack_thickness_mm=T_STACK, holder_force_N=200.0)
    punch = tools[0]
    assert punch.travel_at(1e6) == pytest.approx(geo.full_stroke_mm(T_STACK))
    with pytest.raises(ValueError, match="stroke_mm"):
        geo.tools(stroke_mm=60.0, stack_thickness_mm=T_STACK)


def _minimal_case(tool_tables):
    data = tomllib.loads((REPO / "demos" / "hemisphere.toml").read_text())
    data["tools"] = tool_tables
    data["process"]["stroke_mm"] = tool_tables[0]["motion"]["travel_mm"]
    data["output"] = {"png": False, "vtx": False}
    return data


def test_case_tables_validate_and_build_the_same_tools():
    from drape_fenicsx.case import parse_case
    from drape_fenicsx.case.build import build_tools

    geo = DoubleDomeGeometry()
    kw = dict(stroke_mm=40.0, speed_mm_s=10.0, holder_force_N=150.0, stack_thickness_mm=T_STACK,
              friction={"punch": 0.2, "die": 0.25, "holder": 0.3})
    case = parse_case(_minimal_case(geo.case_tables(**kw)), "double_dome.toml")
    built = build_tools(case)
    ref = geo.tools(**kw)
    rng = np.random.default_rng(4)
    x = rng.uniform([-250.0, -150.0, -70.0], [250.0, 150.0, 70.0], (3000, 3))
    for a, b in zip(built, ref):
        assert (a.name, a.control, a.direction, a.friction) == (b.name, b.control, b.direction, b.friction)
        np.testing.assert_allclose(a.shape.sdf_numpy(x), b.shape.sdf_numpy(x), atol=1e-12)
        for t in (0.0, 1.0, 4.0, 10.0):
            assert a.travel_at(t) == pytest.approx(b.travel_at(t)) and a.force_at(t) == pytest.approx(b.force_at(t))
    assert built[0].travel_at(4.0) == pytest.approx(40.0) and built[2].force_at(2.0) == pytest.approx(150.0)


def test_case_errors_name_the_nested_key(tmp_path):
    from drape_fenicsx.case import parse_case

    tables = DoubleDomeGeometry().case_tables(stack_thickness_mm=T_STACK)
    tables[1]["shape"]["children"][1]["cut"]["shape"]["dome_radius_mm"] = -5.0
    with pytest.raises(CaseError, match="dome_radius_mm"):
        parse_case(_minimal_case(tables), "dd.toml")
    tables = DoubleDomeGeometry().case_tables(stack_thickness_mm=T_STACK)
    tables[0]["shape"] = {"type": "stl", "file": str(tmp_path / "missing.stl")}
    with pytest.raises(CaseError, match="not found"):
        parse_case(_minimal_case(tables), "dd.toml")
    tables[0]["shape"] = {"type": "double_dome", "center_mm": [0, 0, 60], "dome_radius_mm": 50,
                          "dome_spacing_mm": 150, "saddle_radius_mm": 20}
    with pytest.raises(CaseError, match="saddle closes"):
        parse_case(_minimal_case(tables), "dd.toml")


# ----------------------------------------------------------------------------- triangulated tools
def _cube(half):
    P = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], float) * np.asarray(half)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    T = np.array([t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])
    T[::3] = T[::3, ::-1]  # scrambled orientation: the shape must repair it
    return P, T


def test_triangulated_cube_is_the_exact_box_distance():
    """Closest points and pseudo-normal signs are exact: faces, edges, vertices, inside."""
    P, T = _cube((10.0, 5.0, 3.0))
    cube = TriangulatedShape(P, T, exact_within_mm=1e9)
    assert cube.closed
    x = np.random.default_rng(0).uniform(-20, 20, (20000, 3))
    np.testing.assert_allclose(cube.sdf_numpy(x), RoundedBox((0, 0, 0), (10.0, 5.0, 3.0)).sdf_numpy(x), atol=1e-12)
    flipped = TriangulatedShape(P, T, flip=True, exact_within_mm=1e9)  # the tool is now the outside
    np.testing.assert_allclose(flipped.sdf_numpy(x), -cube.sdf_numpy(x), atol=1e-12)


def test_open_surface_orientation_and_flip(tmp_path):
    """An open die face keeps its (file) orientation, flip reverses it; STL round trip."""
    xs = np.linspace(-50, 50, 11)
    X, Y = np.meshgrid(xs, xs)
    P = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    idx = np.arange(X.size).reshape(X.shape)
    T = np.concatenate([np.c_[idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()],
                        np.c_[idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()]])
    T[1::2] = T[1::2, ::-1]  # every other triangle reversed; the first one (normal +z) decides
    face = TriangulatedShape(P, T)
    assert not face.closed
    q = np.array([[3.0, 4.0, 2.0], [-7.0, 1.0, -0.5], [60.0, 0.0, 0.0]])
    np.testing.assert_allclose(face.sdf_numpy(q), [2.0, -0.5, 10.0], atol=1e-12)
    np.testing.assert_allclose(TriangulatedShape(P, T, flip=True).sdf_numpy(q[:2]), [-2.0, 0.5], atol=1e-12)
    write_stl(tmp_path / "face.stl", face.points, face.triangles)
    back = build_shape({"type": "stl", "file": str(tmp_path / "face.stl")})
    np.testing.assert_allclose(back.sdf_numpy(q[:2]), [2.0, -0.5], atol=1e-5)  # float32 file
    fin = np.array([[0.0, 0, 0], [10, 0, 0], [5, 5, 0], [5, -5, 0], [5, 0, 5]])
    with pytest.raises(ValueError, match="more than two"):  # three faces on one edge
        TriangulatedShape(fin, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]))


def test_triangulated_shape_ufl_distance_is_exact_at_the_nodes():
    sphere = Sphere((0.0, 0.0, 12.0), 20.0)
    P, T = tessellate(sphere, ((-24, -24, -10), (24, 24, 34)), 3.0)
    tri = TriangulatedShape(P, T)
    V, x, pts = _ufl_vs_numpy(tri, size=40.0, n=8, amplitude=(2.0, 2.0, 4.0))
    tri.bind(V)
    tri.update_fields(pts)
    np.testing.assert_allclose(_interpolate(V, tri.sdf(x)), tri.sdf_numpy(pts), atol=1e-9)
    # exact normals: the anchor field is the closest point itself
    exact = TriangulatedShape(P, T, normals="exact")
    exact.bind(V)
    exact.update_fields(pts)
    cp, _, _ = exact.closest(pts)
    np.testing.assert_allclose(exact.anchor.x.array.reshape(-1, 3), cp, atol=1e-12)
    np.testing.assert_allclose(_interpolate(V, exact.sdf(x)), tri.sdf_numpy(pts), atol=1e-9)


def test_tessellation_chord_error_and_distance():
    sphere = Sphere((1.0, 2.0, 3.0), 25.0)
    errors = []
    for h in (4.0, 2.0):
        P, T = tessellate(sphere, ((-32, -31, -30), (34, 35, 36)), h)
        tri = TriangulatedShape(P, T, exact_within_mm=1e9)
        assert tri.closed
        e = [np.linalg.norm(P[T[:, i]] - P[T[:, (i + 1) % 3]], axis=1) for i in range(3)]
        area = 0.5 * np.linalg.norm(np.cross(P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]]), axis=1)
        rho = (e[0] * e[1] * e[2] / (4 * area)).max()  # largest circumradius
        delta = chord_error(sphere, P, T)
        # facets are chords: every facet lies within its circumdisc, at most R - sqrt(R^2 - rho^2) deep
        assert delta <= 25.0 - math.sqrt(25.0**2 - min(rho, 25.0) ** 2) + 1e-9
        x = np.random.default_rng(5).uniform(-40, 40, (3000, 3)) + [1.0, 2.0, 3.0]
        assert np.abs(tri.sdf_numpy(x) - sphere.sdf_numpy(x)).max() <= delta + 1e-9
        errors.append(delta)
    assert errors[1] < 0.5 * errors[0]
    # a composite shape cut by the box (the double-dome punch, capped at the top) tessellates
    # into a closed surface; off the cap its facets are chords of the analytic surface
    punch = DoubleDomeGeometry().shapes(T_STACK)["punch"]
    z = punch.center[2]
    P, T = tessellate(punch, ((-135, -60, z - 55), (135, 60, z + 10)), 6.0)
    assert TriangulatedShape(P, T).closed
    on = np.abs(punch.sdf_numpy(P)) < 1e-6
    assert on.mean() > 0.5  # the rest is the flat cap
    assert chord_error(punch, P, T[on[T].all(axis=1)]) < 6.0**2 / (6 * 35.0)  # e^2 / (6 R), R >= 35 mm


# ----------------------------------------------------------------------------- forming: STL vs analytic
T_PLY, R_PUNCH, GAP, STROKE = 1.0, 25.0, 0.5, 15.5


def _form(punch_shape, comm, steps=8):
    """A 100 x 100 mm 0/90 ply pushed by a punch through a die opening (r 32 mm), holder 100 N."""
    msh, tags = structured_rectangle(comm, 100.0, 100.0, 20, 20)
    fabric = WovenFabric((FibreTension(2000.0, 0.01), FibreTension(2000.0, 0.01)),
                         ShearLaw((0.012, 0.0, 0.03, 0.0, 0.02)), bending=OrthotropicBending(5.0, 5.0))
    ply = Ply(msh, fabric, T_PLY, (0.0, 90.0), facet_tags=tags)
    punch = Tool("punch", punch_shape, (0, 0, -1.0), "displacement", constant_speed_travel(10.0, 0.0, STROKE),
                 friction=0.2)
    die = Tool("die", PlateWithHole((0, 0, -T_PLY / 2), (0, 0, 1.0), 32.0, 4.0), friction=0.2)
    holder = Tool("holder", PlateWithHole((0, 0, T_PLY / 2 + 0.3), (0, 0, -1.0), 38.0, 2.0), (0, 0, -1.0), "force",
                  force=Table1D((0.0, 1e12), (100.0, 100.0)), friction=0.2, max_travel=10.0)
    model = FormingModel(ply, [punch, die, holder], damping=1e-6)
    solver = FormingSolver(model)
    t_prev, forces, strokes = 0.0, [], []
    for t in np.linspace(0.0, STROKE / 10.0, steps + 1)[1:]:
        model.set_increment(t, t - t_prev)
        ok, its, reason = solver.solve()
        assert ok, f"Newton failed at t={t} (reason {reason})"
        model.accept()
        t_prev = t
        forces.append(model.tool_terms[0].press_force())
        strokes.append(10.0 * t)
    return model, np.array(forces), np.array(strokes)


def _gathered(model, comm):
    ply = model.ply
    n = ply.V.dofmap.index_map.size_local
    X = np.concatenate(comm.allgather(ply.reference_points()[:n, :2]))
    U = np.concatenate(comm.allgather(ply.u.x.array.reshape(-1, 3)[:n]))
    order = np.lexsort((np.round(X[:, 1], 6), np.round(X[:, 0], 6)))
    return X[order], U[order]


SPHERE = Sphere((0.0, 0.0, R_PUNCH + T_PLY / 2 + GAP), R_PUNCH)


def _stl_sphere(h, tmp_path):
    c = np.asarray(SPHERE.center)
    P, T = tessellate(SPHERE, (c - R_PUNCH - 2 * h, c + R_PUNCH + 2 * h), h)
    path = tmp_path / f"sphere_{h:g}.stl"
    write_stl(path, P, T)
    shape = build_shape({"type": "stl", "file": str(path)})  # through the case-file path
    return shape, chord_error(SPHERE, shape.points, shape.triangles)


@pytest.fixture(scope="module")
def analytic_run():
    model, forces, strokes = _form(SPHERE, MPI.COMM_SELF)
    return _gathered(model, MPI.COMM_SELF), forces, strokes


@pytest.mark.parametrize("h", [4.0, 2.0])
def test_stl_tool_forms_like_the_analytic_tool(h, analytic_run, tmp_path):
    (X0, U0), F0, s = analytic_run
    shape, delta = _stl_sphere(h, tmp_path)
    model, F1, _ = _form(shape, MPI.COMM_SELF)
    X1, U1 = _gathered(model, MPI.COMM_SELF)
    np.testing.assert_allclose(X0, X1)
    slope = (F0[-1] - F0[-2]) / (s[-1] - s[-2])  # dF/ds at the end of the stroke, N/mm
    assert F0[-1] > 5.0 and slope > 0
    assert abs(F1[-1] - F0[-1]) <= slope * delta, (F1[-1], F0[-1], slope, delta)
    assert np.linalg.norm(U1 - U0, axis=1).max() <= 2.0 * delta
    assert np.abs(U0[:, 2]).max() > 14.0  # the ply really was formed


@pytest.mark.mpi
def test_stl_tool_one_and_two_ranks_agree(tmp_path_factory):
    comm = MPI.COMM_WORLD
    assert comm.size == 2
    tmp = comm.bcast(tmp_path_factory.mktemp("stl") if comm.rank == 0 else None, root=0)
    serial = None
    if comm.rank == 0:  # writes the STL once, then forms on one rank
        try:
            shape, _ = _stl_sphere(4.0, tmp)
            m1, F1, _ = _form(shape, MPI.COMM_SELF)
            serial = (_gathered(m1, MPI.COMM_SELF), F1)
        except Exception as err:  # hand the failure to every rank instead of hanging in bcast
            serial = err
    serial = comm.bcast(serial, root=0)
    if isinstance(serial, Exception):
        raise serial
    shape = build_shape({"type": "stl", "file": str(tmp / "sphere_4.stl")})  # every rank reads it
    m2, F2, _ = _form(shape, comm)
    X2, U2 = _gathered(m2, comm)
    (X1, U1), F1 = serial
    np.testing.assert_allclose(X1, X2, atol=1e-9)
    assert np.abs(U1 - U2).max() / np.abs(U1).max() < 1e-6
    np.testing.assert_allclose(F2, F1, rtol=1e-6)
