"""Shared driver of the forming benchmarks: one case file, several element sizes and ranks.

Each run is a fresh ``mpirun -n R python <worker>`` process, so start-up (imports, mesh
generation, JIT compilation from the cache) is part of the measured total, as a user sees it.
The worker prints one ``RESULT {json}`` line: the run summary plus ``total_wall_s``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

WORKER = r"""
import json, sys, time
t0 = time.perf_counter()
import drape_fenicsx
from mpi4py import MPI
from drape_fenicsx.case import load_case
from drape_fenicsx.case.build import build_simulation
extra = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
case = load_case(sys.argv[1]).updated({"mesh.element_size_mm": float(sys.argv[2]),
                                       "output": {"directory": sys.argv[3], "png": False, "vtx": False},
                                       **extra.get("changes", {})})
# per_ply=False: the per-ply report and export are post-processing, not solver cost
sim = build_simulation(case, MPI.COMM_WORLD, progress=False, per_ply=False)
from drape_fenicsx.errors import ConvergenceError
t1 = time.perf_counter()
try:
    s = sim.run()
    s["status"] = "complete"
except ConvergenceError:  # report how far it got instead of nothing
    s = sim.summary(time.perf_counter() - t1)
    s["status"] = "STOPPED"
if extra.get("lines"):  # shear along lines of the flat blank (postprocess/lines.py)
    from drape_fenicsx.postprocess.lines import shear_along_lines
    prof = shear_along_lines(sim.model, extra["lines"])
    if prof is not None:
        s["shear_lines"] = {k: {n: [None if v != v else float(v) for v in arr] for n, arr in p.items()}
                            for k, p in prof.items()}
key = f"{sim.stroke_tool}_force_N" if sim.stroke_tool else None
if key and sim.history:  # the stroke tool's force at half the final stroke, from the history
    import numpy as np
    st = np.array([r["stroke_mm"] for r in sim.history])
    s["stroke_force_at_half_stroke_N"] = float(np.interp(0.5 * st[-1], st, [r[key] for r in sim.history]))
s["total_wall_s"] = time.perf_counter() - t0
if MPI.COMM_WORLD.rank == 0:
    print("RESULT " + json.dumps(s, default=str))
"""

HEADER = (f"{'h [mm]':>7} {'ranks':>5} {'DOFs':>7} {'incr':>5} {'cut':>4} {'Newton':>6} {'N/incr':>6} "
          f"{'resid [s]':>9} {'Jac [s]':>8} {'lin.solve [s]':>13} {'run [s]':>8} {'total [s]':>9} {'max shear':>9} {'stroke [mm]':>11} status")


def run_case(np_: int, size: float, case, timeout_s: float = 7200.0, changes: dict | None = None,
             lines: dict | None = None) -> dict:
    """Run ``case`` with element size ``size`` (mm) on ``np_`` ranks; return its summary.

    changes: further case overrides (dotted keys); lines: {name: (start, end)} in the flat blank
    (mm) along which the summary gets the shear angle per ply (``shear_lines``)."""
    mpirun = Path(sys.executable).with_name("mpirun")
    with tempfile.TemporaryDirectory() as tmp:
        worker = Path(tmp) / "worker.py"
        worker.write_text(WORKER)
        cmd = [str(mpirun), "-n", str(np_), sys.executable, str(worker), str(case), str(size), tmp,
               json.dumps({"changes": changes or {}, "lines": lines or {}})]
        env = dict(os.environ, OMP_NUM_THREADS="1")
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout_s)
        line = next((ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")), None)
        if line is None:
            raise RuntimeError(f"run h={size} ranks={np_} failed:\n" + res.stdout[-2000:] + res.stderr[-2000:])
        return json.loads(line[7:])


def row(h: float, n: int, s: dict) -> str:
    t = s["timings_s"]
    lin = t["solve"] - t["residual"] - t["jacobian"]  # the rest of the Newton solve: LU + updates
    per = s["newton_iterations"] / max(s["increments"], 1)
    return (f"{h:7.2f} {n:5d} {s['dofs']:7d} {s['increments']:5d} {s['cutbacks']:4d} {s['newton_iterations']:6d} "
            f"{per:6.1f} {t['residual']:9.2f} {t['jacobian']:8.2f} {lin:13.2f} {s['wall_time_s']:8.2f} "
            f"{s['total_wall_s']:9.2f} {s['max_shear_angle_deg']:9.2f} {s['stroke_mm']:11.1f} {s.get('status', '')}")


def fitted_exponent(dofs, walls) -> float:
    """Least-squares slope of log(wall) against log(DOFs): wall ~ DOFs^p."""
    if len(dofs) < 2:
        return math.nan
    return float(np.polyfit(np.log(np.asarray(dofs, float)), np.log(np.asarray(walls, float)), 1)[0])


def run_table(sizes, ranks, case) -> list[dict]:
    """Run every (size, ranks) pair, print one table row each, return the summaries."""
    print(HEADER, flush=True)
    rows = []
    for h in sizes:
        for n in ranks:
            s = run_case(n, h, case)
            rows.append({"h": h, "ranks": n, **s})
            print(row(h, n, s), flush=True)
    print("('run' = stepping loop; 'total' includes imports, mesh generation and JIT compilation; "
          "'lin.solve' = Newton time outside assembly, mostly MUMPS LU)")
    return rows


def compare_ranks(rows, h: float, keys=("max_shear_angle_deg", "draw_in_max_mm")) -> None:
    """Print the 1-rank vs 2-rank differences of the summary figures at element size h."""
    by = {r["ranks"]: r for r in rows if abs(r["h"] - h) < 1e-9}
    if 1 in by and 2 in by:
        for k in keys:
            a, b = by[1][k], by[2][k]
            print(f"{k}: 1 rank {a:.6g}, 2 ranks {b:.6g}, relative difference {abs(a - b) / max(abs(a), 1e-30):.2e}")
        print(f"speed-up 1 -> 2 ranks (run): {by[1]['wall_time_s'] / by[2]['wall_time_s']:.2f}")
