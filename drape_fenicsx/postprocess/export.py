"""Export of the formed plies for structural analysis: per-element fibre angles and thickness.

What is written (rank 0, after gathering the owned cells of every rank), on the *deformed*
mesh (nodes at the current mid-surface positions of every ply, mm):

* CSV, one row per element, sorted by element id:
  ``element_id, ply, ply_name, x, y, z, nx, ny, nz, angle1_deg, angle2_deg, thickness_mm,
  shear_deg`` - centroid, unit normal, the two fibre angles, the thickness estimate
  (``fields.thickness_and_vf``) and the shear angle.
* Abaqus include (``.inp``): ``*NODE``; ``*ELEMENT, TYPE=S3`` and ``*ELSET, ELSET=PLY_<name>``
  per ply; per ply and fibre family an element-wise ``*DISTRIBUTION`` (table ``COORD3D,
  COORD3D``: points a, b of a rectangular system) referenced by ``*ORIENTATION,
  NAME=PLY_<name>_F1`` / ``_F2``; a thickness ``*DISTRIBUTION`` (table ``LENGTH``); and a
  ``*SHELL SECTION`` per ply (``section="homogeneous"``: MATERIAL=<ply material name>,
  ORIENTATION=..._F1, SHELL THICKNESS=<distribution>; ``"composite"``: two layers of t0/2,
  family 1 with ..._F1 and family 2 with ..._F2, SHELL THICKNESS=<distribution>; ``None``:
  no section). The materials themselves (``*MATERIAL, NAME=...``) must be defined by the
  including model; their names are a parameter (default ``<PLY>_MAT``). Caveat for
  ``"composite"``: the Abaqus manual states that layer thicknesses are scaled proportionally
  to the total when NODAL THICKNESS is used; that SHELL THICKNESS (element distribution) does
  the same for composite sections was not verified here - check it in your Abaqus version or
  use the homogeneous section (family 2 is then still available as ``<PLY>_F2``).

Conventions.

* Element ids and node ids are DOLFINx's partition-independent input indices + 1
  (``topology.original_cell_index``, ``geometry.input_global_indices``): the same numbers on
  1 or N ranks. Connectivity is ordered counterclockwise in the flat reference, so the
  element normal by Abaqus' right-hand rule, n = (x2 - x1) x (x3 - x1)/|.|, is the ply normal
  g1 x g2 (+z for the flat blank; for a stack every ply keeps this orientation).
* Local element frame = Abaqus' default local shell directions: e1 is the projection of the
  global x axis onto the element plane (the global z axis if x is within 0.1 deg of the
  normal), e2 = n x e1.
* Fibre angle of family i: angle_i = atan2(d_i . e2, d_i . e1) with d_i = F a_i / |F a_i| the
  deformed fibre direction (it lies in the element plane), in degrees, wrapped to
  [-90, 90) because a fibre is an axis, not an arrow. Angles are independent of each other:
  the shear angle is not angle2 - angle1 minus the reference angle in general (both wrap).
* Orientations: point a = d_i (the local 1 axis is the fibre of family i), b = n x d_i (in
  the element plane); the origin is the global origin; the ``3, 0.`` line keeps the
  projection about the normal. A reader recovers angle_i from a and the element's normal by
  the same convention (``read_abaqus``).

Values are written with 17 significant digits (``%.17g``): a write / read round trip is
exact to round-off (the test checks 1e-9).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drape_fenicsx.postprocess.fields import VF_MAX, cell_state, thickness_vf_values
from drape_fenicsx.postprocess.gather import gather_stack
from drape_fenicsx.postprocess.layers import layers_of, safe_name

CSV_COLUMNS = ["element_id", "ply", "ply_name", "x", "y", "z", "nx", "ny", "nz", "angle1_deg", "angle2_deg",
               "thickness_mm", "shear_deg"]
_COS_01DEG = math.cos(math.radians(0.1))


@dataclass
class ElementTable:
    """Per-element export data (rank 0), rows sorted by element id."""

    element_id: np.ndarray
    ply: np.ndarray
    ply_names: list
    centroid: np.ndarray
    normal: np.ndarray
    angle1: np.ndarray
    angle2: np.ndarray
    thickness: np.ndarray
    shear: np.ndarray | None = None
    connectivity: np.ndarray | None = None  # node ids (N, 3)
    fibre1: np.ndarray | None = None
    fibre2: np.ndarray | None = None
    node_id: np.ndarray | None = None
    node_xyz: np.ndarray | None = None
    thickness0: list = field(default_factory=list)


# ============================================================================ conventions
def local_frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Abaqus default shell directions (e1, e2) for unit normals (N, 3)."""
    n = np.asarray(normal, dtype=float)
    ref = np.tile([1.0, 0.0, 0.0], (n.shape[0], 1))
    ref[np.abs(n[:, 0]) > _COS_01DEG] = [0.0, 0.0, 1.0]
    e1 = ref - (ref * n).sum(1)[:, None] * n
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(n, e1)


