"""Double-dome benchmark on 2 ranks: the explicit driver at production mesh size, the implicit
reference beside it, and the mesh series.

Runs (each a fresh ``mpirun -n 2`` process, start-up included in ``total_wall_s``):

1. the 5 mm [0/90/0] woven stack (``demos/double_dome.toml``, 37,179 DOFs) with
   ``[solver] scheme = "explicit"``, full stroke;
2. the 5 mm [45/90/45] stack (``demos/double_dome_45_90_45.toml``), explicit;
3. the 10 mm [0/90/0] implicit reference (Newton), for the side-by-side figures;
4. the explicit mesh series 20 / 10 / 7.5 / 5 mm [0/90/0] and the fitted exponent p of
   wall ~ DOFs^p (the 5 mm run of 1. is reused).

Prints DOFs, steps, stable step, mass scaling, ms per step (force evaluation, force control of
the holder, the rest), the largest kinetic/internal energy ratio, the work balance, the final
implicit equilibrium check and the wall time of each; writes
``results/benchmarks/double_dome.json`` (one entry per run with at least ``status``, ``wall_s``,
``ranks``, ``dofs``, ``stroke_mm``, ``kinetic_to_internal_max``, ``equilibrium_residual_N``).

Targets on 2 ranks of the 2-core machine: 5 mm [0/90/0] full stroke <= 10 min (the goal beyond:
<= 2 min); wall time growing no faster than DOFs^1.5 over the series.

    .venv/bin/python benchmarks/double_dome.py             # everything (about an hour)
    .venv/bin/python benchmarks/double_dome.py --only 1    # the 5 mm [0/90/0] explicit run alone
    .venv/bin/python benchmarks/double_dome.py --series 20 10 --only 4
"""

import argparse
import time
from pathlib import Path

from _harness import fitted_exponent, run_case

from drape_fenicsx import jsonio

REPO = Path(__file__).resolve().parent.parent
DEMOS = REPO / "demos"
EXPLICIT = {"solver.scheme": "explicit", "solver.explicit.mass_scaling": 1000.0}


def entry(label, h, scheme, s, ranks=2) -> dict:
    e = s.get("explicit") or {}
    return {"run": label, "element_size_mm": h, "scheme": scheme, "status": s.get("status"),
            "wall_s": s.get("total_wall_s"), "wall_stepping_s": s.get("wall_time_s"), "ranks": ranks,
            "dofs": s.get("dofs"), "stroke_mm": s.get("stroke_mm"),
            "kinetic_to_internal_max": s.get("kinetic_to_internal_max"),
            "equilibrium_residual_N": s.get("equilibrium_residual_N"),
            "steps": e.get("steps"), "increments": s.get("increments"), "newton_iterations": s.get("newton_iterations"),
            "mass_scaling": e.get("mass_scaling"), "stable_time_step_s": e.get("stable_time_step_s"),
            "ms_per_step": e.get("ms_per_step"), "energy_balance_error": (e.get("energy") or {}).get("balance_error"),
            "equilibrium_check": e.get("equilibrium_check"), "max_shear_angle_deg": s.get("max_shear_angle_deg"),
            "draw_in_max_mm": s.get("draw_in_max_mm"), "punch_force_max_N": (s.get("peak_tool_forces_N") or {}).get("punch"),
            "max_penetration_over_thickness": s.get("max_penetration_over_thickness"),
            "stroke_force_limit": s.get("stroke_force_limit")}


