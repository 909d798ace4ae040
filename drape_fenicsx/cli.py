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
    k = sub.add_parser("calibrate", formatter_class=fmt, help="fit a material law to a measured curve",
                       description="Fit the parameters of a material law to a measured test curve (bias "
                                   "extension, picture frame, cantilever bending, friction rig) with the "
                                   "virtual test in the loop; writes a material card, a report and plots.",
                       epilog=EXIT_CODES)
    k.add_argument("test", help="calibration file (.toml): the test, the law to fit and its starting values")
    k.add_argument("--data", required=True, help="measured curve: CSV with a header line naming the columns")
    k.add_argument("--output", "-o", help="output folder (default results/calibration/<name>)")
    g = sub.add_parser("diagnose", formatter_class=fmt,
                       help="model-discrepancy diagnosis against recordings (report + JSON verdict)",
                       description="Compare a model with recorded tests (curves or scanned fields) and say "
                                   "which missing physics explains the discrepancy, if any.", epilog=EXIT_CODES)
    g.add_argument("case", help="diagnose case file (.toml)")
    g.add_argument("--recordings", required=True, help="folder of recordings: CSV files with TOML sidecars")
    g.add_argument("--output", "-o", help="output folder (default [output] directory or results/diagnosis/<name>)")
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
        parser.error("a command is required (run, check, calibrate, diagnose, compare)")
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

        out = calibrate_file(args.test, args.data, args.output, comm)
        if comm.rank == 0:
            st = out["result"].dataset_stats[0]
            print(f"done: R^2 = {st['r2']:.5f}, RMS = {st['rms']:.4g}; card, report and plots in {out['output']}")
        return
    if args.command == "diagnose":
        from drape_fenicsx.diagnosis.run import diagnose_file

        out = diagnose_file(args.case, args.recordings, args.output, comm)
        if comm.rank == 0:
            print(f"{out['diagnosis'].verdict['message']}; report and verdict.json in {out['output']}")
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
        print(f"results in {summary['results_directory']}")


if __name__ == "__main__":
    sys.exit(main())