def fibre_angle_deg(direction: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Angle of in-plane directions (N, 3) from e1 about the normal, deg, in [-90, 90)."""
    e1, e2 = local_frame(normal)
    a = np.degrees(np.arctan2((direction * e2).sum(1), (direction * e1).sum(1)))
    return (a + 90.0) % 180.0 - 90.0


def triangle_normals(xyz: np.ndarray) -> np.ndarray:
    """Unit normals of triangles (N, 3, 3) by the right-hand rule."""
    n = np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0])
    return n / np.linalg.norm(n, axis=1)[:, None]


# ============================================================================ table
def element_table(model, vf0: float = 0.6, vf_max: float = VF_MAX, law: str = "compaction",
                  root: int = 0) -> ElementTable | None:
    """Gather the export data of all owned cells on ``root`` (None on the other ranks)."""
    lv = layers_of(model)
    st = cell_state(model)
    t, _ = thickness_vf_values(st.area_ratio, lv.thickness0[lv.cell_layer], vf0, vf_max, law)
    stack = gather_stack(model, {"f1": st.fibre[0], "f2": st.fibre[1], "t": t, "shear": st.shear_deg}, root=root)
    if stack is None:
        return None
    xyz = stack.points[stack.triangles]
    normal = triangle_normals(xyz)
    f1, f2 = stack.cell_data["f1"], stack.cell_data["f2"]
    return ElementTable(element_id=stack.cell_ids, ply=stack.cell_ply, ply_names=list(lv.names),
                        centroid=xyz.mean(axis=1), normal=normal, angle1=fibre_angle_deg(f1, normal),
                        angle2=fibre_angle_deg(f2, normal), thickness=stack.cell_data["t"],
                        shear=stack.cell_data["shear"], connectivity=stack.node_ids[stack.triangles], fibre1=f1,
                        fibre2=f2, node_id=stack.node_ids, node_xyz=stack.points,
                        thickness0=[float(v) for v in lv.thickness0])


# ============================================================================ CSV
def write_csv(table: ElementTable, path) -> Path:
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for i in range(table.element_id.size):
            k = int(table.ply[i])
            w.writerow([int(table.element_id[i]), k, table.ply_names[k]] +
                       [f"{v:.17g}" for v in (*table.centroid[i], *table.normal[i], table.angle1[i],
                                              table.angle2[i], table.thickness[i],
                                              table.shear[i] if table.shear is not None else float("nan"))])
    return path


def read_csv(path) -> ElementTable:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    col = lambda k, t=float: np.array([t(r[k]) for r in rows])  # noqa: E731
    ply = col("ply", int)
    names = {}
    for r in rows:
        names[int(r["ply"])] = r["ply_name"]
    return ElementTable(element_id=col("element_id", int), ply=ply,
                        ply_names=[names[k] for k in sorted(names)],
                        centroid=np.column_stack([col("x"), col("y"), col("z")]),
                        normal=np.column_stack([col("nx"), col("ny"), col("nz")]),
                        angle1=col("angle1_deg"), angle2=col("angle2_deg"), thickness=col("thickness_mm"),
                        shear=col("shear_deg"))


# ============================================================================ Abaqus
def _label(name: str) -> str:
    return ("PLY_" + safe_name(name)).upper()[:70]


def _lines(values, per_line=16):
    values = list(values)
    for i in range(0, len(values), per_line):
        yield ", ".join(str(v) for v in values[i:i + per_line])


def write_abaqus(table: ElementTable, path, materials: dict | None = None, section: str | None = "homogeneous",
                 integration_points: int = 5) -> Path:
    """Write the Abaqus include described in the module docstring."""
    if section not in ("homogeneous", "composite", None):
        raise ValueError("section must be 'homogeneous', 'composite' or None")
    path = Path(path)
    g = lambda v: f"{v:.17g}"  # noqa: E731
    out = ["** drape_fenicsx structural export: deformed mid-surface mesh of every ply (mm)",
           "** local frame: e1 = projection of global x on the element (global z if x is within 0.1 deg of",
           "** the normal), e2 = n x e1; orientation <PLY>_F<i>: local 1 axis = deformed fibre of family i",
           f"** plies (bottom to top): {', '.join(table.ply_names)}",
           "*NODE, NSET=DRAPE_ALL_NODES"]
    for i, xyz in zip(table.node_id, table.node_xyz):
        out.append(f"{int(i)}, {g(xyz[0])}, {g(xyz[1])}, {g(xyz[2])}")
    out.append("*ELEMENT, TYPE=S3")
    for e, c in zip(table.element_id, table.connectivity):
        out.append(f"{int(e)}, {int(c[0])}, {int(c[1])}, {int(c[2])}")
    out += ["*DISTRIBUTION TABLE, NAME=DRAPE_ORIENTATION_TABLE", "COORD3D, COORD3D",
            "*DISTRIBUTION TABLE, NAME=DRAPE_THICKNESS_TABLE", "LENGTH"]
    for k, name in enumerate(table.ply_names):
        lab = _label(name)
        sel = np.flatnonzero(table.ply == k)
        out.append(f"*ELSET, ELSET={lab}")
        out += list(_lines(int(e) for e in table.element_id[sel]))
        n = table.normal[sel]
        for fam, d in ((1, table.fibre1), (2, table.fibre2)):
            a = d[sel] / np.linalg.norm(d[sel], axis=1)[:, None]
            a = a - (a * n).sum(1)[:, None] * n  # in the element plane to round-off already
            a /= np.linalg.norm(a, axis=1)[:, None]
            b = np.cross(n, a)
            out.append(f"*DISTRIBUTION, NAME={lab}_F{fam}_DIST, LOCATION=ELEMENT, TABLE=DRAPE_ORIENTATION_TABLE")
            out.append(", 1., 0., 0., 0., 1., 0.")
            for e, ai, bi in zip(table.element_id[sel], a, b):
                out.append(f"{int(e)}, " + ", ".join(g(v) for v in (*ai, *bi)))
            out += [f"*ORIENTATION, NAME={lab}_F{fam}, SYSTEM=RECTANGULAR", f"{lab}_F{fam}_DIST", "3, 0."]
        t0 = table.thickness0[k] if table.thickness0 else float(np.median(table.thickness[sel]))
        out.append(f"*DISTRIBUTION, NAME={lab}_THICKNESS, LOCATION=ELEMENT, TABLE=DRAPE_THICKNESS_TABLE")
        out.append(f", {g(t0)}")
        for e, t in zip(table.element_id[sel], table.thickness[sel]):
            out.append(f"{int(e)}, {g(t)}")
        mat = (materials or {}).get(name, f"{lab}_MAT")
        if section == "homogeneous":
            out += [f"*SHELL SECTION, ELSET={lab}, MATERIAL={mat}, ORIENTATION={lab}_F1, "
                    f"SHELL THICKNESS={lab}_THICKNESS", f"{g(t0)}, {int(integration_points)}"]
        elif section == "composite":
            out += [f"*SHELL SECTION, ELSET={lab}, COMPOSITE, SHELL THICKNESS={lab}_THICKNESS",
                    f"{g(0.5 * t0)}, 3, {mat}, {lab}_F1, {lab}_FAMILY1",
                    f"{g(0.5 * t0)}, 3, {mat}, {lab}_F2, {lab}_FAMILY2"]
    path.write_text("\n".join(out) + "\n")
    return path


def _parse_keyword(line: str):
    parts = [p.strip() for p in line[1:].split(",")]
    params = {}
    for p in parts[1:]:
        if not p:
            continue
        k, _, v = p.partition("=")
        params[k.strip().upper()] = v.strip()
    return parts[0].upper(), params


def read_abaqus(path) -> ElementTable:
    """Read an include written by ``write_abaqus`` (nodes, S3 elements, per-ply element sets,
    orientation and thickness distributions) and recompute angles, normals and centroids."""
    nodes, elems, elsets, dists, oris, sections = {}, {}, {}, {}, {}, {}
    kw, params, target = None, {}, None
    for raw in Path(path).read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("**"):
            continue
        if line.startswith("*"):
            kw, params = _parse_keyword(line)
            if kw == "ELSET":
                target = elsets.setdefault(params["ELSET"], [])
            elif kw == "DISTRIBUTION":
                target = dists.setdefault(params["NAME"], {"default": None, "values": {}})
            elif kw == "ORIENTATION":
                target = oris.setdefault(params["NAME"], {})
            elif kw == "SHELL SECTION":
                target = sections.setdefault(params["ELSET"], {"params": params, "layers": []})
            if kw == "ELEMENT" and params.get("TYPE", "").upper() != "S3":
                raise ValueError(f"only S3 elements are read, got {params.get('TYPE')}")
            continue
        vals = [v.strip() for v in line.split(",")]
        if kw == "NODE":
            nodes[int(vals[0])] = [float(v) for v in vals[1:4]]
        elif kw == "ELEMENT":
            elems[int(vals[0])] = [int(v) for v in vals[1:4]]
        elif kw == "ELSET":
            target.extend(int(v) for v in vals if v)
        elif kw == "DISTRIBUTION":
            nums = [float(v) for v in vals[1:] if v]
            if vals[0] == "":
                target["default"] = nums
            else:
                target["values"][int(vals[0])] = nums
        elif kw == "ORIENTATION":
            if "distribution" not in target:
                target["distribution"] = vals[0]
        elif kw == "SHELL SECTION":
            target["layers"].append(vals)
    ply_sets = list(elsets)
    eid = np.array(sorted(elems), dtype=np.int64)
    ply = np.full(eid.size, -1, dtype=np.int64)
    pos = {e: i for i, e in enumerate(eid)}
    for k, name in enumerate(ply_sets):
        ply[[pos[e] for e in elsets[name]]] = k
    conn = np.array([elems[e] for e in eid], dtype=np.int64)
    xyz = np.array([[nodes[n] for n in c] for c in conn])
    normal = triangle_normals(xyz)
    angles = np.full((2, eid.size), np.nan)
    thickness = np.full(eid.size, np.nan)
    for k, name in enumerate(ply_sets):
        rows = np.flatnonzero(ply == k)
        ids = eid[rows]
        for fam in (1, 2):
            o = oris.get(f"{name}_F{fam}")
            if o is None:
                continue
            d = dists[o["distribution"]]
            a = np.array([d["values"].get(int(e), d["default"])[:3] for e in ids])
            angles[fam - 1, rows] = fibre_angle_deg(a, normal[rows])
        sec = sections.get(name)
        if sec is not None and "SHELL THICKNESS" in sec["params"]:
            d = dists[sec["params"]["SHELL THICKNESS"]]
            thickness[rows] = [d["values"].get(int(e), d["default"])[0] for e in ids]
    nid = np.array(sorted(nodes), dtype=np.int64)
    return ElementTable(element_id=eid, ply=ply, ply_names=ply_sets, centroid=xyz.mean(axis=1), normal=normal,
                        angle1=angles[0], angle2=angles[1], thickness=thickness, connectivity=conn,
                        node_id=nid, node_xyz=np.array([nodes[n] for n in nid]))


def export_structural(model, directory, basename: str = "structural", materials: dict | None = None,
                      section: str | None = "homogeneous", vf0: float = 0.6, vf_max: float = VF_MAX,
                      law: str = "compaction", formed: bool = True) -> dict:
    """Write ``<basename>.csv`` and ``<basename>.inp`` into ``directory`` (rank 0); collective.

    formed=True also writes the formed shape of every ply, ``ply_<name>.vtu`` (all output
    fields) and ``ply_<name>.stl`` (``vtu.write_formed``). Returns {"csv": path, "inp": path,
    "formed": {ply: {"vtu": path, "stl": path}}} on every rank.
    """
    from drape_fenicsx.postprocess.vtu import write_formed

    directory = Path(directory)
    lv = layers_of(model)
    table = element_table(model, vf0=vf0, vf_max=vf_max, law=law)
    paths = {"csv": directory / f"{basename}.csv", "inp": directory / f"{basename}.inp"}
    from drape_fenicsx.faults import on_rank0

    def write():
        directory.mkdir(parents=True, exist_ok=True)
        write_csv(table, paths["csv"])
        write_abaqus(table, paths["inp"], materials=materials, section=section)
    on_rank0(lv.comm, write)  # an I/O error on rank 0 is raised on every rank
    if formed:
        paths["formed"] = write_formed(model, directory, field_options={"vf0": vf0, "vf_max": vf_max, "law": law})
    return paths
