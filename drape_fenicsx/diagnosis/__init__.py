"""Model-discrepancy diagnosis: locate the mismatch, name the missing physics, model it.

Modules (one concept each):

* ``recordings``: versioned CSV + TOML-sidecar formats for curves and part fields, nearest-point
  mapping with an estimated rigid registration offset;
* ``candidates``: the candidate-term interface and library (``LIBRARY``), ``ForwardModel`` base;
* ``forward_friction``, ``forward_bias``, ``forward_cantilever``, ``forward_forming``: forward
  models of the pull-through rig, bias extension, cantilever and the FE hemisphere forming;
* ``locate``: noise-normalised residual tests (global, per condition, per window/cluster; Holm);
* ``rank``: score (LM) tests projected off the calibrated parameters, nested refits, LR, BIC,
  confounding;
* ``improve``: before/after metrics (RMS vs noise floor, chi^2/dof, dBIC, held-out error);
* ``engine``: ``diagnose(forward)`` - the four steps;
* ``report``: markdown/HTML + figures + JSON verdict;
* ``twins``: twin-experiment generators for the proof suite;
* ``run``: the ``drape diagnose case.toml --recordings DIR`` command and its case schema.

See ``drape_fenicsx/diagnosis/README.md``.
"""

from drape_fenicsx.diagnosis.candidates import LIBRARY, Candidate, ForwardModel, candidate  # noqa: F401
from drape_fenicsx.diagnosis.engine import Diagnosis, diagnose  # noqa: F401
from drape_fenicsx.diagnosis.recordings import Observation, load_recordings  # noqa: F401
