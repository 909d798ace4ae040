"""The command line a new user meets: ``--help`` that explains the options, ``--set`` overrides of any
case key (validated like the file), a plain line per increment when stdout is not a terminal and
only the final lines with ``--no-progress``, and one rule for paths (relative to the case file).
"""

import copy
import tomllib

import numpy as np
import pytest

from conftest import REPO
from drape_fenicsx import cli
from drape_fenicsx.case import load_case
from drape_fenicsx.errors import CaseError
from test_checkpoint import dump_toml
from test_faults import drape

BASE = tomllib.loads((REPO / "demos" / "hemisphere.toml").read_text())


def small_case(**output):
    data = copy.deepcopy(BASE)
    data["mesh"]["element_size_mm"] = 20.0
    data["process"]["stroke_mm"] = 4.0
    data["tools"][0]["motion"]["travel_mm"] = 4.0
    data["output"] = {"png": False, "vtx": False, **output}
    return data


@pytest.mark.parametrize("command", [[], ["run"], ["check"], ["calibrate"], ["diagnose"], ["compare"]])
def test_help_explains_the_options_without_pointing_to_source_files(command, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(command + ["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    assert "drape_fenicsx/" not in text and ".py" not in text, text
    if command in ([], ["run"], ["check"]):
        assert "exit codes:" in text and "130" in text and "--resume" in text or command == ["check"]
    if command in (["run"], ["check"]):
        assert "--set KEY=VALUE" in text and "mesh.element_size_mm" in text
        assert "relative to the folder of the case file" in text


def test_set_changes_any_key_validated_like_the_file(tmp_path):
    f = tmp_path / "case.toml"
    f.write_text(dump_toml(small_case()))
    case = cli.load(f, ["mesh.element_size_mm=25", "tools.punch.motion.speed_mm_s=5", "name=other",
                        "plies.0.fibre_angles_deg=[45.0, -45.0]", "output.png=true"])
    assert case.mesh.element_size_mm == 25.0 and case.tool("punch").motion.speed_mm_s == 5.0
    assert case.name == "other" and case.plies[0].fibre_angles_deg == [45.0, -45.0] and case.output.png
    for item, key, words in (("mesh.element_size_mm=-1", "mesh.element_size_mm", "> 0"),
                             ("mesh.element_size_mm=abc", "mesh.element_size_mm", "number"),
                             ("mesh.elementsize_mm=20", "mesh.elementsize_mm", "unknown key"),
                             ("tools.stamp.friction=0.1", "tools.stamp.friction", "punch"),
                             ("mesh.element_size_mm", "--set", "KEY=VALUE")):
        with pytest.raises(CaseError) as info:
            cli.load(f, [item])
        assert info.value.file == str(f) and info.value.key == key and words in str(info.value), info.value


def test_paths_in_a_case_file_are_relative_to_the_case_file(tmp_path):
    from drape_fenicsx.case.build import default_results_dir
    from test_input_fuzz import octahedron, write_surface

    sub = tmp_path / "project"
    sub.mkdir()
    write_surface(sub / "punch.stl", *octahedron(), "none")
    data = small_case(directory="out")
    data["tools"][0]["shape"] = {"type": "stl", "file": "punch.stl"}
    (sub / "T.csv").write_text("x,y,T\n-100,-100,300\n100,-100,300\n0,100,300\n")
    data["temperature"] = {"kind": "csv", "file": "T.csv"}
    (sub / "case.toml").write_text(dump_toml(data))
    case = load_case(sub / "case.toml")  # (the working directory is elsewhere)
    assert case.tools[0].shape.file == str(sub / "punch.stl")
    assert case.output.directory == str(sub / "out")
    del data["output"]["directory"]
    (sub / "case.toml").write_text(dump_toml(data))
    assert default_results_dir(load_case(sub / "case.toml")) == sub / "results" / "hemisphere"


def test_plain_log_off_a_terminal_and_no_progress(tmp_path):
    """stdout a pipe: one line per increment, no carriage returns; --no-progress: the final lines only.
    The results go to the case's relative [output] directory, next to the case file."""
    f = tmp_path / "case.toml"
    f.write_text(dump_toml(small_case(directory="res")))
    r = drape(1, "run", str(f), timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "\r" not in r.stdout and "\r" not in r.stderr
    inc = [ln for ln in r.stdout.splitlines() if ln.startswith("increment ")]
    rows = (tmp_path / "res" / "history.csv").read_text().strip().splitlines()
    assert len(inc) == len(rows) - 1 >= 2, r.stdout
    assert inc[0].startswith("increment 1: t = ") and "stroke" in inc[0] and "punch" in inc[0] and "Newton" in inc[0]
    r = drape(1, "run", str(f), "--no-progress", "--set", "mesh.element_size_mm=25", timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("done: ") and lines[1] == f"results in {tmp_path / 'res'}", lines
    assert np.isclose(float((tmp_path / "res" / "history.csv").read_text().splitlines()[-1].split(",")[3]), 4.0)
