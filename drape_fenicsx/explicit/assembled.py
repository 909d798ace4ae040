"""Terms evaluated by assembling their own UFL residual with DOLFINx (FFCx kernels).

Used for the membrane (one quadrature point per cell, the kernel FFCx generates from the
energy) and as the fallback for any term without a dedicated nodal kernel (follower
pressure, process add-ons): the force is then the UFL residual by construction.
"""

from __future__ import annotations

import numpy as np
from dolfinx import fem
from dolfinx.cpp.fem import assemble_vector as _cpp_assemble_vector


class AssembledTerm:
    """R += the assembled residual 1-form ``residual`` (into the local rows, ghosts included)."""

    def __init__(self, name, residual, jit_options=None):
        self.name = name
        self.form = fem.form(residual, jit_options=jit_options)

    def add_residual(self, R: np.ndarray):
        """R (n_local, 3, C-contiguous) += this term's residual, ghost rows included."""
        _cpp_assemble_vector(R.reshape(-1), self.form._cpp_object, fem.pack_constants(self.form),
                             fem.pack_coefficients(self.form))
