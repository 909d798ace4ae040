"""Checkpoint / restart: a run killed with SIGKILL mid-stroke and resumed with ``drape run --resume``
reaches the final state of an uninterrupted run, on 1 and on 2 ranks; a stack (ply-ply contact
history) resumes exactly; 1 and 2 ranks give the same displacement (determinism across partitions).

Every run is a subprocess (the killed one must be a separate process); the 2-rank variants launch
``mpirun -n 2`` themselves, so this file runs in the serial part of the suite. Every subprocess has a
timeout and is killed with its whole process group, so nothing can hang.

``python tests/test_checkpoint.py CASE OUT.npz [--resume]`` is the worker: it runs the case through the
CLI (``drape run``) and saves the final displacement keyed by input node index.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drape_fenicsx.output import _pid_alive

REPO = Path(__file__).resolve().parents[1]
PY = str(REPO / ".venv" / "bin" / "python") if (REPO / ".venv" / "bin" / "python").exists() else sys.executable
MPIRUN = str(REPO / ".venv" / "bin" / "mpirun")
ENV = dict(os.environ, OMP_NUM_THREADS="1", PYVISTA_OFF_SCREEN="true")


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def dump_toml(data: dict) -> str:
    """Minimal TOML writer for case dictionaries (tables, arrays of tables, inline values)."""
    lines = []

    def table(prefix, d):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict) and not _is_aot(v)}
        subs = {k: v for k, v in d.items() if isinstance(v, dict)}
        aots = {k: v for k, v in d.items() if _is_aot(v)}
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in subs.items():
            name = f"{prefix}.{k}" if prefix else k
            lines.append(f"\n[{name}]")
            table(name, v)
        for k, v in aots.items():
            name = f"{prefix}.{k}" if prefix else k
            for item in v:
                lines.append(f"\n[[{name}]]")
                table(name, item)

    table("", data)
    return "\n".join(lines) + "\n"


def _is_aot(v):
    return isinstance(v, list) and v and all(isinstance(x, dict) for x in v)


def hemisphere_case(out: Path, element=10.0, stroke=15.0, checkpoint_every=2, solver=None, changes=None):
    """The hemisphere demo, coarse and short, with checkpoints (a typed ``Case``)."""
    from conftest import demo_case

    return demo_case({"mesh.element_size_mm": element, "process.stroke_mm": stroke,
                      "tools.punch.motion.travel_mm": stroke,
                      "output": {"directory": str(out), "png": False, "vtx": True, "checkpoint_every": checkpoint_every},
                      **{f"solver.{k}": v for k, v in (solver or {}).items()}, **(changes or {})})


def case_text(case) -> str:
    """A case as a TOML file."""
    return dump_toml(case.model_dump(mode="json", exclude_none=True))


def write_case(path: Path, out: Path, **kw) -> Path:
    """The hemisphere demo, coarse and short, with checkpoints, as a case file."""
    path.write_text(case_text(hemisphere_case(out, **kw)))
    return path


def _cmd(ranks, *args):
    base = [PY, *args]
    return base if ranks == 1 else [MPIRUN, "-n", str(ranks), *base]


def run(ranks, *args, timeout=240):
    p = subprocess.run(_cmd(ranks, *args), cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout,
                       start_new_session=True)
    return p


def run_killed(ranks, case: Path, out: Path, wait_for: Path, timeout=180):
    """Start ``drape run``; SIGKILL its whole process tree once ``wait_for`` exists."""
    p = subprocess.Popen(_cmd(ranks, "-m", "drape_fenicsx", "run", str(case), "--no-progress"), cwd=REPO, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    t0 = time.monotonic()
    try:
        while not wait_for.exists():
            if p.poll() is not None:
                raise AssertionError(f"run ended before {wait_for.name} appeared: {p.communicate()}")
            if time.monotonic() - t0 > timeout:
                raise AssertionError("timeout waiting for the checkpoint")
            time.sleep(0.02)
    finally:
        # MPICH's hydra starts its proxy and every rank in sessions of their own, so killing
        # mpirun's group would orphan the ranks for a while: kill the whole tree, as a crash of
        # the node would, and wait until no process of it is left.
        tree = _descendants(p.pid) | {p.pid}
        for pid in tree:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        p.wait(timeout=30)
        t1 = time.monotonic()
        while any(_pid_alive(pid) for pid in tree):  # (as the folder lock judges it)
            assert time.monotonic() - t1 < 30, f"killed processes still alive: {sorted(tree)}"
            time.sleep(0.05)
    return p


def _children() -> dict[int, list[int]]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    return children


def _descendants(pid: int) -> set[int]:
    children, found, todo = _children(), set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in found:
                found.add(c)
                todo.append(c)
    return found


def final_state(npz):
    d = np.load(npz)
    order = np.argsort(d["keys"])
    return d["keys"][order], d["u"][order], json.loads(str(d["summary"]))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted runs of the checkpointed case on 1 and 2 ranks: {ranks: final-state .npz}."""
    tmp = tmp_path_factory.mktemp("reference")
    out = {}
    for ranks in (1, 2):
        case = write_case(tmp / f"ref{ranks}.toml", tmp / f"ref{ranks}")
        r = run(ranks, __file__, str(case), str(tmp / f"ref{ranks}.npz"))
        assert r.returncode == 0, r.stderr[-3000:]
        out[ranks] = tmp / f"ref{ranks}.npz"
    return out


