"""Every malformed input file is one ``CaseError`` naming the file, the key and the allowed values:
encodings (non-UTF-8 case files, CSVs, sidecars), byte-order marks (accepted: stripped),
temperature CSV contents (also caught by ``drape check``), recordings with a missing condition or
short rows, case names that are not folder names, and a tool that starts inside the blank
(refused by ``drape check``, not only by ``run``). The CLI ones run ``drape check`` on 1 and
2 ranks with a timeout.
"""

import copy
import json
import tomllib

import numpy as np
import pytest

from conftest import REPO
from drape_fenicsx.case import load_case, parse_case
from drape_fenicsx.errors import CaseError
from test_checkpoint import dump_toml
from test_faults import drape

BASE = tomllib.loads((REPO / "demos" / "hemisphere.toml").read_text())
BASE["mesh"]["element_size_mm"] = 20.0
BASE["output"] = {"png": False, "vtx": False}


def write(path, data):
    path.write_text(dump_toml(data))
    return path


# ----------------------------------------------------------------------------- case files
def test_a_non_utf8_case_file_is_a_case_error(tmp_path):
    f = tmp_path / "latin1.toml"
    f.write_bytes(dump_toml(BASE).replace('name = "hemisphere"', 'name = "h\u00e9misph\u00e8re"').encode("latin-1"))
    with pytest.raises(CaseError) as info:
        load_case(f)
    e = info.value
    assert e.file == str(f) and e.key == "toml" and "not UTF-8" in str(e) and "line 1" in str(e), e


def test_a_case_file_with_a_byte_order_mark_is_read(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + dump_toml(BASE).encode())
    assert load_case(f).name == "hemisphere"


@pytest.mark.parametrize("name", ["../../x", "a/b", "a\\b", "..", ".", " x", "x\n"])
def test_case_names_that_are_not_folder_names_are_refused(name):
    data = copy.deepcopy(BASE)
    data["name"] = name
    with pytest.raises(CaseError) as info:
        parse_case(data, "case.toml")
    assert info.value.key == "name" and "folder name" in str(info.value), info.value


# ----------------------------------------------------------------------------- temperature CSV
GOOD_T = "x_mm,y_mm,T_C\n-100,-100,300\n100,-100,320\n100,100,340\n-100,100,310\n"
BAD_T = {
    "text_in_a_row": ("x_mm,y_mm,T_C\n-100,-100,300\n100,abc,320\n100,100,340\n", "line 3"),
    "two_columns": ("x_mm,y_mm,T_C\n-100,-100\n100,-100\n100,100\n", "line 2"),
    "nan": ("x_mm,y_mm,T_C\n-100,-100,nan\n100,-100,320\n100,100,340\n", "finite"),
    "below_absolute_zero": ("x_mm,y_mm,T_C\n-100,-100,-300\n100,-100,320\n100,100,340\n", "-273.15"),
    "two_points": ("x_mm,y_mm,T_C\n-100,-100,300\n100,-100,320\n", "at least 3 rows"),
    "collinear": ("x_mm,y_mm,T_C\n0,0,300\n1,1,320\n2,2,340\n", "one line"),
    "empty": ("", "at least 3 rows"),
}


def temperature_case(tmp_path, csv_bytes: bytes, name="T.csv"):
    (tmp_path / name).write_bytes(csv_bytes)
    data = copy.deepcopy(BASE)
    data["temperature"] = {"kind": "csv", "file": name}  # relative to the case file
    return write(tmp_path / "case.toml", data)


@pytest.mark.parametrize("kind", sorted(BAD_T))
def test_bad_temperature_csv_contents(tmp_path, kind):
    text, words = BAD_T[kind]
    f = temperature_case(tmp_path, text.encode())
    with pytest.raises(CaseError) as info:
        load_case(f)
    e = info.value
    assert e.file == str(f) and e.key.startswith("temperature"), e
    assert words in str(e) and "T.csv" in str(e), e


def test_temperature_csv_encodings(tmp_path):
    f = temperature_case(tmp_path, GOOD_T.replace("T_C", "T_\u00b0C").encode("latin-1"))
    with pytest.raises(CaseError, match="not UTF-8"):
        load_case(f)
    f = temperature_case(tmp_path, b"\xef\xbb\xbf" + GOOD_T.encode())  # spreadsheet export
    assert load_case(f).temperature.kind == "csv"
    from drape_fenicsx.thermal import read_csv_points

    np.testing.assert_array_equal(read_csv_points(tmp_path / "T.csv")[:, 2], [300, 320, 340, 310])


