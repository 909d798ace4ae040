# # Diagnosing pull-through friction recordings with a concealed effect
#
# A friction pull-through test clamps a fabric strip between two heated platens at a normal
# pressure p and pulls it out at a speed v; the recorded pull force F(v) at several pressures
# and temperatures is what a Coulomb card (tau = mu p) is fitted to. Real interfaces of
# thermoplastic prepreg are not Coulomb: the molten matrix makes the friction depend on the
# slip rate, the pressure and the temperature. This demo shows how `drape diagnose` finds out
# that a baseline model lacks such physics, says which, adds it and shows the fit improve on
# a test condition it was not fitted to.
#
# ## The recordings
#
# The "measurements" come from the FE pull-through rig (`friction_rig.PullThroughRig`: a
# meshed strip between two rigid platens with penalty contact) with a law the diagnosis does
# not see (by default rate-dependent, Hersey-type friction), plus 3 % noise. Six test
# conditions (pressure, temperature, relative fibre angle) are fitted; the seventh is held out
# and only judges the refit. The diagnosis forward model is the closed form of the interface
# laws, a different discretisation from the one that made the data. The recordings are
# written in the documented recordings format (CSV + TOML sidecar, `drape-recording` v1), the
# same as a lab would deliver; `demos/recordings_friction/` is a committed example folder.
#
# ## The diagnosis
#
# `drape diagnose` calibrates the baseline (Coulomb) to the recordings, tests its adequacy
# (chi-square, located windows, residual structure), scores every candidate term of its
# library (rate, pressure, temperature and orientation dependence of the friction,
# adhesion, decoys) against the residuals, adds the best term only if it lowers the
# cross-validated error, refits, and judges the result on the held-out condition. It writes
# `verdict.json`, `report.md`, `report.html` and figures.
#
# ```bash
# python demos/diagnose_friction.py                          # rate-dependent friction concealed
# python demos/diagnose_friction.py --effect none            # nothing missing: expect no finding
# mpirun -n 2 python demos/diagnose_friction.py --effect temperature_friction --noise 0.02
# ```
#
# It takes a few seconds. Results go to `results/diagnosis/friction_demo/` under the working directory. Units: mm, N,
# s, MPa, degrees Celsius.

# +
import argparse
import json
import sys
from pathlib import Path

import numpy as np

import drape_fenicsx  # noqa: F401  (selects the DOLFINx build before dolfinx is imported)
from mpi4py import MPI

from drape_fenicsx.cli import main
from drape_fenicsx.diagnosis import twins
from drape_fenicsx.diagnosis.forward_friction import TRUE_EFFECTS
from drape_fenicsx.diagnosis.recordings import write_curves

HERE = Path(__file__).resolve().parent
comm = MPI.COMM_WORLD
ap = argparse.ArgumentParser(description="pull-through friction diagnosis with a concealed effect")
ap.add_argument("--effect", default="rate_friction", choices=TRUE_EFFECTS)
ap.add_argument("--noise", type=float, default=0.03, help="relative noise of the recorded force")
ap.add_argument("--seed", type=int, default=1)
a = ap.parse_args()
out = Path("results").resolve() / "diagnosis" / "friction_demo"
rec = out / "recordings"
# -

# ## Making the recordings
#
# The FE rig runs every condition at six pull speeds (0.5-20 mm/s). Every rank computes
# the same curves (the rig's mesh is small, 16 x 4 cells, its state uniform); the noise
# generator is seeded, so all ranks hold the same recordings, and rank 0 writes them.

# +
truth = twins.friction_truth(a.effect)  # the FE rig with the concealed law; last condition held out
obs = twins.add_noise(truth, a.noise, np.random.default_rng(a.seed))
if comm.rank == 0:
    write_curves(rec / "pull_through", obs, test="friction_rig", x="speed_mm_s", y="force_N",
                 units=("mm/s", "N"), write_sigma=True)
    print(f"recordings in {rec} (concealed: {a.effect}, noise {a.noise:.0%})")
comm.barrier()
# -

# ## Running the diagnosis
#
# This is the command a user types, `drape diagnose <case> --recordings <folder>`; the case
# file `demos/diagnose_friction.toml` sets the baseline (Coulomb, mu = 0.2 to start), the
# strip size of the rig and the false-positive rate of the verdict (alpha = 0.05).

# +
code = main(["diagnose", str(HERE / "diagnose_friction.toml"), "--recordings", str(rec), "--output", str(out)])
# -

# ## Reading the verdict
#
# `verdict.json` holds everything the report shows. The lines below are what a user checks
# first: the verdict, the term added and its parameters, the fit before and after
# (RMS over the noise level: about 1 means "explained down to the noise"), and the error on
# the held-out condition, which the refit never saw.

# +
if code == 0 and comm.rank == 0:
    v = json.loads((out / "verdict.json").read_text())
    fit, held = v["improvement"]["fit"], v["improvement"]["held_out"]
    print(f"verdict: {v['level']}; terms added: {', '.join(v['chosen_terms']) or 'none'}")
    print(f"fit RMS/noise {fit['before']['rms_over_noise']:.3f} -> {fit['after']['rms_over_noise']:.3f}; "
          f"held-out RMS {held['before']['rms']:.3f} -> {held['after']['rms']:.3f} N "
          f"(ratio {held['error_ratio']:.3f})")
    print(f"report: {out / 'report.html'}")
sys.exit(code)
# -
