"""Property-based input validation (hypothesis): malformed case files, blank polygons, STL tool
surfaces and tools that start inside the blank give one clean ``CaseError`` naming the file, the key
and (where there is one) the allowed range -- never another exception, never a hang.

Serial tests fuzz many inputs quickly; the ``mpi`` ones replay a few derandomised examples under
``mpirun -n 2`` through the parallel build (every rank must raise the same error: a rank that raised
alone would leave the other waiting; ``faulthandler`` turns a hang into a failure).
"""

import copy
import faulthandler
import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mpi4py import MPI

from conftest import REPO
from drape_fenicsx.case import load_case, parse_case
from drape_fenicsx.errors import CaseError
from test_checkpoint import dump_toml

BASE = tomllib.loads((REPO / "demos" / "hemisphere.toml").read_text())
BASE["mesh"]["element_size_mm"] = 20.0
BASE["output"] = {"png": False, "vtx": False}
FAST = settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), database=None)
FEW = settings(max_examples=8, deadline=None, suppress_health_check=list(HealthCheck), database=None,
               derandomize=True)  # the same examples on every rank


def _leaves(d, path=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(d, list) and d and all(isinstance(x, dict) for x in d):
        for i, v in enumerate(d):
            yield from _leaves(v, path + (i,))
    else:
        yield path


LEAVES = list(_leaves(BASE))
JUNK = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e300, 1e300, 1e-300, "", "abc", True, False,
                     [], [1.0], [math.nan, 0.0, 0.0], [0.0, 0.0, 0.0], {}, {"type": "sphere"}, -5, 0, 10**9]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10**6, 10**6),
    st.text(max_size=5),
    st.lists(st.floats(-1e3, 1e3), max_size=4),
)


def _set(d, path, value):
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        node.pop(path[-1])
    else:
        node[path[-1]] = value


_DELETE = object()


def _assert_clean(err: CaseError, file):
    assert err.file == str(file), err
    assert err.key, err
    text = str(err)
    assert text.startswith(f"{file}: [") and "Traceback" not in text


@FAST
@given(path=st.sampled_from(LEAVES), value=st.one_of(JUNK, st.just(_DELETE)))
def test_malformed_case_file_values(tmp_path_factory, path, value):
    """One leaf of the demo case replaced by junk (or deleted), written as TOML and loaded."""
    data = copy.deepcopy(BASE)
    _set(data, path, value)
    f = tmp_path_factory.mktemp("case") / "case.toml"
    f.write_text(dump_toml(data))
    try:
        load_case(f)
    except CaseError as err:
        _assert_clean(err, f)


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(text=st.text(max_size=60))
def test_garbage_case_files(tmp_path_factory, text):
    f = tmp_path_factory.mktemp("case") / "case.toml"
    f.write_text(text)
    with pytest.raises(CaseError) as info:
        load_case(f)
    _assert_clean(info.value, f)


# ----------------------------------------------------------------------------- blank polygons
COORD = st.one_of(st.sampled_from([0.0, 100.0, -100.0, 50.0, math.nan]), st.floats(-150, 150))
POINT = st.tuples(COORD, COORD)


def polygon_case(outline, element=20.0, patch=None):
    data = copy.deepcopy(BASE)
    data["mesh"] = {"kind": "polygon", "outline_mm": [list(p) for p in outline], "element_size_mm": element}
    if patch is not None:
        data["plies"][0]["outline_mm"] = [list(p) for p in patch]
    return data


def _polygon_strategy():
    square = [(-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)]
    return st.one_of(
        st.lists(POINT, min_size=0, max_size=7),                                       # anything
        st.lists(POINT, min_size=3, max_size=7).map(lambda p: p + [p[0]] + p[1:2]),    # duplicate vertices
        st.just(square[:2] + [(0.0, -100.0)]),                                         # collinear
        st.just([square[0], square[2], square[1], square[3]]),                         # bow tie
        st.just(square[::-1]),                                                         # clockwise: fine
        st.just([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]),                                 # smaller than h
    )


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(outline=_polygon_strategy(), where=st.sampled_from(["blank", "patch"]))
def test_malformed_blank_polygons_are_rejected_at_load(outline, where):
    """Degenerate, self-intersecting, duplicate-vertex, NaN or too small outlines: a CaseError naming
    mesh.outline_mm / plies[0].outline_mm (or the element size) when the case is read, on every rank."""
    square = [(-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)]
    data = polygon_case(outline) if where == "blank" else polygon_case(square, patch=outline)
    try:
        parse_case(data, "poly.toml")
    except CaseError as err:
        _assert_clean(err, "poly.toml")
        assert err.key.startswith(("mesh.", "plies[0].")), err
        return
    # accepted: it must be a valid mesher input
    from drape_fenicsx.meshes.quality import validate_outline

    validate_outline(outline)


