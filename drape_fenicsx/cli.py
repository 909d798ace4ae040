"""Command line: ``drape run case.toml`` (also ``python -m drape_fenicsx run case.toml``).

Run in parallel with ``mpirun -n 2 drape run case.toml``. ``drape compare RUN_A RUN_B``
compares two results folders (figures and the differences of their summaries);
``drape --version`` prints the versions of drape_fenicsx and of the DOLFINx build in use.
``--set KEY=VALUE`` changes a case key for one run or check (``Case.updated``).

Every fault ends the same way on every rank (``drape_fenicsx.faults``): one message (by rank
0), ``status.json`` of the run ``failed`` with it where the disk allows, the same exit code on
every rank (``EXIT_CODES``), no rank left waiting.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


EXIT_CODES = """exit codes:
  0    done
  1    internal error (a bug; the traceback is printed)
  2    input error: the message names the file, the key and the allowed values
  3    stopped: an increment did not converge down to solver.min_increment_s
       (the converged increments, a report and status.json "failed" are kept)
  4    I/O error: the results folder cannot be created or written (read-only, full disk,
       permissions), or an input file cannot be read or decoded
  5    the results folder is used by another run (its run.lock names the pid and host)
  130  interrupted by SIGINT (Ctrl-C), 143 by SIGTERM: stopped at an increment boundary with a
       checkpoint and status.json "interrupted"; continue with: drape run CASE --resume
"""

PATHS = ("Relative paths inside a case file (STL tools, temperature CSV, [output] directory) are "
         "relative to the folder of the case file; the default results folder is results/<name> "
         "next to the case file. Paths given on the command line are relative to the working directory.")


def _parser():
    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(
        prog="drape", formatter_class=fmt,
        description="Forming (draping) simulation of composite plies with FEniCSx. Units: mm, N, s, MPa, deg C.",
        epilog="examples:\n"
               "  drape check demos/double_dome.toml --set mesh.element_size_mm=20\n"
               "  mpirun -n 2 drape run demos/double_dome.toml --set mesh.element_size_mm=20\n"
               "  drape run my_case.toml --resume          (after an interrupt or a crash)\n"
               "  drape compare results/a results/b\n\n" + EXIT_CODES)
    p.add_argument("--version", action="store_true", help="print the versions of drape_fenicsx, DOLFINx, PETSc, "
                   "gmsh and Python, and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    set_help = ("change one case key for this run, validated like the file; KEY is a dotted path "
                "(mesh.element_size_mm, process.stroke_mm, tools.punch.motion.speed_mm_s: a list entry by "
                "its name or index, e.g. plies.0.thickness_mm), VALUE a TOML value (20, true, \"text\", "
                "[0.0, 90.0]); repeat for several keys")
    r = sub.add_parser("run", formatter_class=fmt, help="run a forming case file (TOML)",
                       description="Run a forming case: increments over the stroke, results folder with "
                                   "status.json, history.csv, per-ply VTU/PVD/STL, report.html, summary.json. "
                                   "In parallel: mpirun -n 2 drape run CASE.\n\n" + PATHS,
                       epilog=EXIT_CODES)
    r.add_argument("case", help="case file (.toml)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    r.add_argument("--output", "-o", help="results folder (default: [output] directory of the case, else "
                   "results/<name> next to the case file)")
    r.add_argument("--no-progress", action="store_true",
                   help="print only the final lines (default: a progress bar on a terminal, one line per "
                        "increment otherwise)")
    r.add_argument("--resume", action="store_true",
                   help="continue from the newest intact checkpoint in the results folder (written every "
                        "[output] checkpoint_every increments and when interrupted); the case must be the "
                        "same, [output] and [solver] may change")
    c = sub.add_parser("check", formatter_class=fmt, help="validate a case file: verdict, mesh size, time estimate",
                       description="Validate a case file without running it: every key, the references between "
                                   "tables, the blank mesh and the tools' start (a tool surface inside the blank "
                                   "is refused). Prints a one-line verdict, the element and DOF counts and a "
                                   "rough run-time estimate.\n\n" + PATHS, epilog=EXIT_CODES)
    c.add_argument("case", help="case file (.toml)")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    c.add_argument("--print", action="store_true", dest="dump", help="also print the parsed case (JSON, with "
                   "every default filled in)")
    _add_calibrate(sub)
    _add_diagnose(sub)
    _add_virtual_test(sub)
    m = sub.add_parser("compare", help="compare two results folders: force vs stroke, shear, draw-in, and the "
                       "differences of their summaries")
    m.add_argument("run_a", help="results folder of run A (with summary.json or status.json)")
    m.add_argument("run_b", help="results folder of run B")
    m.add_argument("--output", "-o", help="output folder (default results/compare_<A>_vs_<B>)")
    m.add_argument("--all", action="store_true", help="also list bookkeeping keys (versions, timings, digests)")
    return p


def parse_set(items, file=None) -> dict:
    """``["mesh.element_size_mm=20", ...]`` -> {key: value}; a value is read as TOML (a bare word
    that is not TOML is taken as a string)."""
    import tomllib

    from drape_fenicsx.errors import CaseError

    out = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise CaseError(file, "--set", f"{item!r} is not KEY=VALUE", "e.g. --set mesh.element_size_mm=20")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out[key] = value
    return out


def load(path, sets):
    """The case of ``path`` with the ``--set`` changes (validated like the file)."""
    from drape_fenicsx.case import load_case

    case = load_case(path)
    return case.updated(parse_set(sets, case.file)) if sets else case


def _version() -> str:
    from drape_fenicsx import __version__
    from drape_fenicsx.output import git_commit, versions

    v = versions()
    commit = git_commit()
    extra = ", ".join(f"{k} {v[k]}" for k in ("dolfinx", "petsc4py", "gmsh", "python", "backend") if k in v)
    return f"drape_fenicsx {__version__}" + (f" (git {commit[:10]})" if commit else "") + f"; {extra}"


CALIBRATE_HELP = """\
Fit a material law to measured curves with the virtual test in the loop, and write a card.

