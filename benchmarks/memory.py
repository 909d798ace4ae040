"""Memory of a long forming run: peak RSS and RSS after every increment; detects growth (leaks).

    .venv/bin/python benchmarks/memory.py                       # hemisphere, ~100 increments
    .venv/bin/python benchmarks/memory.py --case demos/double_dome.toml --element 15 --max-increment 0.1 \
        --max-increments 60
    .venv/bin/mpirun -n 2 .venv/bin/python benchmarks/memory.py --increments-only

Per increment it samples the resident set size (/proc/self/statm) and the number of live Python
objects (gc); peak RSS is getrusage's ru_maxrss. Growth is the least-squares slope of RSS over the
second half of the run (after the first-increment allocations: JIT, LU workspace, contact
patterns), reported in kB per increment, plus the total change over that half. A run counts as
growing when the slope would add more than 10 % of the steady RSS over 1000 increments (and more
than 1 MB over the second half). Prints the figures and writes them as JSON (--json).

Measured (2 cores shared, Dec 2026): serial runs are flat (hemisphere 8 mm, 102 increments:
+0.7 kB/increment; double dome 15 mm, 3 plies, 40 increments: no growth). On 2 ranks RSS grows
by ~150 kB/increment (~30 kB per MUMPS refactorisation and ~6 kB per Jacobian assembly in a
bare loop; none in serial, no PETSc garbage, no growth of Python objects): inside the parallel
MUMPS / MPI layers, not in drape_fenicsx's objects; ~0.15 GB per 1000 increments.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import drape_fenicsx  # noqa: E402,F401  (backend before dolfinx)
from mpi4py import MPI  # noqa: E402

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 2**20


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def slope(y) -> float:
    n = len(y)
    if n < 2:
        return 0.0
    xm, ym = (n - 1) / 2.0, sum(y) / n
    num = sum((i - xm) * (v - ym) for i, v in enumerate(y))
    den = sum((i - xm) ** 2 for i in range(n))
    return num / den


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default=str(REPO / "demos" / "hemisphere.toml"))
    ap.add_argument("--element", type=float, default=8.0, help="element size, mm")
    ap.add_argument("--stroke", type=float, default=None, help="stroke, mm (default: the case's)")
    ap.add_argument("--max-increment", type=float, default=0.04, help="s (small: many increments)")
    ap.add_argument("--max-increments", type=int, default=None, help="stop (normally) after this many")
    ap.add_argument("--no-vtx", action="store_true", help="no field output (default: as a real run)")
    ap.add_argument("--increments-only", action="store_true", help="print only the summary, not every increment")
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD

    from drape_fenicsx.case import load_case
    from drape_fenicsx.case.build import build_simulation

    case = load_case(args.case)
    changes = {"mesh.element_size_mm": args.element}
    if args.stroke is not None:
        changes["process.stroke_mm"] = args.stroke
        if case.tool(case.process.stroke_tool).motion.travel_mm is not None:
            changes[f"tools.{case.process.stroke_tool}.motion.travel_mm"] = args.stroke
    initial = min(case.solver.initial_increment_s, args.max_increment)
    changes.update({"solver.max_increment_s": args.max_increment, "solver.initial_increment_s": initial,
                    "solver.min_increment_s": min(case.solver.min_increment_s, initial)})
    out = comm.bcast(tempfile.mkdtemp(prefix="drape_mem_") if comm.rank == 0 else None)
    changes["output"] = {"directory": out, "png": False, "vtx": not args.no_vtx, "every": 1}
    rss0 = rss_mb()
    case = case.updated(changes)
    t0 = time.perf_counter()
    sim = build_simulation(case, comm, progress=False)
    rss_built = rss_mb()
    samples = []

    def sample(sim):
        samples.append((sim.increments, rss_mb(), len(gc.get_objects()), peak_mb()))
        if comm.rank == 0 and not args.increments_only:
            print(f"increment {sim.increments:4d}  t = {sim.model.time:7.4f} s  "
                  f"Newton {sim.history[-1]['newton_iterations']:2d}  "
                  f"RSS {samples[-1][1]:8.1f} MB  python objects {samples[-1][2]}", flush=True)
        if args.max_increments is not None and sim.increments >= args.max_increments:
            sim.control.t_end = sim.model.time  # ends the run here, with its usual outputs

    sim.on_accept.append(sample)
    summary = sim.run()
    wall = time.perf_counter() - t0
    rss = [s[1] for s in samples]
    objs = [s[2] for s in samples]
    half = rss[len(rss) // 2:]
    half_objs = objs[len(objs) // 2:]
    res = {
        "case": args.case, "element_mm": args.element, "ranks": comm.size,
        "increments": summary["increments"], "dofs": summary["dofs"], "wall_s": wall,
        "rss_start_mb": rss0, "rss_after_build_mb": rss_built,
        "rss_first_increment_mb": rss[0] if rss else None, "rss_last_increment_mb": rss[-1] if rss else None,
        "peak_rss_mb": peak_mb(),  # includes the end-of-run report (matplotlib / pyvista)
        "peak_rss_while_stepping_mb": samples[-1][3] if samples else None,
        "growth_second_half_mb": (half[-1] - half[0]) if half else 0.0,
        "slope_second_half_kb_per_increment": 1024.0 * slope(half),
        "python_objects_first_last": [objs[0], objs[-1]] if objs else None,
        "python_objects_slope_second_half": slope(half_objs),
    }
    # every rank's figures; the verdict uses the worst rank
    every = comm.gather(res)
    if comm.rank == 0:
        worst = max(every, key=lambda r: r["slope_second_half_kb_per_increment"])
        steady = worst["rss_last_increment_mb"] or 1.0
        leak_mb_per_1000 = worst["slope_second_half_kb_per_increment"] * 1000 / 1024.0
        leaking = leak_mb_per_1000 > 0.1 * steady and worst["growth_second_half_mb"] > 1.0
        python_leak = worst["python_objects_slope_second_half"] > 10.0
        print(f"\n{Path(args.case).name}: {res['increments']} increments, {res['dofs']} dofs, {comm.size} rank(s), "
              f"{wall:.1f} s")
        for r, e in enumerate(every):
            print(f"  rank {r}: RSS after build {e['rss_after_build_mb']:.1f} MB, first increment "
                  f"{e['rss_first_increment_mb']:.1f} MB, last {e['rss_last_increment_mb']:.1f} MB, "
                  f"peak {e['peak_rss_while_stepping_mb']:.1f} MB while stepping, {e['peak_rss_mb']:.1f} MB "
                  f"with the final report; second half: {e['growth_second_half_mb']:+.2f} MB, "
                  f"slope {e['slope_second_half_kb_per_increment']:+.1f} kB/increment; python objects "
                  f"{e['python_objects_first_last'][0]} -> {e['python_objects_first_last'][1]} "
                  f"({e['python_objects_slope_second_half']:+.1f}/increment)")
        print(f"  extrapolated growth: {leak_mb_per_1000:+.1f} MB per 1000 increments -> "
              f"{'GROWTH (leak?)' if leaking else 'no leak'}"
              + ("; live Python objects grow" if python_leak else "; no growth of live Python objects"))
        if args.json:
            Path(args.json).write_text(json.dumps({"ranks": every, "leaking": leaking,
                                                   "mb_per_1000_increments": leak_mb_per_1000}, indent=2))
        import shutil

        shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
