"""Membrane of the blank: the hyperelastic energy of every section, its viscosity and rate terms.

Per unit reference area (N/mm), over the cells of each section (the whole blank, or each ply of
a stack with its own law), one quadrature point (P1 strains are constant per cell):

    Pi_m = sum_sections int W(E) + [eta/(2 dt) |E - E_n|^2]        R_m = dPi_m/du + [R_rate]

The bracketed parts appear for materials with a Newtonian membrane viscosity eta (N s/mm) and
for rate-dependent laws without a closed-form incremental potential (the Cross-Carreau shear of
UD prepreg: ``material.rate_residual``).
"""

from __future__ import annotations

import ufl
from dolfinx import fem

from drape_fenicsx.forms.membrane import membrane_energy, viscous_rate_potential
from drape_fenicsx.forms.quadrature import dx_membrane
from drape_fenicsx.terms.base import Term


class MembraneTerm(Term):
    """Membrane energy, viscosity and rate residual of every section of ``blank``.

    Attributes: ``sections`` [(material, measure)], ``energy_densities`` (UFL W per section),
    ``energy`` (UFL 0-form, N mm), ``viscous_potential`` (UFL 0-form or None),
    ``rate_residual`` (UFL 1-form or None), ``residual``; ``energy_form`` (compiled energy).
    """

    name = "membrane"

    def __init__(self, blank, v, dt, jit_options=None):
        mesh, kin = blank.mesh, blank.kin
        self.u, self.v = blank.u, v
        dx0 = dx_membrane(mesh)
        self.sections = [(mat, dx0 if sub is None else
                          ufl.dx(domain=mesh, subdomain_data=blank.cell_tags, subdomain_id=sub,
                                 metadata={"quadrature_degree": 0}))
                         for mat, sub in blank.sections]
        self.energy_densities = [membrane_energy(kin, mat) for mat, _ in self.sections]
        self.energy = sum(W * dxs for W, (_, dxs) in zip(self.energy_densities, self.sections))
        viscous = [viscous_rate_potential(kin, blank.kin_prev.E, mat.viscosity, dt) * dxs
                   for mat, dxs in self.sections if getattr(mat, "viscosity", 0.0) > 0]
        self.viscous_potential = sum(viscous[1:], viscous[0]) if viscous else None
        rate = []
        for mat, dxs in self.sections:
            rate_residual = getattr(mat, "rate_residual", None)
            term = rate_residual(kin, blank.kin_prev, dt, v) if rate_residual is not None else None
            if term is not None:
                rate.append(term * dxs)
        self.rate_residual = sum(rate[1:], rate[0]) if rate else None
        potential = self.energy if self.viscous_potential is None else self.energy + self.viscous_potential
        self.residual = ufl.derivative(potential, blank.u, v)
        if self.rate_residual is not None:
            self.residual = self.residual + self.rate_residual
        self.energy_form = fem.form(self.energy, jit_options=jit_options)

    @property
    def has_rate_terms(self) -> bool:
        return self.rate_residual is not None
