"""Checkpoint and restart of a forming run (``[output] checkpoint_every``, ``drape run --resume``).

A checkpoint holds everything the next increment needs, so a resumed run repeats exactly the
arithmetic of an uninterrupted one. Every object with state says what it is: the model
(displacement, start-of-increment and accepted state, predictor velocity, clock, active
layers), each of its terms (tool travels and friction histories, bending curvatures, ply-ply
friction history and slip, process add-ons), the solver (Newton totals), the increment
control and the simulation (history rows, stages) give ``state()`` and take it back with
``restore(state)`` (``drape_fenicsx.terms.State``: nodal arrays with their function space, and
JSON-able scalars). This module only stores and maps them; a new state variable is written by
adding it to its owner's ``state()``.

Format (own, no extra dependency): ``<results>/checkpoints/inc_<n>/``

    rank<r>.npz     owned nodes of rank r, one array ``<owner>/<name>`` per nodal quantity and
                    ``<owner>/<name>@keys`` = input (mesh-file) index of each node; independent
                    of the partition, so a run may be resumed on another number of ranks
    manifest.json   scalars per owner + list of rank files; written last, atomically
                    (rename): a checkpoint exists only when its manifest does

Only the two newest complete checkpoints are kept; a resume takes the newest one that is
intact (``verify``: every rank file's CRCs), so a checkpoint truncated by a full disk or a
crash falls back to the previous one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from drape_fenicsx.jsonio import numpy_default
from drape_fenicsx.terms.base import State

FORMAT = 2
KEEP = 2


def case_digest(case) -> str:
    """SHA-256 of the validated case without its [output] and [solver] tables: a run may be resumed
    with other outputs or solver settings (e.g. a smaller min_increment_s after a divergence)."""
    data = case.model_dump()
    data.pop("output", None)
    data.pop("solver", None)
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def node_keys(V) -> np.ndarray:
    """Input (mesh-file) index of every local node (owned + ghost) of a P1 space ``V``."""
    mesh = V.mesh
    n_local = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
    igi = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    keys = np.full(n_local, -1, dtype=np.int64)
    keys[np.asarray(V.dofmap.list).ravel()] = igi[np.asarray(mesh.geometry.dofmap).ravel()]
    if (keys < 0).any():
        raise RuntimeError("checkpoint: a node of the function space is in no cell")
    return keys


def checkpoint_dir(results_dir) -> Path:
    return Path(results_dir) / "checkpoints"


def verify(d: Path) -> str | None:
    """Why checkpoint ``d`` cannot be read (None: complete and intact): a manifest that parses,
    and every rank file a zip archive whose CRCs match (a truncated or corrupt file fails)."""
    import zipfile

    man = d / "manifest.json"
    if not man.is_file():
        return "no manifest (not complete)"
    try:
        meta = json.loads(man.read_text(encoding="utf-8"))
        files = list(meta["rank_files"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"unreadable manifest ({err})"
    for f in files:
        try:
            with zipfile.ZipFile(d / f) as z:
                bad = z.testzip()
            if bad is not None:
                return f"{f}: corrupt entry {bad}"
        except (OSError, zipfile.BadZipFile, EOFError, ValueError) as err:
            return f"{f}: {err}"
    return None


def latest(results_dir, report=None) -> Path | None:
    """Newest complete and intact checkpoint, or None. A corrupt or truncated newer one is
    skipped (``report(message)`` is told which and why) and the previous one is used."""
    root = checkpoint_dir(results_dir)
    if not root.is_dir():
        return None
    for d in sorted(root.glob("inc_*"), reverse=True):
        if not (d / "manifest.json").is_file():
            continue
        why = verify(d)
        if why is None:
            return d
        if report is not None:
            report(f"checkpoint {d} skipped: {why}; trying the previous one")
    return None


def check_case(directory, digest: str | None, case_file=None):
    """CaseError if checkpoint ``directory`` was written by another case or format (before any
    file of the results folder is moved)."""
    from drape_fenicsx.errors import CaseError

    d = Path(directory)
    meta = json.loads((d / "manifest.json").read_text(encoding="utf-8"))
    if meta.get("format") != FORMAT:
        raise CaseError(case_file, "--resume", f"checkpoint {d} has format {meta.get('format')}",
                        f"format {FORMAT} (written by this version)")
    if digest is not None and meta.get("case_digest") not in (None, digest):
        raise CaseError(case_file, "--resume", f"the case changed since checkpoint {d} was written",
                        "the same case as the interrupted run (only [output] and [solver] may change)")
    return meta


# ---------------------------------------------------------------------------- who holds state
def owners(sim):
    """(key, object) of everything with ``state()`` / ``restore(state)`` in a run, in restore order."""
    m = sim.model
    yield "model", m
    for term in m.terms:
        yield f"term.{term.name}", term
    yield "solver", sim.solver
    yield "control", sim.control
    yield "simulation", sim


def write(sim, results_dir, wall_time_s: float, digest: str | None = None) -> Path:
    """Write a checkpoint of the current (accepted) state (collective; an I/O error on any rank
    is raised on every rank, and the half-written checkpoint has no manifest)."""
    from drape_fenicsx.faults import on_every_rank, on_rank0

    comm = sim.comm
    root = checkpoint_dir(results_dir)
    d = root / f"inc_{sim.increments:06d}"

    def prepare():
        shutil.rmtree(d, ignore_errors=True)  # a half-written one of an earlier attempt
        d.mkdir(parents=True, exist_ok=True)
    on_rank0(comm, prepare)
    arrays, scalars, unset = {}, {}, []
    keys_cache = {}
    for owner, obj in owners(sim):
        st = obj.state()
        scalars[owner] = st.scalars
        for name, (space, values) in st.nodal.items():
            if values is None:  # not set yet (e.g. no velocity before the first increment)
                unset.append(f"{owner}/{name}")
                continue
            sid = id(space)
            if sid not in keys_cache:
                keys_cache[sid] = (node_keys(space), space.dofmap.index_map.size_local)
            keys, n_owned = keys_cache[sid]
            arrays[f"{owner}/{name}"] = np.ascontiguousarray(np.asarray(values)[:n_owned])
            arrays[f"{owner}/{name}@keys"] = keys[:n_owned]
    fname = f"rank{comm.rank:04d}.npz"

    def write_rank_file():
        tmp = d / (fname + ".tmp.npz")
        np.savez(tmp, **arrays)
        with open(tmp, "rb") as f:  # on disk before the manifest says the checkpoint exists
            os.fsync(f.fileno())
        os.replace(tmp, d / fname)
    on_every_rank(comm, write_rank_file)

    def write_manifest():
        meta = {"format": FORMAT, "ranks": comm.size, "rank_files": [f"rank{r:04d}.npz" for r in range(comm.size)],
                "case_digest": digest, "wall_time_s": wall_time_s, "state": scalars, "unset": unset}
        tmp = d / "manifest.json.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=1, default=numpy_default)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, d / "manifest.json")
        complete = sorted(p for p in root.glob("inc_*") if (p / "manifest.json").is_file())
        for old in complete[:-KEEP]:
            shutil.rmtree(old, ignore_errors=True)
    on_rank0(comm, write_manifest)
    return d


def read(sim, directory, digest: str | None = None, case_file=None) -> dict:
    """Restore the state of ``sim`` from a checkpoint directory (collective); returns the manifest."""
    from drape_fenicsx.errors import CaseError

    d = Path(directory)
    meta = check_case(d, digest, case_file)
    files = [np.load(d / f) for f in meta["rank_files"]]
    unset = set(meta.get("unset", ()))
    restored = []
    for owner, obj in owners(sim):
        live = obj.state()  # names and spaces of the quantities to read
        if owner not in meta["state"]:
            raise CaseError(case_file, "--resume", f"checkpoint {d} holds no state of {owner!r}",
                            "a checkpoint of the same case")
        st = State(scalars=meta["state"][owner])
        for name, (space, _) in live.nodal.items():
            key = f"{owner}/{name}"
            if key in unset:
                st.nodal[name] = (space, None)
                continue
            if f"{key}@keys" not in files[0].files:
                raise CaseError(case_file, "--resume", f"checkpoint {d} holds no {key!r}",
                                "a checkpoint of the same case")
            st.nodal[name] = (space, _local_values(files, key, space, d, case_file))
        restored.append((obj, st))
    for f in files:
        f.close()
    for obj, st in restored:
        obj.restore(st)
    return meta


def _local_values(files, key, space, d, case_file):
    """The values of nodal quantity ``key`` at this rank's local nodes (owned and ghosts)."""
    from drape_fenicsx.errors import CaseError

    keys = np.concatenate([f[f"{key}@keys"] for f in files])
    vals = np.concatenate([f[key] for f in files])
    order = np.argsort(keys, kind="stable")
    keys, vals = keys[order], vals[order]
    mine = node_keys(space)
    pos = np.clip(np.searchsorted(keys, mine), 0, max(keys.size - 1, 0))
    if keys.size == 0 or not np.array_equal(keys[pos], mine):
        raise CaseError(case_file, "--resume", f"checkpoint {d} does not match this mesh ({key})",
                        "a checkpoint of the same case and mesh")
    return vals[pos]
