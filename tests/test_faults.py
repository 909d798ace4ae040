"""Faults end cleanly on every rank: read-only and full results folders, an exception on one
rank only, SIGINT / SIGTERM at an increment boundary (checkpoint, ``interrupted``, resume to the
uninterrupted result), the folder lock, a corrupt newest checkpoint.

Every run is a subprocess (``drape run`` or the worker at the end of this file) launched with
``mpirun -n 2`` where the rank count is 2, with a timeout: a hang fails the test
(``subprocess.TimeoutExpired``) and the process group is killed.

How the faults are made:
* read-only folder: a read-only tmpfs mount when the tests run as root and may mount (root
  ignores permission bits), else a folder with mode 0o555; skipped when neither is possible;
* full disk: a 1 MiB tmpfs mount (root only, else skipped) -- the free-space check before each
  field output and checkpoint refuses it with ENOSPC -- and, on every machine, ``OSError(ENOSPC)``
  injected by the worker (``python tests/test_faults.py inject ...``: monkeypatches the
  checkpoint's ``np.savez``, or ``Simulation.record``, on one rank only);
* the exception on one rank only: the injected ``record`` failure on rank 1, while rank 0 goes
  on into the next Newton solve (no agreement possible: the job is ended with MPI_Abort and the
  failing rank's exit code after ``DRAPE_FAULT_WAIT_S`` seconds).
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from test_checkpoint import ENV, REPO, _cmd, final_state, reference, run, write_case  # noqa: F401

FAULT_ENV = dict(ENV, DRAPE_FAULT_WAIT_S="3", PYTHONPATH=str(REPO) + os.pathsep + ENV.get("PYTHONPATH", ""))


def drape(ranks, *args, timeout=240, env=FAULT_ENV):
    return subprocess.run(_cmd(ranks, "-m", "drape_fenicsx", *args), cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=timeout, start_new_session=True)


def status(out):
    return json.loads((Path(out) / "status.json").read_text())


def _mount(target: Path, options: str) -> bool:
    target.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)], capture_output=True)
    return r.returncode == 0


@contextlib.contextmanager
def read_only_folder(tmp_path):
    """A folder nobody can write into (yields its path)."""
    target = tmp_path / "ro"
    if os.geteuid() != 0:
        target.mkdir()
        target.chmod(0o555)
        try:
            yield target
        finally:
            target.chmod(0o755)
        return
    if not _mount(target, "ro,size=64k"):
        pytest.skip("running as root without permission to mount a read-only tmpfs")
    try:
        yield target
    finally:
        subprocess.run(["umount", str(target)])


@contextlib.contextmanager
def tiny_disk(tmp_path, size="1m"):
    target = tmp_path / "full"
    if os.geteuid() != 0 or not _mount(target, f"size={size}"):
        pytest.skip("needs root and mount permission for a tiny tmpfs")
    try:
        yield target
    finally:
        subprocess.run(["umount", "-l", str(target)])


def one_clean_message(stderr, words):
    assert "Traceback" not in stderr, stderr[-3000:]
    assert stderr.count("drape: ") >= 1 and words in stderr, stderr[-3000:]
    lines = [ln for ln in stderr.splitlines() if ln.startswith("drape: ")]
    assert len(lines) == 1, lines


@pytest.mark.parametrize("ranks", [1, 2])
def test_read_only_results_folder(tmp_path, ranks):
    with read_only_folder(tmp_path) as ro:
        out = ro / "results"
        case = write_case(tmp_path / "case.toml", out, checkpoint_every=0)
        t0 = time.monotonic()
        r = drape(ranks, "run", str(case), "--no-progress", timeout=180)
        print(f"{ranks} rank(s): read-only folder, exit {r.returncode} after {time.monotonic() - t0:.1f} s")
        assert r.returncode == 4, (r.returncode, r.stderr[-3000:])
        one_clean_message(r.stderr, "drape: I/O error")
        assert str(out) in r.stderr or "Read-only" in r.stderr or "ermission" in r.stderr, r.stderr


@pytest.mark.parametrize("ranks", [1, 2])
def test_full_disk_stops_cleanly_with_status_failed(tmp_path, ranks):
    """A 1 MiB file system: refused before the first field output (ADIOS2 would abort the process
    on a full disk), exit 4, status.json ``failed`` with the reason, the lock given back."""
    with tiny_disk(tmp_path) as disk:
        out = disk / "results"
        case = write_case(tmp_path / "case.toml", out, checkpoint_every=2)
        r = drape(ranks, "run", str(case), "--no-progress", timeout=180)
        assert r.returncode == 4, (r.returncode, r.stderr[-3000:])
        one_clean_message(r.stderr, "No space left on device")
        st = status(out)
        assert st["status"] == "failed" and "No space left" in st["message"], st
        assert not (out / "summary.json").exists() and not (out / "run.lock").exists()


@pytest.mark.parametrize("ranks,rank", [(1, 0), (2, 1), (2, 0)])
def test_disk_full_while_writing_a_checkpoint(tmp_path, ranks, rank):
    """ENOSPC from one rank's checkpoint file (injected): every rank stops after the same increment
    with exit 4, one message, status.json failed, no half checkpoint that a resume would take."""
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out, checkpoint_every=2)
    r = inject(ranks, "savez", rank, case)
    assert r.returncode == 4, (r.returncode, r.stderr[-3000:])
    one_clean_message(r.stderr, "No space left on device")
    st = status(out)
    assert st["status"] == "failed" and "No space left" in st["message"], st
    from drape_fenicsx import checkpoint

    assert checkpoint.latest(out) is None  # the failed one has no manifest


@pytest.mark.parametrize("what,code", [("record_oserror", 4), ("record_bug", 1)])
def test_an_exception_on_one_rank_only_ends_every_rank(tmp_path, what, code):
    """Rank 1 raises at increment 3 while rank 0 goes on into the next solve: the job ends (no
    hang) with the failing rank's exit code and its message; status.json is failed."""
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out, checkpoint_every=0)
    t0 = time.monotonic()
    r = inject(2, what, 1, case)
    took = time.monotonic() - t0
    print(f"{what}: exit {r.returncode} after {took:.1f} s")
    assert r.returncode == code, (r.returncode, r.stderr[-3000:])
    assert "on rank 1" in r.stderr and "injected" in r.stderr, r.stderr[-3000:]
    st = status(out)
    assert st["status"] == "failed" and "injected" in st["message"], st


