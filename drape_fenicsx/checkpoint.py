"""Checkpoint and restart of a forming run (``[output] checkpoint_every``, ``drape run --resume``).

A checkpoint holds everything the next increment needs, so a resumed run repeats exactly the
arithmetic of an uninterrupted one:

* nodal state of the blank: displacement u, u_prev (start of the last increment), the last
  accepted state and the predictor velocity; the friction history of every return-mapping
  tool; the ply-ply contact friction history t_hist and accumulated slip; the bending
  curvatures (accepted, previous, current) of history / rate bending laws;
  plus any ``(name, fem.Function)`` a model lists in ``model.checkpoint_functions``;
* scalars: time, increment length, the state of process add-ons (``checkpoint_state()``), every tool's travel / previous / accepted travel /
  velocity / target force (force control), the increment control (dt, cut-back counters),
  Newton totals, the history rows, the active layers of sequential forming, and the wall
  time spent so far.

Format (own, no extra dependency): ``<results>/checkpoints/inc_<n>/``

    rank<r>.npz     owned nodes of rank r: ``keys`` = input (mesh-file) index of each node,
                    one array per nodal quantity; independent of the partition, so a run
                    may be resumed on another number of ranks
    manifest.json   scalars + list of rank files; written last, atomically (rename):
                    a checkpoint exists only when its manifest does

Only the two newest complete checkpoints are kept.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from drape_fenicsx.output import _json_default

FORMAT = 1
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


def latest(results_dir) -> Path | None:
    """Newest complete checkpoint (one with a manifest and all its rank files), or None."""
    root = checkpoint_dir(results_dir)
    if not root.is_dir():
        return None
    for d in sorted(root.glob("inc_*"), reverse=True):
        man = d / "manifest.json"
        if not man.is_file():
            continue
        try:
            meta = json.loads(man.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if all((d / f).is_file() for f in meta.get("rank_files", [])):
            return d
    return None


# ---------------------------------------------------------------------------- state of a model
def _nodal_items(sim, reading=False):
    """[(name, space, getter, setter)] of every nodal quantity; arrays are (n_local, bs)."""
    m = sim.model
    ply = m.ply
    V = ply.V
    items = []

    def fn_item(name, f):
        bs = f.function_space.dofmap.index_map_bs

        def get():
            return f.x.array.reshape(-1, bs)

        def put(a):
            f.x.array[:] = a.ravel()
        items.append((name, f.function_space, get, put))

    fn_item("u", ply.u)
    fn_item("u_prev", ply.u_prev)

    def get_acc():
        a = m._u_accepted if m._u_accepted is not None else ply.u.x.array
        return a.reshape(-1, 3)

    def put_acc(a):
        m._u_accepted = a.ravel().copy()
    items.append(("u_accepted", V, get_acc, put_acc))
    if m._velocity is not None or reading:  # (no velocity before the first increment)
        def put_vel(a):
            m._velocity = a.ravel().copy()
        items.append(("velocity", V, lambda: m._velocity.reshape(-1, 3), put_vel))
    for tt in m.tool_terms:
        if getattr(tt, "friction_history", None) is not None:
            fn_item(f"friction_history.{tt.tool.name}", tt.friction_history)
    b = m.bending
    if b is not None:
        bs = 3

        def acc_get():
            return b._kappa_accepted.reshape(-1, bs)

        def acc_put(a):
            b._kappa_accepted = a.reshape(-1, bs).copy()

        def prev_get():
            return b.kappa_prev.reshape(-1, bs)

        def prev_put(a):
            b.kappa_prev = a.reshape(-1, bs).copy()
        items.append(("bending.kappa_accepted", b.T, acc_get, acc_put))
        items.append(("bending.kappa_prev", b.T, prev_get, prev_put))
        fn_item("bending.kappa", b.kappa)
        fn_item("bending.mu", b.mu)
    pc = m.ply_contact
    if pc is not None:
        if pc.t_hist is not None:
            fn_item("ply_contact.t_hist", pc.t_hist)

        def slip_get():
            full = np.zeros(pc.n_local)
            full[: pc.n_owned] = pc.slip_accumulated
            return full.reshape(-1, 1)

        def slip_put(a):
            pc.slip_accumulated = a.ravel()[: pc.n_owned].copy()
        items.append(("ply_contact.slip_accumulated", V, slip_get, slip_put))
    for name, f in getattr(m, "checkpoint_functions", ()):  # process features of other modules
        fn_item(f"extra.{name}", f)
    return items


def _scalars(sim) -> dict:
    m, c, s = sim.model, sim.control, sim.solver
    tools = {}
    for tt in m.tool_terms:
        tools[tt.tool.name] = {"s": float(tt.s.value), "s_prev": float(tt.s_prev.value),
                               "s_accepted": float(tt.s_accepted), "velocity": float(tt.velocity),
                               "target_force": float(tt.target_force)}
    out = {
        "time": float(m.time), "t_new": float(getattr(m, "t_new", m.time)), "dt_constant": float(m.dt.value),
        "tools": tools,
        "pressure": None if m.pressure is None else float(m.pressure.value),
        "bending_dt": None if m.bending is None else float(m.bending.dt),
        "control": {"dt": c.dt, "cutbacks": c.cutbacks, "total_cutbacks": c.total_cutbacks, "steady": c.steady},
        "solver": {"total_iterations": s.total_iterations, "timings": dict(s.timings),
                   "relaxed_increments": s.relaxed_increments},
        "increments": sim.increments,
        "history": sim.history,
        "active_layers": sorted(int(k) for k in sim._active),
        "ply_active_layers": (sorted(int(k) for k in m.ply.active_layers)
                              if getattr(m.ply, "active_layers", None) is not None else None),
        # process add-ons with a history of their own expose checkpoint_state() / restore_state(d)
        "extras": [ex.checkpoint_state() if hasattr(ex, "checkpoint_state") else None
                   for ex in getattr(m, "extras", ())],
    }
    return out


def write(sim, results_dir, wall_time_s: float, digest: str | None = None) -> Path:
    """Write a checkpoint of the current (accepted) state (collective)."""
    comm = sim.comm
    root = checkpoint_dir(results_dir)
    d = root / f"inc_{sim.increments:06d}"
    if comm.rank == 0:
        shutil.rmtree(d, ignore_errors=True)  # a half-written one of an earlier attempt
        d.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    arrays = {}
    keys_cache = {}
    for name, space, get, _ in _nodal_items(sim):
        sid = id(space)
        if sid not in keys_cache:
            keys_cache[sid] = (node_keys(space), space.dofmap.index_map.size_local)
        keys, n_owned = keys_cache[sid]
        arrays[name] = np.ascontiguousarray(get()[:n_owned])
        arrays[f"{name}@keys"] = keys[:n_owned]
    fname = f"rank{comm.rank:04d}.npz"
    tmp = d / (fname + ".tmp.npz")
    np.savez(tmp, **arrays)
    with open(tmp, "rb") as f:  # on disk before the manifest says the checkpoint exists
        os.fsync(f.fileno())
    os.replace(tmp, d / fname)
    comm.barrier()
    if comm.rank == 0:
        meta = {"format": FORMAT, "ranks": comm.size, "rank_files": [f"rank{r:04d}.npz" for r in range(comm.size)],
                "case_digest": digest, "wall_time_s": wall_time_s, "state": _scalars(sim)}
        tmp = d / "manifest.json.tmp"
        with open(tmp, "w") as f:
            json.dump(meta, f, indent=1, default=_json_default)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, d / "manifest.json")
        complete = sorted(p for p in root.glob("inc_*") if (p / "manifest.json").is_file())
        for old in complete[:-KEEP]:
            shutil.rmtree(old, ignore_errors=True)
    comm.barrier()
    return d


def read(sim, directory, digest: str | None = None, case_file=None) -> dict:
    """Restore the state of ``sim`` from a checkpoint directory (collective); returns the manifest."""
    from drape_fenicsx.errors import CaseError

    d = Path(directory)
    meta = json.loads((d / "manifest.json").read_text())
    if meta.get("format") != FORMAT:
        raise CaseError(case_file, "--resume", f"checkpoint {d} has format {meta.get('format')}",
                        f"format {FORMAT} (written by this version)")
    if digest is not None and meta.get("case_digest") not in (None, digest):
        raise CaseError(case_file, "--resume", f"the case changed since checkpoint {d} was written",
                        "the same case as the interrupted run (only [output] and [solver] may change)")
    files = [np.load(d / f) for f in meta["rank_files"]]
    for name, space, _, put in _nodal_items(sim, reading=True):
        if f"{name}@keys" not in files[0].files:
            if name == "velocity":
                continue
            raise CaseError(case_file, "--resume", f"checkpoint {d} holds no {name!r}",
                            "a checkpoint of the same case")
        keys = np.concatenate([f[f"{name}@keys"] for f in files])
        vals = np.concatenate([f[name] for f in files])
        order = np.argsort(keys, kind="stable")
        keys, vals = keys[order], vals[order]
        mine = node_keys(space)
        pos = np.searchsorted(keys, mine)
        pos = np.clip(pos, 0, keys.size - 1)
        if keys.size == 0 or not np.array_equal(keys[pos], mine):
            raise CaseError(case_file, "--resume", f"checkpoint {d} does not match this mesh ({name})",
                            "a checkpoint of the same case and mesh")
        put(vals[pos])
    if "velocity@keys" not in files[0].files:
        sim.model._velocity = None
    for f in files:
        f.close()
    _restore_scalars(sim, meta["state"])
    return meta


def _restore_scalars(sim, st: dict):
    m, c, s = sim.model, sim.control, sim.solver
    m.time = st["time"]
    m.t_new = st["t_new"]
    m.dt.value = st["dt_constant"]
    for tt in m.tool_terms:
        ts = st["tools"][tt.tool.name]
        tt.s.value, tt.s_prev.value = ts["s"], ts["s_prev"]
        tt.s_accepted, tt.velocity, tt.target_force = ts["s_accepted"], ts["velocity"], ts["target_force"]
    if m.pressure is not None and st["pressure"] is not None:
        m.pressure.value = st["pressure"]
    if m.bending is not None and st["bending_dt"] is not None:
        m.bending.dt = st["bending_dt"]
    c.dt, c.cutbacks, c.total_cutbacks = st["control"]["dt"], st["control"]["cutbacks"], st["control"]["total_cutbacks"]
    c.steady = st["control"].get("steady", 0)  # (checkpoints written before the counter existed)
    s.total_iterations = st["solver"]["total_iterations"]
    s.relaxed_increments = st["solver"].get("relaxed_increments", 0)  # (older checkpoints lack it)
    s.timings.update(st["solver"]["timings"])
    sim.increments = st["increments"]
    sim.history = list(st["history"])
    if st.get("ply_active_layers") is not None:
        m.set_active_layers(st["ply_active_layers"])
    sim._active = set(st["active_layers"])
    for ex, d in zip(getattr(m, "extras", ()), st.get("extras", ())):
        if d is not None and hasattr(ex, "restore_state"):
            ex.restore_state(d)
    for f in (m.ply.u, m.ply.u_prev):
        f.x.scatter_forward()  # (values of ghosts came from their owners already; harmless)