def test_one_and_two_ranks_agree_to_1e_8(reference):
    """Determinism across partitions: the displacement of every node (matched by its mesh-input
    index) of the 1-rank and the 2-rank run, default solver tolerances."""
    (k1, u1, s1), (k2, u2, s2) = final_state(reference[1]), final_state(reference[2])
    np.testing.assert_array_equal(k1, k2)
    rel = np.abs(u1 - u2).max() / np.abs(u1).max()
    print(f"1 vs 2 ranks: max |u1 - u2| / max |u1| = {rel:.3e} ({s1['increments']} increments each)")
    assert s1["increments"] == s2["increments"] and s1["newton_iterations"] == s2["newton_iterations"]
    assert rel < 1e-8, rel


@pytest.mark.parametrize("ranks", [1, 2])
def test_killed_and_resumed_run_reaches_the_uninterrupted_state(tmp_path, ranks, reference):

    out = tmp_path / "killed"
    case = write_case(tmp_path / "case.toml", out)
    second = out / "checkpoints" / "inc_000004" / "manifest.json"
    run_killed(ranks, case, out, second)
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "running"  # killed: nothing looks finished
    assert not (out / "summary.json").exists()
    assert not list(out.glob("*.tmp*"))

    r = run(ranks, __file__, str(case), str(tmp_path / "res.npz"), "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    k1, u1, s1 = final_state(reference[ranks])
    k2, u2, s2 = final_state(tmp_path / "res.npz")
    np.testing.assert_array_equal(k1, k2)
    rel = np.abs(u1 - u2).max() / np.abs(u1).max()
    print(f"{ranks} rank(s): resumed vs uninterrupted max |du|/max|u| = {rel:.3e}")
    assert rel < 1e-8, rel
    assert s2["resumed_from"]["increment"] >= 4
    assert s2["increments"] == s1["increments"]
    assert s2["final_time_s"] == pytest.approx(s1["final_time_s"], rel=1e-12)
    assert json.loads((out / "status.json").read_text())["status"] == "complete"
    summary = json.loads((out / "summary.json").read_text())
    for key in ("case_file", "versions", "git_commit", "ranks", "wall_time_s", "resumed_from"):
        assert key in summary
    assert summary["ranks"] == ranks
    hist = (out / "history.csv").read_text().strip().splitlines()
    assert len(hist) == 1 + s1["increments"]  # one row per converged increment, none twice


def test_resume_without_checkpoint_is_a_clean_error(tmp_path):
    case = write_case(tmp_path / "case.toml", tmp_path / "none")
    r = run(1, "-m", "drape_fenicsx", "run", str(case), "--resume", "--no-progress", timeout=120)
    assert r.returncode == 2
    assert "--resume" in r.stderr and "no complete checkpoint" in r.stderr


def _stack_case(out):
    """Two plies (0/90 and +-45, 0.6 mm each) on the coarse hemisphere: ply-ply contact and its slip."""
    case = hemisphere_case(out, element=12.0, stroke=4.0, checkpoint_every=1)
    p = case.plies[0].model_copy(update={"thickness_mm": 0.6})
    return case.updated({"plies": [p, p.model_copy(update={"name": "ply1", "fibre_angles_deg": [45.0, -45.0]})],
                         "output.vtx": False})


def test_a_stack_resumes_exactly(tmp_path):
    """Resume (in-process, from the last checkpoint of a finished run) repeats the last increments:
    displacement and accumulated inter-ply slip end exactly where they did."""
    from mpi4py import MPI

    from drape_fenicsx.case.build import build_simulation

    sims = []
    for resume in (False, True):
        sim = build_simulation(_stack_case(tmp_path / "stack"), MPI.COMM_SELF, progress=False, resume=resume)
        summary = sim.run()
        sims.append((sim, summary))
    (a, sa), (b, sb) = sims
    assert sb["resumed_from"]["increment"] == sa["increments"] - 1 >= 2 and sb["increments"] == sa["increments"]
    assert a.model.ply_contact.slip_accumulated.max() > 0
    np.testing.assert_array_equal(a.model.ply.u.x.array, b.model.ply.u.x.array)
    np.testing.assert_array_equal(a.model.ply_contact.slip_accumulated, b.model.ply_contact.slip_accumulated)
    assert [r["newton_iterations"] for r in a.history] == [r["newton_iterations"] for r in b.history]


def _worker(argv):
    import drape_fenicsx  # noqa: F401
    from mpi4py import MPI

    from drape_fenicsx import cli
    from drape_fenicsx.case import build as case_build
    from drape_fenicsx.checkpoint import node_keys

    case, out = argv[0], argv[1]
    captured = {}
    build = case_build.build_simulation

    def capture(*a, **k):
        captured["sim"] = sim = build(*a, **k)
        return sim

    case_build.build_simulation = capture  # (the CLI's run_case_file looks it up at call time)
    rc = cli.main(["run", case, "--no-progress"] + (["--resume"] if "--resume" in argv else []))
    if rc != 0:
        return rc
    sim = captured["sim"]
    ply = sim.model.ply
    n = ply.V.dofmap.index_map.size_local
    keys = node_keys(ply.V)[:n]
    u = ply.u.x.array.reshape(-1, 3)[:n]
    comm = MPI.COMM_WORLD
    keys, u = comm.gather(keys), comm.gather(u)
    if comm.rank == 0:
        summary = json.loads((sim.writer.dir / "summary.json").read_text())
        np.savez(out, keys=np.concatenate(keys), u=np.concatenate(u), summary=json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(_worker(sys.argv[1:]))
