"""drape_fenicsx: FEniCSx forming (draping) simulation of continuous-fibre composites, implicit
(PETSc SNES) and explicit (central differences).

Units throughout: mm, N, s, MPa (= N/mm^2), degrees Celsius; angles in case files in degrees.
"""

import os

# One MPI rank per core: a multi-threaded BLAS in every rank oversubscribes the cores, and the
# small vector products of the explicit driver then wait on thread hand-offs (measured: 106
# against 27 ms per 5 mm double-dome step). Set before numpy is imported; a value the user set wins.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from drape_fenicsx import _backend  # noqa: E402, F401  (must precede dolfinx / petsc4py)

__version__ = "0.1.0"
