"""Results folder: formed plies (VTU/PVD/STL), VTX series, CSV history, figures, JSON summary.

Layout of ``<directory>``:
  status.json          "running" while the run goes, then "complete", "failed" (with the
                       message) or "interrupted" (SIGINT / SIGTERM: stopped at an increment
                       boundary with a checkpoint); a run killed with SIGKILL stays "running"
  run.lock             pid and host of the run that owns the folder, while it runs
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
import sys
import time
from pathlib import Path

from mpi4py import MPI

from drape_fenicsx import jsonio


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


LOCK = "run.lock"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True  # (exists, owned by someone else; or unreadable: assume alive)
    try:  # a zombie (killed, not yet reaped by its parent) holds nothing any more
        return Path(f"/proc/{int(pid)}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def acquire_lock(directory: Path, run_id: str) -> str | None:
    """Make ``directory/run.lock`` this run's (pid, host, start, run id); returns a message when
    a stale lock (its process gone) was taken over. ``FolderLocked`` if another live run holds it.

    The lock is created with O_EXCL; a lock of this host whose pid no longer exists, or an
    unreadable (half-written) one, is stale. A lock of another host cannot be checked: it is
    refused with the command that removes it."""
    from drape_fenicsx.faults import FolderLocked

    path = directory / LOCK
    me = {"pid": os.getpid(), "host": platform.node(), "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
          "run_id": run_id}
    note = None
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                other = json.loads(path.read_text(encoding="utf-8"))
                pid, host = int(other["pid"]), str(other["host"])
            except (OSError, ValueError, KeyError, TypeError):
                other, pid, host = None, None, None
            if other is not None and host != platform.node():
                raise FolderLocked(f"{directory} is used by run pid {pid} on host {host} (since "
                                   f"{other.get('started')}); if that run is gone, delete {path}") from None
            if other is not None and _pid_alive(pid):
                raise FolderLocked(f"{directory} is used by a running process: pid {pid} on this host "
                                   f"(since {other.get('started')}); wait for it, stop it, or give "
                                   "another --output") from None
            note = (f"taking over the stale lock of {directory} (pid {pid} on {host} is gone)" if other is not None
                    else f"taking over the unreadable lock file {path}")
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(me, f)
        return note
    raise FolderLocked(f"could not take the lock {path} (another run keeps creating it)")


def release_lock(directory: Path, run_id: str):
    """Remove ``run.lock`` if it is this run's (never raises)."""
    path = Path(directory) / LOCK
    try:
        if json.loads(path.read_text(encoding="utf-8")).get("run_id") == run_id:
            path.unlink()
    except (OSError, ValueError, AttributeError):
        pass


