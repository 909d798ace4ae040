"""Double-dome benchmark: [0/90/0] woven stack, blank holder, full stroke (issue 3).

Runs ``demos/double_dome.toml`` (5 mm elements) on 1 and 2 ranks, then a mesh series on
2 ranks, and prints DOFs, increments, Newton iterations per increment, assembly vs solve
time, wall time, the 1- vs 2-rank agreement and the fitted exponent p of wall ~ DOFs^p.
Target: the 5 mm case in at most 120 s wall on 2 ranks of this 2-core machine (seed 000
reports 1.5-2.5 h for this class of run in AniForm on a quad-core Xeon).

Run: ``.venv/bin/python benchmarks/double_dome.py [--sizes 12.5 10 7.5 5] [--ranks 1 2]``.
The full default set takes long (every size is a full-stroke run); ``--quick`` runs only
the 5 mm case on 2 ranks (it does not finish in reasonable time today, see
``benchmarks/DOUBLE_DOME.md``); ``--reference 20 --sizes 25 20 15 10`` is the set that
finishes today, in about 20 min (the rank comparison on the 20 mm mesh; 10 mm takes most of it).
"""

import argparse
from pathlib import Path

from _harness import compare_ranks, fitted_exponent, run_table

REPO = Path(__file__).resolve().parent.parent


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=float, nargs="+", default=[12.5, 10.0, 7.5, 5.0],
                   help="element sizes (mm) of the mesh series (run on the largest --ranks)")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="ranks compared on the --reference mesh")
    p.add_argument("--case", default=str(REPO / "demos" / "double_dome.toml"))
    p.add_argument("--reference", type=float, default=5.0,
                   help="element size (mm) of the 1 vs 2 rank comparison (the benchmark: 5)")
    p.add_argument("--quick", action="store_true", help="only the 5 mm case on 2 ranks")
    args = p.parse_args()
    if args.quick:
        args.sizes, args.ranks, args.reference = [5.0], [2], 5.0
    n_max = max(args.ranks)
    ref = args.reference
    print(f"== {ref:g} mm, {' vs '.join(map(str, args.ranks))} ranks ==")
    rows = run_table([ref], args.ranks, args.case)
    compare_ranks(rows, ref)
    series = [r for r in rows if r["ranks"] == n_max]
    others = [h for h in args.sizes if abs(h - ref) > 1e-9]
    if others:
        print(f"\n== mesh series on {n_max} ranks ==")
        series += run_table(others, [n_max], args.case)
    series = [r for r in series if r.get("status") == "complete"]  # the fit needs full strokes
    series.sort(key=lambda r: r["dofs"])
    if len(series) > 1:
        p_run = fitted_exponent([r["dofs"] for r in series], [r["wall_time_s"] for r in series])
        p_its = fitted_exponent([r["dofs"] for r in series], [r["newton_iterations"] for r in series])
        print(f"\nfitted exponent: run wall ~ DOFs^{p_run:.2f}; Newton iterations ~ DOFs^{p_its:.2f}")
    five = [r for r in series if abs(r["h"] - 5.0) < 1e-9]
    if five:
        w = five[0]["total_wall_s"]
        print(f"5 mm on {n_max} ranks: {w:.1f} s wall including start-up (target <= 120 s): "
              f"{'met' if w <= 120 else 'NOT met'}")


if __name__ == "__main__":
    main()
