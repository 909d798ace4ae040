"""Ending a run cleanly on every MPI rank: exit codes, one report per fault, interrupts.

Exit codes of ``drape`` (README, "Exit codes"):

====  =====================================================================================
0     done
1     internal error (a bug: the traceback is printed, please report it)
2     input error (``CaseError``: the file, the key and the allowed values are named)
3     the run stopped: an increment did not converge down to ``solver.min_increment_s``
4     I/O error: the results folder cannot be created or written (read-only, full disk,
      permissions), an input file cannot be read or decoded
5     the results folder is used by another run (its lock file names the pid and host)
130   interrupted by SIGINT (Ctrl-C), 143 by SIGTERM (a batch scheduler's time limit): the
      run stopped at an increment boundary, wrote a checkpoint, ``status.json`` says
      ``interrupted``; ``drape run CASE --resume`` continues it
====  =====================================================================================

How a fault ends on every rank (``end_command``): at the end of a command every rank posts
its outcome (0 or an exit code) in one non-blocking all-gather on a communicator of its own.
When every rank arrives (a fault seen by all ranks, e.g. a bad case or a read-only folder) the
first failing rank's message is printed once by rank 0, ``status.json`` of the run says
``failed`` with that message (where the disk allows) and every rank returns the same code.
A rank that failed alone while the others wait in a collective operation cannot be joined:
after ``DRAPE_FAULT_WAIT_S`` seconds (default 30) it prints its message, marks the folder
failed and ends the whole job with ``MPI_Abort`` and its exit code. No rank is left hanging.
Code that only rank 0 executes (small files) runs through ``on_rank0``, which re-raises an
exception of rank 0 on every rank, so the common faults never need the abort.

Interrupts (``StopSignals``): SIGINT and SIGTERM only set a flag; a run loop asks
``stop_requested(comm)`` at its increment boundaries (one all-reduce: the ranks agree, a
signal that reached one rank stops all of them at the same increment). A Newton solve in
progress finishes normally, so a signal is never counted as a failed increment. A second
SIGINT (more than a second after the first: a terminal's Ctrl-C and mpirun's forwarded copy
are one) raises ``KeyboardInterrupt`` at once (stop without a checkpoint, exit code 130).
"""

from __future__ import annotations

import errno
import json
import os
import platform
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

from mpi4py import MPI

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_INPUT = 2
EXIT_STOPPED = 3
EXIT_IO = 4
EXIT_LOCKED = 5


def exit_code_of_signal(signum: int) -> int:
    return 128 + int(signum)


class Interrupted(Exception):
    """A run stopped by SIGINT / SIGTERM at an increment boundary (checkpoint written)."""

    def __init__(self, signum: int, message: str):
        self.signum = int(signum)
        super().__init__(message)


class FolderLocked(Exception):
    """The results folder belongs to another run that is still alive."""


# ----------------------------------------------------------------------------- signals
_pending = {"signum": 0, "at": 0.0}
SAME_SIGNAL_S = 1.0  # a SIGINT from the terminal and its copy forwarded by mpirun are one Ctrl-C


def _handler(signum, frame):
    now = time.monotonic()
    if (signum == signal.SIGINT and _pending["signum"] == signal.SIGINT
            and now - _pending["at"] > SAME_SIGNAL_S):
        raise KeyboardInterrupt  # a second Ctrl-C: stop now, without a checkpoint
    if not _pending["signum"]:
        _pending.update(signum=signum, at=now)


def pending_signal() -> int:
    """The signal number received since the handlers were installed (0: none), this rank only."""
    return int(_pending["signum"])


def stop_requested(comm) -> int:
    """The signal (SIGINT / SIGTERM number) any rank received, agreed by all ranks; 0 if none.

    Collective (one all-reduce): call it at the same point of every rank's loop (an increment
    boundary)."""
    return int(comm.allreduce(pending_signal(), op=MPI.MAX))


class StopSignals:
    """Context manager: SIGINT / SIGTERM set the stop flag instead of raising (main thread only;
    elsewhere it does nothing). The previous handlers are restored on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self):
        self._old = {}
        if threading.current_thread() is threading.main_thread():
            _pending.update(signum=0, at=0.0)
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, _handler)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        _pending.update(signum=0, at=0.0)
        return False


# ----------------------------------------------------------------------------- rank-0 sections
def on_rank0(comm, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on rank 0; its result, or its exception, on every rank (collective)."""
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn(*args, **kwargs)
        except Exception as err:  # noqa: BLE001  (re-raised below, on every rank)
            error = err
    if comm.size == 1:
        if error is not None:
            raise error
        return result
    error_b = comm.bcast(_picklable(error) if error is not None else None, root=0)
    if error_b is not None:
        if comm.rank == 0:
            raise error
        raise error_b
    return comm.bcast(result, root=0)


