"""Double-dome case: stacking from the case file, symmetry of the formed shear.

The full-stroke [0/90/0] benchmark is a script (benchmarks/double_dome.py); these tests
use the same case file with a coarse mesh and part of the stroke.
"""

import numpy as np
import pytest
from mpi4py import MPI
from scipy.spatial import cKDTree

from conftest import demo_case
from drape_fenicsx.case.build import build_blank, build_simulation
from drape_fenicsx.laminate import Laminate


def test_orientation_and_stacking_order_from_case_file():
    """Each ply of the case file gets its own angles, thickness and height, bottom to top."""
    spec = [("bottom", 0.3, 0.0), ("middle", 0.5, 45.0), ("top", 0.4, 90.0)]
    case = demo_case({"mesh.size_x_mm": 120.0, "mesh.size_y_mm": 80.0, "mesh.element_size_mm": 10.0,
                      "plies": [{"name": n, "material": "twintex", "thickness_mm": t, "fibre_angles_deg": [a, a + 90.0]}
                                for n, t, a in spec]}, name="double_dome")
    lam = build_blank(case, MPI.COMM_SELF)
    assert isinstance(lam, Laminate)
    assert [layer.name for layer in lam.layers] == ["bottom", "middle", "top"]
    total = sum(t for _, t, _ in spec)
    z_expected = -0.5 * total + np.cumsum([t for _, t, _ in spec]) - 0.5 * np.array([t for _, t, _ in spec])
    np.testing.assert_allclose(lam.z_mid, z_expected, atol=1e-12)
    a1 = lam.a1.x.array.reshape(-1, 2)
    n_cells = a1.shape[0]
    X = lam.mesh.geometry.x
    cells = lam.mesh.geometry.dofmap
    for k, (_, t, angle) in enumerate(spec):
        mine = np.flatnonzero(lam.cell_layer[:n_cells] == k)
        assert mine.size > 0
        direction = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        np.testing.assert_allclose(a1[mine], np.tile(direction, (mine.size, 1)), atol=1e-12)
        nodes = lam.layer_nodes(k)
        np.testing.assert_allclose(lam.z0.x.array[nodes], z_expected[k], atol=1e-12)
        np.testing.assert_allclose(lam.thickness.x.array[nodes], t, atol=1e-12)
        # each ply's own mesh is fibre-aligned: away from the boundary strip (2 elements), the
        # element edges follow the fibre families (two of the three edges of each triangle)
        c = X[cells[mine]].mean(axis=1)
        inner = mine[(np.abs(c[:, 0]) < 60.0 - 20.0) & (np.abs(c[:, 1]) < 40.0 - 20.0)]
        e = np.concatenate([X[cells[inner, i], :2] - X[cells[inner, (i + 1) % 3], :2] for i in range(3)])
        e /= np.linalg.norm(e, axis=1)[:, None]
        d2 = np.array([-direction[1], direction[0]])
        aligned = (np.abs(e @ direction) > 1 - 1e-9) | (np.abs(e @ d2) > 1 - 1e-9)
        assert aligned.mean() > 0.6, (k, aligned.mean())  # 2/3 on the crossed pattern


@pytest.fixture(scope="module")
def formed_single_ply(tmp_path_factory):
    """One 0/90 ply, 10 mm mesh, first 18 mm of the double-dome stroke (about 25 s)."""
    case = demo_case(name="double_dome")
    case = case.updated({"mesh.element_size_mm": 10.0, "process.end_time_s": 1.8,
                         "plies": [case.plies[0].model_copy(update={"thickness_mm": 1.5, "name": "ply"})],
                         "output": {"directory": str(tmp_path_factory.mktemp("dd")), "png": False, "vtx": False}})
    sim = build_simulation(case, MPI.COMM_SELF, progress=False, per_ply=False)
    summary = sim.run()
    return sim, summary


def test_symmetric_double_dome_gives_symmetric_shear(formed_single_ply):
    """The tools and the 0/90 blank are symmetric about both mid-planes: so is the shear."""
    sim, summary = formed_single_ply
    assert abs(summary["stroke_mm"] - 18.0) < 1e-6
    m = sim.model
    m.update_output_fields()
    ply = m.ply
    X = ply.mesh.geometry.x
    cells = ply.mesh.geometry.dofmap
    gamma = np.abs(m.shear_angle_deg.x.array[: cells.shape[0]])
    centroids = X[cells].mean(axis=1)[:, :2]
    assert gamma.max() > 5.0  # the blank is really sheared over the domes
    # the point mirror (x, y) -> (-x, -y) maps the structured mesh onto itself: cell by cell
    dist, j = cKDTree(centroids).query(-centroids)
    assert dist.max() < 1e-6
    assert np.abs(gamma - gamma[j]).max() < 1.0
    # the mirrors about x = 0 and y = 0 flip the diagonals: compare the mean shear of the two
    # triangles of each mesh square (square centres map onto square centres)
    h = 10.0
    origin = X[:, :2].min(axis=0)  # a mesh corner: squares are [origin + h k, origin + h (k + 1)]
    key = np.floor((centroids - origin) / h).astype(int)
    squares, inverse = np.unique(key, axis=0, return_inverse=True)
    assert np.bincount(inverse.ravel()).min() == 2
    mean = np.bincount(inverse.ravel(), gamma) / np.bincount(inverse.ravel())
    centre = origin + (squares + 0.5) * h
    tree = cKDTree(centre)
    for mirror in ((-1.0, 1.0), (1.0, -1.0)):
        dist, k = tree.query(centre * np.array(mirror))
        assert dist.max() < 1e-6
        assert np.abs(mean - mean[k]).max() < 1.0, mirror