@pytest.mark.parametrize("ranks", [1, 2])
def test_drape_check_catches_a_bad_temperature_csv(tmp_path, ranks):
    f = temperature_case(tmp_path, BAD_T["text_in_a_row"][0].encode())
    r = drape(ranks, "check", str(f), timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert r.stderr.count("drape: input error") == 1 and "line 3" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("ranks", [1, 2])
def test_drape_check_refuses_a_tool_inside_the_blank(tmp_path, ranks):
    """The punch (sphere R 50 mm, lowest point 18.9 mm below the mid-surface) 19.5 mm into the
    ply surface: refused by check, exit 2, naming the tool and the depth."""
    data = copy.deepcopy(BASE)
    data["tools"][0]["shape"]["center_mm"] = [0.0, 0.0, 31.1]
    f = write(tmp_path / "inside.toml", data)
    r = drape(ranks, "check", str(f), timeout=180)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert r.stderr.count("drape: input error") == 1 and "[tools.punch]" in r.stderr
    assert "penetrates the blank by 19.5 mm" in r.stderr and "Traceback" not in r.stderr


def test_drape_check_verdict_counts_and_estimate(tmp_path):
    f = write(tmp_path / "ok.toml", BASE)
    r = drape(1, "check", str(f), "--set", "mesh.element_size_mm=25", timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"OK: {f} is valid"), lines
    assert "(25 mm)" in lines[0] and " DOFs" in lines[0] and "elements" in lines[0] and "roughly" in lines[0]


# ----------------------------------------------------------------------------- recordings
def _friction_recording(d, conditions="{ pressure_MPa = 0.1, temperature_C = 20.0 }", csv_bytes=None):
    d.mkdir(exist_ok=True)
    (d / "rig.toml").write_text(
        'format = "drape-recording"\nversion = 1\nkind = "curves"\ntest = "friction_rig"\n'
        'x = "speed_mm_s"\ny = "force_N"\n[noise]\nrelative = 0.02\n'
        f'[[curves]]\nid = "a"\nconditions = {conditions}\n')
    (d / "rig.csv").write_bytes(csv_bytes if csv_bytes is not None else
                                b"curve,speed_mm_s,force_N\na,1,10\na,2,11\na,5,12\n")
    return d / "rig.toml"


def test_a_recording_with_a_missing_condition(tmp_path):
    from drape_fenicsx.diagnosis.recordings import load_recordings

    side = _friction_recording(tmp_path / "rec", conditions="{ temperature_C = 20.0 }")
    with pytest.raises(CaseError) as info:
        load_recordings(tmp_path / "rec")
    e = info.value
    assert e.file == str(side) and e.key == "curves[0].conditions" and "pressure_MPa" in str(e), e


@pytest.mark.parametrize("kind", ["latin1", "bom", "short_row", "not_numeric", "sidecar_latin1"])
def test_recording_csv_encodings_and_contents(tmp_path, kind):
    from drape_fenicsx.diagnosis.recordings import load_recordings

    rows = "curve,speed_mm_s,force_N\na,1,10\na,2,11\na,5,12\n"
    csv_bytes = {"latin1": rows.replace("force_N", "force_\u00b5N").encode("latin-1"),
                 "bom": b"\xef\xbb\xbf" + rows.encode(),
                 "short_row": rows.replace("a,2,11", "a,2").encode(),
                 "not_numeric": rows.replace("a,2,11", "a,2,eleven").encode()}.get(kind)
    side = _friction_recording(tmp_path / "rec", csv_bytes=csv_bytes)
    if kind == "sidecar_latin1":
        side.write_bytes(side.read_bytes().replace(b"friction_rig\"\n", b"friction_rig\"\n# caf\xe9\n"))
    if kind == "bom":  # accepted: the first column is 'curve', not '\ufeffcurve'
        (obs,) = load_recordings(tmp_path / "rec")
        np.testing.assert_array_equal(obs.y, [10, 11, 12])
        return
    with pytest.raises(CaseError) as info:
        load_recordings(tmp_path / "rec")
    e = info.value
    expect = {"latin1": ("rig.csv", "not UTF-8"), "short_row": ("rig.csv", "data line 3"),
              "not_numeric": ("rig.csv", "non-numeric"), "sidecar_latin1": ("rig.toml", "not UTF-8")}[kind]
    assert e.file.endswith(expect[0]) and expect[1] in str(e), e


def test_calibration_curve_with_a_byte_order_mark(tmp_path):
    from drape_fenicsx.calibration.run import DataSpec, read_curve

    f = tmp_path / "curve.csv"
    f.write_bytes(b"\xef\xbb\xbfangle_deg,force_N\n0,0\n10,1\n20,3\n")
    x, y = read_curve(f, DataSpec(x_column="angle_deg", y_column="force_N"))
    np.testing.assert_array_equal(y, [0, 1, 3])
    f.write_bytes("angle_\u00b0,force_N\n0,0\n".encode("latin-1"))
    with pytest.raises(CaseError, match="not UTF-8"):
        read_curve(f, DataSpec(x_column="angle_deg", y_column="force_N"))


def test_status_json_is_utf8(tmp_path):
    """(status.json and the lock are written as UTF-8 whatever the locale)"""
    from drape_fenicsx.output import acquire_lock

    acquire_lock(tmp_path, "r\u00e9")
    assert json.loads((tmp_path / "run.lock").read_bytes().decode("utf-8"))["run_id"] == "r\u00e9"