The test file (TOML) names the virtual test ([test] type = bias_extension | picture_frame |
moment_curvature, the specimen size), the base material ([materials.<name>]), the law to fit
([fit] law = shear_table | shear_polynomial | softening_bending) and the CSV columns ([data]);
paths in it are relative to the test file. For bias extension, [fit] force_offset = true fits
a preload, slip = true a clamp slip compliance (needs a second specimen size: [[specimens]]).
The FE fit starts from the closed-form pin-joint fit and is refined with a few FE runs
([fit] method = "fe_refine"); under mpirun the FE Jacobian columns run in parallel.

Writes card.toml (material card + [characterisation] test terms), report.json, fit.png,
correlation.png, law.png. Example (sample data in demos/data):
  drape calibrate demos/calibration_twintex_bias.toml -o results/calibration/twintex
  drape calibrate demos/calibration_twintex_two_sizes.toml
See README.md, section "Calibration and diagnosis".
"""

DIAGNOSE_HELP = """\
Model-discrepancy diagnosis: calibrate a baseline model to recordings, locate where it misfits,
name the missing physics (mechanism, then law) or report an unexplained discrepancy, refit
and judge the result on held-out recordings.

The case file (TOML) sets [diagnosis] test = friction_rig | bias_extension | cantilever |
forming, the baseline options ([model], e.g. a calibrated card = "card.toml"), and optional
[output] directory; paths are relative to the case file. Recordings are CSV files with TOML
sidecars (format drape-recording v1). Without a [noise] table the noise level is estimated.
Conditions each test accepts in a curve's conditions table (any other name is an input error):
  friction_rig    pressure_MPa (required), temperature_C, relative_angle_deg; x = speed_mm_s
  bias_extension  width_mm, height_mm, speed_mm_s, temperature_C; x = crosshead displacement (mm)
  cantilever      overhang_mm, temperature_C, areal_weight_g_m2; x = arc length s from the clamp (mm),
                  y = downward deflection (mm)
  forming         punch_speed_mm_s (required), T_centre_C, T_edge_C
Complete examples per test: README.md, section "Calibration and diagnosis" (the diagnosis guide).

Writes verdict.json, report.md, report.html and figures. Example:
  drape diagnose demos/diagnose_friction.toml --recordings demos/recordings_friction
  drape diagnose demos/diagnose_hemisphere.toml --recordings results/diagnosis/recordings_forming_rate
"""

VIRTUAL_HELP = """\
Run a virtual characterisation test (the forming engine) with a material card and write the
curve as CSV. The card is what drape calibrate writes: the bias-extension test applies its
force offset and clamp slip ([characterisation] table) unless --no-test-terms.
Examples:
  drape virtual-test bias-extension results/calibration/twintex/card.toml --width-mm 115 \\
        --height-mm 230 --to-mm 40 -o bias_115x230.csv
  drape virtual-test cantilever card.toml --length-mm 200 --width-mm 25 --areal-weight-g-m2 743 -o midline.csv
  drape virtual-test friction-rig law.toml --pressures-MPa 0.05 0.1 --speeds-mm-s 1 5 10 -o rig.csv