def on_every_rank(comm, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on every rank; if it raised on any rank, every rank raises (the
    exception of the lowest failing rank; collective). For per-rank files (checkpoints)."""
    error = None
    result = None
    try:
        result = fn(*args, **kwargs)
    except Exception as err:  # noqa: BLE001
        error = err
    if comm.size == 1:
        if error is not None:
            raise error
        return result
    failed = comm.allgather(error is not None)
    if any(failed):
        first = failed.index(True)
        if comm.rank == first:
            comm.bcast(_picklable(error), root=first)
            raise error
        raise comm.bcast(None, root=first)
    return result


def _picklable(err):
    import pickle

    try:
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:  # noqa: BLE001
        return RuntimeError(f"{type(err).__name__}: {err}")


# ----------------------------------------------------------------------------- disk space
def check_free_space(directory, needed_bytes: int, comm=None):
    """Raise ``OSError(ENOSPC)`` (on every rank when ``comm`` is given) if the file system of
    ``directory`` has less than ``needed_bytes`` free. Called before field outputs and
    checkpoints: the ADIOS2 writer aborts the process on a full disk instead of raising."""
    def check():
        import shutil

        free = shutil.disk_usage(directory).free
        if free < needed_bytes:
            raise OSError(errno.ENOSPC, f"No space left on device: {free / 2**20:.1f} MiB free, about "
                          f"{needed_bytes / 2**20:.0f} MiB needed for the next output", str(directory))
    if comm is None:
        return check()
    return on_rank0(comm, check)


# ----------------------------------------------------------------------------- the end of a command
# the results folder of the run in progress (set by output.ResultsWriter): status.json of a
# failed command is written there
current = {"dir": None}


def classify(err) -> tuple[int, str, str]:
    """(exit code, kind, message) of an exception (None: (0, '', ''))."""
    from drape_fenicsx.errors import CaseError, ConvergenceError

    if err is None:
        return EXIT_OK, "", ""
    if isinstance(err, CaseError):
        return EXIT_INPUT, "input error", str(err)
    if isinstance(err, ConvergenceError):
        return EXIT_STOPPED, "stopped", str(err)
    if isinstance(err, Interrupted):
        return exit_code_of_signal(err.signum), "interrupted", str(err)
    if isinstance(err, KeyboardInterrupt):
        return exit_code_of_signal(signal.SIGINT), "interrupted", "interrupted twice: stopped at once, " \
            "without a checkpoint (resume from the last periodic one with --resume)"
    if isinstance(err, FolderLocked):
        return EXIT_LOCKED, "results folder in use", str(err)
    if isinstance(err, UnicodeError):
        return EXIT_IO, "encoding error", f"{type(err).__name__}: {err}"
    if isinstance(err, OSError):
        where = f" ({err.filename})" if getattr(err, "filename", None) and str(err.filename) not in str(err) else ""
        return EXIT_IO, "I/O error", f"{err.strerror or err}{where}" if err.strerror else f"{err}{where}"
    return EXIT_INTERNAL, "internal error", "".join(traceback.format_exception(err)).rstrip()


def mark_failed(message: str, kind: str):
    """status.json of the current results folder: ``failed`` with the message, unless this run
    already wrote its end there (failed with details, interrupted, complete). Never raises (the
    disk may be full or read-only: then the message on stderr is all there is)."""
    d = current["dir"]
    if d is None:
        return
    try:
        path = Path(d) / "status.json"
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = {}
        if old.get("run_id") == current.get("run_id") and old.get("status") in ("failed", "interrupted", "complete"):
            return
        data = {"status": "failed", "kind": kind, "message": message, "run_id": current.get("run_id"),
                "pid": os.getpid(), "host": platform.node(), "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
        tmp = path.with_name("status.json.tmp")
        tmp.write_text(json.dumps(data, indent=2), encoding="utf-8")
        os.replace(tmp, path)
    except Exception:  # noqa: BLE001
        pass


def _wait_s() -> float:
    try:
        return float(os.environ.get("DRAPE_FAULT_WAIT_S", "30"))
    except ValueError:
        return 30.0


def _print(text):
    print(text, file=sys.stderr, flush=True)


def end_command(comm, fault_comm, err) -> int:
    """The exit code of a command that ended with ``err`` (None: success) on this rank, agreed by
    all ranks (module docstring); prints the message once and marks the results folder."""
    code, kind, text = classify(err)
    if comm.size == 1:
        if code:
            if kind != "interrupted":
                mark_failed(text, kind)
            _print(f"drape: {kind}: {text}")
        return code
    import numpy as np

    codes = np.zeros(comm.size, dtype=np.int32)
    req = fault_comm.Iallgather(np.array([code], dtype=np.int32), codes)
    if code == EXIT_OK:
        req.Wait()  # a rank that fails alone and cannot be joined ends the job (MPI_Abort)
    else:
        t0 = time.monotonic()
        while not req.Test():
            if time.monotonic() - t0 > _wait_s():
                _print(f"drape: {kind} on rank {comm.rank} (the other ranks did not reach the end of the "
                       f"command; ending the job): {text}")
                if kind != "interrupted":
                    mark_failed(f"rank {comm.rank}: {text}", kind)
                fault_comm.Abort(code)
            time.sleep(0.01)
    texts = fault_comm.allgather((kind, text) if code else None)
    failing = [r for r in range(comm.size) if codes[r]]
    if not failing:
        return EXIT_OK
    first = failing[0]
    final = int(codes[first])
    kind0, text0 = texts[first]
    if comm.rank == 0:
        where = "" if len(failing) == comm.size else f" (rank {first})"
        if kind0 != "interrupted":
            mark_failed(text0, kind0)
        _print(f"drape: {kind0}{where}: {text0}")
    return final