def show(r: dict) -> None:
    f = lambda v, spec=".3g": "n/a" if v is None else format(v, spec)  # noqa: E731
    print(f"\n[{r['run']}] {r['element_size_mm']:g} mm, {r['scheme']}, {r['ranks']} ranks: {r['status']}, "
          f"stroke {f(r['stroke_mm'], '.1f')} mm, {r['dofs']} DOFs", flush=True)
    stop = r.get("stroke_force_limit") or {}
    if stop.get("reached"):
        print(f"  the stroke stopped at the press force limit {stop['limit_N']:.4g} N "
              f"(punch {stop['force_N']:.4g} N at {stop['stroke_mm']:.2f} mm)")
    print(f"  wall {f(r['wall_s'], '.1f')} s in all ({f(r['wall_stepping_s'], '.1f')} s stepping); max shear "
          f"{f(r['max_shear_angle_deg'], '.2f')} deg, draw-in max {f(r['draw_in_max_mm'], '.2f')} mm")
    if r["scheme"] == "explicit":
        ms = r["ms_per_step"] or {}
        total = ms.get("step")  # the whole step: forces, force control and the update
        rest = None if total is None else total - ms.get("forces", 0.0) - ms.get("force_control", 0.0)
        dt = r["stable_time_step_s"] or {}
        eq = r["equilibrium_check"] or {}
        print(f"  {r['steps']} steps, mass scaling x{f(r['mass_scaling'], 'g')}, stable step {f(dt.get('min'))}"
              f" .. {f(dt.get('first'))} s; ms per step {f(total)} (forces {f(ms.get('forces'))}, holder force "
              f"control {f(ms.get('force_control'))}, update and bookkeeping {f(rest)})")
        print(f"  kinetic/internal max {f(r['kinetic_to_internal_max'])}, work balance error "
              f"{f(r['energy_balance_error'])}, penetration/thickness {f(r['max_penetration_over_thickness'])}")
        print(f"  equilibrium check: converged {eq.get('converged')}, {eq.get('newton_iterations')} Newton, residual "
              f"{f(eq.get('residual_before_N'))} -> {f(eq.get('residual_after_N'))} N, max shear "
              f"{f(eq.get('max_shear_change_deg'), '+.3g')} deg, draw-in {f(eq.get('draw_in_max_change_mm'), '+.3g')} mm")
        low = eq.get("lowest_residual_state")
        if low and not eq.get("converged"):
            print(f"  lowest residual of the continuation {f(low['residual_N'])} N, at a state that changes the max "
                  f"shear by {f(low.get('max_shear_change_deg'), '+.3g')} deg and the draw-in by "
                  f"{f(low.get('draw_in_max_change_mm'), '+.3g')} mm (largest nodal move "
                  f"{f(low.get('max_displacement_change_mm'))} mm)")
    else:
        print(f"  {r['increments']} increments, {r['newton_iterations']} Newton iterations")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", type=int, nargs="+", default=[1, 2, 3, 4], help="which runs (1-4, see above)")
    p.add_argument("--fine", type=float, default=5.0, help="element size (mm) of runs 1 and 2")
    p.add_argument("--reference", type=float, default=10.0, help="element size (mm) of the implicit run 3")
    p.add_argument("--series", type=float, nargs="+", default=[20.0, 10.0, 7.5, 5.0], help="sizes of run 4")
    p.add_argument("--out", default=str(REPO / "results" / "benchmarks" / "double_dome.json"))
    args = p.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    entries = []

    def record(label, h, scheme, case, changes):
        t0 = time.perf_counter()
        try:
            s = run_case(2, h, case, timeout_s=3 * 3600, changes=changes)
        except RuntimeError as err:  # a failed run is a result too
            s = {"status": f"failed: {str(err)[-300:]}", "total_wall_s": time.perf_counter() - t0}
        r = entry(label, h, scheme, s)
        entries.append(r)
        show(r)
        out.write_text(jsonio.dumps({"runs": entries}, indent=2))  # after every run
        return r

    fine = None
    if 1 in args.only:
        fine = record("[0/90/0] explicit", args.fine, "explicit", DEMOS / "double_dome.toml", EXPLICIT)
    if 2 in args.only:
        record("[45/90/45] explicit", args.fine, "explicit", DEMOS / "double_dome_45_90_45.toml", EXPLICIT)
    if 3 in args.only:
        record("[0/90/0] implicit reference", args.reference, "implicit", DEMOS / "double_dome.toml",
               {"solver.scheme": "implicit"})
    if 4 in args.only:
        series = [fine] if fine is not None and args.fine in args.series else []
        for h in args.series:
            if fine is None or h != args.fine:
                series.append(record("[0/90/0] explicit series", h, "explicit", DEMOS / "double_dome.toml", EXPLICIT))
        done = sorted((r for r in series if r["status"] == "complete"), key=lambda r: r["dofs"])
        if len(done) > 1:
            pw = fitted_exponent([r["dofs"] for r in done], [r["wall_stepping_s"] for r in done])
            print("\nmesh series (explicit, 2 ranks): " + ", ".join(
                f"{r['element_size_mm']:g} mm {r['dofs']} DOFs {r['wall_stepping_s']:.1f} s" for r in done))
            print(f"fitted exponent: stepping wall ~ DOFs^{pw:.2f} (target <= 1.5)")
            entries.append({"run": "series fit", "status": "complete", "exponent": pw, "ranks": 2,
                            "wall_s": None, "dofs": None, "stroke_mm": None, "kinetic_to_internal_max": None,
                            "equilibrium_residual_N": None})
    if fine is not None and fine["status"] == "complete":
        w = fine["wall_s"]
        print(f"\n{args.fine:g} mm [0/90/0] explicit on 2 ranks: {w:.0f} s in all; target <= 600 s "
              f"{'met' if w <= 600 else 'NOT met'}, goal <= 120 s {'met' if w <= 120 else 'not met'}")
    out.write_text(jsonio.dumps({"runs": entries}, indent=2))
    print(f"\nwritten {out}")


if __name__ == "__main__":
    main()
