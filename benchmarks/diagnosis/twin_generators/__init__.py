"""Generators of synthetic recordings for the diagnosis proof suite, written independently of the
diagnosis forward models (none of ``drape_fenicsx.diagnosis.forward_*``, nor the closed forms of
``drape_fenicsx.characterisation``, is imported here):

* ``pin_joint``: a discrete pin-jointed yarn net for the bias extension (own zone tracing on a
  lattice of crossovers, energy summed cell by cell, force as the derivative of the energy);
* ``chain``: a discrete heavy chain of rigid links with rotational springs for the cantilever
  (equilibrium by minimising the potential energy);
* ``bench``: a pull-through friction bench with its own friction laws;
* ``noise``: measurement noise.

The laws they use have other shapes than the library's (exponential jamming, tanh softening,
power-law rate dependence, sigmoid temperature dependence, ...), and they contain effects the
library has no term for (a natural curl of a bending specimen, load-cell drift, a stick-slip
resonance, a buckling dip). Only the data container ``recordings.Observation`` is shared.
"""
