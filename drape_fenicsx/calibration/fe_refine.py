"""FE in the loop only where it matters: a closed-form fit corrected by a few FE runs.

An FE bias-extension or picture-frame run costs seconds to tens of seconds; the closed-form
pin-joint model of the same test microseconds. The two differ by a small correction that
varies slowly with the law, delta(p) = FE(p) - ideal(p) (1-2 % on the bias extension, from
the FE net's non-uniform zone A; the fibre stretch of a misaligned picture frame). So the fit
iterates (defect correction, also called output space mapping)

    p_{k+1} = argmin_p | (ideal(p) + delta(p_k) - y) / sigma |^2 ,    delta(p_k) from ONE FE run,

each iteration one FE run plus a closed-form least-squares fit, and stops when the parameter
change is below ``tol`` standard uncertainties (or the FE cost stops falling: the best point
is kept). At the fixed point the FE model itself satisfies the normal equations up to the
derivative of delta, which the final FE Jacobian measures.

The uncertainties use the FE Jacobian at the optimum (forward differences, one FE run per
column that needs one). Under ``mpirun -n N`` the columns are shared among the ranks, each
running its own serial copy of the FE test (``model.on_comm(MPI.COMM_SELF)``), so N columns
are evaluated at once; columns the model can give without an FE run (a force offset or a
clamp slip, ``model.fe_free_columns``) come from the cached run at the optimum.

Progress: ``log`` gets one line per FE run (cost, best cost, parameter change, wall time).
"""

from __future__ import annotations

import math
import time

import numpy as np
from mpi4py import MPI

from drape_fenicsx.calibration.core import CalibrationProblem, calibrate, summarise


def _corrected(ideal, delta):
    return lambda q: ideal(q) + delta


def parallel_fd_jacobian(model, p, steps, lower, upper, f0, comm=MPI.COMM_WORLD, free_columns=(), log=None):
    """d model / d p (n, k) by forward differences; FE columns shared among the ranks of comm.

    ``model.on_comm(COMM_SELF)`` gives each rank its own serial model for its columns when
    comm has several ranks; ``free_columns`` are evaluated with ``model`` itself (cached run).
    Returns (J, number of FE columns evaluated).
    """
    p = np.asarray(p, dtype=float)
    k = p.size
    J = np.zeros((f0.size, k))

    def column(m, j):
        h = float(steps[j])
        if p[j] + h > upper[j]:
            h = -h
        q = p.copy()
        q[j] += h
        return (np.asarray(m(q), dtype=float) - f0) / h

    free = [j for j in range(k) if j in set(free_columns)]
    fe_cols = [j for j in range(k) if j not in set(free)]
    for j in free:
        J[:, j] = column(model, j)
    if comm.size > 1 and hasattr(model, "on_comm"):
        mine = [j for i, j in enumerate(fe_cols) if i % comm.size == comm.rank]
        local = model.on_comm(MPI.COMM_SELF)
        parts = {}
        for j in mine:
            t0 = time.perf_counter()
            parts[j] = column(local, j)
            if log is not None:
                log(f"  FE Jacobian column {j + 1}/{k} on rank {comm.rank} ({time.perf_counter() - t0:.1f} s)")
        for got in comm.allgather(parts):
            for j, col in got.items():
                J[:, j] = col
    else:
        for i, j in enumerate(fe_cols):
            t0 = time.perf_counter()
            J[:, j] = column(model, j)
            if log is not None:
                log(f"  FE Jacobian column {i + 1}/{len(fe_cols)} ({time.perf_counter() - t0:.1f} s)")
    return J, len(fe_cols)


def fe_refine(problem: CalibrationProblem, ideal, x0, *, noise: str, tol: float = 0.1, max_fe_runs: int = 8,
              comm=MPI.COMM_WORLD, log=None, free_columns=()):
    """Fit ``problem`` (whose model is the FE test) by defect correction of ``ideal`` (module docstring).

    ideal: the closed-form model with the same parameters; x0: its fit (the start point).
    Returns the ``CalibrationResult`` at the FE optimum with the FE Jacobian.
    """
    t0 = time.perf_counter()
    say = log or (lambda m: None)
    p = np.clip(np.asarray(x0, dtype=float), problem.lower, problem.upper)
    history, best = [], None
    for k in range(1, max_fe_runs + 1):
        t1 = time.perf_counter()
        f = problem.predict(p)
        cost = 0.5 * float(np.sum(((f - problem.y) / problem.sigma) ** 2))
        if best is None or cost < best[1]:
            best = (p.copy(), cost)
        delta = f - ideal(p)
        fit = calibrate(CalibrationProblem(problem.parameters, problem.datasets, _corrected(ideal, delta),
                                           rel_step=1e-4), noise=noise, x0=p, max_nfev=400)
        std = np.where(np.isfinite(fit.std) & (fit.std > 0), fit.std, np.maximum(np.abs(fit.values), 1e-12))
        change = float(np.max(np.abs(fit.values - p) / std))
        history.append({"fe_run": k, "cost": cost, "best_cost": best[1], "change_in_std": change,
                        "correction_rms": float(np.sqrt(np.mean(delta ** 2))), "wall_s": time.perf_counter() - t1})
        say(f"calibrate: FE run {k}: cost {cost:.5g} (best {best[1]:.5g}), FE - closed form RMS "
            f"{history[-1]['correction_rms']:.3g}, next step {change:.3g} std ({time.perf_counter() - t1:.1f} s)")
        if k > 1 and cost > history[-2]["cost"] * (1 + 1e-9):
            say("calibrate: the FE cost rose; keeping the best FE point")
            p = best[0]
            break
        p = fit.values
        if change < tol:
            break
    f_opt = problem.predict(p)  # the FE run at the optimum (the base of the Jacobian)
    cost = 0.5 * float(np.sum(((f_opt - problem.y) / problem.sigma) ** 2))
    say(f"calibrate: FE at the optimum: cost {cost:.5g}; FE Jacobian ({p.size} columns, "
        f"{max(p.size - len(free_columns), 0)} FE runs{f' on {comm.size} ranks' if comm.size > 1 else ''})")
    steps = problem.rel_step * problem.scales
    Jm, fd_runs = parallel_fd_jacobian(problem.model.model, p, steps, problem.lower, problem.upper, f_opt, comm,
                                       free_columns, log=say)
    optimizer = {"method": "defect correction of the closed-form model by FE runs (calibration.fe_refine)",
                 "fe_iterations": history, "cost": cost, "tolerance_in_std": tol, "status": 0,
                 "message": "converged" if history and history[-1]["change_in_std"] < tol else
                 "stopped (FE cost rose or run limit)",
                 "jacobian": f"FE forward differences at the optimum (rel_step {problem.rel_step:g})"}
    res = summarise(problem, p, noise, optimizer, x0, t0, model_jacobian=Jm)
    res.optimizer["fe_runs"] = {"defect_correction": len(history) + 1, "jacobian": fd_runs}
    if not math.isfinite(cost):
        raise RuntimeError("the FE test gave a non-finite cost at the optimum")
    return res