class ResultsWriter:
    """Writes one run's results; rank 0 owns the small files, all ranks the VTX ones.

    Every rank-0-only section runs through ``faults.on_rank0``: an I/O error there (read-only
    folder, full disk) is raised on every rank, so no rank waits for one that stopped. The
    folder is locked (``run.lock``: pid, host) from construction to ``finish`` / ``fail`` /
    ``interrupted``.
    """

    def __init__(self, directory, comm: MPI.Comm, node_fields, cell_fields, write_vtx: bool = True,
                 resume: bool = False, before_moving=None):
        import uuid

        from drape_fenicsx import faults

        self.dir = Path(directory)
        self.comm = comm
        self.rank = comm.rank
        self.run_id = comm.bcast(uuid.uuid4().hex if comm.rank == 0 else None, root=0)
        self._locked = False
        note = faults.on_rank0(comm, self._prepare, resume, before_moving)
        self._locked = True
        faults.current.update(dir=self.dir, run_id=self.run_id)
        if note and self.rank == 0:
            print(f"drape: {note}", file=sys.stderr, flush=True)
        self.rows: list[dict] = []
        self._vtx = []
        self.bytes_per_output = 0
        if write_vtx:
            from dolfinx.io import VTXWriter

            if node_fields:
                self._vtx.append(VTXWriter(comm, str(self.dir / "fields_nodes.bp"), node_fields, engine="BP4"))
            if cell_fields:
                self._vtx.append(VTXWriter(comm, str(self.dir / "fields_cells.bp"), cell_fields, engine="BP4"))
            n = sum(f.function_space.dofmap.index_map.size_global * f.function_space.dofmap.index_map_bs
                    for f in (*node_fields, *cell_fields))
            self.bytes_per_output = 8 * n

    def _prepare(self, resume, before_moving):
        """Rank 0: create and lock the folder, clear the outputs of an earlier run (a resume
        first checks the case against the checkpoint, ``before_moving``, then keeps the field
        series of the interrupted run aside)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        note = acquire_lock(self.dir, self.run_id)
        try:
            if resume and before_moving is not None:
                before_moving()  # e.g. the case digest of the checkpoint: refused before any file moves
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
                          "resumed": bool(resume), "ranks": self.comm.size, "pid": os.getpid(),
                          "host": platform.node()})
        except BaseException:
            release_lock(self.dir, self.run_id)
            raise
        return note

    def _status(self, data: dict):
        data = {**data, "run_id": self.run_id}
        tmp = self.dir / "status.json.tmp"
        tmp.write_text(json.dumps(data, indent=2), encoding="utf-8")
        os.replace(tmp, self.dir / "status.json")

    def check_space(self, extra_bytes: int = 0):
        """OSError(ENOSPC) on every rank before an output the disk cannot take (collective)."""
        from drape_fenicsx.faults import check_free_space

        check_free_space(self.dir, 16 * 2**20 + 4 * (self.bytes_per_output + extra_bytes), self.comm)

    def write_fields(self, t: float):
        if self._vtx:
            self.check_space()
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
        """history.csv rewritten (rank 0, collective): always matches the converged steps."""
        from drape_fenicsx.faults import on_rank0

        def write():
            path = self.dir / "history.csv"
            tmp = self.dir / "history.csv.tmp"
            names = list(dict.fromkeys(k for r in self.rows for k in r))  # a later row may add a column
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                w = csv.DictWriter(f, fieldnames=names)
                w.writeheader()
                w.writerows(self.rows)
            os.replace(tmp, path)
        on_rank0(self.comm, write)

    def staging(self) -> Path:
        """An empty folder (collective) for outputs that must appear whole (see ``publish``)."""
        from drape_fenicsx.faults import on_rank0

        stage = self.dir / ".finishing"

        def make():
            shutil.rmtree(stage, ignore_errors=True)
            stage.mkdir()
        on_rank0(self.comm, make)
        return stage

    def publish(self, stage: Path):
        """Move every entry of ``stage`` into the results folder (rename; collective)."""
        from drape_fenicsx.faults import on_rank0

        self.comm.barrier()

        def move():
            for entry in sorted(stage.iterdir()):
                target = self.dir / entry.name
                if target.is_dir() and not target.is_symlink():
                    shutil.rmtree(target)
                os.replace(entry, target)
            stage.rmdir()
        on_rank0(self.comm, move)

    def close(self):
        for w in self._vtx:
            w.close()
        self._vtx = []

    def release(self):
        """Give the folder's lock back (rank 0; never raises)."""
        if self.rank == 0 and self._locked:
            release_lock(self.dir, self.run_id)
        self._locked = False

    def finish(self, summary: dict):
        from drape_fenicsx.faults import on_rank0

        self.close()

        def write():
            tmp = self.dir / "summary.json.tmp"
            tmp.write_text(jsonio.dumps(summary, indent=2), encoding="utf-8")
            os.replace(tmp, self.dir / "summary.json")
            self._status({"status": "complete", "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
        on_rank0(self.comm, write)
        self.release()

    def interrupted(self, signum: int, last_time: float, checkpoint, **extra):
        """Mark the folder interrupted (a checkpoint was written; collective)."""
        import signal as _signal

        from drape_fenicsx.faults import on_rank0

        self.close()
        name = _signal.Signals(signum).name
        on_rank0(self.comm, self._status, {
            "status": "interrupted", "signal": name, "last_converged_time_s": last_time,
            "checkpoint": None if checkpoint is None else str(checkpoint),
            "message": f"stopped by {name} at an increment boundary; continue with drape run CASE --resume",
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})
        self.release()

    def fail(self, message: str, last_time: float, collective: bool = True, **extra):
        """Mark the folder failed. collective=False: only rank 0 writes, no barrier (an
        exception raised on some ranks only must not leave the others waiting here). Never
        raises an I/O error of its own (the disk may be what failed)."""
        if collective:
            try:
                self.close()
            except Exception:  # noqa: BLE001
                self._vtx = []
        if self.rank == 0:
            try:
                self._status({"status": "failed", "message": message, "last_converged_time_s": last_time,
                              "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra})
            except OSError:
                pass
        self.release()
        if collective:
            self.comm.barrier()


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