# ----------------------------------------------------------------------------- STL tool surfaces
def octahedron(r=30.0, z=60.0):
    P = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0], [0, 0, r], [0, 0, -r]], float) + [0, 0, z]
    T = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return P, T


CORRUPTIONS = ["none", "nan", "inf", "duplicate_triangle", "fin", "all_degenerate", "some_degenerate",
               "inverted", "duplicate_nodes", "unused_nan_node", "empty", "garbage_file"]


def corrupt(kind, rng):
    P, T = octahedron()
    if kind == "nan":
        P[rng.integers(len(P)), rng.integers(3)] = np.nan
    elif kind == "inf":
        P[rng.integers(len(P)), rng.integers(3)] = np.inf
    elif kind == "duplicate_triangle":  # two faces on one edge twice -> 3+ faces per edge
        T = np.vstack([T, T[rng.integers(len(T))]])
    elif kind == "fin":  # an extra triangle hanging off an edge: non-manifold
        P = np.vstack([P, P[0] + [0, 0, 50.0]])
        T = np.vstack([T, [0, 2, len(P) - 1]])
    elif kind == "all_degenerate":
        T = np.column_stack([T[:, 0], T[:, 0], T[:, 1]])
    elif kind == "some_degenerate":
        P = np.vstack([P, P[0] + [0, 0, 1e-12]])
        T = np.vstack([T, [0, len(P) - 1, 0]])
    elif kind == "inverted":
        k = rng.integers(len(T))
        T[k] = T[k][::-1]
    elif kind == "duplicate_nodes":  # STL style: every triangle has its own corners
        P, T = P[T.ravel()], np.arange(3 * len(T)).reshape(-1, 3)
    elif kind == "unused_nan_node":
        P = np.vstack([P, [np.nan, 0, 0]])
    elif kind == "empty":
        T = T[:0]
    return P, T


REPAIRABLE = {"none", "some_degenerate", "inverted", "duplicate_nodes", "unused_nan_node"}


def write_surface(path, P, T, kind):
    if kind == "garbage_file":
        path.write_bytes(b"solid x\n facet normal 0 0 1\n outer loop\n vertex 1 2\nendsolid\n")
        return
    import meshio

    with np.errstate(invalid="ignore", over="ignore"):  # the normals of NaN / inf triangles
        meshio.write(path, meshio.Mesh(P, [("triangle", T)] if len(T) else []), file_format="stl")


def stl_case(stl_path):
    data = copy.deepcopy(BASE)
    data["tools"][0]["shape"] = {"type": "stl", "file": str(stl_path)}
    return data


@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(kind=st.sampled_from(CORRUPTIONS), seed=st.integers(0, 1000))
def test_malformed_stl_tools(tmp_path_factory, kind, seed):
    """NaN / inf coordinates, non-manifold edges, only-degenerate or empty surfaces and unreadable
    files: CaseError at tools[0].shape when the case is read. Duplicate nodes, degenerate and inverted
    triangles are repaired (welded / dropped / re-oriented) and the tool builds."""
    rng = np.random.default_rng(seed)
    P, T = corrupt(kind, rng)
    f = tmp_path_factory.mktemp("stl") / "punch.stl"
    write_surface(f, P, T, kind)
    try:
        case = parse_case(stl_case(f), "stl.toml")
    except CaseError as err:
        _assert_clean(err, "stl.toml")
        assert err.key == "tools[0].shape", err
        assert kind not in REPAIRABLE, (kind, err)
        return
    assert kind in REPAIRABLE, kind
    shape = case.tools[0].shape.build()
    assert shape.closed and len(shape.triangles) == 8


def test_surface_checks_name_the_problem():
    from drape_fenicsx.tooling.mesh_tool import check_surface

    rng = np.random.default_rng(0)
    for kind, words in (("nan", "non-finite"), ("fin", "non-manifold"), ("all_degenerate", "degenerate"),
                        ("duplicate_triangle", "non-manifold")):
        with pytest.raises(ValueError, match=words):
            check_surface(*corrupt(kind, rng))


# ----------------------------------------------------------------------------- tools inside the blank
def _penetration_case(z_center, radius=50.0):
    data = copy.deepcopy(BASE)
    data["tools"][0]["shape"] = {"type": "sphere", "center_mm": [0.0, 0.0, z_center], "radius_mm": radius}
    return data


def _start(data, comm, tmp):
    from drape_fenicsx.case.build import build_simulation

    sim = build_simulation(parse_case(data, "inside.toml"), comm, output_dir=str(tmp), progress=False)
    sim.check_initial_state()
    return sim


