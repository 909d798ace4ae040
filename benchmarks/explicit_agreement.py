"""Explicit vs implicit on the cases where the implicit solve finishes: the agreement table.

For every case and element size, the same case file runs twice on 2 ranks, with
``[solver] scheme = "implicit"`` (Newton, the reference) and ``"explicit"`` (central
differences, mass scaling x1000, final implicit equilibrium check), and the script prints and
writes (``benchmarks/EXPLICIT_AGREEMENT.md`` and ``results/benchmarks/explicit_agreement.json``):

* max shear angle difference (target <= 1.5 deg);
* RMS of the shear difference along the two symmetry lines of the flat blank (x = 0 and y = 0,
  every ply; target <= 2 deg);
* max draw-in difference (target <= 1 mm);
* punch force at half stroke, relative difference (target <= 5 %);
* wall times of both.

    .venv/bin/python benchmarks/explicit_agreement.py                        # all (about 45 min)
    .venv/bin/python benchmarks/explicit_agreement.py --cases hemisphere:10 double_dome:20
"""

import argparse
import json
import math
from pathlib import Path

from _harness import run_case

REPO = Path(__file__).resolve().parent.parent
LINES = {"double_dome": {"x=0": ((0.0, -125.0), (0.0, 125.0)), "y=0": ((-200.0, 0.0), (200.0, 0.0))},
         "hemisphere": {"x=0": ((0.0, -100.0), (0.0, 100.0)), "y=0": ((-100.0, 0.0), (100.0, 0.0))}}
TARGETS = {"max_shear_diff_deg": 1.5, "line_shear_rms_deg": 2.0, "draw_in_diff_mm": 1.0, "half_stroke_force_rel": 0.05}


def line_rms(a: dict, b: dict) -> float:
    diffs = []
    for line, pa in a.items():
        for ply, va in pa.items():
            if ply == "s_mm":
                continue
            for x, y in zip(va, b[line][ply]):
                if x is not None and y is not None:
                    diffs.append((x - y) ** 2)
    return math.sqrt(sum(diffs) / len(diffs)) if diffs else math.nan


def compare(name: str, h: float) -> dict:
    case = REPO / "demos" / f"{name}.toml"
    runs = {}
    for scheme in ("implicit", "explicit"):
        changes = {"solver.scheme": scheme}
        if scheme == "explicit":
            changes["solver.explicit.mass_scaling"] = 1000.0
        runs[scheme] = run_case(2, h, case, timeout_s=4 * 3600, changes=changes, lines=LINES[name])
    i, e = runs["implicit"], runs["explicit"]
    row = {"case": name, "element_size_mm": h, "dofs": i["dofs"],
           "status": f"{i.get('status')} / {e.get('status')}",
           "max_shear_implicit_deg": i["max_shear_angle_deg"], "max_shear_explicit_deg": e["max_shear_angle_deg"],
           "max_shear_diff_deg": abs(e["max_shear_angle_deg"] - i["max_shear_angle_deg"]),
           "line_shear_rms_deg": line_rms(i["shear_lines"], e["shear_lines"]),
           "draw_in_diff_mm": abs(e["draw_in_max_mm"] - i["draw_in_max_mm"]),
           "half_stroke_force_implicit_N": i["stroke_force_at_half_stroke_N"],
           "half_stroke_force_explicit_N": e["stroke_force_at_half_stroke_N"],
           "half_stroke_force_rel": abs(e["stroke_force_at_half_stroke_N"] / i["stroke_force_at_half_stroke_N"] - 1),
           "wall_implicit_s": i["total_wall_s"], "wall_explicit_s": e["total_wall_s"],
           "kinetic_to_internal_max": e.get("kinetic_to_internal_max"),
           "energy_balance_error": e["explicit"]["energy"]["balance_error"],
           "equilibrium_max_shear_change_deg": (e["explicit"].get("equilibrium_check") or {}).get("max_shear_change_deg")}
    return row


def table(rows) -> str:
    head = ("| case | h [mm] | DOFs | max shear impl / expl [deg] | diff [deg] | lines RMS [deg] | draw-in diff [mm] "
            "| F(half stroke) impl / expl [N] | rel. | KE/IE max | balance | wall impl / expl [s] |")
    out = [head, "|" + "---|" * 12]
    for r in rows:
        out.append(f"| {r['case']} | {r['element_size_mm']:g} | {r['dofs']} | {r['max_shear_implicit_deg']:.2f} / "
                   f"{r['max_shear_explicit_deg']:.2f} | {r['max_shear_diff_deg']:.2f} | {r['line_shear_rms_deg']:.2f} | "
                   f"{r['draw_in_diff_mm']:.2f} | {r['half_stroke_force_implicit_N']:.1f} / "
                   f"{r['half_stroke_force_explicit_N']:.1f} | {100 * r['half_stroke_force_rel']:.1f} % | "
                   f"{r['kinetic_to_internal_max']:.3f} | {r['energy_balance_error']:.1e} | "
                   f"{r['wall_implicit_s']:.0f} / {r['wall_explicit_s']:.0f} |")
    out.append("")
    out.append("Targets: " + ", ".join(f"{k} <= {v:g}" for k, v in TARGETS.items()) + ". Met: " + "; ".join(
        f"{r['case']} {r['element_size_mm']:g} mm: " + ", ".join(
            f"{k} {'yes' if r[k] <= v else 'NO'}" for k, v in TARGETS.items()) for r in rows))
    return "\n".join(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", nargs="+", default=["hemisphere:10", "double_dome:25", "double_dome:20",
                                                    "double_dome:15", "double_dome:10"], help="name:element size")
    p.add_argument("--md", default=str(REPO / "benchmarks" / "EXPLICIT_AGREEMENT.md"))
    args = p.parse_args()
    rows, failed = [], []
    out = REPO / "results" / "benchmarks" / "explicit_agreement.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    for item in args.cases:
        name, h = item.split(":")
        try:
            rows.append(compare(name, float(h)))
        except RuntimeError as err:  # a run that fails is reported, the others still run
            failed.append(f"{name} {h} mm: {str(err)[-400:]}")
            print(f"FAILED {failed[-1]}", flush=True)
            continue
        print(json.dumps(rows[-1]), flush=True)
        out.write_text(json.dumps(rows, indent=2))
    text = table(rows) + ("\n\nRuns that failed:\n\n" + "\n".join(f"* {f}" for f in failed) if failed else "")
    print(text)
    Path(args.md).write_text("# Explicit vs implicit: agreement on the cases the implicit solve finishes\n\n"
                             "Written by `benchmarks/explicit_agreement.py` (2 ranks; explicit: mass scaling x1000, "
                             "final implicit equilibrium check). Shear along the symmetry lines x = 0 and y = 0 of the "
                             "flat blank, every ply, 2 mm spacing; the punch force at half stroke is the implicit "
                             "increment value and the explicit interval average.\n\n" + text + "\n")


if __name__ == "__main__":
    main()
