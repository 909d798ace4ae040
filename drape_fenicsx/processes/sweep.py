"""Parameter sweeps of a forming run, in parallel where cores allow, and the zeta plot of
the membrane-preforming report Figs. 25, 26 and 28 (wrinkling parameter against the control parameter).

``parameter_sweep(run_one, values, comm)`` splits ``comm`` into ``groups`` sub-communicators
(default: one per rank, at most one per value); group g runs values g, g + groups, ...
with ``run_one(value, subcomm) -> dict`` (a complete, independent forming run on that
sub-communicator: mesh, model and solver built on it), and every rank gets the results
in the order of ``values``. On 2 ranks with the default, two runs proceed at once; with
``groups=1`` every run uses all ranks. A run that raises reports ``{"error": ...}``
instead of stopping the sweep.
"""

from __future__ import annotations

import traceback

from mpi4py import MPI


def parameter_sweep(run_one, values, comm=MPI.COMM_WORLD, groups: int | None = None) -> list[dict]:
    values = list(values)
    n_groups = min(comm.size, max(len(values), 1)) if groups is None else max(1, min(int(groups), comm.size))
    color = comm.rank % n_groups
    sub = comm.Split(color, comm.rank)
    local = []
    try:
        for i in range(color, len(values), n_groups):
            try:
                res = dict(run_one(values[i], sub))
            except Exception as err:  # one failed run (e.g. divergence) must not stop the sweep
                res = {"error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc(limit=3)}
            res.setdefault("value", values[i])
            res["group"] = color
            res["ranks"] = sub.size
            if sub.rank == 0:
                local.append((i, res))
    finally:
        sub.Free()
    gathered = comm.allgather(local)
    out = [None] * len(values)
    for part in gathered:
        for i, res in part:
            out[i] = res
    return out


def plot_sweep(results, path, parameter_label: str, key: str = "zeta_per_mm", title: str = "",
               layer_labels=None):
    """zeta (or ``key``) against the swept value, one line per ply when ``key`` holds a list
    (the membrane-preforming report Figs. 25/26/28 style). Call on one rank. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ok = [r for r in results if r is not None and "error" not in r and key in r]
    x = np.array([r["value"] for r in ok], dtype=float)
    y = np.array([np.atleast_1d(r[key]) for r in ok], dtype=float)
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    if y.size:
        for j in range(y.shape[1]):
            label = layer_labels[j] if layer_labels else (f"ply {j}" if y.shape[1] > 1 else None)
            ax.plot(x, y[:, j], "o-", label=label)
        if y.shape[1] > 1 or layer_labels:
            ax.legend()
    ax.set_xlabel(parameter_label)
    ax.set_ylabel(r"wrinkling parameter $\zeta$ [1/mm]")
    ax.set_title(title or f"zeta vs {parameter_label}")
    ax.grid(True, alpha=0.3)
    ax.set_ylim(bottom=0.0)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
