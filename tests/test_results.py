"""The results folder of a run, as a user opens it: formed plies as VTU / PVD / STL readable by
pyvista and meshio, the VTX series readable with adios2, one draw-in everywhere, the wall-time
keys, ``drape --version``, and no VTK warning on the terminal.

The case is the hemisphere demo made coarse and short (tests/test_checkpoint.py), run through
``python -m drape_fenicsx run`` in a subprocess so that what the terminal shows is captured.
"""

import json

import numpy as np
import pytest

from test_checkpoint import run, write_case


@pytest.fixture(scope="module")
def hemisphere_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    out = root / "out"
    case = write_case(root / "hemisphere.toml", out, checkpoint_every=0)
    r = run(1, "-m", "drape_fenicsx", "run", str(case), "--no-progress", timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r


def test_no_vtk_warning_and_the_done_line(hemisphere_run):
    out, r = hemisphere_run
    assert "bad X server" not in r.stderr and "WARN" not in r.stderr, r.stderr[-2000:]
    assert "s of increments (" in r.stdout and "s in all)" in r.stdout


def test_formed_ply_files_open_with_pyvista_and_meshio(hemisphere_run):
    import meshio
    import pyvista as pv

    out, _ = hemisphere_run
    summary = json.loads((out / "summary.json").read_text())
    vtu = out / "structural" / "ply_ply0.vtu"
    m = meshio.read(vtu)
    p = pv.read(vtu)
    assert p.n_points == len(m.points) and p.n_cells == len(m.cells[0].data)
    # formed geometry: the blank is pushed down by the punch, the max shear is the summary's
    assert m.points[:, 2].min() < -10.0
    assert np.abs(m.cell_data["shear_angle_deg"][0]).max() == pytest.approx(summary["max_shear_angle_deg"],
                                                                           rel=1e-9)
    assert np.ptp((m.points - m.point_data["displacement_mm"])[:, 2]) < 1e-9  # minus u: the flat blank
    stl = pv.read(out / "structural" / "ply_ply0.stl")
    assert stl.n_cells == p.n_cells and abs(stl.bounds[4] - p.bounds[4]) < 1e-4
    reader = pv.get_reader(str(out / "plies" / "ply_ply0.pvd"))
    rows = (out / "history.csv").read_text().strip().splitlines()
    assert len(reader.time_values) == len(rows)  # t = 0 and every increment ([output] every = 1)
    reader.set_active_time_value(reader.time_values[-1])
    last = reader.read()[0]
    np.testing.assert_allclose(last.points, p.points, atol=1e-12)


def test_one_draw_in_everywhere(hemisphere_run):
    """summary.json, its per-ply rows, the VTU and the VTX series carry the same draw-in."""
    import adios2
    import meshio

    out, _ = hemisphere_run
    s = json.loads((out / "summary.json").read_text())
    assert s["draw_in_max_mm"] == pytest.approx(max(r["draw_in_max_mm"] for r in s["plies"]), rel=1e-12)
    assert s["draw_in_mean_mm"] == pytest.approx(s["plies"][0]["draw_in_mean_mm"], rel=1e-12)
    m = meshio.read(out / "structural" / "ply_ply0.vtu")
    assert m.point_data["draw_in_mm"].max() == pytest.approx(s["draw_in_max_mm"], rel=1e-12)
    with adios2.FileReader(str(out / "fields_nodes.bp")) as f:
        n = f.num_steps()
        di = f.read("draw_in_mm", step_selection=[n - 1, 1])
    assert di.max() == pytest.approx(s["draw_in_max_mm"], rel=1e-12)


def test_wall_time_keys_say_what_they_cover(hemisphere_run):
    out, _ = hemisphere_run
    s = json.loads((out / "summary.json").read_text())
    for k in ("wall_time_s", "wall_time_startup_s", "wall_time_postprocess_s", "wall_time_total_s"):
        assert s[k] > 0.0, k
    assert s["wall_time_total_s"] >= s["wall_time_startup_s"] + s["wall_time_s"] + s["wall_time_postprocess_s"] - 0.5
    assert "increments only" in s["wall_time_note"]


def test_summary_is_strict_json(hemisphere_run):
    """summary.json parses without NaN or Infinity (strict readers refuse them); a value that
    does not exist, such as a non-finite one, is written as null."""
    from conftest import read_strict_json

    out, _ = hemisphere_run
    read_strict_json(out / "summary.json")


def test_strict_json_writes_non_finite_values_as_null():
    from pathlib import PurePosixPath

    from drape_fenicsx import jsonio

    data = {"a": float("nan"), "b": [1.0, np.float64(np.inf), np.array([2.0, -np.inf])], "c": (np.int64(3), "x"),
            1: np.bool_(True), "p": PurePosixPath("out/x")}
    expected = {"a": None, "b": [1.0, None, [2.0, None]], "c": [3, "x"], "1": True, "p": "out/x"}
    assert json.loads(json.dumps(jsonio.strict_json(data), allow_nan=False, default=str)) == expected
    assert json.loads(jsonio.dumps(data)) == expected


def test_version():
    r = run(1, "-m", "drape_fenicsx", "--version", timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("drape_fenicsx ") and "dolfinx 0.11" in r.stdout, r.stdout
