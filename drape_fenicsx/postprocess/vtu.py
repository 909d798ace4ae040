"""The formed plies as files any VTK tool opens: VTU (+ a PVD time index) and STL.

* ``ply_<name>.vtu``: one ply on its *formed* geometry (nodes at x + u, mm) with every
  output field (``FIELDS``) as cell data (per triangle) and point data (per node). Opens in
  ParaView, ``pyvista.read`` and ``meshio.read`` without further packages (zlib-compressed
  binary XML, written by meshio).
* ``ply_<name>.pvd``: the time series of one ply, a ParaView collection listing one VTU per
  written state with its time (s); ParaView shows it as one object with a time slider,
  ``pyvista.get_reader(...).set_active_time_value(t)`` reads any state.
* ``ply_<name>.stl``: the formed mid-surface of the ply (binary STL, mm), for CAD and
  for comparisons with a scanned part.

Node and cell order is partition-independent (``gather``), so the files of a 1-rank and an
N-rank run of the same case list the same nodes and triangles in the same order.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from drape_fenicsx.postprocess.gather import PlyMesh, cell_values, gather_stack, node_values

# (name in the files, unit / meaning); cell fields are per triangle, point fields per node
CELL_FIELDS = {
    "shear_angle_deg": "shear angle (deg)",
    "fibre1_direction": "deformed unit direction of fibre family 1",
    "fibre2_direction": "deformed unit direction of fibre family 2",
    "transverse_strain1": "transverse Green-Lagrange strain of family 1",
    "transverse_strain2": "transverse Green-Lagrange strain of family 2",
    "transverse_flag": "+1 gap, -1 compression, 0 sound (either family)",
    "thickness_mm": "thickness estimate (mm)",
    "fibre_volume_fraction": "fibre volume fraction",
    "area_ratio": "deformed / reference area",
    "wrinkling_K_element_per_mm": "element curvature mismatch |K_ply - K_tool| (1/mm)",
}
POINT_FIELDS = {
    "displacement_mm": "displacement from the flat reference (mm)",
    "draw_in_mm": "plan-view draw-in of the outline nodes (mm, 0 inside)",
    "slip_accumulated_mm": "accumulated inter-ply slip (mm)",
    "slip_net_mm": "net inter-ply slip (mm)",
    "slip_defined": "1 where the node has a ply below it",
    "ply_contact_state": "-1 pressure, +1 tension, 0 none",
    "ply_contact_pressure_MPa": "ply-ply contact pressure (MPa)",
    "tool_contact_pressure_MPa": "tool contact pressure (MPa)",
    "curvature_K_ply_per_mm": "modified mean curvature of the ply (1/mm)",
    "curvature_K_tool_per_mm": "modified mean curvature of the tool under it (1/mm)",
}


def field_arrays(model, *, field_options=None, wrinkling_options=None, corner_angle_deg: float = 20.0):
    """(cell fields, point fields) of ``FIELDS`` as local arrays at the current state (collective)."""
    from drape_fenicsx.postprocess.draw_in import measure_draw_in
    from drape_fenicsx.postprocess.fields import all_fields
    from drape_fenicsx.postprocess.wrinkling import evaluate_wrinkling

    f = dict(all_fields(model, **(field_options or {})))
    w = evaluate_wrinkling(model, **(wrinkling_options or {}))
    f.update({"wrinkling_K_element_per_mm": w.K_cell, "curvature_K_ply_per_mm": w.K_ply,
              "curvature_K_tool_per_mm": w.K_tool})
    _, f["draw_in_mm"] = measure_draw_in(model, corner_angle_deg)
    f["displacement_mm"] = model.ply.u
    model.update_output_fields()
    f["tool_contact_pressure_MPa"] = model.contact_pressure
    return ({n: cell_values(f[n]) for n in CELL_FIELDS}, {n: node_values(model, f[n]) for n in POINT_FIELDS})


def gather_formed(model, **options):
    """The formed stack with every output field on rank 0 (collective; None elsewhere)."""
    cells, nodes = field_arrays(model, **options)
    return gather_stack(model, cells, nodes)


def _atomic(path: Path, write):
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")  # keeps the suffix meshio dispatches on
    write(tmp)
    os.replace(tmp, path)


def write_vtu(ply: PlyMesh, path) -> Path:
    import meshio

    path = Path(path)
    mesh = meshio.Mesh(ply.points, [("triangle", ply.triangles)],
                       point_data={**ply.point_data, "node_id": ply.node_ids},
                       cell_data={**{k: [v] for k, v in ply.cell_data.items()}, "element_id": [ply.cell_ids]})
    _atomic(path, lambda p: meshio.write(p, mesh, file_format="vtu"))
    return path


def write_stl(ply: PlyMesh, path) -> Path:
    import meshio

    path = Path(path)
    mesh = meshio.Mesh(ply.points, [("triangle", ply.triangles)])
    _atomic(path, lambda p: meshio.write(p, mesh, file_format="stl", binary=True))
    return path


def write_pvd(path, entries) -> Path:
    """A ParaView collection: entries = [(time s, file name relative to the .pvd)]."""
    path = Path(path)
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "  <Collection>"]
    lines += [f'    <DataSet timestep="{t!r}" part="0" file={quoteattr(str(f))}/>' for t, f in entries]
    lines += ["  </Collection>", "</VTKFile>", ""]
    _atomic(path, lambda p: p.write_text("\n".join(lines)))
    return path


def write_formed(model, directory, stack=None, **options) -> dict:
    """``ply_<name>.vtu`` and ``ply_<name>.stl`` of every formed ply in ``directory`` (collective).

    ``stack``: the result of ``gather_formed`` if the caller has it already (rank 0).
    Returns {ply name: {"vtu": path, "stl": path}} on every rank.
    """
    from drape_fenicsx.postprocess.layers import layers_of

    lv = layers_of(model)
    directory = Path(directory)
    if stack is None:
        stack = gather_formed(model, **options)
    paths = {n: {"vtu": directory / f"ply_{fn}.vtu", "stl": directory / f"ply_{fn}.stl"}
             for n, fn in zip(lv.names, lv.file_names)}
    from drape_fenicsx.faults import on_rank0

    def write():
        directory.mkdir(parents=True, exist_ok=True)
        for ply in stack.plies():
            write_vtu(ply, paths[ply.name]["vtu"])
            write_stl(ply, paths[ply.name]["stl"])
    on_rank0(lv.comm, write)  # an I/O error on rank 0 is raised on every rank
    return paths


def read_ply(path):
    """A written ply VTU as (points, triangles, point_data, cell_data) (meshio)."""
    import meshio

    m = meshio.read(path)
    tri = m.get_cells_type("triangle")
    return (np.asarray(m.points), np.asarray(tri), {k: np.asarray(v) for k, v in m.point_data.items()},
            {k: np.asarray(v[0]) for k, v in m.cell_data.items()})
