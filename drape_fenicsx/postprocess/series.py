"""Per-ply time series of the formed plies: one VTU per ply and written state, a PVD index.

Layout of ``directory`` (the run's ``plies/``)::

    ply_<name>.pvd             ParaView collection: time (s) -> ply_<name>/<step>.vtu
    ply_<name>/00000.vtu ...   the ply on its formed geometry with every field of
                               ``vtu.CELL_FIELDS`` / ``vtu.POINT_FIELDS``

Open a ``.pvd`` in ParaView (time slider) or with ``pyvista.get_reader``; each VTU alone
opens with ``pyvista.read`` / ``meshio.read``. Nothing else is needed: the geometry is
already the formed one (no "Warp By Vector"). The PVD index is rewritten (atomically) after
every state, so a run that stops early leaves a valid series of the states it reached.

The fields are those of ``vtu.field_arrays`` (options ``field_options``,
``wrinkling_options``, ``corner_angle_deg``); rank 0 gathers and writes.
"""

from __future__ import annotations

from pathlib import Path

from drape_fenicsx.faults import on_rank0
from drape_fenicsx.postprocess.layers import cache, layers_of
from drape_fenicsx.postprocess.vtu import gather_formed, write_pvd, write_vtu


class PlyFieldWriter:
    """Per-ply VTU/PVD time series of one model (see the module docstring). Collective."""

    def __init__(self, model, directory, field_options=None, wrinkling_options=None, corner_angle_deg: float = 20.0):
        self.model = model
        self.dir = Path(directory)
        self.options = {"field_options": field_options, "wrinkling_options": wrinkling_options,
                        "corner_angle_deg": corner_angle_deg}
        lv = layers_of(model)
        self.lv = lv
        self.paths = [self.dir / f"ply_{fn}.pvd" for fn in lv.file_names]
        self.entries = [[] for _ in lv.names]
        def make():
            for fn in lv.file_names:
                (self.dir / f"ply_{fn}").mkdir(parents=True, exist_ok=True)
        on_rank0(lv.comm, make)  # an I/O error on rank 0 is raised on every rank

    def write(self, t: float):
        stack = gather_formed(self.model, **self.options)

        def write():
            for k, ply in enumerate(stack.plies()):
                name = f"ply_{ply.file_name}/{len(self.entries[k]):05d}.vtu"
                write_vtu(ply, self.dir / name)
                self.entries[k].append((float(t), name))
                write_pvd(self.paths[k], self.entries[k])
        on_rank0(self.lv.comm, write)  # (the stack is gathered on rank 0)

    def close(self):
        pass  # every file is complete after each write


def write_ply_fields(model, directory, t: float, **options) -> list[Path]:
    """Append the state at time t to the per-ply series in ``directory`` (collective).

    The writer is created at the first call for a directory and kept with the model;
    ``close_ply_fields(model)`` forgets it at the end of a run. Returns the ``.pvd`` paths.
    """
    c = cache(model).setdefault("series", {})
    key = str(Path(directory).resolve())
    if key not in c:
        c[key] = PlyFieldWriter(model, directory, **options)
    c[key].write(t)
    return list(c[key].paths)


def close_ply_fields(model):
    """End every per-ply series of the model (collective)."""
    c = cache(model).get("series", {})
    for w in c.values():
        w.close()
    c.clear()