"""


def _add_calibrate(sub):
    k = sub.add_parser("calibrate", help="fit a material law to measured curves (virtual test in the loop)",
                       description=CALIBRATE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog=EXIT_CODES)
    k.add_argument("test", help="calibration file (.toml): [test], [data], [fit], [materials.<name>]")
    k.add_argument("--data", help="measured curve (CSV with a header line); default: [data] file of the test file")
    k.add_argument("--output", "-o", help="output folder (default results/calibration/<name>)")
    k.add_argument("--quiet", "-q", action="store_true", help="no progress lines")


def _add_diagnose(sub):
    g = sub.add_parser("diagnose", help="model-discrepancy diagnosis against recordings (report + JSON verdict)",
                       description=DIAGNOSE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog=EXIT_CODES)
    g.add_argument("case", help="diagnose case file (.toml): [diagnosis], [model], [output]")
    g.add_argument("--recordings", help="folder of recordings (CSV + TOML sidecars); default: "
                                        "[diagnosis] recordings of the case file")
    g.add_argument("--output", "-o", help="output folder (default: [output] directory, else results/diagnosis/<name>)")


def _add_virtual_test(sub):
    v = sub.add_parser("virtual-test", help="run a virtual test with a material card and write the curve",
                       description=VIRTUAL_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    tests = v.add_subparsers(dest="virtual_test", required=True)

    def common(t, card_help="material card (card.toml written by drape calibrate)"):
        t.add_argument("card", help=card_help)
        t.add_argument("--output", "-o", required=True, help="CSV file to write")
        return t

    b = common(tests.add_parser("bias-extension", help="bias extension of a +-45 deg specimen"))
    b.add_argument("--width-mm", type=float, required=True, help="specimen width W (mm)")
    b.add_argument("--height-mm", type=float, required=True, help="specimen height H > W (mm)")
    b.add_argument("--to-mm", type=float, required=True, help="last crosshead displacement (mm)")
    b.add_argument("--points", type=int, default=30, help="points of the curve (default 30)")
    b.add_argument("--element-size-mm", type=float, help="crossed mesh size; must divide W and H (default ~W/30)")
    b.add_argument("--thickness-mm", type=float, help="ply thickness (default: the card's)")
    b.add_argument("--material", help="material of the card, if it holds several")
    b.add_argument("--no-test-terms", action="store_true", help="ignore the card's force offset and clamp slip")
    f = common(tests.add_parser("picture-frame", help="picture frame (rigid pin-jointed frame)"))
    f.add_argument("--side-mm", type=float, required=True, help="frame arm length = specimen side (mm)")
    f.add_argument("--to-mm", type=float, required=True, help="last crosshead displacement (mm)")
    f.add_argument("--points", type=int, default=20, help="points of the curve (default 20)")
    f.add_argument("--misalignment-deg", type=float, default=0.0, help="fibre misalignment (deg)")
    f.add_argument("--element-size-mm", type=float, help="mesh size (default side/20)")
    f.add_argument("--material", help="material of the card, if it holds several")
    c = common(tests.add_parser("cantilever", help="cantilever under its own weight (midline)"))
    c.add_argument("--length-mm", type=float, required=True, help="overhang L (mm)")
    c.add_argument("--width-mm", type=float, required=True, help="strip width (mm)")
    c.add_argument("--areal-weight-g-m2", type=float, required=True, help="areal weight (g/m^2)")
    c.add_argument("--element-size-mm", type=float, help="mesh size (default L/40)")
    c.add_argument("--increments", type=int, default=10, help="gravity ramp increments (default 10)")
    c.add_argument("--material", help="material of the card, if it holds several")
    r = common(tests.add_parser("friction-rig", help="pull-through friction rig"),
               card_help="TOML file with an [interface] table (keys of a tool's interface in a case file)")
    r.add_argument("--pressures-MPa", type=float, nargs="+", required=True, help="contact pressures (MPa)")
    r.add_argument("--speeds-mm-s", type=float, nargs="+", required=True, help="pull speeds (mm/s)")
    r.add_argument("--temperatures-C", type=float, nargs="+", default=[20.0], help="temperatures (deg C)")
    r.add_argument("--length-mm", type=float, default=40.0, help="strip length = contact length (mm)")
    r.add_argument("--strip-width-mm", type=float, default=12.0, help="strip width (mm)")


def _virtual_test(args, comm):
    from drape_fenicsx.characterisation import virtual_test as vt

    t = args.virtual_test
    if t == "bias-extension":
        kw = dict(card=args.card, width_mm=args.width_mm, height_mm=args.height_mm, to_mm=args.to_mm,
                  material=args.material, points=args.points, element_size_mm=args.element_size_mm,
                  thickness_mm=args.thickness_mm, test_terms=not args.no_test_terms)
    elif t == "picture-frame":
        kw = dict(card=args.card, side_mm=args.side_mm, to_mm=args.to_mm, material=args.material,
                  points=args.points, element_size_mm=args.element_size_mm, misalignment_deg=args.misalignment_deg)
    elif t == "cantilever":
        kw = dict(card=args.card, length_mm=args.length_mm, width_mm=args.width_mm,
                  areal_weight_g_m2=args.areal_weight_g_m2, material=args.material,
                  element_size_mm=args.element_size_mm, increments=args.increments)
    else:
        kw = dict(card=args.card, pressures_MPa=args.pressures_MPa, speeds_mm_s=args.speeds_mm_s,
                  temperatures_C=args.temperatures_C, length_mm=args.length_mm, width_mm=args.strip_width_mm)
    out = vt.run(t, args.output, comm, **kw)
    if comm.rank == 0:
        for line in out["comments"]:
            print(line)
        print(f"curve ({len(next(iter(out['columns'].values())))} points) in {out['output']}")
    return 0


def main(argv=None) -> int:
    """The ``drape`` command; returns its exit code (module ``faults``: every rank returns the
    same one, a fault is reported once). From the command line (``argv`` None) a failed run ends
    the process with ``os._exit`` once its status is written: the destructors of half-written
    ADIOS2 series would otherwise abort it on a full disk."""
    from mpi4py import MPI

    from drape_fenicsx import faults

    parser = _parser()
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.version:
        if comm.rank == 0:
            print(_version())
        return 0
    if args.command is None:
        parser.error("a command is required (run, check, calibrate, diagnose, virtual-test, compare)")
    fault_comm = comm.Dup()  # the end-of-command agreement never mixes with the run's messages
    err = None
    try:
        _command(args, comm)
    except BaseException as e:  # noqa: BLE001  (every outcome ends in faults.end_command)
        if isinstance(e, SystemExit) and not e.code:
            err = None
        else:
            err = e
    code = faults.end_command(comm, fault_comm, err)
    faults.current.update(dir=None, run_id=None)
    if code and argv is None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    fault_comm.Free()
    return code


def _command(args, comm):
    if args.command == "compare":
        if comm.rank == 0:
            from drape_fenicsx.postprocess.compare import compare_runs, print_differences

            out = compare_runs(args.run_a, args.run_b, args.output, everything=args.all)
            print_differences(out["differences"])
            print(f"figures and compare.html in {out['directory']}")
        return
    if args.command == "check":
        from drape_fenicsx.case.check import check_case

        case = load(args.case, args.set)
        report = check_case(case, comm)
        if comm.rank == 0:
            if args.dump:
                print(json.dumps(case.model_dump(mode="json"), indent=2))
            print(report)
        return
    if args.command == "calibrate":
        from drape_fenicsx.calibration.run import calibrate_file

        out = calibrate_file(args.test, args.data, args.output, comm, progress=not args.quiet)
        if comm.rank == 0:
            st = out["result"].dataset_stats
            print("done: " + "; ".join(f"R^2 = {s['r2']:.5f}, RMS = {s['rms']:.4g}" for s in st)
                  + f"; card, report and plots in {out['output']}")
        return
    if args.command == "diagnose":
        from drape_fenicsx.diagnosis.run import diagnose_file

        out = diagnose_file(args.case, args.recordings, args.output, comm)
        if comm.rank == 0:
            print(f"{out['diagnosis'].verdict['message']}; report and verdict.json in {out['output']}")
        return
    if args.command == "virtual-test":
        _virtual_test(args, comm)
        return
    from drape_fenicsx.case.build import run_case

    summary = run_case(load(args.case, args.set), comm, args.output, progress=not args.no_progress,
                       resume=args.resume)
    if comm.rank == 0:
        work = (f"{summary['explicit']['steps']} explicit steps" if summary.get("scheme") == "explicit"
                else f"{summary['newton_iterations']} Newton iterations")
        print(f"done: {summary['increments']} increments, {work}, "
              f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, wall {summary['wall_time_s']:.1f} s "
              f"of increments ({summary.get('wall_time_total_s', float('nan')):.1f} s in all)")
        stop = summary.get("stroke_force_limit") or {}
        if stop.get("reached"):
            print(f"the stroke stopped at the force limit of {stop['limit_N']:.4g} N: stroke tool force "
                  f"{stop['force_N']:.4g} N at {stop['stroke_mm']:.4g} mm")
        print(f"results in {summary['results_directory']}")


if __name__ == "__main__":
    sys.exit(main())
