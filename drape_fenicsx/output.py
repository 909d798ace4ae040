"""Results folder: formed plies (VTU/PVD/STL), VTX series, CSV history, figures, JSON summary.

Layout of ``<directory>``:
  status.json          "running" while the run goes, then "complete" or "failed" (a run killed
                       by a signal stays "running": its pid and host are in the file)
  plies/ply_<name>.pvd per ply, a time series of VTU files on the formed geometry with every
                       output field (postprocess.series); ParaView, pyvista, meshio
  structural/          ply_<name>.vtu / .stl (the formed plies at the end), structural.csv and
                       the Abaqus include structural.inp (postprocess.export)
  fields_nodes.bp      VTX (ADIOS2) time series on the flat reference mesh: displacement,
                       contact_pressure_MPa, draw_in_mm (ParaView: ADIOS2VTXReader, then
                       "Warp By Vector" with displacement; Python: the adios2 package)
  fields_cells.bp      VTX time series of cell fields: shear_angle_deg
  history.csv          one row per converged increment (time, stroke, forces, Newton its)
  report.html / .md    the forming report with its figures (*.png) and report_summary.json
  shear_angle.png      shear angle of every ply, one panel each
  summary.json         written last, only when the run completed; wall_time_s covers the
                       increments only, wall_time_startup_s / _postprocess_s / _total_s the rest
  checkpoints/         restart data every [output] checkpoint_every increments
                       (drape_fenicsx/checkpoint.py); interrupted_<k>/ the field series of
                       an interrupted run, kept aside by ``drape run --resume``
A folder is complete only when status.json says so and summary.json exists; an
interrupted or failed run never leaves a summary.json behind. Every small file is written
to a temporary name and renamed (os.replace), so no file is ever half-written.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import shutil
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI


def versions() -> dict:
    import dolfinx
    import petsc4py

    from drape_fenicsx import __version__
    from drape_fenicsx._backend import BACKEND

    out = {"drape_fenicsx": __version__, "dolfinx": dolfinx.__version__, "petsc4py": petsc4py.__version__,
           "python": platform.python_version(), "backend": BACKEND}
    try:
        import gmsh

        out["gmsh"] = gmsh.__version__
    except Exception:  # noqa: BLE001
        pass
    return out


def git_commit() -> str | None:
    import subprocess

    try:
        here = Path(__file__).resolve().parent
        return subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5).stdout.strip() or None
    except Exception:  # noqa: BLE001
        return None


class ResultsWriter:
    """Writes one run's results; rank 0 owns the small files, all ranks the VTX ones."""

    def __init__(self, directory, comm: MPI.Comm, node_fields, cell_fields, write_vtx: bool = True,
                 resume: bool = False):
        self.dir = Path(directory)
        self.comm = comm
        self.rank = comm.rank
        if self.rank == 0:
            self.dir.mkdir(parents=True, exist_ok=True)
            (self.dir / "summary.json").unlink(missing_ok=True)  # first: nothing may look finished
            for stale in ("history.csv", "report.md", "report.html", "report_summary.json"):
                (self.dir / stale).unlink(missing_ok=True)
            for png in self.dir.glob("*.png"):  # the figures of an earlier run
                png.unlink(missing_ok=True)
            for tmp in self.dir.glob("*.tmp*"):  # leftovers of a killed run
                if tmp.is_file():
                    tmp.unlink(missing_ok=True)
            series = ("fields_nodes.bp", "fields_cells.bp", "plies")
            if resume:  # the series of the interrupted run (up to the kill) are kept aside
                k = 1
                while (self.dir / f"interrupted_{k}").exists():
                    k += 1
                keep = [n for n in series if (self.dir / n).exists()]
                if keep:
                    (self.dir / f"interrupted_{k}").mkdir()
                    for n in keep:
                        os.replace(self.dir / n, self.dir / f"interrupted_{k}" / n)
            else:  # a fresh run: checkpoints of an earlier run must not be resumed from
                shutil.rmtree(self.dir / "checkpoints", ignore_errors=True)
            for stale in series + ("structural", "figures", ".finishing"):
                shutil.rmtree(self.dir / stale, ignore_errors=True)
            self._status({"status": "running", "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
                          "resumed": bool(resume), "ranks": comm.size, "pid": os.getpid(),
                          "host": platform.node()})
        comm.barrier()
        self.rows: list[dict] = []
        self._vtx = []
        if write_vtx:
            from dolfinx.io import VTXWriter

            if node_fields:
                self._vtx.append(VTXWriter(comm, str(self.dir / "fields_nodes.bp"), node_fields, engine="BP4"))
            if cell_fields:
                self._vtx.append(VTXWriter(comm, str(self.dir / "fields_cells.bp"), cell_fields, engine="BP4"))

    def _status(self, data: dict):
        tmp = self.dir / "status.json.tmp"
        tmp.write_text(json.dumps(data, indent=2))
        os.replace(tmp, self.dir / "status.json")

    def write_fields(self, t: float):
        for w in self._vtx:
            w.write(t)

    def add_row(self, row: dict):
        self.rows.append(row)
        self.write_history()

    def set_rows(self, rows: list[dict]):
        """Rows restored from a checkpoint (resume): history.csv again matches the state."""
        self.rows = list(rows)
        if self.rows:
            self.write_history()

    def write_history(self):
        if self.rank == 0:  # rewritten each increment: always matches the converged steps
            path = self.dir / "history.csv"
            tmp = self.dir / "history.csv.tmp"
            names = list(dict.fromkeys(k for r in self.rows for k in r))  # a later row may add a column
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=names)
                w.writeheader()
                w.writerows(self.rows)
            os.replace(tmp, path)

    def staging(self) -> Path:
        """An empty folder (collective) for outputs that must appear whole (see ``publish``)."""
        stage = self.dir / ".finishing"
        if self.rank == 0:
            shutil.rmtree(stage, ignore_errors=True)
            stage.mkdir()
        self.comm.barrier()
        return stage

    def publish(self, stage: Path):
        """Move every entry of ``stage`` into the results folder (rename; collective)."""
        self.comm.barrier()
        if self.rank == 0:
            for entry in sorted(stage.iterdir()):
                target = self.dir / entry.name
                if target.is_dir() and not target.is_symlink():
                    shutil.rmtree(target)
                os.replace(entry, target)
            stage.rmdir()
        self.comm.barrier()

    def close(self):
        for w in self._vtx:
            w.close()
        self._vtx = []

    def finish(self, summary: dict):
        self.close()
        if self.rank == 0:
            tmp = self.dir / "summary.json.tmp"
            tmp.write_text(json.dumps(summary, indent=2, default=_json_default))
            os.replace(tmp, self.dir / "summary.json")
            self._status({"status": "complete", "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        self.comm.barrier()

    def fail(self, message: str, last_time: float, collective: bool = True, **extra):
        """Mark the folder failed. collective=False: only rank 0 writes, no barrier (an
        exception raised on some ranks only must not leave the others waiting here)."""
        if collective:
            self.close()
        if self.rank == 0:
            self._status({"status": "failed", "message": message, "last_converged_time_s": last_time,
                          "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})
        if collective:
            self.comm.barrier()


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def process_start_time() -> float:
    """Wall-clock time (epoch s) at which this process started (Linux /proc; else this module's import)."""
    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        boot = next(float(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                    if line.startswith("btime"))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return _IMPORTED


_IMPORTED = time.time()


def wall_time_breakdown(stepping_start: float, post_start: float) -> dict:
    """The wall-time keys of summary.json (s; ``time.perf_counter`` marks of this process).

    wall_time_s, already in the summary, covers the increments only (with the runs a
    ``--resume`` continued); this adds start-up (process start to the first increment:
    imports, mesh, form compilation), post-processing (figures, report, export) and the total.
    """
    now = time.perf_counter()
    total = time.time() - process_start_time()
    startup = total - (now - stepping_start)
    return {"wall_time_startup_s": startup, "wall_time_postprocess_s": now - post_start,
            "wall_time_total_s": total,
            "wall_time_note": "wall_time_s = the increments only (with the runs a --resume continued); "
                              "start-up (process start to the first increment: imports, mesh, form compilation) "
                              "and post-processing (figures, report, export) are wall_time_startup_s and "
                              "wall_time_postprocess_s; wall_time_total_s = this process from its start"}
