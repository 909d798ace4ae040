"""Command line: ``drape run case.toml`` (also ``python -m drape_fenicsx run case.toml``).

Run in parallel with ``mpirun -n 2 drape run case.toml``. Errors in the case file are
reported once (by rank 0) with the file, key and allowed range; every rank exits with
status 2, so no rank is left waiting.
"""

from __future__ import annotations

import argparse
import json
import sys


def _parser():
    p = argparse.ArgumentParser(prog="drape", description="FEniCSx forming simulation of composite plies")
    sub = p.add_subparsers(dest="command", required=True)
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
    return p


def main(argv=None) -> int:
    from mpi4py import MPI

    from drape_fenicsx.errors import CaseError, ConvergenceError

    args = _parser().parse_args(argv)
    comm = MPI.COMM_WORLD
    try:
        if args.command == "check":
            from drape_fenicsx.case import load_case

            case, _ = load_case(args.case)
            if comm.rank == 0:
                print(json.dumps(case.model_dump(), indent=2))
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
        from drape_fenicsx.runner import run_case_file

        summary = run_case_file(args.case, comm, args.output, progress=not args.no_progress,
                                resume=args.resume)
        if comm.rank == 0:
            work = (f"{summary['explicit']['steps']} explicit steps" if summary.get("scheme") == "explicit"
                    else f"{summary['newton_iterations']} Newton iterations")
            print(f"done: {summary['increments']} increments, {work}, "
                  f"max shear angle {summary['max_shear_angle_deg']:.1f} deg, wall {summary['wall_time_s']:.1f} s")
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
