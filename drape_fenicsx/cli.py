"""Command line: ``drape run case.toml`` (also ``python -m drape_fenicsx run case.toml``).

Run in parallel with ``mpirun -n 2 drape run case.toml``. ``drape compare RUN_A RUN_B``
compares two results folders (figures and the differences of their summaries);
``drape --version`` prints the versions of drape_fenicsx and of the DOLFINx build in use. Errors in the case file are
reported once (by rank 0) with the file, key and allowed range; every rank exits with
status 2, so no rank is left waiting.
"""

from __future__ import annotations

import argparse
import json
import sys


def _parser():
    p = argparse.ArgumentParser(prog="drape", description="FEniCSx forming simulation of composite plies")
    p.add_argument("--version", action="store_true", help="print the versions of drape_fenicsx, DOLFINx, PETSc, "
                   "gmsh and Python, and exit")
    sub = p.add_subparsers(dest="command")
    r = sub.add_parser("run", help="run a forming case file (TOML)")
    r.add_argument("case", help="case file (.toml)")
    r.add_argument("--output", "-o", help="results directory (default: [output] directory or results/<name>)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--resume", action="store_true",
                   help="continue from the last complete checkpoint in the results folder "
                        "(written every [output] checkpoint_every increments)")
    c = sub.add_parser("check", help="validate a case file and print the parsed case")
    c.add_argument("case")
    k = sub.add_parser("calibrate", help="fit a material law to a measured curve (virtual test in the loop)")
    k.add_argument("test", help="calibration file (.toml), see drape_fenicsx/calibration/run.py")
    k.add_argument("--data", required=True, help="measured curve (.csv with a header line)")
    k.add_argument("--output", "-o", help="output directory (default results/calibration/<name>)")
    g = sub.add_parser("diagnose", help="model-discrepancy diagnosis against recordings (report + JSON verdict)")
    g.add_argument("case", help="diagnose case file (.toml), see drape_fenicsx/diagnosis/run.py")
    g.add_argument("--recordings", required=True, help="folder of recordings (CSV + TOML sidecars)")
    g.add_argument("--output", "-o", help="output directory (default [output] directory or results/diagnosis/<name>)")
    m = sub.add_parser("compare", help="compare two results folders: force vs stroke, shear, draw-in, and the "
                       "differences of their summaries")
    m.add_argument("run_a", help="results folder of run A (with summary.json or status.json)")
    m.add_argument("run_b", help="results folder of run B")
    m.add_argument("--output", "-o", help="output folder (default results/compare_<A>_vs_<B>)")
    m.add_argument("--all", action="store_true", help="also list bookkeeping keys (versions, timings, digests)")
    return p


def _version() -> str:
    from drape_fenicsx import __version__
    from drape_fenicsx.output import git_commit, versions

    v = versions()
    commit = git_commit()
    extra = ", ".join(f"{k} {v[k]}" for k in ("dolfinx", "petsc4py", "gmsh", "python", "backend") if k in v)
    return f"drape_fenicsx {__version__}" + (f" (git {commit[:10]})" if commit else "") + f"; {extra}"


def main(argv=None) -> int:
    from mpi4py import MPI

    from drape_fenicsx.errors import CaseError, ConvergenceError

    parser = _parser()
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.version:
        if comm.rank == 0:
            print(_version())
        return 0
    if args.command is None:
        parser.error("a command is required (run, check, calibrate, diagnose, compare)")
    try:
        if args.command == "compare":
            if comm.rank == 0:
                from drape_fenicsx.postprocess.compare import compare_runs, print_differences

                out = compare_runs(args.run_a, args.run_b, args.output, everything=args.all)
                print_differences(out["differences"])
                print(f"figures and compare.html in {out['directory']}")
            return 0
        if args.command == "check":
            from drape_fenicsx.case import load_case

            case = load_case(args.case)
            if comm.rank == 0:
                print(json.dumps(case.model_dump(mode="json"), indent=2))
            return 0
        if args.command == "calibrate":
            from drape_fenicsx.calibration.run import calibrate_file

            out = calibrate_file(args.test, args.data, args.output, comm)
            if comm.rank == 0:
                st = out["result"].dataset_stats[0]
                print(f"done: R^2 = {st['r2']:.5f}, RMS = {st['rms']:.4g}; card, report and plots in {out['output']}")
            return 0
        if args.command == "diagnose":
            from drape_fenicsx.diagnosis.run import diagnose_file

            out = diagnose_file(args.case, args.recordings, args.output, comm)
            if comm.rank == 0:
                print(f"{out['diagnosis'].verdict['message']}; report and verdict.json in {out['output']}")
            return 0
        from drape_fenicsx.case.build import run_case_file

        summary = run_case_file(args.case, comm, args.output, progress=not args.no_progress,
                                resume=args.resume)
        if comm.rank == 0:
            work = (f"{summary['explicit']['steps']} explicit steps" if summary.get("scheme") == "explicit"
                    else f"{summary['newton_iterations']} Newton iterations")
            print(f"done: {summary['increments']} increments, {work}, "
                  f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, wall {summary['wall_time_s']:.1f} s "
                  f"of increments ({summary.get('wall_time_total_s', float('nan')):.1f} s in all)")
            print(f"results in {summary['results_directory']}")
        return 0
    except CaseError as err:
        if comm.rank == 0:
            print(f"drape: input error: {err}", file=sys.stderr)
        return 2
    except ConvergenceError as err:
        if comm.rank == 0:
            print(f"drape: stopped: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
