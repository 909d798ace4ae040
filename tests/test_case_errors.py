"""Bad input: one clear error naming file, key and allowed range; nothing claimed complete."""

import json
import subprocess
import sys
import tomllib

import pytest
from mpi4py import MPI

from conftest import REPO
from drape_fenicsx.case import load_case, parse_case
from drape_fenicsx.errors import CaseError
from drape_fenicsx.case.build import build_simulation

BASE = tomllib.loads((REPO / "demos" / "hemisphere.toml").read_text())


def _case(edit):
    import copy

    data = copy.deepcopy(BASE)
    edit(data)
    return data


def _error(edit) -> CaseError:
    with pytest.raises(CaseError) as info:
        parse_case(_case(edit), "case.toml")
    return info.value


def _set(path, value):
    def edit(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return edit


@pytest.mark.parametrize("path, value, key, allowed", [
    (("materials", "twintex", "tension_warp", "stiffness_N_per_mm"), 0.0,
     "materials.twintex.tension_warp.stiffness_N_per_mm", "> 0 N/mm"),
    (("materials", "twintex", "tension_weft", "stiffness_N_per_mm"), -5.0,
     "materials.twintex.tension_weft.stiffness_N_per_mm", "> 0 N/mm"),
    (("materials", "twintex", "bending", "D1_Nmm"), -1.0, "materials.twintex.bending.D1_Nmm", "> 0 N mm"),
    (("plies", 0, "thickness_mm"), 0.0, "plies[0].thickness_mm", "0 < thickness <= 50 mm"),
    (("process", "stroke_mm"), -10.0, "process.stroke_mm", "0 < stroke <= 1000 mm"),
    (("process", "stroke_mm"), 5000.0, "process.stroke_mm", "0 < stroke <= 1000 mm"),
    (("process", "stroke_force_limit_N"), 0.0, "process.stroke_force_limit_N", "0 < force <= 1e7 N"),
    (("tools", 0, "friction"), 3.0, "tools[0].friction", "0 <= Coulomb coefficient <= 2"),
    (("tools", 0, "shape", "radius_mm"), 0.0, "tools[0].shape.radius_mm", "> 0 mm"),
    (("mesh", "element_size_mm"), 0.0, "mesh.element_size_mm", "> 0 mm"),
])
def test_bad_values_name_file_key_and_range(path, value, key, allowed):
    err = _error(_set(path, value))
    text = str(err)
    assert "case.toml" in text and f"[{key}]" in text and allowed in text, text


def test_unknown_keys_are_rejected_with_the_allowed_keys():
    err = _error(_set(("process", "strok_mm"), 40.0))
    assert "[process.strok_mm] unknown key" in str(err) and "stroke_mm" in str(err)
    err = _error(_set(("materials", "twintex", "tension_warp", "stiffnes_N_per_mm"), 1.0))
    assert "materials.twintex.tension_warp.stiffnes_N_per_mm" in str(err)
    err = _error(_set(("tools", 1, "shape", "type"), "cone"))
    assert "[tools[1].shape.type] unknown shape type 'cone'" in str(err) and "sphere" in str(err)


def test_inconsistent_references_are_rejected():
    assert "process.stroke_tool" in str(_error(_set(("process", "stroke_tool"), "ram")))
    assert "plies[0].material" in str(_error(_set(("plies", 0, "material"), "carbon")))
    err = _error(_set(("process", "stroke_tool"), "die"))
    assert "displacement-controlled" in str(err)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(CaseError, match="case file not found"):
        load_case(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mesh\nsize_x_mm = 1")
    with pytest.raises(CaseError, match="not valid TOML"):
        load_case(bad)


def test_penetrating_tool_stops_before_solving_and_leaves_nothing_claimed_complete(tmp_path):
    def edit(d):
        d["tools"][0]["shape"]["center_mm"] = [0.0, 0.0, 49.0]  # punch 1.6 mm into the ply
        d["mesh"]["element_size_mm"] = 20.0
        d["output"] = {"directory": str(tmp_path / "out"), "png": False}
    sim = build_simulation(parse_case(_case(edit), "case.toml"), MPI.COMM_WORLD, progress=False)
    with pytest.raises(CaseError, match=r"\[tools.punch\] the tool penetrates the blank"):
        sim.run()
    status = json.loads((tmp_path / "out" / "status.json").read_text())
    assert status["status"] == "failed"
    assert not (tmp_path / "out" / "summary.json").exists()


def test_cli_reports_input_error_and_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    text = (REPO / "demos" / "hemisphere.toml").read_text().replace("stroke_mm = 40.5", "stroke_mm = -1.0")
    bad.write_text(text)
    res = subprocess.run([sys.executable, "-m", "drape_fenicsx", "run", str(bad)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2
    assert f"{bad}: [process.stroke_mm]" in res.stderr and "0 < stroke <= 1000 mm" in res.stderr


@pytest.mark.mpi
def test_bad_input_raises_on_every_rank_without_hanging(tmp_path_factory):
    comm = MPI.COMM_WORLD
    with pytest.raises(CaseError):
        parse_case(_case(_set(("materials", "twintex", "shear", "polynomial_N_per_mm"), [0.0])), "case.toml")
    # a check that needs distributed data (initial penetration) must also raise everywhere
    out = comm.bcast(str(tmp_path_factory.mktemp("pen")) if comm.rank == 0 else None, root=0)

    def edit(d):
        d["tools"][0]["shape"]["center_mm"] = [0.0, 0.0, 49.0]
        d["mesh"]["element_size_mm"] = 20.0
        d["output"] = {"directory": out, "png": False}
    sim = build_simulation(parse_case(_case(edit), "case.toml"), comm, progress=False)
    with pytest.raises(CaseError):
        sim.run()
    comm.barrier()  # reached by every rank: nobody is stuck in a collective