@pytest.fixture(scope="module")
def clear_start(tmp_path_factory):
    """The coarse demo built once (outside the hypothesis loop: a build error is an error, not a
    flaky example)."""
    return _start(_penetration_case(51.1), MPI.COMM_SELF, tmp_path_factory.mktemp("inside"))


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(z=st.floats(-80.0, 60.0))
def test_tools_starting_inside_the_blank(clear_start, z):
    """A punch (sphere R 50 mm) whose surface starts below the ply's top face (z = 0.6 mm) is refused
    with a CaseError naming the tool; one clear of it starts. (One build; the punch is moved along
    its direction, which is what a different centre in the case file amounts to.)"""
    sim = clear_start
    punch = sim._tool("punch")
    punch.s.value = 51.1 - z  # direction (0, 0, -1): centre at z
    inside = z - 50.0 < 0.6 - 0.01 * 1.2 and z + 50.0 > -0.6 + 0.01 * 1.2  # (reaches the ply's volume)
    try:
        sim.check_initial_state()
    except CaseError as err:
        _assert_clean(err, "inside.toml")
        assert err.key == "tools.punch" and "penetrates" in str(err)
        assert inside, z
        return
    finally:
        punch.s.value = 0.0
    assert not inside, z


def test_a_tool_inside_the_blank_is_refused_from_the_case_file(tmp_path):
    from drape_fenicsx.case.build import build_simulation

    sim = build_simulation(parse_case(_penetration_case(30.0), "inside.toml"), MPI.COMM_SELF,
                           output_dir=str(tmp_path), progress=False)
    with pytest.raises(CaseError) as info:
        sim.run()
    _assert_clean(info.value, "inside.toml")
    assert info.value.key == "tools.punch" and "initial gap >= 0" in str(info.value)
    import json

    assert json.loads((tmp_path / "status.json").read_text())["status"] == "failed"


# ----------------------------------------------------------------------------- the same under MPI
def _collective(fn):
    """Run fn() on every rank; every rank must raise the same CaseError (or none). No hang."""
    comm = MPI.COMM_WORLD
    faulthandler.dump_traceback_later(240, exit=True)
    try:
        try:
            fn()
            got = None
        except CaseError as err:
            got = (err.key, str(err))
        every = comm.allgather(got)
        assert all(g == every[0] for g in every), every
        return every[0]
    finally:
        faulthandler.cancel_dump_traceback_later()


@pytest.mark.mpi
@FEW
@given(kind=st.sampled_from(CORRUPTIONS), seed=st.integers(0, 100))
def test_malformed_stl_tools_under_mpi(tmp_path_factory, kind, seed):
    comm = MPI.COMM_WORLD
    d = tmp_path_factory.mktemp("stl") if comm.rank == 0 else None
    d = comm.bcast(d)
    f = d / "punch.stl"
    if comm.rank == 0:
        write_surface(f, *corrupt(kind, np.random.default_rng(seed)), kind)
    comm.barrier()
    got = _collective(lambda: parse_case(stl_case(f), "stl.toml"))
    assert (got is None) == (kind in REPAIRABLE), (kind, got)


@pytest.mark.mpi
@FEW
@given(outline=_polygon_strategy())
def test_malformed_blank_polygons_under_mpi(outline):
    _collective(lambda: parse_case(polygon_case(outline), "poly.toml"))


@pytest.mark.mpi
def test_tool_inside_the_blank_under_mpi(tmp_path_factory):
    """Built on 2 ranks: clear -> starts; moved 20 mm into the blank -> the same CaseError on both."""
    comm = MPI.COMM_WORLD
    d = comm.bcast(tmp_path_factory.mktemp("inside") if comm.rank == 0 else None)
    holder = {}

    def build():
        holder["sim"] = _start(_penetration_case(51.1), comm, d)
    assert _collective(build) is None
    sim = holder["sim"]
    sim._tool("punch").s.value = 21.1  # centre at z = 30 mm
    got = _collective(sim.check_initial_state)
    assert got is not None and got[0] == "tools.punch"


@pytest.mark.mpi
def test_mesher_failure_on_rank_0_reaches_every_rank():
    """The fibre-aligned mesher runs on rank 0 only; its error must be raised on all ranks."""
    from drape_fenicsx.laminate import Layer, stack_mesh

    comm = MPI.COMM_WORLD
    bow_tie = np.array([[-100.0, -100.0], [100.0, 100.0], [100.0, -100.0], [-100.0, 100.0]])
    layer = Layer("p", None, 1.0, (0.0, 90.0), 0.0, None, meta={})
    got = _collective(lambda: stack_mesh(comm, [layer], bow_tie, 20.0))
    assert got is not None and "self-intersecting" in got[1]