# ----------------------------------------------------------------------------- interrupts
def run_interrupted(ranks, case: Path, out: Path, sig, after_rows=3, timeout=240):
    """``drape run`` (plain log on a pipe); ``sig`` to the process group once history.csv has
    ``after_rows`` increments (the ranks are then almost always inside a Newton solve)."""
    p = subprocess.Popen(_cmd(ranks, "-m", "drape_fenicsx", "run", str(case)), cwd=REPO, env=FAULT_ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    t0 = time.monotonic()
    hist = out / "history.csv"
    try:
        while not (hist.exists() and len(hist.read_text().strip().splitlines()) > after_rows):
            if p.poll() is not None:
                raise AssertionError(f"run ended before the signal: {p.communicate()}")
            if time.monotonic() - t0 > timeout:
                raise AssertionError("timeout waiting for the increments")
            time.sleep(0.02)
        os.killpg(p.pid, sig)
        stdout, stderr = p.communicate(timeout=timeout)
    except BaseException:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        raise
    return p.returncode, stdout, stderr


@pytest.mark.parametrize("ranks,sig", [(1, signal.SIGTERM), (2, signal.SIGINT)])
def test_signal_stops_at_an_increment_and_resumes_to_the_uninterrupted_result(tmp_path, ranks, sig, reference):
    out = tmp_path / "out"
    case = write_case(tmp_path / "case.toml", out)  # the reference's case (checkpoint_every = 2)
    code, stdout, stderr = run_interrupted(ranks, case, out, sig)
    assert code == 128 + sig, (code, stderr[-3000:])
    one_clean_message(stderr, "drape: interrupted")
    assert signal.Signals(sig).name in stderr and "--resume" in stderr
    st = status(out)
    assert st["status"] == "interrupted" and st["signal"] == signal.Signals(sig).name, st
    n = st["increments"]
    assert Path(st["checkpoint"]).name == f"inc_{n:06d}"
    assert not (out / "summary.json").exists() and not (out / "run.lock").exists()
    assert "increment 1: t = " in stdout  # the plain log (stdout is a pipe)
    rows = (out / "history.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + n

    r = run(ranks, str(REPO / "tests" / "test_checkpoint.py"), str(case), str(tmp_path / "res.npz"), "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    k1, u1, s1 = final_state(reference[ranks])
    k2, u2, s2 = final_state(tmp_path / "res.npz")
    np.testing.assert_array_equal(k1, k2)
    rel = np.abs(u1 - u2).max() / np.abs(u1).max()
    print(f"{ranks} rank(s), {signal.Signals(sig).name} after {n} increments: resumed vs uninterrupted "
          f"max |du|/max|u| = {rel:.3e}")
    assert rel < 1e-8, rel
    assert s2["resumed_from"]["increment"] == n
    assert s2["increments"] == s1["increments"] and s2["cutbacks"] == s1["cutbacks"]  # no cut-back for the signal
    assert s2["newton_iterations"] == s1["newton_iterations"]
    assert status(out)["status"] == "complete"


def test_a_signal_inside_newton_is_not_a_failed_increment(tmp_path):
    """In-process, deterministic: SIGINT raised inside the 3rd Newton solve. The solve finishes, the
    increment is accepted (no cut-back), the run stops before the 4th with a checkpoint; resumed,
    it ends bitwise where an uninterrupted run ends."""
    from mpi4py import MPI

    from drape_fenicsx import faults
    from drape_fenicsx.case.build import build_simulation
    from test_checkpoint import hemisphere_case

    case = hemisphere_case(tmp_path / "out", checkpoint_every=0).updated({"output.vtx": False})
    sim = build_simulation(case, MPI.COMM_SELF, progress=False)
    solve = sim.solver.solve
    calls = []

    def solve_with_signal():
        calls.append(1)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)  # the handler runs here, inside the solve
        return solve()

    sim.solver.solve = solve_with_signal
    handler_before = signal.getsignal(signal.SIGINT)  # (SIG_IGN when the tests run as a background job)
    with pytest.raises(faults.Interrupted) as info:
        sim.run()
    assert info.value.signum == signal.SIGINT
    assert sim.increments == 3 and sim.control.total_cutbacks == 0 and len(calls) == 3
    st = status(tmp_path / "out")
    assert st["status"] == "interrupted" and st["increments"] == 3
    assert signal.getsignal(signal.SIGINT) is handler_before  # handlers given back

    resumed = build_simulation(case, MPI.COMM_SELF, progress=False, resume=True)
    s2 = resumed.run()
    full = build_simulation(case.updated({"output.directory": str(tmp_path / "full")}), MPI.COMM_SELF,
                            progress=False)
    s1 = full.run()
    np.testing.assert_array_equal(resumed.model.ply.u.x.array, full.model.ply.u.x.array)
    assert s2["increments"] == s1["increments"] and s2["cutbacks"] == s1["cutbacks"]


# ----------------------------------------------------------------------------- the folder lock
@pytest.mark.parametrize("ranks", [1, 2])
def test_a_folder_in_use_is_refused(tmp_path, ranks):
    """run.lock of a live process on this host: exit 5 on every rank, the lock and the other run's
    files untouched."""
    import platform

    out = tmp_path / "out"
    out.mkdir()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        lock = {"pid": sleeper.pid, "host": platform.node(), "started": "earlier", "run_id": "other"}
        (out / "run.lock").write_text(json.dumps(lock))
        (out / "history.csv").write_text("the other run's\n")
        case = write_case(tmp_path / "case.toml", out, checkpoint_every=0)
        r = drape(ranks, "run", str(case), "--no-progress", timeout=180)
        assert r.returncode == 5, (r.returncode, r.stderr[-3000:])
        one_clean_message(r.stderr, f"pid {sleeper.pid}")
        assert json.loads((out / "run.lock").read_text())["run_id"] == "other"
        assert (out / "history.csv").read_text() == "the other run's\n"
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_stale_lock_is_taken_over_with_a_message(tmp_path):
    import platform

    out = tmp_path / "out"
    out.mkdir()
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (out / "run.lock").write_text(json.dumps({"pid": gone.pid, "host": platform.node(), "run_id": "dead"}))
    case = write_case(tmp_path / "case.toml", out, checkpoint_every=0, stroke=3.0)
    r = drape(1, "run", str(case), "--no-progress", timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"taking over the stale lock of {out} (pid {gone.pid}" in r.stderr
    assert status(out)["status"] == "complete" and not (out / "run.lock").exists()


def test_lock_of_another_host_names_the_file_to_delete(tmp_path):
    from drape_fenicsx.faults import FolderLocked
    from drape_fenicsx.output import acquire_lock

    (tmp_path / "run.lock").write_text(json.dumps({"pid": 1, "host": "elsewhere", "run_id": "x"}))
    with pytest.raises(FolderLocked, match="on host elsewhere.*delete"):
        acquire_lock(tmp_path, "me")
    (tmp_path / "run.lock").write_text("")  # half-written by a crash: stale
    assert "unreadable" in acquire_lock(tmp_path, "me")
    assert json.loads((tmp_path / "run.lock").read_text())["run_id"] == "me"


# ----------------------------------------------------------------------------- resume safety
def _checkpointed(tmp_path):
    from mpi4py import MPI

    from drape_fenicsx.case.build import build_simulation
    from test_checkpoint import hemisphere_case

    case = hemisphere_case(tmp_path / "out", checkpoint_every=1).updated({"output.vtx": False})
    sim = build_simulation(case, MPI.COMM_SELF, progress=False)
    summary = sim.run()
    return case, sim, summary


def test_a_corrupt_newest_checkpoint_falls_back_to_the_previous_one(tmp_path, capfd):
    from mpi4py import MPI

    from drape_fenicsx import checkpoint
    from drape_fenicsx.case.build import build_simulation

    case, full, s1 = _checkpointed(tmp_path)
    newest = checkpoint.latest(tmp_path / "out")
    n = int(newest.name.split("_")[1])
    f = newest / "rank0000.npz"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])  # truncated (a crash, a full disk)
    sim = build_simulation(case, MPI.COMM_SELF, progress=False, resume=True)
    err = capfd.readouterr().err
    assert f"checkpoint {newest} skipped" in err and "trying the previous one" in err
    s2 = sim.run()
    assert s2["resumed_from"]["increment"] == n - 1
    np.testing.assert_array_equal(sim.model.ply.u.x.array, full.model.ply.u.x.array)


def test_a_refused_resume_moves_no_file(tmp_path):
    """--resume with a changed case: CaseError before any series is moved to interrupted_<k>/."""
    from mpi4py import MPI

    from drape_fenicsx.case.build import build_simulation
    from drape_fenicsx.errors import CaseError

    case, _, _ = _checkpointed(tmp_path)
    out = tmp_path / "out"
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(CaseError, match="the case changed"):
        build_simulation(case.updated({"tools.punch.friction": 0.3}), MPI.COMM_SELF, progress=False, resume=True)
    assert sorted(p.name for p in out.iterdir()) == before and (out / "plies").is_dir()
    assert not (out / "run.lock").exists()


# ----------------------------------------------------------------------------- the worker
def inject(ranks, what, rank, case, timeout=240):
    return subprocess.run(_cmd(ranks, __file__, "inject", what, str(rank), str(case)), cwd=REPO, env=FAULT_ENV,
                          capture_output=True, text=True, timeout=timeout, start_new_session=True)


def _inject(what, rank, case):
    import errno

    import drape_fenicsx  # noqa: F401
    from mpi4py import MPI

    from drape_fenicsx import cli
    from drape_fenicsx.simulation import Simulation

    if MPI.COMM_WORLD.rank == rank:
        if what == "savez":
            import numpy

            def full(*a, **k):
                raise OSError(errno.ENOSPC, "No space left on device (injected)", str(a[0]))
            numpy.savez = full  # (this worker process, this rank only)
        else:
            record = Simulation.record

            def failing(self, its, dt):
                if self.increments == 3:
                    if what == "record_oserror":
                        raise OSError(errno.ENOSPC, "No space left on device (injected)")
                    raise RuntimeError("a bug (injected)")
                return record(self, its, dt)
            Simulation.record = failing
    return cli.main(["run", case, "--no-progress"])


if __name__ == "__main__":
    if sys.argv[1] == "inject":
        sys.exit(_inject(sys.argv[2], int(sys.argv[3]), sys.argv[4]))
