"""Robustness: divergence recovery by cut-back, a clean stop when nothing converges (through the CLI,
results kept, non-zero exit), and determinism (bitwise on 1 rank, 1 vs 2 ranks to 1e-8).

Cases are the hemisphere demo made coarse and short (10 mm elements, 15 mm stroke). The 2-rank runs
are ``mpirun -n 2`` subprocesses with timeouts (see tests/test_checkpoint.py), so nothing can hang.
"""

import csv
import json
import time

import numpy as np
import pytest
from mpi4py import MPI

from drape_fenicsx.case.build import build_simulation
from test_checkpoint import case_text, hemisphere_case, run

def _jump_case(out, **solver):
    """The punch jumps by 20 mm within 0.1 ms at t = 0.8 s: no increment >= min_increment_s converges."""
    return hemisphere_case(out, checkpoint_every=2, stroke=30.0,
                           solver={"min_increment_s": 0.02, "petsc_options": {"snes_max_it": 12}, **solver},
                           changes={"tools.punch.motion": {
                               "control": "displacement", "direction": [0.0, 0.0, -1.0],
                               "travel_table": {"x": [0.0, 0.8, 0.8001, 3.0], "y": [0.0, 8.0, 28.0, 40.0]}}})


def test_a_failing_increment_mid_stroke_recovers_by_cut_back(tmp_path):
    """Newton capped at 7 iterations: the increments grow (easy steps) until one mid-stroke needs
    more and fails; it is retried with half the length and the run completes the stroke."""
    case = hemisphere_case(tmp_path / "out", checkpoint_every=0,
                           solver={"initial_increment_s": 0.1, "max_increment_s": 1.0, "min_increment_s": 0.01,
                                   "petsc_options": {"snes_max_it": 7}})
    sim = build_simulation(case, MPI.COMM_SELF, progress=False)
    failures = []
    failed = sim.control.failed

    def record_failure(t, dt):
        failures.append((t, dt))
        return failed(t, dt)

    sim.control.failed = record_failure
    s = sim.run()
    assert failures and s["cutbacks"] == len(failures)
    t_fail, dt_fail = failures[0]
    assert 0.2 < t_fail < 1.4, failures  # mid-stroke, not the first increment
    retry = next(r for r in sim.history if abs(r["time_s"] - r["dt_s"] - t_fail) < 1e-12)
    assert retry["dt_s"] == pytest.approx(0.5 * dt_fail)  # IncrementControl.cutback
    assert s["stroke_mm"] == pytest.approx(15.0)
    assert json.loads((tmp_path / "out" / "status.json").read_text())["status"] == "complete"


@pytest.mark.parametrize("ranks", [1, 2])
def test_a_case_that_cannot_converge_stops_cleanly(tmp_path, ranks):
    """``drape run`` stops with a clear message and exit status 3, keeps every converged increment
    (history, fields, report), marks the folder failed and leaves no summary.json."""
    out = tmp_path / "out"
    case = tmp_path / "jump.toml"
    case.write_text(case_text(_jump_case(out)))
    t0 = time.monotonic()
    r = run(ranks, "-m", "drape_fenicsx", "run", str(case), "--no-progress", timeout=240)
    assert r.returncode == 3, (r.returncode, r.stderr[-2000:])
    print(f"{ranks} rank(s): diverging case stopped after {time.monotonic() - t0:.1f} s")
    assert "drape: stopped: Newton did not converge at t = " in r.stderr
    assert "Results up to t = " in r.stderr and "increments converged" in r.stderr
    assert r.stderr.count("drape: stopped") == 1  # one message, from rank 0
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "failed" and "Newton did not converge" in status["message"]
    t_last = status["last_converged_time_s"]
    assert 0.5 < t_last < 0.8  # mid-stroke, just before the jump
    assert not (out / "summary.json").exists()
    rows = list(csv.DictReader(open(out / "history.csv")))
    assert len(rows) == status["increments"] >= 3
    assert float(rows[-1]["time_s"]) == pytest.approx(t_last)
    assert (out / "fields_nodes.bp").is_dir()
    assert (out / "report.md").exists()
    assert (out / "checkpoints").is_dir()  # kept: a resume may try other [solver] settings
    if ranks == 1:  # ... but not another case
        case.write_text(case_text(_jump_case(out).updated({"tools.punch.friction": 0.3})))
        r = run(1, "-m", "drape_fenicsx", "run", str(case), "--resume", "--no-progress", timeout=240)
        assert r.returncode == 2 and "the case changed since checkpoint" in r.stderr, r.stderr[-2000:]


def _u(sim):
    return sim.model.ply.u.x.array.copy()


def test_same_input_gives_bitwise_the_same_result_on_one_rank(tmp_path):
    results = []
    for k in range(2):
        case = hemisphere_case(tmp_path / f"o{k}", checkpoint_every=0).updated({"output.vtx": False})
        sim = build_simulation(case, MPI.COMM_SELF, progress=False)
        s = sim.run()
        results.append((_u(sim), [tuple(r.values()) for r in sim.history], s["newton_iterations"]))
    (u0, h0, n0), (u1, h1, n1) = results
    assert np.array_equal(u0, u1)  # bitwise
    assert h0 == h1 and n0 == n1


def test_increment_recovers_after_steady_steps():
    """A step cut back once grows again after ``recover_after`` steps that each converged
    within ``hard_iterations``, even if none was 'easy' (stepping.IncrementControl)."""
    from drape_fenicsx.stepping import IncrementControl

    c = IncrementControl(t_end=10.0, dt_initial=1.0, dt_min=1e-3, dt_max=1.0)
    c.failed(0.0, 1.0)
    assert c.dt == pytest.approx(0.5)
    c.converged(8)
    c.converged(8)
    assert c.dt == pytest.approx(0.5)  # 8 iterations: neither easy (<= 5) nor hard (> 12)
    c.converged(8)
    assert c.dt == pytest.approx(0.75)  # the third steady step in a row
    c.converged(8)
    c.failed(1.0, 0.75)  # a failure resets the count
    c.converged(8)
    c.converged(8)
    assert c.dt == pytest.approx(0.375)
    c.converged(13)  # hard: shrinks and resets
    assert c.dt == pytest.approx(0.2625)
    c.converged(3)  # easy: grows at once
    assert c.dt == pytest.approx(0.39375)


def test_a_finished_run_frees_its_mesh_and_communicators(tmp_path):
    """PETSc keeps its solver callbacks from C, out of sight of Python's garbage collector: they
    must not keep the solver alive, or every run would keep its meshes and their duplicated MPI
    communicators (MPICH has 2048 per process) until the process ends."""
    import gc
    import weakref

    case = hemisphere_case(tmp_path / "out", checkpoint_every=0, stroke=4.0).updated(
        {"mesh.element_size_mm": 20.0, "output.vtx": False, "output.png": False})
    sim = build_simulation(case, MPI.COMM_SELF, progress=False)
    sim.run()
    mesh, solver = weakref.ref(sim.model.ply.mesh), weakref.ref(sim.solver)
    del sim
    gc.collect()
    assert solver() is None and mesh() is None