# ----------------------------------------------------------------------------- temperature CSVs
CSV_CELL = st.one_of(
    st.sampled_from(["0", "-100", "100", "300", "nan", "inf", "-inf", "", "abc", "1e400", "-300", " 5 ", "#"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=4),
)
CSV_ROWS = st.lists(st.lists(CSV_CELL, min_size=0, max_size=4), max_size=8)


def _csv_bytes(rows, header, bom, encoding):
    import csv
    import io

    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    if header:
        w.writerow(header)
    w.writerows(rows)
    try:
        data = buf.getvalue().encode(encoding)
    except UnicodeEncodeError:
        data = buf.getvalue().encode("utf-8")
    return (b"\xef\xbb\xbf" if bom else b"") + data


def _clean_error_in(err: CaseError, files):
    assert err.file in {str(f) for f in files}, (err.file, files, err)
    assert err.key and "Traceback" not in str(err)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(rows=CSV_ROWS, header=st.sampled_from([None, ["x_mm", "y_mm", "T_C"], ["x", "y"]]), bom=st.booleans(),
       encoding=st.sampled_from(["utf-8", "latin-1", "utf-16"]), raw=st.one_of(st.none(), st.binary(max_size=40)))
def test_malformed_temperature_csvs(tmp_path_factory, rows, header, bom, encoding, raw):
    """Any content of the ``[temperature] kind = "csv"`` file: a CaseError naming the case file and
    the temperature key when the case is read, or a field of finite temperatures."""
    from drape_fenicsx.thermal import read_csv_points

    d = tmp_path_factory.mktemp("tcsv")
    (d / "T.csv").write_bytes(raw if raw is not None else _csv_bytes(rows, header, bom, encoding))
    data = copy.deepcopy(BASE)
    data["temperature"] = {"kind": "csv", "file": "T.csv"}
    f = d / "case.toml"
    f.write_text(dump_toml(data))
    try:
        load_case(f)
    except CaseError as err:
        _clean_error_in(err, [f])
        assert err.key.startswith("temperature"), err
        return
    pts = read_csv_points(d / "T.csv")
    assert pts.shape[0] >= 3 and pts.shape[1] == 3 and np.isfinite(pts).all()


# ----------------------------------------------------------------------------- recordings
SIDECAR = {"format": "drape-recording", "version": 1, "kind": "curves", "test": "friction_rig",
           "x": "speed_mm_s", "y": "force_N", "noise": {"relative": 0.02},
           "curves": [{"id": "a", "conditions": {"pressure_MPa": 0.1, "temperature_C": 20.0}}]}
SIDECAR_LEAVES = list(_leaves(SIDECAR))
GOOD_ROWS = [["a", "1", "10"], ["a", "2", "11"], ["a", "5", "12"]]


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(path=st.one_of(st.none(), st.sampled_from(SIDECAR_LEAVES)), value=st.one_of(JUNK, st.just(_DELETE)),
       rows=st.one_of(st.just(GOOD_ROWS), CSV_ROWS), header=st.sampled_from([["curve", "speed_mm_s", "force_N"],
                                                                             ["curve", "speed_mm_s"], None]),
       bom=st.booleans(), encoding=st.sampled_from(["utf-8", "latin-1"]),
       raw_sidecar=st.one_of(st.none(), st.binary(max_size=30)))
def test_malformed_recordings(tmp_path_factory, path, value, rows, header, bom, encoding, raw_sidecar):
    """A friction-rig recording with one sidecar leaf replaced by junk (or deleted), junk CSV rows,
    a missing column, a byte-order mark, Latin-1 bytes or a garbage sidecar: a CaseError naming
    the sidecar or the CSV, or observations of finite numbers."""
    from drape_fenicsx.diagnosis.recordings import load_recordings

    d = tmp_path_factory.mktemp("rec")
    side = copy.deepcopy(SIDECAR)
    if path is not None:
        _set(side, path, value)
    try:
        text = dump_toml(side)
    except TypeError:  # (junk the minimal writer cannot express)
        return
    (d / "rig.toml").write_bytes(raw_sidecar if raw_sidecar is not None else text.encode())
    (d / "rig.csv").write_bytes(_csv_bytes(rows, header, bom, encoding))
    try:
        obs = load_recordings(d)
    except CaseError as err:
        _clean_error_in(err, [d, d / "rig.toml", d / "rig.csv"])
        return
    for o in obs:
        assert np.isfinite(o.x).all() and np.isfinite(o.y).all() and o.size >= 1
