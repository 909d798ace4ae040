"""Tool geometry: UFL signed distances against numpy and analytic distances; motions."""

import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI

from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.tables import Table1D
from drape_fenicsx.case.shapes import build_shape
from drape_fenicsx.tools import (Cylinder, Difference, Plane, PlateWithHole, RoundedBox, Sphere, Tool, Torus,
                                 Translated, Union, constant_speed_travel)

SHAPES = {
    "plane": Plane((0, 0, -1.0), (0, 0.6, 0.8)),
    "sphere": Sphere((1.0, -2.0, 30.0), 25.0),
    "cylinder": Cylinder((0, 0, 20.0), (1, 1, 0), 8.0),
    "capped_cylinder": Cylinder((0, 0, 20.0), (0, 0, 1), 8.0, half_length=5.0),
    "torus": Torus((0, 0, -5.0), (0, 0, 1), 30.0, 4.0),
    "box": RoundedBox((5, 0, -12.0), (20.0, 10.0, 6.0), 3.0),
    "plate_with_hole": PlateWithHole((0, 0, -2.0), (0, 0, 1), 12.0, 4.0),
    "union": Union([Sphere((0, 0, 30.0), 10.0), Sphere((15, 0, 30.0), 10.0)]),
    "difference": Difference(RoundedBox((0, 0, -20.0), (30.0, 30.0, 10.0), 1.0), Cylinder((0, 0, 0), (0, 0, 1), 10.0)),
    "translated": Translated(Sphere((0, 0, 0), 5.0), (3.0, 2.0, 20.0)),
}


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_ufl_and_numpy_signed_distances_agree(name):
    shape = SHAPES[name]
    msh, _ = structured_rectangle(MPI.COMM_WORLD, 60.0, 60.0, 12, 12)
    V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
    u = fem.Function(V)
    rng = np.random.default_rng(1)
    u.x.array[:] = rng.uniform(-3.0, 3.0, u.x.array.size)
    import ufl

    X = ufl.SpatialCoordinate(msh)
    x = ufl.as_vector([X[0], X[1], 0.0]) + u
    Q = fem.functionspace(msh, ("Lagrange", 1))
    g = fem.Function(Q)
    g.interpolate(fem.Expression(shape.sdf(x), Q.element.interpolation_points))
    pts = V.tabulate_dof_coordinates().copy()
    pts[:, 2] = 0.0
    pts += u.x.array.reshape(-1, 3)
    np.testing.assert_allclose(g.x.array, shape.sdf_numpy(pts), atol=1e-9)


def test_signed_distances_analytic():
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 60.0], [40.0, 0.0, 30.0]])
    np.testing.assert_allclose(Sphere((0, 0, 30.0), 25.0).sdf_numpy(p), [5.0, 5.0, 15.0])
    # plate with a filleted hole: above the face, inside the hole, on the fillet arc
    plate = PlateWithHole((0, 0, 0), (0, 0, 1), 10.0, 2.0)
    q = np.array([[50.0, 0, 3.0], [0.0, 0, -5.0], [12.0 - 2.0 * np.sqrt(0.5), 0, -2.0 + 2.0 * np.sqrt(0.5)]])
    np.testing.assert_allclose(plate.sdf_numpy(q), [3.0, 10.0, 0.0], atol=1e-12)
    box = RoundedBox((0, 0, 0), (10.0, 10.0, 10.0), 2.0)
    corner = np.array([[8.0 + 3.0 / np.sqrt(3.0)] * 3])  # 3 mm beyond the fillet centre diagonal
    np.testing.assert_allclose(box.sdf_numpy(corner), [1.0], atol=1e-12)
    torus = Torus((0, 0, 0), (0, 0, 1), 20.0, 3.0)
    np.testing.assert_allclose(torus.sdf_numpy(np.array([[20.0, 0, 5.0], [0.0, 0.0, 0.0]])), [2.0, 17.0])


def test_shapes_from_case_tables_and_motion_profiles():
    shape = build_shape({"type": "union", "offset_mm": [0, 0, 5.0], "children": [
        {"type": "sphere", "center_mm": [0, 0, 0], "radius_mm": 2.0},
        {"type": "box", "center_mm": [10, 0, 0], "half_extents_mm": [1, 1, 1], "fillet_radius_mm": 0.0}]})
    assert shape.sdf_numpy(np.array([[0.0, 0.0, 10.0]]))[0] == pytest.approx(3.0)
    travel = constant_speed_travel(10.0, 0.5, 40.0)
    assert [travel(t) for t in (0.0, 0.5, 1.5, 4.5, 9.0)] == pytest.approx([0.0, 0.0, 10.0, 40.0, 40.0])
    tool = Tool("punch", shape, (0, 0, -2.0), "displacement", travel)
    assert tool.direction == pytest.approx((0.0, 0.0, -1.0))
    assert tool.travel_at(2.5) == pytest.approx(20.0)
    holder = Tool("holder", shape, control="force", force=Table1D((0.0, 2.0), (100.0, 300.0)))
    assert holder.force_at(1.0) == pytest.approx(200.0) and holder.travel_at(1.0) == 0.0
    with pytest.raises(ValueError):
        Tool("bad", shape, control="teleport")
